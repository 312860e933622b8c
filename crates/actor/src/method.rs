//! The training methods of the paper: how the behaviour policy acts.

/// Training methods.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Method {
    /// DDPG + HER.
    Her,
    /// QMP-HER: the critic's Q-switch over primitive candidates.
    Qmp,
    /// "PickPlace&HER": a fixed schedule of primitive stages, then HER.
    Curriculum,
}

impl Method {
    /// Every method.
    pub const ALL: [Method; 3] = [Method::Her, Method::Qmp, Method::Curriculum];

    /// The name used on the command line, in configs and in run records.
    pub fn name(self) -> &'static str {
        match self {
            Method::Her => "her",
            Method::Qmp => "qmp",
            Method::Curriculum => "curriculum",
        }
    }

    /// Parses [`Method::name`].
    pub fn from_name(s: &str) -> Option<Method> {
        Method::ALL.into_iter().find(|m| m.name() == s)
    }

    /// Whether the method acts with primitives.
    pub fn uses_primitives(self) -> bool {
        self != Method::Her
    }
}
