//! Low-precision inference on Intel AMX tiles, for the behaviour policy's
//! many small forward passes (primitive candidates and their critic scores).
//!
//! What it is: an MLP forward pass whose matrix products run on AMX tiles
//! with the weights packed once per set of weights and cached. With
//! [`SwitchKernel::AmxInt8`] the hidden-to-hidden layers, which hold nearly
//! all of the weights, run in int8 (`TDPBUSD`: inputs as u8 with one scale
//! per row, weights as s8 with one scale per output column, i32 sums), and
//! the first and last layers in bf16 (`TDPBF16PS`, f32 sums);
//! [`SwitchKernel::AmxBf16`] keeps every layer in bf16. Bias, ReLU and tanh
//! stay in f32. Results differ from
//! the f32 pass by the rounding of each layer's inputs and weights (a few
//! parts in a thousand of the largest value in each row or column), which is
//! harmless for choosing among candidates but not meant for training or for
//! measuring success.
//! What it is not: a general GEMM, or used unless asked for: a program opts
//! in with [`select`] (which refuses a kernel this machine cannot run), and
//! until then [`forward`] answers `None` and the caller keeps its f32 path.

// The AMX tile instructions and the system call that grants them are
// unsafe by nature; each use says why it is sound.
#![allow(unsafe_code)]

use std::arch::asm;
use std::arch::x86_64::*;
use std::sync::{Arc, Mutex, OnceLock};

use candle_core::TensorId;

pub use crate::kernel::{kernel_name, select};
use crate::mlp::{Activation, Mlp};
use crate::tensor::with_f32;
use crate::{Result, SwitchKernel};

/// Rows of one A tile; bf16 and int8 values in one 64-byte tile row;
/// columns of one C tile; bytes of one tile.
const TILE_ROWS: usize = 16;
const TILE_K_BF16: usize = 32;
const TILE_K_INT8: usize = 64;
const TILE_N: usize = 16;
const TILE_BYTES: usize = 1024;
/// How many packed networks stay cached (learner actor and critic, target
/// actor, a few primitives).
const CACHE: usize = 16;

/// Whether the CPU has AMX-TILE and AMX-BF16, and AVX-512 F, BW and BF16
/// (which every AMX CPU has).
fn cpu_has_amx() -> bool {
    let leaf7 = std::arch::x86_64::__cpuid_count(7, 0);
    let (tile, bf16) = (leaf7.edx & (1 << 24) != 0, leaf7.edx & (1 << 22) != 0);
    let avx512 = std::arch::is_x86_feature_detected!("avx512f")
        && std::arch::is_x86_feature_detected!("avx512bw")
        && std::arch::is_x86_feature_detected!("avx512bf16");
    tile && bf16 && avx512
}

/// Whether this process can use AMX: the CPU has it ([`cpu_has_amx`]) and
/// the operating-system kernel granted the tile data permission. Asked once.
pub fn available() -> bool {
    static OK: OnceLock<bool> = OnceLock::new();
    *OK.get_or_init(|| {
        if !cpu_has_amx() {
            return false;
        }
        const ARCH_REQ_XCOMP_PERM: libc::c_long = 0x1023;
        const XFEATURE_XTILEDATA: libc::c_long = 18;
        // SAFETY: a plain syscall with integer arguments; it only changes
        // which XSAVE features this process may use.
        unsafe { libc::syscall(libc::SYS_arch_prctl, ARCH_REQ_XCOMP_PERM, XFEATURE_XTILEDATA) == 0 }
    })
}

/// Whether the CPU has AMX-INT8 (`TDPBUSD`). Asked once: `CPUID` traps to
/// the hypervisor in a virtual machine (about 10 µs, as much as a pass).
fn int8_available() -> bool {
    static OK: OnceLock<bool> = OnceLock::new();
    *OK.get_or_init(|| std::arch::x86_64::__cpuid_count(7, 0).edx & (1 << 25) != 0)
}

/// Why this machine cannot run `kernel`, for [`select`]'s error; `None`
/// where it can (f32 always).
pub(crate) fn missing(kernel: SwitchKernel) -> Option<&'static str> {
    let cpu = match kernel {
        SwitchKernel::F32 => return None,
        SwitchKernel::AmxBf16 => cpu_has_amx(),
        SwitchKernel::AmxInt8 => cpu_has_amx() && int8_available(),
    };
    if !cpu {
        Some("this CPU has none")
    } else if !available() {
        Some("Linux refused this process the AMX tile-data permission (granted from Linux 5.16 on)")
    } else {
        None
    }
}

/// The AMX kernel [`forward`] uses in this process: the one [`select`]ed,
/// `None` for f32 (the default). Fixes nothing.
pub fn kernel() -> Option<SwitchKernel> {
    Some(crate::kernel::selected()).filter(|&k| k != SwitchKernel::F32)
}

/// A zero-initialised buffer of `u8` or `f32` that starts on a 64-byte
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
impl Plain for u8 {}
impl Plain for f32 {}

