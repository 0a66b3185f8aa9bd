"""PyTorch-autograd oracle for tests/sde.rs: SAC's gSDE policy on fixed weights, as
Stable-Baselines3's SAC builds it with use_sde (StateDependentNoiseDistribution with
squash_output, full_std, no expln, epsilon 1e-6, features detached): the exploring action, its
log-probability, and the gradients of an actor loss with respect to mu and the log sigma matrix L,
written as tests/fixtures/sac_sde_oracle.json. The Rust test reads only that JSON, so CI needs no
torch; its ignored twin reruns this script and checks the file is what it prints.

    python tests/py/gen_sac_sde_oracle.py        # writes tests/fixtures/sac_sde_oracle.json
    python tests/py/gen_sac_sde_oracle.py -      # prints it instead

Independent of swarmrl: the noise is eps = f @ (exp(L) * Z) with one Z for the whole batch (SAC's
reset_noise before a gradient step), u = mu + eps, a = tanh(u), and log pi =
Normal(mu, sqrt(f^2 @ exp(L)^2 + eps)).log_prob(u).sum() - sum log(1 - tanh(u)^2), the last term
as 2 (log 2 - u - softplus(-2u)) (exact where SB3 adds 1e-6). The loss is SAC's actor loss
(Haarnoja et al. 2018, eq. 7 and 11) with the critic replaced by a fixed linear Q = sum c * a:
J = mean(alpha log pi - sum c a). The features are ReLU outputs (SAC's hidden activation), some
exactly zero, and carry no gradient. The inputs are f32 values stored as the float64 that
equals them; everything else is torch in float64.
"""

import numpy as np
import torch

from fixture_io import emit

torch.set_default_dtype(torch.float64)
EPS = 1e-6
ROWS, LATENT, A = 11, 7, 3
ALPHA = 0.37


def f32(x):
    return np.asarray(x, dtype=np.float32).astype(np.float64)


def case(seed):
    rng = np.random.default_rng(seed)
    f = f32(np.maximum(rng.normal(0.3, 1.0, size=(ROWS, LATENT)), 0.0))
    log_std = f32(rng.uniform(-1.5, 0.2, size=(LATENT, A)))
    mu = f32(rng.uniform(-1.2, 1.2, size=(ROWS, A)))
    z = f32(rng.normal(size=(LATENT, A)))
    c = f32(rng.uniform(-2.0, 2.0, size=(ROWS, A)))
    ft = torch.tensor(f)  # detached: learn_features = False
    L = torch.tensor(log_std, requires_grad=True)
    m = torch.tensor(mu, requires_grad=True)
    theta = torch.exp(L) * torch.tensor(z)
    noise = ft @ theta
    u = m + noise
    a = torch.tanh(u)
    sigma = torch.sqrt(ft**2 @ torch.exp(L) ** 2 + EPS)
    log1m_tanh_sq = 2.0 * (np.log(2.0) - u - torch.nn.functional.softplus(-2.0 * u))
    logp = torch.distributions.Normal(m, sigma).log_prob(u).sum(-1) - log1m_tanh_sq.sum(-1)
    loss = (ALPHA * logp - (torch.tensor(c) * a).sum(-1)).mean()
    loss.backward()
    s = sigma.detach().numpy()
    if s.max() > np.exp(2) * 0.9 or s.min() < 1e-2 or np.abs(u.detach().numpy()).max() > 4:
        return None
    return {
        "rows": ROWS, "latent": LATENT, "dim": A, "alpha": ALPHA, "eps": EPS,
        "features": f.ravel().tolist(), "log_std": log_std.ravel().tolist(),
        "mu": mu.ravel().tolist(), "z": z.ravel().tolist(), "q_weights": c.ravel().tolist(),
        "want_log_sigma": torch.log(sigma).detach().numpy().ravel().tolist(),
        "want_action": a.detach().numpy().ravel().tolist(),
        "want_xi": (noise / sigma).detach().numpy().ravel().tolist(),
        "want_logp": logp.detach().numpy().tolist(),
        "want_loss": loss.item(),
        "want_grad_mu": m.grad.numpy().ravel().tolist(),
        "want_grad_log_std": L.grad.numpy().ravel().tolist(),
    }


for seed in range(1000):
    c = case(seed)
    if c is not None:
        c["data_seed"] = seed
        break
emit(c, "tests/fixtures/sac_sde_oracle.json", f" (data seed {seed})")
