use super::*;
use crate::graph::{GridDistance, GridSpec, Obstacle};

use crate::test_rng::{Rng, brute_force};

/// Selector without padding, so each trajectory serves at most one target.
fn unpadded(diameter: f32) -> Hgg {
    let params = HggParams {
        pool_size: 0,
        ..HggParams::default()
    };
    Hgg::new(params, Metric::Euclidean, diameter).unwrap()
}

/// A straight trajectory from `from` to `to` in `steps` steps.
fn line(from: [f32; 3], to: [f32; 3], steps: usize) -> Vec<[f32; 3]> {
    (0..=steps)
        .map(|s| {
            let t = s as f32 / steps as f32;
            [0, 1, 2].map(|k| from[k] + t * (to[k] - from[k]))
        })
        .collect()
}

const ORIGIN: [f32; 3] = [0.0; 3];

#[test]
fn picks_the_trajectory_that_got_closer() {
    let target = Target {
        init: ORIGIN,
        goal: [1.0, 0.0, 0.0],
    };
    let short = line(ORIGIN, [0.2, 0.0, 0.0], 4);
    let long = line(ORIGIN, [0.8, 0.0, 0.0], 4);
    let zeros = vec![0.0; 5];
    let cands = [
        Candidate {
            achieved: &short,
            values: &zeros,
        },
        Candidate {
            achieved: &long,
            values: &zeros,
        },
    ];
    for hgg in [
        unpadded(1.0),
        Hgg::new(HggParams::default(), Metric::Euclidean, 1.0).unwrap(),
    ] {
        let sel = hgg.select(&[target], &cands).unwrap();
        let m = sel.choices[0].matched.unwrap();
        assert_eq!((m.trajectory, m.step), (1, 4));
        assert_eq!(sel.choices[0].goal, [0.8, 0.0, 0.0]);
        assert!((sel.mean_distance - 0.2).abs() < 1e-6);
        assert!((m.cost - 0.2).abs() < 1e-6);
    }
}

#[test]
fn a_low_value_outweighs_a_small_gain_in_distance() {
    let target = Target {
        init: ORIGIN,
        goal: [1.0, 0.0, 0.0],
    };
    let far = line(ORIGIN, [0.8, 0.0, 0.0], 4);
    let near = line(ORIGIN, [0.7, 0.0, 0.0], 4);
    let hopeless = vec![-1.0 / (1.0 - 0.98); 5];
    let sure = vec![0.0; 5];
    let hgg = unpadded(1.0);
    // Equal values: the farther-reaching trajectory wins.
    let cands = [
        Candidate {
            achieved: &far,
            values: &sure,
        },
        Candidate {
            achieved: &near,
            values: &sure,
        },
    ];
    assert_eq!(
        hgg.select(&[target], &cands).unwrap().choices[0]
            .matched
            .unwrap()
            .trajectory,
        0
    );
    // Its critic sees no hope: the term adds D / L = 0.2 > 0.1.
    let cands = [
        Candidate {
            achieved: &far,
            values: &hopeless,
        },
        Candidate {
            achieved: &near,
            values: &sure,
        },
    ];
    let m = hgg.select(&[target], &cands).unwrap().choices[0].matched.unwrap();
    assert_eq!(m.trajectory, 1);
    assert!((m.cost - 0.3).abs() < 1e-6);
    // Values below the floor are clipped to it, so the cost stays the same.
    let below = vec![-1e6; 5];
    let cands = [
        Candidate {
            achieved: &far,
            values: &below,
        },
        Candidate {
            achieved: &near,
            values: &sure,
        },
    ];
    let m2 = hgg.select(&[target], &cands).unwrap().choices[0].matched.unwrap();
    assert_eq!(m2, m);
}

