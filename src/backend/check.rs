//! The shape and overlap checks of every op, written once for both backends: each op's first
//! line is its check here, and only then does it touch memory or record a dispatch. A check
//! returns `Error::Shape` naming the op and the view, for a view whose length is not the one the
//! op expects, that runs past its buffer, or that is an output overlapping another view of the
//! same call (the CPU would alias its slices; the GPU would race).

use super::{
    AdamBuffers, AdamStep, Bellman, BellmanNext, Columns, Gae, LayerNorm, LayerNormBackward,
    Linear, LinearBackward, PpoPolicyLoss, PpoValueLoss, ReplayDraw, Sde, Squash, TanhGaussian,
    View,
};
use crate::error::{Error, Result};

/// What the checks need of a backend buffer: its length and an identity for overlap tests.
pub(crate) trait Region {
    /// Equal for two handles to the same storage, different otherwise.
    fn buffer_id(&self) -> u64;
    /// The buffer's length in elements.
    fn elements(&self) -> usize;
}

/// Checks that a view lies inside its buffer and has the length an op expects.
pub(crate) fn check_view(
    op: &'static str,
    what: &str,
    off: usize,
    len: usize,
    buf_len: usize,
    want: usize,
) -> Result<()> {
    if len != want {
        return Err(Error::shape(op, format!("{what} has {len} elements, expected {want}")));
    }
    if off.checked_add(len).is_none_or(|end| end > buf_len) {
        return Err(Error::shape(
            op,
            format!("{what} view [{off}, {off}+{len}) exceeds its buffer of {buf_len}"),
        ));
    }
    Ok(())
}

/// [`check_view`] on a view.
pub(crate) fn sized<B: Region>(
    op: &'static str,
    what: &str,
    v: View<B>,
    want: usize,
) -> Result<()> {
    check_view(op, what, v.off, v.len, v.buf.elements(), want)
}

/// Whether two views share an element.
pub(crate) fn overlaps<B: Region>(a: View<B>, b: View<B>) -> bool {
    a.buf.buffer_id() == b.buf.buffer_id() && a.off < b.off + b.len && b.off < a.off + a.len
}

/// Every output must be disjoint from every other view of the op.
pub(crate) fn disjoint<B: Region>(
    op: &'static str,
    outputs: &[View<B>],
    inputs: &[View<B>],
) -> Result<()> {
    for (i, &o) in outputs.iter().enumerate() {
        for &other in inputs.iter().chain(outputs[i + 1..].iter()) {
            if overlaps(o, other) {
                return Err(Error::shape(
                    op,
                    "an output view overlaps another view of the same call",
                ));
            }
        }
    }
    Ok(())
}

/// An optional view that the op's configuration requires: `None` where it is not wanted.
fn need<T>(op: &'static str, what: &str, wanted: bool, v: Option<T>) -> Result<Option<T>> {
    match (wanted, v) {
        (true, None) => Err(Error::shape(op, format!("{what} is required by this target"))),
        (true, v) => Ok(v),
        (false, _) => Ok(None),
    }
}

// Buffers.

pub(crate) fn write<B: Region>(dst: View<B>, len: usize) -> Result<()> {
    sized("write", "destination", dst, len)
}

pub(crate) fn read<B: Region>(src: View<B>) -> Result<()> {
    sized("read", "source", src, src.len)
}

pub(crate) fn copy<B: Region>(src: View<B>, dst: View<B>) -> Result<()> {
    sized("copy", "source", src, src.len)?;
    sized("copy", "destination", dst, src.len)?;
    disjoint("copy", &[dst], &[src])
}

pub(crate) fn fill<B: Region>(dst: View<B>) -> Result<()> {
    sized("fill", "destination", dst, dst.len)
}

// Dense.

