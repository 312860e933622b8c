//! The progress table of a run (`progress.csv`): one row per training
//! cycle, then one `share_<name>` column per source of executed actions,
//! then, for HGG runs, `goal_distance`.

use std::path::Path;
use std::str::FromStr;

use qmp_proto::ProgressRow;

use crate::{Error, Result, io_error, write_atomic};

/// The columns every progress table has, in this order; share columns follow.
const COLUMNS: [&str; 8] = [
    "cycle",
    "episodes",
    "env_steps",
    "success_rate",
    "q_loss",
    "pi_loss",
    "mean_q",
    "seconds",
];

/// Prefix of a share column's name; the source's name follows it.
const SHARE_PREFIX: &str = "share_";

/// The optional last column: HGG's mean distance of generated to target goals.
const GOAL_DISTANCE: &str = "goal_distance";

/// The cells of `row` under a header with share columns `names`. The
/// formats are those of every committed table, which are compared digit
/// for digit: keep them.
fn cells(row: &ProgressRow, names: &[&str], goal_distance: bool) -> Vec<String> {
    let mut cells = vec![
        row.cycle.to_string(),
        row.episodes.to_string(),
        row.env_steps.to_string(),
        format!("{:.4}", row.success_rate),
        format!("{:.6}", row.q_loss),
        format!("{:.6}", row.pi_loss),
        format!("{:.4}", row.mean_q),
        format!("{:.3}", row.seconds),
    ];
    for name in names {
        let share = row.shares.iter().find(|(k, _)| k == name).map_or(0.0, |(_, v)| *v);
        cells.push(format!("{share:.4}"));
    }
    if goal_distance {
        cells.push(row.goal_distance.map_or(String::new(), |d| format!("{d:.4}")));
    }
    cells
}

/// Source names over all rows, in the order first seen.
fn share_names(rows: &[ProgressRow]) -> Vec<&str> {
    let mut names: Vec<&str> = Vec::new();
    for (name, _) in rows.iter().flat_map(|r| &r.shares) {
        if !names.contains(&name.as_str()) {
            names.push(name);
        }
    }
    names
}

/// Writes the progress table to `path` (atomically): the fixed columns,
/// then `share_<name>` for every source any row names, in the order first
/// seen (a row without a source gets 0 there), then `goal_distance` if any
/// row has one (empty where a row has none).
pub fn write_progress(path: &Path, rows: &[ProgressRow]) -> Result<()> {
    let names = share_names(rows);
    let goal_distance = rows.iter().any(|r| r.goal_distance.is_some());
    let bad = |e: csv::Error| Error::Bad {
        path: path.to_path_buf(),
        reason: e.to_string(),
    };
    let mut out = csv::WriterBuilder::new()
        .terminator(csv::Terminator::Any(b'\n'))
        .from_writer(Vec::new());
    let shares = names.iter().map(|n| format!("{SHARE_PREFIX}{n}"));
    let last = goal_distance.then(|| GOAL_DISTANCE.to_string());
    let header: Vec<String> = COLUMNS
        .iter()
        .map(|c| c.to_string())
        .chain(shares)
        .chain(last)
        .collect();
    out.write_record(&header).map_err(bad)?;
    for row in rows {
        out.write_record(cells(row, &names, goal_distance)).map_err(bad)?;
    }
    let bytes = out.into_inner().map_err(|e| Error::Bad {
        path: path.to_path_buf(),
        reason: e.to_string(),
    })?;
    write_atomic(path, &bytes)
}

/// Where each column of a table is.
struct Columns {
    /// Index of each of [`COLUMNS`].
    fixed: [usize; COLUMNS.len()],
    /// Index and source name of each share column.
    shares: Vec<(usize, String)>,
    /// Index of the `goal_distance` column, if the table has one.
    goal_distance: Option<usize>,
}

impl Columns {
    fn find(header: &csv::StringRecord, path: &Path) -> Result<Columns> {
        let mut fixed = [0; COLUMNS.len()];
        for (slot, name) in fixed.iter_mut().zip(COLUMNS) {
            *slot = header.iter().position(|h| h == name).ok_or_else(|| Error::Cell {
                path: path.to_path_buf(),
                line: 1,
                column: name.to_string(),
                reason: "no such column in the header; is this a progress table?".into(),
            })?;
        }
        let shares = header.iter().enumerate();
        let shares = shares.filter_map(|(i, h)| h.strip_prefix(SHARE_PREFIX).map(|n| (i, n.to_string())));
        Ok(Columns {
            fixed,
            shares: shares.collect(),
            goal_distance: header.iter().position(|h| h == GOAL_DISTANCE),
        })
    }

