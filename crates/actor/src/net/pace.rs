//! The actor's rate limit and its metrics window.

use std::time::{Duration, Instant};

use qmp_proto::LearnerStatus;

/// Waits while the learner is behind, or gone. Between two statuses, this
/// actor's own episodes count as waiting too.
#[derive(Default)]
pub struct Pace {
    status_seen: u64,
    since_status: u64,
    /// Time spent waiting so far.
    pub waited: Duration,
}

impl Pace {
    /// Whether to wait rather than act, given the latest status (and when
    /// it came, and how many came so far).
    pub fn must_wait(&mut self, status: Option<&(LearnerStatus, Instant, u64)>, max_backlog: u64) -> bool {
        if let Some((_, _, n)) = status
            && *n != self.status_seen
        {
            (self.status_seen, self.since_status) = (*n, 0);
        }
        match status {
            None => true,
            Some((s, at, _)) => {
                at.elapsed() > Duration::from_secs(1) || (!s.free_run && s.backlog + self.since_status >= max_backlog)
            }
        }
    }

    /// Counts a published episode against the learner's backlog.
    pub fn published(&mut self) {
        self.since_status += 1;
    }
}

/// Environment steps since the last metrics, and when those were sent.
pub struct Window {
    at: Instant,
    /// Steps in the window.
    pub steps: u64,
}

impl Window {
    /// A window opening now.
    pub fn new() -> Window {
        Window {
            at: Instant::now(),
            steps: 0,
        }
    }

    /// The window's length once it is at least a second, restarting it.
    pub fn close_if_due(&mut self) -> Option<(Duration, u64)> {
        let dt = self.at.elapsed();
        if dt < Duration::from_secs(1) {
            return None;
        }
        let steps = std::mem::take(&mut self.steps);
        self.at = Instant::now();
        Some((dt, steps))
    }
}

impl Default for Window {
    fn default() -> Self {
        Window::new()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn status(backlog: u64, free_run: bool) -> LearnerStatus {
        LearnerStatus {
            version: 0,
            cycle: 0,
            received: 0,
            backlog,
            free_run,
        }
    }

    #[test]
    fn waits_for_a_learner_that_is_behind_or_silent() {
        let mut p = Pace::default();
        assert!(p.must_wait(None, 4), "no status yet");
        let now = Instant::now();
        assert!(!p.must_wait(Some(&(status(2, false), now, 1)), 4));
        p.published();
        p.published();
        assert!(p.must_wait(Some(&(status(2, false), now, 1)), 4), "own episodes count");
        assert!(
            !p.must_wait(Some(&(status(2, false), now, 2)), 4),
            "a new status resets them"
        );
        assert!(
            !p.must_wait(Some(&(status(100, true), now, 3)), 4),
            "free-running learners never hold back"
        );
        let old = now - Duration::from_secs(2);
        assert!(
            p.must_wait(Some(&(status(0, true), old, 3)), 4),
            "a silent learner holds back"
        );
    }
}
