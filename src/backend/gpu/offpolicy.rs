//! The off-policy ops on the GPU (`shaders/rl.wgsl`; the clamp is in
//! `shaders/elementwise.wgsl`).

use super::kernels::{Kernel, MapParams, RlParams};
use super::{keyed, off, u32_of, GpuBackend, GpuBuffer};
use crate::backend::{check, Bellman, BellmanNext, ClippedNoise, Columns, ReplayDraw, View};
use crate::error::Result;

pub(super) fn gather_rows(
    gpu: &GpuBackend,
    d: ReplayDraw,
    cols: usize,
    src: View<GpuBuffer>,
    dst: View<GpuBuffer>,
) -> Result<()> {
    const OP: &str = "gather_rows";
    check::gather_rows(&d, cols, src, dst)?;
    let ReplayDraw { key, filled, rows } = d;
    let s_off = off(OP, src)?;
    let d_off = off(OP, dst)?;
    let mut p = keyed(key);
    p.n = u32_of(OP, rows * cols)?;
    p.cols = u32_of(OP, cols)?;
    p.filled = u32_of(OP, filled)?;
    p.o[0] = s_off;
    p.o[1] = d_off;
    gpu.linear1d(Kernel::GatherRows, rows * cols, &p, &[src.buf, dst.buf])
}

pub(super) fn copy_cols(
    gpu: &GpuBackend,
    c: Columns,
    src: View<GpuBuffer>,
    dst: View<GpuBuffer>,
) -> Result<()> {
    const OP: &str = "copy_cols";
    check::copy_cols(&c, src, dst)?;
    let Columns { rows, width, src_cols, src_col, dst_cols, dst_col, accumulate } = c;
    let s_off = off(OP, src)?;
    let d_off = off(OP, dst)?;
    let p = RlParams {
        n: u32_of(OP, rows * width)?,
        cols: u32_of(OP, src_cols)?,
        width: u32_of(OP, width)?,
        dst_cols: u32_of(OP, dst_cols)?,
        dst_col: u32_of(OP, dst_col)?,
        src_col: u32_of(OP, src_col)?,
        flags: accumulate as u32,
        o: [s_off, d_off, 0, 0, 0, 0, 0],
        ..Default::default()
    };
    gpu.linear1d(Kernel::CopyCols, rows * width, &p, &[src.buf, dst.buf])
}

pub(super) fn bellman_target(
    gpu: &GpuBackend,
    b: Bellman,
    reward: View<GpuBuffer>,
    terminated: View<GpuBuffer>,
    next: BellmanNext<GpuBuffer>,
    target: View<GpuBuffer>,
) -> Result<()> {
    const OP: &str = "bellman_target";
    // Views the target does not use are bound as Q1', which the kernel does not read for them.
    let (q2, lp, la) = check::bellman_target(&b, reward, terminated, &next, target)?;
    let q1_next = next.q1;
    let n = reward.len;
    let (q2, lp, la) = (q2.unwrap_or(q1_next), lp.unwrap_or(q1_next), la.unwrap_or(q1_next));
    let p = RlParams {
        n: u32_of(OP, n)?,
        flags: b.twin as u32 | (b.entropy as u32) << 1,
        o: [
            off(OP, reward)?,
            off(OP, terminated)?,
            off(OP, q1_next)?,
            off(OP, q2)?,
            off(OP, lp)?,
            off(OP, la)?,
            off(OP, target)?,
        ],
        f: [b.gamma, 0.0, 0.0, 0.0],
        ..Default::default()
    };
    let bufs = [reward.buf, terminated.buf, q1_next.buf, q2.buf, lp.buf, la.buf, target.buf];
    gpu.linear1d(Kernel::Bellman, n, &p, &bufs)
}

