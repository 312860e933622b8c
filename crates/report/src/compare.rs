//! Several runs side by side: one chart of success rate per cycle, one
//! series per label (the mean over that label's runs, with their min-max
//! band), and a markdown table of when each run first reached 80, 90 and
//! 95% success.

use std::path::{Path, PathBuf};

use crate::{Chart, Result, Series, label, read_progress};

/// The progress table's file name in a run directory.
const PROGRESS_FILE: &str = "progress.csv";

/// (cycle, success rate) points of one run.
type Curve = Vec<(u64, f64)>;

/// Draws `runs` into `out_png` under `title`, grouped by [`label`]
/// (primitives compared with those in `shipped_primitives`), and returns
/// the markdown table of the runs, one line each, for the caller to print.
pub fn plot_runs(runs: &[PathBuf], shipped_primitives: &Path, title: &str, out_png: &Path) -> Result<String> {
    let mut table =
        String::from("| run | method | cycles | first cycle >= 0.80 | >= 0.90 | >= 0.95 | final success |\n");
    table.push_str("|---|---|---|---|---|---|---|\n");
    let mut groups: Vec<(String, Vec<Curve>)> = Vec::new();
    for dir in runs {
        let label = label(dir, shipped_primitives)?;
        let rows = read_progress(&dir.join(PROGRESS_FILE))?;
        let curve: Curve = rows.iter().map(|r| (r.cycle, r.success_rate)).collect();
        table.push_str(&table_line(dir, &label, &curve));
        match groups.iter_mut().find(|(l, _)| *l == label) {
            Some((_, curves)) => curves.push(curve),
            None => groups.push((label, vec![curve])),
        }
    }
    Chart {
        title: title.to_string(),
        x_label: "cycle".into(),
        y_label: "success rate".into(),
        series: groups
            .into_iter()
            .map(|(label, curves)| group_series(&label, &curves))
            .collect(),
        y_range: Some((0.0, 1.0)),
    }
    .write_png(out_png)?;
    Ok(table)
}

/// One run's line of the table.
fn table_line(dir: &Path, label: &str, curve: &Curve) -> String {
    let first = |t: f64| {
        curve
            .iter()
            .find(|p| p.1 >= t)
            .map_or("-".to_string(), |p| p.0.to_string())
    };
    format!(
        "| {} | {label} | {} | {} | {} | {} | {:.2} |\n",
        dir.display(),
        curve.len(),
        first(0.8),
        first(0.9),
        first(0.95),
        curve.last().map_or(0.0, |p| p.1)
    )
}

/// The mean of `curves` per cycle, with their min-max band where more than
/// one run has the cycle. Past the shortest run the curve goes on over the
/// runs that are longer, and the label says where the seed count drops.
fn group_series(label: &str, curves: &[Curve]) -> Series {
    let ends: Vec<u64> = curves.iter().filter_map(|c| c.last().map(|p| p.0)).collect();
    let all_to = ends.iter().copied().min().unwrap_or(0);
    let max_cycle = ends.iter().copied().max().unwrap_or(0);
    let (mut points, mut band) = (Vec::new(), Vec::new());
    for cycle in 1..=max_cycle {
        let vals: Vec<f64> = curves
            .iter()
            .filter_map(|c| c.iter().find(|p| p.0 == cycle).map(|p| p.1))
            .collect();
        if vals.is_empty() || (vals.len() < curves.len() && cycle <= all_to) {
            continue;
        }
        let mean = vals.iter().sum::<f64>() / vals.len() as f64;
        let (lo, hi) = vals
            .iter()
            .fold((f64::MAX, f64::MIN), |(a, b), &v| (a.min(v), b.max(v)));
        points.push((cycle as f64, mean));
        if vals.len() > 1 {
            band.push((cycle as f64, lo, hi));
        }
    }
    let label = match curves.len() {
        1 => format!("{label} (1 seed)"),
        n if all_to < max_cycle => format!("{label} ({n} seeds to cycle {all_to}, fewer after)"),
        n => format!("{label} ({n} seeds)"),
    };
    Series { label, points, band }
}

#[cfg(test)]
mod tests {
    use super::*;
    use qmp_proto::Method;
    use qmp_proto::record::{RECORD_FILE, RunRecord, switch};

