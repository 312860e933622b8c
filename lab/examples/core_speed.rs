//! Does wide vector or tile work slow the scalar code that follows it?
//!
//! The switch runs between simulator steps, and the simulator (plain x86-64
//! code) is slower with it there. This example tells whether the core itself
//! runs slower after each kind of work. It alternates a burst of one kind of
//! work (about 10 µs by default, as long as a switch) with a fixed scalar
//! workload (a chain of dependent adds, about as long as a simulator step,
//! whose time is proportional to the core's clock period), and reports the
//! workload's time after each kind against its time after a scalar spin.
//! Then it times 2 µs pieces of the chain by the time since the last burst,
//! to show how long a slowdown lasts. The kinds are interleaved, so the
//! machine's neighbours move them all alike.
//!
//! `cargo run --release --manifest-path lab/Cargo.toml --example core_speed -- [--burst-us N] [--work int|sse]`
//!
//! `--burst-us` sets the bursts' length (default 10 µs), `--work sse` makes
//! the scalar workload a chain of SSE float adds instead of integer adds.
//! Each burst's multiply-add rate is printed too: the ceiling of a kernel
//! built on those instructions. The chains' time is taken to follow the
//! clock (no cycle counter is read). x86-64 Linux only; a burst is skipped
//! where the CPU lacks its instructions (AVX2 and FMA, AVX-VNNI, AVX-512
//! F, BW, VNNI and BF16) or the kernel does not allow AMX.

#[cfg(all(target_arch = "x86_64", target_os = "linux"))]
fn main() {
    imp::main()
}

#[cfg(not(all(target_arch = "x86_64", target_os = "linux")))]
fn main() {
    eprintln!("core_speed: x86-64 Linux only");
}

#[cfg(all(target_arch = "x86_64", target_os = "linux"))]
mod imp {
    use std::arch::asm;
    use std::hint::black_box;
    use std::time::{Duration, Instant};

    /// A chain of `4 * n` dependent adds. It runs in a fixed number of cycles
    /// (not one add a cycle: recent cores resolve some at rename), so its time
    /// is proportional to the clock period.
    fn chain(n: u64) {
        let mut x = 0u64;
        let mut n = n;
        // SAFETY: registers only.
        unsafe {
            asm!(
                "2:",
                "add {x}, 1",
                "add {x}, 1",
                "add {x}, 1",
                "add {x}, 1",
                "dec {n}",
                "jnz 2b",
                x = inout(reg) x,
                n = inout(reg) n,
                options(nostack, nomem),
            );
        }
        black_box((x, n));
    }

    /// A chain of `4 * n` dependent 128-bit float adds (SSE, as the simulator
    /// is built): its time is proportional to the clock period too.
    fn sse_chain(n: u64) {
        let mut n = n;
        // SAFETY: registers only; SSE is baseline x86-64.
        unsafe {
            asm!(
                "xorps xmm0, xmm0",
                "xorps xmm1, xmm1",
                "2:",
                "addps xmm0, xmm1",
                "addps xmm0, xmm1",
                "addps xmm0, xmm1",
                "addps xmm0, xmm1",
                "dec {n}",
                "jnz 2b",
                n = inout(reg) n,
                out("xmm0") _, out("xmm1") _,
                options(nostack, nomem),
            );
        }
        black_box(n);
    }

    /// One kind of work between the scalar workloads. Made only where this
    /// CPU and kernel allow it (see [`Burst::new`]).
    #[derive(Clone, Copy)]
    struct Burst {
        name: &'static str,
        /// Runs `n` rounds of the work; needs what `new` checked.
        work: unsafe fn(u64),
        /// Multiply-adds a round (0 where it runs none, or none worth counting).
        macs: f64,
    }

    impl Burst {
        /// The burst, where the CPU has every feature in `needs` (as
        /// `is_x86_feature_detected!` names them, or `amx` for AMX-TILE and
        /// AMX-INT8 with the kernel's permission).
        fn new(name: &'static str, needs: &[&str], work: unsafe fn(u64), macs: f64) -> Option<Self> {
            needs.iter().all(|f| has(f)).then_some(Burst { name, work, macs })
        }

        fn run(&self, n: u64) {
            // SAFETY: `new` made this burst only where its features are there.
            unsafe { (self.work)(n) }
        }
    }

