//! bf16 inference on Intel AMX tiles, for the behaviour policy's many small
//! forward passes (primitive candidates and their critic scores).
//!
//! What it is: an MLP forward pass whose matrix products run on AMX
//! (`TDPBF16PS`: bf16 inputs, f32 accumulation) with the weights packed once
//! per set of weights and cached; bias, ReLU and tanh stay in f32. Results
//! differ from the f32 pass by bf16 rounding of the inputs of each layer
//! (about 3 significant digits), which is harmless for choosing among
//! candidates but not meant for training or for measuring success.
//! What it is not: a general GEMM, or used anywhere without AMX: [`forward`]
//! answers `None` on CPUs (or kernels) without AMX, or when `QMP_AMX=0`, and
//! the caller keeps its f32 path.

use std::arch::asm;
use std::sync::{Arc, Mutex, OnceLock};

use candle_core::TensorId;

use crate::Result;
use crate::mlp::{Activation, Mlp};
use crate::tensor::with_f32;

/// Rows and bf16 columns of one A tile; columns of one C tile.
const TILE_ROWS: usize = 16;
const TILE_K: usize = 32;
const TILE_N: usize = 16;
/// How many packed networks stay cached (learner actor and critic, target
/// actor, a few primitives).
const CACHE: usize = 16;

/// Whether this process may use AMX: the CPU has AMX-TILE and AMX-BF16 (and
/// AVX-512 F, BW and BF16, which every AMX CPU has), the kernel granted the tile
/// data permission, and `QMP_AMX` is not `0`.
pub fn available() -> bool {
    static OK: OnceLock<bool> = OnceLock::new();
    *OK.get_or_init(|| {
        if std::env::var("QMP_AMX").is_ok_and(|v| v == "0") {
            return false;
        }
        let leaf7 = std::arch::x86_64::__cpuid_count(7, 0);
        let (tile, bf16) = (leaf7.edx & (1 << 24) != 0, leaf7.edx & (1 << 22) != 0);
        let avx512 = std::arch::is_x86_feature_detected!("avx512f")
            && std::arch::is_x86_feature_detected!("avx512bw")
            && std::arch::is_x86_feature_detected!("avx512bf16");
        if !(tile && bf16 && avx512) {
            return false;
        }
        const ARCH_REQ_XCOMP_PERM: libc::c_long = 0x1023;
        const XFEATURE_XTILEDATA: libc::c_long = 18;
        // SAFETY: a plain syscall with integer arguments; it only changes
        // which XSAVE features this process may use.
        unsafe { libc::syscall(libc::SYS_arch_prctl, ARCH_REQ_XCOMP_PERM, XFEATURE_XTILEDATA) == 0 }
    })
}

/// A zero-initialised buffer of `u16` or `f32` that starts on a 64-byte
/// boundary. Tile loads whose rows straddle cache lines run about three
/// times slower (`cargo run --release -p qmp-nets --example amx_tile_loads`:
/// 17-21 against 5.5-8 ns per 1 KB tile on this project's Xeon), and the
/// allocator only promises 16 bytes.
struct Aligned<T> {
    lines: Vec<Line>,
    len: usize,
    _t: std::marker::PhantomData<T>,
}

#[derive(Clone, Copy)]
#[repr(C, align(64))]
struct Line([u8; 64]);

/// Element types for which all-zero bytes are a valid value.
trait Plain: Copy {}
impl Plain for u16 {}
impl Plain for f32 {}

impl<T: Plain> Aligned<T> {
    fn zeroed(len: usize) -> Self {
        let lines = vec![Line([0; 64]); (len * size_of::<T>()).div_ceil(64)];
        Aligned {
            lines,
            len,
            _t: std::marker::PhantomData,
        }
    }

    /// At least `len` elements; the contents are unspecified after growth.
    fn ensure(&mut self, len: usize) {
        if self.len < len {
            *self = Self::zeroed(len);
        }
    }
}

impl<T: Plain> Default for Aligned<T> {
    fn default() -> Self {
        Self::zeroed(0)
    }
}