#[test]
fn value_picks_the_step_within_a_trajectory() {
    let target = Target {
        init: ORIGIN,
        goal: [1.0, 0.0, 0.0],
    };
    let traj = line(ORIGIN, [0.9, 0.0, 0.0], 9);
    // Confident up to 0.6, hopeless beyond.
    let values: Vec<f32> = (0..10).map(|t| if t <= 6 { 0.0 } else { -50.0 }).collect();
    // D / L = 0.5: reaching 0.9 unsure (0.1 + 0.5) loses to 0.6 sure (0.4).
    let sel = unpadded(2.5).select(
        &[target],
        &[Candidate {
            achieved: &traj,
            values: &values,
        }],
    );
    assert_eq!(sel.unwrap().choices[0].matched.unwrap().step, 6);
}

#[test]
fn initial_state_term_matches_similar_starts() {
    let targets = [
        Target {
            init: [0.0, 0.0, 0.0],
            goal: [0.5, 1.0, 0.0],
        },
        Target {
            init: [1.0, 0.0, 0.0],
            goal: [0.5, 1.0, 0.0],
        },
    ];
    let from_left = line([0.0, 0.0, 0.0], [0.5, 0.5, 0.0], 2);
    let from_right = line([1.0, 0.0, 0.0], [0.5, 0.5, 0.0], 2);
    let zeros = vec![0.0; 3];
    let cands = [
        Candidate {
            achieved: &from_right,
            values: &zeros,
        },
        Candidate {
            achieved: &from_left,
            values: &zeros,
        },
    ];
    let sel = unpadded(1.0).select(&targets, &cands).unwrap();
    assert_eq!(sel.choices[0].matched.unwrap().trajectory, 1);
    assert_eq!(sel.choices[1].matched.unwrap().trajectory, 0);
}

#[test]
fn fewer_trajectories_than_targets() {
    let targets = [
        Target {
            init: ORIGIN,
            goal: [1.0, 0.0, 0.0],
        },
        Target {
            init: ORIGIN,
            goal: [0.0, 1.0, 0.0],
        },
        Target {
            init: ORIGIN,
            goal: [0.0, 0.0, 1.0],
        },
    ];
    let to_x = line(ORIGIN, [0.9, 0.0, 0.0], 3);
    let to_y = line(ORIGIN, [0.0, 0.5, 0.0], 3);
    let zeros = vec![0.0; 4];
    let cands = [
        Candidate {
            achieved: &to_x,
            values: &zeros,
        },
        Candidate {
            achieved: &to_y,
            values: &zeros,
        },
    ];
    // Unpadded: two targets served, the z target keeps its own goal.
    let sel = unpadded(1.0).select(&targets, &cands).unwrap();
    assert_eq!(sel.choices[0].matched.unwrap().trajectory, 0);
    assert_eq!(sel.choices[1].matched.unwrap().trajectory, 1);
    assert_eq!(
        sel.choices[2],
        Choice {
            goal: [0.0, 0.0, 1.0],
            matched: None
        }
    );
    // Padded (the authors' default): every target served, trajectories reused.
    let hgg = Hgg::new(HggParams::default(), Metric::Euclidean, 1.0).unwrap();
    let sel = hgg.select(&targets, &cands).unwrap();
    assert!(sel.choices.iter().all(|c| c.matched.is_some()));
    // No candidates: everyone keeps the desired goal.
    let sel = hgg.select(&targets, &[]).unwrap();
    assert!(
        sel.choices
            .iter()
            .zip(&targets)
            .all(|(c, t)| c.goal == t.goal && c.matched.is_none())
    );
    assert_eq!(sel.mean_distance, 0.0);
    assert_eq!(sel.total_cost, 0.0);
}

