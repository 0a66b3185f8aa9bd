//! Dense layers on the CPU: the forward and backward products, layer normalisation, column
//! sums, sums of squares and the mean squared error.

use rayon::prelude::*;

use super::gemm::{sgemm, PAR_GEMM_MACS};
use super::simd::{act_grad, activate_bias};
use super::{CpuBuffer, Raw, PAR_MIN};
use crate::backend::{
    awake, check, Activation, LayerNorm, LayerNormBackward, Linear, LinearBackward, View,
};
use crate::error::Result;

/// From this many multiply-adds a layer's forward product is split in two by rows, and its dW
/// and dx are computed at once, on two threads; below it the join costs more than it saves.
const SPLIT_MACS: usize = 1 << 18;

/// Input layers up to this wide compute dW through its transpose (see `linear_backward`).
const NARROW_INP: usize = 32;

/// The forward split falls on a multiple of this many rows, so that both halves keep whole
/// register tiles of the GEMM kernel.
const SPLIT_ROWS: usize = 16;

/// `f(first_row, block)` over blocks of whole rows of `data`, in parallel when it is large.
/// Each call covers many rows, so that the multiversioned loops inside pay their dispatch once
/// a block rather than once a row (per-row calls cost PPO's 64-wide tanh layers 20%).
fn par_row_blocks(data: &mut [f32], row: usize, f: impl Fn(usize, &mut [f32]) + Sync + Send) {
    if row == 0 {
        return;
    }
    if data.len() >= PAR_MIN {
        awake::keep_awake();
        let rows_per = (PAR_MIN / row).max(1);
        data.par_chunks_mut(rows_per * row)
            .enumerate()
            .for_each(|(ci, chunk)| f(ci * rows_per, chunk));
    } else {
        f(0, data);
    }
}

pub(super) fn linear_forward(
    l: Linear,
    x: View<CpuBuffer>,
    w: View<CpuBuffer>,
    b: View<CpuBuffer>,
    y: View<CpuBuffer>,
) -> Result<()> {
    check::linear_forward(l, x, w, b, y)?;
    let xr = Raw::new(x);
    let wr = Raw::new(w);
    let br = Raw::new(b);
    let yr = Raw::new(y);
    let bs = unsafe { br.slice() };
    let act = l.act;
    // Rows [r0, r1) of y: the product, then bias and activation while y is still in cache.
    let rows = |r0: usize, r1: usize| unsafe {
        let ys = std::slice::from_raw_parts_mut(yr.at().add(r0 * l.out), (r1 - r0) * l.out);
        if l.inp > 0 {
            // Wᵀ as a [inp, out] operand: element (i, o) sits at o·inp + i.
            sgemm(
                r1 - r0,
                l.inp,
                l.out,
                xr.at().add(r0 * l.inp),
                l.inp,
                1,
                wr.at(),
                1,
                l.inp,
                0.0,
                ys.as_mut_ptr(),
            );
        } else {
            ys.fill(0.0);
        }
        par_row_blocks(ys, l.out, |_, rows| activate_bias(act, rows, bs));
    };
    // A mid-sized product runs as two halves of rows at once, one per core, so that a single
    // network's forward pass (DDPG's critic, PPO's minibatch) takes both. The split depends on
    // the shape alone, and each row's sums are computed the same way whichever thread runs
    // it; inside a join that already fills the pool (the twin critics) rayon runs the halves
    // one after the other.
    let macs = l.batch * l.inp * l.out;
    if (SPLIT_MACS..PAR_GEMM_MACS).contains(&macs) && l.batch >= 2 * SPLIT_ROWS {
        let mid = (l.batch / 2).div_ceil(SPLIT_ROWS) * SPLIT_ROWS;
        awake::join(|| rows(0, mid), || rows(mid, l.batch));
    } else {
        rows(0, l.batch);
    }
    Ok(())
}

