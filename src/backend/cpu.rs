//! The CPU backend: the oracle every GPU kernel is tested against, and fast in its own right.
//! Matrix products go through the `gemm` crate (0.19 with its `x86-v4` AVX-512 kernels), which
//! takes arbitrary strides, so the transposes of the backward pass cost nothing. Measured
//! against `matrixmultiply` 0.3 on the 2-core AVX-512 reference machine, one thread each: 165 vs
//! 134 GFLOP/s at 256³, 38 vs 4.3 for a 256×256 matrix-vector product (a critic's output layer),
//! 156 vs 113 for PPO's 2048×64×64; with both threads at 4096×1024², 245 against 113 for one. Elementwise work splits over rayon when large.
//!
//! Results are a pure function of the inputs on one machine: no op reduces in a
//! thread-dependent order, so reruns with the same seed are bitwise identical. (The GEMM's
//! blocking follows the CPU's caches and instruction set, so another machine may round
//! differently: a checkpoint resumes bitwise on the machine that wrote it.)

use std::cell::UnsafeCell;
use std::sync::Arc;

use rayon::prelude::*;

use super::check::{check_columns, check_gather, check_view};
use super::{
    ppo_math, tanh_gaussian_math as tg, AdamStep, Backend, BackendKind, Bellman, Gae, Linear,
    PpoPolicyLoss, PpoValueLoss, RngKey, TanhGaussian, View,
};
use crate::error::{Error, Result};
use crate::rng;

/// Below this many elements, elementwise loops stay on one thread: a 2048×64 activation is
/// cheaper to sweep on one core than to split.
const PAR_MIN: usize = 1 << 17;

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

/// Makes the calling thread one of rayon's workers, and the pool's size the machine's cores.
/// Call it first thing on the thread that drives training (the binary, the benches and the
/// examples do). The algorithms run independent work (twin critics, PPO's policy and value
/// updates) through [`super::join`]; from a thread outside the pool each join is injected
/// into it and the caller sleeps on a latch, three thread wake-ups per join. Measured on the
/// 2-core reference machine: PPO's update (320 minibatch joins) went from 161 to 140 ms an
/// iteration, and a 3000-step SAC run (2000 updates) from 13.5 to 11.2 s. Later calls, or a
/// pool already built, leave things as they are.
pub fn init_thread_pool() {
    let _ = rayon::ThreadPoolBuilder::new().use_current_thread().build_global();
}

impl CpuBackend {
    pub fn new() -> Self {
        CpuBackend { threads: rayon::current_num_threads() }
    }
}

/// A checked view: bounds verified, ready to be turned into a slice.
struct Raw {
    id: usize,
    ptr: *mut f32,
    off: usize,
    len: usize,
}

// SAFETY: a Raw is a bounds-checked view that ops turn into slices only after `disjoint` has
// checked that no output aliases another view of the call; sharing it between the two halves
// of a join is then no different from sharing the slices.
unsafe impl Sync for Raw {}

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
        std::slice::from_raw_parts(self.at(), self.len)
    }
    /// The view's first element, through `&self` so that closures capture the whole view.
    unsafe fn at(&self) -> *mut f32 {
        self.ptr.add(self.off)
    }
    unsafe fn slice_mut<'a>(&self) -> &'a mut [f32] {
        std::slice::from_raw_parts_mut(self.at(), self.len)
    }
}

/// Every output must be disjoint from every other view of the op.
fn disjoint(op: &'static str, outputs: &[&Raw], inputs: &[&Raw]) -> Result<()> {
    for (i, o) in outputs.iter().enumerate() {
        for other in inputs.iter().chain(outputs[i + 1..].iter()) {
            if o.overlaps(other) {
                return Err(Error::shape(
                    op,
                    "an output view overlaps another view of the same call",
                ));
            }
        }
    }
    Ok(())
}

/// From this many multiply-adds a layer's forward product is split in two by rows, and its dW
/// and dx are computed at once, on two threads; below it the join costs more than it saves.
const SPLIT_MACS: usize = 1 << 18;

/// Input layers up to this wide compute dW through its transpose (see `linear_backward`).
const NARROW_INP: usize = 32;

/// From this many parameters Adam runs over both cores.
const ADAM_SPLIT: usize = 1 << 15;

/// The forward split falls on a multiple of this many rows, so that both halves keep whole
/// register tiles of the GEMM kernel.
const SPLIT_ROWS: usize = 16;

/// Below this many multiply-adds a product is one single-threaded `gemm` call (or, from
/// [`SPLIT_MACS`], two of them at once): `gemm`'s own threading split a 256³ product into
/// pieces that ran slower on two threads than on one (gemm 0.19: 165 GFLOP/s on one thread,
/// 103 on two, on the 2-core reference machine).
const PAR_GEMM_MACS: usize = 1 << 25;

