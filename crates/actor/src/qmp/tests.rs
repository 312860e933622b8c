//! Tests of the Q-switch, objectives, adapters and the curriculum schedule.
use super::*;
use candle_core::{Device, Tensor};
use qmp_nets::SavedPolicy;
use qmp_nets::mlp::Layer;
use qmp_nets::{Activation, FORMAT_VERSION, InputNormalizer, Mlp, PolicyMeta};
use rand::SeedableRng;

fn t(data: Vec<f32>, shape: &[usize]) -> Tensor {
    Tensor::from_vec(data, shape, &Device::Cpu).unwrap()
}

/// A one-layer network `y = x W + b`.
fn linear(w: Vec<f32>, b: Vec<f32>, inputs: usize, out: Activation) -> Mlp {
    let outputs = b.len();
    Mlp {
        layers: vec![Layer {
            w: t(w, &[inputs, outputs]),
            b: t(b, &[outputs]),
        }],
        out,
    }
}

/// A saved policy of `task_name` reading `fields` whose actor always outputs `action` (tanh of its bias).
fn constant_policy(task_name: &str, fields: &[(&str, usize)], action: [f32; 4]) -> SavedPolicy {
    let obs_dim: usize = fields.iter().map(|f| f.1).sum();
    let inputs = obs_dim + 3;
    let actor = linear(
        vec![0.0; inputs * 4],
        action.iter().map(|a| a.atanh()).collect(),
        inputs,
        Activation::Tanh,
    );
    SavedPolicy {
        meta: PolicyMeta {
            format_version: FORMAT_VERSION,
            task: task_name.into(),
            obs_fields: fields.iter().map(|(n, w)| (n.to_string(), *w)).collect(),
            obs_dim,
            goal_dim: 3,
            action_dim: 4,
            hidden: vec![],
            has_critic: false,
        },
        policy: Policy {
            actor,
            critic: None,
            norm: InputNormalizer::new(obs_dim, 3),
        },
    }
}

fn constant_primitive(name: &str, fields: &[(&str, usize)], action: [f32; 4]) -> (String, SavedPolicy) {
    (name.to_string(), constant_policy("reach", fields, action))
}

/// The learner: its actor outputs `own`; its critic scores Q = w . action.
fn learner(task: Task, own: [f32; 4], q_weights: [f32; 4]) -> Policy {
    let od = task.spec().obs_dim;
    let inputs = od + 3;
    let actor = linear(
        vec![0.0; inputs * 4],
        own.iter().map(|a| a.atanh()).collect(),
        inputs,
        Activation::Tanh,
    );
    let mut w = vec![0.0; inputs + 4];
    w[inputs..].copy_from_slice(&q_weights);
    let critic = linear(w, vec![0.0], inputs + 4, Activation::Linear);
    Policy {
        actor,
        critic: Some(critic),
        norm: InputNormalizer::new(od, 3),
    }
}

const REACH_FIELDS: [(&str, usize); 4] = [("grip_pos", 3), ("finger_pos", 2), ("grip_velp", 3), ("finger_vel", 2)];

fn config() -> QmpConfig {
    let text = r#"
        [[primitives]]
        name = "a"
        objectives = ["goal", "block+x"]
        [[primitives]]
        name = "b"
        objectives = ["above-wall"]
        [objectives.goal]
        from = "goal"
        [objectives."block+x"]
        from = "block_pos"
        offset = [0.1, 0.0, 0.0]
        [objectives.above-wall]
        x = "block_pos.x"
        y = 0.75
        z = 0.65
    "#;
    toml::from_str(text).unwrap()
}

fn switch(actions: [[f32; 4]; 2], random_eps: f32) -> QmpSwitch {
    let task = Task::PickObstacle;
    let c = config();
    let prims = PrimitiveLibrary::new([
        constant_primitive("a", &REACH_FIELDS, actions[0]),
        constant_primitive("b", &REACH_FIELDS, actions[1]),
    ]);
    QmpSwitch::build(&c, task, Arc::new(prims), &c.primitives, random_eps).unwrap()
}

