"""PyTorch side of tests/train_export.rs: swarmrl's safetensors files must load as the
state dict of an nn.Sequential, and files PyTorch writes must read back in swarmrl.

    python safetensors_torch.py check FILE EXPECTED_JSON   load FILE into an MLP, compare
    python safetensors_torch.py write FILE                 write a known MLP for Rust to read

The MLP is Linear(3, 4) -> Tanh -> Linear(4, 2), named as nn.Sequential names it (0.weight of
shape [out, in], 0.bias, 2.weight, 2.bias). EXPECTED_JSON holds the input batch, the output
the Rust side computed and the metadata it wrote.
"""

import json
import sys

import torch
from safetensors import safe_open
from safetensors.torch import load_file, save_file


def mlp():
    return torch.nn.Sequential(torch.nn.Linear(3, 4), torch.nn.Tanh(), torch.nn.Linear(4, 2))


def check(path, expected_path):
    with open(expected_path) as f:
        expected = json.load(f)
    model = mlp()
    state = load_file(path)
    model.load_state_dict(state, strict=True)  # names and shapes must match exactly
    for name, tensor in state.items():
        assert tensor.dtype == torch.float32, (name, tensor.dtype)
        want = torch.tensor(expected["tensors"][name], dtype=torch.float32).reshape(tensor.shape)
        assert torch.equal(tensor, want), (name, tensor, want)
    x = torch.tensor(expected["input"], dtype=torch.float32)
    with torch.no_grad():
        y = model(x)
    want = torch.tensor(expected["output"], dtype=torch.float32)
    assert torch.allclose(y, want, rtol=1e-5, atol=1e-6), (y, want)
    with safe_open(path, framework="pt") as f:
        assert f.metadata() == expected["metadata"], (f.metadata(), expected["metadata"])
    print("ok")


def write(path):
    model = mlp()
    with torch.no_grad():
        for i, p in enumerate(model.parameters()):
            n = p.numel()
            p.copy_((torch.arange(n, dtype=torch.float32) * 0.25 - i).reshape(p.shape))
    save_file(model.state_dict(), path, metadata={"writer": "torch", "layers": "3-4-2"})
    print("ok")


if __name__ == "__main__":
    if sys.argv[1] == "check":
        check(sys.argv[2], sys.argv[3])
    elif sys.argv[1] == "write":
        write(sys.argv[2])
    else:
        sys.exit(f"unknown mode {sys.argv[1]!r}")
