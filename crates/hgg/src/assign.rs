//! Minimum-cost assignment of rows to distinct columns (rectangular, rows <= cols).
//!
//! HGG matches each target pair (row) to one replayed trajectory (column) so
//! that the summed cost is minimal. The authors solve it as a min-cost flow
//! (`learner/cost_flow.c` in Stilwell-Git/Hindsight-Goal-Generation); a
//! bipartite matching with unit capacities is exactly an assignment problem,
//! solved here by the shortest-augmenting-path Hungarian method with
//! potentials in O(rows² · cols).

use std::fmt;

/// The optimal matching: row `r` gets column `col_of_row[r]`, all distinct.
#[derive(Debug, Clone, PartialEq)]
pub struct Assignment {
    /// Column chosen for each row.
    pub col_of_row: Vec<usize>,
    /// Sum of the chosen costs.
    pub total: f64,
}

/// Why a cost matrix cannot be assigned.
#[derive(Debug, Clone, PartialEq)]
pub enum AssignError {
    /// More rows than columns: some row would get no column.
    TooManyRows {
        /// Rows asked for.
        rows: usize,
        /// Columns available.
        cols: usize,
    },
    /// `costs` does not hold `rows * cols` values.
    Shape {
        /// Values given.
        len: usize,
        /// Rows asked for.
        rows: usize,
        /// Columns asked for.
        cols: usize,
    },
    /// A cost is NaN or infinite.
    NonFinite {
        /// Row of the bad cost.
        row: usize,
        /// Column of the bad cost.
        col: usize,
        /// The value.
        value: f64,
    },
}

impl fmt::Display for AssignError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::TooManyRows { rows, cols } => write!(
                f,
                "{rows} rows but only {cols} columns: every row needs its own column; \
                 transpose the problem or add columns"
            ),
            Self::Shape { len, rows, cols } => write!(
                f,
                "{len} costs for a {rows} x {cols} matrix: give rows * cols values, row after row"
            ),
            Self::NonFinite { row, col, value } => write!(
                f,
                "cost at row {row}, column {col} is {value}: replace forbidden pairs by a large \
                 finite cost"
            ),
        }
    }
}

impl std::error::Error for AssignError {}

/// Assigns each of `rows` rows a distinct one of `cols` columns with minimal
/// total cost. `costs` holds the matrix row after row (`costs[r * cols + c]`).
/// Ties are broken deterministically (same input, same answer).
pub fn assign(costs: &[f64], rows: usize, cols: usize) -> Result<Assignment, AssignError> {
    check(costs, rows, cols)?;
    let cost = |r: usize, c: usize| costs[(r - 1) * cols + (c - 1)];

    // Index 0 is a virtual column (and row) that starts each augmenting
    // search; rows and columns proper are 1-based. `row_of[c]` is 0 while
    // column c is free. The potentials keep every reduced cost
    // cost - row_pot - col_pot non-negative, so each search is a Dijkstra.
    let mut row_pot = vec![0.0f64; rows + 1];
    let mut col_pot = vec![0.0f64; cols + 1];
    let mut row_of = vec![0usize; cols + 1];
    let mut came_from = vec![0usize; cols + 1];
    let mut slack = vec![0.0f64; cols + 1];
    let mut done = vec![false; cols + 1];

    for r in 1..=rows {
        row_of[0] = r;
        let mut col = 0;
        slack.fill(f64::INFINITY);
        done.fill(false);
        // Grow a tree of tight edges until it reaches a free column.
        loop {
            done[col] = true;
            let r0 = row_of[col];
            let mut delta = f64::INFINITY;
            let mut next = 0;
            for c in 1..=cols {
                if done[c] {
                    continue;
                }
                let reduced = cost(r0, c) - row_pot[r0] - col_pot[c];
                if reduced < slack[c] {
                    slack[c] = reduced;
                    came_from[c] = col;
                }
                if slack[c] < delta {
                    delta = slack[c];
                    next = c;
                }
            }
            for c in 0..=cols {
                if done[c] {
                    row_pot[row_of[c]] += delta;
                    col_pot[c] -= delta;
                } else {
                    slack[c] -= delta;
                }
            }
            col = next;
            if row_of[col] == 0 {
                break;
            }
        }
        // Flip the path: each column on it takes the row of its predecessor.
        while col != 0 {
            let prev = came_from[col];
            row_of[col] = row_of[prev];
            col = prev;
        }
    }

    let mut col_of_row = vec![0usize; rows];
    for c in 1..=cols {
        if row_of[c] != 0 {
            col_of_row[row_of[c] - 1] = c - 1;
        }
    }
    let total = col_of_row.iter().enumerate().map(|(r, &c)| costs[r * cols + c]).sum();
    Ok(Assignment { col_of_row, total })
}