#[allow(clippy::too_many_arguments, clippy::type_complexity)]
pub(super) fn linear_backward(l: Linear, io: LinearBackward<CpuBuffer>) -> Result<()> {
    check::linear_backward(l, &io)?;
    let LinearBackward { x, w, y, dy, dx, grads, accumulate } = io;
    let xr = Raw::new(x);
    let wr = Raw::new(w);
    let yr = Raw::new(y);
    let dyr = Raw::new(dy);
    let g = grads.map(|(dw, db)| (Raw::new(dw), Raw::new(db)));
    let dxr = dx.map(Raw::new);

    let (dz, ys) = unsafe { (dyr.slice_mut(), yr.slice()) };
    let act = l.act;
    if act != Activation::Identity {
        par_row_blocks(dz, l.out, |r, rows| {
            act_grad(act, rows, &ys[r * l.out..r * l.out + rows.len()])
        });
    }
    let beta = if accumulate { 1.0 } else { 0.0 };
    let dz: &[f32] = &dz[..l.batch * l.out];
    let weight_grads = || unsafe {
        let Some((dwr, dbr)) = &g else { return };
        let xs = xr.slice();
        if (1..=SMALL_INP).contains(&l.inp) {
            thin_weight_grad(dz, xs, l.inp, l.out, dwr.slice_mut(), accumulate);
        } else if l.out == 1 {
            // A single output row: dWᵀ, [inp, 1], is laid out as dW, so the roles of x and
            // dz swap.
            thin_weight_grad(xs, dz, 1, l.inp, dwr.slice_mut(), accumulate);
        } else if l.inp <= NARROW_INP && l.out >= 4 * l.inp {
            // A narrow input layer: dWᵀ = xᵀ · dz, [inp, out], then transposed into dW.
            // gemm ran this orientation in half the time of dW's own at 256 × 17 × 400
            // (26 against 50 µs; 1.2× at 256 × 23 × 256), and lost to it on square and
            // wide layers.
            let mut dwt = vec![0.0f32; l.inp * l.out];
            sgemm(
                l.inp,
                l.batch,
                l.out,
                xr.at(),
                1,
                l.inp,
                dyr.at(),
                l.out,
                1,
                0.0,
                dwt.as_mut_ptr(),
            );
            let dw = dwr.slice_mut();
            for (o, row) in dw.chunks_exact_mut(l.inp).enumerate() {
                for (i, d) in row.iter_mut().enumerate() {
                    let v = dwt[i * l.out + o];
                    *d = if accumulate { *d + v } else { v };
                }
            }
        } else {
            // dW = dzᵀ · x: dzᵀ element (o, b) sits at b·out + o.
            sgemm(l.out, l.batch, l.inp, dyr.at(), 1, l.out, xr.at(), l.inp, 1, beta, dwr.at());
        }
        column_sums_into(dz, l.batch, l.out, 1.0, dbr.slice_mut(), accumulate);
    };
    let input_grad = || unsafe {
        let Some(d) = &dxr else { return };
        // dx = dz · W.
        sgemm(l.batch, l.out, l.inp, dyr.at(), l.out, 1, wr.at(), l.inp, 1, 0.0, d.at());
    };
    // dW and dx read the same dz and write disjoint outputs (checked above), so they can
    // run at once: a single-threaded 256³ backward then takes both cores. Over four
    // alternating rounds of `cargo bench --bench critic_update` the median 17-400-300-6
    // update fell from 2.10–2.45 ms to 1.77–1.91 ms. Each result is computed the same way
    // whichever thread runs it, so the bits do not depend on the thread count. Inside a
    // join that already fills the pool (the twin critics) rayon runs the two halves one
    // after the other.
    let macs = l.batch * l.inp * l.out;
    if g.is_some() && dxr.is_some() && (SPLIT_MACS..PAR_GEMM_MACS).contains(&macs) {
        awake::join(weight_grads, input_grad);
    } else {
        weight_grads();
        input_grad();
    }
    Ok(())
}

/// Rows a block of the layer norm covers: the whole matrix when it is small, else blocks of
/// about [`PAR_MIN`] elements, one task each. The blocks follow from the shape alone, so the
/// partial sums of dγ and dβ, added in block order, do not depend on the thread count.
fn layer_norm_block_rows(rows: usize, width: usize) -> usize {
    if rows * width >= PAR_MIN {
        (PAR_MIN / width).max(1)
    } else {
        rows.max(1)
    }
}

