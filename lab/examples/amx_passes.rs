//! How long the switch's forward passes take on AMX, one network at a time,
//! with the weights already packed and in cache: the Reach primitive (7
//! rows), the target actor (1 row) and the critic (8 rows, and 16 and 32 for
//! four environments and more), as for one push environment; and packing a
//! critic whose weights just changed, plus its pass, as happens once per
//! episode (with the new weights in cache, and pushed out of it as an
//! update does); and what a distributed actor does when it adopts a weights
//! message (decoding, then the first passes, which pack; `rows` 0).
//!
//! `cargo run --release --manifest-path lab/Cargo.toml --example amx_passes [-- amx-bf16]`
//! measures the AMX kernel the program selects at start with
//! `qmp_nets::amx::select(SwitchKernel)` (`AmxInt8`: int8 hidden layers;
//! `AmxBf16`: every layer in bf16): AMX is an opt-in, and without a
//! selection the passes are f32 and there is nothing to measure. Until
//! 2026-12-18 the `QMP_AMX` variable chose the kernel instead (int8 by
//! default where the CPU has AMX-INT8, `QMP_AMX=bf16` for bf16), as in the
//! logs of 2026-12-15; it was replaced by the `switch_kernel` key. Prints
//! one JSON line per pass, in microseconds: the best of 30 rounds of 500
//! passes, since the machines this project runs on share their cores and
//! the mean wanders. Needs a CPU with AMX (Linux, x86-64).

#[cfg(all(target_arch = "x86_64", target_os = "linux"))]
fn main() {
    use std::time::Instant;

    use qmp_nets::mlp::{Activation, Mlp};
    use rand::SeedableRng;

    // The kernel to measure: `amx-int8` (the default) or `amx-bf16` as the argument.
    let choice = std::env::args().nth(1).unwrap_or_else(|| "amx-int8".into());
    let choice: qmp_nets::SwitchKernel = choice.parse().expect("amx-int8 or amx-bf16");
    if let Err(e) = qmp_nets::amx::select(choice) {
        eprintln!("{e}: nothing to measure");
        return;
    }
    let Some(kernel) = qmp_nets::amx::kernel() else {
        eprintln!("this CPU has no AMX: nothing to measure");
        return;
    };
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let reach = Mlp::new(&[13, 256, 256, 256, 4], Activation::Tanh, &mut rng).expect("network");
    let actor = Mlp::new(&[28, 256, 256, 256, 4], Activation::Tanh, &mut rng).expect("network");
    let critic = Mlp::new(&[32, 256, 256, 256, 1], Activation::Linear, &mut rng).expect("network");
    let inputs = |m: &Mlp, rows: usize| -> Vec<f32> {
        (0..rows * m.input_dim())
            .map(|i| (i % 17) as f32 / 10.0 - 0.8)
            .collect()
    };
    let report = |pass: &str, rows: usize, us: f64| {
        let line = serde_json::json!({"kernel": kernel.name(), "pass": pass, "rows": rows, "us": (us * 100.0).round() / 100.0});
        println!("{line}");
    };
    for (name, m, rows) in [
        ("reach", &reach, 7),
        ("actor", &actor, 1),
        ("critic", &critic, 8),
        ("critic", &critic, 16),
        ("critic", &critic, 32),
    ] {
        let x = inputs(m, rows);
        qmp_nets::amx::forward(m, &x, rows).expect("pass");
        let mut best = f64::MAX;
        for _ in 0..30 {
            let t = Instant::now();
            for _ in 0..500 {
                std::hint::black_box(qmp_nets::amx::forward(m, &x, rows).expect("pass"));
            }
            best = best.min(t.elapsed().as_secs_f64() / 500.0 * 1e6);
        }
        report(name, rows, best);
    }
    // New weights are new tensors, so each round packs the critic again;
    // the copies are made (and left in cache) outside the timing, as an
    // update leaves them.
    let x = inputs(&critic, 8);
    let mut best = f64::MAX;
    for _ in 0..200 {
        let mut fresh = critic.clone();
        for l in &mut fresh.layers {
            l.w = l.w.affine(1.0, 0.0).expect("copy");
        }
        let t = Instant::now();
        std::hint::black_box(qmp_nets::amx::forward(&fresh, &x, 8).expect("pass"));
        best = best.min(t.elapsed().as_secs_f64() * 1e6);
    }
    report("critic, new weights (pack + pass)", 8, best);
    // As after a DDPG update, whose buffers push the new weights out of
    // this core's caches: the copies made, then 16 MB read, then the pass
    // (median of 400; the best hides how often memory is slow).
    let mut junk = vec![1u64; 16 << 20 >> 3];
    let mut times = Vec::with_capacity(400);
    for _ in 0..400 {
        let mut fresh = critic.clone();
        for l in &mut fresh.layers {
            l.w = l.w.affine(1.0, 0.0).expect("copy");
        }
        for i in (0..junk.len()).step_by(8) {
            junk[i] = junk[i].wrapping_add(1);
        }
        let t = Instant::now();
        std::hint::black_box(qmp_nets::amx::forward(&fresh, &x, 8).expect("pass"));
        times.push(t.elapsed().as_secs_f64() * 1e6);
    }
    times.sort_by(f64::total_cmp);
    report(
        "critic, new weights out of cache (pack + pass, median)",
        8,
        times[times.len() / 2],
    );
    // What a distributed actor does when it adopts a weights message: decode
    // the online policy (actor, critic, normaliser) and the target actor,
    // then the switch's first passes pack the target actor and the critic
    // (inputs built outside the timing). Push-sized networks: the shipped
    // pick-and-place policy has push's widths.
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../primitives/pick-and-place");
    let saved = qmp_nets::SavedPolicy::load(&dir).expect("primitives/pick-and-place");
    let (online, target) = (saved.to_bytes().expect("bytes"), {
        let mut t = saved.clone();
        t.policy.critic = None;
        t.meta.has_critic = false;
        t.to_bytes().expect("bytes")
    });
    let xa = inputs(&saved.policy.actor, 1);
    let xc = inputs(saved.policy.critic.as_ref().expect("critic"), 8);
    let mut best = f64::MAX;
    for _ in 0..30 {
        let t = Instant::now();
        let p = qmp_nets::SavedPolicy::from_bytes(&online, "policy").expect("decode");
        let a = qmp_nets::SavedPolicy::from_bytes(&target, "target").expect("decode");
        let critic = p.policy.critic.as_ref().expect("critic");
        qmp_nets::amx::forward(&a.policy.actor, &xa, 1).expect("pass");
        qmp_nets::amx::forward(critic, &xc, 8).expect("pass");
        best = best.min(t.elapsed().as_secs_f64() * 1e6);
    }
    report(
        "weights message: decode both files, first actor and critic passes (packing)",
        0,
        best,
    );
}

#[cfg(not(all(target_arch = "x86_64", target_os = "linux")))]
fn main() {
    eprintln!("AMX passes need x86-64 Linux");
}
