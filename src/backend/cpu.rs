//! The CPU backend: the oracle every GPU kernel is tested against, and fast in its own right.
//! Matrix products go through `matrixmultiply`'s sgemm (measured against `gemm` 0.19 on this
//! machine: 185 vs 114 GFLOP/s at 256³ on 2 threads), which takes arbitrary strides, so the
//! transposes of the backward pass cost nothing. Elementwise work splits over rayon when large.
//!
//! Results are a pure function of the inputs: no op reduces in a thread-dependent order, so
//! reruns with the same seed are bitwise identical.

use std::cell::UnsafeCell;
use std::sync::Arc;

use rayon::prelude::*;

use super::{
    check_view, tanh_gaussian_math as tg, AdamStep, Backend, BackendKind, Linear, TanhGaussian,
    View,
};
use crate::error::{Error, Result};
use crate::rng;

/// Below this many elements, elementwise loops stay on one thread (rayon's fork costs ~µs).
const PAR_MIN: usize = 1 << 15;

/// A host buffer with GPU-like aliasing rules: ops get raw access, and each op checks that its
/// output views do not overlap its other views before touching memory.
pub struct CpuBuffer(Arc<Storage>);

struct Storage(UnsafeCell<Vec<f32>>);
// SAFETY: access goes only through ops that check their views for overlap first; concurrent ops
// on the same buffer from different threads are the caller's responsibility, as on a GPU queue.
unsafe impl Sync for Storage {}
unsafe impl Send for Storage {}

impl CpuBuffer {
    fn ptr(&self) -> *mut f32 {
        unsafe { (*self.0 .0.get()).as_mut_ptr() }
    }
    fn len(&self) -> usize {
        unsafe { (*self.0 .0.get()).len() }
    }
    fn id(&self) -> usize {
        Arc::as_ptr(&self.0) as usize
    }
}

pub struct CpuBackend {
    threads: usize,
}

impl Default for CpuBackend {
    fn default() -> Self {
        Self::new()
    }
}

impl CpuBackend {
    pub fn new() -> Self {
        let threads = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
        // matrixmultiply reads MATMUL_NUM_THREADS once and otherwise counts *physical* cores,
        // which a VM may report as 1; ask for what the machine actually offers.
        if std::env::var_os("MATMUL_NUM_THREADS").is_none() {
            std::env::set_var("MATMUL_NUM_THREADS", threads.min(4).to_string());
        }
        CpuBackend { threads }
    }
}

/// A checked view: bounds verified, ready to be turned into a slice.
struct Raw {
    id: usize,
    ptr: *mut f32,
    off: usize,
    len: usize,
}

impl Raw {
    fn of(op: &'static str, what: &str, v: View<CpuBuffer>, want: usize) -> Result<Raw> {
        check_view(op, what, v.off, v.len, v.buf.len(), want)?;
        Ok(Raw { id: v.buf.id(), ptr: v.buf.ptr(), off: v.off, len: v.len })
    }
    fn overlaps(&self, o: &Raw) -> bool {
        self.id == o.id && self.off < o.off + o.len && o.off < self.off + self.len
    }
    /// SAFETY: the caller has checked via `disjoint` that no mutable view aliases this one.
    unsafe fn slice<'a>(&self) -> &'a [f32] {
        std::slice::from_raw_parts(self.ptr.add(self.off), self.len)
    }
    unsafe fn slice_mut<'a>(&self) -> &'a mut [f32] {
        std::slice::from_raw_parts_mut(self.ptr.add(self.off), self.len)
    }
}

/// Every output must be disjoint from every other view of the op.
fn disjoint(op: &'static str, outputs: &[&Raw], inputs: &[&Raw]) -> Result<()> {
    for (i, o) in outputs.iter().enumerate() {
        for other in inputs.iter().chain(outputs[i + 1..].iter()) {
            if o.overlaps(other) {
                return Err(Error::shape(op, "an output view overlaps another view of the same call"));
            }
        }
    }
    Ok(())
}

/// `c = alpha · A·B + beta · c`, with `A: [m, k]` and `B: [k, n]` given by element strides and
/// `c` row-major with row stride `n`.
#[allow(clippy::too_many_arguments)]
unsafe fn sgemm(
    m: usize,
    k: usize,
    n: usize,
    a: *const f32,
    rsa: usize,
    csa: usize,
    b: *const f32,
    rsb: usize,
    csb: usize,
    beta: f32,
    c: *mut f32,
) {
    matrixmultiply::sgemm(
        m, k, n, 1.0, a, rsa as isize, csa as isize, b, rsb as isize, csb as isize, beta, c,
        n as isize, 1,
    );
}