/// One row's mean and 1/√(σ² + eps), the variance taken about the mean (two passes).
fn row_stats(z: &[f32], eps: f32) -> (f32, f32) {
    let n = z.len() as f32;
    let mean = z.iter().sum::<f32>() / n;
    let var = z.iter().map(|&v| (v - mean) * (v - mean)).sum::<f32>() / n;
    (mean, 1.0 / (var + eps).sqrt())
}

pub(super) fn layer_norm(
    ln: LayerNorm,
    z: View<CpuBuffer>,
    gamma_beta: View<CpuBuffer>,
    y: View<CpuBuffer>,
    stats: View<CpuBuffer>,
) -> Result<()> {
    check::layer_norm(&ln, z, gamma_beta, y, stats)?;
    let (zr, gr, yr, sr) = (Raw::new(z), Raw::new(gamma_beta), Raw::new(y), Raw::new(stats));
    let (zs, gb, ys, st) = unsafe { (zr.slice(), gr.slice(), yr.slice_mut(), sr.slice_mut()) };
    let w = ln.width;
    let (gamma, beta) = gb.split_at(w);
    let block = layer_norm_block_rows(ln.rows, w);
    // Rows from `r0`: y ← γ ⊙ x̂, then act(y + β) by the linear layer's vectorised loop.
    let rows = |r0: usize, yb: &mut [f32], sb: &mut [f32]| {
        for (i, (yrow, s)) in yb.chunks_exact_mut(w).zip(sb.chunks_exact_mut(2)).enumerate() {
            let zrow = &zs[(r0 + i) * w..(r0 + i + 1) * w];
            let (mean, rstd) = row_stats(zrow, ln.eps);
            for ((o, &v), &g) in yrow.iter_mut().zip(zrow).zip(gamma) {
                *o = g * ((v - mean) * rstd);
            }
            s.copy_from_slice(&[mean, rstd]);
        }
        activate_bias(ln.act, yb, beta);
    };
    if block < ln.rows {
        awake::keep_awake();
        ys.par_chunks_mut(block * w)
            .zip(st.par_chunks_mut(block * 2))
            .enumerate()
            .for_each(|(bi, (yb, sb))| rows(bi * block, yb, sb));
    } else {
        rows(0, ys, st);
    }
    Ok(())
}

pub(super) fn layer_norm_backward(ln: LayerNorm, io: LayerNormBackward<CpuBuffer>) -> Result<()> {
    check::layer_norm_backward(&ln, &io)?;
    let LayerNormBackward { z, gamma_beta, y, stats, dy, dz, grads, accumulate } = io;
    let (zr, gbr, yr, sr, dyr, dzr) = (
        Raw::new(z),
        Raw::new(gamma_beta),
        Raw::new(y),
        Raw::new(stats),
        Raw::new(dy),
        Raw::new(dz),
    );
    let (zs, gb, ys, st, dys, dzs) =
        unsafe { (zr.slice(), gbr.slice(), yr.slice(), sr.slice(), dyr.slice(), dzr.slice_mut()) };
    let w = ln.width;
    let gamma = &gb[..w];
    let want_grads = grads.is_some();
    let block = layer_norm_block_rows(ln.rows, w);
    // Rows from `r0`: dz for each, and the block's Σ g ⊙ x̂ and Σ g (empty when not wanted).
    let rows = |r0: usize, dzb: &mut [f32]| -> Vec<f32> {
        let mut sums = vec![0.0f32; if want_grads { 2 * w } else { 0 }];
        let (mut g, mut xhat) = (vec![0.0f32; w], vec![0.0f32; w]);
        for (i, dzrow) in dzb.chunks_exact_mut(w).enumerate() {
            let r = r0 + i;
            let row = r * w..(r + 1) * w;
            let (mean, rstd) = (st[2 * r], st[2 * r + 1]);
            g.copy_from_slice(&dys[row.clone()]);
            act_grad(ln.act, &mut g, &ys[row.clone()]);
            xhat.iter_mut().zip(&zs[row]).for_each(|(x, &v)| *x = (v - mean) * rstd);
            let (mut a, mut b) = (0.0f32, 0.0f32);
            for j in 0..w {
                let d = g[j] * gamma[j];
                a += d;
                b += d * xhat[j];
            }
            let (a, b) = (a / w as f32, b / w as f32);
            for j in 0..w {
                dzrow[j] = rstd * (g[j] * gamma[j] - a - xhat[j] * b);
            }
            if want_grads {
                let (dgamma, dbeta) = sums.split_at_mut(w);
                for j in 0..w {
                    dgamma[j] += g[j] * xhat[j];
                    dbeta[j] += g[j];
                }
            }
        }
        sums
    };
    let partials: Vec<Vec<f32>> = if block < ln.rows {
        awake::keep_awake();
        dzs.par_chunks_mut(block * w).enumerate().map(|(bi, b)| rows(bi * block, b)).collect()
    } else {
        vec![rows(0, dzs)]
    };
    if let Some(g) = grads {
        let gr = Raw::new(g);
        let out = unsafe { gr.slice_mut() };
        let mut sums = vec![0.0f32; 2 * w];
        for p in &partials {
            sums.iter_mut().zip(p).for_each(|(s, v)| *s += v);
        }
        for (o, s) in out.iter_mut().zip(sums) {
            *o = if accumulate { *o + s } else { s };
        }
    }
    Ok(())
}