pub(crate) fn linear_forward<B: Region>(
    l: Linear,
    x: View<B>,
    w: View<B>,
    b: View<B>,
    y: View<B>,
) -> Result<()> {
    const OP: &str = "linear_forward";
    sized(OP, "input x", x, l.batch * l.inp)?;
    sized(OP, "weight W", w, l.out * l.inp)?;
    sized(OP, "bias b", b, l.out)?;
    sized(OP, "output y", y, l.batch * l.out)?;
    disjoint(OP, &[y], &[x, w, b])
}

pub(crate) fn linear_backward<B: Region>(l: Linear, io: &LinearBackward<B>) -> Result<()> {
    const OP: &str = "linear_backward";
    let &LinearBackward { x, w, y, dy, dx, grads, .. } = io;
    sized(OP, "input x", x, l.batch * l.inp)?;
    sized(OP, "weight W", w, l.out * l.inp)?;
    sized(OP, "output y", y, l.batch * l.out)?;
    sized(OP, "gradient dy", dy, l.batch * l.out)?;
    let mut outs = vec![dy];
    if let Some((dw, db)) = grads {
        sized(OP, "gradient dW", dw, l.out * l.inp)?;
        sized(OP, "gradient db", db, l.out)?;
        outs.extend([dw, db]);
    }
    if let Some(dx) = dx {
        sized(OP, "gradient dx", dx, l.batch * l.inp)?;
        outs.push(dx);
    }
    disjoint(OP, &outs, &[x, w, y])
}

/// A layer norm needs a positive width (a row's mean over no columns is undefined) and a
/// positive, finite `eps`.
fn layer_norm_shape(op: &'static str, ln: &LayerNorm) -> Result<()> {
    if ln.width == 0 {
        return Err(Error::shape(op, format!("{} rows of width 0", ln.rows)));
    }
    if !(ln.eps > 0.0 && ln.eps.is_finite()) {
        return Err(Error::shape(op, format!("eps {} is not positive and finite", ln.eps)));
    }
    Ok(())
}

pub(crate) fn layer_norm<B: Region>(
    ln: &LayerNorm,
    z: View<B>,
    gamma_beta: View<B>,
    y: View<B>,
    stats: View<B>,
) -> Result<()> {
    const OP: &str = "layer_norm";
    layer_norm_shape(OP, ln)?;
    let (rows, width) = (ln.rows, ln.width);
    sized(OP, &format!("input z [{rows}, {width}]"), z, rows * width)?;
    sized(OP, &format!("gamma_beta [2·{width}]"), gamma_beta, 2 * width)?;
    sized(OP, &format!("output y [{rows}, {width}]"), y, rows * width)?;
    sized(OP, &format!("stats [{rows}, 2]"), stats, rows * 2)?;
    disjoint(OP, &[y, stats], &[z, gamma_beta])
}

pub(crate) fn layer_norm_backward<B: Region>(
    ln: &LayerNorm,
    io: &LayerNormBackward<B>,
) -> Result<()> {
    const OP: &str = "layer_norm_backward";
    layer_norm_shape(OP, ln)?;
    let &LayerNormBackward { z, gamma_beta, y, stats, dy, dz, grads, .. } = io;
    let (rows, width) = (ln.rows, ln.width);
    sized(OP, &format!("input z [{rows}, {width}]"), z, rows * width)?;
    sized(OP, &format!("gamma_beta [2·{width}]"), gamma_beta, 2 * width)?;
    sized(OP, &format!("output y [{rows}, {width}]"), y, rows * width)?;
    sized(OP, &format!("stats [{rows}, 2]"), stats, rows * 2)?;
    sized(OP, &format!("gradient dy [{rows}, {width}]"), dy, rows * width)?;
    sized(OP, &format!("gradient dz [{rows}, {width}]"), dz, rows * width)?;
    let mut outs = vec![dz];
    if let Some(g) = grads {
        sized(OP, &format!("gradients dγ, dβ [2·{width}]"), g, 2 * width)?;
        outs.push(g);
    }
    disjoint(OP, &outs, &[z, gamma_beta, y, stats, dy])
}

