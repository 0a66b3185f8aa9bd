//! Dense layers on the GPU: `shaders/linear.wgsl` (the tiled GEMM, the activation gradient),
//! `shaders/layer_norm.wgsl` (layer normalisation) and `shaders/reduce.wgsl` (column sums, sums
//! of squares).

use super::kernels::{
    ActGradParams, ColParams, FinalParams, GemmParams, Kernel, LayerNormParams, MseParams,
    SumSqParams, SUMSQ_CHUNK,
};
use super::{grid, groups_for, off, u32_of, GpuBackend, GpuBuffer};
use crate::backend::{
    check, Activation, LayerNorm, LayerNormBackward, Linear, LinearBackward, View,
};
use crate::error::Result;

pub(super) fn linear_forward(
    gpu: &GpuBackend,
    l: Linear,
    x: View<GpuBuffer>,
    w: View<GpuBuffer>,
    b: View<GpuBuffer>,
    y: View<GpuBuffer>,
) -> Result<()> {
    check::linear_forward(l, x, w, b, y)?;
    const OP: &str = "linear_forward";
    let x_off = off(OP, x)?;
    let w_off = off(OP, w)?;
    let b_off = off(OP, b)?;
    let y_off = off(OP, y)?;
    let (m, n, k) = (u32_of(OP, l.batch)?, u32_of(OP, l.out)?, u32_of(OP, l.inp)?);
    let p = GemmParams {
        m,
        n,
        k,
        flags: 1 | (l.act.code() << 8),
        a_off: x_off,
        a_rs: k,
        a_cs: 1,
        // Wᵀ as [inp, out]: element (i, o) at o·inp + i.
        b_off: w_off,
        b_rs: 1,
        b_cs: k,
        c_off: y_off,
        bias_off: b_off,
    };
    gpu.gemm(&p, [x.buf, w.buf, y.buf, b.buf])
}

#[allow(clippy::too_many_arguments, clippy::type_complexity)]
pub(super) fn linear_backward(
    gpu: &GpuBackend,
    l: Linear,
    io: LinearBackward<GpuBuffer>,
) -> Result<()> {
    check::linear_backward(l, &io)?;
    let LinearBackward { x, w, y, dy, dx, grads, accumulate } = io;
    const OP: &str = "linear_backward";
    let x_off = off(OP, x)?;
    let w_off = off(OP, w)?;
    let y_off = off(OP, y)?;
    let dy_off = off(OP, dy)?;
    let g = match grads {
        Some((dw, db)) => Some((dw, db, off(OP, dw)?, off(OP, db)?)),
        None => None,
    };
    let dx_off = match dx {
        Some(v) => Some(off(OP, v)?),
        None => None,
    };
    let (batch, inp, out) = (u32_of(OP, l.batch)?, u32_of(OP, l.inp)?, u32_of(OP, l.out)?);
    if l.act != Activation::Identity {
        let p = ActGradParams { n: u32_of(OP, l.batch * l.out)?, act: l.act.code(), y_off, dy_off };
        gpu.linear1d(Kernel::ActGrad, l.batch * l.out, &p, &[y.buf, dy.buf])?;
    }
    if let Some((dw, db, dw_off, db_off)) = g {
        // dW = dzᵀ x.
        let p = GemmParams {
            m: out,
            n: inp,
            k: batch,
            flags: if accumulate { 2 } else { 0 },
            a_off: dy_off,
            a_rs: 1,
            a_cs: out,
            b_off: x_off,
            b_rs: inp,
            b_cs: 1,
            c_off: dw_off,
            bias_off: 0,
        };
        gpu.gemm(&p, [dy.buf, x.buf, dw.buf, dw.buf])?;
        let cp = ColParams {
            rows: batch,
            cols: out,
            x_off: dy_off,
            out_off: db_off,
            scale: 1.0,
            accumulate: accumulate as u32,
            _pad: [0; 2],
        };
        gpu.record(Kernel::ColumnSums, &cp, &[dy.buf, db.buf], (out.div_ceil(16).max(1), 1))?;
    }
    if let (Some(dxv), Some(dx_off)) = (dx, dx_off) {
        let p = GemmParams {
            m: batch,
            n: inp,
            k: out,
            flags: 0,
            a_off: dy_off,
            a_rs: out,
            a_cs: 1,
            b_off: w_off,
            b_rs: inp,
            b_cs: 1,
            c_off: dx_off,
            bias_off: 0,
        };
        gpu.gemm(&p, [dy.buf, w.buf, dxv.buf, dxv.buf])?;
    }
    Ok(())
}

/// The parameter block of a layer norm: its shape and activation, the offsets of the views the
/// forward pass reads and writes, and zero for the backward pass's own (filled in by it).
fn layer_norm_params(
    op: &'static str,
    ln: &LayerNorm,
    z: View<GpuBuffer>,
    gamma_beta: View<GpuBuffer>,
    y: View<GpuBuffer>,
    stats: View<GpuBuffer>,
) -> Result<LayerNormParams> {
    Ok(LayerNormParams {
        rows: u32_of(op, ln.rows)?,
        width: u32_of(op, ln.width)?,
        act: ln.act.code(),
        accumulate: 0,
        eps: ln.eps,
        z_off: off(op, z)?,
        gb_off: off(op, gamma_beta)?,
        y_off: off(op, y)?,
        stats_off: off(op, stats)?,
        dy_off: 0,
        dz_off: 0,
        g_off: 0,
    })
}