impl<T: Plain> std::ops::Deref for Aligned<T> {
    type Target = [T];
    fn deref(&self) -> &[T] {
        // SAFETY: `lines` holds at least `len` elements' bytes, 64-byte
        // aligned (so aligned for `T`), all valid values of a `Plain` type.
        unsafe { std::slice::from_raw_parts(self.lines.as_ptr().cast(), self.len) }
    }
}

impl<T: Plain> std::ops::DerefMut for Aligned<T> {
    fn deref_mut(&mut self) -> &mut [T] {
        // SAFETY: as in `deref`, and `self` is borrowed mutably.
        unsafe { std::slice::from_raw_parts_mut(self.lines.as_mut_ptr().cast(), self.len) }
    }
}

/// One layer, packed: weights in AMX's pair-interleaved bf16 layout,
/// `(n block, k block)` tiles of 16 rows x 64 bytes, zero-padded.
struct PackedLayer {
    /// Padded input width (multiple of 32).
    kp: usize,
    /// Output width and padded width (multiple of 32 between hidden layers,
    /// of 16 at the output).
    n: usize,
    np: usize,
    w: Aligned<u16>,
    b: Vec<f32>,
}

/// A network packed for [`forward`].
struct Packed {
    input: usize,
    layers: Vec<PackedLayer>,
    out: Activation,
}

/// `x` rounded to the nearest bf16 (ties to even).
fn bf16(x: f32) -> u16 {
    let u = x.to_bits();
    if x.is_nan() {
        return (u >> 16) as u16 | 0x40;
    }
    // Finite and infinite values: no overflow, since the largest finite
    // magnitude rounds up to infinity at most.
    ((u + 0x7fff + ((u >> 16) & 1)) >> 16) as u16
}

fn round_up(x: usize, m: usize) -> usize {
    x.div_ceil(m) * m
}

fn pack(mlp: &Mlp) -> Result<Packed> {
    let last = mlp.layers.len() - 1;
    let mut layers = Vec::with_capacity(mlp.layers.len());
    let mut prev_n = mlp.input_dim();
    for (i, l) in mlp.layers.iter().enumerate() {
        let (k, n) = (l.w.dims()[0], l.w.dims()[1]);
        // The kernel reads each layer's input with the previous layer's
        // padded width: a network whose widths do not chain is refused here.
        if k != prev_n || l.b.elem_count() != n {
            let msg = format!("layer {i}: weights {k}x{n}, bias {}, input {prev_n}", l.b.elem_count());
            return Err(candle_core::Error::Msg(msg).into());
        }
        prev_n = n;
        let kp = round_up(k, TILE_K);
        let np = round_up(n, if i == last { TILE_N } else { TILE_K });
        let (kb, nb) = (kp / TILE_K, np / TILE_N);
        let mut w = Aligned::<u16>::zeroed(kp * np);
        // In the order of the packed tiles, so that the writes run
        // sequentially and each read takes 16 adjacent weights of one row
        // (the learner's weights change every episode: this runs often).
        with_f32(&l.w, |src| {
            for (t, tile) in w.chunks_exact_mut(TILE_ROWS * TILE_K).enumerate() {
                let (nblock, kblock) = (t / kb, t % kb);
                let c0 = nblock * TILE_N;
                let cols = n.saturating_sub(c0).min(TILE_N);
                if cols == 0 {
                    // Padding columns only: they stay zero.
                    continue;
                }
                let row = |r: usize| (r < k).then(|| &src[r * n + c0..r * n + c0 + cols]);
                for (pair, dst) in tile.chunks_exact_mut(TILE_K).enumerate() {
                    let r = kblock * TILE_K + pair * 2;
                    if let Some(even) = row(r) {
                        // SAFETY: `available` checked AVX-512 F, BW and BF16;
                        // `even` and `odd` hold `cols` <= 16 weights, `dst` 32.
                        unsafe { pair_row(even, row(r + 1), dst.try_into().expect("32 per tile row")) };
                    }
                }
            }
        })?;
        debug_assert_eq!(w.len(), nb * kb * TILE_ROWS * TILE_K);
        let mut b = with_f32(&l.b, <[f32]>::to_vec)?;
        b.resize(np, 0.0);
        layers.push(PackedLayer { kp, n, np, w, b });
    }
    Ok(Packed {
        input: mlp.input_dim(),
        layers,
        out: mlp.out,
    })
}

