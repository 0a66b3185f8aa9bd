#!/usr/bin/env bash
# Builds the Python venv the peer scripts in this folder and the side-by-side benchmarks run in,
# and prints its path: ${PEER_VENV:-<repo>/target/peer-venv}. A venv that already imports the
# whole stack is reused as it is.
#   PY="$(bash benches/peers/setup.sh)/bin/python"
# PyTorch comes from PyPI: its Linux x86_64 wheel runs on the CPU, but imports only with its CUDA
# runtime wheels beside it, so they come too (about 5 GiB in all). Versions are pinned where a
# figure in the README depends on them.
set -euo pipefail
repo="$(cd "$(dirname "$0")/../.." && pwd)"
V=${PEER_VENV:-$repo/target/peer-venv}
if [ -x "$V/bin/python" ] && "$V/bin/python" -c \
    "import torch, gymnasium, stable_baselines3, mujoco, safetensors" 2>/dev/null; then
  echo "$V"
  exit 0
fi
python3 -m venv "$V" >&2
"$V/bin/pip" install -q torch==2.15.0 numpy \
  gymnasium==1.4.0 stable-baselines3==2.9.2 mujoco imageio pandas matplotlib cloudpickle \
  safetensors onnxruntime onnx tensorboard >&2
echo "$V"