impl<T: Plain> Aligned<T> {
    fn zeroed(len: usize) -> Self {
        let count = (len * size_of::<T>()).div_ceil(64);
        let mut lines = Vec::<Line>::with_capacity(count);
        // SAFETY: the capacity holds `count` lines, and all-zero bytes are
        // a valid `Line` (a byte array). One memset, where `vec![line; n]`
        // would copy the line `n` times (a tenth of packing a critic).
        unsafe {
            std::ptr::write_bytes(lines.as_mut_ptr(), 0, count);
            lines.set_len(count);
        }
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

/// One layer, packed: weights in (n block, k block) tiles of 16 rows x 64
/// bytes, zero-padded, in the layout of the layer's tile product.
struct PackedLayer {
    /// Int8 product (u8 inputs, s8 weights) or bf16 (see [`SwitchKernel`]).
    int8: bool,
    /// Padded input width: a multiple of 32 (bf16) or 64 (int8) values, 64
    /// bytes per tile row either way.
    kp: usize,
    /// Output width and padded width (a multiple of 16).
    n: usize,
    np: usize,
    w: Aligned<u8>,
    /// Int8: each output column's weight scale (`np` of them), else empty.
    scale: Vec<f32>,
    b: Vec<f32>,
}

impl PackedLayer {
    /// Input values per tile row.
    fn tile_k(&self) -> usize {
        if self.int8 { TILE_K_INT8 } else { TILE_K_BF16 }
    }

    /// Bytes per input value.
    fn input_bytes(&self) -> usize {
        if self.int8 { 1 } else { 2 }
    }
}

/// A network packed for [`forward`].
struct Packed {
    input: usize,
    layers: Vec<PackedLayer>,
    out: Activation,
}

fn round_up(x: usize, m: usize) -> usize {
    x.div_ceil(m) * m
}

fn pack(mlp: &Mlp, kernel: SwitchKernel) -> Result<Packed> {
    let last = mlp.layers.len() - 1;
    let mut layers = Vec::with_capacity(mlp.layers.len());
    let mut prev_n = mlp.input_dim();
    for (i, l) in mlp.layers.iter().enumerate() {
        let (k, n) = (l.w.dims()[0], l.w.dims()[1]);
        // The kernel reads each layer's input with the previous layer's
        // output width: a network whose widths do not chain is refused here.
        if k != prev_n || l.b.elem_count() != n {
            let msg = format!("layer {i}: weights {k}x{n}, bias {}, input {prev_n}", l.b.elem_count());
            return Err(candle_core::Error::Msg(msg).into());
        }
        prev_n = n;
        // Hidden-to-hidden layers hold nearly all the weights; the first
        // layer sees raw (normalised) inputs and the last gives the output,
        // which stay in bf16 for their precision. The bf16 packing writes in
        // the order of the packed tiles, the int8 packing four tiles at a
        // time; each read takes 16 adjacent weights of one row (the
        // learner's weights change every episode: this runs often).
        let np = round_up(n, TILE_N);
        let (int8, kp, w, scale) = with_f32(&l.w, |src| {
            // A layer with a non-finite weight stays in bf16, which carries
            // infinities and NaNs as f32 does (s8 weights cannot: an infinity
            // would leave its column's scale, and its sums, undefined).
            if kernel == SwitchKernel::AmxInt8 && i > 0 && i < last {
                let kp = round_up(k, TILE_K_INT8);
                let mut w = Aligned::<u8>::zeroed(np / TILE_N * (kp / TILE_K_INT8) * TILE_BYTES);
                if let Some(scale) = pack_int8(src, k, n, kp / TILE_K_INT8, &mut w) {
                    return (true, kp, w, scale);
                }
            }
            let kp = round_up(k, TILE_K_BF16);
            let mut w = Aligned::<u8>::zeroed(np / TILE_N * (kp / TILE_K_BF16) * TILE_BYTES);
            pack_bf16(src, k, n, kp / TILE_K_BF16, &mut w);
            (false, kp, w, Vec::new())
        })?;
        let mut b = with_f32(&l.b, <[f32]>::to_vec)?;
        b.resize(np, 0.0);
        layers.push(PackedLayer {
            int8,
            kp,
            n,
            np,
            w,
            scale,
            b,
        });
    }
    Ok(Packed {
        input: mlp.input_dim(),
        layers,
        out: mlp.out,
    })
}

/// `src` (k x n, row-major) as bf16 tiles: row `r` of a tile holds input
/// rows `2r` and `2r + 1` of its block, pair-interleaved (`TDPBF16PS`);
/// written in the order of the packed tiles (`kb` per column block of 16
/// outputs). Padding stays zero.
fn pack_bf16(src: &[f32], k: usize, n: usize, kb: usize, w: &mut [u8]) {
    for (t, tile) in w.chunks_exact_mut(TILE_BYTES).enumerate() {
        let (nblock, kblock) = (t / kb, t % kb);
        let c0 = nblock * TILE_N;
        let cols = n.saturating_sub(c0).min(TILE_N);
        for (i, dst) in tile.chunks_exact_mut(64).enumerate() {
            let r0 = kblock * TILE_K_BF16 + 2 * i;
            if cols == 0 || r0 >= k {
                continue;
            }
            let even = &src[r0 * n + c0..][..cols];
            let odd = (r0 + 1 < k).then(|| &src[(r0 + 1) * n + c0..][..cols]);
            // SAFETY: `available` checked AVX-512 F, BW and BF16; `even` and
            // `odd` hold the tile's real columns (at most 16), `dst` 64 bytes.
            unsafe { pair_row(even, odd, dst.try_into().expect("64 bytes per tile row")) };
        }
    }
}

/// One row of a bf16 weight tile: bf16 pairs `(even[c], odd[c])` (zero
/// where `odd` is `None` or past the weights), with the CPU's conversion
/// (round to nearest even, denormals to zero).
///
/// # Safety
/// AVX-512 F, BW and BF16 must be [`available`]; `even` (and `odd`) hold at
/// most 16 weights.
#[target_feature(enable = "avx512f,avx512bw,avx512bf16")]
unsafe fn pair_row(even: &[f32], odd: Option<&[f32]>, dst: &mut [u8; 64]) {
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

/// `src` (k x n, row-major) as s8 tiles: row `r` of a tile holds, for each
/// of its 16 columns, input rows `4r` to `4r + 3` of its block (`TDPBUSD`).
/// Each column is scaled to its largest magnitude (127); the scales are
/// returned, `n` rounded up to 16 of them. `None` where a weight is not
/// finite ([`pack`] then keeps the layer in bf16: an infinity would leave its
/// column's scale, and its sums, undefined). A column too small for its
/// scale's inverse to be finite packs as zeros.
fn pack_int8(src: &[f32], k: usize, n: usize, kb: usize, w: &mut [u8]) -> Option<Vec<f32>> {
    assert!(src.len() == k * n && kb * TILE_K_INT8 >= k && w.len() >= n.div_ceil(TILE_N) * kb * TILE_BYTES);
    let mut scale = vec![0.0; round_up(n, TILE_N)];
    // SAFETY: AVX-512 F is available (`available`); the sizes were checked.
    unsafe { quantize_int8(src, k, n, kb, &mut scale, w) }.then_some(scale)
}

/// The body of [`pack_int8`]: first every column's largest magnitude
/// ([`column_maxima`]), then each column's scale ([`column_scales`]), then
/// the tiles ([`int8_tiles`]). Tile row `i` of tile (column block, k block)
/// holds, for each column `c`, `round(w[r][c] * 127 / max[c])` for its four
/// input rows `r` as bytes `4c..4c + 4` (zero past `k` and past `n`: those
/// bytes are not written, and `w` comes zeroed). False if a weight is not
/// finite, found before any tile is written.
///
/// # Safety
/// AVX-512 F must be available; `src` holds k x n weights, `scale` n rounded
/// up to 16, `w` (n / 16 rounded up) x `kb` tiles, and `kb` x 64 >= k.
#[target_feature(enable = "avx512f")]
unsafe fn quantize_int8(src: &[f32], k: usize, n: usize, kb: usize, scale: &mut [f32], w: &mut [u8]) -> bool {
    // SAFETY: as the caller promises.
    let max = unsafe { column_maxima(src, k, n) };
    if !max[..n].iter().all(|m| m.is_finite()) {
        return false;
    }
    let inv = column_scales(&max[..n], max.len(), scale);
    // SAFETY: as the caller promises; `inv` holds as many values as `max`,
    // whole groups of [`SWEEP`] blocks, so whole groups of [`PASS`] too.
    unsafe { int8_tiles(src, k, n, kb, &inv, w) };
    true
}

/// Column blocks whose maxima one pass over the rows keeps in registers.
const SWEEP: usize = 8;
/// Column blocks whose tiles one pass over the rows writes.
const PASS: usize = 4;
// The inverses come in groups of `SWEEP` blocks and are read in groups of `PASS`.
const _: () = assert!(SWEEP.is_multiple_of(PASS));

/// Column block `b`'s mask of real columns and its offset in a row of `n`
/// weights (at most `n`: a block past `n` has no real columns).
fn column_block(b: usize, n: usize) -> (__mmask16, usize) {
    let c0 = b * TILE_N;
    let mask = (1u32 << n.saturating_sub(c0).min(TILE_N)).wrapping_sub(1) as __mmask16;
    (mask, c0.min(n))
}

/// Every column's largest magnitude, for whole groups of [`SWEEP`] blocks
/// of 16 columns (zero past `n`): one pass over the rows for each group
/// (512 bytes of every row; two passes for the 256-wide hidden layers), so
/// that the weights, which come cold from the DDPG update, are read in long
/// runs the prefetchers stream well and are left in cache. The magnitudes
/// are compared as integers: for floats without sign, the bit patterns
/// order as the values do, and those of infinity and NaN come above every
/// finite one.
///
/// # Safety
/// AVX-512 F must be available; `src` holds k x n weights.
#[target_feature(enable = "avx512f")]
unsafe fn column_maxima(src: &[f32], k: usize, n: usize) -> Vec<f32> {
    let nb = n.div_ceil(TILE_N);
    // SAFETY: every load from `src` is masked to the real columns of a real
    // input row (`r < k`; no lanes at all for a block past `n`, whose
    // address is then at most one past the end); `max` holds whole groups
    // of eight blocks, so the 16-lane stores for the blocks of a group stay
    // inside it.
    unsafe {
        let magnitude = _mm512_set1_epi32(0x7fff_ffff);
        let mut max = vec![0.0f32; nb.div_ceil(SWEEP) * SWEEP * TILE_N];
        for b0 in (0..nb).step_by(SWEEP) {
            // Each block's mask and offset in a row, found once per group.
            let cols: [(__mmask16, usize); SWEEP] = std::array::from_fn(|j| column_block(b0 + j, n));
            let mut m = [_mm512_setzero_si512(); SWEEP];
            for r in 0..k {
                let row = src.as_ptr().add(r * n);
                for (m, &(mask, c0)) in m.iter_mut().zip(&cols) {
                    let x = _mm512_castps_si512(_mm512_maskz_loadu_ps(mask, row.add(c0)));
                    *m = _mm512_max_epu32(*m, _mm512_and_si512(x, magnitude));
                }
            }
            for (j, m) in m.iter().enumerate() {
                _mm512_storeu_ps(max.as_mut_ptr().add((b0 + j) * TILE_N), _mm512_castsi512_ps(*m));
            }
        }
        max
    }
}

/// Each column's scale (`max / 127`, into `scale`) and `len` inverses for
/// quantizing (`127 / max`; zero past `max`, and for a column too small for
/// its inverse to be finite: it packs as zeros, its scale stays zero).
#[target_feature(enable = "avx512f")]
fn column_scales(max: &[f32], len: usize, scale: &mut [f32]) -> Vec<f32> {
    let mut inv = vec![0.0f32; len];
    for (c, &m) in max.iter().enumerate() {
        let i = 127.0 / m;
        if i.is_finite() {
            inv[c] = i;
            scale[c] = m / 127.0;
        }
    }
    inv
}

/// The s8 tiles (layout: [`quantize_int8`]) of [`PASS`] column blocks at a
/// time, k block by k block, so that each input row's four 64-byte pieces
/// are read together, once.
///
/// # Safety
/// AVX-512 F must be available; `src` holds k x n weights, `inv` whole
/// groups of [`PASS`] blocks of 16 inverses, `w` (n / 16 rounded up) x `kb`
/// tiles, and `kb` x 64 >= k.
#[target_feature(enable = "avx512f")]
unsafe fn int8_tiles(src: &[f32], k: usize, n: usize, kb: usize, inv: &[f32], w: &mut [u8]) {
    let nb = n.div_ceil(TILE_N);
    // SAFETY: every load from `src` is masked to the real columns of a real
    // input row (as in `column_maxima`); the 16-lane loads of `inv` for the
    // blocks of a group stay inside it; every store to `w` is one 64-byte
    // row of a tile of a real block inside it.
    unsafe {
        let byte = _mm512_set1_epi32(0xff);
        for b0 in (0..nb).step_by(PASS) {
            let blocks = (nb - b0).min(PASS);
            let invs: [__m512; PASS] = std::array::from_fn(|j| _mm512_loadu_ps(inv.as_ptr().add((b0 + j) * TILE_N)));
            let cols: [(__mmask16, usize); PASS] = std::array::from_fn(|j| column_block(b0 + j, n));
            for kblock in 0..kb {
                for i in 0..TILE_ROWS {
                    let r0 = kblock * TILE_K_INT8 + 4 * i;
                    if r0 >= k {
                        break;
                    }
                    for (j, (inv, &(mask, c0))) in invs.iter().zip(&cols).enumerate().take(blocks) {
                        let load = |r: usize| _mm512_maskz_loadu_ps(mask, src.as_ptr().add(r * n + c0));
                        // |w * inv| <= 127: the default rounding (to nearest even) fits a byte.
                        let quantize =
                            |r: usize| _mm512_and_si512(_mm512_cvtps_epi32(_mm512_mul_ps(load(r), *inv)), byte);
                        let out = if r0 + 4 <= k {
                            _mm512_or_si512(
                                _mm512_or_si512(quantize(r0), _mm512_slli_epi32::<8>(quantize(r0 + 1))),
                                _mm512_or_si512(
                                    _mm512_slli_epi32::<16>(quantize(r0 + 2)),
                                    _mm512_slli_epi32::<24>(quantize(r0 + 3)),
                                ),
                            )
                        } else {
                            (r0..k).fold(_mm512_setzero_si512(), |out, r| {
                                let shift = _mm512_set1_epi32(8 * (r - r0) as i32);
                                _mm512_or_si512(out, _mm512_sllv_epi32(quantize(r), shift))
                            })
                        };
                        let tile = w.as_mut_ptr().add(((b0 + j) * kb + kblock) * TILE_BYTES);
                        _mm512_storeu_si512(tile.add(i * 64).cast(), out);
                    }
                }
            }
        }
    }
}

/// The packed form of `mlp`, from the cache when its weights are the same
/// tensors as when it was packed (candle tensors are immutable: new weights
/// are new tensors with new ids).
fn packed(mlp: &Mlp, kernel: SwitchKernel) -> Result<Arc<Packed>> {
    type Entry = ((SwitchKernel, Activation, Vec<TensorId>), Arc<Packed>);
    type Cache = Mutex<Vec<Entry>>;
    static CACHED: OnceLock<Cache> = OnceLock::new();
    let ids = || mlp.layers.iter().flat_map(|l| [l.w.id(), l.b.id()]);
    let cache = CACHED.get_or_init(|| Mutex::new(Vec::new()));
    // Compared without building the key: a hit (every call but one per set
    // of weights) allocates nothing. Most recently used last.
    let lookup = |c: &mut Vec<Entry>| {
        let i = c
            .iter()
            .position(|((k, out, key), _)| *k == kernel && *out == mlp.out && key.iter().copied().eq(ids()))?;
        let hit = c.remove(i);
        let p = hit.1.clone();
        c.push(hit);
        Some(p)
    };
    if let Some(p) = lookup(&mut cache.lock().expect("cache lock")) {
        return Ok(p);
    }
    // Packed outside the lock: other threads' networks need not wait.
    let p = Arc::new(pack(mlp, kernel)?);
    let mut c = cache.lock().expect("cache lock");
    // Another thread may have packed the same weights meanwhile.
    if let Some(p) = lookup(&mut c) {
        return Ok(p);
    }
    if c.len() == CACHE {
        c.remove(0);
    }
    c.push(((kernel, mlp.out, ids().collect()), p.clone()));
    Ok(p)
}

/// The output of `mlp` for `rows` rows of `x` (row-major, `mlp`'s input
/// width), computed on AMX with the [`select`]ed kernel; `None` where none
/// was selected (f32, the default) or without rows.
pub fn forward(mlp: &Mlp, x: &[f32], rows: usize) -> Result<Option<Vec<f32>>> {
    forward_on(crate::kernel::in_use(), mlp, x, rows)
}

/// [`forward`] on `kernel`, which this machine must run (see [`missing`]).
pub(crate) fn forward_on(kernel: SwitchKernel, mlp: &Mlp, x: &[f32], rows: usize) -> Result<Option<Vec<f32>>> {
    match kernel {
        SwitchKernel::AmxInt8 | SwitchKernel::AmxBf16 if rows > 0 => forward_with(kernel, mlp, x, rows).map(Some),
        _ => Ok(None),
    }
}

/// [`forward`] with a given AMX kernel; AMX must be [`available`].
fn forward_with(kernel: SwitchKernel, mlp: &Mlp, x: &[f32], rows: usize) -> Result<Vec<f32>> {
    assert!(kernel != SwitchKernel::F32, "the f32 pass is not an AMX pass");
    assert!(available(), "AMX passes need AMX");
    assert!(
        kernel != SwitchKernel::AmxInt8 || int8_available(),
        "int8 passes need AMX-INT8"
    );
    let p = packed(mlp, kernel)?;
    if x.len() != rows * p.input {
        let msg = format!("{} inputs for {rows} rows of {}", x.len(), p.input);
        return Err(candle_core::Error::Msg(msg).into());
    }
    // SAFETY: `available` checked AMX and AVX-512 (F, BW, BF16).
    Ok(unsafe { run(&p, x, rows) })
}

/// Per-thread scratch, reused across calls so that a pass allocates only
/// its result.
#[derive(Default)]
struct Scratch {
    /// This layer's and the next layer's inputs (bf16 or u8 rows).
    a: Aligned<u8>,
    next: Aligned<u8>,
    /// A product's sums (f32, or i32 after an int8 product).
    c: Aligned<f32>,
    /// One row of a layer's output, in f32.
    h: Vec<f32>,
    /// Per-row scales of this layer's and the next layer's u8 inputs.
    scales: Vec<f32>,
    next_scales: Vec<f32>,
    /// Rows whose values stopped being finite on the way (see [`between`]).
    poisoned: Vec<bool>,
}

thread_local! {
    static SCRATCH: std::cell::RefCell<Scratch> = Default::default();
}

/// The pass itself, compiled for AVX-512 so that the bias, ReLU and
/// conversions between the tile products run 16 lanes wide.
///
/// # Safety
/// AMX and AVX-512 F, BW and BF16 must be [`available`]; `x` holds `rows`
/// rows of `p.input`.
#[target_feature(enable = "avx512f,avx512bw,avx512bf16")]
unsafe fn run(p: &Packed, x: &[f32], rows: usize) -> Vec<f32> {
    SCRATCH.with_borrow_mut(|s| {
        // Whole row tiles; padding rows are computed and dropped.
        let mp = round_up(rows, TILE_ROWS);
        let l0 = &p.layers[0];
        let row_bytes = l0.kp * l0.input_bytes();
        s.a.ensure(mp * row_bytes);
        for (dst, src) in s.a.chunks_exact_mut(row_bytes).zip(x.chunks_exact(p.input)) {
            // SAFETY: AVX-512 F and BF16 are available; `dst` holds `kp` bf16.
            unsafe { encode_bf16(src, dst) };
        }
        s.scales.resize(rows, 1.0);
        s.next_scales.resize(rows, 1.0);
        s.poisoned.clear();
        s.poisoned.resize(rows, false);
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
            s.c.ensure(mp * l.np);
            // SAFETY: `a` holds mp rows of kp inputs, `l.w` (np / 16) x
            // (kp / tile_k) tiles, `c` at least mp x np sums: the sizes the
            // kernel touches; the configuration is loaded.
            unsafe {
                let (a, c) = (s.a.as_ptr(), s.c.as_mut_ptr());
                if l.int8 {
                    matmul_int8(a, l, c, mp);
                } else {
                    matmul_bf16(a, l, c, mp);
                }
            }
            if i == last {
                break;
            }
            let nl = &p.layers[i + 1];
            let row_bytes = nl.kp * nl.input_bytes();
            s.next.ensure(mp * row_bytes);
            s.h.resize(l.np, 0.0);
            for r in 0..rows {
                let sums = &s.c[r * l.np..(r + 1) * l.np];
                let dst = &mut s.next[r * row_bytes..(r + 1) * row_bytes];
                // SAFETY: AVX-512 F, BW and BF16 are available; `sums` and
                // `h` hold `np` values, `dst` the next layer's `kp` inputs,
                // at least `np` (`kp` is `n` rounded up to 32 or 64).
                let scale = unsafe { between(sums, l, s.scales[r], &mut s.h, nl.int8, dst) };
                s.next_scales[r] = scale;
                s.poisoned[r] |= scale.is_nan();
            }
            std::mem::swap(&mut s.a, &mut s.next);
            std::mem::swap(&mut s.scales, &mut s.next_scales);
        }
        // SAFETY: AMX is available; no tile is used after this.
        unsafe { asm!("tilerelease", options(nostack, nomem)) };
        let l = &p.layers[last];
        debug_assert!(!l.int8, "the last layer's sums are f32");
        let mut out = Vec::with_capacity(rows * l.n);
        for (row, &poisoned) in s.c.chunks_exact(l.np).zip(&s.poisoned) {
            out.extend(row[..l.n].iter().zip(&l.b).map(|(&s, &b)| match p.out {
                // An int8 input can hold no infinity: the row's outputs say so.
                _ if poisoned => f32::NAN,
                Activation::Linear => s + b,
                Activation::Tanh => (s + b).tanh(),
            }));
        }
        out
    })
}

/// One row from a layer's sums to the next layer's input:
/// `h = relu(sums + b)` after a bf16 product, `relu(sums * row_scale *
/// column scale + b)` after an int8 one (whose sums are i32), then `h` as bf16, or as u8
/// scaled to its largest value (255), zero past `np`. Returns the u8 scale
/// (1 for bf16): NaN where `h` is not finite, which u8 cannot hold (the
/// pass then answers NaN for the row, where the f32 pass's output is
/// non-finite too, or with a tanh output may saturate to +-1). A NaN sum
/// gives 0, as the f32 pass's ReLU does.
///
/// # Safety
/// AVX-512 F, BW and BF16 must be available; `sums` and `h` hold `l.np`
/// values, `dst` a multiple of 64 bytes and at least `np` inputs.
#[target_feature(enable = "avx512f,avx512bw,avx512bf16")]
unsafe fn between(sums: &[f32], l: &PackedLayer, row_scale: f32, h: &mut [f32], u8_out: bool, dst: &mut [u8]) -> f32 {
    let np = l.np;
    let width = if u8_out { 1 } else { 2 };
    debug_assert!(sums.len() == np && h.len() == np && dst.len() >= np * width && dst.len().is_multiple_of(64));
    // SAFETY: every access is 16 lanes inside `np` (a multiple of 16) of
    // `sums`, `h`, `l.b` and `l.scale`, or inside `dst` as asserted.
    unsafe {
        let zero = _mm512_setzero_ps();
        let rs = _mm512_set1_ps(row_scale);
        let mut decode = |j: usize| {
            let b = _mm512_loadu_ps(l.b.as_ptr().add(j));
            let v = if l.int8 {
                let sum = _mm512_cvtepi32_ps(_mm512_loadu_si512(sums.as_ptr().add(j).cast()));
                _mm512_fmadd_ps(sum, _mm512_mul_ps(rs, _mm512_loadu_ps(l.scale.as_ptr().add(j))), b)
            } else {
                _mm512_add_ps(_mm512_loadu_ps(sums.as_ptr().add(j)), b)
            };
            // `max(v, 0)` answers its second operand where `v` is NaN.
            let v = _mm512_max_ps(v, zero);
            _mm512_storeu_ps(h.as_mut_ptr().add(j), v);
            v
        };
        // Four running maxima, so that the chain of maxima does not set the pace.
        let mut m = [zero; 4];
        let mut j = 0;
        while j + 64 <= np {
            for (q, m) in m.iter_mut().enumerate() {
                *m = _mm512_max_ps(*m, decode(j + 16 * q));
            }
            j += 64;
        }
        while j < np {
            m[0] = _mm512_max_ps(m[0], decode(j));
            j += 16;
        }
        let (m0, m1) = (_mm512_max_ps(m[0], m[1]), _mm512_max_ps(m[2], m[3]));
        if !u8_out {
            // `dst` holds at least `2 np` bytes, a multiple of 64.
            encode_bf16(h, dst);
            return 1.0;
        }
        let d = dst.as_mut_ptr();
        // `h` holds no NaN (see above): it is finite unless its maximum is infinite.
        let max = _mm512_reduce_max_ps(_mm512_max_ps(m0, m1));
        if !max.is_finite() {
            dst.fill(0);
            return f32::NAN;
        }
        // A row too small for the inverse of its scale to be finite (or all
        // zero) is zero to within f32: it is encoded as zeros.
        let inv = 255.0 / max;
        if !inv.is_finite() {
            dst.fill(0);
            return 0.0;
        }
        let inv = _mm512_set1_ps(inv);
        for j in (0..np).step_by(16) {
            // 0 <= h * inv <= 255 (to rounding): unsigned saturation is exact.
            let q = _mm512_cvtps_epi32(_mm512_mul_ps(_mm512_loadu_ps(h.as_ptr().add(j)), inv));
            _mm_storeu_si128(d.add(j).cast(), _mm512_cvtusepi32_epi8(q));
        }
        dst[np..].fill(0);
        max / 255.0
    }
}

/// `src` as one row of bf16 inputs (`dst`: 2 bytes each), zero past `src`.
///
/// # Safety
/// AVX-512 F and BF16 must be available; `dst` holds a multiple of 32 bytes
/// and at least `2 src.len()`.
#[target_feature(enable = "avx512f,avx512bf16")]
unsafe fn encode_bf16(src: &[f32], dst: &mut [u8]) {
    debug_assert!(dst.len().is_multiple_of(32) && dst.len() >= 2 * src.len());
    // SAFETY: masked loads read inside `src`; each store writes 32 bytes
    // inside `dst`.
    unsafe {
        for (j, d) in dst.chunks_exact_mut(32).enumerate() {
            let left = src.len().saturating_sub(16 * j).min(16);
            let mask = (1u32 << left).wrapping_sub(1) as __mmask16;
            let v = _mm512_maskz_loadu_ps(mask, src.as_ptr().add((16 * j).min(src.len())));
            let b: __m256i = std::mem::transmute(_mm512_cvtneps_pbh(v));
            _mm256_storeu_si256(d.as_mut_ptr().cast(), b);
        }
    }
}

/// A tile configuration: palette 1, tiles of 64 bytes per row.
#[repr(C, align(64))]
struct TileConfig([u8; 64]);

/// The configuration for a pass over `rows` rows. Past one row tile every
/// tile has 16 rows. Within one (the switch's usual case) the accumulators
/// `tmm0`-`tmm3` and the input tile `tmm4` take only the real rows: the tile
/// unit's time and the input loads shrink with them. The weight tiles
/// `tmm5`-`tmm7` always have 16 rows (of bf16 pairs or s8 quads).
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

/// `$body` for each of `$kb` k blocks, with `$ka` the block's byte offset
/// in a row of inputs (64 bytes a tile row) and `$kw` in a column block's
/// weights (a tile each). A loop written out where it is used (a closure
/// changes how the pass around it is compiled).
macro_rules! for_k_blocks {
    ($kb:expr, |$ka:ident, $kw:ident| $body:block) => {
        for k in 0..$kb {
            let ($ka, $kw) = (k * 64, k * TILE_BYTES);
            $body
        }
    };
}

/// `tileloadd $tile, [$p + $stride]`, then the tile product `$dp
/// $operands` that reads it, as one asm block.
macro_rules! load_then_dp {
    ($dp:literal, $tile:literal, $operands:literal, $p:expr, $stride:expr) => {
        asm!(
            concat!("tileloadd ", $tile, ", [{p} + {s}*1]"),
            concat!($dp, " ", $operands),
            p = in(reg) $p,
            s = in(reg) $stride,
            options(nostack, readonly),
        )
    };
}

/// `tilestored [$c + $stride], $tile`.
macro_rules! store_tile {
    ($tile:literal, $c:expr, $stride:expr) => {
        asm!(concat!("tilestored [{c} + {s}*1], ", $tile), c = in(reg) $c, s = in(reg) $stride, options(nostack))
    };
}

/// Defines `$name(a, l, c, mp)`: `c = a * w` for `a` (mp rows of `l.kp`
/// inputs, row-major), `l.w` packed, `c` (mp x np sums, row-major), with
/// `$dp` as the tile product: two row tiles by two column tiles at a time
/// (one where an odd last one is left), so that each tile loaded serves two
/// products; a lone row tile takes four column tiles at a time while four
/// are left. The bf16 and int8 products differ only in the instruction:
/// both read 64 bytes per tile row and write 16 four-byte sums per row.
///
/// # Safety (of the function)
/// AMX must be [`available`] and [`tile_config`]`(rows)` loaded, `mp` the
/// rows rounded up to 16; `a`, `c` of the sizes above. With one row tile only
/// the real rows of `a` are read and of `c` written; the 2x2 path (which
/// uses `tmm5` as a second input tile) runs only with two or more.
macro_rules! tile_matmul {
    ($name:ident, $dp:literal) => {
        #[inline]
        unsafe fn $name(a: *const u8, l: &PackedLayer, c: *mut f32, mp: usize) {
            let (kb, nb, mb) = (l.kp / l.tile_k(), l.np / TILE_N, mp / TILE_ROWS);
            debug_assert!(mp.is_multiple_of(TILE_ROWS) && l.w.len() == nb * kb * TILE_BYTES);
            let a_stride = l.kp * l.input_bytes();
            let c_stride = l.np * 4;
            // SAFETY (whole block): every address below lies inside `a`, `l.w` or
            // `c` by the size relations above; tiles are only touched in this function.
            unsafe {
                let mut m = 0;
                while m < mb {
                    let two_m = m + 1 < mb;
                    let a0 = a.add(m * TILE_ROWS * a_stride);
                    let a1 = a.add((m + usize::from(two_m)) * TILE_ROWS * a_stride);
                    let mut n = 0;
                    // A single row tile (the switch's usual case: up to 16
                    // candidates) has no second A tile to share B loads with; four
                    // column tiles at a time keep four independent accumulations in
                    // flight instead of two.
                    while !two_m && n + 4 <= nb {
                        let b = l.w.as_ptr().add(n * kb * TILE_BYTES);
                        zero_accumulators();
                        one_by_four(a0, b, kb, a_stride);
                        let c0 = c.add(m * TILE_ROWS * l.np + n * TILE_N);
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
                        let b0 = l.w.as_ptr().add(n * kb * TILE_BYTES);
                        let b1 = l.w.as_ptr().add((n + usize::from(two_n)) * kb * TILE_BYTES);
                        zero_accumulators();
                        two_by_two([a0, a1], [b0, b1], (two_m, two_n), kb, a_stride);
                        let c0 = c.add(m * TILE_ROWS * l.np + n * TILE_N);
                        // Only stored to with a second row tile, so only then inside `c`.
                        let c1 = c.wrapping_add((m + 1) * TILE_ROWS * l.np + n * TILE_N);
                        let s = c_stride;
                        store_tile!("tmm0", c0, s);
                        if two_n {
                            store_tile!("tmm1", c0.add(TILE_N), s);
                        }
                        if two_m {
                            store_tile!("tmm2", c1, s);
                            if two_n {
                                store_tile!("tmm3", c1.add(TILE_N), s);
                            }
                        }
                        n += if two_n { 2 } else { 1 };
                    }
                    m += if two_m { 2 } else { 1 };
                }
            }

            /// The products of one row tile (`a0`, through `tmm4`) by the
            /// four column tiles of `kb` weight tiles each from `b` (through
            /// `tmm5`-`tmm7`), into `tmm0`-`tmm3`.
            ///
            /// # Safety
            /// As for the whole product, for these addresses.
            #[inline(always)]
            unsafe fn one_by_four(a0: *const u8, b: *const u8, kb: usize, a_stride: usize) {
                let bs = kb * TILE_BYTES;
                for_k_blocks!(kb, |ka, kw| {
                    // SAFETY: as the caller promises.
                    unsafe {
                        asm!(
                            "tileloadd tmm4, [{a0} + {sa}*1]",
                            "tileloadd tmm5, [{b0} + {sb}*1]",
                            "tileloadd tmm6, [{b1} + {sb}*1]",
                            concat!($dp, " tmm0, tmm4, tmm5"),
                            "tileloadd tmm7, [{b2} + {sb}*1]",
                            concat!($dp, " tmm1, tmm4, tmm6"),
                            "tileloadd tmm5, [{b3} + {sb}*1]",
                            concat!($dp, " tmm2, tmm4, tmm7"),
                            concat!($dp, " tmm3, tmm4, tmm5"),
                            a0 = in(reg) a0.add(ka),
                            b0 = in(reg) b.add(kw),
                            b1 = in(reg) b.add(bs + kw),
                            b2 = in(reg) b.add(2 * bs + kw),
                            b3 = in(reg) b.add(3 * bs + kw),
                            sa = in(reg) a_stride,
                            sb = in(reg) 64usize,
                            options(nostack, readonly),
                        )
                    };
                });
            }

            /// The products of row tiles `a` (through `tmm4`, and `tmm5`
            /// where `two_m`) by the column tiles of `kb` weight tiles each
            /// from `b` (through `tmm6`, and `tmm7` where `two_n`), into
            /// `tmm0` (`tmm1` for the second column tile, `tmm2`-`tmm3` for
            /// the second row tile).
            ///
            /// # Safety
            /// As for the whole product, for these addresses; a second row or
            /// column tile is read only where `two_m` or `two_n`.
            #[inline(always)]
            unsafe fn two_by_two(
                [a0, a1]: [*const u8; 2],
                [b0, b1]: [*const u8; 2],
                (two_m, two_n): (bool, bool),
                kb: usize,
                a_stride: usize,
            ) {
                for_k_blocks!(kb, |ka, kw| {
                    // SAFETY: as the caller promises.
                    unsafe {
                        asm!(
                            "tileloadd tmm4, [{a0} + {sa}*1]",
                            "tileloadd tmm6, [{b0} + {sb}*1]",
                            concat!($dp, " tmm0, tmm4, tmm6"),
                            a0 = in(reg) a0.add(ka),
                            b0 = in(reg) b0.add(kw),
                            sa = in(reg) a_stride,
                            sb = in(reg) 64usize,
                            options(nostack, readonly),
                        );
                        if two_m {
                            load_then_dp!($dp, "tmm5", "tmm2, tmm5, tmm6", a1.add(ka), a_stride);
                        }
                        if two_n {
                            load_then_dp!($dp, "tmm7", "tmm1, tmm4, tmm7", b1.add(kw), 64usize);
                            if two_m {
                                asm!(concat!($dp, " tmm3, tmm5, tmm7"), options(nostack, nomem));
                            }
                        }
                    }
                });
            }
        }
    };
}

tile_matmul!(matmul_bf16, "tdpbf16ps");
tile_matmul!(matmul_int8, "tdpbusd");

#[cfg(test)]
mod tests {
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    use super::*;
    use crate::tensor::from_vec;

    /// The AMX kernels this machine runs; none without AMX, where the
    /// tests that loop over them check nothing and pass.
    fn kernels() -> Vec<SwitchKernel> {
        let k: Vec<_> = [SwitchKernel::AmxBf16, SwitchKernel::AmxInt8]
            .into_iter()
            .filter(|&k| missing(k).is_none())
            .collect();
        if k.is_empty() {
            eprintln!("no AMX here: nothing to compare");
        }
        k
    }

    #[test]
    fn inputs_are_encoded_rounded_and_zero_padded() {
        if !available() {
            return;
        }
        // 1 + 2^-8 lies halfway between 1 and the next bf16: ties go to even (1.0).
        let src = [1.0, -2.0, 1.0 + 1.0 / 256.0, 1.0 + 3.0 / 256.0, f32::INFINITY];
        let mut dst = [0xabu8; 64];
        // SAFETY: AVX-512 F, BW and BF16 are available; `dst` holds 32 bf16.
        unsafe { encode_bf16(&src, &mut dst) };
        let got: Vec<u16> = dst.chunks_exact(2).map(|b| u16::from_le_bytes([b[0], b[1]])).collect();
        assert_eq!(got[..5], [0x3f80, 0xc000, 0x3f80, 0x3f82, 0x7f80]);
        assert!(got[5..].iter().all(|&v| v == 0), "padding: {got:?}");

        // Between layers: bias and ReLU, then u8 scaled to the row's largest value.
        let layer = |int8: bool, scale: Vec<f32>| PackedLayer {
            int8,
            kp: 64,
            n: 5,
            np: 16,
            w: Aligned::zeroed(0),
            scale,
            b: [vec![0.0, 1.0, 0.5, 0.0, 0.0], vec![0.0; 11]].concat(),
        };
        let mut sums = [0.0f32; 16];
        sums[..5].copy_from_slice(&[-1.0, 1.0, 0.5, 0.5, 0.004]);
        let (mut h, mut dst) = (vec![0.0; 16], [0xabu8; 64]);
        // SAFETY: AVX-512 F, BW and BF16 are available; 16 sums, 64 bytes.
        let scale = unsafe { between(&sums, &layer(false, vec![]), 1.0, &mut h, true, &mut dst) };
        assert_eq!(scale, 2.0 / 255.0);
        assert_eq!(
            dst[..5],
            [0, 255, 128, 64, 1],
            "relu(-1), 2, 1, 0.5, 0.004 in steps of 2/255"
        );
        assert!(dst[5..].iter().all(|&v| v == 0));
        // After an int8 product the sums are i32, times the row's and the column's scales.
        let mut sums = [0.0f32; 16];
        for (s, v) in sums.iter_mut().zip([3i32, 2, 1, 10, 0]) {
            *s = f32::from_bits(v as u32);
        }
        let scales = [vec![0.5, 0.25, 1.0, 0.05, 1.0], vec![0.0; 11]].concat();
        // SAFETY: as above.
        let one = unsafe { between(&sums, &layer(true, scales), 2.0, &mut h, false, &mut dst) };
        assert_eq!(one, 1.0);
        assert_eq!(h[..5], [3.0, 2.0, 2.5, 1.0, 0.0]);
        let got: Vec<u16> = dst.chunks_exact(2).map(|b| u16::from_le_bytes([b[0], b[1]])).collect();
        assert_eq!(got[..5], [0x4040, 0x4000, 0x4020, 0x3f80, 0]);
        assert!(got[5..].iter().all(|&v| v == 0));
        // An infinite row gives a NaN scale; a row that ReLU zeroes a zero one.
        sums[1] = f32::INFINITY;
        // SAFETY: as above.
        assert!(unsafe { between(&sums, &layer(false, vec![]), 1.0, &mut h, true, &mut dst) }.is_nan());
        // SAFETY: as above.
        let zero = unsafe { between(&[-1.0; 16], &layer(false, vec![]), 1.0, &mut h, true, &mut dst) };
        assert!(zero == 0.0 && dst.iter().all(|&v| v == 0));
    }

    /// Networks of the switch's shapes (odd widths, both outputs) and batch
    /// sizes that are not multiples of the tiles: each kernel's pass agrees
    /// with the f32 pass to its precision. Checks nothing without AMX.
    #[test]
    fn amx_forward_matches_f32() {
        for kernel in kernels() {
            let mut rng = ChaCha8Rng::seed_from_u64(7);
            for (sizes, out, rows) in [
                (vec![32, 256, 256, 256, 1], Activation::Linear, 179),
                (vec![13, 256, 256, 256, 4], Activation::Tanh, 7),
                (vec![40, 48, 4], Activation::Tanh, 33),
                (vec![40, 80, 80, 4], Activation::Tanh, 48),
                (vec![40, 80, 100, 70, 4], Activation::Tanh, 5),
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
                let fast = forward_with(kernel, &mlp, &x, rows).unwrap();
                assert_eq!(fast.len(), exact.len());
                let scale = exact.iter().fold(0.0f32, |m, v| m.max(v.abs())).max(1e-3);
                let worst = fast
                    .iter()
                    .zip(&exact)
                    .map(|(f, e)| (f - e).abs())
                    .fold(0.0f32, f32::max);
                eprintln!("{kernel:?} {sizes:?}: worst error {worst} against scale {scale}");
                assert!(
                    worst <= 0.02 * scale,
                    "{kernel:?} {sizes:?}: worst error {worst} against scale {scale}"
                );
                // The same weights again come from the cache and give the same numbers.
                assert_eq!(forward_with(kernel, &mlp, &x, rows).unwrap(), fast);
                // Inputs of the wrong width are an error, not a panic.
                assert!(forward_with(kernel, &mlp, &x[1..], rows).is_err());
                // A pass leaves its rows in the scratch, where the next, smaller
                // pass has its padding rows; even infinite ones stay out of the
                // real rows.
                let huge = vec![f32::MAX; 40 * sizes[0]];
                forward_with(kernel, &mlp, &huge, 40).unwrap();
                let few = rows.min(3);
                let again = forward_with(kernel, &mlp, &x[..few * sizes[0]], few).unwrap();
                assert_eq!(again, fast[..again.len()], "{kernel:?} {sizes:?}: padding rows leaked");
            }
        }
    }

    /// What the switch asks of the passes: the candidate the f32 critic
    /// scores highest is the one each kernel scores highest, wherever the
    /// f32 scores tell the top two apart by more than the kernel's rounding.
    #[test]
    fn kernels_pick_the_candidate_f32_picks() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let critic = Mlp::new(&[32, 256, 256, 256, 1], Activation::Linear, &mut rng).unwrap();
        let (states, cands) = (300, 8);
        // Per state: one observation and goal (28 inputs, normalised scale)
        // with eight different actions.
        let mut x = Vec::with_capacity(states * cands * 32);
        for s in 0..states {
            let sg: Vec<f32> = (0..28).map(|i| ((s * 31 + i * 7) % 97) as f32 / 24.0 - 2.0).collect();
            for c in 0..cands {
                x.extend_from_slice(&sg);
                x.extend((0..4).map(|i| ((s + c * 13 + i * 5) % 19) as f32 / 9.0 - 1.0));
            }
        }
        let exact = critic
            .forward(&from_vec(x.clone(), &[states * cands, 32]).unwrap())
            .unwrap();
        let exact: Vec<f32> = exact.flatten_all().unwrap().to_vec1().unwrap();
        let argmax = |q: &[f32]| (0..q.len()).fold(0, |b, i| if q[i] > q[b] { i } else { b });
        for kernel in kernels() {
            // (clear, same) for a 5% margin, which is asserted, and for a 1%
            // one, which is only reported (docs/qmp.md quotes both).
            let (mut clear, mut same, mut close, mut close_same) = (0, 0, 0, 0);
            for s in 0..states {
                let rows = &x[s * cands * 32..(s + 1) * cands * 32];
                let fast = forward_with(kernel, &critic, rows, cands).unwrap();
                let q = &exact[s * cands..(s + 1) * cands];
                let mut sorted = q.to_vec();
                sorted.sort_by(|a, b| b.total_cmp(a));
                let spread = sorted[0] - sorted[cands - 1];
                let agrees = usize::from(argmax(&fast) == argmax(q));
                if sorted[0] - sorted[1] > 0.05 * spread {
                    clear += 1;
                    same += agrees;
                }
                if sorted[0] - sorted[1] > 0.01 * spread {
                    close += 1;
                    close_same += agrees;
                }
            }
            eprintln!(
                "{kernel:?}: same pick in {same} of {clear} states with a 5% margin, {close_same} of {close} with 1%"
            );
            assert!(clear > states / 2 && same == clear, "{kernel:?}: {same} of {clear}");
        }
    }

    /// A non-finite weight never makes a score look finite where the f32
    /// pass's is not: an int8 layer's weights would lose an infinity, so
    /// such a layer is packed in bf16, and u8 inputs cannot carry one, so the
    /// row says so.
    #[test]
    fn non_finite_weights_give_what_f32_gives() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let base = Mlp::new(&[3, 32, 32, 32, 1], Activation::Linear, &mut rng).unwrap();
        let x = [0.5, -1.0, 2.0];
        let kernels = kernels();
        for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
            for layer in 0..4 {
                let (k, n) = (base.layers[layer].w.dims()[0], base.layers[layer].w.dims()[1]);
                // One weight into the first output from each input in turn:
                // active inputs carry an infinity on, inactive ones make NaN
                // of it (0 * inf), which ReLU makes 0.
                for r in 0..k {
                    let mut mlp = base.clone();
                    let l = &mut mlp.layers[layer];
                    let mut w: Vec<f32> = l.w.flatten_all().unwrap().to_vec1().unwrap();
                    w[r * n] = bad;
                    l.w = from_vec(w, &[k, n]).unwrap();
                    let exact = mlp.forward(&from_vec(x.to_vec(), &[1, 3]).unwrap()).unwrap();
                    let exact: f32 = exact.flatten_all().unwrap().to_vec1().unwrap()[0];
                    for &kernel in &kernels {
                        let fast = forward_with(kernel, &mlp, &x, 1).unwrap()[0];
                        // A score that f32 finds not finite never looks
                        // finite here (it could win the switch). The other
                        // way round is allowed: where an infinite hidden
                        // value meets weights of both signs, f32 makes NaNs
                        // that its ReLU turns into 0, while the low-precision
                        // passes may keep the NaN.
                        assert!(
                            exact.is_finite() || !fast.is_finite(),
                            "{kernel:?}, {bad} in layer {layer} from input {r}: {fast} against {exact}"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn networks_whose_widths_do_not_chain_are_refused() {
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let mut mlp = Mlp::new(&[3, 40, 2], Activation::Linear, &mut rng).unwrap();
        mlp.layers[1] = Mlp::new(&[70, 2], Activation::Linear, &mut rng)
            .unwrap()
            .layers
            .remove(0);
        for kernel in kernels() {
            assert!(forward_with(kernel, &mlp, &[0.0; 3], 1).is_err(), "{kernel}");
        }
    }

    #[test]
    fn new_weights_are_packed_anew() {
        let mut rng = ChaCha8Rng::seed_from_u64(8);
        let base = Mlp::new(&[3, 32, 1], Activation::Linear, &mut rng).unwrap();
        let x = [0.5, -1.0, 2.0];
        for kernel in kernels() {
            let mut mlp = base.clone();
            let before = forward_with(kernel, &mlp, &x, 1).unwrap();
            let l = &mut mlp.layers[1];
            l.b = from_vec(vec![10.0], &[1]).unwrap();
            let after = forward_with(kernel, &mlp, &x, 1).unwrap();
            assert!(
                (after[0] - before[0] - 10.0).abs() < 1e-3,
                "{kernel}: {before:?} -> {after:?}"
            );
        }
    }

    #[test]
    fn int8_tiles_hold_what_the_layout_says() {
        // Packing needs AVX-512 F only, not the tile unit.
        if !is_x86_feature_detected!("avx512f") {
            return;
        }
        // Odd sizes (a partial k block, a partial tile row and partial column
        // blocks), the hidden layers' size, and more column blocks than one
        // pass over the rows takes, not a whole number of such passes.
        for (k, n) in [(70, 37), (256, 256), (64, 200)] {
            tiles_of(k, n);
        }
    }

    /// [`int8_tiles_hold_what_the_layout_says`] for one size.
    fn tiles_of(k: usize, n: usize) {
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let mut src: Vec<f32> = (0..k * n).map(|_| rng.random_range(-1.0f32..1.0)).collect();
        // A column of zeros packs as zeros with scale 0.
        for r in 0..k {
            src[r * n + 5] = 0.0;
        }
        let kb = round_up(k, TILE_K_INT8) / TILE_K_INT8;
        let mut w = Aligned::<u8>::zeroed(n.div_ceil(TILE_N) * kb * TILE_BYTES);
        let scale = pack_int8(&src, k, n, kb, &mut w).expect("finite weights");
        assert_eq!(scale.len(), round_up(n, TILE_N));
        let mut expect = vec![0u8; w.len()];
        for c in 0..n {
            let max = (0..k).map(|r| src[r * n + c].abs()).fold(0.0f32, f32::max);
            assert_eq!(scale[c], if max > 0.0 { max / 127.0 } else { 0.0 }, "column {c}");
            for r in 0..k {
                let q = if max > 0.0 {
                    (src[r * n + c] * (127.0 / max)).round_ties_even()
                } else {
                    0.0
                };
                let tile = (c / TILE_N) * kb + r / TILE_K_INT8;
                expect[tile * TILE_BYTES + (r % TILE_K_INT8 / 4) * 64 + (c % TILE_N) * 4 + r % 4] = q as i8 as u8;
            }
        }
        assert!(scale[n..].iter().all(|&s| s == 0.0));
        assert!(expect == *w, "{k} x {n}: the packed tiles differ from the layout");
        // A non-finite weight anywhere leaves the layer to bf16.
        src[3 * n + n - 1] = f32::INFINITY;
        assert!(pack_int8(&src, k, n, kb, &mut w).is_none());
    }
}