#[test]
fn padding_repeats_candidates_up_to_the_pool_size() {
    let targets = [Target {
        init: ORIGIN,
        goal: [1.0, 0.0, 0.0],
    }; 4];
    let good = line(ORIGIN, [0.9, 0.0, 0.0], 3);
    let poor = line(ORIGIN, [0.1, 0.0, 0.0], 3);
    let zeros = vec![0.0; 4];
    let cands = [
        Candidate {
            achieved: &good,
            values: &zeros,
        },
        Candidate {
            achieved: &poor,
            values: &zeros,
        },
    ];
    // Padded to 6 columns: the good trajectory appears 3 times.
    let params = HggParams {
        pool_size: 6,
        ..HggParams::default()
    };
    let sel = Hgg::new(params, Metric::Euclidean, 1.0)
        .unwrap()
        .select(&targets, &cands)
        .unwrap();
    let good_uses = sel
        .choices
        .iter()
        .filter(|c| c.matched.unwrap().trajectory == 0)
        .count();
    assert_eq!(good_uses, 3);
}

#[test]
fn matching_is_one_to_one_without_padding() {
    let mut rng = Rng(5);
    let targets: Vec<Target> = (0..20)
        .map(|_| Target {
            init: rng.point(),
            goal: rng.point(),
        })
        .collect();
    let trajs: Vec<Vec<[f32; 3]>> = (0..30).map(|_| line(rng.point(), rng.point(), 5)).collect();
    let values: Vec<Vec<f32>> = (0..30)
        .map(|_| (0..6).map(|_| -10.0 * rng.unit_f32()).collect())
        .collect();
    let cands: Vec<Candidate> = trajs
        .iter()
        .zip(&values)
        .map(|(a, v)| Candidate { achieved: a, values: v })
        .collect();
    let sel = unpadded(1.5).select(&targets, &cands).unwrap();
    let mut used = [false; 30];
    for c in &sel.choices {
        let m = c.matched.unwrap();
        assert!(!used[m.trajectory]);
        used[m.trajectory] = true;
        assert_eq!(c.goal, trajs[m.trajectory][m.step]);
    }
}

/// The cost formula written out once more, straight from the paper's terms.
fn reference_cost(t: &Target, a: &[[f32; 3]], v: &[f32], p: &HggParams, diameter: f32) -> f64 {
    let best = a
        .iter()
        .zip(v)
        .map(|(&x, &v)| {
            let v = v.clamp(-1.0 / (1.0 - p.gamma), 0.0);
            f64::from(euclidean(x, t.goal) - v / (p.lipschitz / diameter / (1.0 - p.gamma)))
        })
        .fold(f64::INFINITY, f64::min);
    f64::from(p.c * euclidean(a[0], t.init)) + best
}

#[test]
fn equals_brute_force_on_small_random_cases() {
    let mut rng = Rng(9);
    for case in 0..300 {
        let rows = 1 + (rng.next() % 4) as usize;
        let cols = rows + (rng.next() % 3) as usize;
        let targets: Vec<Target> = (0..rows)
            .map(|_| Target {
                init: rng.point(),
                goal: rng.point(),
            })
            .collect();
        let trajs: Vec<Vec<[f32; 3]>> = (0..cols).map(|_| line(rng.point(), rng.point(), 4)).collect();
        let values: Vec<Vec<f32>> = (0..cols)
            .map(|_| (0..5).map(|_| -60.0 * rng.unit_f32()).collect())
            .collect();
        let cands: Vec<Candidate> = trajs
            .iter()
            .zip(&values)
            .map(|(a, v)| Candidate { achieved: a, values: v })
            .collect();
        let hgg = unpadded(1.7);
        let sel = hgg.select(&targets, &cands).unwrap();
        let costs: Vec<f64> = targets
            .iter()
            .flat_map(|t| {
                trajs
                    .iter()
                    .zip(&values)
                    .map(|(a, v)| reference_cost(t, a, v, hgg.params(), 1.7))
            })
            .collect();
        let best = brute_force(&costs, rows, cols);
        assert!(
            (sel.total_cost - best).abs() < 1e-4,
            "case {case}: {} vs {best}",
            sel.total_cost
        );
        for (t, c) in targets.iter().zip(&sel.choices) {
            let m = c.matched.unwrap();
            let reference = reference_cost(t, &trajs[m.trajectory], &values[m.trajectory], hgg.params(), 1.7);
            assert!((m.cost - reference).abs() < 1e-4);
        }
    }
}