    fn has(feature: &str) -> bool {
        match feature {
            "avx2" => std::arch::is_x86_feature_detected!("avx2"),
            "fma" => std::arch::is_x86_feature_detected!("fma"),
            "avx512f" => std::arch::is_x86_feature_detected!("avx512f"),
            "avx512bw" => std::arch::is_x86_feature_detected!("avx512bw"),
            "avx512vnni" => std::arch::is_x86_feature_detected!("avx512vnni"),
            "avxvnni" => std::arch::is_x86_feature_detected!("avxvnni"),
            "avx512bf16" => std::arch::is_x86_feature_detected!("avx512bf16"),
            "amx" => amx_allowed(),
            other => unreachable!("no check for {other}"),
        }
    }

    /// A function running `n` rounds of twelve independent `$op`s on `$r`
    /// registers (`$r`0-11 accumulate from `$r`12 and `$r`13, which hold
    /// zeros; twelve chains cover the products' latency on two ports).
    macro_rules! op_loop {
        ($name:ident, $feat:literal, $zero:literal, $op:literal, $r:literal) => {
            /// # Safety
            /// The CPU must have the features named in `$feat`.
            unsafe fn $name(n: u64) {
                #[target_feature(enable = $feat)]
                unsafe fn inner(n: u64) {
                    let mut n = n;
                    // SAFETY: vector registers only; main checked the feature.
                    unsafe {
                        asm!(
                            concat!($zero, " ", $r, "12, ", $r, "12, ", $r, "12"),
                            concat!($zero, " ", $r, "13, ", $r, "13, ", $r, "13"),
                            "2:",
                            concat!($op, " ", $r, "0, ", $r, "12, ", $r, "13"),
                            concat!($op, " ", $r, "1, ", $r, "12, ", $r, "13"),
                            concat!($op, " ", $r, "2, ", $r, "12, ", $r, "13"),
                            concat!($op, " ", $r, "3, ", $r, "12, ", $r, "13"),
                            concat!($op, " ", $r, "4, ", $r, "12, ", $r, "13"),
                            concat!($op, " ", $r, "5, ", $r, "12, ", $r, "13"),
                            concat!($op, " ", $r, "6, ", $r, "12, ", $r, "13"),
                            concat!($op, " ", $r, "7, ", $r, "12, ", $r, "13"),
                            concat!($op, " ", $r, "8, ", $r, "12, ", $r, "13"),
                            concat!($op, " ", $r, "9, ", $r, "12, ", $r, "13"),
                            concat!($op, " ", $r, "10, ", $r, "12, ", $r, "13"),
                            concat!($op, " ", $r, "11, ", $r, "12, ", $r, "13"),
                            "dec {n}",
                            "jnz 2b",
                            // Leave no dirty upper halves for the SSE workload.
                            "vzeroupper",
                            n = inout(reg) n,
                            out("xmm0") _, out("xmm1") _, out("xmm2") _, out("xmm3") _,
                            out("xmm4") _, out("xmm5") _, out("xmm6") _, out("xmm7") _,
                            out("xmm8") _, out("xmm9") _, out("xmm10") _, out("xmm11") _,
                            out("xmm12") _, out("xmm13") _,
                            options(nostack, nomem),
                        );
                    }
                    black_box(n);
                }
                // SAFETY: as the caller promises.
                unsafe { inner(n) }
            }
        };
    }

    op_loop!(fma_ymm, "avx2,fma", "vpxor", "vfmadd231ps", "ymm");
    op_loop!(fma_zmm, "avx512f", "vpxord", "vfmadd231ps", "zmm");
    op_loop!(mul_zmm, "avx512f", "vpxord", "vmulps", "zmm");
    op_loop!(add_zmm, "avx512f", "vpxord", "vaddps", "zmm");
    op_loop!(int_add_zmm, "avx512f", "vpxord", "vpaddd", "zmm");
    op_loop!(madd_u8_zmm, "avx512f,avx512bw", "vpxord", "vpmaddubsw", "zmm");
    op_loop!(vnni_zmm, "avx512f,avx512vnni", "vpxord", "vpdpbusd", "zmm");
    op_loop!(vnni_ymm, "avx2,avxvnni", "vpxor", "{{vex}} vpdpbusd", "ymm");
    op_loop!(bf16_zmm, "avx512f,avx512bf16", "vpxord", "vdpbf16ps", "zmm");

    /// One round of tile products, then a scalar spin.
    ///
    /// # Safety
    /// As [`amx`].
    unsafe fn amx_once(n: u64) {
        // SAFETY: as the caller promises.
        unsafe { amx(1) };
        chain(n)
    }

