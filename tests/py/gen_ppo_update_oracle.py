"""PyTorch oracle for tests/ppo_oracle.rs: whole PPO updates (epochs of the clipped surrogate,
the value loss, the gradient-norm clip and Adam) on fixed networks and a fixed rollout, as
Stable-Baselines3's PPO.train computes them, written as tests/fixtures/ppo_update_oracle.json.
The Rust test reads only that JSON, so CI needs no torch; its ignored twin reruns this script
and checks the file is what it prints.

    python tests/py/gen_ppo_update_oracle.py      # writes tests/fixtures/ppo_update_oracle.json
    python tests/py/gen_ppo_update_oracle.py -    # prints it instead

Independent of swarmrl: the model is an SB3-style policy written in torch (float64), an MLP
whose mean head outputs o and a critic MLP, differentiated by autograd; the clip is
torch.nn.utils.clip_grad_norm_ and the step torch.optim.Adam (eps 1e-5, SB3's PPO). Each epoch
is one minibatch of the whole rollout, so the minibatch order (swarmrl's own stream) cannot
matter. The loss per minibatch (Schulman et al. 2017, eq. 7 and 9):

    L = mean(-min(rho A, clip(rho, 1 - eps, 1 + eps) A)) - c_ent mean(sum_d log sigma_d)
        + c_vf mean((V - R)^2 / 2)

with A standardised over the minibatch (population std + 1e-8), rho = pi(u)/pi_old(u) for the
stored action u = mu_0 + sigma_0 xi, and log sigma clamped to [-20, 2].

Cases (the config block of each says which):
- joint_env_sde: one clip over the actor, gSDE's log sigma matrix and the critic (SB3's
  clip_grad_norm_ over the whole policy), the mean in the env's units (an action box with
  half-ranges h = (2, 1.5) and centres c = (0, 1.5): o = c + h mu, so the parameters torch
  optimises are h times swarmrl's), and gSDE: sigma_d(s) = sqrt(sum_i f_i^2 e^{2 L_id} + 1e-6)
  on the actor's last hidden features f, detached.
- joint_env: the same without gSDE (a state-independent log sigma).
- network_normalised: one clip per network, the mean in [-1, 1].

The inputs are chosen so the test cannot pass by accident: the clip binds at every step and
the clipped surrogate is the minimum on some rows at the second epoch; no ratio comes within
MARGIN of a clip bound, so f32 rounding cannot flip a branch; and each plausible slip (the
other clip, the other units, no clip at all) is recomputed and must move the parameters' change
by at least 100x the Rust test's tolerance.
"""

import numpy as np
import torch

from fixture_io import emit

torch.set_default_dtype(torch.float64)
OBS, A, HIDDEN = 3, 2, [5, 4]
ROWS = 18  # 6 envs x 3 steps
EPOCHS, CLIP, ENT, VF, LR, MAX_NORM, ADAM_EPS = 2, 0.2, 0.01, 1.0, 3e-3, 0.5, 1e-5
LOW, HIGH = np.array([-2.0, 0.0]), np.array([2.0, 3.0])
SDE_EPS = 1e-6
MARGIN = 1e-3
RTOL = 2e-4  # the Rust test's tolerance on the parameters' change


def f32(x):
    return np.asarray(x, dtype=np.float32).astype(np.float64)


def layers(sizes):
    """swarmrl's flat layout: per layer W [out, inp] row-major, then b [out]."""
    out, off = [], 0
    for inp, o in zip(sizes[:-1], sizes[1:]):
        out.append((inp, o, off, off + inp * o))
        off += inp * o + o
    return out, off


def split(flat, sizes):
    ls, _ = layers(sizes)
    return [(flat[w:w + i * o].reshape(o, i), flat[b:b + o]) for i, o, w, b in ls]