pub(crate) fn column_sums<B: Region>(
    x: View<B>,
    rows: usize,
    cols: usize,
    out: View<B>,
) -> Result<()> {
    const OP: &str = "column_sums";
    sized(OP, "input", x, rows * cols)?;
    sized(OP, "output", out, cols)?;
    disjoint(OP, &[out], &[x])
}

pub(crate) fn sum_squares<B: Region>(x: View<B>, out: View<B>) -> Result<()> {
    const OP: &str = "sum_squares";
    sized(OP, "input", x, x.len)?;
    sized(OP, "output", out, 1)?;
    disjoint(OP, &[out], &[x])
}

pub(crate) fn mse<B: Region>(
    pred: View<B>,
    target: View<B>,
    grad: View<B>,
    loss: View<B>,
) -> Result<()> {
    const OP: &str = "mse";
    let n = pred.len;
    sized(OP, "prediction", pred, n)?;
    sized(OP, "target", target, n)?;
    sized(OP, "gradient", grad, n)?;
    sized(OP, "loss", loss, 1)?;
    disjoint(OP, &[grad, loss], &[pred, target])
}

// Optimiser.

pub(crate) fn adam<B: Region>(s: &AdamStep, bufs: &AdamBuffers<B>) -> Result<()> {
    const OP: &str = "adam";
    let &AdamBuffers { params, grads, m, v, grad_sumsq, lr } = bufs;
    let n = params.len;
    if let Some(lr) = lr {
        sized(OP, "lr", lr, 1)?;
    }
    sized(OP, "params", params, n)?;
    sized(OP, "grads", grads, n)?;
    sized(OP, "first moment m", m, n)?;
    sized(OP, "second moment v", v, n)?;
    match (s.max_grad_norm, grad_sumsq) {
        (None, _) => {}
        (Some(_), Some(g)) => sized(OP, "grad_sumsq", g, 1)?,
        (Some(_), None) => {
            return Err(Error::shape(OP, "max_grad_norm is set but no grad_sumsq view was given"))
        }
    }
    disjoint(OP, &[params, m, v], &[grads])
}

pub(crate) fn polyak<B: Region>(source: View<B>, target: View<B>) -> Result<()> {
    const OP: &str = "polyak";
    sized(OP, "source", source, source.len)?;
    sized(OP, "target", target, source.len)?;
    disjoint(OP, &[target], &[source])
}

// Policy.

pub(crate) fn tanh_gaussian_sample<B: Region>(
    d: &TanhGaussian,
    mean_log_std: View<B>,
    action: View<B>,
    log_prob: View<B>,
    noise: View<B>,
) -> Result<()> {
    const OP: &str = "tanh_gaussian_sample";
    let a = d.dim;
    sized(OP, "actor output [mean, log_std]", mean_log_std, d.batch * 2 * a)?;
    sized(OP, "action", action, d.batch * a)?;
    sized(OP, "log_prob", log_prob, d.batch)?;
    sized(OP, "noise", noise, d.batch * a)?;
    disjoint(OP, &[action, log_prob, noise], &[mean_log_std])
}

pub(crate) fn tanh_gaussian_backward<B: Region>(
    d: &TanhGaussian,
    mean_log_std: View<B>,
    noise: View<B>,
    action: View<B>,
    d_action: View<B>,
    d_log_prob: View<B>,
    d_mean_log_std: View<B>,
) -> Result<()> {
    const OP: &str = "tanh_gaussian_backward";
    if d.squash != Squash::Tanh {
        return Err(Error::Config(format!("{OP}: the backward pass takes the tanh squash only")));
    }
    let a = d.dim;
    sized(OP, "actor output [mean, log_std]", mean_log_std, d.batch * 2 * a)?;
    sized(OP, "noise", noise, d.batch * a)?;
    sized(OP, "action", action, d.batch * a)?;
    sized(OP, "d_action", d_action, d.batch * a)?;
    sized(OP, "d_log_prob", d_log_prob, d.batch)?;
    sized(OP, "d_mean_log_std", d_mean_log_std, d.batch * 2 * a)?;
    disjoint(OP, &[d_mean_log_std], &[mean_log_std, noise, action, d_action, d_log_prob])
}