#[test]
fn graph_metric_prefers_goals_over_the_wall() {
    // FetchPickObstacle: the block starts before the wall, the goal is behind it.
    let wall = Obstacle {
        centre: [1.3, 0.75, 0.475],
        half: [0.25, 0.04, 0.075],
    };
    let grid = GridDistance::new(&GridSpec::new([1.05, 0.40, 0.40], [1.55, 1.10, 0.80]), &[wall]).unwrap();
    let init = [1.3, 0.5, 0.425];
    let target = Target {
        init,
        goal: [1.3, 0.95, 0.425],
    };
    // Pushed up to the wall, versus lifted on top of it.
    let pushed = line(init, [1.3, 0.66, 0.425], 5);
    let lifted = line(init, [1.3, 0.75, 0.65], 5);
    let zeros = vec![0.0; 6];
    let cands = [
        Candidate {
            achieved: &pushed,
            values: &zeros,
        },
        Candidate {
            achieved: &lifted,
            values: &zeros,
        },
    ];
    let params = HggParams {
        pool_size: 0,
        ..HggParams::default()
    };
    let euclid = Hgg::new(params.clone(), Metric::Euclidean, 0.5).unwrap();
    let graph = Hgg::new(params, Metric::graph(grid), 0.5).unwrap();
    let pick = |h: &Hgg| {
        h.select(&[target], &cands).unwrap().choices[0]
            .matched
            .unwrap()
            .trajectory
    };
    assert_eq!(pick(&euclid), 0);
    assert_eq!(pick(&graph), 1);
}

#[test]
fn diameter_and_stop_rule() {
    let samples = [
        Target {
            init: ORIGIN,
            goal: [0.3, 0.4, 0.0],
        },
        Target {
            init: ORIGIN,
            goal: [0.1, 0.0, 0.0],
        },
    ];
    assert!((estimate_diameter(&Metric::Euclidean, &samples) - 0.5).abs() < 1e-6);
    assert_eq!(estimate_diameter(&Metric::Euclidean, &[]), 0.0);
    let goals = [[0.0; 3], [1.0, 0.0, 0.0], [0.0, 0.05, 0.0], [5.0, 5.0, 5.0]];
    let tests = [[0.0; 3], [1.0, 0.04, 0.0]];
    assert_eq!(fraction_inside(&goals, &tests, 0.05), 0.75);
    assert_eq!(fraction_inside(&[], &tests, 0.05), 0.0);
}

#[test]
fn rejects_bad_input() {
    assert!(matches!(
        Hgg::new(HggParams::default(), Metric::Euclidean, 0.0),
        Err(HggError::BadDiameter { .. })
    ));
    let params = HggParams {
        gamma: 1.0,
        ..HggParams::default()
    };
    assert!(matches!(
        Hgg::new(params, Metric::Euclidean, 1.0),
        Err(HggError::BadParam { .. })
    ));
    let hgg = unpadded(1.0);
    let t = [Target {
        init: ORIGIN,
        goal: [1.0, 0.0, 0.0],
    }];
    let a = line(ORIGIN, [1.0, 0.0, 0.0], 2);
    let e = hgg
        .select(
            &t,
            &[Candidate {
                achieved: &a,
                values: &[0.0; 2],
            }],
        )
        .unwrap_err();
    assert_eq!(
        e,
        HggError::ValuesLength {
            candidate: 0,
            steps: 3,
            values: 2
        }
    );
    assert!(e.to_string().contains("one value per achieved goal"));
    let e = hgg
        .select(
            &t,
            &[Candidate {
                achieved: &[],
                values: &[],
            }],
        )
        .unwrap_err();
    assert_eq!(e, HggError::EmptyTrajectory { candidate: 0 });
    let e = hgg.select(
        &t,
        &[Candidate {
            achieved: &a,
            values: &[0.0, f32::NAN, 0.0],
        }],
    );
    assert_eq!(
        e.unwrap_err(),
        HggError::NonFinite {
            what: "candidate",
            index: 0
        }
    );
    let bad = [Target {
        init: [f32::NAN; 3],
        goal: ORIGIN,
    }];
    assert_eq!(
        hgg.select(&bad, &[]).unwrap_err(),
        HggError::NonFinite {
            what: "target",
            index: 0
        }
    );
}