    /// `n` rounds of four independent int8 tile products on zeroed 16 x 64
    /// tiles (`ldtilecfg` zeroes the accumulators).
    ///
    /// # Safety
    /// The CPU must have AMX-TILE and AMX-INT8 and the kernel must have
    /// granted the tile data permission ([`amx_allowed`]).
    unsafe fn amx(n: u64) {
        let mut config = [0u8; 64];
        config[0] = 1;
        for t in 0..8 {
            config[16 + 2 * t..18 + 2 * t].copy_from_slice(&64u16.to_le_bytes());
            config[48 + t] = 16;
        }
        let mut n = n;
        // SAFETY: AMX is allowed (as the caller promises); a valid palette-1
        // configuration: 16 rows of 64 bytes in tiles 0-7.
        unsafe {
            asm!(
                "ldtilecfg [{c}]",
                "tilezero tmm4",
                "tilezero tmm5",
                "2:",
                "tdpbusd tmm0, tmm4, tmm5",
                "tdpbusd tmm1, tmm4, tmm5",
                "tdpbusd tmm2, tmm4, tmm5",
                "tdpbusd tmm3, tmm4, tmm5",
                "dec {n}",
                "jnz 2b",
                "tilerelease",
                c = in(reg) config.as_ptr(),
                n = inout(reg) n,
                options(nostack),
            );
        }
        black_box(n);
    }

    /// The CPU has AMX-TILE and AMX-INT8, and the kernel lets this process
    /// use the tile registers.
    fn amx_allowed() -> bool {
        let leaf7 = std::arch::x86_64::__cpuid_count(7, 0);
        if leaf7.edx & (1 << 24) == 0 || leaf7.edx & (1 << 25) == 0 {
            return false;
        }
        const ARCH_REQ_XCOMP_PERM: libc::c_long = 0x1023;
        const XFEATURE_XTILEDATA: libc::c_long = 18;
        // SAFETY: a plain syscall with integer arguments.
        unsafe { libc::syscall(libc::SYS_arch_prctl, ARCH_REQ_XCOMP_PERM, XFEATURE_XTILEDATA) == 0 }
    }

    /// Rounds of `run` that take about `target`: from the fastest of five
    /// timings of at least 200 µs, since the machine's neighbours only ever
    /// slow a timing down.
    fn calibrate(run: impl Fn(u64), target: Duration) -> u64 {
        let mut n = 1000u64;
        loop {
            run(n / 10);
            let t = Instant::now();
            run(n);
            if t.elapsed() > Duration::from_micros(200) {
                break;
            }
            n *= 2;
        }
        let fastest = (0..5)
            .map(|_| {
                let t = Instant::now();
                run(n);
                t.elapsed().as_secs_f64()
            })
            .fold(f64::MAX, f64::min);
        ((n as f64) * target.as_secs_f64() / fastest).max(1.0) as u64
    }

    fn median(v: &mut [f64]) -> f64 {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    }

