//! The off-policy ops on the CPU: replay sampling, column copies, Bellman targets, the min-Q
//! gradient and the small elementwise ops.

use super::{CpuBuffer, Raw};
use crate::backend::offpolicy::replay_index;
use crate::backend::{check, Bellman, BellmanNext, ClippedNoise, Columns, ReplayDraw, View};
use crate::error::Result;
use crate::rng;

pub(super) fn gather_rows(
    d: ReplayDraw,
    cols: usize,
    src: View<CpuBuffer>,
    dst: View<CpuBuffer>,
) -> Result<()> {
    check::gather_rows(&d, cols, src, dst)?;
    let ReplayDraw { key, filled, rows } = d;
    let sr = Raw::new(src);
    let dr = Raw::new(dst);
    let (s, d) = unsafe { (sr.slice(), dr.slice_mut()) };
    for r in 0..rows {
        let row = replay_index(key, r, filled);
        d[r * cols..(r + 1) * cols].copy_from_slice(&s[row * cols..(row + 1) * cols]);
    }
    Ok(())
}

pub(super) fn copy_cols(c: Columns, src: View<CpuBuffer>, dst: View<CpuBuffer>) -> Result<()> {
    check::copy_cols(&c, src, dst)?;
    let Columns { rows, width, src_cols, src_col, dst_cols, dst_col, accumulate } = c;
    let sr = Raw::new(src);
    let dr = Raw::new(dst);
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

pub(super) fn bellman_target(
    b: Bellman,
    reward: View<CpuBuffer>,
    terminated: View<CpuBuffer>,
    next: BellmanNext<CpuBuffer>,
    target: View<CpuBuffer>,
) -> Result<()> {
    let (q2, lp, la) = check::bellman_target(&b, reward, terminated, &next, target)?;
    let q1_next = next.q1;
    let n = reward.len;
    let rr = Raw::new(reward);
    let dr = Raw::new(terminated);
    let q1 = Raw::new(q1_next);
    let (q2, lp, la) = (q2.map(Raw::new), lp.map(Raw::new), la.map(Raw::new));
    let yr = Raw::new(target);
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

pub(super) fn min_q_grad(
    scale: f32,
    q1: View<CpuBuffer>,
    q2: Option<View<CpuBuffer>>,
    g1: View<CpuBuffer>,
    g2: Option<View<CpuBuffer>>,
) -> Result<()> {
    let twin = check::min_q_grad(q1, q2, g1, g2)?;
    let n = q1.len;
    let q1r = Raw::new(q1);
    let g1r = Raw::new(g1);
    match twin {
        None => {
            unsafe { g1r.slice_mut() }.fill(scale);
        }
        Some((q2, g2)) => {
            let q2r = Raw::new(q2);
            let g2r = Raw::new(g2);
            let (a, b, ga, gb) =
                unsafe { (q1r.slice(), q2r.slice(), g1r.slice_mut(), g2r.slice_mut()) };
            for i in 0..n {
                let first = a[i] <= b[i];
                ga[i] = if first { scale } else { 0.0 };
                gb[i] = if first { 0.0 } else { scale };
            }
        }
    }
    Ok(())
}

pub(super) fn floor_grad(
    scale: f32,
    x: View<CpuBuffer>,
    floor: View<CpuBuffer>,
    g: View<CpuBuffer>,
) -> Result<()> {
    check::floor_grad(x, floor, g)?;
    let (xr, fr, gr) = (Raw::new(x), Raw::new(floor), Raw::new(g));
    // SAFETY: checked disjoint and of one length.
    let (xs, fs, gs) = unsafe { (xr.slice(), fr.slice(), gr.slice_mut()) };
    for i in 0..xs.len() {
        gs[i] = if xs[i] > fs[i] { scale } else { 0.0 };
    }
    Ok(())
}

pub(super) fn affine(a: f32, b: f32, x: View<CpuBuffer>, y: View<CpuBuffer>) -> Result<()> {
    check::affine(x, y)?;
    let xr = Raw::new(x);
    let yr = Raw::new(y);
    // SAFETY: either disjoint or the same range, read before written element by element.
    for i in 0..x.len {
        unsafe { *yr.ptr.add(yr.off + i) = a * *xr.ptr.add(xr.off + i) + b };
    }
    Ok(())
}

pub(super) fn add_noise(n: ClippedNoise, x: View<CpuBuffer>) -> Result<()> {
    check::add_noise(x)?;
    let ClippedNoise { key, sigma, clip: noise_clip, lo, hi } = n;
    let xr = Raw::new(x);
    let xs = unsafe { xr.slice_mut() };
    for (i, v) in xs.iter_mut().enumerate() {
        let h = rng::hash(key.seed, key.stream, key.counter.wrapping_add(i as u32));
        let eps = (sigma * rng::box_muller(h[0], h[1])[0]).clamp(-noise_clip, noise_clip);
        *v = (*v + eps).clamp(lo, hi);
    }
    Ok(())
}

pub(super) fn fill_exp(scale: f32, x: View<CpuBuffer>, y: View<CpuBuffer>) -> Result<()> {
    check::fill_exp(x, y)?;
    let xr = Raw::new(x);
    let yr = Raw::new(y);
    let v = scale * unsafe { xr.slice() }[0].exp();
    unsafe { yr.slice_mut() }.fill(v);
    Ok(())
}

pub(super) fn scalar_stats(x: View<CpuBuffer>, acc: View<CpuBuffer>) -> Result<()> {
    check::scalar_stats(x, acc)?;
    let xr = Raw::new(x);
    let ar = Raw::new(acc);
    let v = unsafe { xr.slice() }[0];
    let a = unsafe { ar.slice_mut() };
    a[0] += 1.0;
    a[1] += v.sqrt();
    a[2] += v;
    Ok(())
}

pub(super) fn clamp(x: View<CpuBuffer>, lo: f32, hi: f32) -> Result<()> {
    check::clamp(x)?;
    let xr = Raw::new(x);
    unsafe { xr.slice_mut() }.iter_mut().for_each(|v| *v = v.clamp(lo, hi));
    Ok(())
}