pub(super) fn min_q_grad(
    gpu: &GpuBackend,
    scale: f32,
    q1: View<GpuBuffer>,
    q2: Option<View<GpuBuffer>>,
    g1: View<GpuBuffer>,
    g2: Option<View<GpuBuffer>>,
) -> Result<()> {
    const OP: &str = "min_q_grad";
    let twin = check::min_q_grad(q1, q2, g1, g2)?;
    let n = q1.len;
    // The single-critic form writes only g1; Q1 and g1 stand in for the unused bindings.
    let (q2v, g2v) = twin.unwrap_or((q1, g1));
    let p = RlParams {
        n: u32_of(OP, n)?,
        flags: twin.is_some() as u32,
        o: [off(OP, q1)?, off(OP, q2v)?, off(OP, g1)?, off(OP, g2v)?, 0, 0, 0],
        f: [scale, 0.0, 0.0, 0.0],
        ..Default::default()
    };
    gpu.linear1d(Kernel::MinQGrad, n, &p, &[q1.buf, q2v.buf, g1.buf, g2v.buf])
}

pub(super) fn floor_grad(
    gpu: &GpuBackend,
    scale: f32,
    x: View<GpuBuffer>,
    floor: View<GpuBuffer>,
    g: View<GpuBuffer>,
) -> Result<()> {
    const OP: &str = "floor_grad";
    check::floor_grad(x, floor, g)?;
    let p = RlParams {
        n: u32_of(OP, x.len)?,
        o: [off(OP, x)?, off(OP, floor)?, off(OP, g)?, 0, 0, 0, 0],
        f: [scale, 0.0, 0.0, 0.0],
        ..Default::default()
    };
    gpu.linear1d(Kernel::FloorGrad, x.len, &p, &[x.buf, floor.buf, g.buf])
}

pub(super) fn affine(
    gpu: &GpuBackend,
    a: f32,
    b: f32,
    x: View<GpuBuffer>,
    y: View<GpuBuffer>,
) -> Result<()> {
    check::affine(x, y)?;
    let p = RlParams {
        n: u32_of("affine", x.len)?,
        o: [off("affine", x)?, off("affine", y)?, 0, 0, 0, 0, 0],
        f: [a, b, 0.0, 0.0],
        ..Default::default()
    };
    gpu.linear1d(Kernel::Affine, x.len, &p, &[x.buf, y.buf])
}

pub(super) fn add_noise(gpu: &GpuBackend, n: ClippedNoise, x: View<GpuBuffer>) -> Result<()> {
    check::add_noise(x)?;
    let ClippedNoise { key, sigma, clip: noise_clip, lo, hi } = n;
    let mut p = keyed(key);
    p.n = u32_of("add_noise", x.len)?;
    p.o[0] = off("add_noise", x)?;
    p.f = [sigma, noise_clip, lo, hi];
    gpu.linear1d(Kernel::AddNoise, x.len, &p, &[x.buf])
}

pub(super) fn fill_exp(
    gpu: &GpuBackend,
    scale: f32,
    x: View<GpuBuffer>,
    y: View<GpuBuffer>,
) -> Result<()> {
    check::fill_exp(x, y)?;
    let p = RlParams {
        n: u32_of("fill_exp", y.len)?,
        o: [off("fill_exp", x)?, off("fill_exp", y)?, 0, 0, 0, 0, 0],
        f: [scale, 0.0, 0.0, 0.0],
        ..Default::default()
    };
    gpu.linear1d(Kernel::FillExp, y.len, &p, &[x.buf, y.buf])
}

pub(super) fn scalar_stats(
    gpu: &GpuBackend,
    x: View<GpuBuffer>,
    acc: View<GpuBuffer>,
) -> Result<()> {
    check::scalar_stats(x, acc)?;
    let p = RlParams {
        n: 1,
        o: [off("scalar_stats", x)?, off("scalar_stats", acc)?, 0, 0, 0, 0, 0],
        ..Default::default()
    };
    gpu.record(Kernel::ScalarStats, &p, &[x.buf, acc.buf], (1, 1))
}

pub(super) fn clamp(gpu: &GpuBackend, x: View<GpuBuffer>, lo: f32, hi: f32) -> Result<()> {
    check::clamp(x)?;
    let off = off("clamp", x)?;
    let p = MapParams {
        n: u32_of("clamp", x.len)?,
        off,
        a: lo,
        b: hi,
        seed_lo: 0,
        seed_hi: 0,
        stream: 0,
        counter: 0,
    };
    gpu.linear1d(Kernel::Clamp, x.len, &p, &[x.buf])
}
