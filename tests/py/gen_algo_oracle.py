"""PyTorch-autograd oracle for tests/algo_oracle.rs: one SAC update and one TD3 update, written
out as tests/fixtures/algo_oracle.json (inputs and expected values). The Rust test reads only
that JSON, so CI needs no torch.

Regenerate (from the repository root; any PyTorch >= 2 with numpy, CPU is enough):

    python tests/py/gen_algo_oracle.py            # writes tests/fixtures/algo_oracle.json
    cargo test --test algo_oracle                 # then check both backends against it

The output is deterministic. Data seeds are tried from a fixed start until one passes every
check below (the chosen one is printed and stored as `data_seed`); the noise seeds are fixed.

What is independent of swarmrl here: the networks, losses, log π and all gradients are plain
torch ops differentiated by autograd, in float64, and every optimiser step is torch.optim.Adam.
What is re-implemented to match swarmrl bit for bit: the noise ξ (pcg4d + Box-Muller, keyed as
the Rust code keys it), since an oracle cannot draw the same random numbers any other way; the
fixture stores ξ so the Rust test checks this re-implementation against src/rng.rs directly.
Box-Muller runs in float64 here and in f32 in Rust: ~1e-7 relative, inside the tolerance.

The inputs are chosen so the test cannot pass by accident. Some rows are terminal; one SAC log σ
head straddles the clamp at 2, so its gradient is zeroed on some rows only; TD3's noise and
action clips both bind; the critic lr is large enough that the critics' Adam step shows in the
actor gradient. `must_differ` then proves it: each plausible bug (no (1 − d), Q1' alone, no
entropy term, no clip, critics before their step, α after its step, gradient through the clamp,
online actor in the TD3 target, ...) is recomputed and must miss the Rust check by at least 100x
its tolerance. Every branch point (ReLU, min, clamp) keeps MARGIN from its threshold, so f32
rounding cannot flip a branch, and no critic gradient is so small that the sign-like first Adam
step, lr·g/(|g| + ε), could flip.
"""

import json
import math
import os
import sys

import numpy as np
import torch

torch.set_default_dtype(torch.float64)

# src/rng.rs `stream`.
POLICY_NOISE = 0x0400_0000
TARGET_NOISE = 0x0500_0000

OBS, ACT, HIDDEN, BATCH = 3, 2, [5, 4], 7
# Distance every branch point must keep from its threshold (f32 rounding is ~1e-7 here).
MARGIN = 1e-3
# Critic gradients smaller than this would make Adam's first step, lr·g/(|g| + ε), sign-fragile.
MIN_CRITIC_GRAD = 1e-5
# The Rust test's relative tolerance (tests/algo_oracle.rs `RTOL`).
RTOL = 1e-4

OUT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "fixtures", "algo_oracle.json")


# ---- pcg4d and Box-Muller, as src/rng.rs ------------------------------------------------------

def pcg4d(v):
    """v: uint32 array [..., 4]; wrapping u32 arithmetic throughout."""
    v = v.astype(np.uint32).copy()
    with np.errstate(over="ignore"):
        v = v * np.uint32(1664525) + np.uint32(1013904223)

        def mix(v):
            v[..., 0] += v[..., 1] * v[..., 3]
            v[..., 1] += v[..., 2] * v[..., 0]
            v[..., 2] += v[..., 0] * v[..., 1]
            v[..., 3] += v[..., 1] * v[..., 2]

        mix(v)
        v ^= v >> np.uint32(16)
        mix(v)
    return v


def hash_keys(seed, stream, counters):
    counters = np.asarray(counters, dtype=np.uint64) & 0xFFFF_FFFF
    keys = np.zeros(counters.shape + (4,), dtype=np.uint32)
    keys[..., 0] = seed & 0xFFFF_FFFF
    keys[..., 1] = (seed >> 32) & 0xFFFF_FFFF
    keys[..., 2] = stream
    keys[..., 3] = counters.astype(np.uint32)
    return pcg4d(keys)


def normal_lane0(seed, stream, counters):
    """Lane 0 of box_muller(h[0], h[1]) for each counter."""
    h = hash_keys(seed, stream, counters)
    u_open = ((h[..., 0] >> np.uint32(8)).astype(np.float64) + 1.0) / 16_777_216.0
    u = (h[..., 1] >> np.uint32(8)).astype(np.float64) / 16_777_216.0
    return np.sqrt(-2.0 * np.log(u_open)) * np.cos(2.0 * math.pi * u)