fn obs_batch(n: usize) -> (Vec<f32>, Vec<f32>) {
    let mut env = qmp_sim::FetchEnv::new(Task::PickObstacle);
    let (mut o, mut g) = (Vec::new(), Vec::new());
    for s in 0..n {
        let r = env.reset(s as u64);
        o.extend(r.observation);
        g.extend(r.desired_goal);
    }
    (o, g)
}

#[test]
fn objectives_compute_the_goals_spec_gives() {
    let task = Task::PickObstacle;
    let c = config();
    let (o, g) = obs_batch(1);
    let block = &o[3..6];
    let goal = Objective::compile("goal", &c.objectives["goal"], task).unwrap();
    assert_eq!(goal.goal(&o, &g), [g[0], g[1], g[2]]);
    let bx = Objective::compile("block+x", &c.objectives["block+x"], task).unwrap();
    assert_eq!(bx.goal(&o, &g), [block[0] + 0.1, block[1], block[2]]);
    let wall = Objective::compile("above-wall", &c.objectives["above-wall"], task).unwrap();
    assert_eq!(wall.goal(&o, &g), [block[0], 0.75, 0.65]);
    let bad = ObjectiveSpec {
        from: Some("cup_pos".into()),
        ..Default::default()
    };
    let e = Objective::compile("cup", &bad, task).unwrap_err().to_string();
    assert!(e.contains("cup_pos") && e.contains("block_pos"), "{e}");
    let half = ObjectiveSpec {
        x: Some(Coord::Value(1.0)),
        ..Default::default()
    };
    assert!(
        Objective::compile("half", &half, task)
            .unwrap_err()
            .to_string()
            .contains("axis y")
    );
}

#[test]
fn the_candidate_the_critic_prefers_is_executed() {
    // Q = a[0]: the candidate with the largest first component wins.
    let sw = switch([[0.2, 0.0, 0.0, 0.0], [0.9, 0.0, 0.0, 0.0]], 0.0);
    let (o, g) = obs_batch(3);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let me = learner(Task::PickObstacle, [0.5, 0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]);
    let (a, src) = sw.choose(&me, &o, &g, false, &mut rng).unwrap();
    assert_eq!(src, vec![sw.source_of("b", "above-wall").unwrap(); 3]);
    assert!((a[0] - 0.9).abs() < 1e-5);
    // The learner's own candidate wins when it scores best...
    let me = learner(Task::PickObstacle, [0.99, 0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]);
    let (_, src) = sw.choose(&me, &o, &g, false, &mut rng).unwrap();
    assert_eq!(src, vec![sw.sources.actor(); 3]);
    // ...but is left out during warm-up.
    let (_, src) = sw.choose(&me, &o, &g, true, &mut rng).unwrap();
    assert_eq!(src, vec![sw.source_of("b", "above-wall").unwrap(); 3]);
}

#[test]
fn executed_actions_are_candidates_or_random() {
    let sw = switch([[0.3, -0.2, 0.1, 0.5], [-0.4, 0.6, 0.0, -0.5]], 0.5);
    let (o, g) = obs_batch(8);
    let me = learner(Task::PickObstacle, [0.1, 0.1, 0.1, 0.1], [0.0, 1.0, 0.0, 0.0]);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let cands = sw.candidates(&o, &g, 25).unwrap().unwrap();
    let mut randoms = 0;
    for _ in 0..50 {
        let (a, src) = sw.choose(&me, &o, &g, false, &mut rng).unwrap();
        for (e, (&s, act)) in src.iter().zip(a.chunks(4)).enumerate() {
            if s == sw.sources.random() {
                randoms += 1;
                assert!(act.iter().all(|x| (-1.0..=1.0).contains(x)));
            } else if s == sw.sources.actor() {
                assert!(act.iter().all(|x| (x - 0.1).abs() < 1e-5));
            } else {
                let c = &cands.actions[(e * cands.per_env + s as usize) * 4..][..4];
                assert_eq!(act, c, "executed action is candidate {s}");
            }
        }
    }
    let share = randoms as f32 / 400.0;
    assert!((share - 0.5).abs() < 0.1, "random share {share}");
}