    fn row(&self, record: &csv::StringRecord, path: &Path) -> Result<ProgressRow> {
        let line = record.position().map_or(0, |p| p.line());
        let cell = |index: usize, column: String| Cell {
            text: record.get(index).unwrap_or_default(),
            path,
            line,
            column,
        };
        let fixed = |k: usize| cell(self.fixed[k], COLUMNS[k].to_string());
        let shares = self
            .shares
            .iter()
            .map(|(i, name)| Ok((name.clone(), cell(*i, format!("{SHARE_PREFIX}{name}")).parse()?)));
        Ok(ProgressRow {
            cycle: fixed(0).parse()?,
            episodes: fixed(1).parse()?,
            env_steps: fixed(2).parse()?,
            success_rate: fixed(3).parse()?,
            q_loss: fixed(4).parse()?,
            pi_loss: fixed(5).parse()?,
            mean_q: fixed(6).parse()?,
            seconds: fixed(7).parse()?,
            shares: shares.collect::<Result<_>>()?,
            goal_distance: match self.goal_distance.map(|i| cell(i, GOAL_DISTANCE.to_string())) {
                Some(c) if !c.text.is_empty() => Some(c.parse()?),
                _ => None,
            },
        })
    }
}

/// One cell of a table and where it is, for the error that names it.
struct Cell<'a> {
    text: &'a str,
    path: &'a Path,
    line: u64,
    column: String,
}

impl Cell<'_> {
    fn parse<T: FromStr>(&self) -> Result<T> {
        self.text.parse().map_err(|_| Error::Cell {
            path: self.path.to_path_buf(),
            line: self.line,
            column: self.column.clone(),
            reason: format!("{:?} is not a number ({})", self.text, std::any::type_name::<T>()),
        })
    }
}

