//! What `qmp train` and `qmp learner` show and write as a run goes: a
//! progress bar, a line per cycle, and after each cycle the run's
//! `progress.csv` and `success.png` (with HGG's goal distance).

use std::path::{Path, PathBuf};

use indicatif::{ProgressBar, ProgressStyle};
use qmp_learner::checkpoint::TrainState;
use qmp_learner::{Observer, Phase};
use qmp_proto::ProgressRow;
use qmp_report::{Chart, Series};

/// Progress bar and per-cycle outputs.
pub struct CliObserver {
    bar: ProgressBar,
    dir: PathBuf,
    last_success: Option<f64>,
}

impl Observer for CliObserver {
    fn episode(&mut self, phase: Phase, done: u64, total: u64) {
        if done == 1 {
            self.bar.set_length(total);
            self.bar.set_position(0);
            match phase {
                Phase::Warmup => self.bar.set_prefix("warm-up"),
                Phase::Cycle(n) => self.bar.set_prefix(format!("cycle {n}")),
            }
        }
        self.bar.set_position(done);
        if let Some(s) = self.last_success {
            self.bar.set_message(format!("success {s:.2}"));
        }
    }

    fn cycle(&mut self, row: &ProgressRow, state: &TrainState) {
        self.last_success = Some(row.success_rate);
        self.say(format!(
            "cycle {:>4}  success {:.3}  q_loss {:.4}  mean_q {:>7.3}  env_steps {:>8}  {:.1} s{}",
            row.cycle,
            row.success_rate,
            row.q_loss,
            row.mean_q,
            row.env_steps,
            row.seconds,
            row.goal_distance
                .map_or(String::new(), |d| format!("  goal distance {d:.3} m"))
        ));
        let table = self.dir.join("progress.csv");
        if let Err(e) = qmp_report::write_progress(&table, &state.progress) {
            self.say(format!("warning: could not write {}: {e}", table.display()));
        }
        if let Err(e) = success_chart(state).write_png(&self.dir.join("success.png")) {
            self.say(format!("warning: could not draw success.png: {e}"));
        }
    }
}

impl CliObserver {
    /// An observer drawing DIR/success.png every cycle.
    pub fn new(dir: &Path) -> CliObserver {
        CliObserver {
            bar: progress(1, "warm-up"),
            dir: dir.to_path_buf(),
            last_success: None,
        }
    }

    /// Removes the progress bar.
    pub fn finish(&self) {
        self.bar.finish_and_clear();
    }

    /// A line above the bar on a terminal; a plain line in logs (the bar is hidden there).
    fn say(&self, line: String) {
        if self.bar.is_hidden() {
            eprintln!("{line}");
        } else {
            self.bar.println(line);
        }
    }
}

/// The run's success per cycle; for HGG runs also the mean distance of the
/// generated goals to their targets, in metres on the same axis.
fn success_chart(state: &TrainState) -> Chart {
    let mut series = vec![Series {
        label: format!("{} seed {}", state.record.method, state.record.seed),
        points: state
            .progress
            .iter()
            .map(|r| (r.cycle as f64, r.success_rate))
            .collect(),
        band: Vec::new(),
    }];
    let distances: Vec<(f64, f64)> = state
        .progress
        .iter()
        .filter_map(|r| Some((r.cycle as f64, r.goal_distance?)))
        .collect();
    if !distances.is_empty() {
        series.push(Series {
            label: "generated goals' distance to the targets (m)".into(),
            points: distances,
            band: Vec::new(),
        });
    }
    Chart {
        title: format!("{} ({}): test success", state.env, state.record.method),
        x_label: "cycle".into(),
        y_label: "success rate".into(),
        series,
        y_range: Some((0.0, 1.0)),
    }
}
/// A progress bar on stderr (hidden when stderr is not a terminal).
pub fn progress(len: u64, what: &str) -> ProgressBar {
    let bar = ProgressBar::new(len);
    bar.set_style(
        ProgressStyle::with_template("{prefix} [{bar:30}] {pos}/{len} {msg} ({elapsed})")
            .expect("valid template")
            .progress_chars("=> "),
    );
    bar.set_prefix(what.to_string());
    bar
}
