//! Which kernel the behaviour policy's fast passes ([`crate::Policy::act_fast`],
//! [`crate::Policy::q_values_fast`]) run on: f32 on every CPU unless the
//! program opts in to AMX once, at start, with [`crate::amx::select`].
//!
//! The choice is one per process and fixed once made: a second
//! [`select`] with the same choice is fine, a different one is refused
//! ([`NetError::KernelChosen`]), and so is any AMX choice after the first
//! fast pass, which fixes f32 where nothing was selected. A run therefore
//! records one kernel ([`kernel_name`]) that every one of its fast passes
//! used.

use std::fmt;
use std::str::FromStr;
use std::sync::OnceLock;

use serde::de::IntoDeserializer;
use serde::{Deserialize, Serialize};

use crate::{NetError, Result};

/// What the switch's fast passes run on; in config files as `f32`,
/// `amx-int8` or `amx-bf16`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SwitchKernel {
    /// The f32 passes, exactly those of `act` and `q_values` (the default).
    #[default]
    F32,
    /// AMX tiles: the hidden-to-hidden layers in int8, the first and last
    /// layers in bf16 (about five times faster than f32).
    AmxInt8,
    /// AMX tiles, every layer in bf16 (the switch before int8, for
    /// reproducing runs made with it).
    AmxBf16,
}

impl SwitchKernel {
    /// Every kernel, f32 first.
    pub const ALL: [SwitchKernel; 3] = [SwitchKernel::F32, SwitchKernel::AmxInt8, SwitchKernel::AmxBf16];

    /// The name config files, benches and run records use.
    pub fn name(self) -> &'static str {
        match self {
            SwitchKernel::F32 => "f32",
            SwitchKernel::AmxInt8 => "amx-int8",
            SwitchKernel::AmxBf16 => "amx-bf16",
        }
    }

    /// The CPU feature an AMX kernel needs beyond AMX-TILE (in errors).
    fn cpu_feature(self) -> &'static str {
        match self {
            SwitchKernel::AmxInt8 => "AMX-INT8",
            SwitchKernel::AmxBf16 | SwitchKernel::F32 => "AMX-BF16",
        }
    }
}

impl fmt::Display for SwitchKernel {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for SwitchKernel {
    /// Says which names there are: ``unknown variant `int8`, expected one
    /// of `f32`, `amx-int8`, `amx-bf16` ``.
    type Err = serde::de::value::Error;

    /// The serde names, so that a command line reads what a config file does.
    fn from_str(s: &str) -> std::result::Result<Self, Self::Err> {
        Self::deserialize(s.into_deserializer())
    }
}

/// This process's choice: unset until [`select`] or the first fast pass.
static CHOSEN: OnceLock<SwitchKernel> = OnceLock::new();

/// Makes `choice` the kernel of this process's fast passes. Call it once,
/// at start, before the first fast pass; without a call they run in f32.
/// An AMX kernel on a CPU or system without it is an error that says so
/// (the choice stays as it was); so is a choice other than the one already
/// made, by an earlier call or, as f32, by the first fast pass.
pub fn select(choice: SwitchKernel) -> Result<()> {
    choose(&CHOSEN, choice, crate::amx::missing(choice))
}

/// [`select`] on `cell`, where `missing` says why this machine cannot run
/// `choice` (`None`: it can).
fn choose(cell: &OnceLock<SwitchKernel>, choice: SwitchKernel, missing: Option<&'static str>) -> Result<()> {
    if let Some(why) = missing {
        return Err(NetError::KernelUnavailable {
            kernel: choice,
            feature: choice.cpu_feature(),
            why,
        });
    }
    match *cell.get_or_init(|| choice) {
        current if current == choice => Ok(()),
        current => Err(NetError::KernelChosen { current, asked: choice }),
    }
}

/// The kernel this process's fast passes run on, fixed by the first call:
/// the one [`select`]ed, else f32.
pub(crate) fn in_use() -> SwitchKernel {
    *CHOSEN.get_or_init(SwitchKernel::default)
}

/// The kernel [`select`]ed, f32 where none was. Fixes nothing.
pub(crate) fn selected() -> SwitchKernel {
    CHOSEN.get().copied().unwrap_or_default()
}

/// The selected kernel's name (`f32` when none was selected): what benches
/// print and runs record. Fixes nothing.
pub fn kernel_name() -> &'static str {
    selected().name()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The names are the ones config files and command lines spell, for
    /// serde as for `FromStr`.
    #[test]
    fn names_are_the_serde_names_and_parse() {
        let names = SwitchKernel::ALL.map(SwitchKernel::name);
        assert_eq!(names, ["f32", "amx-int8", "amx-bf16"]);
        for (k, name) in SwitchKernel::ALL.into_iter().zip(names) {
            assert_eq!(k.to_string(), name);
            assert_eq!(name.parse::<SwitchKernel>(), Ok(k));
            let json = serde_json::to_string(&k).unwrap();
            assert_eq!(json, format!("\"{name}\""));
            assert_eq!(serde_json::from_str::<SwitchKernel>(&json).unwrap(), k);
        }
        let err = "int8".parse::<SwitchKernel>().unwrap_err().to_string();
        assert_eq!(
            err,
            "unknown variant `int8`, expected one of `f32`, `amx-int8`, `amx-bf16`"
        );
        assert!(serde_json::from_str::<SwitchKernel>("\"amx\"").is_err());
        assert_eq!(SwitchKernel::default(), SwitchKernel::F32);
    }

    /// The rules of [`select`], on a cell of the test's own (the process's
    /// choice is shared by every test in it).
    #[test]
    fn a_choice_is_made_once() {
        let cell = OnceLock::new();
        let err = choose(&cell, SwitchKernel::AmxInt8, Some("this CPU has none"))
            .unwrap_err()
            .to_string();
        assert_eq!(
            err,
            "amx-int8 needs a CPU with AMX-INT8 (Intel Sapphire Rapids or later) and Linux; this CPU has none: use f32"
        );
        assert!(cell.get().is_none(), "a refused choice changes nothing");
        choose(&cell, SwitchKernel::AmxBf16, None).unwrap();
        choose(&cell, SwitchKernel::AmxBf16, None).unwrap();
        let err = choose(&cell, SwitchKernel::F32, None).unwrap_err().to_string();
        assert!(
            err.contains("already amx-bf16") && err.contains("select f32 once"),
            "{err}"
        );
        assert_eq!(cell.get(), Some(&SwitchKernel::AmxBf16));
        // A fast pass fixes f32 where nothing was chosen.
        let cell = OnceLock::new();
        assert_eq!(*cell.get_or_init(SwitchKernel::default), SwitchKernel::F32);
        assert!(choose(&cell, SwitchKernel::AmxInt8, None).is_err());
        choose(&cell, SwitchKernel::F32, None).unwrap();
    }

    /// What this CPU cannot run is refused with the reason; f32 always runs.
    #[test]
    fn amx_kernels_are_refused_where_there_is_no_amx() {
        assert_eq!(crate::amx::missing(SwitchKernel::F32), None);
        for k in [SwitchKernel::AmxInt8, SwitchKernel::AmxBf16] {
            let Some(why) = crate::amx::missing(k) else {
                eprintln!("{k} runs here: nothing to refuse");
                continue;
            };
            let err = select(k).unwrap_err().to_string();
            assert!(err.starts_with(&format!("{k} needs a CPU with")), "{err}");
            assert!(err.ends_with(&format!("{why}: use f32")), "{err}");
            assert_ne!(kernel_name(), k.name());
        }
    }
}