pub(super) fn layer_norm(
    gpu: &GpuBackend,
    ln: LayerNorm,
    z: View<GpuBuffer>,
    gamma_beta: View<GpuBuffer>,
    y: View<GpuBuffer>,
    stats: View<GpuBuffer>,
) -> Result<()> {
    check::layer_norm(&ln, z, gamma_beta, y, stats)?;
    let p = layer_norm_params("layer_norm", &ln, z, gamma_beta, y, stats)?;
    gpu.linear1d(Kernel::LayerNorm, ln.rows, &p, &[z.buf, gamma_beta.buf, y.buf, stats.buf])
}

pub(super) fn layer_norm_backward(
    gpu: &GpuBackend,
    ln: LayerNorm,
    io: LayerNormBackward<GpuBuffer>,
) -> Result<()> {
    check::layer_norm_backward(&ln, &io)?;
    const OP: &str = "layer_norm_backward";
    let LayerNormBackward { z, gamma_beta, y, stats, dy, dz, grads, accumulate } = io;
    let mut p = layer_norm_params(OP, &ln, z, gamma_beta, y, stats)?;
    p.dy_off = off(OP, dy)?;
    p.dz_off = off(OP, dz)?;
    let bufs = [z.buf, gamma_beta.buf, y.buf, stats.buf, dy.buf, dz.buf];
    gpu.linear1d(Kernel::LayerNormDz, ln.rows, &p, &bufs)?;
    if let Some(g) = grads {
        p.g_off = off(OP, g)?;
        p.accumulate = accumulate as u32;
        let bufs = [z.buf, gamma_beta.buf, y.buf, stats.buf, dy.buf, dz.buf, g.buf];
        gpu.linear1d(Kernel::LayerNormParams, ln.width, &p, &bufs)?;
    }
    Ok(())
}

pub(super) fn column_sums(
    gpu: &GpuBackend,
    x: View<GpuBuffer>,
    rows: usize,
    cols: usize,
    scale: f32,
    out: View<GpuBuffer>,
) -> Result<()> {
    check::column_sums(x, rows, cols, out)?;
    const OP: &str = "column_sums";
    let x_off = off(OP, x)?;
    let out_off = off(OP, out)?;
    let cp = ColParams {
        rows: u32_of(OP, rows)?,
        cols: u32_of(OP, cols)?,
        x_off,
        out_off,
        scale,
        accumulate: 0,
        _pad: [0; 2],
    };
    if cols == 0 {
        return Ok(());
    }
    gpu.record(Kernel::ColumnSums, &cp, &[x.buf, out.buf], (u32_of(OP, cols.div_ceil(16))?, 1))
}

pub(super) fn sum_squares(
    gpu: &GpuBackend,
    x: View<GpuBuffer>,
    out: View<GpuBuffer>,
) -> Result<()> {
    check::sum_squares(x, out)?;
    off("sum_squares", x)?;
    off("sum_squares", out)?;
    gpu.sum_sq(x, None, 1.0, out)
}

pub(super) fn mse(
    gpu: &GpuBackend,
    pred: View<GpuBuffer>,
    target: View<GpuBuffer>,
    scale: f32,
    grad: View<GpuBuffer>,
    loss: View<GpuBuffer>,
) -> Result<()> {
    check::mse(pred, target, grad, loss)?;
    const OP: &str = "mse";
    let n = pred.len;
    let p_off = off(OP, pred)?;
    let t_off = off(OP, target)?;
    let g_off = off(OP, grad)?;
    off(OP, loss)?;
    let p = MseParams {
        n: u32_of(OP, n)?,
        p_off,
        t_off,
        g_off,
        k: 2.0 * scale / n.max(1) as f32,
        _pad: [0; 3],
    };
    gpu.linear1d(Kernel::MseGrad, n, &p, &[pred.buf, target.buf, grad.buf])?;
    gpu.sum_sq(pred, Some(target), 1.0 / n.max(1) as f32, loss)
}

impl GpuBackend {
    /// `out[out_off] = scale · Σ (x − y)²` (mode 1) or `Σ x²` (mode 0), in two dispatches.
    pub(super) fn sum_sq(
        &self,
        x: View<GpuBuffer>,
        y: Option<View<GpuBuffer>>,
        scale: f32,
        out: View<GpuBuffer>,
    ) -> Result<()> {
        let n = x.len;
        let groups = grid(groups_for(n, SUMSQ_CHUNK)?);
        let count = (groups.0 * groups.1) as usize;
        let mut rec = self.lock();
        let too_small = rec.scratch.as_ref().is_none_or(|s| s.len < count);
        if too_small {
            rec.scratch = Some(self.new_buffer(count.next_power_of_two())?);
        }
        let scratch = rec.scratch.take().expect("scratch was just ensured");
        let p = SumSqParams {
            n: u32_of("sum_squares", n)?,
            x_off: u32_of("sum_squares", x.off)?,
            y_off: y.map_or(Ok(0), |y| u32_of("sum_squares", y.off))?,
            mode: y.is_some() as u32,
        };
        let yb = y.map_or(x.buf, |y| y.buf);
        let r1 =
            self.record_locked(&mut rec, Kernel::SumSqPartial, &p, &[x.buf, yb, &scratch], groups);
        let fp = FinalParams {
            count: count as u32,
            out_off: u32_of("sum_squares", out.off)?,
            scale,
            _pad: 0,
        };
        let r2 = r1.and_then(|_| {
            self.record_locked(&mut rec, Kernel::SumFinal, &fp, &[&scratch, out.buf], (1, 1))
        });
        rec.scratch = Some(scratch);
        r2
    }
}
