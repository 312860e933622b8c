//! What the tap's page shows, for every run it sees: the cycles' success
//! and shares (from the learner's progress table), the latest metrics of
//! each role instance, which are alive, and the messages refused.
//!
//! Memory is bounded whatever the run's length or the traffic: at most
//! [`MAX_RUNS`] runs (the least recently heard of goes), [`MAX_MEMBERS`]
//! role instances per run, and [`MAX_POINTS`] cycles per run (beyond that
//! every other cycle is dropped, and only every second one kept from then
//! on: the curve's resolution halves, its span stays whole).

use std::collections::{BTreeMap, BTreeSet};
use std::time::{Duration, Instant};

use qmp_proto::{ProgressReply, ProgressRow};
use serde_json::{Map, Value, json};

/// Runs kept.
pub const MAX_RUNS: usize = 32;
/// Role instances kept per run.
pub const MAX_MEMBERS: usize = 512;
/// Cycles kept per run.
pub const MAX_POINTS: usize = 2048;
/// A role instance not heard of for this long is forgotten.
pub const FORGET_AFTER: Duration = Duration::from_secs(600);

/// One cycle on the page.
#[derive(Clone, Debug, PartialEq)]
pub struct Point {
    /// Cycle number.
    pub cycle: u64,
    /// Test success after it.
    pub success: f64,
    /// Shares of executed actions per source.
    pub shares: Vec<(String, f64)>,
}

/// The latest metrics of one role instance.
#[derive(Clone, Debug)]
struct Member {
    metrics: Map<String, Value>,
    heard: Instant,
}

/// One run.
#[derive(Debug)]
pub struct RunBoard {
    task: String,
    method: String,
    points: BTreeMap<u64, Point>,
    /// Only cycles that are multiples of this are kept (see the module doc).
    stride: u64,
    members: BTreeMap<(String, String), Member>,
    alive: BTreeSet<(String, String)>,
    /// The tap's own refusals of this run's metrics, by reason.
    refused: BTreeMap<String, u64>,
    heard: Instant,
}

impl RunBoard {
    fn new(now: Instant) -> RunBoard {
        RunBoard {
            task: String::new(),
            method: String::new(),
            points: BTreeMap::new(),
            stride: 1,
            members: BTreeMap::new(),
            alive: BTreeSet::new(),
            refused: BTreeMap::new(),
            heard: now,
        }
    }

    /// The last cycle the page has a point for (0: none).
    pub fn last_cycle(&self) -> u64 {
        self.points.keys().next_back().copied().unwrap_or(0)
    }

    /// The cycle the learner last reported.
    pub fn learner_cycle(&self) -> u64 {
        self.members
            .iter()
            .filter(|((role, _), _)| role == "learner")
            .filter_map(|(_, m)| m.metrics.get("cycle").and_then(Value::as_u64))
            .max()
            .unwrap_or(0)
    }

    fn add_point(&mut self, row: &ProgressRow) {
        if !row.cycle.is_multiple_of(self.stride) || !row.success_rate.is_finite() {
            return;
        }
        let shares = row.shares.iter().filter(|(_, v)| v.is_finite()).cloned().collect();
        self.points.insert(
            row.cycle,
            Point {
                cycle: row.cycle,
                success: row.success_rate,
                shares,
            },
        );
        while self.points.len() > MAX_POINTS {
            self.stride *= 2;
            let stride = self.stride;
            self.points.retain(|c, _| c.is_multiple_of(stride));
        }
    }

    /// The cycles kept, in order.
    pub fn points(&self) -> impl Iterator<Item = &Point> {
        self.points.values()
    }

    /// Task and method, once the learner has said.
    pub fn what(&self) -> (&str, &str) {
        (&self.task, &self.method)
    }
}

/// Every run the tap has heard of.
#[derive(Debug, Default)]
pub struct Board {
    runs: BTreeMap<String, RunBoard>,
    /// Metrics keys that are not `qmp/<run>/metrics/<role>/<id>`.
    pub bad_keys: u64,
}