// Off-policy.

/// `gather_rows` needs at least one filled row, all inside the source view.
pub(crate) fn gather_rows<B: Region>(
    d: &ReplayDraw,
    cols: usize,
    src: View<B>,
    dst: View<B>,
) -> Result<()> {
    const OP: &str = "gather_rows";
    let ReplayDraw { filled, rows, .. } = *d;
    if filled == 0 || filled * cols > src.len {
        return Err(Error::shape(
            OP,
            format!("cannot sample from {filled} rows of {cols} in a view of {}", src.len),
        ));
    }
    sized(OP, "source", src, src.len)?;
    sized(OP, "destination", dst, rows * cols)?;
    disjoint(OP, &[dst], &[src])
}

/// `copy_cols`'s column ranges must lie inside both row lengths.
pub(crate) fn copy_cols<B: Region>(c: &Columns, src: View<B>, dst: View<B>) -> Result<()> {
    const OP: &str = "copy_cols";
    let Columns { rows, width, src_cols, src_col, dst_cols, dst_col, .. } = *c;
    if src_col + width > src_cols || dst_col + width > dst_cols {
        return Err(Error::shape(
            OP,
            format!("columns {src_col}+{width} of {src_cols} → {dst_col}+{width} of {dst_cols}"),
        ));
    }
    sized(OP, "source", src, rows * src_cols)?;
    sized(OP, "destination", dst, rows * dst_cols)?;
    disjoint(OP, &[dst], &[src])
}

/// Returns the optional views the target uses: Q2' when `twin`, log π' and log α when
/// `entropy`.
#[allow(clippy::type_complexity)]
pub(crate) fn bellman_target<'a, B: Region>(
    b: &Bellman,
    reward: View<'a, B>,
    terminated: View<'a, B>,
    next: &BellmanNext<'a, B>,
    target: View<'a, B>,
) -> Result<(Option<View<'a, B>>, Option<View<'a, B>>, Option<View<'a, B>>)> {
    const OP: &str = "bellman_target";
    let BellmanNext { q1: q1_next, q2: q2_next, log_prob: log_prob_next, log_alpha } = *next;
    let n = reward.len;
    sized(OP, "reward", reward, n)?;
    sized(OP, "terminated", terminated, n)?;
    sized(OP, "Q1'", q1_next, n)?;
    let q2 = need(OP, "Q2'", b.twin, q2_next)?;
    if let Some(v) = q2 {
        sized(OP, "Q2'", v, n)?;
    }
    let lp = need(OP, "log π'", b.entropy, log_prob_next)?;
    if let Some(v) = lp {
        sized(OP, "log π'", v, n)?;
    }
    let la = need(OP, "log α", b.entropy, log_alpha)?;
    if let Some(v) = la {
        sized(OP, "log α", v, 1)?;
    }
    sized(OP, "target", target, n)?;
    let mut ins = vec![reward, terminated, q1_next];
    ins.extend(q2.iter().chain(lp.iter()).chain(la.iter()));
    disjoint(OP, &[target], &ins)?;
    Ok((q2, lp, la))
}

/// Returns `(Q2, g2)` where both are given (the twin form), `None` for the single critic.
#[allow(clippy::type_complexity)]
pub(crate) fn min_q_grad<'a, B: Region>(
    q1: View<'a, B>,
    q2: Option<View<'a, B>>,
    g1: View<'a, B>,
    g2: Option<View<'a, B>>,
) -> Result<Option<(View<'a, B>, View<'a, B>)>> {
    const OP: &str = "min_q_grad";
    let n = q1.len;
    sized(OP, "Q1", q1, n)?;
    sized(OP, "g1", g1, n)?;
    match (q2, g2) {
        (None, _) => {
            disjoint(OP, &[g1], &[q1])?;
            Ok(None)
        }
        (Some(q2), Some(g2)) => {
            sized(OP, "Q2", q2, n)?;
            sized(OP, "g2", g2, n)?;
            disjoint(OP, &[g1, g2], &[q1, q2])?;
            Ok(Some((q2, g2)))
        }
        (Some(_), None) => Err(Error::shape(OP, "Q2 given without g2")),
    }
}