def run(inputs, clip_mode, env_units, sde, epochs=EPOCHS, max_norm=MAX_NORM):
    """The update; returns (actor, critic, L after, rho per epoch, the clip's norms)."""
    h = (HIGH - LOW) / 2 if env_units else np.ones(A)
    c = (HIGH + LOW) / 2 if env_units else np.zeros(A)
    ht, ct = torch.tensor(h), torch.tensor(c)
    asz, csz = [OBS] + HIDDEN + [2 * A], [OBS] + HIDDEN + [1]
    actor = [(torch.tensor(w), torch.tensor(b)) for w, b in split(inputs["actor"], asz)]
    critic = [(torch.tensor(w), torch.tensor(b)) for w, b in split(inputs["critic"], csz)]
    hid = [(w.clone().requires_grad_(), b.clone().requires_grad_()) for w, b in actor[:-1]]
    w3, b3 = actor[-1]
    # The mean head in the env's units o = c + h mu; the log sigma head's bias alone (its
    # weights are zero and not trained: a state-independent sigma).
    wo = (w3[:A] * ht[:, None]).clone().requires_grad_()
    bo = (b3[:A] * ht + ct).clone().requires_grad_()
    ls_b = b3[A:].clone().requires_grad_()
    crit = [(w.clone().requires_grad_(), b.clone().requires_grad_()) for w, b in critic]
    L = torch.tensor(inputs["sde_log_std"]).reshape(HIDDEN[-1], A).requires_grad_() if sde else None
    actor_params = [p for l in hid for p in l] + [wo, bo] + ([] if sde else [ls_b])
    critic_params = [p for l in crit for p in l]
    sde_params = [L] if sde else []
    groups = [actor_params, critic_params] + ([sde_params] if sde else [])
    opts = [torch.optim.Adam(g, lr=LR, eps=ADAM_EPS) for g in groups]
    obs = torch.tensor(inputs["obs"]).reshape(ROWS, OBS)
    heads0 = torch.tensor(inputs["heads"]).reshape(ROWS, 2 * A)
    xi = torch.tensor(inputs["noise"]).reshape(ROWS, A)
    adv = torch.tensor(inputs["adv"])
    ret = torch.tensor(inputs["ret"])
    mu0, ls0 = heads0[:, :A], heads0[:, A:].clamp(-20, 2)
    u = mu0 + ls0.exp() * xi
    logp_old = (-0.5 * xi**2 - ls0 - 0.5 * np.log(2 * np.pi)).sum(-1)
    a_std = (adv - adv.mean()) / (adv.std(unbiased=False) + 1e-8)
    rhos, norms = [], []
    for _ in range(epochs):
        x = obs
        for w, b in hid:
            x = torch.tanh(x @ w.T + b)
        mu = (x @ wo.T + bo - ct) / ht
        if sde:
            var = x.detach() ** 2 @ torch.exp(2 * L) + SDE_EPS
            ls = 0.5 * torch.log(var)
        else:
            ls = ls_b.expand(ROWS, A)
        ls = ls.clamp(-20, 2)
        logp = (-0.5 * ((u - mu) / ls.exp()) ** 2 - ls - 0.5 * np.log(2 * np.pi)).sum(-1)
        rho = torch.exp(logp - logp_old)
        surr = torch.min(rho * a_std, torch.clamp(rho, 1 - CLIP, 1 + CLIP) * a_std)
        v = obs
        for i, (w, b) in enumerate(crit):
            v = v @ w.T + b
            if i + 1 < len(crit):
                v = torch.tanh(v)
        v = v[:, 0]
        loss = -surr.mean() - ENT * ls.sum(-1).mean() + VF * (0.5 * (v - ret) ** 2).mean()
        for o in opts:
            o.zero_grad()
        loss.backward()
        rhos.append(rho.detach().numpy().copy())
        if clip_mode == "joint":
            norms.append(float(torch.nn.utils.clip_grad_norm_([p for g in groups for p in g], max_norm)))
        elif clip_mode == "network":
            norms += [float(torch.nn.utils.clip_grad_norm_(g, max_norm)) for g in groups]
        for o in opts:
            o.step()
    with torch.no_grad():
        w3n, b3n = w3.clone(), b3.clone()
        w3n[:A] = wo / ht[:, None]
        b3n[:A] = (bo - ct) / ht
        if not sde:
            b3n[A:] = ls_b
        flat = []
        for w, b in hid + [(w3n, b3n)]:
            flat += [w.reshape(-1), b.reshape(-1)]
        actor_after = torch.cat(flat).numpy()
        critic_after = torch.cat([t.reshape(-1) for l in crit for t in l]).numpy()
        L_after = L.detach().reshape(-1).numpy() if sde else None
    return actor_after, critic_after, L_after, rhos, norms