/// `c = A·B + beta · c`, with `A: [m, k]` and `B: [k, n]` given by element strides and `c`
/// row-major with row stride `n`, through the `gemm` crate (its AVX-512 kernels where the CPU has
/// them). Large products split over rayon's pool, the one pool all CPU work shares.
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
    let threads = rayon::current_num_threads();
    let par = if threads < 2 || m * k * n < PAR_GEMM_MACS {
        gemm::Parallelism::None
    } else {
        super::awake::keep_awake();
        gemm::Parallelism::Rayon(threads)
    };
    // gemm's `alpha` scales the destination and its `beta` the product.
    gemm::gemm(
        m,
        n,
        k,
        c,
        1,
        n as isize,
        beta != 0.0,
        a,
        csa as isize,
        rsa as isize,
        b,
        csb as isize,
        rsb as isize,
        beta,
        1.0,
        false,
        false,
        false,
        par,
    );
}

/// `f(first_row, block)` over blocks of whole rows of `data`, in parallel when it is large.
/// Each call covers many rows, so that the multiversioned loops inside pay their dispatch once
/// a block rather than once a row (per-row calls cost PPO's 64-wide tanh layers 20%).
fn par_row_blocks(data: &mut [f32], row: usize, f: impl Fn(usize, &mut [f32]) + Sync + Send) {
    if row == 0 {
        return;
    }
    if data.len() >= PAR_MIN {
        super::awake::keep_awake();
        let rows_per = (PAR_MIN / row).max(1);
        data.par_chunks_mut(rows_per * row)
            .enumerate()
            .for_each(|(ci, chunk)| f(ci * rows_per, chunk));
    } else {
        f(0, data);
    }
}

impl Backend for CpuBackend {
    type Buffer = CpuBuffer;

    fn kind(&self) -> BackendKind {
        BackendKind::Cpu
    }