/// `x`, `floor` and `g` have one length, and `g` overlaps neither input.
pub(crate) fn floor_grad<B: Region>(x: View<B>, floor: View<B>, g: View<B>) -> Result<()> {
    const OP: &str = "floor_grad";
    let n = x.len;
    sized(OP, "floor", floor, n)?;
    sized(OP, "g", g, n)?;
    disjoint(OP, &[g], &[x, floor])
}

/// `x` and `y` are either disjoint or the same view.
pub(crate) fn affine<B: Region>(x: View<B>, y: View<B>) -> Result<()> {
    const OP: &str = "affine";
    sized(OP, "input", x, x.len)?;
    sized(OP, "output", y, x.len)?;
    if overlaps(x, y) && x.off != y.off {
        return Err(Error::shape(OP, "input and output overlap without being the same view"));
    }
    Ok(())
}

pub(crate) fn clamp<B: Region>(x: View<B>) -> Result<()> {
    sized("clamp", "input", x, x.len)
}

pub(crate) fn add_noise<B: Region>(x: View<B>) -> Result<()> {
    sized("add_noise", "input", x, x.len)
}

pub(crate) fn fill_exp<B: Region>(x: View<B>, y: View<B>) -> Result<()> {
    const OP: &str = "fill_exp";
    sized(OP, "scalar", x, 1)?;
    sized(OP, "output", y, y.len)?;
    disjoint(OP, &[y], &[x])
}

pub(crate) fn scalar_stats<B: Region>(x: View<B>, acc: View<B>) -> Result<()> {
    const OP: &str = "scalar_stats";
    sized(OP, "scalar", x, 1)?;
    sized(OP, "accumulator", acc, 3)?;
    disjoint(OP, &[acc], &[x])
}

// PPO.

pub(crate) fn gather_index<B: Region>(
    cols: usize,
    idx: View<B>,
    src: View<B>,
    dst: View<B>,
) -> Result<()> {
    const OP: &str = "gather_index";
    let rows = idx.len;
    sized(OP, "idx", idx, rows)?;
    sized(OP, "src", src, src.len)?;
    sized(OP, "dst", dst, rows * cols)?;
    disjoint(OP, &[dst], &[idx, src])
}

pub(crate) fn standardize<B: Region>(x: View<B>) -> Result<()> {
    sized("standardize", "x", x, x.len)
}

#[allow(clippy::too_many_arguments)]
pub(crate) fn gae<B: Region>(
    g: &Gae,
    reward: View<B>,
    value: View<B>,
    done: View<B>,
    last_value: View<B>,
    adv: View<B>,
    ret: View<B>,
) -> Result<()> {
    const OP: &str = "gae";
    let (n, total) = (g.envs, reward.len);
    if n == 0 || !total.is_multiple_of(n) {
        return Err(Error::shape(OP, format!("{total} rewards are not [T, {n}]")));
    }
    sized(OP, "reward", reward, total)?;
    sized(OP, "value", value, total)?;
    sized(OP, "done", done, total)?;
    sized(OP, "last_value", last_value, n)?;
    sized(OP, "adv", adv, total)?;
    sized(OP, "ret", ret, total)?;
    disjoint(OP, &[adv, ret], &[reward, value, done, last_value])
}