/// One row of a weight tile: `dst[2c] = bf16(even[c])`, `dst[2c + 1] =
/// bf16(odd[c])` (zero where `odd` is `None` or past the weights), with the
/// CPU's conversion (round to nearest even, denormals to zero).
///
/// # Safety
/// AVX-512 F, BW and BF16 must be [`available`]; `even` (and `odd`) hold at
/// most 16 weights.
#[target_feature(enable = "avx512f,avx512bw,avx512bf16")]
unsafe fn pair_row(even: &[f32], odd: Option<&[f32]>, dst: &mut [u16; 32]) {
    use std::arch::x86_64::*;
    debug_assert!(even.len() <= 16 && odd.is_none_or(|o| o.len() == even.len()));
    let mask = (1u32 << even.len()).wrapping_sub(1) as __mmask16;
    // SAFETY: masked loads read only the first `even.len()` elements; the
    // store writes 64 bytes into `dst`.
    unsafe {
        let e = _mm512_maskz_loadu_ps(mask, even.as_ptr());
        let o = odd.map_or(_mm512_setzero_ps(), |o| _mm512_maskz_loadu_ps(mask, o.as_ptr()));
        // Low 16 lanes: `even`, high 16: `odd`; then interleave them.
        let both: __m512i = std::mem::transmute(_mm512_cvtne2ps_pbh(o, e));
        let interleave = _mm512_set_epi16(
            31, 15, 30, 14, 29, 13, 28, 12, 27, 11, 26, 10, 25, 9, 24, 8, 23, 7, 22, 6, 21, 5, 20, 4, 19, 3, 18, 2, 17,
            1, 16, 0,
        );
        _mm512_storeu_si512(dst.as_mut_ptr().cast(), _mm512_permutexvar_epi16(interleave, both));
    }
}

/// The packed form of `mlp`, from the cache when its weights are the same
/// tensors as when it was packed (candle tensors are immutable: new weights
/// are new tensors with new ids).
fn packed(mlp: &Mlp) -> Result<Arc<Packed>> {
    type Cache = Mutex<Vec<(Vec<TensorId>, Arc<Packed>)>>;
    static CACHED: OnceLock<Cache> = OnceLock::new();
    let key: Vec<TensorId> = mlp.layers.iter().flat_map(|l| [l.w.id(), l.b.id()]).collect();
    let cache = CACHED.get_or_init(|| Mutex::new(Vec::new()));
    {
        let mut c = cache.lock().expect("cache lock");
        if let Some(i) = c.iter().position(|(k, _)| *k == key) {
            // Most recently used last.
            let hit = c.remove(i);
            let p = hit.1.clone();
            c.push(hit);
            return Ok(p);
        }
    }
    // Packed outside the lock: other threads' networks need not wait.
    let p = Arc::new(pack(mlp)?);
    let mut c = cache.lock().expect("cache lock");
    if c.len() == CACHE {
        c.remove(0);
    }
    c.push((key, p.clone()));
    Ok(p)
}

/// The output of `mlp` for `rows` rows of `x` (row-major, `mlp`'s input
/// width), computed on AMX in bf16; `None` without AMX (see [`available`]).
pub fn forward(mlp: &Mlp, x: &[f32], rows: usize) -> Result<Option<Vec<f32>>> {
    if !available() || rows == 0 {
        return Ok(None);
    }
    let p = packed(mlp)?;
    if x.len() != rows * p.input {
        let msg = format!("{} inputs for {rows} rows of {}", x.len(), p.input);
        return Err(candle_core::Error::Msg(msg).into());
    }
    // SAFETY: `available` checked AMX and AVX-512 (F, BW, BF16).
    Ok(Some(unsafe { run(&p, x, rows) }))
}

