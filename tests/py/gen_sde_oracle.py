"""PyTorch-autograd oracle for tests/sde.rs: gSDE's log sigma, exploring action, log-probability,
entropy and PPO-loss gradients on fixed weights, as Stable-Baselines3's
StateDependentNoiseDistribution defines them (full_std, no expln, epsilon 1e-6, features
detached), written as tests/fixtures/sde_oracle.json. The Rust test reads only that JSON, so CI
needs no torch; its ignored twin reruns this script and checks the file is what it prints.

    python tests/py/gen_sde_oracle.py            # writes tests/fixtures/sde_oracle.json
    python tests/py/gen_sde_oracle.py -          # prints it instead

Independent of swarmrl: the distribution is torch.distributions.Normal with
sigma = sqrt(f^2 @ exp(L)^2 + eps), as SB3 builds it; log pi, the entropy, PPO's clipped loss
(Schulman et al. 2017, eq. 7) and every gradient come from torch in float64. The inputs are
f32 values stored as the float64 that equals them. Rows are chosen on both sides of the clip,
and no ratio is within MARGIN of a clip bound, so f32 rounding cannot flip a branch.
"""

import numpy as np
import torch

from fixture_io import emit

torch.set_default_dtype(torch.float64)
EPS = 1e-6
CLIP, ENT = 0.2, 0.3
ROWS, LATENT, A = 13, 6, 2
MARGIN = 1e-3


def f32(x):
    return np.asarray(x, dtype=np.float32).astype(np.float64)


def case(seed):
    rng = np.random.default_rng(seed)
    f = f32(np.tanh(rng.normal(size=(ROWS, LATENT))))  # tanh features, as the MLP's last layer
    log_std = f32(rng.uniform(-1.5, 0.3, size=(LATENT, A)))
    log_std_old = f32(log_std + rng.uniform(-0.2, 0.2, size=(LATENT, A)))
    mu_old = f32(rng.uniform(-0.8, 0.8, size=(ROWS, A)))
    mu = f32(mu_old + rng.uniform(-0.3, 0.3, size=(ROWS, A)))
    z = f32(rng.normal(size=(ROWS, LATENT, A)))
    adv = f32(rng.uniform(-2, 2, size=ROWS))
    ft = torch.tensor(f)
    # The exploring action at the old parameters: eps = f . (e^L0 * Z), u = mu0 + eps.
    theta = torch.exp(torch.tensor(log_std_old)) * torch.tensor(z)
    noise = torch.bmm(ft.unsqueeze(1), theta).squeeze(1)
    u = torch.tensor(mu_old) + noise
    sigma_old = torch.sqrt(ft**2 @ torch.exp(torch.tensor(log_std_old)) ** 2 + EPS)
    logp_old = torch.distributions.Normal(torch.tensor(mu_old), sigma_old).log_prob(u).sum(-1)
    # The update's loss at the current parameters, by autograd.
    L = torch.tensor(log_std, requires_grad=True)
    m = torch.tensor(mu, requires_grad=True)
    sigma = torch.sqrt(ft**2 @ torch.exp(L) ** 2 + EPS)
    dist = torch.distributions.Normal(m, sigma)
    logp = dist.log_prob(u).sum(-1)
    entropy = dist.entropy().sum(-1)
    ratio = torch.exp(logp - logp_old)
    at = torch.tensor(adv)
    per_row = -torch.min(ratio * at, torch.clamp(ratio, 1 - CLIP, 1 + CLIP) * at)
    loss = per_row.mean() - ENT * entropy.mean()
    loss.backward()
    r = ratio.detach().numpy()
    if np.min(np.abs(np.abs(r - 1) - CLIP)) < MARGIN:
        return None
    clipped = (np.abs(r - 1) > CLIP) & (np.sign(r - 1) == np.sign(adv))
    if clipped.all() or not clipped.any() or sigma_old.max() > np.exp(2) * 0.9:
        return None
    return {
        "rows": ROWS, "latent": LATENT, "dim": A, "clip": CLIP, "ent_coef": ENT, "eps": EPS,
        "features": f.ravel().tolist(), "log_std": log_std.ravel().tolist(),
        "log_std_old": log_std_old.ravel().tolist(), "mu": mu.ravel().tolist(),
        "mu_old": mu_old.ravel().tolist(), "z": z.ravel().tolist(), "adv": adv.tolist(),
        "want_log_sigma": torch.log(sigma).detach().numpy().ravel().tolist(),
        "want_log_sigma_old": torch.log(sigma_old).numpy().ravel().tolist(),
        "want_action": torch.tanh(u).numpy().ravel().tolist(),
        "want_xi": (noise / sigma_old).numpy().ravel().tolist(),
        "want_logp": logp.detach().numpy().tolist(),
        "want_entropy": entropy.detach().numpy().tolist(),
        "want_loss_rows": per_row.detach().numpy().tolist(),
        "want_grad_log_std": L.grad.numpy().ravel().tolist(),
        "want_grad_mu": m.grad.numpy().ravel().tolist(),
        "clipped_rows": int(clipped.sum()),
    }


for seed in range(1000):
    c = case(seed)
    if c is not None:
        c["data_seed"] = seed
        break
emit(c, "tests/fixtures/sde_oracle.json", f" (data seed {seed})")