fn par_rows(data: &mut [f32], row: usize, f: impl Fn(usize, &mut [f32]) + Sync + Send) {
    if data.len() >= PAR_MIN && row > 0 {
        let rows_per = (PAR_MIN / row).max(1);
        data.par_chunks_mut(rows_per * row).enumerate().for_each(|(ci, chunk)| {
            for (ri, r) in chunk.chunks_mut(row).enumerate() {
                f(ci * rows_per + ri, r);
            }
        });
    } else if row > 0 {
        for (ri, r) in data.chunks_mut(row).enumerate() {
            f(ri, r);
        }
    }
}

impl Backend for CpuBackend {
    type Buffer = CpuBuffer;

    fn kind(&self) -> BackendKind {
        BackendKind::Cpu
    }

    fn describe(&self) -> String {
        format!("cpu ({} threads, matrixmultiply sgemm)", self.threads)
    }

    fn zeros(&self, len: usize) -> Result<CpuBuffer> {
        Ok(CpuBuffer(Arc::new(Storage(UnsafeCell::new(vec![0.0; len])))))
    }

    fn upload(&self, data: &[f32]) -> Result<CpuBuffer> {
        Ok(CpuBuffer(Arc::new(Storage(UnsafeCell::new(data.to_vec())))))
    }

    fn len(&self, buf: &CpuBuffer) -> usize {
        buf.len()
    }

    fn write(&self, dst: View<CpuBuffer>, data: &[f32]) -> Result<()> {
        let d = Raw::of("write", "destination", dst, data.len())?;
        unsafe { d.slice_mut() }.copy_from_slice(data);
        Ok(())
    }

    fn read(&self, src: View<CpuBuffer>) -> Result<Vec<f32>> {
        let s = Raw::of("read", "source", src, src.len)?;
        Ok(unsafe { s.slice() }.to_vec())
    }

    fn copy(&self, src: View<CpuBuffer>, dst: View<CpuBuffer>) -> Result<()> {
        let s = Raw::of("copy", "source", src, src.len)?;
        let d = Raw::of("copy", "destination", dst, src.len)?;
        disjoint("copy", &[&d], &[&s])?;
        unsafe { d.slice_mut().copy_from_slice(s.slice()) };
        Ok(())
    }

    fn fill(&self, dst: View<CpuBuffer>, value: f32) -> Result<()> {
        let d = Raw::of("fill", "destination", dst, dst.len)?;
        unsafe { d.slice_mut() }.fill(value);
        Ok(())
    }

    fn flush(&self) -> Result<()> {
        Ok(())
    }

    fn linear_forward(
        &self,
        l: Linear,
        x: View<CpuBuffer>,
        w: View<CpuBuffer>,
        b: View<CpuBuffer>,
        y: View<CpuBuffer>,
    ) -> Result<()> {
        const OP: &str = "linear_forward";
        let xr = Raw::of(OP, "input x", x, l.batch * l.inp)?;
        let wr = Raw::of(OP, "weight W", w, l.out * l.inp)?;
        let br = Raw::of(OP, "bias b", b, l.out)?;
        let yr = Raw::of(OP, "output y", y, l.batch * l.out)?;
        disjoint(OP, &[&yr], &[&xr, &wr, &br])?;
        let (ys, bs) = unsafe { (yr.slice_mut(), br.slice()) };
        // Seed y with the bias, then accumulate x·Wᵀ onto it (beta = 1): one pass over y saved.
        par_rows(ys, l.out, |_, row| row.copy_from_slice(bs));
        if l.inp > 0 {
            // Wᵀ as a [inp, out] operand: element (i, o) sits at o·inp + i.
            unsafe {
                sgemm(l.batch, l.inp, l.out, xr.ptr.add(xr.off), l.inp, 1, wr.ptr.add(wr.off), 1,
                    l.inp, 1.0, yr.ptr.add(yr.off));
            }
        }
        let act = l.act;
        if act != super::Activation::Identity {
            par_rows(ys, l.out, |_, row| row.iter_mut().for_each(|v| *v = act.apply(*v)));
        }
        Ok(())
    }