pub(super) fn column_sums(
    x: View<CpuBuffer>,
    rows: usize,
    cols: usize,
    scale: f32,
    out: View<CpuBuffer>,
) -> Result<()> {
    check::column_sums(x, rows, cols, out)?;
    let xr = Raw::new(x);
    let or = Raw::new(out);
    column_sums_into(unsafe { xr.slice() }, rows, cols, scale, unsafe { or.slice_mut() }, false);
    Ok(())
}

pub(super) fn sum_squares(x: View<CpuBuffer>, out: View<CpuBuffer>) -> Result<()> {
    check::sum_squares(x, out)?;
    let xr = Raw::new(x);
    let or = Raw::new(out);
    let s = sum_sq(unsafe { xr.slice() });
    unsafe { or.slice_mut()[0] = s };
    Ok(())
}

pub(super) fn mse(
    pred: View<CpuBuffer>,
    target: View<CpuBuffer>,
    scale: f32,
    grad: View<CpuBuffer>,
    loss: View<CpuBuffer>,
) -> Result<()> {
    check::mse(pred, target, grad, loss)?;
    let n = pred.len;
    let pr = Raw::new(pred);
    let tr = Raw::new(target);
    let gr = Raw::new(grad);
    let lr = Raw::new(loss);
    let (p, t, g) = unsafe { (pr.slice(), tr.slice(), gr.slice_mut()) };
    let k = 2.0 * scale / n.max(1) as f32;
    for i in 0..n {
        g[i] = k * (p[i] - t[i]);
    }
    // The loss uses the same blocked summation as sum_squares so both backends agree.
    let diff: Vec<f32> = p.iter().zip(t).map(|(a, b)| a - b).collect();
    let l = sum_sq(&diff) / n.max(1) as f32;
    unsafe { lr.slice_mut()[0] = l };
    Ok(())
}

/// Column sums in a fixed order (rows ascending), so results do not depend on thread count.
/// Column sums of a row-major `[rows, cols]` matrix into `out` (scaled, or added to it).
/// Large matrices are summed in fixed blocks of rows, one block per task, and the block sums
/// added in block order, so the result does not depend on the number of threads.
fn column_sums_into(x: &[f32], rows: usize, cols: usize, scale: f32, out: &mut [f32], acc: bool) {
    let sums = if rows * cols >= PAR_MIN && cols > 0 {
        awake::keep_awake();
        let block = (PAR_MIN / 4 / cols).max(1) * cols;
        let partials: Vec<Vec<f32>> = x[..rows * cols]
            .par_chunks(block)
            .map(|c| {
                let mut s = vec![0.0f32; cols];
                add_rows(&mut s, c);
                s
            })
            .collect();
        let mut sums = vec![0.0f32; cols];
        for p in &partials {
            sums.iter_mut().zip(p).for_each(|(s, v)| *s += v);
        }
        sums
    } else {
        let mut sums = vec![0.0f32; cols];
        add_rows(&mut sums, &x[..rows * cols]);
        sums
    };
    for (o, s) in out.iter_mut().zip(sums) {
        *o = if acc { *o + scale * s } else { scale * s };
    }
}

