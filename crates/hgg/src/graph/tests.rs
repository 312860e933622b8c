use super::*;

/// The FetchPickObstacle wall: centre and half sizes.
const WALL: Obstacle = Obstacle {
    centre: [1.3, 0.75, 0.475],
    half: [0.25, 0.04, 0.075],
};
/// Height of a block resting on the table (table top 0.4, half size 0.025).
const TABLE_Z: f32 = 0.425;

fn workspaces() -> [([f32; 3], [f32; 3]); 2] {
    [
        ([1.05, 0.40, 0.40], [1.55, 1.10, 0.75]),
        // The authors' FetchPickObstacle field.
        ([1.05, 0.40, 0.40], [1.55, 1.10, 0.80]),
    ]
}

fn wall_grid(lo: [f32; 3], hi: [f32; 3]) -> GridDistance {
    GridDistance::new(&GridSpec::new(lo, hi), &[WALL]).unwrap()
}

fn max_cell(g: &GridDistance) -> f32 {
    g.cell().iter().copied().fold(0.0, f32::max)
}

#[test]
fn neighbourhood_has_26_paired_offsets() {
    let steps = neighbour_steps([5, 5, 5], [1.0; 3]);
    assert_eq!(steps.len(), 26);
    for pair in steps.chunks(2) {
        assert_eq!(pair[0].offset.map(|v| -v), pair[1].offset);
        assert_eq!(pair[0].delta, -pair[1].delta);
    }
}

#[test]
fn over_the_wall_is_longer_than_straight() {
    for (lo, hi) in workspaces() {
        let g = wall_grid(lo, hi);
        let m = GHGG_MARGIN;
        let (near, far) = (WALL.centre[1] - WALL.half[1] - m, WALL.centre[1] + WALL.half[1] + m);
        let top = WALL.centre[2] + WALL.half[2] + m;
        let a = [1.3, 0.55, TABLE_Z];
        let b = [1.3, 0.95, TABLE_Z];
        let field = g.from_goal(b);
        let d = field.distance(a);
        let straight = euclidean(a, b);
        // Any path must climb to the grown top at the near face, cross
        // it, and come down from the far face.
        let up = euclidean(a, [a[0], near, top]);
        let down = euclidean([b[0], far, top], b);
        let bound = up + (far - near) + down;
        assert!(d > straight, "{d} vs straight {straight}");
        assert!(d >= bound - 1e-4, "{d} below the over-the-top bound {bound}");
        assert!(d <= 1.05 * bound + 2.0 * max_cell(&g), "{d} far above {bound}");
    }
}

#[test]
fn free_space_is_straight_line() {
    let (lo, hi) = workspaces()[1];
    let open = GridDistance::new(&GridSpec::new(lo, hi), &[]).unwrap();
    let walled = wall_grid(lo, hi);
    let pairs = [
        ([1.1, 0.45, 0.42], [1.5, 1.05, 0.78]),
        ([1.07, 0.9, 0.6], [1.52, 0.41, 0.41]),
        ([1.3, 0.5, TABLE_Z], [1.45, 0.62, 0.5]),
    ];
    for (a, b) in pairs {
        let cell = max_cell(&open);
        let straight = euclidean(a, b);
        assert!((open.from_goal(b).distance(a) - straight).abs() <= cell);
        // Through the grid too: taut paths, no staircase.
        let path = open.from_goal(b).path_distance(a);
        assert!((path - straight).abs() <= 1e-5, "{path} vs {straight}");
    }
    // Same side of the wall: the straight line is clear.
    let (a, b) = ([1.1, 0.45, TABLE_Z], [1.5, 0.6, 0.5]);
    assert!((walled.from_goal(b).distance(a) - euclidean(a, b)).abs() <= max_cell(&walled));
}

#[test]
fn enclosed_goal_is_unreachable() {
    let (lo, hi) = workspaces()[1];
    let c = [1.3, 0.75, 0.6];
    let (r, t) = (0.08, 0.005);
    let walls = [
        Obstacle {
            centre: [c[0] - r, c[1], c[2]],
            half: [t, r, r],
        },
        Obstacle {
            centre: [c[0] + r, c[1], c[2]],
            half: [t, r, r],
        },
        Obstacle {
            centre: [c[0], c[1] - r, c[2]],
            half: [r, t, r],
        },
        Obstacle {
            centre: [c[0], c[1] + r, c[2]],
            half: [r, t, r],
        },
        Obstacle {
            centre: [c[0], c[1], c[2] - r],
            half: [r, r, t],
        },
        Obstacle {
            centre: [c[0], c[1], c[2] + r],
            half: [r, r, t],
        },
    ];
    let g = GridDistance::new(&GridSpec::new(lo, hi).with_margin(0.005), &walls).unwrap();
    let field = g.from_goal(c);
    assert_eq!(field.distance([1.1, 0.5, TABLE_Z]), f32::INFINITY);
    assert_eq!(field.distance([1.3, 0.75, 0.78]), f32::INFINITY);
    // Inside the box, the goal is near.
    let inner = [1.32, 0.76, 0.61];
    assert!((field.distance(inner) - euclidean(inner, c)).abs() < 1e-6);
}