# ---- networks on swarmrl's flat parameter layout ----------------------------------------------

def layout(sizes):
    """(w_off, b_off, inp, out) per layer: W [out, inp] row-major, then b [out] (src/nn/mlp.rs)."""
    off, layers = 0, []
    for inp, out in zip(sizes[:-1], sizes[1:]):
        layers.append((off, off + inp * out, inp, out))
        off += inp * out + out
    return layers, off


def mlp(flat, sizes, x, out_act, kinks=None):
    """ReLU hidden layers, `out_act` at the end; records |pre-activation| of ReLUs in `kinks`."""
    layers, _ = layout(sizes)
    h = x
    for l, (w_off, b_off, inp, out) in enumerate(layers):
        w = flat[w_off:b_off].view(out, inp)
        b = flat[b_off:b_off + out]
        z = h @ w.T + b
        if l + 1 < len(layers):
            if kinks is not None:
                kinks.append(z.detach().abs().min().item())
            h = torch.relu(z)
        else:
            h = out_act(z)
    return h


def torch_default_init(rng, sizes, scale=1.0):
    """nn.Linear's U(−1/√inp, 1/√inp) for W and b, times `scale`, rounded to f32."""
    layers, n = layout(sizes)
    p = np.zeros(n, dtype=np.float32)
    for w_off, b_off, inp, out in layers:
        k = scale / math.sqrt(inp)
        p[w_off:b_off] = rng.uniform(-k, k, inp * out)
        p[b_off:b_off + out] = rng.uniform(-k, k, out)
    return p


def f32(a):
    return np.asarray(a, dtype=np.float32)


def t64(a):
    return torch.tensor(np.asarray(a, dtype=np.float64))


def listed(a):
    return [float(v) for v in np.asarray(a).reshape(-1)]


def check_margin(what, values, threshold=0.0):
    m = float(np.min(np.abs(np.asarray(values, dtype=np.float64) - threshold)))
    if m < MARGIN:
        raise ValueError(f"{what}: within {m:.2e} of {threshold}")


def must_differ(what, want, alt):
    """A plausible bug (`alt`) must miss the Rust check by >= 100x its tolerance: elementwise
    |want - alt| > 100 * RTOL * max(|want|, 1e-2 * max|want|), as `assert_rel` measures it."""
    scale = want.abs().max()
    gap = ((want - alt).abs() / want.abs().clamp_min(1e-2 * scale)).max().item()
    if gap < 100 * RTOL:
        raise ValueError(f"{what}: the check would only miss it by {gap:.1e}")


def adam_step(flat, grad, lr):
    """One torch.optim.Adam step (PyTorch defaults β = (0.9, 0.999), ε = 1e-8) on a copy."""
    g = grad.numpy()
    nz = np.abs(g[g != 0.0])
    if nz.size and nz.min() < MIN_CRITIC_GRAD:
        raise ValueError(f"critic gradient {nz.min():.2e} too small for a sign-stable Adam step")
    p = flat.detach().clone().requires_grad_(True)
    opt = torch.optim.Adam([p], lr=lr, betas=(0.9, 0.999), eps=1e-8)
    p.grad = grad.clone()
    opt.step()
    return p.detach()


def batch(rng):
    return {
        "obs": f32(rng.uniform(-1, 1, BATCH * OBS)),
        "act": f32(rng.uniform(-1, 1, BATCH * ACT)),
        "reward": f32(rng.uniform(-2, 1, BATCH)),
        # Rows 1, 4 and 5 are terminal: y must drop the bootstrap there.
        "terminated": f32([0, 1, 0, 0, 1, 1, 0]),
        "next_obs": f32(rng.uniform(-1, 1, BATCH * OBS)),
    }


