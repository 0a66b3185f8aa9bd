//! The PPO ops on the CPU.

use super::{CpuBuffer, Raw};
use crate::backend::{
    check, ppo_math, Gae, KlRule, PpoPolicyLoss, PpoValueLoss, Sde, Squash, View,
};
use crate::error::{Error, Result};

pub(super) fn gather_index(
    cols: usize,
    idx: View<CpuBuffer>,
    src: View<CpuBuffer>,
    dst: View<CpuBuffer>,
) -> Result<()> {
    check::gather_index(cols, idx, src, dst)?;
    const OP: &str = "gather_index";
    let ir = Raw::new(idx);
    let sr = Raw::new(src);
    let dr = Raw::new(dst);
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

pub(super) fn standardize(x: View<CpuBuffer>) -> Result<()> {
    check::standardize(x)?;
    let xr = Raw::new(x);
    let xs = unsafe { xr.slice_mut() };
    let n = xs.len() as f32;
    let mean = xs.iter().sum::<f32>() / n;
    let var = xs.iter().map(|v| (v - mean) * (v - mean)).sum::<f32>() / n;
    let inv = 1.0 / (var.sqrt() + 1e-8);
    xs.iter_mut().for_each(|v| *v = (*v - mean) * inv);
    Ok(())
}

pub(super) fn gae(
    g: Gae,
    reward: View<CpuBuffer>,
    value: View<CpuBuffer>,
    done: View<CpuBuffer>,
    last_value: View<CpuBuffer>,
    adv: View<CpuBuffer>,
    ret: View<CpuBuffer>,
) -> Result<()> {
    check::gae(&g, reward, value, done, last_value, adv, ret)?;
    let (n, total) = (g.envs, reward.len);
    let rr = Raw::new(reward);
    let vr = Raw::new(value);
    let dr = Raw::new(done);
    let lr = Raw::new(last_value);
    let ar = Raw::new(adv);
    let tr = Raw::new(ret);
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

pub(super) fn ppo_policy_loss(
    p: PpoPolicyLoss,
    heads: View<CpuBuffer>,
    old_heads: View<CpuBuffer>,
    noise: View<CpuBuffer>,
    adv: View<CpuBuffer>,
    grad: View<CpuBuffer>,
    stats: View<CpuBuffer>,
) -> Result<()> {
    check::ppo_policy_loss(&p, heads, old_heads, noise, adv, grad, stats)?;
    let (rows, a) = (p.rows, p.dim);
    let hr = Raw::new(heads);
    let or = Raw::new(old_heads);
    let nr = Raw::new(noise);
    let ar = Raw::new(adv);
    let gr = Raw::new(grad);
    let sr = Raw::new(stats);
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

pub(super) fn ppo_value_loss(
    p: PpoValueLoss,
    value: View<CpuBuffer>,
    ret: View<CpuBuffer>,
    old_value: View<CpuBuffer>,
    grad: View<CpuBuffer>,
    loss: View<CpuBuffer>,
) -> Result<()> {
    check::ppo_value_loss(&p, value, ret, old_value, grad, loss)?;
    let n = p.rows;
    let vr = Raw::new(value);
    let rr = Raw::new(ret);
    let or = Raw::new(old_value);
    let gr = Raw::new(grad);
    let lr = Raw::new(loss);
    let (v, r, o) = unsafe { (vr.slice(), rr.slice(), or.slice()) };
    let (g, l) = unsafe { (gr.slice_mut(), lr.slice_mut()) };
    for i in 0..n {
        let (li, gi) = ppo_math::value_row(p.clip, v[i], r[i], o[i]);
        l[i] = li;
        g[i] = p.coef * gi / n as f32;
    }
    Ok(())
}

pub(super) fn bootstrap_reward(
    gamma: f32,
    reward: View<CpuBuffer>,
    terminated: View<CpuBuffer>,
    truncated: View<CpuBuffer>,
    final_value: View<CpuBuffer>,
    out_reward: View<CpuBuffer>,
    out_done: View<CpuBuffer>,
) -> Result<()> {
    check::bootstrap_reward(reward, terminated, truncated, final_value, out_reward, out_done)?;
    let n = reward.len;
    let rr = Raw::new(reward);
    let mr = Raw::new(terminated);
    let tr = Raw::new(truncated);
    let vr = Raw::new(final_value);
    let orr = Raw::new(out_reward);
    let odr = Raw::new(out_done);
    let (r, term, trunc, v) = unsafe { (rr.slice(), mr.slice(), tr.slice(), vr.slice()) };
    let (out_r, out_d) = unsafe { (orr.slice_mut(), odr.slice_mut()) };
    for i in 0..n {
        let (te, tu) = (term[i] != 0.0, trunc[i] != 0.0);
        out_r[i] = if tu && !te { r[i] + gamma * v[i] } else { r[i] };
        out_d[i] = (te || tu) as u32 as f32;
    }
    Ok(())
}

pub(super) fn moments_update(
    rows: usize,
    cols: usize,
    x: View<CpuBuffer>,
    state: View<CpuBuffer>,
) -> Result<()> {
    check::moments_update(rows, cols, x, state)?;
    let xr = Raw::new(x);
    let sr = Raw::new(state);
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

pub(super) fn normalize_rows(
    cols: usize,
    clip: f32,
    state: View<CpuBuffer>,
    x: View<CpuBuffer>,
    y: View<CpuBuffer>,
) -> Result<()> {
    check::normalize_rows(cols, state, x, y)?;
    let sr = Raw::new(state);
    let xr = Raw::new(x);
    let yr = Raw::new(y);
    let (st, xs, ys) = unsafe { (sr.slice(), xr.slice(), yr.slice_mut()) };
    for (i, (y, &v)) in ys.iter_mut().zip(xs).enumerate() {
        let j = i % cols;
        *y = ((v - st[1 + j]) / (st[1 + cols + j] + 1e-8).sqrt()).clamp(-clip, clip);
    }
    Ok(())
}

pub(super) fn kl_adapt(rule: KlRule, kl: View<CpuBuffer>, lr: View<CpuBuffer>) -> Result<()> {
    check::kl_adapt(kl, lr)?;
    let kr = Raw::new(kl);
    let lrr = Raw::new(lr);
    let (k, l) = unsafe { (kr.slice()[0], lrr.slice_mut()) };
    l[0] = ppo_math::kl_lr(rule, k, l[0]);
    Ok(())
}

pub(super) fn sde_log_std(
    p: Sde,
    features: View<CpuBuffer>,
    log_std: View<CpuBuffer>,
    heads: View<CpuBuffer>,
) -> Result<()> {
    check::sde_log_std(&p, features, log_std, heads)?;
    let (h, a) = (p.latent, p.dim);
    let fr = Raw::new(features);
    let lr = Raw::new(log_std);
    let hr = Raw::new(heads);
    let (f, l, out) = unsafe { (fr.slice(), lr.slice(), hr.slice_mut()) };
    let e2l = ppo_math::sde_exp(l, 2.0);
    // Eight rows at a time, each summed over i in ppo_math::sde_log_std's order, so that the
    // eight sums run in one vector: the block's features are transposed to [latent][8] first.
    // The same operations in the same order per row, so the same bits.
    const R: usize = 8;
    let mut ft = vec![[0.0f32; R]; h];
    let mut r0 = 0;
    while r0 + R <= p.rows {
        for (k, row) in f[r0 * h..(r0 + R) * h].chunks_exact(h).enumerate() {
            for (t, &v) in ft.iter_mut().zip(row) {
                t[k] = v;
            }
        }
        for d in 0..a {
            let mut var = [0.0f32; R];
            for (t, i) in ft.iter().zip(0..h) {
                let s = e2l[i * a + d];
                for k in 0..R {
                    var[k] += t[k] * t[k] * s;
                }
            }
            for (k, v) in var.iter().enumerate() {
                out[(r0 + k) * 2 * a + a + d] = ppo_math::sde_log_sigma(*v);
            }
        }
        r0 += R;
    }
    for r in r0..p.rows {
        for d in 0..a {
            out[r * 2 * a + a + d] = ppo_math::sde_log_std(&f[r * h..(r + 1) * h], &e2l, a, d);
        }
    }
    Ok(())
}

#[allow(clippy::too_many_arguments)]
pub(super) fn sde_sample(
    p: Sde,
    squash: Squash,
    features: View<CpuBuffer>,
    log_std: View<CpuBuffer>,
    z: View<CpuBuffer>,
    heads: View<CpuBuffer>,
    action: View<CpuBuffer>,
    noise: View<CpuBuffer>,
) -> Result<()> {
    check::sde_sample(&p, features, log_std, z, heads, action, noise)?;
    let (h, a) = (p.latent, p.dim);
    let fr = Raw::new(features);
    let lr = Raw::new(log_std);
    let zr = Raw::new(z);
    let hr = Raw::new(heads);
    let ar = Raw::new(action);
    let nr = Raw::new(noise);
    let (f, l, zs, hs) = unsafe { (fr.slice(), lr.slice(), zr.slice(), hr.slice()) };
    let (act, xi) = unsafe { (ar.slice_mut(), nr.slice_mut()) };
    let el = ppo_math::sde_exp(l, 1.0);
    for r in 0..p.rows {
        let fr = &f[r * h..(r + 1) * h];
        let zr = &zs[r * h * a..(r + 1) * h * a];
        for d in 0..a {
            let eps = ppo_math::sde_noise(fr, &el, zr, a, d);
            let mu = hs[r * 2 * a + d];
            let sigma = hs[r * 2 * a + a + d].clamp(-20.0, 2.0).exp();
            act[r * a + d] = squash.apply(mu + eps);
            xi[r * a + d] = eps / sigma;
        }
    }
    Ok(())
}

pub(super) fn sde_log_std_backward(
    p: Sde,
    features: View<CpuBuffer>,
    log_std: View<CpuBuffer>,
    heads: View<CpuBuffer>,
    grad_heads: View<CpuBuffer>,
    grad_log_std: View<CpuBuffer>,
) -> Result<()> {
    check::sde_log_std_backward(&p, features, log_std, heads, grad_heads, grad_log_std)?;
    let (h, a) = (p.latent, p.dim);
    let fr = Raw::new(features);
    let lr = Raw::new(log_std);
    let hr = Raw::new(heads);
    let gr = Raw::new(grad_heads);
    let glr = Raw::new(grad_log_std);
    let (f, l, hs) = unsafe { (fr.slice(), lr.slice(), hr.slice()) };
    let (g, gl) = unsafe { (gr.slice_mut(), glr.slice_mut()) };
    let e2l = ppo_math::sde_exp(l, 2.0);
    // One action dimension at a time, into a contiguous [latent] sum that runs in vectors over
    // i; each element still adds the rows in order, so the bits are those of a row loop.
    let mut col = vec![0.0f32; h];
    let mut acc = vec![0.0f32; h];
    for d in 0..a {
        for (c, i) in col.iter_mut().zip(0..h) {
            *c = e2l[i * a + d];
        }
        acc.fill(0.0);
        for r in 0..p.rows {
            // ∂log σ_d/∂L_id = f_i² e^{2L_id} / σ_d², σ_d² = e^{2 log σ_d}.
            let g_ls = g[r * 2 * a + a + d] / (2.0 * hs[r * 2 * a + a + d]).exp();
            for ((s, &fi), &c) in acc.iter_mut().zip(&f[r * h..(r + 1) * h]).zip(&col) {
                *s += g_ls * fi * fi * c;
            }
            g[r * 2 * a + a + d] = 0.0;
        }
        for (i, &s) in acc.iter().enumerate() {
            gl[i * a + d] = s;
        }
    }
    Ok(())
}

pub(super) fn sde_tanh_log_prob(
    p: Sde,
    heads: View<CpuBuffer>,
    noise: View<CpuBuffer>,
    log_prob: View<CpuBuffer>,
) -> Result<()> {
    check::sde_tanh_log_prob(&p, heads, noise, log_prob)?;
    let a = p.dim;
    let hr = Raw::new(heads);
    let nr = Raw::new(noise);
    let lr = Raw::new(log_prob);
    let (hs, xi, out) = unsafe { (hr.slice(), nr.slice(), lr.slice_mut()) };
    for r in 0..p.rows {
        out[r] =
            ppo_math::sde_tanh_log_prob(&hs[r * 2 * a..(r + 1) * 2 * a], &xi[r * a..(r + 1) * a]);
    }
    Ok(())
}

#[allow(clippy::too_many_arguments)]
pub(super) fn sde_tanh_backward(
    p: Sde,
    heads: View<CpuBuffer>,
    noise: View<CpuBuffer>,
    d_action: View<CpuBuffer>,
    d_log_prob: View<CpuBuffer>,
    d_heads: View<CpuBuffer>,
    d_noise: View<CpuBuffer>,
) -> Result<()> {
    check::sde_tanh_backward(&p, heads, noise, d_action, d_log_prob, d_heads, d_noise)?;
    let a = p.dim;
    let hr = Raw::new(heads);
    let nr = Raw::new(noise);
    let gar = Raw::new(d_action);
    let glr = Raw::new(d_log_prob);
    let dhr = Raw::new(d_heads);
    let dnr = Raw::new(d_noise);
    let (hs, xi, ga, gl) = unsafe { (hr.slice(), nr.slice(), gar.slice(), glr.slice()) };
    let (dh, dn) = unsafe { (dhr.slice_mut(), dnr.slice_mut()) };
    for r in 0..p.rows {
        for d in 0..a {
            let (mu, ls) = (hs[r * 2 * a + d], hs[r * 2 * a + a + d]);
            let k = r * a + d;
            let (g_mu, g_ls, g_eps) = ppo_math::sde_tanh_grad(mu, ls, xi[k], ga[k], gl[r]);
            dh[r * 2 * a + d] = g_mu;
            dh[r * 2 * a + a + d] = g_ls;
            dn[k] = g_eps;
        }
    }
    Ok(())
}

pub(super) fn sde_noise_backward(
    p: Sde,
    features: View<CpuBuffer>,
    log_std: View<CpuBuffer>,
    z: View<CpuBuffer>,
    d_noise: View<CpuBuffer>,
    grad_log_std: View<CpuBuffer>,
) -> Result<()> {
    check::sde_noise_backward(&p, features, log_std, z, d_noise, grad_log_std)?;
    let (h, a) = (p.latent, p.dim);
    let fr = Raw::new(features);
    let lr = Raw::new(log_std);
    let zr = Raw::new(z);
    let dr = Raw::new(d_noise);
    let glr = Raw::new(grad_log_std);
    let (f, l, zs, dn) = unsafe { (fr.slice(), lr.slice(), zr.slice(), dr.slice()) };
    let gl = unsafe { glr.slice_mut() };
    for i in 0..h {
        for d in 0..a {
            // ∂ε_rd/∂L_id = f_ri e^{L_id} Z_rid.
            let mut g = 0.0f32;
            for r in 0..p.rows {
                g += dn[r * a + d] * f[r * h + i] * zs[(r * h + i) * a + d];
            }
            gl[i * a + d] += l[i * a + d].exp() * g;
        }
    }
    Ok(())
}