    fn describe(&self) -> String {
        format!("cpu ({} threads, gemm sgemm on rayon)", self.threads)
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
            super::awake::join(|| rows(0, mid), || rows(mid, l.batch));
        } else {
            rows(0, l.batch);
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
        grads: Option<(View<CpuBuffer>, View<CpuBuffer>)>,
        accumulate: bool,
    ) -> Result<()> {
        const OP: &str = "linear_backward";
        let xr = Raw::of(OP, "input x", x, l.batch * l.inp)?;
        let wr = Raw::of(OP, "weight W", w, l.out * l.inp)?;
        let yr = Raw::of(OP, "output y", y, l.batch * l.out)?;
        let dyr = Raw::of(OP, "gradient dy", dy, l.batch * l.out)?;
        let g = match grads {
            Some((dw, db)) => Some((
                Raw::of(OP, "gradient dW", dw, l.out * l.inp)?,
                Raw::of(OP, "gradient db", db, l.out)?,
            )),
            None => None,
        };
        let dxr = match dx {
            Some(v) => Some(Raw::of(OP, "gradient dx", v, l.batch * l.inp)?),
            None => None,
        };
        let mut outs = vec![&dyr];
        if let Some((dwr, dbr)) = &g {
            outs.extend([dwr, dbr]);
        }
        if let Some(d) = &dxr {
            outs.push(d);
        }
        disjoint(OP, &outs, &[&xr, &wr, &yr])?;

        let (dz, ys) = unsafe { (dyr.slice_mut(), yr.slice()) };
        let act = l.act;
        if act != super::Activation::Identity {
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
            super::awake::join(weight_grads, input_grad);
        } else {
            weight_grads();
            input_grad();
        }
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
        column_sums_into(
            unsafe { xr.slice() },
            rows,
            cols,
            scale,
            unsafe { or.slice_mut() },
            false,
        );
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
        lr: Option<View<CpuBuffer>>,
    ) -> Result<()> {
        const OP: &str = "adam";
        let n = params.len;
        let mut s = s;
        if let Some(lr) = lr {
            let r = Raw::of(OP, "lr", lr, 1)?;
            s.lr = unsafe { r.slice() }[0];
        }
        let pr = Raw::of(OP, "params", params, n)?;
        let gr = Raw::of(OP, "grads", grads, n)?;
        let mr = Raw::of(OP, "first moment m", m, n)?;
        let vr = Raw::of(OP, "second moment v", v, n)?;
        let clip = adam_clip_scale(
            OP,
            s,
            grad_sumsq.map(|g| Raw::of(OP, "grad_sumsq", g, 1)).transpose()?,
        )?;
        disjoint(OP, &[&pr, &mr, &vr], &[&gr])?;
        let c = AdamConsts::new(s, clip);
        let (p, g, m, v) = unsafe { (pr.slice_mut(), gr.slice(), mr.slice_mut(), vr.slice_mut()) };
        // Elementwise, so any split gives the same bits. A 256-wide critic's 67k parameters
        // already take longer than a join costs.
        let chunk = if n >= 2 * PAR_MIN { PAR_MIN } else { n.div_ceil(32) * 16 };
        if n >= ADAM_SPLIT {
            super::awake::keep_awake();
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

    fn gather_rows(
        &self,
        key: RngKey,
        filled: usize,
        cols: usize,
        src: View<CpuBuffer>,
        rows: usize,
        dst: View<CpuBuffer>,
    ) -> Result<()> {
        const OP: &str = "gather_rows";
        check_gather(filled, cols, src.len)?;
        let sr = Raw::of(OP, "source", src, src.len)?;
        let dr = Raw::of(OP, "destination", dst, rows * cols)?;
        disjoint(OP, &[&dr], &[&sr])?;
        let (s, d) = unsafe { (sr.slice(), dr.slice_mut()) };
        for r in 0..rows {
            let row = replay_index(key, r, filled);
            d[r * cols..(r + 1) * cols].copy_from_slice(&s[row * cols..(row + 1) * cols]);
        }
        Ok(())
    }

    fn copy_cols(
        &self,
        rows: usize,
        width: usize,
        src: View<CpuBuffer>,
        src_cols: usize,
        src_col: usize,
        dst: View<CpuBuffer>,
        dst_cols: usize,
        dst_col: usize,
        accumulate: bool,
    ) -> Result<()> {
        const OP: &str = "copy_cols";
        check_columns(width, src_cols, src_col, dst_cols, dst_col)?;
        let sr = Raw::of(OP, "source", src, rows * src_cols)?;
        let dr = Raw::of(OP, "destination", dst, rows * dst_cols)?;
        disjoint(OP, &[&dr], &[&sr])?;
        let (s, d) = unsafe { (sr.slice(), dr.slice_mut()) };
        for r in 0..rows {
            let to = &mut d[r * dst_cols + dst_col..r * dst_cols + dst_col + width];
            let from = &s[r * src_cols + src_col..r * src_cols + src_col + width];
            if accumulate {
                to.iter_mut().zip(from).for_each(|(t, f)| *t += f);
            } else {
                to.copy_from_slice(from);
            }
        }
        Ok(())
    }

    fn bellman_target(
        &self,
        b: Bellman,
        reward: View<CpuBuffer>,
        terminated: View<CpuBuffer>,
        q1_next: View<CpuBuffer>,
        q2_next: Option<View<CpuBuffer>>,
        log_prob_next: Option<View<CpuBuffer>>,
        log_alpha: Option<View<CpuBuffer>>,
        target: View<CpuBuffer>,
    ) -> Result<()> {
        const OP: &str = "bellman_target";
        let n = reward.len;
        let rr = Raw::of(OP, "reward", reward, n)?;
        let dr = Raw::of(OP, "terminated", terminated, n)?;
        let q1 = Raw::of(OP, "Q1'", q1_next, n)?;
        let q2 = need(OP, "Q2'", b.twin, q2_next)?.map(|v| Raw::of(OP, "Q2'", v, n)).transpose()?;
        let lp = need(OP, "log π'", b.entropy, log_prob_next)?
            .map(|v| Raw::of(OP, "log π'", v, n))
            .transpose()?;
        let la = need(OP, "log α", b.entropy, log_alpha)?
            .map(|v| Raw::of(OP, "log α", v, 1))
            .transpose()?;
        let yr = Raw::of(OP, "target", target, n)?;
        let mut ins = vec![&rr, &dr, &q1];
        ins.extend(q2.iter().chain(lp.iter()).chain(la.iter()));
        disjoint(OP, &[&yr], &ins)?;
        let alpha = la.map(|r| unsafe { r.slice() }[0].exp());
        let y = unsafe { yr.slice_mut() };
        let (r, d, q1s) = unsafe { (rr.slice(), dr.slice(), q1.slice()) };
        let q2s = q2.as_ref().map(|r| unsafe { r.slice() });
        let lps = lp.as_ref().map(|r| unsafe { r.slice() });
        for i in 0..n {
            let mut next = q1s[i];
            if let Some(q2s) = q2s {
                next = next.min(q2s[i]);
            }
            if let (Some(lps), Some(alpha)) = (lps, alpha) {
                next -= alpha * lps[i];
            }
            y[i] = r[i] + b.gamma * (1.0 - d[i]) * next;
        }
        Ok(())
    }

    fn min_q_grad(
        &self,
        scale: f32,
        q1: View<CpuBuffer>,
        q2: Option<View<CpuBuffer>>,
        g1: View<CpuBuffer>,
        g2: Option<View<CpuBuffer>>,
    ) -> Result<()> {
        const OP: &str = "min_q_grad";
        let n = q1.len;
        let q1r = Raw::of(OP, "Q1", q1, n)?;
        let g1r = Raw::of(OP, "g1", g1, n)?;
        match (q2, g2) {
            (None, _) => {
                disjoint(OP, &[&g1r], &[&q1r])?;
                unsafe { g1r.slice_mut() }.fill(scale);
            }
            (Some(q2), Some(g2)) => {
                let q2r = Raw::of(OP, "Q2", q2, n)?;
                let g2r = Raw::of(OP, "g2", g2, n)?;
                disjoint(OP, &[&g1r, &g2r], &[&q1r, &q2r])?;
                let (a, b, ga, gb) =
                    unsafe { (q1r.slice(), q2r.slice(), g1r.slice_mut(), g2r.slice_mut()) };
                for i in 0..n {
                    let first = a[i] <= b[i];
                    ga[i] = if first { scale } else { 0.0 };
                    gb[i] = if first { 0.0 } else { scale };
                }
            }
            (Some(_), None) => return Err(Error::shape(OP, "Q2 given without g2")),
        }
        Ok(())
    }

    fn affine(&self, a: f32, b: f32, x: View<CpuBuffer>, y: View<CpuBuffer>) -> Result<()> {
        let xr = Raw::of("affine", "input", x, x.len)?;
        let yr = Raw::of("affine", "output", y, x.len)?;
        if xr.overlaps(&yr) && (xr.off != yr.off) {
            return Err(Error::shape(
                "affine",
                "input and output overlap without being the same view",
            ));
        }
        // SAFETY: either disjoint or the same range, read before written element by element.
        for i in 0..x.len {
            unsafe { *yr.ptr.add(yr.off + i) = a * *xr.ptr.add(xr.off + i) + b };
        }
        Ok(())
    }

    fn add_noise(
        &self,
        key: RngKey,
        sigma: f32,
        noise_clip: f32,
        lo: f32,
        hi: f32,
        x: View<CpuBuffer>,
    ) -> Result<()> {
        let xr = Raw::of("add_noise", "input", x, x.len)?;
        let xs = unsafe { xr.slice_mut() };
        for (i, v) in xs.iter_mut().enumerate() {
            let h = rng::hash(key.seed, key.stream, key.counter.wrapping_add(i as u32));
            let eps = (sigma * rng::box_muller(h[0], h[1])[0]).clamp(-noise_clip, noise_clip);
            *v = (*v + eps).clamp(lo, hi);
        }
        Ok(())
    }

    fn fill_exp(&self, scale: f32, x: View<CpuBuffer>, y: View<CpuBuffer>) -> Result<()> {
        let xr = Raw::of("fill_exp", "scalar", x, 1)?;
        let yr = Raw::of("fill_exp", "output", y, y.len)?;
        disjoint("fill_exp", &[&yr], &[&xr])?;
        let v = scale * unsafe { xr.slice() }[0].exp();
        unsafe { yr.slice_mut() }.fill(v);
        Ok(())
    }

    fn scalar_stats(&self, x: View<CpuBuffer>, acc: View<CpuBuffer>) -> Result<()> {
        let xr = Raw::of("scalar_stats", "scalar", x, 1)?;
        let ar = Raw::of("scalar_stats", "accumulator", acc, 3)?;
        disjoint("scalar_stats", &[&ar], &[&xr])?;
        let v = unsafe { xr.slice() }[0];
        let a = unsafe { ar.slice_mut() };
        a[0] += 1.0;
        a[1] += v.sqrt();
        a[2] += v;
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

    fn gather_index(
        &self,
        cols: usize,
        idx: View<CpuBuffer>,
        src: View<CpuBuffer>,
        dst: View<CpuBuffer>,
    ) -> Result<()> {
        const OP: &str = "gather_index";
        let rows = idx.len;
        let ir = Raw::of(OP, "idx", idx, rows)?;
        let sr = Raw::of(OP, "src", src, src.len)?;
        let dr = Raw::of(OP, "dst", dst, rows * cols)?;
        disjoint(OP, &[&dr], &[&ir, &sr])?;
        let (ids, srcs, out) = unsafe { (ir.slice(), sr.slice(), dr.slice_mut()) };
        for (r, &i) in ids.iter().enumerate() {
            let row = i.to_bits() as usize;
            if (row + 1) * cols > srcs.len() {
                return Err(Error::shape(
                    OP,
                    format!("row {row} is outside a source of {} rows", srcs.len() / cols.max(1)),
                ));
            }
            // Rows of PPO's minibatch are 1–6 floats: an element loop, where copy_from_slice
            // called memcpy per row and took 6% of a PPO run.
            for (o, &v) in out[r * cols..(r + 1) * cols].iter_mut().zip(&srcs[row * cols..]) {
                *o = v;
            }
        }
        Ok(())
    }

    fn standardize(&self, x: View<CpuBuffer>) -> Result<()> {
        let xr = Raw::of("standardize", "x", x, x.len)?;
        let xs = unsafe { xr.slice_mut() };
        let n = xs.len() as f32;
        let mean = xs.iter().sum::<f32>() / n;
        let var = xs.iter().map(|v| (v - mean) * (v - mean)).sum::<f32>() / n;
        let inv = 1.0 / (var.sqrt() + 1e-8);
        xs.iter_mut().for_each(|v| *v = (*v - mean) * inv);
        Ok(())
    }

    fn gae(
        &self,
        g: Gae,
        reward: View<CpuBuffer>,
        value: View<CpuBuffer>,
        done: View<CpuBuffer>,
        last_value: View<CpuBuffer>,
        adv: View<CpuBuffer>,
        ret: View<CpuBuffer>,
    ) -> Result<()> {
        const OP: &str = "gae";
        let (n, total) = (g.envs, reward.len);
        if n == 0 || !total.is_multiple_of(n) {
            return Err(Error::shape(OP, format!("{total} rewards are not [T, {n}]")));
        }
        let rr = Raw::of(OP, "reward", reward, total)?;
        let vr = Raw::of(OP, "value", value, total)?;
        let dr = Raw::of(OP, "done", done, total)?;
        let lr = Raw::of(OP, "last_value", last_value, n)?;
        let ar = Raw::of(OP, "adv", adv, total)?;
        let tr = Raw::of(OP, "ret", ret, total)?;
        disjoint(OP, &[&ar, &tr], &[&rr, &vr, &dr, &lr])?;
        let (r, v, d, last) = unsafe { (rr.slice(), vr.slice(), dr.slice(), lr.slice()) };
        let (a, rt) = unsafe { (ar.slice_mut(), tr.slice_mut()) };
        let t_max = total / n;
        for (e, &last_v) in last.iter().enumerate() {
            let mut next_adv = 0.0f32;
            for t in (0..t_max).rev() {
                let i = t * n + e;
                let next_v = if t + 1 == t_max { last_v } else { v[i + n] };
                let live = 1.0 - d[i];
                let delta = r[i] + g.gamma * live * next_v - v[i];
                next_adv = delta + g.gamma * g.lambda * live * next_adv;
                a[i] = next_adv;
                rt[i] = next_adv + v[i];
            }
        }
        Ok(())
    }

    fn ppo_policy_loss(
        &self,
        p: PpoPolicyLoss,
        heads: View<CpuBuffer>,
        old_heads: View<CpuBuffer>,
        noise: View<CpuBuffer>,
        adv: View<CpuBuffer>,
        grad: View<CpuBuffer>,
        stats: View<CpuBuffer>,
    ) -> Result<()> {
        const OP: &str = "ppo_policy_loss";
        let (rows, a) = (p.rows, p.dim);
        let hr = Raw::of(OP, "heads", heads, rows * 2 * a)?;
        let or = Raw::of(OP, "old_heads", old_heads, rows * 2 * a)?;
        let nr = Raw::of(OP, "noise", noise, rows * a)?;
        let ar = Raw::of(OP, "adv", adv, rows)?;
        let gr = Raw::of(OP, "grad", grad, rows * 2 * a)?;
        let sr = Raw::of(OP, "stats", stats, rows * 3)?;
        disjoint(OP, &[&gr, &sr], &[&hr, &or, &nr, &ar])?;
        let (h, o, xi, adv) = unsafe { (hr.slice(), or.slice(), nr.slice(), ar.slice()) };
        let (g, st) = unsafe { (gr.slice_mut(), sr.slice_mut()) };
        for j in 0..rows {
            let (loss, kl, clipped) = ppo_math::policy_row(
                &p,
                &h[j * 2 * a..(j + 1) * 2 * a],
                &o[j * 2 * a..(j + 1) * 2 * a],
                &xi[j * a..(j + 1) * a],
                adv[j],
                &mut g[j * 2 * a..(j + 1) * 2 * a],
            );
            st[3 * j..3 * j + 3].copy_from_slice(&[loss, kl, clipped]);
        }
        Ok(())
    }

    fn ppo_value_loss(
        &self,
        p: PpoValueLoss,
        value: View<CpuBuffer>,
        ret: View<CpuBuffer>,
        old_value: View<CpuBuffer>,
        grad: View<CpuBuffer>,
        loss: View<CpuBuffer>,
    ) -> Result<()> {
        const OP: &str = "ppo_value_loss";
        let n = p.rows;
        let vr = Raw::of(OP, "value", value, n)?;
        let rr = Raw::of(OP, "ret", ret, n)?;
        let or = Raw::of(OP, "old_value", old_value, n)?;
        let gr = Raw::of(OP, "grad", grad, n)?;
        let lr = Raw::of(OP, "loss", loss, n)?;
        disjoint(OP, &[&gr, &lr], &[&vr, &rr, &or])?;
        let (v, r, o) = unsafe { (vr.slice(), rr.slice(), or.slice()) };
        let (g, l) = unsafe { (gr.slice_mut(), lr.slice_mut()) };
        for i in 0..n {
            let (li, gi) = ppo_math::value_row(p.clip, v[i], r[i], o[i]);
            l[i] = li;
            g[i] = p.coef * gi / n as f32;
        }
        Ok(())
    }

    fn bootstrap_reward(
        &self,
        gamma: f32,
        reward: View<CpuBuffer>,
        terminated: View<CpuBuffer>,
        truncated: View<CpuBuffer>,
        final_value: View<CpuBuffer>,
        out_reward: View<CpuBuffer>,
        out_done: View<CpuBuffer>,
    ) -> Result<()> {
        const OP: &str = "bootstrap_reward";
        let n = reward.len;
        let rr = Raw::of(OP, "reward", reward, n)?;
        let mr = Raw::of(OP, "terminated", terminated, n)?;
        let tr = Raw::of(OP, "truncated", truncated, n)?;
        let vr = Raw::of(OP, "final_value", final_value, n)?;
        let orr = Raw::of(OP, "out_reward", out_reward, n)?;
        let odr = Raw::of(OP, "out_done", out_done, n)?;
        disjoint(OP, &[&orr, &odr], &[&rr, &mr, &tr, &vr])?;
        let (r, term, trunc, v) = unsafe { (rr.slice(), mr.slice(), tr.slice(), vr.slice()) };
        let (out_r, out_d) = unsafe { (orr.slice_mut(), odr.slice_mut()) };
        for i in 0..n {
            let (te, tu) = (term[i] != 0.0, trunc[i] != 0.0);
            out_r[i] = if tu && !te { r[i] + gamma * v[i] } else { r[i] };
            out_d[i] = (te || tu) as u32 as f32;
        }
        Ok(())
    }

    fn moments_update(
        &self,
        rows: usize,
        cols: usize,
        x: View<CpuBuffer>,
        state: View<CpuBuffer>,
    ) -> Result<()> {
        const OP: &str = "moments_update";
        let xr = Raw::of(OP, "x", x, rows * cols)?;
        let sr = Raw::of(OP, "state", state, 1 + 2 * cols)?;
        disjoint(OP, &[&sr], &[&xr])?;
        let (xs, st) = unsafe { (xr.slice(), sr.slice_mut()) };
        if rows == 0 {
            return Ok(());
        }
        let (count, nb) = (st[0], rows as f32);
        let total = count + nb;
        for j in 0..cols {
            let bmean = (0..rows).map(|r| xs[r * cols + j]).sum::<f32>() / nb;
            let bvar = (0..rows).map(|r| (xs[r * cols + j] - bmean).powi(2)).sum::<f32>() / nb;
            let delta = bmean - st[1 + j];
            let m2 = st[1 + cols + j] * count + bvar * nb + delta * delta * count * nb / total;
            st[1 + j] += delta * nb / total;
            st[1 + cols + j] = m2 / total;
        }
        st[0] = total;
        Ok(())
    }

    fn normalize_rows(
        &self,
        cols: usize,
        clip: f32,
        state: View<CpuBuffer>,
        x: View<CpuBuffer>,
        y: View<CpuBuffer>,
    ) -> Result<()> {
        const OP: &str = "normalize_rows";
        if cols == 0 || !x.len.is_multiple_of(cols) {
            return Err(Error::shape(OP, format!("{} values are not rows of {cols}", x.len)));
        }
        let sr = Raw::of(OP, "state", state, 1 + 2 * cols)?;
        let xr = Raw::of(OP, "x", x, x.len)?;
        let yr = Raw::of(OP, "y", y, x.len)?;
        disjoint(OP, &[&yr], &[&sr, &xr])?;
        let (st, xs, ys) = unsafe { (sr.slice(), xr.slice(), yr.slice_mut()) };
        for (i, (y, &v)) in ys.iter_mut().zip(xs).enumerate() {
            let j = i % cols;
            *y = ((v - st[1 + j]) / (st[1 + cols + j] + 1e-8).sqrt()).clamp(-clip, clip);
        }
        Ok(())
    }

    fn kl_adapt(&self, target: f32, kl: View<CpuBuffer>, lr: View<CpuBuffer>) -> Result<()> {
        const OP: &str = "kl_adapt";
        let kr = Raw::of(OP, "kl", kl, 1)?;
        let lrr = Raw::of(OP, "lr", lr, 1)?;
        disjoint(OP, &[&lrr], &[&kr])?;
        let (k, l) = unsafe { (kr.slice()[0], lrr.slice_mut()) };
        l[0] = ppo_math::kl_lr(target, k, l[0]);
        Ok(())
    }
}

/// `dz ← dz ⊙ act'(z)`, with act' written through the output y (see `Activation`).
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl+avx2+fma", "x86_64+avx2+fma"))]
fn act_grad(act: super::Activation, dz: &mut [f32], y: &[f32]) {
    use super::Activation::*;
    let it = dz.iter_mut().zip(y);
    match act {
        Identity => {}
        Relu => it.for_each(|(g, &y)| *g = if y > 0.0 { *g } else { 0.0 }),
        Tanh => it.for_each(|(g, &y)| *g *= 1.0 - y * y),
        Elu => it.for_each(|(g, &y)| *g *= if y > 0.0 { 1.0 } else { y + 1.0 }),
    }
}

/// `row ← act(row + bias)` for every row of `rows`. The match sits outside the loop and the
/// transcendental functions are the polynomial ones below, so each arm vectorises: libm's
/// `tanhf` took over 60% of a PPO update's time.
///
/// The elementwise loops (this one, [`act_grad`], [`adam_loop`]) are compiled three times, for
/// baseline x86-64, AVX2 + FMA and AVX-512, and the widest the CPU has is chosen at run time
/// (`multiversion`): built for baseline x86-64 alone they ran 4 floats wide, and the tanh layers
/// took 38% of a PPO run. Rust never fuses a multiply and an add by itself, and each IEEE
/// operation (the explicit `mul_add` included) rounds the same at every width, so every version
/// computes the same bits.
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl+avx2+fma", "x86_64+avx2+fma"))]
fn activate_bias(act: super::Activation, rows: &mut [f32], bias: &[f32]) {
    use super::Activation::*;
    for row in rows.chunks_exact_mut(bias.len()) {
        let it = row.iter_mut().zip(bias);
        match act {
            Identity => it.for_each(|(v, b)| *v += b),
            Relu => it.for_each(|(v, b)| *v = (*v + b).max(0.0)),
            Tanh => it.for_each(|(v, b)| *v = fast_tanh(*v + b)),
            Elu => it.for_each(|(v, b)| {
                let z = *v + b;
                *v = if z > 0.0 { z } else { fast_exp(z) - 1.0 }
            }),
        }
    }
}

/// e^y for f32 by range reduction y = k·ln 2 + r, |r| ≤ ln 2 / 2, and a degree-7 Taylor
/// polynomial for e^r (truncation error below 1e-8 relative), so the result is within a few
/// ulps of `f32::exp`. Written without calls so that it vectorises.
#[inline(always)]
pub(crate) fn fast_exp(y: f32) -> f32 {
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    // ln 2 split in two so that k·LN2_HI is exact for the k that occur.
    const LN2_HI: f32 = 0.693_145_75;
    const LN2_LO: f32 = 1.428_606_8e-6;
    // Adding and subtracting 1.5·2²³ rounds to the nearest integer without a libm call.
    const ROUND: f32 = 12_582_912.0;
    let y = y.clamp(-87.0, 88.0);
    let k = (y * LOG2E + ROUND) - ROUND;
    let r = (y - k * LN2_HI) - k * LN2_LO;
    let p = 1.0
        + r * (1.0
            + r * (0.5
                + r * (1.0 / 6.0
                    + r * (1.0 / 24.0
                        + r * (1.0 / 120.0 + r * (1.0 / 720.0 + r * (1.0 / 5040.0)))))));
    // SAFETY: the clamp bounds k to [−126, 127], so the unsaturated conversion is exact; the
    // saturating `as` cast would keep this loop from vectorising.
    let k = unsafe { k.to_int_unchecked::<i32>() };
    f32::from_bits(((k + 127) << 23) as u32) * p
}

/// tanh x as x·P(x²)/Q(x²), P of degree 6 and Q of degree 3 in x², for |x| < 9 (beyond, tanh
/// rounds to ±1 in f32). `scripts/fit_tanh.py` fitted the coefficients by iteratively
/// reweighted least squares on the relative error: 1.5e-7 in f64, 3.8e-7 (6 ulps) evaluated in
/// f32, tested below. It replaced sign(x)·(1 − e^(−2|x|))/(1 + e^(−2|x|)): one division and
/// about 25 operations instead of one division, an exponential and 45, which took PPO's tanh
/// layers from 22% to 12% of a run. The result is clamped to [−1, 1], so 1 − y² (the backward
/// pass) is never negative.
#[inline(always)]
pub(crate) fn fast_tanh(x: f32) -> f32 {
    const P: [f32; 7] = [
        1.0,
        0.131_090_46,
        0.003_131_984_7,
        1.144_985_3e-5,
        -2.144_314e-8,
        5.877_768_4e-11,
        -1.007_279_7e-13,
    ];
    const Q: [f32; 4] = [1.0, 0.464_423_78, 0.024_606_612, 2.587_089e-4];
    // Horner's rule in fused multiply-adds: half the operations of separate ones, and a third
    // less time for a tanh layer (measured over 4096 × 64). Outside the multiversioned loops
    // (the unit test) `mul_add` is libm's `fmaf`, slow but the same bits.
    let t = x * x;
    let p = P[6].mul_add(t, P[5]).mul_add(t, P[4]).mul_add(t, P[3]);
    let p = p.mul_add(t, P[2]).mul_add(t, P[1]).mul_add(t, P[0]);
    let q = Q[3].mul_add(t, Q[2]).mul_add(t, Q[1]).mul_add(t, Q[0]);
    // Past 9 the polynomials would overflow to inf/inf; the select keeps ±1 exact there.
    if x.abs() >= 9.0 {
        1.0f32.copysign(x)
    } else {
        (x * p / q).clamp(-1.0, 1.0)
    }
}

/// The replay row for sample r: multiply-shift of lane 0, as `shaders/rl.wgsl` computes it.
pub(crate) fn replay_index(key: RngKey, r: usize, filled: usize) -> usize {
    let h = rng::hash(key.seed, key.stream, key.counter.wrapping_add(r as u32));
    ((h[0] as u64 * filled as u64) >> 32) as usize
}

fn need<T>(op: &'static str, what: &str, wanted: bool, v: Option<T>) -> Result<Option<T>> {
    match (wanted, v) {
        (true, None) => Err(Error::shape(op, format!("{what} is required by this target"))),
        (true, v) => Ok(v),
        (false, _) => Ok(None),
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
/// Column sums of a row-major `[rows, cols]` matrix into `out` (scaled, or added to it).
/// Large matrices are summed in fixed blocks of rows, one block per task, and the block sums
/// added in block order, so the result does not depend on the number of threads.
fn column_sums_into(x: &[f32], rows: usize, cols: usize, scale: f32, out: &mut [f32], acc: bool) {
    let sums = if rows * cols >= PAR_MIN && cols > 0 {
        super::awake::keep_awake();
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
        super::awake::keep_awake();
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

/// The global-norm clip factor `min(1, max_norm / (‖g‖ + 1e-6))`, as in PyTorch.
fn adam_clip_scale(op: &'static str, s: AdamStep, sumsq: Option<Raw>) -> Result<f32> {
    match (s.max_grad_norm, sumsq) {
        (None, _) => Ok(1.0),
        (Some(max), Some(r)) => {
            let ss = unsafe { r.slice() }[0];
            Ok(clip_scale(max, ss))
        }
        (Some(_), None) => {
            Err(Error::shape(op, "max_grad_norm is set but no grad_sumsq view was given"))
        }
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
        AdamConsts { s, clip, bc1: 1.0 - s.beta1.powi(t), bc2_sqrt: (1.0 - s.beta2.powi(t)).sqrt() }
    }
    /// θ ← θ − lr · m̂ / (√v̂ + ε), written as PyTorch does:
    /// θ ← θ − (lr / bc1) · m / (√v / √bc2 + ε).
    fn apply(&self, p: &mut [f32], g: &[f32], m: &mut [f32], v: &mut [f32]) {
        // Constants hoisted and slices zipped, so the loop has no bounds checks and vectorises.
        let (b1, b2, wd, eps) = (self.s.beta1, self.s.beta2, self.s.weight_decay, self.s.eps);
        let (step, clip, inv_bc2) = (self.s.lr / self.bc1, self.clip, 1.0 / self.bc2_sqrt);
        adam_loop([b1, b2, wd, eps, step, clip, inv_bc2], p, g, m, v);
    }
}

/// Adam's elementwise loop, for [`AdamConsts::apply`], multiversioned like [`activate_bias`].
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl+avx2+fma", "x86_64+avx2+fma"))]
fn adam_loop(c: [f32; 7], p: &mut [f32], g: &[f32], m: &mut [f32], v: &mut [f32]) {
    let [b1, b2, wd, eps, step, clip, inv_bc2] = c;
    {
        for (((p, &g), m), v) in p.iter_mut().zip(g).zip(m.iter_mut()).zip(v.iter_mut()) {
            let gi = g * clip + wd * *p;
            // Moments of parameters whose gradient has gone to zero (dead ReLUs) decay into
            // subnormal floats within a few hundred steps, and x86 takes a microcode assist on
            // every subnormal operation: flush them to zero, as GPUs do for f32.
            let mf = b1 * *m + (1.0 - b1) * gi;
            let vf = b2 * *v + (1.0 - b2) * gi * gi;
            *m = if mf.abs() < f32::MIN_POSITIVE { 0.0 } else { mf };
            *v = if vf < f32::MIN_POSITIVE { 0.0 } else { vf };
            *p -= step * *m / (v.sqrt() * inv_bc2 + eps);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::{fast_exp, fast_tanh};

    #[test]
    fn fast_transcendentals_match_f64() {
        let mut worst = (0.0f64, 0.0f64);
        for i in -200_000..=200_000 {
            let x = i as f32 * 1e-4;
            let t = (x as f64).tanh();
            let e = ((x * 4.0) as f64).exp();
            worst.0 = worst.0.max((fast_tanh(x) as f64 - t).abs() / t.abs().max(1e-30));
            worst.1 = worst.1.max((fast_exp(x * 4.0) as f64 - e).abs() / e);
        }
        // Tiny arguments, where tanh x ≈ x must keep its relative accuracy.
        for i in 0..2000 {
            let x = 10f32.powf(-30.0 + i as f32 * 0.0145);
            let t = (x as f64).tanh();
            worst.0 = worst.0.max((fast_tanh(-x) as f64 + t).abs() / t);
        }
        assert!(worst.0 < 5e-7, "tanh relative error {}", worst.0);
        for x in [8.99f32, 9.0, 9.5, 1e3, 1e30, f32::INFINITY] {
            assert!(fast_tanh(x) <= 1.0 && fast_tanh(-x) >= -1.0, "|tanh {x}| > 1");
        }
        assert!(fast_tanh(f32::NAN).is_nan());
        assert!(worst.1 < 5e-7, "exp relative error {}", worst.1);
        assert_eq!(fast_tanh(0.0), 0.0);
        assert_eq!(fast_tanh(100.0), 1.0);
        assert_eq!(fast_tanh(-100.0), -1.0);
    }
}