thread_local! {
    /// Per-thread scratch: layer inputs (bf16) and outputs (f32), reused
    /// across calls so that a pass allocates only its result.
    static SCRATCH: std::cell::RefCell<(Aligned<u16>, Aligned<u16>, Aligned<f32>)> = Default::default();
}

/// The pass itself, compiled for AVX-512 so that the bias, ReLU and bf16
/// conversion between the tile products run 16 lanes wide.
///
/// # Safety
/// AMX and AVX-512 F and BW must be [`available`]; `x` holds `rows` rows of `p.input`.
#[target_feature(enable = "avx512f,avx512bw")]
unsafe fn run(p: &Packed, x: &[f32], rows: usize) -> Vec<f32> {
    SCRATCH.with_borrow_mut(|(a, next, c)| {
        // Whole row tiles; padding rows are computed and dropped.
        let mp = round_up(rows, TILE_ROWS);
        let kp0 = p.layers[0].kp;
        // The first input is zeroed: its padding columns meet zero weights,
        // and must not hold infinities that would make NaNs of them.
        a.ensure(mp * kp0);
        a[..mp * kp0].fill(0);
        for (dst, src) in a.chunks_exact_mut(kp0).zip(x.chunks_exact(p.input)) {
            for (d, &s) in dst.iter_mut().zip(src) {
                *d = bf16(s);
            }
        }
        let last = p.layers.len() - 1;
        // One tile configuration for the whole pass (loading one costs about
        // 200 cycles, as much as a dozen tile products).
        let config = tile_config(rows);
        // SAFETY: AMX is available; `config` is a valid palette-1 configuration.
        unsafe { asm!("ldtilecfg [{}]", in(reg) config.0.as_ptr(), options(nostack, readonly)) };
        for (i, l) in p.layers.iter().enumerate() {
            // Only the real rows of `next` are written: its padding rows keep
            // what earlier passes left there. They feed only padding rows of
            // the products (rows do not mix), which are dropped, or, within
            // one row tile, are not read at all.
            c.ensure(mp * l.np);
            // SAFETY: `a` holds mp x kp bf16, `l.w` (np / 16) x (kp / 32)
            // tiles, `c` at least mp x np f32: the sizes the kernel touches.
            unsafe { matmul(a, l, c, mp) };
            if i < last {
                next.ensure(mp * l.np);
                for (dst, src) in next.chunks_exact_mut(l.np).zip(c[..rows * l.np].chunks_exact(l.np)) {
                    for ((d, &s), &b) in dst.iter_mut().zip(src).zip(&l.b) {
                        *d = bf16((s + b).max(0.0));
                    }
                }
                std::mem::swap(a, next);
            }
        }
        // SAFETY: AMX is available; no tile is used after this.
        unsafe { asm!("tilerelease", options(nostack, nomem)) };
        let l = &p.layers[last];
        let mut out = Vec::with_capacity(rows * l.n);
        for row in c.chunks_exact(l.np).take(rows) {
            out.extend(row[..l.n].iter().zip(&l.b).map(|(&s, &b)| match p.out {
                Activation::Linear => s + b,
                Activation::Tanh => (s + b).tanh(),
            }));
        }
        out
    })
}

/// A tile configuration: palette 1, tiles of 64 bytes per row.
#[repr(C, align(64))]
struct TileConfig([u8; 64]);

/// The configuration for a pass over `rows` rows. Past one row tile every
/// tile has 16 rows. Within one (the switch's usual case) the accumulators
/// `tmm0`-`tmm3` and the input tile `tmm4` take only the real rows: the tile
/// unit's time and the input loads shrink with them. The weight tiles
/// `tmm5`-`tmm7` always have 16 rows (32 input columns in pairs).
fn tile_config(rows: usize) -> TileConfig {
    let short = rows.clamp(1, TILE_ROWS) as u8;
    let mut c = [0u8; 64];
    c[0] = 1;
    for t in 0..8 {
        c[16 + 2 * t] = 64;
        c[48 + t] = if t < 5 && rows < TILE_ROWS {
            short
        } else {
            TILE_ROWS as u8
        };
    }
    TileConfig(c)
}

