//! How fast AMX tile loads run when their 64-byte rows start on a cache
//! line and when they straddle two: the measurement behind `amx.rs` keeping
//! its packed weights and scratch 64-byte aligned.
//!
//! `cargo run --release --manifest-path lab/Cargo.toml --example amx_tile_loads` prints one line
//! per buffer size and alignment, in nanoseconds per 1 KB tile (a tile load
//! and a `TDPBF16PS` that uses it). Needs a CPU with AMX (Linux, x86-64).
//! It drives the tiles itself, so it needs no kernel selection
//! (`qmp_nets::amx::select`); the `QMP_AMX=0` that turned it off until
//! 2026-12-18, when the variable was replaced by the `switch_kernel` key,
//! no longer applies.

#[cfg(all(target_arch = "x86_64", target_os = "linux"))]
fn main() {
    use std::arch::asm;
    use std::time::Instant;

    #[repr(C, align(64))]
    struct Config([u8; 64]);
    if !qmp_nets::amx::available() {
        eprintln!("this CPU has no AMX: nothing to measure");
        return;
    }
    let mut c = [0u8; 64];
    c[0] = 1;
    for t in 0..8 {
        c[16 + 2 * t] = 64;
        c[48 + t] = 16;
    }
    let config = Config(c);
    let a = vec![0u16; 16 * 32];
    for kib in [16usize, 256, 1024, 4096] {
        for misalign in [0usize, 16] {
            // `misalign` bytes past a cache-line boundary.
            let raw = vec![0u8; kib * 1024 + 128];
            let start = raw.as_ptr().align_offset(64) + misalign;
            let buf = &raw[start..start + kib * 1024];
            let reps = (400_000 / kib).max(4);
            let t = Instant::now();
            // SAFETY: AMX is available; every tile load reads 16 rows of 64
            // bytes inside `buf` (or `a`), and the tiles are released after.
            unsafe {
                asm!("ldtilecfg [{}]", in(reg) config.0.as_ptr());
                asm!("tilezero tmm0", "tileloadd tmm4, [{} + {}*1]", in(reg) a.as_ptr(), in(reg) 64usize);
                for _ in 0..reps {
                    for tile in buf.chunks_exact(1024) {
                        asm!(
                            "tileloadd tmm5, [{p} + {s}*1]",
                            "tdpbf16ps tmm0, tmm4, tmm5",
                            p = in(reg) tile.as_ptr(),
                            s = in(reg) 64usize,
                        );
                    }
                }
                asm!("tilerelease");
            }
            let ns = t.elapsed().as_secs_f64() * 1e9 / (reps * kib) as f64;
            println!("{{\"buffer_kib\":{kib},\"row_offset_bytes\":{misalign},\"ns_per_tile\":{ns:.1}}}");
        }
    }
}

#[cfg(not(all(target_arch = "x86_64", target_os = "linux")))]
fn main() {
    eprintln!("AMX tile loads: x86-64 Linux only");
}
