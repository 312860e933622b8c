//! Whether a message that decoded cleanly fits the run it arrived in.
//!
//! Decoding ([`crate::wire`]) checks that bytes are a well-formed message;
//! this checks that the message makes sense for the run: its task, its
//! widths, its episode length, finite numbers, source ids that name a
//! source. Whatever does not fit is refused at the role's edge, counted in
//! its `bad_messages` under `<topic>/<reason>` ([`Unfit::reason`]), and the
//! role goes on.

use crate::{EpisodeMsg, RunInfo};

/// What a run's messages must look like.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RunShape {
    /// Task name.
    pub task: String,
    /// Observation width.
    pub obs_dim: usize,
    /// Goal width.
    pub goal_dim: usize,
    /// Action width.
    pub action_dim: usize,
    /// Steps in an episode (an episode may end earlier, never later).
    pub max_len: usize,
}

/// Why a message does not fit the run.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum Unfit {
    /// Another task's message.
    #[error("a `{got}` message in a `{want}` run")]
    Task {
        /// The message's task.
        got: String,
        /// The run's.
        want: String,
    },
    /// Widths other than the task's.
    #[error("{what} is {got} wide, the task's is {want}")]
    Widths {
        /// Which width.
        what: &'static str,
        /// The message's.
        got: usize,
        /// The run's.
        want: usize,
    },
    /// An episode longer than the task's, or empty.
    #[error("an episode of {got} steps (the task's have 1 to {max})")]
    Length {
        /// Its steps.
        got: usize,
        /// The task's.
        max: usize,
    },
    /// NaN or infinity.
    #[error("{0} holds NaN or infinity")]
    NotFinite(&'static str),
    /// A source id without a name, or arrays that disagree.
    #[error("{0}")]
    Malformed(String),
    /// Weights from a learner the actor has not adopted.
    #[error("{0}")]
    Foreign(String),
}

impl Unfit {
    /// The short reason counted in `bad_messages` (`<topic>/<reason>`).
    pub fn reason(&self) -> &'static str {
        match self {
            Unfit::Task { .. } => "wrong_task",
            Unfit::Widths { .. } => "wrong_widths",
            Unfit::Length { .. } => "wrong_length",
            Unfit::NotFinite(_) => "not_finite",
            Unfit::Malformed(_) => "unfit",
            Unfit::Foreign(_) => "foreign_learner",
        }
    }
}

/// `Err(Unfit::NotFinite(what))` unless every value is finite.
pub fn finite(values: &[f32], what: &'static str) -> Result<(), Unfit> {
    if values.iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(Unfit::NotFinite(what))
    }
}

impl RunShape {
    /// Whether an episode message fits the run.
    pub fn episode(&self, m: &EpisodeMsg) -> Result<(), Unfit> {
        if m.task != self.task {
            return Err(Unfit::Task {
                got: m.task.clone(),
                want: self.task.clone(),
            });
        }
        let e = &m.episode;
        for (what, got, want) in [
            ("the observation", e.obs_dim, self.obs_dim),
            ("the goal", e.goal_dim, self.goal_dim),
            ("the action", e.action_dim, self.action_dim),
        ] {
            if got != want {
                return Err(Unfit::Widths { what, got, want });
            }
        }
        if e.len == 0 || e.len > self.max_len {
            return Err(Unfit::Length {
                got: e.len,
                max: self.max_len,
            });
        }
        if !e.is_consistent() {
            return Err(Unfit::Malformed("episode arrays disagree with its widths".into()));
        }
        finite(&e.obs, "the observations")?;
        finite(&e.achieved, "the achieved goals")?;
        finite(&e.goal, "the goal")?;
        finite(&e.actions, "the actions")?;
        if e.actions.iter().any(|a| a.abs() > 1.0) {
            return Err(Unfit::Malformed("actions outside [-1, 1]".into()));
        }
        if let Some(s) = e.sources.iter().find(|&&s| s as usize >= m.source_names.len()) {
            return Err(Unfit::Malformed(format!(
                "source id {s} of {} named sources",
                m.source_names.len()
            )));
        }
        Ok(())
    }

    /// Whether a run description names this run's task.
    pub fn run_info(&self, info: &RunInfo) -> Result<(), Unfit> {
        if info.task != self.task {
            return Err(Unfit::Task {
                got: info.task.clone(),
                want: self.task.clone(),
            });
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Episode;

    fn shape() -> RunShape {
        RunShape {
            task: "reach".into(),
            obs_dim: 2,
            goal_dim: 1,
            action_dim: 1,
            max_len: 3,
        }
    }

    fn msg() -> EpisodeMsg {
        EpisodeMsg {
            task: "reach".into(),
            actor: "a".into(),
            incarnation: 1,
            seq: 0,
            policy_version: 0,
            source_names: vec!["actor".into()],
            episode: Episode {
                obs_dim: 2,
                goal_dim: 1,
                action_dim: 1,
                len: 2,
                obs: vec![0.0; 6],
                achieved: vec![0.0; 3],
                goal: vec![0.5],
                actions: vec![0.1, -0.2],
                sources: vec![0, 0],
                success: false,
            },
        }
    }

    #[test]
    fn a_fitting_episode_passes_and_each_misfit_has_its_reason() {
        let s = shape();
        assert_eq!(s.episode(&msg()), Ok(()));
        type Spoil = Box<dyn Fn(&mut EpisodeMsg)>;
        let cases: Vec<(&str, Spoil)> = vec![
            ("wrong_task", Box::new(|m| m.task = "push".into())),
            ("wrong_widths", Box::new(|m| m.episode.obs_dim = 3)),
            ("wrong_length", Box::new(|m| m.episode.len = 4)),
            ("wrong_length", Box::new(|m| m.episode.len = 0)),
            ("unfit", Box::new(|m| m.episode.obs.push(0.0))),
            ("not_finite", Box::new(|m| m.episode.obs[3] = f32::NAN)),
            ("not_finite", Box::new(|m| m.episode.goal[0] = f32::INFINITY)),
            ("not_finite", Box::new(|m| m.episode.actions[1] = f32::NAN)),
            ("unfit", Box::new(|m| m.episode.actions[1] = 3.0)),
            ("unfit", Box::new(|m| m.episode.sources[1] = 1)),
        ];
        for (reason, spoil) in cases {
            let mut m = msg();
            spoil(&mut m);
            let err = s.episode(&m).unwrap_err();
            assert_eq!(err.reason(), reason, "{err}");
        }
    }
}
