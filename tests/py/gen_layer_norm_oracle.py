"""PyTorch-autograd oracle for the LayerNorm MLP of tests/mlp.rs: the forward output, dL/dx and
every parameter gradient (LayerNorm's gamma and beta included) of
nn.Sequential(Linear, LayerNorm, act, Linear, LayerNorm, act, Linear[, out_act]) on fixed random
weights, for L = sum(c * net(x)) with a fixed random c, written as
tests/fixtures/layer_norm_oracle.json. The Rust test reads only that JSON, so CI needs no torch;
its ignored twin reruns this script and checks the file is what it prints.

    python tests/py/gen_layer_norm_oracle.py     # writes tests/fixtures/layer_norm_oracle.json
    python tests/py/gen_layer_norm_oracle.py -   # prints it instead

Independent of swarmrl: the network is torch.nn's Linear and LayerNorm (eps 1e-5, biased
variance) in float64, the gradients torch's autograd. Parameters are listed in the order and
under the names of the Sequential's named_parameters(), which is the flat layout swarmrl
promises. The inputs and parameters are f32 values stored as the float64 that equals them;
gamma and beta are drawn away from their initial 1 and 0 so that both enter the result. For a
ReLU net, no normalised pre-activation lies within MARGIN of the kink, so f32 rounding cannot
flip a unit on or off.
"""

import numpy as np
import torch
from torch import nn

from fixture_io import emit

torch.set_default_dtype(torch.float64)
SIZES = [5, 7, 6, 3]
BATCH = 9
MARGIN = 1e-3
ACTS = {"relu": nn.ReLU, "tanh": nn.Tanh}


def f32(x):
    return np.asarray(x, dtype=np.float32).astype(np.float64)


def build(hidden, output):
    mods = []
    for l in range(len(SIZES) - 1):
        mods.append(nn.Linear(SIZES[l], SIZES[l + 1]))
        if l + 2 < len(SIZES):
            mods += [nn.LayerNorm(SIZES[l + 1]), ACTS[hidden]()]
    if output != "identity":
        mods.append(ACTS[output]())
    return nn.Sequential(*mods)


def case(hidden, output, seed):
    rng = np.random.default_rng(seed)
    net = build(hidden, output)
    with torch.no_grad():
        for m in net:
            if isinstance(m, nn.Linear):
                bound = 1 / np.sqrt(m.in_features)
                m.weight.copy_(torch.tensor(f32(rng.uniform(-bound, bound, m.weight.shape))))
                m.bias.copy_(torch.tensor(f32(rng.uniform(-bound, bound, m.bias.shape))))
            elif isinstance(m, nn.LayerNorm):
                m.weight.copy_(torch.tensor(f32(rng.uniform(0.5, 1.5, m.weight.shape))))
                m.bias.copy_(torch.tensor(f32(rng.uniform(-0.5, 0.5, m.bias.shape))))
    x = torch.tensor(f32(rng.normal(size=(BATCH, SIZES[0]))), requires_grad=True)
    c = torch.tensor(f32(rng.uniform(-1, 1, size=(BATCH, SIZES[-1]))))
    # The normalised pre-activations, gamma * x_hat + beta, for the margin check.
    normed = []
    hooks = [m.register_forward_hook(lambda _m, _i, o: normed.append(o.detach()))
             for m in net if isinstance(m, nn.LayerNorm)]
    y = net(x)
    for h in hooks:
        h.remove()
    if hidden == "relu" and min(float(t.abs().min()) for t in normed) < MARGIN:
        return None
    (y * c).sum().backward()
    named = list(net.named_parameters())
    return {
        "hidden": hidden,
        "output": output,
        "sizes": SIZES,
        "batch": BATCH,
        "eps": net[1].eps,
        "data_seed": seed,
        "x": x.detach().numpy().ravel().tolist(),
        "out_grad": c.numpy().ravel().tolist(),
        "params": [[n, list(p.shape), p.detach().numpy().ravel().tolist()] for n, p in named],
        "want_output": y.detach().numpy().ravel().tolist(),
        "want_dx": x.grad.numpy().ravel().tolist(),
        "want_grads": [[n, list(p.shape), p.grad.numpy().ravel().tolist()] for n, p in named],
    }


def first_case(hidden, output):
    for seed in range(1000):
        c = case(hidden, output, seed)
        if c is not None:
            return c
    raise SystemExit(f"no seed keeps the {hidden} net's units {MARGIN} away from the kink")


cases = [first_case("relu", "identity"), first_case("tanh", "tanh")]
emit({"cases": cases}, "tests/fixtures/layer_norm_oracle.json",
     " (data seeds " + ", ".join(str(c["data_seed"]) for c in cases) + ")")
