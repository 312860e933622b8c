//! Key expressions, all under `qmp/<run>/`, so runs sharing a network never
//! see each other's traffic.
//!
//! | key | who puts | what |
//! |---|---|---|
//! | `qmp/<run>/episodes` | actors | [`crate::EpisodeMsg`] (bincode) |
//! | `qmp/<run>/weights` | learner (put and queryable) | [`crate::Weights`] (bincode) |
//! | `qmp/<run>/candidates/<site>` | primitive-servers of the site (queryable) | [`crate::CandidateRequest`] → [`crate::CandidateReply`] |
//! | `qmp/<run>/control` | learner | [`crate::ControlMsg`] (bincode) |
//! | `qmp/<run>/test-requests` | a tap | [`crate::Control::Test`] (bincode), relayed by the learner |
//! | `qmp/<run>/metrics/<role>/<id>` | every role | JSON ([`crate::messages`] metric types) |
//! | `qmp/<run>/tests/<actor>` | actors, when asked | JSON ([`crate::TestResult`]) |
//! | `qmp/<run>/alive/<role>/<id>` | every role | liveliness tokens |
//! | `qmp/<run>/progress` | learner (queryable) | JSON [`crate::ProgressReply`]; `?since=N`: cycles after N |

/// Every run's metrics (the tap's page lists the runs it sees).
pub const EVERY_RUN_METRICS: &str = "qmp/*/metrics/**";
/// Every run's liveliness tokens.
pub const EVERY_RUN_ALIVE: &str = "qmp/*/alive/**";

/// The run, topic, role and id of a per-role key
/// (`qmp/<run>/metrics/<role>/<id>`, `qmp/<run>/alive/<role>/<id>`).
pub fn split_role_key(key: &str) -> Option<(&str, &str, &str, &str)> {
    let mut parts = key.split('/');
    match (
        parts.next(),
        parts.next(),
        parts.next(),
        parts.next(),
        parts.next(),
        parts.next(),
    ) {
        (Some("qmp"), Some(run), Some(topic), Some(role), Some(id), None)
            if [run, topic, role, id].iter().all(|p| !p.is_empty()) =>
        {
            Some((run, topic, role, id))
        }
        _ => None,
    }
}

/// The site a primitive-server and actors share when none is named.
pub const DEFAULT_SITE: &str = "main";

/// Refuses a name that cannot be one chunk of a key expression: 1-64
/// letters, digits, `-`, `_` and the characters of `more` (never `/`, `*`,
/// `$`, `?` or `#`, which mean something in key expressions).
fn check_chunk(what: &str, name: &str, more: &str) -> Result<(), String> {
    let ok = !name.is_empty()
        && name.len() <= 64
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_' || more.contains(c));
    if ok {
        Ok(())
    } else {
        Err(format!(
            "{what} `{name}`: use 1-64 letters, digits, `-` or `_`{} (it becomes part of Zenoh key expressions)",
            if more.is_empty() {
                String::new()
            } else {
                format!(" or `{more}`")
            }
        ))
    }
}

/// Checks a site name (`--site`): a machine's primitive-servers and actors
/// share one, so candidate queries stay on the machine. A host name
/// (`node-1.example.org`) is one.
pub fn check_site(site: &str) -> Result<(), String> {
    check_chunk("site", site, ".")
}

/// The key expressions of one run.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Keys {
    run: String,
}

impl Keys {
    /// Keys for run `run`; refused unless it is 1-64 characters of `[A-Za-z0-9_-]`
    /// (no `/`, `*`, `$`, `?` or `#`, which mean something in key expressions).
    pub fn new(run: &str) -> Result<Keys, String> {
        check_chunk("run id", run, "")?;
        Ok(Keys { run: run.to_string() })
    }

    /// The run id.
    pub fn run(&self) -> &str {
        &self.run
    }

    fn key(&self, rest: &str) -> String {
        format!("qmp/{}/{rest}", self.run)
    }

    /// Finished episodes, actors to learner.
    pub fn episodes(&self) -> String {
        self.key("episodes")
    }

    /// Weights, learner to actors.
    pub fn weights(&self) -> String {
        self.key("weights")
    }

    /// Candidate queries of one site (a checked name, [`check_site`]),
    /// answered by that site's primitive-servers: a machine's actors ask
    /// their own machine's server, whatever else the run has.
    pub fn candidates(&self, site: &str) -> String {
        self.key(&format!("candidates/{site}"))
    }

    /// Learner status and stop requests.
    pub fn control(&self) -> String {
        self.key("control")
    }

    /// Requests for test episodes, to the learner (which relays them).
    pub fn test_requests(&self) -> String {
        self.key("test-requests")
    }

    /// Metrics of one role instance.
    pub fn metrics(&self, role: &str, id: &str) -> String {
        self.key(&format!("metrics/{role}/{id}"))
    }

    /// Every metric of the run.
    pub fn all_metrics(&self) -> String {
        self.key("metrics/**")
    }

    /// The learner's progress table, answered on query.
    pub fn progress(&self) -> String {
        self.key("progress")
    }

    /// Test results of one actor.
    pub fn test_result(&self, actor: &str) -> String {
        self.key(&format!("tests/{actor}"))
    }

    /// Every test result of the run.
    pub fn all_test_results(&self) -> String {
        self.key("tests/*")
    }

    /// Liveliness token of one role instance.
    pub fn alive(&self, role: &str, id: &str) -> String {
        self.key(&format!("alive/{role}/{id}"))
    }

    /// Every liveliness token of a role.
    pub fn all_alive(&self, role: &str) -> String {
        self.key(&format!("alive/{role}/*"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn role_keys_split_into_run_topic_role_and_id() {
        let k = Keys::new("r1").unwrap();
        assert_eq!(
            split_role_key(&k.metrics("actor", "a-7")),
            Some(("r1", "metrics", "actor", "a-7"))
        );
        assert_eq!(
            split_role_key(&k.alive("learner", "l")),
            Some(("r1", "alive", "learner", "l"))
        );
        for bad in [
            "qmp/r1/metrics/actor",
            "qmp/r1/metrics/actor/a/b",
            "x/r1/metrics/actor/a",
            "qmp//metrics/a/b",
        ] {
            assert_eq!(split_role_key(bad), None, "{bad}");
        }
    }

    #[test]
    fn keys_are_namespaced_and_bad_run_ids_refused() {
        let k = Keys::new("exp-1").unwrap();
        assert_eq!(k.episodes(), "qmp/exp-1/episodes");
        assert_eq!(k.metrics("actor", "a0"), "qmp/exp-1/metrics/actor/a0");
        assert_eq!(k.all_alive("actor"), "qmp/exp-1/alive/actor/*");
        for bad in ["", "a/b", "x*", "$y", "a b", &"z".repeat(65)] {
            assert!(Keys::new(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn candidate_queries_are_scoped_by_site() {
        let k = Keys::new("exp-1").unwrap();
        assert_eq!(k.candidates(DEFAULT_SITE), "qmp/exp-1/candidates/main");
        assert_eq!(k.candidates("host-2"), "qmp/exp-1/candidates/host-2");
        assert!(check_site("rack_7-b").is_ok());
        assert!(check_site("node-1.example.org").is_ok());
        for bad in ["", "a/b", "**", "$y", "x?", &"z".repeat(65)] {
            let e = check_site(bad).unwrap_err();
            assert!(e.starts_with("site `"), "{e}");
        }
    }
}