    fn linear_backward(
        &self,
        l: Linear,
        x: View<CpuBuffer>,
        w: View<CpuBuffer>,
        y: View<CpuBuffer>,
        dy: View<CpuBuffer>,
        dx: Option<View<CpuBuffer>>,
        dw: View<CpuBuffer>,
        db: View<CpuBuffer>,
        accumulate: bool,
    ) -> Result<()> {
        const OP: &str = "linear_backward";
        let xr = Raw::of(OP, "input x", x, l.batch * l.inp)?;
        let wr = Raw::of(OP, "weight W", w, l.out * l.inp)?;
        let yr = Raw::of(OP, "output y", y, l.batch * l.out)?;
        let dyr = Raw::of(OP, "gradient dy", dy, l.batch * l.out)?;
        let dwr = Raw::of(OP, "gradient dW", dw, l.out * l.inp)?;
        let dbr = Raw::of(OP, "gradient db", db, l.out)?;
        let dxr = match dx {
            Some(v) => Some(Raw::of(OP, "gradient dx", v, l.batch * l.inp)?),
            None => None,
        };
        let mut outs = vec![&dyr, &dwr, &dbr];
        if let Some(d) = &dxr {
            outs.push(d);
        }
        disjoint(OP, &outs, &[&xr, &wr, &yr])?;

        let (dz, ys) = unsafe { (dyr.slice_mut(), yr.slice()) };
        let act = l.act;
        if act != super::Activation::Identity {
            par_rows(dz, l.out, |r, row| {
                let yrow = &ys[r * l.out..(r + 1) * l.out];
                for (g, &yv) in row.iter_mut().zip(yrow) {
                    *g *= act.grad_from_output(yv);
                }
            });
        }
        let beta = if accumulate { 1.0 } else { 0.0 };
        unsafe {
            // dW = dzᵀ · x: dzᵀ element (o, b) sits at b·out + o.
            sgemm(l.out, l.batch, l.inp, dyr.ptr.add(dyr.off), 1, l.out, xr.ptr.add(xr.off), l.inp,
                1, beta, dwr.ptr.add(dwr.off));
            if let Some(d) = &dxr {
                // dx = dz · W.
                sgemm(l.batch, l.out, l.inp, dyr.ptr.add(dyr.off), l.out, 1, wr.ptr.add(wr.off),
                    l.inp, 1, 0.0, d.ptr.add(d.off));
            }
        }
        let dbs = unsafe { dbr.slice_mut() };
        column_sums_into(dz, l.batch, l.out, 1.0, dbs, accumulate);
        Ok(())
    }

    fn column_sums(
        &self,
        x: View<CpuBuffer>,
        rows: usize,
        cols: usize,
        scale: f32,
        out: View<CpuBuffer>,
    ) -> Result<()> {
        const OP: &str = "column_sums";
        let xr = Raw::of(OP, "input", x, rows * cols)?;
        let or = Raw::of(OP, "output", out, cols)?;
        disjoint(OP, &[&or], &[&xr])?;
        column_sums_into(unsafe { xr.slice() }, rows, cols, scale, unsafe { or.slice_mut() }, false);
        Ok(())
    }

    fn sum_squares(&self, x: View<CpuBuffer>, out: View<CpuBuffer>) -> Result<()> {
        const OP: &str = "sum_squares";
        let xr = Raw::of(OP, "input", x, x.len)?;
        let or = Raw::of(OP, "output", out, 1)?;
        disjoint(OP, &[&or], &[&xr])?;
        let s = sum_sq(unsafe { xr.slice() });
        unsafe { or.slice_mut()[0] = s };
        Ok(())
    }

    fn adam(
        &self,
        s: AdamStep,
        params: View<CpuBuffer>,
        grads: View<CpuBuffer>,
        m: View<CpuBuffer>,
        v: View<CpuBuffer>,
        grad_sumsq: Option<View<CpuBuffer>>,
    ) -> Result<()> {
        const OP: &str = "adam";
        let n = params.len;
        let pr = Raw::of(OP, "params", params, n)?;
        let gr = Raw::of(OP, "grads", grads, n)?;
        let mr = Raw::of(OP, "first moment m", m, n)?;
        let vr = Raw::of(OP, "second moment v", v, n)?;
        let clip = adam_clip_scale(OP, s, grad_sumsq.map(|g| Raw::of(OP, "grad_sumsq", g, 1)).transpose()?)?;
        disjoint(OP, &[&pr, &mr, &vr], &[&gr])?;
        let c = AdamConsts::new(s, clip);
        let (p, g, m, v) = unsafe { (pr.slice_mut(), gr.slice(), mr.slice_mut(), vr.slice_mut()) };
        let chunk = PAR_MIN;
        if n >= 2 * chunk {
            p.par_chunks_mut(chunk)
                .zip(g.par_chunks(chunk))
                .zip(m.par_chunks_mut(chunk))
                .zip(v.par_chunks_mut(chunk))
                .for_each(|(((p, g), m), v)| c.apply(p, g, m, v));
        } else {
            c.apply(p, g, m, v);
        }
        Ok(())
    }