#[test]
fn points_outside_the_workspace_are_clamped() {
    for (lo, hi) in workspaces() {
        let g = wall_grid(lo, hi);
        let goal = [1.3, 0.95, TABLE_Z];
        let field = g.from_goal(goal);
        // Below the table edge on the far side: clamped, then measured.
        let out = [1.3, 0.30, TABLE_Z];
        let clamped = g.clamp(out);
        let d_out = field.distance(out);
        let d_in = field.distance(clamped);
        assert!(d_out.is_finite());
        assert!((d_out - (d_in + euclidean(out, clamped))).abs() < 1e-4);
        // Clear straight line from outside: plain Euclidean.
        let above = [1.3, 1.0, 0.9];
        assert_eq!(field.distance(above), euclidean(above, goal));
        // A goal outside the workspace works as well.
        let far_goal = [1.3, 1.2, TABLE_Z];
        let d = g.from_goal(far_goal).distance([1.3, 0.5, TABLE_Z]);
        assert!(d.is_finite() && d > euclidean([1.3, 0.5, TABLE_Z], far_goal));
    }
}

#[test]
fn roughly_symmetric() {
    let (lo, hi) = workspaces()[1];
    let g = wall_grid(lo, hi);
    let points = [
        [1.3, 0.55, TABLE_Z],
        [1.1, 0.95, TABLE_Z],
        [1.45, 1.0, 0.5],
        [1.2, 0.45, 0.7],
        [1.37, 0.66, 0.45],
    ];
    for &a in &points {
        for &b in &points {
            let ab = g.from_goal(b).distance(a);
            let ba = g.from_goal(a).distance(b);
            assert!((ab - ba).abs() <= 2.0 * max_cell(&g), "{a:?} {b:?}: {ab} vs {ba}");
        }
    }
}

#[test]
fn point_in_the_margin_uses_nearest_free_node() {
    let (lo, hi) = workspaces()[1];
    let g = wall_grid(lo, hi);
    // Just inside the grown near face, at table height.
    let p = [1.3, 0.695, TABLE_Z];
    assert!(!g.point_is_free(p));
    let d = g.from_goal([1.3, 0.95, TABLE_Z]).distance(p);
    assert!(d.is_finite() && d > 0.255);
}

#[test]
fn thin_obstacle_is_not_jumped() {
    // A plate thinner than a cell, no margin: edges may not cut it.
    let plate = Obstacle {
        centre: [0.5, 0.5, 0.5],
        half: [0.6, 0.002, 0.6],
    };
    let spec = GridSpec::new([0.0; 3], [1.0; 3])
        .with_nodes([11, 11, 11])
        .with_margin(0.0);
    let g = GridDistance::new(&spec, &[plate]).unwrap();
    let d = g.from_goal([0.5, 0.8, 0.5]).distance([0.5, 0.2, 0.5]);
    assert_eq!(d, f32::INFINITY);
}

#[test]
fn rejects_bad_specs() {
    let ok = GridSpec::new([0.0; 3], [1.0; 3]);
    let e = GridDistance::new(
        &GridSpec {
            hi: [1.0, 0.0, 1.0],
            ..ok.clone()
        },
        &[],
    );
    assert!(matches!(e, Err(GraphError::EmptyBox { axis: 1, .. })));
    let e = GridDistance::new(&ok.clone().with_nodes([1, 5, 5]), &[]);
    assert!(matches!(e, Err(GraphError::TooFewNodes { axis: 0, nodes: 1 })));
    let e = GridDistance::new(&ok.clone().with_cell(-1.0), &[]);
    assert!(matches!(e, Err(GraphError::TooFewNodes { .. })));
    let e = GridDistance::new(&ok.clone().with_nodes([1000, 1000, 1000]), &[]);
    assert!(matches!(e, Err(GraphError::TooManyNodes { .. })));
    let e = GridDistance::new(&ok.clone().with_margin(f32::NAN), &[]);
    assert!(matches!(e, Err(GraphError::BadMargin { .. })));
    let bad = Obstacle {
        centre: [0.5; 3],
        half: [-0.1, 0.1, 0.1],
    };
    let e = GridDistance::new(&ok, &[bad]);
    assert_eq!(e.unwrap_err(), GraphError::BadObstacle { index: 0 });
}

#[test]
fn cell_size_sets_node_counts() {
    let spec = GridSpec::new([0.0; 3], [1.0, 0.5, 0.2]).with_cell(0.1);
    assert_eq!(spec.nodes, [11, 6, 3]);
}