impl Board {
    fn run_mut(&mut self, run: &str, now: Instant) -> &mut RunBoard {
        if !self.runs.contains_key(run) && self.runs.len() >= MAX_RUNS {
            let oldest = self.runs.iter().min_by_key(|(_, r)| r.heard).map(|(k, _)| k.clone());
            if let Some(k) = oldest {
                self.runs.remove(&k);
            }
        }
        let board = self.runs.entry(run.to_string()).or_insert_with(|| RunBoard::new(now));
        board.heard = now;
        board
    }

    /// Every run heard of, by id.
    pub fn runs(&self) -> impl Iterator<Item = (&str, &RunBoard)> {
        self.runs.iter().map(|(k, r)| (k.as_str(), r))
    }

    /// A run, if heard of.
    pub fn run(&self, run: &str) -> Option<&RunBoard> {
        self.runs.get(run)
    }

    /// A metrics message as it came: `key` is `qmp/<run>/metrics/<role>/<id>`.
    /// What is not a JSON object, or lacks the fields its role's page needs,
    /// is counted under its run and otherwise ignored.
    pub fn metrics(&mut self, key: &str, payload: &[u8], now: Instant) {
        let Some((run, "metrics", role, id)) = qmp_proto::keys::split_role_key(key) else {
            self.bad_keys += 1;
            return;
        };
        let board = self.run_mut(run, now);
        let refuse = |board: &mut RunBoard, why: &str| *board.refused.entry(why.to_string()).or_default() += 1;
        let Ok(Value::Object(metrics)) = serde_json::from_slice::<Value>(payload) else {
            return refuse(board, "not a JSON object");
        };
        let needs: &[&str] = match role {
            "learner" => &["cycle", "success_rate", "env_steps_per_s", "updates_per_s"],
            "actor" => &["env_steps_per_s", "published"],
            "primitive-server" => &["requests_per_s", "busy"],
            _ => &[],
        };
        if let Some(missing) = needs.iter().find(|k| !metrics.get(**k).is_some_and(Value::is_number)) {
            return refuse(board, &format!("{role} metrics without a number `{missing}`"));
        }
        let member = (role.to_string(), id.to_string());
        if !board.members.contains_key(&member) && board.members.len() >= MAX_MEMBERS {
            let oldest = board
                .members
                .iter()
                .min_by_key(|(_, m)| m.heard)
                .map(|(k, _)| k.clone());
            if let Some(k) = oldest {
                board.members.remove(&k);
            }
        }
        board.members.insert(member, Member { metrics, heard: now });
        board.members.retain(|_, m| now.duration_since(m.heard) < FORGET_AFTER);
    }

    /// A liveliness token appeared (`true`) or went (`false`):
    /// `key` is `qmp/<run>/alive/<role>/<id>`.
    pub fn alive(&mut self, key: &str, alive: bool, now: Instant) {
        let Some((run, "alive", role, id)) = qmp_proto::keys::split_role_key(key) else {
            return;
        };
        let board = self.run_mut(run, now);
        let member = (role.to_string(), id.to_string());
        if alive {
            if board.alive.len() < MAX_MEMBERS {
                board.alive.insert(member);
            }
        } else {
            board.alive.remove(&member);
        }
    }

    /// The learner's answer to a progress query.
    pub fn progress(&mut self, run: &str, reply: &ProgressReply, now: Instant) {
        let board = self.run_mut(run, now);
        board.task.clone_from(&reply.task);
        board.method = reply.method.to_string();
        for row in &reply.rows {
            board.add_point(row);
        }
    }

    /// The runs heard of, the most recent first, as the page lists them.
    pub fn runs_json(&self, now: Instant) -> Value {
        let mut runs: Vec<(&String, &RunBoard)> = self.runs.iter().collect();
        runs.sort_by_key(|(_, r)| std::cmp::Reverse(r.heard));
        Value::Array(
            runs.into_iter()
                .map(|(id, r)| {
                    json!({
                        "run": id,
                        "task": r.task,
                        "method": r.method,
                        "cycle": r.learner_cycle().max(r.last_cycle()),
                        "heard_s_ago": round(now.duration_since(r.heard).as_secs_f64(), 1),
                    })
                })
                .collect(),
        )
    }

