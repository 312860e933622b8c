//! The training methods of the paper, named once: every crate matches on
//! [`Method`], and its name is spelled only here (command line, configs,
//! run records and the wire carry [`Method::name`]).

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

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
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("unknown method `{0}`; expected one of her, qmp, curriculum, hgg, g-hgg")]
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

impl fmt::Display for Method {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Method {
    type Err = UnknownMethod;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Method::ALL
            .into_iter()
            .find(|m| m.name() == s)
            .ok_or_else(|| UnknownMethod(s.to_string()))
    }
}

impl From<Method> for String {
    fn from(m: Method) -> String {
        m.name().to_string()
    }
}

impl TryFrom<String> for Method {
    type Error = UnknownMethod;

    fn try_from(s: String) -> Result<Self, Self::Error> {
        s.parse()
    }
}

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
}