#[test]
fn ties_go_to_the_first_candidate_and_non_finite_never_wins() {
    assert_eq!(argmax(&[1.0, 3.0, 3.0, 2.0]), Some(1));
    assert_eq!(argmax(&[f32::NAN, 0.5, f32::INFINITY, 0.2]), Some(1));
    assert_eq!(argmax(&[f32::NAN, f32::NEG_INFINITY]), None);
    // A critic that returns NaN for everything: the action is random, and labelled so.
    let sw = switch([[0.2, 0.0, 0.0, 0.0], [0.9, 0.0, 0.0, 0.0]], 0.0);
    let (o, g) = obs_batch(2);
    let me = learner(Task::PickObstacle, [0.5, 0.0, 0.0, 0.0], [f32::NAN, 0.0, 0.0, 0.0]);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2);
    let (_, src) = sw.choose(&me, &o, &g, false, &mut rng).unwrap();
    assert_eq!(src, vec![sw.sources.random(); 2]);
}

#[test]
fn primitives_that_do_not_fit_the_task_are_refused() {
    let saved = constant_policy("pick-and-place", &[("grip_pos", 3), ("block_pos", 3)], [0.0; 4]);
    let e = Primitive::fit("pp", saved, Task::Reach).err().unwrap().to_string();
    assert!(
        e.contains("`pp`") && e.contains("block_pos") && e.contains("reach"),
        "{e}"
    );
    let c = config();
    let e = QmpSwitch::load(&c, Task::Push, Path::new("/nonexistent"), &[], 0.3)
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("primitive `a`") && e.contains("/nonexistent"), "{e}");
}

#[test]
fn curriculum_follows_its_stages_then_hands_over_to_the_actor() {
    let sw = switch([[0.2, 0.0, 0.0, 0.0], [0.9, 0.0, 0.0, 0.0]], 0.0);
    let stages = vec![
        CurriculumStage {
            steps: 20,
            primitive: "b".into(),
            objective: "above-wall".into(),
        },
        CurriculumStage {
            steps: 20,
            primitive: "a".into(),
            objective: "goal".into(),
        },
    ];
    let me = learner(Task::PickObstacle, [-0.5, 0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]);
    let explore = crate::Exploration {
        random_eps: 0.0,
        noise_eps: 0.0,
    };
    let b = crate::Behaviour::Curriculum {
        learner: &me,
        switch: &sw,
        stages: &stages,
        explore,
    };
    let (o, g) = obs_batch(2);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    for (t, source, a0) in [
        (0, "b/above-wall", 0.9),
        (19, "b/above-wall", 0.9),
        (20, "a/goal", 0.2),
        (39, "a/goal", 0.2),
        (40, "actor", -0.5),
    ] {
        let (a, src) = b.actions(t, &o, &g, (3, 4), &mut rng).unwrap();
        assert_eq!(sw.sources.names[src[0] as usize], source, "step {t}");
        assert!((a[0] - a0).abs() < 1e-5, "step {t}: {}", a[0]);
    }
}

/// A runner whose primitive-server is down.
struct Unreachable;
impl PrimitiveRunner for Unreachable {
    fn run(&self, _: &CandidateRequest) -> qmp_primitive_server::Result<Option<Vec<Vec<f32>>>> {
        Ok(None)
    }
}

/// A runner whose candidates are the objective goals themselves (scaled), so
/// each environment's candidates differ; it records the rows it was asked for.
#[derive(Default)]
struct EchoGoals(std::sync::Mutex<Vec<usize>>);
impl PrimitiveRunner for EchoGoals {
    fn run(&self, req: &CandidateRequest) -> qmp_primitive_server::Result<Option<Vec<Vec<f32>>>> {
        self.0
            .lock()
            .unwrap()
            .push(req.queries[0].goals.len() / 3 / req.queries[0].per_obs as usize);
        Ok(Some(
            req.queries
                .iter()
                .map(|q| {
                    q.goals
                        .chunks(3)
                        .flat_map(|g| [g[0] / 2.0, g[1] / 2.0, g[2] / 2.0, 0.0])
                        .collect()
                })
                .collect(),
        ))
    }
}