#[allow(clippy::too_many_arguments)]
pub(crate) fn ppo_policy_loss<B: Region>(
    p: &PpoPolicyLoss,
    heads: View<B>,
    old_heads: View<B>,
    noise: View<B>,
    adv: View<B>,
    grad: View<B>,
    stats: View<B>,
) -> Result<()> {
    const OP: &str = "ppo_policy_loss";
    let (rows, a) = (p.rows, p.dim);
    sized(OP, "heads", heads, rows * 2 * a)?;
    sized(OP, "old_heads", old_heads, rows * 2 * a)?;
    sized(OP, "noise", noise, rows * a)?;
    sized(OP, "adv", adv, rows)?;
    sized(OP, "grad", grad, rows * 2 * a)?;
    sized(OP, "stats", stats, rows * 3)?;
    disjoint(OP, &[grad, stats], &[heads, old_heads, noise, adv])
}

pub(crate) fn ppo_value_loss<B: Region>(
    p: &PpoValueLoss,
    value: View<B>,
    ret: View<B>,
    old_value: View<B>,
    grad: View<B>,
    loss: View<B>,
) -> Result<()> {
    const OP: &str = "ppo_value_loss";
    let n = p.rows;
    sized(OP, "value", value, n)?;
    sized(OP, "ret", ret, n)?;
    sized(OP, "old_value", old_value, n)?;
    sized(OP, "grad", grad, n)?;
    sized(OP, "loss", loss, n)?;
    disjoint(OP, &[grad, loss], &[value, ret, old_value])
}

pub(crate) fn bootstrap_reward<B: Region>(
    reward: View<B>,
    terminated: View<B>,
    truncated: View<B>,
    final_value: View<B>,
    out_reward: View<B>,
    out_done: View<B>,
) -> Result<()> {
    const OP: &str = "bootstrap_reward";
    let n = reward.len;
    sized(OP, "reward", reward, n)?;
    sized(OP, "terminated", terminated, n)?;
    sized(OP, "truncated", truncated, n)?;
    sized(OP, "final_value", final_value, n)?;
    sized(OP, "out_reward", out_reward, n)?;
    sized(OP, "out_done", out_done, n)?;
    disjoint(OP, &[out_reward, out_done], &[reward, terminated, truncated, final_value])
}

pub(crate) fn moments_update<B: Region>(
    rows: usize,
    cols: usize,
    x: View<B>,
    state: View<B>,
) -> Result<()> {
    const OP: &str = "moments_update";
    sized(OP, "x", x, rows * cols)?;
    sized(OP, "state", state, 1 + 2 * cols)?;
    disjoint(OP, &[state], &[x])
}

pub(crate) fn normalize_rows<B: Region>(
    cols: usize,
    state: View<B>,
    x: View<B>,
    y: View<B>,
) -> Result<()> {
    const OP: &str = "normalize_rows";
    if cols == 0 || !x.len.is_multiple_of(cols) {
        return Err(Error::shape(OP, format!("{} values are not rows of {cols}", x.len)));
    }
    sized(OP, "state", state, 1 + 2 * cols)?;
    sized(OP, "x", x, x.len)?;
    sized(OP, "y", y, x.len)?;
    disjoint(OP, &[y], &[state, x])
}

pub(crate) fn kl_adapt<B: Region>(kl: View<B>, lr: View<B>) -> Result<()> {
    const OP: &str = "kl_adapt";
    sized(OP, "kl", kl, 1)?;
    sized(OP, "lr", lr, 1)?;
    disjoint(OP, &[lr], &[kl])
}

/// gSDE's σ(s) is a sum over the features: with none there is no σ.
fn features_present(op: &'static str, p: &Sde) -> Result<()> {
    if p.latent == 0 {
        return Err(Error::shape(op, "gSDE needs at least one feature, got latent = 0"));
    }
    Ok(())
}

pub(crate) fn sde_log_std<B: Region>(
    p: &Sde,
    features: View<B>,
    log_std: View<B>,
    heads: View<B>,
) -> Result<()> {
    const OP: &str = "sde_log_std";
    features_present(OP, p)?;
    sized(OP, "features", features, p.rows * p.latent)?;
    sized(OP, "log_std", log_std, p.latent * p.dim)?;
    sized(OP, "heads", heads, p.rows * 2 * p.dim)?;
    disjoint(OP, &[heads], &[features, log_std])
}