    /// Everything the page shows of `run` but its charts; `None` if unheard of.
    pub fn state_json(&self, run: &str, now: Instant) -> Option<Value> {
        let r = self.runs.get(run)?;
        let age = |m: &Member| round(now.duration_since(m.heard).as_secs_f64(), 1);
        let alive_ids = |role: &str| -> Vec<&str> {
            r.alive
                .iter()
                .filter(|(ro, _)| ro == role)
                .map(|(_, id)| id.as_str())
                .collect()
        };
        let of_role = |role: &'static str| r.members.iter().filter(move |((ro, _), _)| ro == role);
        let entry = |((role, id), m): (&(String, String), &Member)| {
            let mut v = m.metrics.clone();
            v.insert("id".into(), json!(id));
            v.insert("alive".into(), json!(r.alive.contains(&(role.clone(), id.clone()))));
            v.insert("heard_s_ago".into(), json!(age(m)));
            Value::Object(v)
        };
        // The learner heard of most recently.
        let learner = of_role("learner").max_by_key(|(_, m)| m.heard).map(entry);
        let actors: Vec<Value> = of_role("actor").map(entry).collect();
        let servers: Vec<Value> = of_role("primitive-server").map(entry).collect();
        let live = |a: &&Value| a["alive"] == json!(true);
        let total = |k: &str| actors.iter().filter(live).filter_map(|a| a[k].as_f64()).sum::<f64>();
        let mut refused: Vec<Value> = Vec::new();
        for ((role, id), m) in &r.members {
            if let Some(Value::Object(bad)) = m.metrics.get("bad_messages") {
                for (what, n) in bad {
                    refused.push(json!({"by": format!("{role} {id}"), "what": what, "count": n}));
                }
            }
        }
        for (what, n) in &r.refused {
            refused.push(json!({"by": "tap", "what": what, "count": n}));
        }
        let last = r.points.values().next_back();
        Some(json!({
            "run": run,
            "task": r.task,
            "method": r.method,
            "cycle": r.learner_cycle().max(r.last_cycle()),
            "points": r.points.len(),
            "last_point": last.map(|p| json!({"cycle": p.cycle, "success": p.success})),
            "learner": learner,
            "actors": actors,
            "actors_env_steps_per_s": round(total("env_steps_per_s"), 0),
            "servers": servers,
            "alive": {
                "learner": alive_ids("learner"),
                "actor": alive_ids("actor"),
                "primitive-server": alive_ids("primitive-server"),
            },
            "refused": refused,
        }))
    }
}