#[test]
fn random_steps_skip_the_switch_and_picks_stay_with_their_environment() {
    let c = config();
    let runner = Arc::new(EchoGoals::default());
    let sw = QmpSwitch::build(&c, Task::PickObstacle, runner.clone(), &c.primitives, 0.5).unwrap();
    let (o, g) = obs_batch(8);
    // Q grows with the candidate's first component: per environment the
    // winner is the candidate with the largest x of its objective goal.
    let me = learner(Task::PickObstacle, [-0.9, 0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]);
    let all = sw.candidates(&o, &g, 25).unwrap().unwrap();
    runner.0.lock().unwrap().clear();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    for _ in 0..30 {
        let (a, src) = sw.choose(&me, &o, &g, false, &mut rng).unwrap();
        let switched = src.iter().filter(|&&s| s != sw.sources.random()).count();
        let asked = runner.0.lock().unwrap().pop().unwrap_or(0);
        assert_eq!(asked, switched, "only switched environments are queried");
        for (e, (&s, act)) in src.iter().zip(a.chunks(4)).enumerate() {
            if s == sw.sources.random() {
                continue;
            }
            let mine = &all.actions[e * all.per_env * 4..(e + 1) * all.per_env * 4];
            let best = mine.chunks(4).map(|c| c[0]).fold(f32::MIN, f32::max);
            assert_eq!(act[0], best, "environment {e} executes its own best candidate");
            assert_eq!(act, &mine[s as usize * 4..s as usize * 4 + 4]);
        }
    }
}

#[test]
fn without_primitives_the_actor_and_random_actions_go_on() {
    let c = config();
    let sw = QmpSwitch::build(&c, Task::PickObstacle, Arc::new(Unreachable), &c.primitives, 0.3).unwrap();
    let (o, g) = obs_batch(4);
    let me = learner(Task::PickObstacle, [0.25, 0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
    let mut seen = std::collections::BTreeSet::new();
    // Even in warm-up (where the actor is normally left out) the actor acts.
    for warmup in [false, true] {
        for _ in 0..20 {
            let (a, src) = sw.choose(&me, &o, &g, warmup, &mut rng).unwrap();
            for (&s, act) in src.iter().zip(a.chunks(4)) {
                assert!(s == sw.sources.actor() || s == sw.sources.random(), "{s}");
                if s == sw.sources.actor() {
                    assert!((act[0] - 0.25).abs() < 1e-5);
                }
                seen.insert(s);
            }
        }
    }
    assert_eq!(seen.len(), 2);
}

#[test]
fn the_library_answers_batched_requests_like_the_switch_asks() {
    let lib = PrimitiveLibrary::new([constant_primitive("a", &REACH_FIELDS, [0.1, 0.2, 0.3, 0.4])]);
    let (o, _) = obs_batch(3);
    let req = CandidateRequest {
        task: "pick-obstacle".into(),
        obs_dim: 25,
        queries: vec![PrimitiveQuery {
            primitive: "a".into(),
            obs: o.clone(),
            goals: vec![0.0; 3 * 2 * 3],
            per_obs: 2,
        }],
    };
    let a = lib.answer(&req).unwrap();
    assert_eq!(a[0].len(), 3 * 2 * 4);
    assert!((a[0][5] - 0.2).abs() < 1e-5);
    let mut bad = req.clone();
    bad.queries[0].primitive = "zzz".into();
    assert!(lib.answer(&bad).unwrap_err().to_string().contains("zzz"));
    bad = req.clone();
    bad.task = "juggle".into();
    assert!(lib.answer(&bad).unwrap_err().to_string().contains("juggle"));
}