    pub fn main() {
        let b = Burst::new;
        let kinds: Vec<Burst> = [
            b("scalar spin", &[], chain, 0.0),
            b("FMA ymm", &["avx2", "fma"], fma_ymm, 12.0 * 8.0),
            b("FMA zmm", &["avx512f"], fma_zmm, 12.0 * 16.0),
            b("MUL zmm", &["avx512f"], mul_zmm, 0.0),
            b("ADD zmm", &["avx512f"], add_zmm, 0.0),
            b("integer ADD zmm", &["avx512f"], int_add_zmm, 0.0),
            b("PMADDUBSW zmm", &["avx512f", "avx512bw"], madd_u8_zmm, 12.0 * 64.0),
            b("VNNI PDPBUSD zmm", &["avx512f", "avx512vnni"], vnni_zmm, 12.0 * 64.0),
            b("AVX-VNNI PDPBUSD ymm", &["avx2", "avxvnni"], vnni_ymm, 12.0 * 32.0),
            b("DPBF16PS zmm", &["avx512f", "avx512bf16"], bf16_zmm, 12.0 * 32.0),
            b("AMX int8 tile products", &["amx"], amx, 4.0 * 16.0 * 16.0 * 64.0),
            b("4 AMX products, then spin", &["amx"], amx_once, 0.0),
        ]
        .into_iter()
        .flatten()
        .collect();
        let usage = || -> ! {
            eprintln!(
                "usage: core_speed [--burst-us N] [--work int|sse]  (N: whole µs, default 10; the workload: integer adds (default) or SSE float adds)"
            );
            std::process::exit(2)
        };
        let (mut burst_us, mut workload): (u64, fn(u64)) = (10, chain);
        let mut work_name = "integer adds";
        let mut args = std::env::args().skip(1);
        while let Some(a) = args.next() {
            match (a.as_str(), args.next()) {
                ("--burst-us", Some(v)) => burst_us = v.parse().unwrap_or_else(|_| usage()),
                ("--work", Some(v)) if v == "int" => (workload, work_name) = (chain, "integer adds"),
                ("--work", Some(v)) if v == "sse" => (workload, work_name) = (sse_chain, "SSE float adds"),
                _ => usage(),
            }
        }
        let burst_len = Duration::from_micros(burst_us);
        println!(
            "bursts of about {burst_us} µs, a workload of dependent {work_name} calibrated to about 40 µs (its times below)"
        );
        let rounds: Vec<u64> = kinds.iter().map(|b| calibrate(|n| b.run(n), burst_len)).collect();
        // The scalar workload: about 40 µs, a simulator step.
        let work = calibrate(workload, Duration::from_micros(40));

        // Alternation, kinds interleaved: burst, workload, burst, workload...
        let (blocks, per_block) = (40, 200);
        let mut times: Vec<Vec<f64>> = vec![Vec::new(); kinds.len()];
        let mut burst_times: Vec<Vec<f64>> = vec![Vec::new(); kinds.len()];
        for _ in 0..blocks {
            for (k, &b) in kinds.iter().enumerate() {
                let (mut w, mut bt) = (0.0, 0.0);
                for _ in 0..per_block {
                    let t = Instant::now();
                    b.run(rounds[k]);
                    let m = Instant::now();
                    workload(work);
                    let e = Instant::now();
                    bt += (m - t).as_secs_f64();
                    w += (e - m).as_secs_f64();
                }
                times[k].push(w / per_block as f64 * 1e6);
                burst_times[k].push(bt / per_block as f64 * 1e6);
            }
        }
        let base = median(&mut times[0].clone());
        println!("scalar workload after each kind of burst (median of {blocks} blocks of {per_block}):");
        for (k, &b) in kinds.iter().enumerate() {
            let m = median(&mut times[k]);
            // `median` left them sorted.
            let (lo, hi) = (times[k][blocks / 10], times[k][blocks - 1 - blocks / 10]);
            let burst = median(&mut burst_times[k]);
            let rate = match b.macs * rounds[k] as f64 / burst / 1e3 {
                0.0 => String::new(),
                r => format!(", {r:6.1} G multiply-adds/s"),
            };
            println!(
                "  {:28} burst {:5.1} us, workload {:5.1} us (p10-p90 {:5.1}-{:5.1}), {:+5.1}% against the spin{rate}",
                b.name,
                burst,
                m,
                lo,
                hi,
                (m / base - 1.0) * 100.0
            );
        }

        // Recovery: 200 rounds of burst and workload, one more burst, then the
        // scalar chain timed in 2 µs pieces for 1 ms; kinds interleaved.
        let piece = calibrate(workload, Duration::from_micros(2));
        let edges = [
            0.0, 10.0, 20.0, 30.0, 40.0, 50.0, 60.0, 70.0, 80.0, 100.0, 150.0, 300.0, 1000.0,
        ];
        let trials = 30;
        let mut bins: Vec<Vec<Vec<f64>>> = vec![vec![Vec::new(); edges.len() - 1]; kinds.len()];
        for _ in 0..trials {
            for (k, &b) in kinds.iter().enumerate() {
                for _ in 0..200 {
                    b.run(rounds[k]);
                    workload(work);
                }
                b.run(rounds[k]);
                let start = Instant::now();
                loop {
                    let t = Instant::now();
                    workload(piece);
                    let e = Instant::now();
                    let since = (t - start).as_secs_f64() * 1e6;
                    if since >= edges[edges.len() - 1] {
                        break;
                    }
                    let i = edges.iter().rposition(|&x| x <= since).unwrap_or(0);
                    bins[k][i].push((e - t).as_secs_f64() * 1e6);
                }
            }
        }
        let medians: Vec<Vec<f64>> = bins
            .iter_mut()
            .map(|b| {
                b.iter_mut()
                    .map(|v| if v.is_empty() { f64::NAN } else { median(v) })
                    .collect()
            })
            .collect();
        println!(
            "a 2 us scalar piece, by µs since the last burst: % slower than after the spin (median over {trials} trials)"
        );
        let head: Vec<String> = edges
            .windows(2)
            .map(|w| format!("{:>9}", format!("{}-{}", w[0], w[1])))
            .collect();
        println!("  {:28} {}", "", head.join(""));
        for (k, &b) in kinds.iter().enumerate() {
            let cells: Vec<String> = medians[k]
                .iter()
                .zip(&medians[0])
                .map(|(m, s)| format!("{:>+9.1}", (m / s - 1.0) * 100.0))
                .collect();
            println!("  {:28} {}", b.name, cells.join(""));
        }
    }
}