    fn polyak(&self, tau: f32, source: View<CpuBuffer>, target: View<CpuBuffer>) -> Result<()> {
        const OP: &str = "polyak";
        let sr = Raw::of(OP, "source", source, source.len)?;
        let tr = Raw::of(OP, "target", target, source.len)?;
        disjoint(OP, &[&tr], &[&sr])?;
        let (s, t) = unsafe { (sr.slice(), tr.slice_mut()) };
        for (t, &s) in t.iter_mut().zip(s) {
            *t = tau * s + (1.0 - tau) * *t;
        }
        Ok(())
    }

    fn mse(
        &self,
        pred: View<CpuBuffer>,
        target: View<CpuBuffer>,
        scale: f32,
        grad: View<CpuBuffer>,
        loss: View<CpuBuffer>,
    ) -> Result<()> {
        const OP: &str = "mse";
        let n = pred.len;
        let pr = Raw::of(OP, "prediction", pred, n)?;
        let tr = Raw::of(OP, "target", target, n)?;
        let gr = Raw::of(OP, "gradient", grad, n)?;
        let lr = Raw::of(OP, "loss", loss, 1)?;
        disjoint(OP, &[&gr, &lr], &[&pr, &tr])?;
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

    fn clamp(&self, x: View<CpuBuffer>, lo: f32, hi: f32) -> Result<()> {
        let xr = Raw::of("clamp", "input", x, x.len)?;
        unsafe { xr.slice_mut() }.iter_mut().for_each(|v| *v = v.clamp(lo, hi));
        Ok(())
    }

    fn tanh_gaussian_sample(
        &self,
        d: TanhGaussian,
        mean_log_std: View<CpuBuffer>,
        action: View<CpuBuffer>,
        log_prob: View<CpuBuffer>,
        noise: View<CpuBuffer>,
    ) -> Result<()> {
        const OP: &str = "tanh_gaussian_sample";
        let a = d.dim;
        let mr = Raw::of(OP, "actor output [mean, log_std]", mean_log_std, d.batch * 2 * a)?;
        let ar = Raw::of(OP, "action", action, d.batch * a)?;
        let lr = Raw::of(OP, "log_prob", log_prob, d.batch)?;
        let nr = Raw::of(OP, "noise", noise, d.batch * a)?;
        disjoint(OP, &[&ar, &lr, &nr], &[&mr])?;
        let (ms, acts, lps, xis) =
            unsafe { (mr.slice(), ar.slice_mut(), lr.slice_mut(), nr.slice_mut()) };
        for r in 0..d.batch {
            let mut lp = 0.0f32;
            for i in 0..a {
                let mu = ms[r * 2 * a + i];
                let log_std = ms[r * 2 * a + a + i].clamp(d.log_std_min, d.log_std_max);
                let xi = tanh_gaussian_noise(&d, r, i);
                let u = mu + log_std.exp() * xi;
                acts[r * a + i] = u.tanh();
                xis[r * a + i] = xi;
                lp += -0.5 * xi * xi - log_std - tg::HALF_LOG_2PI - tg::log1m_tanh_sq(u);
            }
            lps[r] = lp;
        }
        Ok(())
    }

    fn tanh_gaussian_backward(
        &self,
        d: TanhGaussian,
        mean_log_std: View<CpuBuffer>,
        noise: View<CpuBuffer>,
        action: View<CpuBuffer>,
        d_action: View<CpuBuffer>,
        d_log_prob: View<CpuBuffer>,
        d_mean_log_std: View<CpuBuffer>,
    ) -> Result<()> {
        const OP: &str = "tanh_gaussian_backward";
        let a = d.dim;
        let mr = Raw::of(OP, "actor output [mean, log_std]", mean_log_std, d.batch * 2 * a)?;
        let nr = Raw::of(OP, "noise", noise, d.batch * a)?;
        let ar = Raw::of(OP, "action", action, d.batch * a)?;
        let gar = Raw::of(OP, "d_action", d_action, d.batch * a)?;
        let glr = Raw::of(OP, "d_log_prob", d_log_prob, d.batch)?;
        let gmr = Raw::of(OP, "d_mean_log_std", d_mean_log_std, d.batch * 2 * a)?;
        disjoint(OP, &[&gmr], &[&mr, &nr, &ar, &gar, &glr])?;
        let (ms, xis, acts, gas, gls, out) = unsafe {
            (mr.slice(), nr.slice(), ar.slice(), gar.slice(), glr.slice(), gmr.slice_mut())
        };
        for r in 0..d.batch {
            for i in 0..a {
                let (mu_g, ls_g) = tanh_gaussian_grad(
                    &d,
                    ms[r * 2 * a + a + i],
                    xis[r * a + i],
                    acts[r * a + i],
                    gas[r * a + i],
                    gls[r],
                );
                out[r * 2 * a + i] = mu_g;
                out[r * 2 * a + a + i] = ls_g;
            }
        }
        Ok(())
    }
}

/// ξ for row r, dimension i: lanes 0 and 1 of one hash, by Box–Muller (as in the WGSL).
pub(crate) fn tanh_gaussian_noise(d: &TanhGaussian, r: usize, i: usize) -> f32 {
    let h = rng::hash(d.seed, d.stream, d.counter.wrapping_add((r * d.dim + i) as u32));
    rng::box_muller(h[0], h[1])[0]
}

/// dL/dμ and dL/d(log σ) for one coordinate, with u = μ + σξ and a = tanh u:
/// d(log π)/du = 2a (from −log(1 − a²)); da/du = 1 − a²; du/d(log σ) = σξ; ∂(log π)/∂(log σ) = −1.
pub(crate) fn tanh_gaussian_grad(
    d: &TanhGaussian,
    raw_log_std: f32,
    xi: f32,
    a: f32,
    ga: f32,
    gl: f32,
) -> (f32, f32) {
    let g_u = ga * (1.0 - a * a) + gl * 2.0 * a;
    let inside = raw_log_std >= d.log_std_min && raw_log_std <= d.log_std_max;
    let sigma = raw_log_std.clamp(d.log_std_min, d.log_std_max).exp();
    let g_ls = if inside { g_u * sigma * xi - gl } else { 0.0 };
    (g_u, g_ls)
}

/// Column sums in a fixed order (rows ascending), so results do not depend on thread count.
fn column_sums_into(x: &[f32], rows: usize, cols: usize, scale: f32, out: &mut [f32], acc: bool) {
    let mut sums = vec![0.0f32; cols];
    for r in 0..rows {
        for (s, &v) in sums.iter_mut().zip(&x[r * cols..(r + 1) * cols]) {
            *s += v;
        }
    }
    for (o, s) in out.iter_mut().zip(sums) {
        *o = if acc { *o + scale * s } else { scale * s };
    }
}

/// Σx² in fixed blocks of 1024 summed in order: deterministic, and accurate enough for norms.
fn sum_sq(x: &[f32]) -> f32 {
    let partials: Vec<f32> = if x.len() >= PAR_MIN {
        x.par_chunks(1024).map(|c| c.iter().map(|v| v * v).sum::<f32>()).collect()
    } else {
        x.chunks(1024).map(|c| c.iter().map(|v| v * v).sum::<f32>()).collect()
    };
    partials.iter().sum()
}

/// The global-norm clip factor `min(1, max_norm / (‖g‖ + 1e-6))`, as in PyTorch.
fn adam_clip_scale(op: &'static str, s: AdamStep, sumsq: Option<Raw>) -> Result<f32> {
    match (s.max_grad_norm, sumsq) {
        (None, _) => Ok(1.0),
        (Some(max), Some(r)) => {
            let ss = unsafe { r.slice() }[0];
            Ok(clip_scale(max, ss))
        }
        (Some(_), None) => Err(Error::shape(op, "max_grad_norm is set but no grad_sumsq view was given")),
    }
}

pub(crate) fn clip_scale(max_norm: f32, sumsq: f32) -> f32 {
    (max_norm / (sumsq.sqrt() + 1e-6)).min(1.0)
}

struct AdamConsts {
    s: AdamStep,
    clip: f32,
    bc1: f32,
    bc2_sqrt: f32,
}

impl AdamConsts {
    fn new(s: AdamStep, clip: f32) -> Self {
        let t = s.t.max(1) as i32;
        AdamConsts {
            s,
            clip,
            bc1: 1.0 - s.beta1.powi(t),
            bc2_sqrt: (1.0 - s.beta2.powi(t)).sqrt(),
        }
    }
    /// θ ← θ − lr · m̂ / (√v̂ + ε), written as PyTorch does:
    /// θ ← θ − (lr / bc1) · m / (√v / √bc2 + ε).
    fn apply(&self, p: &mut [f32], g: &[f32], m: &mut [f32], v: &mut [f32]) {
        let s = &self.s;
        let step = s.lr / self.bc1;
        for i in 0..p.len() {
            let gi = g[i] * self.clip + s.weight_decay * p[i];
            m[i] = s.beta1 * m[i] + (1.0 - s.beta1) * gi;
            v[i] = s.beta2 * v[i] + (1.0 - s.beta2) * gi * gi;
            p[i] -= step * m[i] / (v[i].sqrt() / self.bc2_sqrt + s.eps);
        }
    }
}