/// Release-mode timing of one cycle's selection at the authors' sizes
/// (50 targets, 1000 trajectories of 51 achieved goals, grid metric):
/// `cargo test --release -p qmp-hgg -- --ignored --nocapture`.
#[test]
#[ignore]
fn timing_select_50_by_1000() {
    let wall = Obstacle {
        centre: [1.3, 0.75, 0.475],
        half: [0.25, 0.04, 0.075],
    };
    let (lo, hi) = ([1.05, 0.40, 0.40], [1.55, 1.10, 0.80]);
    let grid = GridDistance::new(&GridSpec::new(lo, hi), &[wall]).unwrap();
    let mut rng = Rng(1);
    let inside = |rng: &mut Rng| [0, 1, 2].map(|k| lo[k] + rng.unit_f32() * (hi[k] - lo[k]));
    let targets: Vec<Target> = (0..50)
        .map(|_| Target {
            init: inside(&mut rng),
            goal: inside(&mut rng),
        })
        .collect();
    let trajs: Vec<Vec<[f32; 3]>> = (0..1000)
        .map(|_| line(inside(&mut rng), inside(&mut rng), 50))
        .collect();
    let values: Vec<Vec<f32>> = (0..1000)
        .map(|_| (0..51).map(|_| -50.0 * rng.unit_f32()).collect())
        .collect();
    let cands: Vec<Candidate> = trajs
        .iter()
        .zip(&values)
        .map(|(a, v)| Candidate { achieved: a, values: v })
        .collect();
    for metric in [Metric::Euclidean, Metric::graph(grid)] {
        let name = if matches!(metric, Metric::Euclidean) {
            "euclidean"
        } else {
            "graph"
        };
        let hgg = Hgg::new(HggParams::default(), metric, 0.8).unwrap();
        let start = std::time::Instant::now();
        let sel = hgg.select(&targets, &cands).unwrap();
        println!(
            "select 50 x 1000 x 51 ({name}): {:?}, mean distance {}",
            start.elapsed(),
            sel.mean_distance
        );
    }
}

#[test]
fn unreachable_goals_still_get_a_finite_assignment() {
    // The goal sits in a closed box; nothing outside can reach it.
    let c = [0.5, 0.5, 0.5];
    let (r, t) = (0.15, 0.01);
    let walls: Vec<Obstacle> = (0..3)
        .flat_map(|axis| {
            [-r, r].map(|side| {
                let mut centre = c;
                centre[axis] += side;
                let mut half = [r + t; 3];
                half[axis] = t;
                Obstacle { centre, half }
            })
        })
        .collect();
    let spec = GridSpec::new([0.0; 3], [1.0; 3])
        .with_nodes([21, 21, 21])
        .with_margin(0.0);
    let grid = GridDistance::new(&spec, &walls).unwrap();
    let target = Target {
        init: [0.1, 0.1, 0.1],
        goal: c,
    };
    let outside = line([0.1, 0.1, 0.1], [0.2, 0.2, 0.2], 3);
    let zeros = vec![0.0; 4];
    let hgg = Hgg::new(HggParams::default(), Metric::graph(grid), 1.0).unwrap();
    let sel = hgg
        .select(
            &[target],
            &[Candidate {
                achieved: &outside,
                values: &zeros,
            }],
        )
        .unwrap();
    assert_eq!(sel.unreachable, 1);
    assert!(sel.total_cost >= f64::from(UNREACHABLE));
    assert_eq!(sel.mean_distance, 0.0);
}