def inputs_for(seed, env_units, sde):
    rng = np.random.default_rng(seed)
    asz, csz = [OBS] + HIDDEN + [2 * A], [OBS] + HIDDEN + [1]
    al, an = layers(asz)
    actor = rng.normal(0, 0.7, size=an)
    inp, _, w_off, b_off = al[-1]
    actor[w_off:w_off + A * inp] = rng.normal(0, 0.4, size=A * inp)
    actor[w_off + A * inp:b_off] = 0.0  # the log sigma head's weights: zero, as swarmrl keeps them
    actor[b_off + A:b_off + 2 * A] = rng.uniform(-0.9, -0.3, size=A)
    if env_units:
        # Mean biases near the normalised -c/h that swarmrl starts from.
        actor[b_off:b_off + A] = -((HIGH + LOW) / (HIGH - LOW)) + rng.uniform(-0.2, 0.2, A)
    _, cn = layers(csz)
    d = dict(
        actor=f32(actor),
        critic=f32(rng.normal(0, 0.6, size=cn)),
        obs=f32(rng.normal(0, 1, size=ROWS * OBS)),
        noise=f32(rng.normal(0, 1, size=ROWS * A)),
        adv=f32(rng.normal(0, 1.5, size=ROWS) + 0.3),
        ret=f32(rng.normal(-2, 3, size=ROWS)),
        value=f32(rng.normal(-2, 3, size=ROWS)),
    )
    if sde:
        d["sde_log_std"] = f32(rng.uniform(-1.2, 0.2, size=HIDDEN[-1] * A))
    # The old policy's heads near the current actor's on these observations.
    x = d["obs"].reshape(ROWS, OBS)
    for w, b in split(d["actor"], asz)[:-1]:
        x = np.tanh(x @ w.T + b)
    w3, b3 = split(d["actor"], asz)[-1]
    out = x @ w3.T + b3
    mu0 = out[:, :A] + rng.uniform(-0.15, 0.15, size=(ROWS, A))
    if sde:
        L = d["sde_log_std"].reshape(HIDDEN[-1], A)
        ls0 = 0.5 * np.log(x**2 @ np.exp(2 * L) + SDE_EPS)
    else:
        ls0 = out[:, A:]
    ls0 = ls0 + rng.uniform(-0.15, 0.15, size=(ROWS, A))
    d["heads"] = f32(np.concatenate([mu0, ls0], axis=1).reshape(-1))
    return d


def delta(after, before):
    return np.asarray(after) - np.asarray(before)


def rel_miss(got, want):
    """The largest error of `got` against `want` in the Rust test's measure, in tolerances."""
    scale = np.abs(want).max()
    return float((np.abs(got - want) / (RTOL * np.maximum(np.abs(want), 1e-2 * scale))).max())


CASES = {
    "joint_env_sde": ("joint", True, True),
    "joint_env": ("joint", True, False),
    "network_normalised": ("network", False, False),
}


def build(name):
    clip_mode, env_units, sde = CASES[name]
    for seed in range(1000, 1400):
        inp = inputs_for(seed, env_units, sde)
        actor, critic, L, rhos, norms = run(inp, clip_mode, env_units, sde)
        if min(norms) <= 1.5 * MAX_NORM:
            continue  # the clip must bind at every step, with room
        margin = min(np.abs(r - b).min() for r in rhos for b in (1 - CLIP, 1 + CLIP))
        if margin < MARGIN:
            continue
        a_std = inp["adv"] - inp["adv"].mean()
        clipped = ((rhos[-1] > 1 + CLIP) & (a_std > 0)) | ((rhos[-1] < 1 - CLIP) & (a_std < 0))
        if not (1 <= clipped.sum() <= ROWS - 6):
            continue
        want = np.concatenate([delta(actor, inp["actor"]), delta(critic, inp["critic"])]
                              + ([delta(L, inp["sde_log_std"])] if sde else []))
        slips = [
            ("network" if clip_mode == "joint" else "joint", env_units),
            (clip_mode, not env_units),
            ("none", env_units),
        ]
        ok = True
        for cm, eu in slips:
            a2, c2, L2, _, _ = run(inp, cm, eu, sde)
            got = np.concatenate([delta(a2, inp["actor"]), delta(c2, inp["critic"])]
                                 + ([delta(L2, inp["sde_log_std"])] if sde else []))
            if rel_miss(got, want) < 100:
                ok = False
        if not ok:
            continue
        return dict(
            config=dict(obs_dim=OBS, act_dim=A, hidden=HIDDEN, envs=6, rollout=3, epochs=EPOCHS,
                        minibatches=1, clip=CLIP, ent_coef=ENT, vf_coef=VF, lr=LR,
                        max_grad_norm=MAX_NORM, grad_clip=clip_mode,
                        mean_units="env" if env_units else "normalised", use_sde=sde,
                        low=LOW.tolist(), high=HIGH.tolist(), data_seed=seed),
            inputs={k: v.tolist() for k, v in inp.items()},
            expected=dict(actor=actor.tolist(), critic=critic.tolist(),
                          **({"sde_log_std": L.tolist()} if sde else {}),
                          clip_norms=norms),
        )
    raise SystemExit(f"{name}: no data seed passes the checks")


emit({name: build(name) for name in CASES}, "tests/fixtures/ppo_update_oracle.json")
