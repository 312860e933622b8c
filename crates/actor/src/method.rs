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
    /// HGG: HER's exploration toward intermediate goals the learner
    /// generates from replay each cycle (straight-line distance).
    Hgg,
    /// G-HGG: HGG with the goal distance measured around the task's obstacles.
    GHgg,
}

impl Method {
    /// Every method.
    pub const ALL: [Method; 5] = [Method::Her, Method::Qmp, Method::Curriculum, Method::Hgg, Method::GHgg];

    /// The name used on the command line, in configs and in run records.
    pub fn name(self) -> &'static str {
        match self {
            Method::Her => "her",
            Method::Qmp => "qmp",
            Method::Curriculum => "curriculum",
            Method::Hgg => "hgg",
            Method::GHgg => "g-hgg",
        }
    }

    /// Parses [`Method::name`].
    pub fn from_name(s: &str) -> Option<Method> {
        Method::ALL.into_iter().find(|m| m.name() == s)
    }

    /// Whether the method acts with primitives.
    pub fn uses_primitives(self) -> bool {
        matches!(self, Method::Qmp | Method::Curriculum)
    }

    /// Whether the learner generates the episodes' goals (HGG, G-HGG).
    pub fn generates_goals(self) -> bool {
        matches!(self, Method::Hgg | Method::GHgg)
    }
}