def critic_update(nets, data, y, lr, kinks, cql=None, floor=None):
    """Each critic: loss mean((Q − y)²), plus with `cql = (w, ã)` the conservative term
    w·(mean Q(s, ã) − mean Q(s, a)), or with a `floor` G the calibrated one
    w·(mean max(Q(s, ã), G) − mean Q(s, a)) (Cal-QL); one Adam step. Returns the stepped
    parameters and the gradients."""
    s = t64(data["obs"]).view(BATCH, OBS)
    x = torch.cat([s, t64(data["act"]).view(BATCH, ACT)], 1)
    stepped, grads = [], []
    for p in nets:
        p = t64(p).requires_grad_(True)
        q = mlp(p, [OBS + ACT] + HIDDEN + [1], x, lambda z: z, kinks).view(BATCH)
        loss = ((q - y) ** 2).mean()
        if cql is not None:
            w, a_pi = cql
            q_pi = mlp(p, [OBS + ACT] + HIDDEN + [1], torch.cat([s, a_pi], 1), lambda z: z, kinks).view(BATCH)
            if floor is not None:
                q_pi = torch.maximum(q_pi, floor)
            loss = loss + w * (q_pi.mean() - q.mean())
        (g,) = torch.autograd.grad(loss, p)
        stepped.append(adam_step(p, g, lr))
        grads.append(g)
    return stepped, grads


# ---- SAC ------------------------------------------------------------------------------------

# lr 3e-2, 100x the usual, so the critics' first Adam step (≈ lr per parameter) moves the actor
# gradient by well over the tolerance; γ ≠ 0.99 and the high seed word catch hard-coded values.
SAC_CFG = dict(lr=3e-2, gamma=0.97, tau=0.05, log_std_bounds=[-20.0, 2.0], seed=0x0000_00A5_1234_5678)


def sac_log_prob(out, xi, lo, hi):
    """ã = tanh(μ + σξ) and log π(ã|s) with the tanh correction (SAC paper, Appendix C)."""
    mu, raw_log_std = out[:, :ACT], out[:, ACT:]
    log_std = torch.clamp(raw_log_std, lo, hi)
    std = log_std.exp()
    u = mu + std * xi
    a = torch.tanh(u)
    # log(1 − tanh²u), in the overflow-free form 2(log 2 − u − softplus(−2u)).
    log1m_tanh_sq = 2.0 * (math.log(2.0) - u - torch.nn.functional.softplus(-2.0 * u))
    logp = (torch.distributions.Normal(mu, std).log_prob(u) - log1m_tanh_sq).sum(1)
    return a, logp, raw_log_std


# A row's return to go while its episode runs (algo::replay::NO_RETURN): f32's lowest value.
NO_RETURN = -float(np.finfo(np.float32).max)