/// Refuses a matrix [`assign`] cannot solve: more rows than columns, a
/// length that is not `rows * cols`, a cost that is not finite.
fn check(costs: &[f64], rows: usize, cols: usize) -> Result<(), AssignError> {
    if rows > cols {
        return Err(AssignError::TooManyRows { rows, cols });
    }
    if rows.checked_mul(cols) != Some(costs.len()) {
        return Err(AssignError::Shape {
            len: costs.len(),
            rows,
            cols,
        });
    }
    match costs.iter().position(|c| !c.is_finite()) {
        Some(k) => Err(AssignError::NonFinite {
            row: k / cols,
            col: k % cols,
            value: costs[k],
        }),
        None => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::test_rng::{Rng, brute_force};

    fn check_valid(a: &Assignment, costs: &[f64], rows: usize, cols: usize) {
        assert_eq!(a.col_of_row.len(), rows);
        let mut seen = vec![false; cols];
        for &c in &a.col_of_row {
            assert!(c < cols);
            assert!(!seen[c], "column {c} used twice");
            seen[c] = true;
        }
        let total: f64 = a.col_of_row.iter().enumerate().map(|(r, &c)| costs[r * cols + c]).sum();
        assert_eq!(total, a.total);
    }

    #[test]
    fn matches_brute_force_on_random_small_cases() {
        let mut rng = Rng(7);
        for case in 0..3000 {
            let rows = 1 + rng.below(6) as usize;
            let cols = rows + rng.below((8 - rows) as u64) as usize;
            // Alternate continuous costs (with negatives) and a few small
            // integers, which make ties common.
            let costs: Vec<f64> = (0..rows * cols)
                .map(|_| match case % 3 {
                    0 => rng.unit() * 20.0 - 10.0,
                    1 => rng.below(3) as f64 - 1.0,
                    _ => 5.0,
                })
                .collect();
            let a = assign(&costs, rows, cols).unwrap();
            check_valid(&a, &costs, rows, cols);
            let best = brute_force(&costs, rows, cols);
            assert!((a.total - best).abs() < 1e-9, "case {case}: {} vs {best}", a.total);
        }
    }

    #[test]
    fn empty_and_single() {
        let a = assign(&[], 0, 0).unwrap();
        assert!(a.col_of_row.is_empty());
        assert_eq!(a.total, 0.0);
        assert_eq!(assign(&[], 0, 5).unwrap().col_of_row, Vec::<usize>::new());
        let a = assign(&[-2.5], 1, 1).unwrap();
        assert_eq!(a.col_of_row, vec![0]);
        assert_eq!(a.total, -2.5);
    }

    #[test]
    fn picks_the_cheap_column_of_a_wide_row() {
        let a = assign(&[4.0, 1.0, 3.0, 0.5, 2.0], 1, 5).unwrap();
        assert_eq!(a.col_of_row, vec![3]);
    }

    #[test]
    fn rejects_bad_input() {
        assert_eq!(
            assign(&[0.0; 6], 3, 2),
            Err(AssignError::TooManyRows { rows: 3, cols: 2 })
        );
        assert_eq!(
            assign(&[0.0; 5], 2, 3),
            Err(AssignError::Shape {
                len: 5,
                rows: 2,
                cols: 3
            })
        );
        let mut costs = vec![0.0; 6];
        costs[4] = f64::NAN;
        assert!(matches!(
            assign(&costs, 2, 3),
            Err(AssignError::NonFinite { row: 1, col: 1, .. })
        ));
        costs[4] = f64::INFINITY;
        let err = assign(&costs, 2, 3).unwrap_err();
        assert!(err.to_string().contains("row 1, column 1"));
    }

    #[test]
    fn large_case_uses_each_column_at_most_once() {
        let mut rng = Rng(11);
        let (rows, cols) = (50, 1000);
        let costs: Vec<f64> = (0..rows * cols).map(|_| rng.unit()).collect();
        let a = assign(&costs, rows, cols).unwrap();
        check_valid(&a, &costs, rows, cols);
        // Never worse than taking each row's best column greedily in turn.
        let mut used = vec![false; cols];
        let mut greedy = 0.0;
        for r in 0..rows {
            let (c, v) = (0..cols)
                .filter(|&c| !used[c])
                .map(|c| (c, costs[r * cols + c]))
                .min_by(|a, b| a.1.total_cmp(&b.1))
                .unwrap();
            used[c] = true;
            greedy += v;
        }
        assert!(a.total <= greedy + 1e-12);
    }

    #[test]
    fn duplicated_columns_serve_several_rows() {
        // Two identical good columns, one bad: both rows get a good one.
        let costs = [0.0, 0.0, 9.0, 0.0, 0.0, 9.0];
        let a = assign(&costs, 2, 3).unwrap();
        assert_eq!(a.total, 0.0);
    }

    /// Release-mode timing of the size HGG needs once per cycle:
    /// `cargo test --release -p qmp-hgg -- --ignored --nocapture`.
    #[test]
    #[ignore]
    fn timing_50_by_1000() {
        let mut rng = Rng(3);
        let (rows, cols) = (50, 1000);
        let costs: Vec<f64> = (0..rows * cols).map(|_| rng.unit() * 2.0).collect();
        let runs = 20;
        let start = std::time::Instant::now();
        for _ in 0..runs {
            std::hint::black_box(assign(&costs, rows, cols).unwrap());
        }
        let each = start.elapsed() / runs;
        println!("assign {rows} x {cols}: {each:?} per call");
    }
}