/// Zeroes the accumulator tiles `tmm0`-`tmm3`.
///
/// # Safety
/// AMX must be [`available`] and a tile configuration loaded.
#[inline(always)]
unsafe fn zero_accumulators() {
    // SAFETY: as the caller promises; touches tile registers only.
    unsafe {
        asm!(
            "tilezero tmm0",
            "tilezero tmm1",
            "tilezero tmm2",
            "tilezero tmm3",
            options(nostack, nomem)
        )
    };
}

/// `c = a * w` for `a` (mp x kp bf16, row-major), `w` packed, `c` (mp x np
/// f32, row-major): two row tiles by two column tiles at a time (one where
/// an odd last one is left), so that each tile loaded serves two products;
/// a lone row tile takes four column tiles at a time while four are left.
///
/// # Safety
/// AMX must be [`available`] and [`tile_config`]`(rows)` loaded, `mp` the
/// rows rounded up to 16; `a`, `c` of the sizes above. With one row tile only
/// the real rows of `a` are read and of `c` written; the 2x2 path (which
/// uses `tmm5` as a second input tile) runs only with two or more.
#[inline]
unsafe fn matmul(a: &[u16], l: &PackedLayer, c: &mut [f32], mp: usize) {
    let (kb, nb, mb) = (l.kp / TILE_K, l.np / TILE_N, mp / TILE_ROWS);
    debug_assert!(a.len() >= mp * l.kp && c.len() >= mp * l.np && mp.is_multiple_of(TILE_ROWS));
    let a_stride = l.kp * 2;
    let c_stride = l.np * 4;
    let tile_bytes = TILE_ROWS * TILE_K;
    // SAFETY (whole block): every address below lies inside `a`, `l.w` or
    // `c` by the size relations above; tiles are only touched in this function.
    unsafe {
        let mut m = 0;
        while m < mb {
            let two_m = m + 1 < mb;
            let a0 = a.as_ptr().add(m * TILE_ROWS * l.kp);
            let a1 = a.as_ptr().add((m + usize::from(two_m)) * TILE_ROWS * l.kp);
            let mut n = 0;
            // A single row tile (the switch's usual case: up to 16
            // candidates) has no second A tile to share B loads with; four
            // column tiles at a time keep four independent accumulations in
            // flight instead of two.
            while !two_m && n + 4 <= nb {
                let b = l.w.as_ptr().add(n * kb * tile_bytes);
                let bs = kb * tile_bytes;
                zero_accumulators();
                for k in 0..kb {
                    let (ka, kw) = (k * TILE_K, k * tile_bytes);
                    asm!(
                        "tileloadd tmm4, [{a0} + {sa}*1]",
                        "tileloadd tmm5, [{b0} + {sb}*1]",
                        "tileloadd tmm6, [{b1} + {sb}*1]",
                        "tdpbf16ps tmm0, tmm4, tmm5",
                        "tileloadd tmm7, [{b2} + {sb}*1]",
                        "tdpbf16ps tmm1, tmm4, tmm6",
                        "tileloadd tmm5, [{b3} + {sb}*1]",
                        "tdpbf16ps tmm2, tmm4, tmm7",
                        "tdpbf16ps tmm3, tmm4, tmm5",
                        a0 = in(reg) a0.add(ka),
                        b0 = in(reg) b.add(kw),
                        b1 = in(reg) b.add(bs + kw),
                        b2 = in(reg) b.add(2 * bs + kw),
                        b3 = in(reg) b.add(3 * bs + kw),
                        sa = in(reg) a_stride,
                        sb = in(reg) 64usize,
                        options(nostack, readonly),
                    );
                }
                let c0 = c.as_mut_ptr().add(m * TILE_ROWS * l.np + n * TILE_N);
                asm!(
                    "tilestored [{c0} + {s}*1], tmm0",
                    "tilestored [{c1} + {s}*1], tmm1",
                    "tilestored [{c2} + {s}*1], tmm2",
                    "tilestored [{c3} + {s}*1], tmm3",
                    c0 = in(reg) c0,
                    c1 = in(reg) c0.add(TILE_N),
                    c2 = in(reg) c0.add(2 * TILE_N),
                    c3 = in(reg) c0.add(3 * TILE_N),
                    s = in(reg) c_stride,
                    options(nostack),
                );
                n += 4;
            }
            while n < nb {
                let two_n = n + 1 < nb;
                let b0 = l.w.as_ptr().add(n * kb * tile_bytes);
                let b1 = l.w.as_ptr().add((n + usize::from(two_n)) * kb * tile_bytes);
                zero_accumulators();
                for k in 0..kb {
                    let (ka, kw) = (k * TILE_K, k * tile_bytes);
                    asm!(
                        "tileloadd tmm4, [{a0} + {sa}*1]",
                        "tileloadd tmm6, [{b0} + {sb}*1]",
                        "tdpbf16ps tmm0, tmm4, tmm6",
                        a0 = in(reg) a0.add(ka),
                        b0 = in(reg) b0.add(kw),
                        sa = in(reg) a_stride,
                        sb = in(reg) 64usize,
                        options(nostack, readonly),
                    );
                    if two_m {
                        asm!(
                            "tileloadd tmm5, [{a1} + {sa}*1]",
                            "tdpbf16ps tmm2, tmm5, tmm6",
                            a1 = in(reg) a1.add(ka),
                            sa = in(reg) a_stride,
                            options(nostack, readonly),
                        );
                    }
                    if two_n {
                        asm!(
                            "tileloadd tmm7, [{b1} + {sb}*1]",
                            "tdpbf16ps tmm1, tmm4, tmm7",
                            b1 = in(reg) b1.add(kw),
                            sb = in(reg) 64usize,
                            options(nostack, readonly),
                        );
                        if two_m {
                            asm!("tdpbf16ps tmm3, tmm5, tmm7", options(nostack, nomem));
                        }
                    }
                }
                let c0 = c.as_mut_ptr().add(m * TILE_ROWS * l.np + n * TILE_N);
                let c1 = c.as_mut_ptr().add((m + 1) * TILE_ROWS * l.np + n * TILE_N);
                let s = c_stride;
                asm!("tilestored [{c0} + {s}*1], tmm0", c0 = in(reg) c0, s = in(reg) s, options(nostack));
                if two_n {
                    let c0 = c0.add(TILE_N);
                    asm!("tilestored [{c0} + {s}*1], tmm1", c0 = in(reg) c0, s = in(reg) s, options(nostack));
                }
                if two_m {
                    asm!("tilestored [{c1} + {s}*1], tmm2", c1 = in(reg) c1, s = in(reg) s, options(nostack));
                    if two_n {
                        let c1 = c1.add(TILE_N);
                        asm!("tilestored [{c1} + {s}*1], tmm3", c1 = in(reg) c1, s = in(reg) s, options(nostack));
                    }
                }
                n += if two_n { 2 } else { 1 };
            }
            m += if two_m { 2 } else { 1 };
        }
    }
}