def sac_case(rng, cql_weight=0.0, calibrated=False):
    c = dict(SAC_CFG, cql_weight=cql_weight, cql_calibrated=calibrated)
    lo, hi = c["log_std_bounds"]
    actor_sizes = [OBS] + HIDDEN + [2 * ACT]
    critic_sizes = [OBS + ACT] + HIDDEN + [1]
    actor = torch_default_init(rng, actor_sizes, 1.5)
    q1, q2 = (torch_default_init(rng, critic_sizes, 1.5) for _ in range(2))
    # Targets that differ from the online critics, as after some training.
    q1_t, q2_t = (p + f32(rng.normal(0, 0.05, p.size)) for p in (q1, q2))
    data = batch(rng)
    # Push log σ of action 1 to straddle the clamp at 2 on the batch rows.
    _, b_off, _, _ = layout(actor_sizes)[0][-1]
    s = t64(data["obs"]).view(BATCH, OBS)
    raw = mlp(t64(actor), actor_sizes, s, lambda z: z)[:, ACT + 1].numpy()
    mid = np.sort(raw)[BATCH // 2 - 1: BATCH // 2 + 1].mean()  # between two rows, not on one
    actor[b_off + ACT + 1] += np.float32(hi - mid)
    log_alpha = np.float32(math.log(0.3))
    alpha = math.exp(float(log_alpha))

    kinks = []
    s2 = t64(data["next_obs"]).view(BATCH, OBS)
    r, d = t64(data["reward"]), t64(data["terminated"])
    xi_next = t64(normal_lane0(c["seed"], POLICY_NOISE, np.arange(BATCH * ACT))).view(BATCH, ACT)
    xi_pi = t64(normal_lane0(c["seed"], POLICY_NOISE, BATCH * ACT + np.arange(BATCH * ACT))).view(BATCH, ACT)

    # y = r + γ(1 − d)(min_i Q⁻_i(s', a') − α log π(a'|s')), a' ~ π(·|s') from the current actor.
    # The switches build the counterfactual bugs the check must catch.
    def target(kinks=None, bootstrap_mask=True, twin=True, entropy=True, clamp=True):
        with torch.no_grad():
            out_next = mlp(t64(actor), actor_sizes, s2, lambda z: z, kinks)
            a_next, logp_next, raw_next = sac_log_prob(out_next, xi_next, *((lo, hi) if clamp else (-1e9, 1e9)))
            x_next = torch.cat([s2, a_next], 1)
            qt = [mlp(t64(p), critic_sizes, x_next, lambda z: z, kinks).view(BATCH) for p in (q1_t, q2_t)]
            if kinks is not None:
                check_margin("SAC target min(Q1', Q2')", (qt[0] - qt[1]).numpy())
                check_margin("log σ at s'", raw_next.numpy(), hi)
            v = (torch.min(qt[0], qt[1]) if twin else qt[0]) - (alpha * logp_next if entropy else 0.0)
            return r + c["gamma"] * ((1 - d) if bootstrap_mask else 1.0) * v

    y = target(kinks)
    must_differ("y bootstrapping through termination", y, target(bootstrap_mask=False))
    must_differ("y from Q1' alone", y, target(twin=False))
    must_differ("y without the entropy term", y, target(entropy=False))

    # With the conservative term, ã is the pre-update actor's sample at s (the ξ of J_π below).
    cql = None
    if c.get("cql_weight", 0.0) > 0.0:
        with torch.no_grad():
            out = mlp(t64(actor), actor_sizes, s, lambda z: z, kinks)
            a_pi0, _, _ = sac_log_prob(out, xi_pi, lo, hi)
        cql = (c["cql_weight"], a_pi0)
    # Calibrated, each row's floor G sits a margin below both critics' Q(s, ã) or above both,
    # so the push-down passes on some rows and stops on others; every fifth row has none.
    floor = None
    if calibrated:
        with torch.no_grad():
            x_pi = torch.cat([s, a_pi0], 1)
            q_pi = [mlp(t64(p), critic_sizes, x_pi, lambda z: z).view(BATCH) for p in (q1, q2)]
        lo_q, hi_q = torch.minimum(*q_pi).numpy(), torch.maximum(*q_pi).numpy()
        above = rng.uniform(0, 1, BATCH) < 0.5
        gap = rng.uniform(0.05, 0.3, BATCH)
        g = np.where(above, hi_q + gap, lo_q - gap)
        g[::5] = NO_RETURN
        stops = int(above[np.arange(BATCH) % 5 != 0].sum())
        assert 0 < stops < BATCH - (BATCH + 4) // 5, f"the floor should stop some rows, stops {stops}"
        data["ret"] = f32(g)
        floor = t64(data["ret"])
    (q1_new, q2_new), (g_q1, g_q2) = critic_update([q1, q2], data, y, c["lr"], kinks, cql, floor)
    if floor is not None:
        (q1_uncal, _), _ = critic_update([q1, q2], data, y, c["lr"], None, cql)
        must_differ("Q1 after its step without the calibration", q1_new, q1_uncal)
    if cql is not None:
        (q1_plain, _), (g_plain, _) = critic_update([q1, q2], data, y, c["lr"], None)
        must_differ("Q1 after its step without the conservative term", q1_new, q1_plain)
        must_differ("∇Q1 without the conservative term", g_q1, g_plain)
        (q1_flip, _), _ = critic_update([q1, q2], data, y, c["lr"], None, (-cql[0], cql[1]))
        must_differ("Q1 after its step with the term's sign flipped", q1_new, q1_flip)

    # J_π = mean(α log π(ã|s) − min_i Q_i(s, ã)) with the critics just stepped.
    def actor_grad(critics, kinks=None, a=alpha, twin=True, clamp=True):
        p = t64(actor).requires_grad_(True)
        out = mlp(p, actor_sizes, s, lambda z: z, kinks)
        a_pi, logp_pi, raw_pi = sac_log_prob(out, xi_pi, *((lo, hi) if clamp else (-1e9, 1e9)))
        x = torch.cat([s, a_pi], 1)
        qs = [mlp(q, critic_sizes, x, lambda z: z, kinks).view(BATCH) for q in critics]
        if kinks is not None:
            check_margin("SAC policy min(Q1, Q2)", (qs[0] - qs[1]).detach().numpy())
            check_margin("log σ at s", raw_pi.detach().numpy(), hi)
        loss = (a * logp_pi - (torch.min(qs[0], qs[1]) if twin else qs[0])).mean()
        (g,) = torch.autograd.grad(loss, p)
        return g, logp_pi.detach(), raw_pi.detach()

    g_actor, logp_pi, raw_pi = actor_grad([q1_new, q2_new], kinks)
    clamped = int((raw_pi[:, 1] > hi).sum())  # raw log σ of action 1
    assert 0 < clamped < BATCH, f"log σ clamp should bind on some rows, binds on {clamped}"
    check_margin("ReLU pre-activations", kinks)
    must_differ("∇J_π with the critics before their step", g_actor, actor_grad([t64(q1), t64(q2)])[0])
    must_differ("∇J_π through the log σ clamp", g_actor, actor_grad([q1_new, q2_new], clamp=False)[0])
    must_differ("∇J_π from Q1 alone", g_actor, actor_grad([q1_new, q2_new], twin=False)[0])

    # ∂J(α)/∂log α = −(mean log π + H̄), H̄ = −dim(A) (SAC paper eq. 18, on log α as SB3 does).
    alpha_grad = -(logp_pi.mean().item() - ACT)
    la = torch.tensor([float(log_alpha)], requires_grad=True)
    la.grad = torch.tensor([alpha_grad])
    opt = torch.optim.Adam([la], lr=c["lr"], betas=(0.9, 0.999), eps=1e-8)
    opt.step()
    must_differ("∇J_π with α after its step", g_actor, actor_grad([q1_new, q2_new], a=math.exp(la.item()))[0])

    return {
        "config": dict(c, obs_dim=OBS, act_dim=ACT, hidden=HIDDEN, batch_size=BATCH),
        "inputs": {
            "actor": listed(actor), "q1": listed(q1), "q2": listed(q2),
            "q1_target": listed(q1_t), "q2_target": listed(q2_t), "log_alpha": float(log_alpha),
            **{k: listed(v) for k, v in data.items()},
        },
        "expected": {
            # ξ itself, so a mismatch in the re-implemented noise is reported as such.
            "xi_next": listed(xi_next), "xi_pi": listed(xi_pi),
            "y": listed(y), "actor_grad": listed(g_actor), "alpha_grad": alpha_grad,
            "q1_after_step": listed(q1_new), "q2_after_step": listed(q2_new),
            "q1_grad": listed(g_q1), "q2_grad": listed(g_q2),
            "log_alpha_after_step": la.item(),
        },
    }


# ---- TD3 ------------------------------------------------------------------------------------

# σ̃ = 0.4 (twice the paper's) so the clip at c = 0.5 binds on a few of the 14 draws.
TD3_CFG = dict(lr=3e-2, gamma=0.97, tau=0.05, target_noise_std=0.4, target_noise_clip=0.5, seed=0x0000_0007_0BAD_F00D)


def td3_case(rng):
    c = TD3_CFG
    actor_sizes = [OBS] + HIDDEN + [ACT]
    critic_sizes = [OBS + ACT] + HIDDEN + [1]
    actor = torch_default_init(rng, actor_sizes, 1.5)
    actor_t = actor + f32(rng.normal(0, 0.05, actor.size))
    # Bias μ' toward the action bounds so clipping the smoothed action to ±1 binds.
    _, b_off, _, _ = layout(actor_sizes)[0][-1]
    actor_t[b_off:b_off + ACT] += f32([-1.2, 1.0])
    q1, q2 = (torch_default_init(rng, critic_sizes, 1.5) for _ in range(2))
    q1_t, q2_t = (p + f32(rng.normal(0, 0.05, p.size)) for p in (q1, q2))
    data = batch(rng)

    kinks = []
    s, s2 = t64(data["obs"]).view(BATCH, OBS), t64(data["next_obs"]).view(BATCH, OBS)
    r, d = t64(data["reward"]), t64(data["terminated"])
    # ã' = clip(μ'(s') + clip(σ̃ξ, −c, c), −1, 1) (TD3 paper eq. 14); ξ_i from counter i.
    xi = t64(normal_lane0(c["seed"], TARGET_NOISE, np.arange(BATCH * ACT))).view(BATCH, ACT)
    clip = c["target_noise_clip"]

    def target(kinks=None, noise_clip=True, action_clip=True, twin=True, target_actor=True, bootstrap_mask=True):
        with torch.no_grad():
            mu_t = mlp(t64(actor_t if target_actor else actor), actor_sizes, s2, torch.tanh, kinks)
            raw_eps = c["target_noise_std"] * xi
            eps = torch.clamp(raw_eps, -clip, clip) if noise_clip else raw_eps
            pre = mu_t + eps
            a_next = torch.clamp(pre, -1.0, 1.0) if action_clip else pre
            x_next = torch.cat([s2, a_next], 1)
            qt = [mlp(t64(p), critic_sizes, x_next, lambda z: z, kinks).view(BATCH) for p in (q1_t, q2_t)]
            if kinks is not None:
                check_margin("TD3 noise clip", raw_eps.abs().numpy(), clip)
                check_margin("TD3 action clip", pre.abs().numpy(), 1.0)
                check_margin("TD3 min(Q1', Q2')", (qt[0] - qt[1]).numpy())
            # y = r + γ(1 − d) min_i Q⁻_i(s', ã') (eq. 10).
            return r + c["gamma"] * ((1 - d) if bootstrap_mask else 1.0) * (torch.min(qt[0], qt[1]) if twin else qt[0])

    y = target(kinks)
    must_differ("y without the noise clip", y, target(noise_clip=False))
    must_differ("y without the action clip", y, target(action_clip=False))
    must_differ("y from Q1' alone", y, target(twin=False))
    must_differ("y from the online actor", y, target(target_actor=False))
    must_differ("y bootstrapping through termination", y, target(bootstrap_mask=False))

    (q1_new, q2_new), _ = critic_update([q1, q2], data, y, c["lr"], kinks)

    # Deterministic policy gradient on Q1 alone: J = −mean Q1(s, μ(s)), stepped Q1.
    def actor_grad(critic):
        p = t64(actor).requires_grad_(True)
        x = torch.cat([s, mlp(p, actor_sizes, s, torch.tanh, kinks)], 1)
        (g,) = torch.autograd.grad(-mlp(critic, critic_sizes, x, lambda z: z, kinks).mean(), p)
        return g

    g_actor = actor_grad(q1_new)
    must_differ("∇J with Q1 before its step", g_actor, actor_grad(t64(q1)))
    must_differ("∇J through Q2", g_actor, actor_grad(q2_new))
    check_margin("ReLU pre-activations", kinks)

    return {
        "config": dict(c, obs_dim=OBS, act_dim=ACT, hidden=HIDDEN, batch_size=BATCH),
        "inputs": {
            "actor": listed(actor), "actor_target": listed(actor_t), "q1": listed(q1), "q2": listed(q2),
            "q1_target": listed(q1_t), "q2_target": listed(q2_t),
            **{k: listed(v) for k, v in data.items()},
        },
        "expected": {
            "xi": listed(xi), "y": listed(y), "actor_grad": listed(g_actor),
            "q1_after_step": listed(q1_new), "q2_after_step": listed(q2_new),
        },
    }


def first_valid(case, start):
    """The first data seed from `start` whose inputs keep every branch point MARGIN away."""
    for k in range(start, start + 200):
        try:
            return k, case(np.random.default_rng(k))
        except (ValueError, AssertionError) as e:
            print(f"  {case.__name__} seed {k}: {e}", file=sys.stderr)
    raise SystemExit(f"{case.__name__}: no valid seed in 200 tries")


def main():
    fixture = {"generator": "tests/py/gen_algo_oracle.py", "torch": torch.__version__}
    # sac_cql: the same update with the conservative critic term (SacConfig::cql_weight) at a
    # weight that flips the sign of some critic gradients, so that Adam's sign-like first step
    # shows it.
    def sac_cql_case(rng):
        return sac_case(rng, cql_weight=0.8)

    # sac_calql: the conservative term calibrated against the batch's returns to go
    # (SacConfig::cql_calibrated), at a weight where the stopped rows change the critics' step.
    def sac_calql_case(rng):
        return sac_case(rng, cql_weight=0.8, calibrated=True)

    cases = (("sac", sac_case, 100), ("sac_cql", sac_cql_case, 100),
             ("sac_calql", sac_calql_case, 100), ("td3", td3_case, 200))
    for name, case, start in cases:
        k, fixture[name] = first_valid(case, start)
        fixture[name]["data_seed"] = k
        print(f"{name}: data seed {k}", file=sys.stderr)
    os.makedirs(os.path.dirname(OUT), exist_ok=True)
    with open(OUT, "w") as f:
        json.dump(fixture, f, indent=1)
        f.write("\n")
    print(f"wrote {os.path.normpath(OUT)}", file=sys.stderr)


if __name__ == "__main__":
    main()
