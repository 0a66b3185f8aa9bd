#!/usr/bin/env bash
# Runs on a GPU machine that has no Rust toolchain and no network, from binaries built on a CPU
# machine. First checks the GPU against the CPU backend (the op, MLP, algorithm and env parity
# suites, with --include-ignored so that the GPU tests run and a missing adapter fails), then
# prints the benchmark table. Budget: under 5 minutes.
#
# On the build machine:
#   cargo test --release --no-run --locked && cargo bench --no-run --locked
#   scripts/gpu-bench.sh --collect        # strips the binaries into gpu-bin.tar.gz (ignored by git)
# The binaries come to about 100 MB as built and 33 MB stripped and gzipped; what a device call
# carries is limited to 64 MiB. On the GPU machine, from the repository root (carry
# gpu-bin.tar.gz and, if the machine lacks a Vulkan loader, the .gl/ packages described in the
# device notes):
#   scripts/gpu-bench.sh
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=gpu-bin
if [ "${1:-}" = --collect ]; then
  rm -rf "$BIN" && mkdir -p "$BIN"
  for name in backend_ops mlp algo_correctness algo_oracle env_pendulum_gpu sim_gpu ppo offpolicy_resident shaders envs robots_gpu critic_update sac_update; do
    f=$(ls -t target/release/deps/${name}-* 2>/dev/null | grep -v '\.d$' | head -1)
    [ -n "$f" ] || { echo "missing $name: build first (see the header)"; exit 1; }
    cp "$f" "$BIN/$name"
  done
  cp target/release/swarmrl "$BIN/"
  # Symbols only: the release profile builds without debug info, and nothing here reads a trace.
  command -v strip >/dev/null && strip "$BIN"/*
  tar czf "$BIN.tar.gz" "$BIN"
  du -sh "$BIN" "$BIN.tar.gz"
  exit 0
fi
if [ ! -d "$BIN" ] && [ -f "$BIN.tar.gz" ]; then
  tar xzf "$BIN.tar.gz"
fi
[ -x "$BIN/swarmrl" ] || { echo "no $BIN/: run scripts/gpu-bench.sh --collect on the build machine and carry $BIN.tar.gz"; exit 1; }
if [ -d .gl ] && ! ldconfig -p | grep -q libvulkan; then
  for f in .gl/*.deb; do dpkg -x "$f" /; done
  ldconfig
fi
[ -f /usr/local/nvidia/share/vulkan/icd.d/nvidia_icd.json ] && export VK_DRIVER_FILES=/usr/local/nvidia/share/vulkan/icd.d/nvidia_icd.json
echo "== GPU against CPU =="
for t in backend_ops mlp algo_correctness algo_oracle env_pendulum_gpu sim_gpu offpolicy_resident; do
  # Test binaries look for fixtures relative to the crate root, which is the current directory.
  timeout 120 "$BIN/$t" --include-ignored --test-threads 4 2>&1 | grep -E "^test result|FAILED|panicked" || true
done
for t in ppo_gpu_and_cpu_agree ppo_on_the_resident_pendulum; do
  timeout 120 "$BIN/ppo" "$t" --include-ignored 2>&1 | grep -E "^test result|FAILED|panicked" || true
done
echo "== PPO, pendulum, 4096 envs x 16 steps, 1M env steps: resident on the GPU, then the CPU backend =="
for d in gpu cpu; do
  s=$(date +%s.%N)
  timeout 150 "$BIN/swarmrl" ppo --env pendulum --envs 4096 --steps 1048576 --seed 0 --device $d \
    --set run.log_interval=1048576 --out "/tmp/ppo-$d" --force >/dev/null 2>"/tmp/ppo-$d.err" \
    || { echo "ppo --device $d failed:"; tail -3 "/tmp/ppo-$d.err"; }
  e=$(date +%s.%N)
  awk -v s="$s" -v e="$e" -v d="$d" 'BEGIN { printf "ppo %s: %.1f s, %.0f env-steps/s\n", d, e - s, 1048576 / (e - s) }'
done
echo "== the resident robots alone: env steps of physics, reward and reset on the GPU =="
timeout 60 "$BIN/robots_gpu" 1024 4096 16384 2>/dev/null || true
echo "== PPO end to end on the resident robots (rollout and update on the GPU) =="
for env in cheetah ant; do
  for n in 1024 4096 16384; do
    steps=$((n * 16 * 12))
    s=$(date +%s.%N)
    timeout 60 "$BIN/swarmrl" ppo --env $env --envs $n --steps $steps --seed 0 --device gpu \
      --set run.log_interval=$steps --set run.eval_episodes=1 --out "/tmp/ppo-$env-$n" --force \
      >/dev/null 2>"/tmp/ppo-$env-$n.err" || { echo "ppo $env $n failed:"; tail -3 "/tmp/ppo-$env-$n.err"; }
    e=$(date +%s.%N)
    awk -v s="$s" -v e="$e" -v env="$env" -v n="$n" -v st="$steps" \
      'BEGIN { printf "ppo %s x%d: %.1f s for %d env steps, %.0f env-steps/s (start-up and evaluation included)\n", env, n, e - s, st, st / (e - s) }'
  done
done
echo "== PPO on the resident ant with every parameter randomised (preset default: noise and latency on the device) =="
n=4096; steps=$((n * 16 * 12))
s=$(date +%s.%N)
timeout 60 "$BIN/swarmrl" ppo --env ant --envs $n --steps $steps --seed 0 --device gpu \
  --set run.env_preset=default --set run.log_interval=$steps --set run.eval_episodes=1 \
  --out /tmp/ppo-ant-dr --force >/dev/null 2>/tmp/ppo-ant-dr.err || { echo "ppo ant dr failed:"; tail -3 /tmp/ppo-ant-dr.err; }
e=$(date +%s.%N)
awk -v s="$s" -v e="$e" -v st="$steps" \
  'BEGIN { printf "ppo ant x4096 randomised: %.1f s, %.0f env-steps/s\n", e - s, st / (e - s) }'
echo "== TD3 and SAC on the resident robots, FastTD3-style (batch 8192, 2 updates per vector step) =="
for algo in td3 sac; do
  for n in 1024 4096; do
    steps=$((n * 200))
    s=$(date +%s.%N)
    timeout 60 "$BIN/swarmrl" train --algo $algo --env ant --envs $n --steps $steps --seed 0 --device gpu \
      --set $algo.batch_size=8192 --set $algo.learning_starts=$((n * 10)) --set $algo.utd=$(awk -v n=$n 'BEGIN { print 2 / n }') \
      --set $algo.buffer_size=$((n * 100)) --set run.log_interval=$steps --set run.eval_episodes=1 \
      --set run.checkpoint_every=0 --out "/tmp/$algo-ant-$n" --force >/dev/null 2>"/tmp/$algo-ant-$n.err" \
      || { echo "$algo ant $n failed:"; tail -3 "/tmp/$algo-ant-$n.err"; }
    e=$(date +%s.%N)
    awk -v s="$s" -v e="$e" -v a="$algo" -v n="$n" -v st="$steps" \
      'BEGIN { printf "%s ant x%d: %.1f s for %d env steps, %.0f env-steps/s (start-up and evaluation included)\n", a, n, e - s, st, st / (e - s) }'
  done
done
echo "== benchmarks =="
timeout 150 "$BIN/shaders" 2>/dev/null
timeout 60 "$BIN/envs" 2>/dev/null | grep -Ei "gpu|num_envs|---" || true