#[cfg(test)]
mod tests {
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    use super::*;
    use crate::tensor::from_vec;

    #[test]
    fn bf16_rounds_to_nearest_even() {
        assert_eq!(bf16(1.0), 0x3f80);
        assert_eq!(bf16(-2.0), 0xc000);
        // 1 + 2^-8 lies halfway between 1 and the next bf16: ties go to even (1.0).
        assert_eq!(bf16(1.0 + 1.0 / 256.0), 0x3f80);
        assert_eq!(bf16(1.0 + 3.0 / 256.0), 0x3f82);
        assert_eq!(bf16(f32::INFINITY), 0x7f80);
        assert!(f32::from_bits(u32::from(bf16(f32::NAN)) << 16).is_nan());
    }

    /// Networks of the switch's shapes (odd widths, both outputs) and batch
    /// sizes that are not multiples of the tiles: the AMX pass agrees with
    /// the f32 pass to bf16 precision. Skipped (passes) without AMX.
    #[test]
    fn amx_forward_matches_f32() {
        if !available() {
            eprintln!("no AMX here: nothing to compare");
            return;
        }
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        for (sizes, out, rows) in [
            (vec![32, 256, 256, 256, 1], Activation::Linear, 179),
            (vec![13, 256, 256, 256, 4], Activation::Tanh, 7),
            (vec![40, 48, 4], Activation::Tanh, 33),
            (vec![40, 80, 80, 4], Activation::Tanh, 48),
            (vec![5, 3], Activation::Linear, 1),
        ] {
            let mut mlp = Mlp::new(&sizes, out, &mut rng).unwrap();
            // Non-zero biases, so that their padding and order are tested too.
            for l in &mut mlp.layers {
                let n = l.b.elem_count();
                l.b = from_vec((0..n).map(|j| (j as f32 * 0.37).sin() * 0.1).collect(), &[n]).unwrap();
            }
            let x: Vec<f32> = (0..rows * sizes[0])
                .map(|i| ((i * 7919) % 1000) as f32 / 250.0 - 2.0)
                .collect();
            let exact = mlp.forward(&from_vec(x.clone(), &[rows, sizes[0]]).unwrap()).unwrap();
            let exact: Vec<f32> = exact.flatten_all().unwrap().to_vec1().unwrap();
            let fast = forward(&mlp, &x, rows).unwrap().expect("AMX is available");
            assert_eq!(fast.len(), exact.len());
            let scale = exact.iter().fold(0.0f32, |m, v| m.max(v.abs())).max(1e-3);
            let worst = fast
                .iter()
                .zip(&exact)
                .map(|(f, e)| (f - e).abs())
                .fold(0.0f32, f32::max);
            assert!(
                worst <= 0.02 * scale,
                "{sizes:?}: worst error {worst} against scale {scale}"
            );
            // The same weights again come from the cache and give the same numbers.
            assert_eq!(forward(&mlp, &x, rows).unwrap().unwrap(), fast);
            // Inputs of the wrong width are an error, not a panic.
            assert!(forward(&mlp, &x[1..], rows).is_err());
            // A pass leaves its rows in the scratch, where the next, smaller
            // pass has its padding rows; even infinite ones stay out of the
            // real rows.
            let huge = vec![f32::MAX; 40 * sizes[0]];
            forward(&mlp, &huge, 40).unwrap();
            let few = rows.min(3);
            let again = forward(&mlp, &x[..few * sizes[0]], few).unwrap().unwrap();
            assert_eq!(again, fast[..again.len()], "{sizes:?}: padding rows leaked");
        }
    }

    #[test]
    fn networks_whose_widths_do_not_chain_are_refused() {
        if !available() {
            return;
        }
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let mut mlp = Mlp::new(&[3, 40, 2], Activation::Linear, &mut rng).unwrap();
        mlp.layers[1] = Mlp::new(&[70, 2], Activation::Linear, &mut rng)
            .unwrap()
            .layers
            .remove(0);
        assert!(forward(&mlp, &[0.0; 3], 1).is_err());
    }

    #[test]
    fn new_weights_are_packed_anew() {
        if !available() {
            return;
        }
        let mut rng = ChaCha8Rng::seed_from_u64(8);
        let mut mlp = Mlp::new(&[3, 32, 1], Activation::Linear, &mut rng).unwrap();
        let x = [0.5, -1.0, 2.0];
        let before = forward(&mlp, &x, 1).unwrap().unwrap();
        let l = &mut mlp.layers[1];
        l.b = from_vec(vec![10.0], &[1]).unwrap();
        let after = forward(&mlp, &x, 1).unwrap().unwrap();
        assert!((after[0] - before[0] - 10.0).abs() < 1e-3, "{before:?} -> {after:?}");
    }
}
