//! What made a run: its provenance, kept in its checkpoint and written
//! beside its tables as `run.json`, so that plots and tables label a run
//! from what it was, never from its directory's name.

use serde::{Deserialize, Serialize};

use crate::Method;

/// File name of the record in a run directory.
pub const RECORD_FILE: &str = "run.json";

/// The kernel a behaviour policy's Q-switch ran on.
pub mod switch {
    /// f32 on the CPU's vector units: the default on every CPU.
    pub const F32: &str = "f32";
    /// AMX tiles, every layer in bf16 (opt-in).
    pub const AMX_BF16: &str = "amx-bf16";
    /// AMX tiles, hidden layers in int8 (opt-in).
    pub const AMX_INT8: &str = "amx-int8";
    /// A distributed run: each actor chose its own.
    pub const ACTORS: &str = "actors";
    /// Invocations of one run (a resume) on different kernels.
    pub const MIXED: &str = "mixed";
    /// No switch (HER).
    pub const NONE: &str = "none";
}

/// One primitive a run used.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct PrimitiveRecord {
    /// Its name (directory under the primitives directory).
    pub name: String,
    /// The first 16 hex digits of the SHA-256 of its `manifest.json`;
    /// `None` where it could not be known (tables made before records).
    pub digest: Option<String>,
}

/// A run's provenance.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct RunRecord {
    /// Task name.
    pub task: String,
    /// The training method.
    pub method: Method,
    /// Run seed.
    pub seed: u64,
    /// Switch kernel ([`switch`]); [`switch::MIXED`] once invocations differ.
    pub switch: String,
    /// Where its primitives were loaded from.
    pub primitives_dir: String,
    /// The primitives it used, in candidate order.
    pub primitives: Vec<PrimitiveRecord>,
    /// The commit of each invocation (start, then each resume); `+dirty`
    /// marks uncommitted changes, `unknown` a build outside a checkout.
    pub commits: Vec<String>,
}

impl RunRecord {
    /// Records another invocation of the run with `switch` at `commit`.
    pub fn invoked(&mut self, switch: &str, commit: &str) {
        if self.switch != switch {
            self.switch = switch::MIXED.to_string();
        }
        self.commits.push(commit.to_string());
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_resume_on_another_kernel_is_mixed() {
        let mut r = RunRecord {
            task: "push".into(),
            method: Method::Qmp,
            seed: 0,
            switch: switch::F32.into(),
            primitives_dir: "primitives".into(),
            primitives: vec![],
            commits: vec!["a".into()],
        };
        r.invoked(switch::F32, "b");
        assert_eq!(r.switch, switch::F32);
        r.invoked(switch::AMX_INT8, "c");
        assert_eq!((r.switch.as_str(), r.commits.len()), (switch::MIXED, 3));
    }
}
