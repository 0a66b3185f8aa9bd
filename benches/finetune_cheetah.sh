#!/usr/bin/env bash
# The fine-tune stage on the native cheetah: PPO pretrained on the nominal robot and over
# randomised physics (preset `default`, ±30% mass, friction 0.6–1.2, extra damping, ±25% gain,
# observation noise, 0–1 step latency), then, on the `shifted` cheetah ("the real robot"), SAC
# from scratch against SAC fine-tuned from the randomised PPO with the robot's recipe
# (configs/cheetah_finetune.toml), for STEPS real steps, each scored deterministically on 20
# episodes every 2500 real steps.
#   bash benches/finetune_cheetah.sh [SEEDS] [STEPS] [OUT]   (defaults "1 2 3", 50000, runs/finetune-cheetah)
# VARIANTS (comma-separated) adds fine-tunes. anchored_recipe is the recipe before the wide sim
# data and the conservative critics: the actor at 3e-4 and one update per real step, a
# behaviour-cloning anchor β₀ = 100 over 20000 actor updates, 20000 sim steps with 8 of the 16
# sim envs acting uniformly, 10000 critic updates on them, no action noise and no conservative
# term. Every other variant changes anchored_recipe, each setting what it changes explicitly:
# anchor50k_sim (the anchor over 50000 actor updates and half of every batch from the sim
# data), anchor20k (the same with the anchor over 20000), no_anchor (no anchor, half sim
# batches) and no_anchor_real (no anchor, real batches), each for STEPS real steps; and for
# 20000 real steps, with half sim batches: alpha005 (α from 0.05, anchor over 50000),
# fast_decay (anchor over 20000), and with that faster decay fast_decay_utd2 (two updates per
# real step) and fast_decay_redq5 (five critics, REDQ's random pair in every target); redq5 is
# anchor50k_sim with five critics for STEPS real steps; slow_actor (no anchor, the actor's lr
# 3e-5 against the critics' 3e-4) and slow_actor_utd2 and slow_actor_utd4 (the same with two
# and four updates per real step), and slow_actor_utd2_w10k (two updates per real step over
# 10000 critic-only updates, the same 5000 real steps as anchored_recipe's warm-up), and
# slow_actor_utd2_anchor10k (the slow actor at two updates per real step with the anchor over
# 10000 actor updates), for STEPS real steps. For STEPS real steps too: anchor10k,
# target_entropy_X, fixed_alpha_X and bc_decay_X are anchored_recipe with the anchor over 10000
# actor updates, with SAC's target entropy at X per action dimension (SAC's is −1, e.g.
# target_entropy_-0.5), with α held at X, not tuned (sac.autotune = false, e.g.
# fixed_alpha_0.001), and with the anchor over X actor updates (e.g. bc_decay_50000);
# slow_actor_utd2_alpha0.2 is slow_actor_utd2 with α from 0.2, actor_lr1e-5_utd2 the same with
# the actor at 1e-5, and slow_actor_utd2_bc10_100k the same with an anchor of β₀ = 10 over
# 100000 actor updates; noise_X is anchored_recipe with Gaussian noise of std X on the
# fine-tuned agent's real and simulated actions (finetune.action_noise and
# finetune.sim_action_noise), and slow_actor_utd2_noise_X the same on slow_actor_utd2;
# slow_actor_utd2_cql_X is slow_actor_utd2 with the conservative critic term at weight X
# (finetune.cql_weight), and slow_actor_utd2_bc10_100k_cql_X the same on
# slow_actor_utd2_bc10_100k; wide_sim is slow_actor_utd2 with ten times the sim data (200000
# steps, every sim env acting with the policy), noise of std 0.2 on the real and simulated
# actions, and 50000 critic updates on the sim data, and wide_sim_cql_X the same with the
# conservative term at weight X (wide_sim_cql_5 is the recipe before the calibration: the
# conservative recipe); and real_noise_0 is the conservative recipe with no noise on the real
# steps (the sim data keep theirs), cql_decay_X the same with the conservative weight falling
# to 0 over X actor updates (finetune.cql_decay), and calibrated the same with the term's
# push-down calibrated against the real rows' returns to go (finetune.cql_calibrate, Cal-QL);
# calibrated_decay_X, _cql_X,
# _actor_lr_X, _utd_X, _warmup_X, _end_X, _after_X, _cw_X, _te_X and _avg_X after it (any of
# them) set the weight's decay over X actor updates, the weight, the actor's lr, the updates per
# real step, the actor updates over which its lr rises from 0, the weight the decay ends at, the
# actor updates before the calibration applies, the critic-only updates on the real data before
# the actor moves (finetune.critic_warmup), SAC's target entropy per action dimension
# (finetune.target_entropy_per_dim) and the Polyak rate of the deployed average of the actor
# (finetune.actor_average), e.g. calibrated_cql_1_actor_lr_1e-4. The recipe is
# calibrated_cql_5_decay_10000_end_1_after_10000_actor_lr_1e-4_warmup_10000_avg_1e-4; every
# variant but _avg_X deploys the actor itself, not its average.
# LAST_ACTIONS=k has every policy observe its last k sent actions (randomize.obs_last_actions):
# the PPO runs train with them, and the fine-tune and SAC from scratch on the shifted cheetah
# inherit them from the pretrained policy. 1, the recipe's, unless set; 0 reruns the
# benchmark as it was before the observation carried the last action.
# PPO at benches/ppo_locomotion.sh's settings (64 envs × 32 steps, [128, 128] tanh), PPO_STEPS
# env steps (5M unless set; the recipe is measured from 1M- and 5M-step policies);
# PPO_HIDDEN sets its hidden layers (the fine-tuned actor inherits them), e.g. [256,256], the
# width of SAC's actor from scratch.
# SAC from scratch at its defaults (lr 3e-4, 5000 uniform warm-up steps). SCRATCH_FROM=DIR
# takes it from an earlier run of this script in DIR instead of training it again: it depends on
# the pretrained policy only through its observation (the last actions it observes), so another
# PPO_STEPS or PPO_HIDDEN does not change it. Each run takes one
# core (RAYON_NUM_THREADS=1), so two seeds can run side by side on two cores.
set -euo pipefail
cd "$(dirname "$0")/.."
seeds=${1:-1 2 3}
steps=${2:-50000}
out=${3:-runs/finetune-cheetah}
variants=${VARIANTS:-}
last_actions=${LAST_ACTIONS:-1}
ppo_steps=${PPO_STEPS:-5000000}
ppo_hidden=${PPO_HIDDEN:-[128,128]}
[ -n "${SWARMRL_BIN:-}" ] || cargo build --release --quiet
BIN=${SWARMRL_BIN:-target/release/swarmrl}
export RAYON_NUM_THREADS=${RAYON_NUM_THREADS:-1}
mkdir -p "$out"
for seed in $seeds; do
  d="$out/seed$seed"
  mkdir -p "$d"
  for preset in none default; do
    [ -f "$d/ppo_$preset/eval.json" ] || "$BIN" ppo --env cheetah --envs 64 --steps "$ppo_steps" \
      --seed "$seed" --device cpu --force --out "$d/ppo_$preset" \
      --set ppo.rollout=32 --set ppo.epochs=5 --set ppo.minibatches=4 --set ppo.hidden="$ppo_hidden" \
      --set ppo.gamma=0.99 --set ppo.lr=3e-4 --set run.log_interval=20480 --set run.eval_episodes=5 \
      --set run.checkpoint_every=0 --set run.env_preset=$preset \
      --set randomize.obs_last_actions="$last_actions" >"$d/ppo_$preset.log" 2>&1
  done
  # The evaluation seed of the fine-tune's own zero-shot number (env::eval_seed).
  es=$(( seed ^ 0x5eede7a100000000 ))
  "$BIN" eval --run "$d/ppo_none" --preset shifted --episodes 20 --seed "$es" >"$d/zero_shot_nominal.json"
  ft() { local name=$1 n=$2; shift 2
    [ -f "$d/$name/comparison.json" ] || "$BIN" finetune --from "$d/ppo_default" --seed "$seed" \
      --steps "$n" --device cpu --out "$d/$name" --force --config configs/cheetah_finetune.toml \
      --set run.eval_episodes=20 --set run.log_interval=5000 --set run.checkpoint_every=0 \
      "$@" >"$d/$name.log" 2>&1; }
  # The variants below change anchored_recipe, whose settings these pin over the recipe's.
  anchored="--set finetune.actor_lr=3e-4 --set finetune.utd=1 --set finetune.bc_weight=100
    --set finetune.bc_decay=20000 --set finetune.sim_steps=20000 --set finetune.sim_random_envs=8
    --set finetune.critic_pretrain=10000 --set finetune.action_noise=0
    --set finetune.sim_action_noise=0 --set finetune.cql_weight=0 --set finetune.cql_decay=0
    --set finetune.cql_weight_end=0 --set finetune.cql_calibrate=false
    --set finetune.cql_calibrate_after=0 --set finetune.actor_lr_warmup=0
    --set finetune.actor_average=0"
  fta() { local name=$1 n=$2; shift 2; ft "$name" "$n" $anchored "$@"; }
  # The recipe before the calibration (wide_sim_cql_5's settings): the conservative term held
  # at 5, uncalibrated, and the actor at 3e-5 from its first update. real_noise_0, cql_decay_X
  # and the calibrated variants change it.
  conservative="--set finetune.actor_lr=3e-5 --set finetune.actor_lr_warmup=0
    --set finetune.cql_weight=5 --set finetune.cql_decay=0 --set finetune.cql_weight_end=0
    --set finetune.cql_calibrate=false --set finetune.cql_calibrate_after=0
    --set finetune.actor_average=0"
  ftc() { local name=$1 n=$2; shift 2; ft "$name" "$n" $conservative "$@"; }
  if [ -n "${SCRATCH_FROM:-}" ]; then
    ft recipe "$steps" --set finetune.scratch=false
  else
    ft recipe "$steps"
  fi
  # calibrated[_cql_X][_decay_X][_end_X][_after_X][_actor_lr_X][_utd_X][_warmup_X][_cw_X][_te_X]
  # [_avg_X]: the conservative recipe, calibrated, with those settings changed
  # (finetune.cql_weight, cql_decay, cql_weight_end, cql_calibrate_after, actor_lr, utd,
  # actor_lr_warmup, critic_warmup, target_entropy_per_dim, actor_average).
  calibrated() { local v=$1 rest=${1#calibrated} key x val
    local sets=(--set finetune.scratch=false --set finetune.cql_calibrate=true)
    while [ -n "$rest" ]; do
      case $rest in
        _decay_*) key=cql_decay; x=${rest#_decay_} ;;
        _cql_*) key=cql_weight; x=${rest#_cql_} ;;
        _actor_lr_*) key=actor_lr; x=${rest#_actor_lr_} ;;
        _utd_*) key=utd; x=${rest#_utd_} ;;
        _warmup_*) key=actor_lr_warmup; x=${rest#_warmup_} ;;
        _end_*) key=cql_weight_end; x=${rest#_end_} ;;
        _after_*) key=cql_calibrate_after; x=${rest#_after_} ;;
        _cw_*) key=critic_warmup; x=${rest#_cw_} ;;
        _te_*) key=target_entropy_per_dim; x=${rest#_te_} ;;
        _avg_*) key=actor_average; x=${rest#_avg_} ;;
        *) echo "unknown variant '$v'" >&2; exit 2 ;;
      esac
      val=${x%%_[a-z]*}; rest=${x#"$val"}
      sets+=(--set "finetune.$key=$val")
    done
    ftc "$v" "$steps" "${sets[@]}"; }
  # The anchor's length and the sim data's share of each batch that the variants name.
  sim50k="--set finetune.bc_decay=50000 --set finetune.sim_fraction=0.5"
  sim20k="--set finetune.bc_decay=20000 --set finetune.sim_fraction=0.5"
  for v in ${variants//,/ }; do
    case $v in
      anchored_recipe) fta anchored_recipe "$steps" --set finetune.scratch=false ;;
      anchor50k_sim) fta anchor50k_sim "$steps" --set finetune.scratch=false $sim50k ;;
      anchor20k) fta anchor20k "$steps" --set finetune.scratch=false $sim20k ;;
      no_anchor) fta no_anchor "$steps" --set finetune.scratch=false --set finetune.bc_weight=0 \
        --set finetune.sim_fraction=0.5 ;;
      no_anchor_real) fta no_anchor_real "$steps" --set finetune.scratch=false \
        --set finetune.bc_weight=0 ;;
      alpha005) fta alpha005 20000 --set finetune.scratch=false --set finetune.init_alpha=0.05 $sim50k ;;
      fast_decay) fta fast_decay 20000 --set finetune.scratch=false $sim20k ;;
      fast_decay_utd2) fta fast_decay_utd2 20000 --set finetune.scratch=false $sim20k \
        --set finetune.utd=2 ;;
      fast_decay_redq5) fta fast_decay_redq5 20000 --set finetune.scratch=false $sim20k \
        --set finetune.critics=5 ;;
      slow_actor) fta slow_actor "$steps" --set finetune.scratch=false --set finetune.bc_weight=0 \
        --set finetune.actor_lr=3e-5 ;;
      slow_actor_utd2) fta slow_actor_utd2 "$steps" --set finetune.scratch=false \
        --set finetune.bc_weight=0 --set finetune.actor_lr=3e-5 --set finetune.utd=2 ;;
      slow_actor_utd4) fta slow_actor_utd4 "$steps" --set finetune.scratch=false \
        --set finetune.bc_weight=0 --set finetune.actor_lr=3e-5 --set finetune.utd=4 ;;
      slow_actor_utd2_w10k) fta slow_actor_utd2_w10k "$steps" --set finetune.scratch=false \
        --set finetune.bc_weight=0 --set finetune.actor_lr=3e-5 --set finetune.utd=2 \
        --set finetune.critic_warmup=10000 ;;
      slow_actor_utd2_anchor10k) fta slow_actor_utd2_anchor10k "$steps" --set finetune.scratch=false \
        --set finetune.bc_decay=10000 --set finetune.actor_lr=3e-5 --set finetune.utd=2 ;;
      slow_actor_utd2_alpha0.2) fta "$v" "$steps" --set finetune.scratch=false \
        --set finetune.bc_weight=0 --set finetune.actor_lr=3e-5 --set finetune.utd=2 \
        --set finetune.init_alpha=0.2 ;;
      actor_lr1e-5_utd2) fta "$v" "$steps" --set finetune.scratch=false \
        --set finetune.bc_weight=0 --set finetune.actor_lr=1e-5 --set finetune.utd=2 ;;
      slow_actor_utd2_bc10_100k) fta "$v" "$steps" --set finetune.scratch=false \
        --set finetune.bc_weight=10 --set finetune.bc_decay=100000 --set finetune.actor_lr=3e-5 \
        --set finetune.utd=2 ;;
      slow_actor_utd2_cql_*) fta "$v" "$steps" --set finetune.scratch=false \
        --set finetune.bc_weight=0 --set finetune.actor_lr=3e-5 --set finetune.utd=2 \
        --set finetune.cql_weight="${v#slow_actor_utd2_cql_}" ;;
      slow_actor_utd2_bc10_100k_cql_*) fta "$v" "$steps" --set finetune.scratch=false \
        --set finetune.bc_weight=10 --set finetune.bc_decay=100000 --set finetune.actor_lr=3e-5 \
        --set finetune.utd=2 --set finetune.cql_weight="${v#slow_actor_utd2_bc10_100k_cql_}" ;;
      wide_sim|wide_sim_cql_*) fta "$v" "$steps" --set finetune.scratch=false \
        --set finetune.bc_weight=0 --set finetune.actor_lr=3e-5 --set finetune.utd=2 \
        --set finetune.sim_steps=200000 --set finetune.sim_random_envs=0 \
        --set finetune.action_noise=0.2 --set finetune.sim_action_noise=0.2 \
        --set finetune.critic_pretrain=50000 \
        --set finetune.cql_weight="$([ "$v" = wide_sim ] && echo 0 || echo "${v#wide_sim_cql_}")" ;;
      real_noise_0) ftc "$v" "$steps" --set finetune.scratch=false --set finetune.action_noise=0 ;;
      cql_decay_*) ftc "$v" "$steps" --set finetune.scratch=false \
        --set finetune.cql_decay="${v#cql_decay_}" ;;
      calibrated*) calibrated "$v" ;;
      slow_actor_utd2_noise_*) fta "$v" "$steps" --set finetune.scratch=false \
        --set finetune.bc_weight=0 --set finetune.actor_lr=3e-5 --set finetune.utd=2 \
        --set finetune.action_noise="${v#slow_actor_utd2_noise_}" \
        --set finetune.sim_action_noise="${v#slow_actor_utd2_noise_}" ;;
      noise_*) fta "$v" "$steps" --set finetune.scratch=false \
        --set finetune.action_noise="${v#noise_}" --set finetune.sim_action_noise="${v#noise_}" ;;
      anchor10k) fta anchor10k "$steps" --set finetune.scratch=false --set finetune.bc_decay=10000 ;;
      bc_decay_*) fta "$v" "$steps" --set finetune.scratch=false --set finetune.bc_decay="${v#bc_decay_}" ;;
      fixed_alpha_*) fta "$v" "$steps" --set finetune.scratch=false --set sac.autotune=false \
        --set finetune.init_alpha="${v#fixed_alpha_}" ;;
      target_entropy_*) fta "$v" "$steps" --set finetune.scratch=false \
        --set finetune.target_entropy_per_dim="${v#target_entropy_}" ;;
      redq5) fta redq5 "$steps" --set finetune.scratch=false --set finetune.critics=5 $sim50k ;;
      *) echo "unknown variant '$v'" >&2; exit 2 ;;
    esac
  done
done
python3 benches/finetune_table.py "$out" --budgets 20000,50000 --main recipe \
  ${SCRATCH_FROM:+--scratch-from "$SCRATCH_FROM"}
