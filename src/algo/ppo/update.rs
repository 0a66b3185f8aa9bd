//! The update: epochs × minibatches of the clipped surrogate and the value loss, and the
//! iteration's report read back once.

use super::{GradClip, KlSchedule, Ppo};
use crate::backend::{
    join, ppo_math, view, Backend, BackendKind, KlRule, PpoPolicyLoss, PpoValueLoss, Sde, View,
};
use crate::error::Result;
use crate::rng::Stream;

type Metrics = Vec<(&'static str, f64)>;

/// One rollout's update inputs, time-major (row t·N + e), as the rollout leaves them: the
/// normalised observations `[T·N, obs]`, the old policy's heads `[T·N, 2A]` and noise ξ
/// `[T·N, A]` (the action taken was u = μ + σξ), and the advantages, returns and old values
/// `[T·N]`.
pub struct RolloutData<'a> {
    pub obs: &'a [f32],
    pub heads: &'a [f32],
    pub noise: &'a [f32],
    pub adv: &'a [f32],
    pub ret: &'a [f32],
    pub value: &'a [f32],
}

impl<B: Backend> Ppo<B> {
    /// The update on given rollout data instead of a collected rollout, with its log metrics:
    /// what the oracle tests compare against an independent implementation.
    pub fn update_from(&mut self, be: &B, data: &RolloutData, rng: &mut Stream) -> Result<Metrics> {
        let total = self.roll.n * self.cfg.rollout;
        let (a, od) = (self.act_dim, self.obs_dim);
        let r = &self.roll;
        for (name, src, buf, width) in [
            ("obs", data.obs, &r.obs, od),
            ("heads", data.heads, &r.heads, 2 * a),
            ("noise", data.noise, &r.noise, a),
            ("adv", data.adv, &r.adv, 1),
            ("ret", data.ret, &r.ret, 1),
            ("value", data.value, &r.value, 1),
        ] {
            if src.len() != total * width {
                return Err(crate::error::Error::shape(
                    "Ppo::update_from",
                    format!("{name} holds {} values, the rollout {}", src.len(), total * width),
                ));
            }
            be.write(view(buf, src.len()), src)?;
        }
        self.update(be, rng)?;
        Ok(self.read_report(be)?.0)
    }