fn round(v: f64, digits: i32) -> f64 {
    let f = 10f64.powi(digits);
    (v * f).round() / f
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(cycle: u64, success: f64) -> ProgressRow {
        ProgressRow {
            cycle,
            episodes: 0,
            env_steps: 0,
            success_rate: success,
            q_loss: 0.0,
            pi_loss: 0.0,
            mean_q: 0.0,
            seconds: 0.0,
            shares: vec![("actor".into(), 0.7), ("reach/goal".into(), 0.3)],
            goal_distance: None,
        }
    }

    fn reply(rows: impl IntoIterator<Item = u64>) -> ProgressReply {
        ProgressReply {
            task: "reach".into(),
            method: qmp_proto::Method::Qmp,
            rows: rows.into_iter().map(|c| row(c, c as f64 / 1e4)).collect(),
        }
    }

    #[test]
    fn metrics_fill_the_state_and_bad_ones_are_counted_not_kept() {
        let (mut b, now) = (Board::default(), Instant::now());
        let learner = br#"{"cycle":3,"success_rate":0.5,"env_steps_per_s":900,"updates_per_s":50,"bad_messages":{"episodes/decode":2}}"#;
        b.metrics("qmp/r/metrics/learner/l", learner, now);
        b.metrics(
            "qmp/r/metrics/actor/a1",
            br#"{"env_steps_per_s":400,"published":9}"#,
            now,
        );
        b.metrics(
            "qmp/r/metrics/actor/a2",
            br#"{"env_steps_per_s":500,"published":4}"#,
            now,
        );
        b.alive("qmp/r/alive/actor/a1", true, now);
        b.alive("qmp/r/alive/actor/a2", true, now);
        b.alive("qmp/r/alive/actor/a2", false, now);
        b.metrics("qmp/r/metrics/actor/a3", b"\xff not json", now);
        b.metrics("qmp/r/metrics/actor/a3", br#"{"published":1}"#, now);
        b.metrics("qmp/r/metrics/actor/a3", br#"[1,2]"#, now);
        b.metrics("qmp/r/metrics", b"{}", now);
        b.progress("r", &reply([1, 2, 3]), now);

        let s = b.state_json("r", now).unwrap();
        assert_eq!(
            (s["task"].as_str(), s["method"].as_str(), s["cycle"].as_u64()),
            (Some("reach"), Some("qmp"), Some(3))
        );
        assert_eq!(s["points"], 3);
        assert_eq!(s["learner"]["success_rate"], 0.5);
        let ids: Vec<&str> = s["actors"]
            .as_array()
            .unwrap()
            .iter()
            .map(|a| a["id"].as_str().unwrap())
            .collect();
        assert_eq!(ids, ["a1", "a2"]);
        assert_eq!(s["alive"]["actor"], json!(["a1"]));
        // Only live actors count in the total.
        assert_eq!(s["actors_env_steps_per_s"], 400.0);
        let refused: BTreeMap<String, u64> = s["refused"]
            .as_array()
            .unwrap()
            .iter()
            .map(|r| {
                (
                    format!("{}: {}", r["by"].as_str().unwrap(), r["what"].as_str().unwrap()),
                    r["count"].as_u64().unwrap(),
                )
            })
            .collect();
        assert_eq!(refused["learner l: episodes/decode"], 2);
        assert_eq!(refused["tap: not a JSON object"], 2);
        assert_eq!(refused["tap: actor metrics without a number `env_steps_per_s`"], 1);
        assert_eq!(b.bad_keys, 1);
        assert!(b.state_json("other", now).is_none());
    }

    #[test]
    fn a_long_run_keeps_a_bounded_curve_over_its_whole_span() {
        let (mut b, now) = (Board::default(), Instant::now());
        for chunk in (1..=10_000u64).collect::<Vec<_>>().chunks(100) {
            b.progress("long", &reply(chunk.iter().copied()), now);
            assert!(b.run("long").unwrap().points().count() <= MAX_POINTS);
        }
        let r = b.run("long").unwrap();
        let cycles: Vec<u64> = r.points().map(|p| p.cycle).collect();
        assert!(cycles.len() > MAX_POINTS / 2, "{}", cycles.len());
        assert!(
            cycles[0] <= 8 && *cycles.last().unwrap() >= 9_990,
            "{:?}..",
            &cycles[..3]
        );
        assert!(cycles.windows(2).all(|w| w[1] - w[0] == r.stride));
    }

    #[test]
    fn runs_and_members_are_bounded() {
        let mut b = Board::default();
        let t0 = Instant::now();
        for i in 0..(MAX_RUNS + 10) {
            let now = t0 + Duration::from_millis(i as u64);
            b.metrics(
                &format!("qmp/run{i}/metrics/actor/a"),
                br#"{"env_steps_per_s":1,"published":1}"#,
                now,
            );
        }
        assert_eq!(b.runs.len(), MAX_RUNS);
        assert!(b.run("run0").is_none() && b.run(&format!("run{}", MAX_RUNS + 9)).is_some());
        for i in 0..(MAX_MEMBERS + 50) {
            let now = t0 + Duration::from_millis(i as u64);
            b.metrics(
                &format!("qmp/big/metrics/actor/a{i}"),
                br#"{"env_steps_per_s":1,"published":1}"#,
                now,
            );
            b.alive(&format!("qmp/big/alive/actor/a{i}"), true, now);
        }
        let r = b.run("big").unwrap();
        assert_eq!((r.members.len(), r.alive.len()), (MAX_MEMBERS, MAX_MEMBERS));
        // Not heard of for FORGET_AFTER: forgotten at the next message.
        b.metrics(
            "qmp/big/metrics/actor/late",
            br#"{"env_steps_per_s":1,"published":1}"#,
            t0 + FORGET_AFTER * 2,
        );
        assert_eq!(b.run("big").unwrap().members.len(), 1);
    }
}
