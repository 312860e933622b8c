//! Figures and tables of qmp runs: success-rate charts as PNG ([`Chart`]),
//! the progress table every run writes (`progress.csv`, [`write_progress`],
//! [`read_progress`]), labels for runs taken from their records
//! (`run.json`, [`label`]), and the comparison of several runs as one chart
//! and a markdown table ([`plot_runs`]).
//!
//! What it is not: training or evaluation (`qmp-learner`, `qmp-actor`) or
//! anything on the network (`qmp-node`). It reads and writes files only, and
//! draws with `plotters` and a font embedded in the binary, so a chart looks
//! the same on every machine.

#![forbid(unsafe_code)]
#![warn(missing_docs)]

mod axis;
mod chart;
mod compare;
mod label;
mod table;
mod text;

pub use chart::{Chart, HEIGHT, Series, WIDTH};
pub use compare::plot_runs;
pub use label::{label, manifest_digest};
pub use qmp_proto::ProgressRow;
pub use table::{read_progress, write_progress};

use std::path::{Path, PathBuf};

/// What can go wrong reading or writing a figure or table.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// File system trouble.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file or directory.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// A table cell that is missing or is not a number.
    #[error("{}, line {line}, column {column}: {reason}", path.display())]
    Cell {
        /// The table.
        path: PathBuf,
        /// Line in the file, from 1.
        line: u64,
        /// The column's name.
        column: String,
        /// What is wrong.
        reason: String,
    },
    /// A file that is not what it should be (damaged table, record or configuration).
    #[error("{}: {reason}", path.display())]
    Bad {
        /// The file.
        path: PathBuf,
        /// What is wrong and what to do.
        reason: String,
    },
    /// A run directory without its record.
    #[error(
        "{}: no {} (the run's record). Runs made by `qmp train` or `qmp learner` get one \
         automatically; for committed tables made before records, run \
         `python3 lab/scripts/write_run_records.py`",
        dir.display(),
        qmp_proto::record::RECORD_FILE
    )]
    NoRecord {
        /// The run directory.
        dir: PathBuf,
    },
    /// Drawing failed (the embedded font, or the drawing backend).
    #[error("drawing {}: {reason}", path.display())]
    Draw {
        /// The chart being drawn.
        path: PathBuf,
        /// What failed.
        reason: String,
    },
}

/// Results of this crate.
pub type Result<T, E = Error> = std::result::Result<T, E>;

fn io_error(path: &Path) -> impl FnOnce(std::io::Error) -> Error + '_ {
    move |source| Error::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Writes `bytes` to `path` through a temporary file beside it and a
/// rename, creating missing parent directories: charts and tables are
/// rewritten every cycle while a viewer or a plot may be reading them.
fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(io_error(dir))?;
    }
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = PathBuf::from(tmp);
    std::fs::write(&tmp, bytes).map_err(io_error(&tmp))?;
    std::fs::rename(&tmp, path).map_err(io_error(path))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn atomic_writes_create_directories_and_leave_no_temporary() {
        let dir = std::env::temp_dir().join(format!("qmp-report-atomic-{}", std::process::id()));
        let path = dir.join("a").join("t.csv");
        write_atomic(&path, b"one").unwrap();
        write_atomic(&path, b"two").unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"two");
        assert!(!dir.join("a").join("t.csv.tmp").exists());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