    /// Epochs × minibatches of the clipped surrogate and the value loss, on the device: the
    /// host draws each epoch's permutation and uploads it, and nothing is read back.
    pub(super) fn update(&mut self, be: &B, rng: &mut Stream) -> Result<()> {
        let total = self.roll.n * self.cfg.rollout;
        let mb = total / self.cfg.minibatches;
        let (a, od) = (self.act_dim, self.obs_dim);
        let c = self.cfg.clone();
        let l = self.layout();
        let r = &self.roll;
        let lr = View::new(&r.report, l.lr, 1);
        let mut idx: Vec<u32> = (0..total as u32).collect();
        let hl = c.hidden.len().saturating_sub(1);
        let mut k = 0;
        let early_stop = c.early_stop_kl();
        if early_stop.is_some() {
            // Each rollout's updates start at the configured lr; a stop sets it to 0.
            be.write(lr, &[self.actor_opt.cfg.lr])?;
        }
        // On the CPU the lr is host memory, so the host sees a stop at once and runs none of the
        // minibatches whose steps Adam would skip (on the GPU they run and change nothing).
        let host_sees_stop = early_stop.is_some() && be.kind() == BackendKind::Cpu;
        let mut stopped = false;
        // With the joint clip, each network's Σg² goes to its slot of `clip_sumsq` (actor,
        // critic, gSDE's log σ), their sum to slot 3, and every optimiser clips against that.
        let max_lr = c.kl_lr_max;
        let joint = c.grad_clip == GradClip::Joint;
        let nets = if self.sde.is_some() { 3 } else { 2 };
        let mean_runs = &self.mean_runs;
        let ss = &self.clip_sumsq;
        let (ss_actor, ss_critic, ss_sde) =
            (View::new(ss, 0, 1), View::new(ss, 1, 1), View::new(ss, 2, 1));
        let ss_total = View::new(ss, 3, 1);
        for epoch in 0..c.epochs {
            // Fisher–Yates with the run's minibatch stream, drawn after a stop too, so that the
            // stream stays the one the GPU draws.
            for i in (1..total).rev() {
                idx.swap(i, rng.below(i as u32 + 1) as usize);
            }
            if stopped {
                continue;
            }
            be.write(view(&r.idx, total), bytemuck::cast_slice(&idx))?;
            for m in 0..c.minibatches {
                let iv = View::new(&r.idx, m * mb, mb);
                be.gather_index(od, iv, view(&r.obs, total * od), view(&r.mb_obs, mb * od))?;
                let obs_v = view(&r.mb_obs, mb * od);
                let (actor, actor_cache, actor_opt) =
                    (&mut self.actor, &mut self.actor_cache, &mut self.actor_opt);
                let sde = self.sde.as_mut();
                let (critic, critic_cache, critic_opt) =
                    (&mut self.critic, &mut self.critic_cache, &mut self.critic_opt);
                // The policy and value updates touch disjoint networks: one core each on the CPU.
                // Each side gathers and sums its own minibatch columns, so that little runs on
                // one core between the joins.
                let slot = l.stats + 4 * k;
                let inv = 1.0 / mb as f32;
                let policy = || -> Result<()> {
                    be.gather_index(
                        2 * a,
                        iv,
                        view(&r.heads, total * 2 * a),
                        view(&r.mb_heads, mb * 2 * a),
                    )?;
                    be.gather_index(a, iv, view(&r.noise, total * a), view(&r.mb_noise, mb * a))?;
                    be.gather_index(1, iv, view(&r.adv, total), view(&r.mb_adv, mb))?;
                    if c.normalize_advantages && mb > 1 {
                        be.standardize(view(&r.mb_adv, mb))?;
                    }
                    // L = −E[min(ρÂ, clip(ρ, 1−ε, 1+ε)Â)] − c_ent·H (paper eq. 7, 9).
                    actor.forward(be, obs_v, mb, actor_cache)?;
                    // With gSDE, log σ(s) from the current network's features (detached).
                    let sde_op = sde.as_ref().map(|s| {
                        let p = Sde { rows: mb, latent: s.latent, dim: a };
                        (p, actor_cache.layer_output(hl, s.latent), view(&s.log_std, s.latent * a))
                    });
                    if let Some((p, f, log_std)) = sde_op {
                        be.sde_log_std(p, f, log_std, actor_cache.output())?;
                    }
                    be.ppo_policy_loss(
                        PpoPolicyLoss {
                            rows: mb,
                            dim: a,
                            clip: c.clip as f32,
                            ent_coef: c.ent_coef as f32,
                        },
                        actor_cache.output(),
                        view(&r.mb_heads, mb * 2 * a),
                        view(&r.mb_noise, mb * a),
                        view(&r.mb_adv, mb),
                        actor_cache.output_grad(),
                        view(&r.policy_stats, mb * 3),
                    )?;
                    if let (Some((p, f, log_std)), Some(s)) = (sde_op, sde.as_ref()) {
                        let grad = view(&s.grad, s.latent * a);
                        let (heads, g) = (actor_cache.output(), actor_cache.output_grad());
                        be.sde_log_std_backward(p, f, log_std, heads, g, grad)?;
                    }
                    actor.backward(be, obs_v, actor_cache, None, false)?;
                    if !c.state_dependent_std {
                        let last = *actor.layers.last().expect("an MLP has a layer");
                        be.fill(
                            View::new(&actor.grads, last.w_off + a * last.inp, a * last.inp),
                            0.0,
                        )?;
                    }
                    // The mean's gradient in the env's units: dL/dθₒ = (dL/dθ)/h.
                    for &(start, len, f) in mean_runs {
                        let g = View::new(&actor.grads, start, len);
                        be.affine(f, 0.0, g, g)?;
                    }
                    if joint {
                        be.sum_squares(actor.grads_view(), ss_actor)?;
                        if let Some(s) = sde {
                            be.sum_squares(view(&s.grad, s.latent * a), ss_sde)?;
                        }
                    } else {
                        let (p, g) = (actor.params_view(), actor.grads_view());
                        actor_opt.step_parts(be, p, g, Some(lr), None, mean_runs)?;
                        if let Some(s) = sde {
                            let n = s.latent * a;
                            s.opt.step_with(be, view(&s.log_std, n), view(&s.grad, n), Some(lr))?;
                        }
                    }
                    be.column_sums(
                        view(&r.policy_stats, mb * 3),
                        mb,
                        3,
                        inv,
                        View::new(&r.report, slot, 3),
                    )
                };
                let value = || -> Result<()> {
                    be.gather_index(1, iv, view(&r.ret, total), view(&r.mb_ret, mb))?;
                    be.gather_index(1, iv, view(&r.value, total), view(&r.mb_value, mb))?;
                    // c_v · ½(V − R)², optionally clipped around V_old (PPO2).
                    critic.forward(be, obs_v, mb, critic_cache)?;
                    be.ppo_value_loss(
                        PpoValueLoss {
                            rows: mb,
                            clip: c.clip_value.then_some(c.clip as f32),
                            coef: c.vf_coef as f32,
                        },
                        critic_cache.output(),
                        view(&r.mb_ret, mb),
                        view(&r.mb_value, mb),
                        critic_cache.output_grad(),
                        view(&r.value_loss, mb),
                    )?;
                    critic.backward(be, obs_v, critic_cache, None, false)?;
                    if joint {
                        be.sum_squares(critic.grads_view(), ss_critic)?;
                    } else {
                        let (p, g) = (critic.params_view(), critic.grads_view());
                        critic_opt.step_with(be, p, g, Some(lr))?;
                    }
                    be.column_sums(
                        view(&r.value_loss, mb),
                        mb,
                        1,
                        inv,
                        View::new(&r.report, slot + 3, 1),
                    )
                };
                let (p_res, v_res) = join(be, policy, value);
                p_res?;
                v_res?;
                if joint {
                    be.column_sums(View::new(ss, 0, nets), nets, 1, 1.0, ss_total)?;
                    let (actor, actor_opt) = (&self.actor, &mut self.actor_opt);
                    let (critic, critic_opt) = (&self.critic, &mut self.critic_opt);
                    let sde = self.sde.as_mut();
                    let policy = || -> Result<()> {
                        let (p, g) = (actor.params_view(), actor.grads_view());
                        actor_opt.step_parts(be, p, g, Some(lr), Some(ss_total), mean_runs)?;
                        if let Some(s) = sde {
                            let n = s.latent * a;
                            let (p, g) = (view(&s.log_std, n), view(&s.grad, n));
                            s.opt.step_parts(be, p, g, Some(lr), Some(ss_total), &[])?;
                        }
                        Ok(())
                    };
                    let value = || {
                        let (p, g) = (critic.params_view(), critic.grads_view());
                        critic_opt.step_parts(be, p, g, Some(lr), Some(ss_total), &[])
                    };
                    let (p_res, v_res) = join(be, policy, value);
                    p_res?;
                    v_res?;
                }
                // After both: it sets the lr that both optimisers read at the next minibatch.
                let kl = View::new(&r.report, slot + 1, 1);
                if let (Some(target), KlSchedule::Minibatch) = (c.target_kl, c.kl_schedule) {
                    be.kl_adapt(KlRule::Adapt { target: target as f32, max_lr }, kl, lr)?;
                }
                if let Some(target) = early_stop {
                    be.kl_adapt(KlRule::Stop(target as f32), kl, lr)?;
                }
                k += 1;
                if host_sees_stop && be.read(lr)?[0] == 0.0 {
                    // Adam counts the steps it skips; so do the optimisers here, so that the
                    // parameters come out bit for bit as if every minibatch had run.
                    let left = (c.epochs * c.minibatches - k) as u32;
                    self.actor_opt.t += left;
                    self.critic_opt.t += left;
                    if let Some(s) = self.sde.as_mut() {
                        s.opt.t += left;
                    }
                    stopped = true;
                    break;
                }
            }
            if stopped {
                continue;
            }
            // The epoch's means: its minibatches' KL is the whole rollout's KL from the old
            // policy, measured as the policy moved through the epoch.
            let first = l.stats + 4 * c.minibatches * epoch;
            let means = View::new(&r.report, l.epoch_stats + 4 * epoch, 4);
            be.column_sums(
                View::new(&r.report, first, 4 * c.minibatches),
                c.minibatches,
                4,
                1.0 / c.minibatches as f32,
                means,
            )?;
            let adapt = match c.kl_schedule {
                KlSchedule::Epoch => true,
                KlSchedule::Rollout => epoch + 1 == c.epochs,
                KlSchedule::Minibatch | KlSchedule::EarlyStop => false,
            };
            if let (Some(target), true) = (c.target_kl, adapt) {
                let rule = KlRule::Adapt { target: target as f32, max_lr };
                be.kl_adapt(rule, means.sub(1, 1), lr)?;
            }
        }
        Ok(())
    }