/// Reads a progress table. Unknown columns are ignored and share columns
/// are optional; every row gets every share column the table has (0 where
/// [`write_progress`] filled in for a source that row did not name).
pub fn read_progress(path: &Path) -> Result<Vec<ProgressRow>> {
    let bytes = std::fs::read(path).map_err(io_error(path))?;
    let bad = |e: csv::Error| Error::Bad {
        path: path.to_path_buf(),
        reason: e.to_string(),
    };
    let mut table = csv::Reader::from_reader(bytes.as_slice());
    let columns = Columns::find(table.headers().map_err(bad)?, path)?;
    table
        .records()
        .map(|record| columns.row(&record.map_err(bad)?, path))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn temp(name: &str) -> std::path::PathBuf {
        std::env::temp_dir().join(format!("qmp-report-table-{name}-{}", std::process::id()))
    }

    fn row(cycle: u64, shares: &[(&str, f64)]) -> ProgressRow {
        ProgressRow {
            cycle,
            episodes: 100 + cycle,
            env_steps: 5000 * cycle,
            success_rate: 0.07,
            q_loss: 0.062_605_1,
            pi_loss: 1.803_292_9,
            mean_q: -1.749_44,
            seconds: 7.283_4,
            shares: shares.iter().map(|(n, v)| (n.to_string(), *v)).collect(),
            goal_distance: None,
        }
    }

    #[test]
    fn numbers_keep_their_formats_and_missing_shares_are_zero() {
        let path = temp("format").join("progress.csv");
        let rows = [
            row(1, &[("reach/goal", 0.096), ("actor", 0.5)]),
            row(2, &[("random", 0.25)]),
        ];
        write_progress(&path, &rows).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        let want = "cycle,episodes,env_steps,success_rate,q_loss,pi_loss,mean_q,seconds,\
                    share_reach/goal,share_actor,share_random\n\
                    1,101,5000,0.0700,0.062605,1.803293,-1.7494,7.283,0.0960,0.5000,0.0000\n\
                    2,102,10000,0.0700,0.062605,1.803293,-1.7494,7.283,0.0000,0.0000,0.2500\n";
        assert_eq!(text, want);
        std::fs::remove_dir_all(path.parent().unwrap()).unwrap();
    }

    #[test]
    fn goal_distances_round_trip_and_are_empty_where_a_row_has_none() {
        let path = temp("goal-distance").join("progress.csv");
        let mut rows = [row(1, &[("actor", 1.0)]), row(2, &[("actor", 1.0)])];
        rows[1].goal_distance = Some(0.1234);
        write_progress(&path, &rows).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        assert!(
            text.lines().next().unwrap().ends_with(",share_actor,goal_distance"),
            "{text}"
        );
        assert!(text.lines().nth(1).unwrap().ends_with(",1.0000,"), "{text}");
        let back = read_progress(&path).unwrap();
        assert_eq!(back[0].goal_distance, None);
        assert_eq!(back[1].goal_distance, Some(0.1234));
        std::fs::remove_dir_all(path.parent().unwrap()).unwrap();
    }

    #[test]
    fn rows_round_trip_with_different_share_sets() {
        let path = temp("round").join("progress.csv");
        let rows = [row(1, &[("a", 0.25), ("b", 0.75)]), row(2, &[("b", 0.5), ("c", 0.5)])];
        write_progress(&path, &rows).unwrap();
        let back = read_progress(&path).unwrap();
        let shares: Vec<Vec<(String, f64)>> = back.iter().map(|r| r.shares.clone()).collect();
        let named = |v: [(&str, f64); 3]| v.map(|(n, x)| (n.to_string(), x)).to_vec();
        assert_eq!(
            shares,
            [
                named([("a", 0.25), ("b", 0.75), ("c", 0.0)]),
                named([("a", 0.0), ("b", 0.5), ("c", 0.5)])
            ]
        );
        let rounded = |r: &ProgressRow| (r.cycle, r.episodes, r.env_steps, r.success_rate, r.q_loss, r.seconds);
        assert_eq!(rounded(&back[1]), (2, 102, 10000, 0.07, 0.062605, 7.283));
        // Written again, the table is the same file digit for digit.
        let first = std::fs::read(&path).unwrap();
        write_progress(&path, &back).unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), first);
        std::fs::remove_dir_all(path.parent().unwrap()).unwrap();
    }

    /// Lines of committed tables (docs/runs/push-qmp-s104 and
    /// pick-obstacle-curriculum-s1): read and written back unchanged.
    #[test]
    fn committed_tables_are_rewritten_unchanged() {
        let tables = [
            "cycle,episodes,env_steps,success_rate,q_loss,pi_loss,mean_q,seconds,share_reach/goal,share_reach/block,\
             share_reach/block+x,share_actor,share_random\n\
             1,250,12500,0.0700,0.062605,0.936252,-0.9290,6.283,0.0960,0.0024,0.0192,0.4472,0.2972\n\
             2,300,15000,0.0400,0.055320,1.803293,-1.7494,7.375,0.1056,0.0040,0.0240,0.4620,0.2912\n",
            "cycle,episodes,env_steps,success_rate,q_loss,pi_loss,mean_q,seconds\n\
             1,134,16080,0.0000,0.080304,0.887905,-0.8702,3.949\n",
        ];
        let path = temp("committed").join("progress.csv");
        for table in tables {
            write_atomic(&path, table.as_bytes()).unwrap();
            let rows = read_progress(&path).unwrap();
            write_progress(&path, &rows).unwrap();
            assert_eq!(std::fs::read_to_string(&path).unwrap(), table);
        }
        std::fs::remove_dir_all(path.parent().unwrap()).unwrap();
    }

    #[test]
    fn unknown_columns_are_ignored() {
        let path = temp("extra").join("progress.csv");
        let table = "seconds,cycle,episodes,env_steps,success_rate,q_loss,pi_loss,mean_q,note\n\
                     1.5,3,10,20,0.5,0.1,0.2,-0.3,hello\n";
        write_atomic(&path, table.as_bytes()).unwrap();
        let rows = read_progress(&path).unwrap();
        assert_eq!((rows[0].cycle, rows[0].seconds, rows[0].mean_q), (3, 1.5, -0.3));
        assert!(rows[0].shares.is_empty());
        std::fs::remove_dir_all(path.parent().unwrap()).unwrap();
    }

    #[test]
    fn errors_name_the_file_line_and_column() {
        let path = temp("errors").join("progress.csv");
        let header = "cycle,episodes,env_steps,success_rate,q_loss,pi_loss,mean_q,seconds,share_actor";
        let table = format!("{header}\n1,1,1,0.1,0.1,0.1,0.1,0.1,1.0\n2,1,1,abc,0.1,0.1,0.1,0.1,1.0\n");
        write_atomic(&path, table.as_bytes()).unwrap();
        let e = read_progress(&path).unwrap_err().to_string();
        let want = format!("{}, line 3, column success_rate:", path.display());
        assert!(e.starts_with(&want), "{e}");
        assert!(e.contains("\"abc\""), "{e}");
        let table = format!("{header}\n1,1,1,0.1,0.1,0.1,0.1,0.1,x\n");
        write_atomic(&path, table.as_bytes()).unwrap();
        let e = read_progress(&path).unwrap_err().to_string();
        assert!(e.contains("line 2, column share_actor"), "{e}");
        write_atomic(&path, header.replace(",q_loss", "").as_bytes()).unwrap();
        let e = read_progress(&path).unwrap_err().to_string();
        assert!(e.contains("line 1, column q_loss: no such column"), "{e}");
        let e = read_progress(&temp("errors").join("absent.csv")).unwrap_err();
        assert!(matches!(e, Error::Io { .. }), "{e}");
        std::fs::remove_dir_all(path.parent().unwrap()).unwrap();
    }
}
