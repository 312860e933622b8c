//! Zero-copy access to the f32 data of CPU tensors, for the loops that
//! candle has no fused op for (Adam, Polyak, normalisation).

use candle_core::{Device, Storage, Tensor};

use crate::Result;

/// Calls `f` with the tensor's data as one contiguous f32 slice.
pub(crate) fn with_f32<R>(t: &Tensor, f: impl FnOnce(&[f32]) -> R) -> Result<R> {
    let t = if t.is_contiguous() { t.clone() } else { t.contiguous()? };
    let (storage, layout) = t.storage_and_layout();
    let Storage::Cpu(cpu) = &*storage else {
        return Err(candle_core::Error::Msg("qmp-nets runs on the CPU device only".into()).into());
    };
    let data = cpu.as_slice::<f32>()?;
    let (start, end) = layout.contiguous_offsets().expect("made contiguous above");
    Ok(f(&data[start..end]))
}

/// A tensor of the given shape that owns `data` (no copy).
pub(crate) fn from_vec(data: Vec<f32>, shape: &[usize]) -> Result<Tensor> {
    Ok(Tensor::from_vec(data, shape, &Device::Cpu)?)
}

/// `f(z[i, j] + b[j])` for a (rows, cols) tensor `z` and a bias of `cols`,
/// in one pass (candle would take two: a broadcast add, then the activation).
pub(crate) fn bias_map(z: &Tensor, b: &Tensor, f: impl Fn(f32) -> f32) -> Result<Tensor> {
    let cols = b.elem_count();
    let out = with_f32(z, |z| {
        with_f32(b, |b| {
            let mut out = Vec::with_capacity(z.len());
            for row in z.chunks_exact(cols) {
                out.extend(row.iter().zip(b).map(|(&z, &b)| f(z + b)));
            }
            out
        })
    })??;
    from_vec(out, z.dims())
}

/// `d * (x > 0)` elementwise: the ReLU backward pass in one pass.
pub(crate) fn relu_grad(d: &Tensor, x: &Tensor) -> Result<Tensor> {
    let out = with_f32(d, |d| {
        with_f32(x, |x| {
            d.iter()
                .zip(x)
                .map(|(&d, &x)| if x > 0.0 { d } else { 0.0 })
                .collect::<Vec<f32>>()
        })
    })??;
    from_vec(out, d.dims())
}

/// Column sums of a (rows, cols) tensor, as a (cols,) tensor.
pub(crate) fn column_sums(d: &Tensor) -> Result<Tensor> {
    let cols = d.dims()[1];
    let out = with_f32(d, |d| {
        let mut acc = vec![0.0f32; cols];
        for row in d.chunks_exact(cols) {
            for (a, &x) in acc.iter_mut().zip(row) {
                *a += x;
            }
        }
        acc
    })?;
    from_vec(out, &[cols])
}