    /// Reads the iteration's report (one read-back), refreshes the host normaliser and the
    /// optimisers' learning rate from it, and returns the log metrics and the episodes'
    /// (Σ return, Σ length, count).
    pub(super) fn read_report(&mut self, be: &B) -> Result<(Metrics, [f64; 3])> {
        let l = self.layout();
        let rep = be.read(self.report(0, l.len))?;
        let stats = &rep[l.stats..l.epoch_stats];
        let total = self.cfg.epochs * self.cfg.minibatches;
        let early_stop = self.cfg.early_stop_kl();
        // With the early stop, the minibatches whose steps were taken: up to the first whose KL
        // the device's rule stopped at (read with that rule, in f32), which still stepped.
        let applied = match early_stop {
            Some(t) => stats
                .chunks_exact(4)
                .position(|s| ppo_math::kl_lr(KlRule::Stop(t as f32), s[1], 1.0) == 0.0)
                .map_or(total, |i| i + 1),
            None => total,
        };
        let mean = |c: usize| {
            stats.iter().skip(c).step_by(4).take(applied).map(|&v| v as f64).sum::<f64>()
                / applied as f64
        };
        let last_epoch = l.epoch_stats + 4 * (self.cfg.epochs - 1);
        // The early stop leaves the device lr at 0; the configured one stays.
        let lr = if early_stop.is_some() { self.actor_opt.cfg.lr } else { rep[l.lr] };
        self.actor_opt.cfg.lr = lr;
        self.critic_opt.cfg.lr = lr;
        let od = self.obs_dim;
        let ns = &rep[l.norm..l.norm + 1 + 2 * od];
        self.norm.count = ns[0] as f64;
        for j in 0..od {
            self.norm.mean[j] = ns[1 + j] as f64;
            self.norm.var[j] = ns[1 + od + j] as f64;
        }
        let mut ep = [0.0f64; 3];
        for t in rep[l.episodes..l.norm].chunks_exact(3) {
            for (e, &v) in ep.iter_mut().zip(t) {
                *e += v as f64;
            }
        }
        let a = self.act_dim;
        let mean_log_std =
            rep[l.heads_mean + a..l.len].iter().map(|&v| v as f64).sum::<f64>() / a as f64;
        // After a stop the CPU skips the epochs' means, so the early stop logs the KL of the
        // last minibatch that stepped instead.
        let kl_late = match early_stop {
            Some(_) => ("approx_kl_last_update", stats[4 * (applied - 1) + 1] as f64),
            None => ("approx_kl_last_epoch", rep[last_epoch + 1] as f64),
        };
        let mut metrics = vec![
            ("policy_loss", mean(0)),
            ("value_loss", mean(3)),
            ("approx_kl", mean(1)),
            kl_late,
            ("clip_fraction", mean(2)),
            ("lr", lr as f64),
            ("action_std", mean_log_std.exp()),
        ];
        if early_stop.is_some() {
            metrics.push(("updates", applied as f64));
        }
        Ok((metrics, ep))
    }
}