/// Release-mode timing: `cargo test --release -p qmp-hgg -- --ignored --nocapture`.
#[test]
#[ignore]
fn timing_grid_and_dijkstra() {
    let (lo, hi) = workspaces()[1];
    let start = std::time::Instant::now();
    let g = wall_grid(lo, hi);
    let built = start.elapsed();
    let runs = 50;
    let start = std::time::Instant::now();
    for i in 0..runs {
        let goal = [1.1 + 0.006 * i as f32, 0.95, TABLE_Z];
        std::hint::black_box(g.from_goal(goal));
    }
    let each = start.elapsed() / runs;
    let field = g.from_goal([1.3, 0.95, TABLE_Z]);
    let queries = 100_000;
    let start = std::time::Instant::now();
    let mut sum = 0.0;
    for i in 0..queries {
        let t = i as f32 / queries as f32;
        sum += field.distance([1.06 + 0.48 * t, 0.42 + 0.6 * t, 0.41 + 0.3 * t]);
    }
    let query = start.elapsed() / queries;
    std::hint::black_box(sum);
    let (a, b) = ([1.3, 0.55, TABLE_Z], [1.3, 0.95, TABLE_Z]);
    println!(
        "over the wall: {} (straight {})",
        g.from_goal(b).distance(a),
        euclidean(a, b)
    );
    let open = GridDistance::new(&GridSpec::new(lo, hi), &[]).unwrap();
    let (a, b) = ([1.06, 0.41, 0.41], [1.54, 1.09, 0.79]);
    let path = open.from_goal(b).path_distance(a);
    println!("free diagonal through the grid: {path} (straight {})", euclidean(a, b));
    let [nx, ny, nz] = g.nodes();
    println!(
        "grid {nx}x{ny}x{nz} ({} free): build {built:?}, Dijkstra {each:?}, query {query:?}",
        g.free_nodes()
    );
}

/// Reference shortest paths: Dijkstra by linear scan over the same links.
fn reference_distances(g: &GridDistance, start: usize) -> Vec<f32> {
    let mut dist = vec![f32::INFINITY; g.free.len()];
    let mut done = vec![false; g.free.len()];
    dist[start] = 0.0;
    loop {
        let next = (0..dist.len())
            .filter(|&v| !done[v] && dist[v].is_finite())
            .min_by(|&a, &b| dist[a].total_cmp(&dist[b]));
        let Some(u) = next else { break };
        done[u] = true;
        for (s, step) in g.steps.iter().enumerate() {
            if g.links[u] >> s & 1 == 1 {
                let v = u.wrapping_add_signed(step.delta);
                dist[v] = dist[v].min(dist[u] + step.length);
            }
        }
    }
    dist
}

#[test]
fn any_angle_paths_lie_between_straight_and_grid_paths() {
    let mut seed = 0x1234_5678_u64;
    let mut unit = move || {
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        (seed >> 40) as f32 / (1u64 << 24) as f32
    };
    for _ in 0..4 {
        let obstacles: Vec<Obstacle> = (0..4)
            .map(|_| Obstacle {
                centre: [unit(), unit(), unit()],
                half: [0.05 + 0.2 * unit(), 0.05 + 0.2 * unit(), 0.05 + 0.2 * unit()],
            })
            .collect();
        let spec = GridSpec::new([0.0; 3], [1.0, 0.8, 0.5]).with_nodes([12, 9, 6]);
        let g = GridDistance::new(&spec, &obstacles).unwrap();
        let Some(start) = (0..g.free.len()).find(|&v| g.free[v]) else {
            continue;
        };
        let mut fast = vec![f32::INFINITY; g.free.len()];
        let mut parent = vec![NO_NODE; g.free.len()];
        g.sweep(g.pos[start], &mut fast, &mut parent);
        let grid_only = reference_distances(&g, start);
        for node in 0..fast.len() {
            let (any, staircase) = (fast[node], grid_only[node]);
            assert_eq!(any.is_finite(), staircase.is_finite());
            if any.is_finite() {
                let straight = euclidean(g.pos[start], g.pos[node]);
                assert!(any >= straight - 1e-5, "{any} below straight {straight}");
                assert!(any <= staircase + 1e-5, "{any} above grid path {staircase}");
            }
        }
    }
}

#[test]
fn nodes_on_the_upper_faces_are_reached() {
    let spec = GridSpec::new([0.0; 3], [1.0; 3]).with_nodes([5, 5, 5]);
    let g = GridDistance::new(&spec, &[]).unwrap();
    assert_eq!(g.round([1.0, 1.0, 1.0]), g.free.len() - 1);
    assert_eq!(g.round([0.0, 0.0, 0.0]), 0);
    assert_eq!(g.corners([1.0, 1.0, 1.0])[7], g.free.len() - 1);
    assert_eq!(g.corners([0.0, 0.0, 0.0])[0], 0);
}