    fn run(root: &Path, name: &str, method: Method, success: &[f64]) -> PathBuf {
        let dir = root.join(name);
        std::fs::create_dir_all(&dir).unwrap();
        let record = RunRecord {
            task: "push".into(),
            method,
            seed: 0,
            switch: switch::NONE.into(),
            primitives_dir: "primitives".into(),
            primitives: vec![],
            commits: vec!["abc".into()],
        };
        std::fs::write(dir.join(RECORD_FILE), serde_json::to_string(&record).unwrap()).unwrap();
        // A [physics] table with the floor, the others at their defaults: the
        // default physics (no key would be the original one).
        std::fs::write(
            dir.join("config.toml"),
            "prioritization = \"energy\"\n[physics]\nfloor = true\n",
        )
        .unwrap();
        let rows = success.iter().enumerate().map(|(i, &s)| crate::ProgressRow {
            cycle: i as u64 + 1,
            episodes: 0,
            env_steps: 0,
            success_rate: s,
            q_loss: 0.0,
            pi_loss: 0.0,
            mean_q: 0.0,
            seconds: 0.0,
            shares: vec![],
            goal_distance: None,
        });
        crate::write_progress(&dir.join(PROGRESS_FILE), &rows.collect::<Vec<_>>()).unwrap();
        dir
    }

    #[test]
    fn runs_are_grouped_by_label_and_averaged() {
        let root = std::env::temp_dir().join(format!("qmp-report-compare-{}", std::process::id()));
        let runs = [
            run(&root, "a", Method::Qmp, &[0.2, 0.85, 0.9]),
            run(&root, "b", Method::Her, &[0.1, 0.2]),
            run(&root, "c", Method::Qmp, &[0.4, 0.95]),
        ];
        let out = root.join("plot.png");
        let table = plot_runs(&runs, &root.join("primitives"), "push", &out).unwrap();
        let lines: Vec<&str> = table.lines().collect();
        assert_eq!(lines.len(), 5, "{table}");
        assert_eq!(
            lines[2],
            format!("| {} | QMP-HER | 3 | 2 | 3 | - | 0.90 |", runs[0].display())
        );
        assert_eq!(
            lines[3],
            format!("| {} | HER | 2 | - | - | - | 0.20 |", runs[1].display())
        );
        assert_eq!(
            lines[4],
            format!("| {} | QMP-HER | 2 | 2 | 2 | 2 | 0.95 |", runs[2].display())
        );
        assert!(out.exists());

        let qmp = group_series(
            "QMP-HER",
            &[vec![(1, 0.2), (2, 0.85), (3, 0.9)], vec![(1, 0.4), (2, 0.95)]],
        );
        assert_eq!(qmp.label, "QMP-HER (2 seeds to cycle 2, fewer after)");
        let close = |a: &[(f64, f64)], b: &[(f64, f64)]| {
            a.len() == b.len() && a.iter().zip(b).all(|(p, q)| p.0 == q.0 && (p.1 - q.1).abs() < 1e-12)
        };
        assert!(
            close(&qmp.points, &[(1.0, 0.3), (2.0, 0.9), (3.0, 0.9)]),
            "{:?}",
            qmp.points
        );
        assert_eq!(qmp.band, [(1.0, 0.2, 0.4), (2.0, 0.85, 0.95)]);
        let her = group_series("HER", &[vec![(1, 0.1), (2, 0.2)]]);
        assert_eq!((her.label.as_str(), her.band.len()), ("HER (1 seed)", 0));
        let even = group_series("HER", &[vec![(1, 0.1)], vec![(1, 0.3)]]);
        assert_eq!(even.label, "HER (2 seeds)");
        std::fs::remove_dir_all(&root).unwrap();
    }

    /// Before the shortest run ends, a cycle some run lacks is left out.
    #[test]
    fn cycles_missing_from_a_run_are_skipped_until_it_ends() {
        let s = group_series(
            "x",
            &[vec![(1, 0.0), (3, 1.0)], vec![(1, 0.5), (2, 0.5), (3, 0.5), (4, 0.7)]],
        );
        let cycles: Vec<f64> = s.points.iter().map(|p| p.0).collect();
        assert_eq!(cycles, [1.0, 3.0, 4.0]);
        assert_eq!(s.points[2], (4.0, 0.7));
    }
}