/// The widest input [`thin_weight_grad`] takes: observation layers of the small tasks
/// (Pendulum's 3, its critic's 3 + 1).
const SMALL_INP: usize = 4;

/// `dW (+)= dzᵀ·x` where x has `k` ≤ [`SMALL_INP`] columns and dz has `n`, each element summed
/// over the batch top to bottom; dW is [n, k] row-major. `gemm` computes
/// these shapes at under a tenth of its usual rate: measured at 119 µs for a 4096-row minibatch
/// of PPO's 3 → 64 layer, against 242 µs for the 64 → 64 layer's 21 times the work, and its
/// one-output heads (n = 1 after the swap) ran one float of each 16-wide register.
///
/// The k rows of sums stay in L1 and each is updated by one contiguous loop over n, a shape
/// the compiler vectorises whatever k is. Keeping a 16-wide block's k × 16 sums in registers
/// instead was faster for k = 3 (47 against 70 µs at 4096 × 64) but, depending on k, the
/// compiler vectorised across k with gathers: 159 µs for k = 4 at 256 × 256, where this loop
/// takes 15.
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl+avx2+fma", "x86_64+avx2+fma"))]
fn thin_weight_grad(dz: &[f32], x: &[f32], k: usize, n: usize, dw: &mut [f32], acc: bool) {
    if n == 0 || k == 0 {
        return;
    }
    let mut sums = vec![0.0f32; k * n];
    for (zr, xr) in dz.chunks_exact(n).zip(x.chunks_exact(k)) {
        for (srow, &xi) in sums.chunks_exact_mut(n).zip(xr) {
            srow.iter_mut().zip(zr).for_each(|(s, &z)| *s += xi * z);
        }
    }
    for i in 0..k {
        for o in 0..n {
            let v = sums[i * n + o];
            let d = &mut dw[o * k + i];
            *d = if acc { *d + v } else { v };
        }
    }
}

/// `sums += Σ rows of x`, each column summed top to bottom (the same order at every width).
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl+avx2+fma", "x86_64+avx2+fma"))]
fn add_rows(sums: &mut [f32], x: &[f32]) {
    for row in x.chunks_exact(sums.len()) {
        sums.iter_mut().zip(row).for_each(|(s, v)| *s += v);
    }
}

/// Σx² in fixed blocks of 1024 summed in order: deterministic, and accurate enough for norms.
fn sum_sq(x: &[f32]) -> f32 {
    if x.len() >= PAR_MIN {
        awake::keep_awake();
        let partials: Vec<f32> = x.par_chunks(1024).map(sum_sq_block).collect();
        partials.iter().sum()
    } else {
        x.chunks(1024).map(sum_sq_block).sum()
    }
}

/// Σx² of one block in 16 lanes, element i into lane i mod 16, the lanes then added in order:
/// the same bits at every vector width. A plain `sum` is one chain of dependent additions,
/// which took 4% of a 256-wide critic update for its 67k gradients.
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl+avx2+fma", "x86_64+avx2+fma"))]
fn sum_sq_block(c: &[f32]) -> f32 {
    let mut lanes = [0.0f32; 16];
    let mut blocks = c.chunks_exact(16);
    for b in &mut blocks {
        lanes.iter_mut().zip(b).for_each(|(l, v)| *l += v * v);
    }
    lanes.iter_mut().zip(blocks.remainder()).for_each(|(l, v)| *l += v * v);
    lanes.iter().sum()
}
