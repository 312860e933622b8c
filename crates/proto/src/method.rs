//! The training methods of the paper and the learning agents under them,
//! named once: every crate matches on [`Method`] and [`AgentKind`], and
//! their names are spelled only here (command line, configs, run records
//! and the wire carry [`Method::name`] and [`AgentKind::name`]).

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

/// The name plumbing of an enum with `ALL` and `name()`: `Display` and
/// `String` give the name, `FromStr` and `TryFrom<String>` parse it back
/// (the error lists every name), so serde and clap carry the same names.
macro_rules! named {
    ($ty:ident, $unknown:ident, $what:literal) => {
        impl fmt::Display for $unknown {
            fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                let names: Vec<&str> = $ty::ALL.iter().map(|x| x.name()).collect();
                write!(
                    f,
                    concat!("unknown ", $what, " `{}`; expected one of {}"),
                    self.0,
                    names.join(", ")
                )
            }
        }

        impl std::error::Error for $unknown {}

        impl fmt::Display for $ty {
            fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str(self.name())
            }
        }

        impl FromStr for $ty {
            type Err = $unknown;

            fn from_str(s: &str) -> Result<Self, Self::Err> {
                $ty::ALL
                    .into_iter()
                    .find(|x| x.name() == s)
                    .ok_or_else(|| $unknown(s.to_string()))
            }
        }

        impl From<$ty> for String {
            fn from(x: $ty) -> String {
                x.name().to_string()
            }
        }

        impl TryFrom<String> for $ty {
            type Error = $unknown;

            fn try_from(s: String) -> Result<Self, Self::Error> {
                s.parse()
            }
        }
    };
}

/// Training methods.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(into = "String", try_from = "String")]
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

/// A name that is no [`Method`].
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct UnknownMethod(pub String);

impl Method {
    /// Every method.
    pub const ALL: [Method; 5] = [Method::Her, Method::Qmp, Method::Curriculum, Method::Hgg, Method::GHgg];

    /// The name used on the command line, in configs, run records and messages.
    pub fn name(self) -> &'static str {
        match self {
            Method::Her => "her",
            Method::Qmp => "qmp",
            Method::Curriculum => "curriculum",
            Method::Hgg => "hgg",
            Method::GHgg => "g-hgg",
        }
    }

    /// Its name in the papers, for plots and tables.
    pub fn paper_name(self) -> &'static str {
        match self {
            Method::Her => "HER",
            Method::Qmp => "QMP-HER",
            Method::Curriculum => "PickPlace&HER",
            Method::Hgg => "HGG",
            Method::GHgg => "G-HGG",
        }
    }

    /// One line for `--help`.
    pub fn summary(self) -> &'static str {
        match self {
            Method::Her => "DDPG + HER, the paper's baseline",
            Method::Qmp => "QMP-HER: the critic picks among primitive candidates and its own actor",
            Method::Curriculum => "PickPlace&HER: a fixed schedule of primitive stages, then HER",
            Method::Hgg => "HGG: HER exploring toward goals matched from replay each cycle",
            Method::GHgg => "G-HGG: HGG with goal distances around the task's obstacles",
        }
    }

    /// Whether the method acts with primitives.
    pub fn uses_primitives(self) -> bool {
        matches!(self, Method::Qmp | Method::Curriculum)
    }

    /// Whether the learner generates the episodes' goals (HGG, G-HGG).
    pub fn generates_goals(self) -> bool {
        matches!(self, Method::Hgg | Method::GHgg)
    }

    /// Whether the behaviour policy acts with the learner's target actor and
    /// online critic (QMP-HER's Q-switch), rather than the online actor.
    pub fn acts_with_target(self) -> bool {
        self == Method::Qmp
    }
}

named!(Method, UnknownMethod, "method");

/// The learning agent a method trains: how it updates from a batch, what
/// its networks are. Chosen with the configuration key `agent`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(into = "String", try_from = "String")]
pub enum AgentKind {
    /// DDPG as in the HER paper: one critic, a deterministic actor.
    #[default]
    Ddpg,
    /// TD3 (Fujimoto et al. 2018): twin critics with the smaller in the
    /// target, delayed actor updates, target policy smoothing.
    Td3,
}

/// A name that is no [`AgentKind`].
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct UnknownAgent(pub String);

impl AgentKind {
    /// Every agent.
    pub const ALL: [AgentKind; 2] = [AgentKind::Ddpg, AgentKind::Td3];

    /// The name used in configs (`agent = "td3"`).
    pub fn name(self) -> &'static str {
        match self {
            AgentKind::Ddpg => "ddpg",
            AgentKind::Td3 => "td3",
        }
    }

    /// Its name in the papers.
    pub fn paper_name(self) -> &'static str {
        match self {
            AgentKind::Ddpg => "DDPG",
            AgentKind::Td3 => "TD3",
        }
    }

    /// The label of `method` trained by this agent: the method's paper name
    /// for DDPG (the papers' agent), `TD3+HER`, `QMP-TD3` and `HGG, TD3`
    /// style names for the others.
    pub fn label(self, method: Method) -> String {
        match (self, method) {
            (AgentKind::Ddpg, m) => m.paper_name().to_string(),
            (a, Method::Her) => format!("{}+HER", a.paper_name()),
            (a, Method::Qmp) => format!("QMP-{}", a.paper_name()),
            (a, m) => format!("{}, {}", m.paper_name(), a.paper_name()),
        }
    }
}

named!(AgentKind, UnknownAgent, "agent");

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_parse_back_and_unknown_ones_are_refused() {
        for m in Method::ALL {
            assert_eq!(m.name().parse::<Method>(), Ok(m));
        }
        let err = "ddpg".parse::<Method>().unwrap_err();
        assert!(err.to_string().contains("unknown method `ddpg`"), "{err}");
        // The error's list is every name, in order.
        let names: Vec<_> = Method::ALL.iter().map(|m| m.name()).collect();
        assert!(err.to_string().ends_with(&names.join(", ")), "{err}");
    }

    #[test]
    fn on_the_wire_and_in_json_a_method_is_its_name() {
        // Bincode as the messages use it: the same bytes as the string.
        let cfg = bincode::config::standard();
        let as_method = bincode::serde::encode_to_vec(Method::GHgg, cfg).unwrap();
        let as_string = bincode::serde::encode_to_vec("g-hgg", cfg).unwrap();
        assert_eq!(as_method, as_string);
        let (back, _): (Method, usize) = bincode::serde::decode_from_slice(&as_string, cfg).unwrap();
        assert_eq!(back, Method::GHgg);
        let bad = bincode::serde::encode_to_vec("sac", cfg).unwrap();
        assert!(bincode::serde::decode_from_slice::<Method, _>(&bad, cfg).is_err());
    }

    #[test]
    fn agents_parse_back_and_label_their_methods() {
        for a in AgentKind::ALL {
            assert_eq!(a.name().parse::<AgentKind>(), Ok(a));
        }
        assert!(
            "sac"
                .parse::<AgentKind>()
                .unwrap_err()
                .to_string()
                .contains("unknown agent `sac`")
        );
        assert_eq!(AgentKind::Ddpg.label(Method::Qmp), "QMP-HER");
        assert_eq!(AgentKind::Td3.label(Method::Her), "TD3+HER");
        assert_eq!(AgentKind::Td3.label(Method::Qmp), "QMP-TD3");
        assert_eq!(AgentKind::Td3.label(Method::GHgg), "G-HGG, TD3");
    }
}