#[allow(clippy::too_many_arguments)]
pub(crate) fn sde_sample<B: Region>(
    p: &Sde,
    features: View<B>,
    log_std: View<B>,
    z: View<B>,
    heads: View<B>,
    action: View<B>,
    noise: View<B>,
) -> Result<()> {
    const OP: &str = "sde_sample";
    features_present(OP, p)?;
    sized(OP, "features", features, p.rows * p.latent)?;
    sized(OP, "log_std", log_std, p.latent * p.dim)?;
    sized(OP, "z", z, p.rows * p.latent * p.dim)?;
    sized(OP, "heads", heads, p.rows * 2 * p.dim)?;
    sized(OP, "action", action, p.rows * p.dim)?;
    sized(OP, "noise", noise, p.rows * p.dim)?;
    disjoint(OP, &[action, noise], &[features, log_std, z, heads])
}

pub(crate) fn sde_log_std_backward<B: Region>(
    p: &Sde,
    features: View<B>,
    log_std: View<B>,
    heads: View<B>,
    grad_heads: View<B>,
    grad_log_std: View<B>,
) -> Result<()> {
    const OP: &str = "sde_log_std_backward";
    features_present(OP, p)?;
    sized(OP, "features", features, p.rows * p.latent)?;
    sized(OP, "log_std", log_std, p.latent * p.dim)?;
    sized(OP, "heads", heads, p.rows * 2 * p.dim)?;
    sized(OP, "grad_heads", grad_heads, p.rows * 2 * p.dim)?;
    sized(OP, "grad_log_std", grad_log_std, p.latent * p.dim)?;
    disjoint(OP, &[grad_heads, grad_log_std], &[features, log_std, heads])
}

pub(crate) fn sde_tanh_log_prob<B: Region>(
    p: &Sde,
    heads: View<B>,
    noise: View<B>,
    log_prob: View<B>,
) -> Result<()> {
    const OP: &str = "sde_tanh_log_prob";
    sized(OP, "heads", heads, p.rows * 2 * p.dim)?;
    sized(OP, "noise", noise, p.rows * p.dim)?;
    sized(OP, "log_prob", log_prob, p.rows)?;
    disjoint(OP, &[log_prob], &[heads, noise])
}

#[allow(clippy::too_many_arguments)]
pub(crate) fn sde_tanh_backward<B: Region>(
    p: &Sde,
    heads: View<B>,
    noise: View<B>,
    d_action: View<B>,
    d_log_prob: View<B>,
    d_heads: View<B>,
    d_noise: View<B>,
) -> Result<()> {
    const OP: &str = "sde_tanh_backward";
    sized(OP, "heads", heads, p.rows * 2 * p.dim)?;
    sized(OP, "noise", noise, p.rows * p.dim)?;
    sized(OP, "d_action", d_action, p.rows * p.dim)?;
    sized(OP, "d_log_prob", d_log_prob, p.rows)?;
    sized(OP, "d_heads", d_heads, p.rows * 2 * p.dim)?;
    sized(OP, "d_noise", d_noise, p.rows * p.dim)?;
    disjoint(OP, &[d_heads, d_noise], &[heads, noise, d_action, d_log_prob])?;
    disjoint(OP, &[d_heads], &[d_noise])
}

pub(crate) fn sde_noise_backward<B: Region>(
    p: &Sde,
    features: View<B>,
    log_std: View<B>,
    z: View<B>,
    d_noise: View<B>,
    grad_log_std: View<B>,
) -> Result<()> {
    const OP: &str = "sde_noise_backward";
    sized(OP, "features", features, p.rows * p.latent)?;
    sized(OP, "log_std", log_std, p.latent * p.dim)?;
    sized(OP, "z", z, p.rows * p.latent * p.dim)?;
    sized(OP, "d_noise", d_noise, p.rows * p.dim)?;
    sized(OP, "grad_log_std", grad_log_std, p.latent * p.dim)?;
    disjoint(OP, &[grad_log_std], &[features, log_std, z, d_noise])
}
