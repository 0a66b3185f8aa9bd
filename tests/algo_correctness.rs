//! The RL traps: bootstrapping through truncation but not termination, target-network lag,
//! seeding, and the same SAC update on both backends.

mod common;

use common::rand_vec;
use swarmrl::algo::offpolicy::record;
use swarmrl::algo::replay::{Batch, Replay};
use swarmrl::algo::sac::{target_pair, Sac, SacConfig};
use swarmrl::algo::Agent;
use swarmrl::backend::{view, Backend};
use swarmrl::env::{self, BoxSpace, Env, Randomization, VecEnv, Vectorized};
use swarmrl::rng::Stream;

/// Truncation: the stored s' is the episode's last observation and `terminated` is 0.
fn truncation_bootstraps<B: Backend>(be: &B) {
    let mut e = env::make("pendulum", 2, 1, &Randomization::none()).unwrap();
    let mut replay = Replay::new(be, 1000, 3, 1).unwrap();
    let mut obs = e.reset(5).to_vec();
    let mut last = None;
    for t in 0..200 {
        let a = vec![0.3, -0.7];
        let st = e.step(&a).unwrap();
        record(be, &mut replay, &obs, &a, &st).unwrap();
        if t == 199 {
            assert!(st.truncated.iter().all(|&x| x) && st.terminated.iter().all(|&x| !x));
            assert_ne!(
                st.obs, st.final_obs,
                "the reset observation must differ from the final one"
            );
            last = Some((st.final_obs.to_vec(), st.obs.to_vec()));
        }
        obs.copy_from_slice(st.obs);
    }
    let (final_obs, reset_obs) = last.unwrap();
    let next = be.read(view(&replay.next_obs, 400 * 3)).unwrap();
    let term = be.read(view(&replay.terminated, 400)).unwrap();
    assert_eq!(
        &next[398 * 3..400 * 3],
        &final_obs[..],
        "s' of the truncated step is not the final observation"
    );
    assert_ne!(&next[398 * 3..400 * 3], &reset_obs[..]);
    assert!(term.iter().all(|&d| d == 0.0), "a truncation was stored as a termination");
}

/// An env that terminates on its third step.
struct ThreeSteps(u32);
impl Env for ThreeSteps {
    fn observation_space(&self) -> BoxSpace {
        BoxSpace::uniform(1, -10.0, 10.0)
    }
    fn action_space(&self) -> BoxSpace {
        BoxSpace::uniform(1, -1.0, 1.0)
    }
    fn max_episode_steps(&self) -> u32 {
        100
    }
    fn reset(&mut self, _rng: &mut Stream, obs: &mut [f32]) {
        self.0 = 0;
        obs[0] = 0.0;
    }
    fn step(&mut self, _a: &[f32], obs: &mut [f32]) -> (f32, bool) {
        self.0 += 1;
        obs[0] = self.0 as f32;
        (1.0, self.0 == 3)
    }
}

/// Termination: `terminated` is stored as 1 on exactly the terminal step.
fn termination_does_not_bootstrap<B: Backend>(be: &B) {
    let mut e = Vectorized::new("three", 1, 0, Randomization::none(), |_| ThreeSteps(0)).unwrap();
    let mut replay = Replay::new(be, 10, 1, 1).unwrap();
    let mut obs = e.reset(0).to_vec();
    for _ in 0..4 {
        let st = e.step(&[0.0]).unwrap();
        record(be, &mut replay, &obs, &[0.0], &st).unwrap();
        obs.copy_from_slice(st.obs);
    }
    assert_eq!(be.read(view(&replay.terminated, 4)).unwrap(), vec![0.0, 0.0, 1.0, 0.0]);
    assert_eq!(be.read(view(&replay.next_obs, 4)).unwrap(), vec![1.0, 2.0, 3.0, 1.0]);
}

fn small_sac<B: Backend>(be: &B, seed: u64) -> (Sac<B>, Replay<B>, Batch<B>) {
    small_sac_with(be, seed, true)
}

fn small_sac_config(autotune: bool) -> SacConfig {
    SacConfig {
        lr: 1e-3,
        actor_lr: None,
        actor_lr_warmup: 0,
        actor_average: 0.0,
        gamma: 0.99,
        tau: 0.05,
        batch_size: 33,
        hidden: vec![17, 9],
        autotune,
        target_entropy_per_dim: -1.0,
        init_alpha: 0.5,
        log_std_bounds: (-20.0, 2.0),
        actor_activation: swarmrl::backend::Activation::Relu,
        actor_warmup: 0,
        bc_weight: 0.0,
        bc_decay: 0,
        cql_weight: 0.0,
        cql_decay: 0,
        cql_calibrated: false,
        cql_weight_end: 0.0,
        cql_calibrate_after: 0,
        critic_layer_norm: false,
        critics: 2,
        sde_sample_freq: None,
        actor_hidden: None,
    }
}

fn small_sac_with<B: Backend>(be: &B, seed: u64, autotune: bool) -> (Sac<B>, Replay<B>, Batch<B>) {
    let cfg = small_sac_config(autotune);
    let sac = Sac::new(be, cfg, 3, 2, 4, seed).unwrap();
    let mut replay = Replay::new(be, 100, 3, 2).unwrap();
    let n = 60;
    let term: Vec<f32> = (0..n).map(|i| (i % 7 == 0) as u32 as f32).collect();
    replay
        .push(
            be,
            &rand_vec(n * 3, -1.0, 1.0, 300),
            &rand_vec(n * 2, -1.0, 1.0, 301),
            &rand_vec(n, -2.0, 0.0, 302),
            &term,
            &rand_vec(n * 3, -1.0, 1.0, 303),
        )
        .unwrap();
    let batch = Batch::new(be, 33, 3, 2).unwrap();
    (sac, replay, batch)
}

/// θ⁻ after one update is τθ + (1 − τ)θ⁻ of the critic it tracks, and lags it.
fn target_network_lags<B: Backend>(be: &B) {
    let (mut sac, mut replay, mut batch) = small_sac(be, 7);
    let before = be.read(sac.critics[0].target.params_view()).unwrap();
    assert_eq!(
        before,
        be.read(sac.critics[0].net.params_view()).unwrap(),
        "the target starts as a copy"
    );
    replay.sample(be, 7, &mut batch).unwrap();
    sac.update(be, &batch).unwrap();
    let online = be.read(sac.critics[0].net.params_view()).unwrap();
    let target = be.read(sac.critics[0].target.params_view()).unwrap();
    let mut moved = 0;
    for i in 0..online.len() {
        let want = 0.05 * online[i] + 0.95 * before[i];
        assert!((target[i] - want).abs() <= 1e-6 * want.abs().max(1.0), "target[{i}]");
        moved += ((online[i] - before[i]).abs() > 1e-5) as usize;
    }
    assert!(moved > online.len() / 2, "the update barely moved the critic");
}

fn diag<B: Backend>(be: &B, seed: u64, updates: usize) -> Vec<(&'static str, f64)> {
    let (mut sac, mut replay, mut batch) = small_sac(be, seed);
    for _ in 0..updates {
        replay.sample(be, seed, &mut batch).unwrap();
        sac.update(be, &batch).unwrap();
    }
    sac.diagnostics(be).unwrap().values
}

fn seeding_is_reproducible<B: Backend>(be: &B) {
    let a = diag(be, 11, 5);
    let b = diag(be, 11, 5);
    let c = diag(be, 12, 5);
    assert_eq!(format!("{a:?}"), format!("{b:?}"), "same seed, different result");
    assert_ne!(format!("{a:?}"), format!("{c:?}"), "different seeds gave the same result");
}

/// The DDPG paper's critic, Q([relu(W₁s + b₁), a]): ∇ₐQ and the first layer's gradient match
/// central differences of the critic itself (each op is checked against f64 elsewhere; this
/// checks the wiring of the split network).
fn late_action_critic_gradients<B: Backend>(be: &B) {
    use swarmrl::algo::nets::{ActionInput, Critic};
    use swarmrl::backend::View;
    use swarmrl::nn::AdamConfig;
    let (b, od, ad) = (5, 3, 2);
    let mut q = Critic::new(
        be,
        od,
        ad,
        &[7, 6],
        ActionInput::FirstHidden,
        false,
        AdamConfig::new(1e-3),
        b,
        3,
        0x50,
    )
    .unwrap();
    let obs = be.upload(&rand_vec(b * od, -1.0, 1.0, 400)).unwrap();
    let act0 = rand_vec(b * ad, -1.0, 1.0, 401);
    let c = rand_vec(b, 0.5, 1.5, 402);
    let loss = |q: &mut Critic<B>, act: &[f32]| -> f64 {
        let a = be.upload(act).unwrap();
        q.set_input(be, view(&obs, b * od), view(&a, b * ad), b).unwrap();
        q.forward(be, b).unwrap();
        be.read(q.cache.output()).unwrap().iter().zip(&c).map(|(y, c)| (y * c) as f64).sum()
    };
    loss(&mut q, &act0);
    be.write(q.cache.output_grad(), &c).unwrap();
    q.backward(be, b, true).unwrap();
    let d_a = be.zeros(b * ad).unwrap();
    q.action_grad(be, b, view(&d_a, b * ad), false).unwrap();
    let got = be.read(view(&d_a, b * ad)).unwrap();
    let first = q.first.as_ref().unwrap();
    let g_first = be.read(first.net.grads_view()).unwrap();
    let p_first = be.read(first.net.params_view()).unwrap();
    // Small enough not to cross a ReLU kink, large enough for f32 central differences.
    let h = 1e-3f32;
    for i in 0..b * ad {
        let (mut up, mut dn) = (act0.clone(), act0.clone());
        up[i] += h;
        dn[i] -= h;
        let fd = (loss(&mut q, &up) - loss(&mut q, &dn)) / (2.0 * h as f64);
        assert!(
            (got[i] as f64 - fd).abs() < 2e-2 * fd.abs().max(0.1),
            "dQ/da[{i}]: {} vs {fd}",
            got[i]
        );
    }
    let mut checked = 0;
    for j in (0..p_first.len()).step_by(3) {
        let mut p = p_first.clone();
        p[j] += h;
        be.write(q.first.as_ref().unwrap().net.params_view(), &p).unwrap();
        let up = loss(&mut q, &act0);
        p[j] -= 2.0 * h;
        be.write(q.first.as_ref().unwrap().net.params_view(), &p).unwrap();
        let dn = loss(&mut q, &act0);
        let fd = (up - dn) / (2.0 * h as f64);
        assert!(
            (g_first[j] as f64 - fd).abs() < 2e-2 * fd.abs().max(0.1),
            "dQ/dθ₁[{j}]: {} vs {fd}",
            g_first[j]
        );
        checked += (fd.abs() > 1e-3) as usize;
    }
    assert!(checked > 3, "the first layer's gradient is trivially zero");
    let _ = View::new(&obs, 0, 1);
}

/// `sac.autotune = false` keeps α at its initial value; learned, the same updates move it.
fn fixed_alpha_stays_fixed<B: Backend>(be: &B) {
    for autotune in [false, true] {
        let (mut sac, mut replay, mut batch) = small_sac_with(be, 9, autotune);
        for _ in 0..5 {
            replay.sample(be, 9, &mut batch).unwrap();
            sac.update(be, &batch).unwrap();
        }
        let alpha = be.read(view(&sac.log_alpha, 1)).unwrap()[0].exp();
        if autotune {
            assert!((alpha - 0.5).abs() > 1e-4, "learned α did not move: {alpha}");
        } else {
            assert_eq!(alpha, 0.5f32.ln().exp(), "fixed α moved");
        }
    }
}

/// α follows the target entropy: far below the policy's entropy (−4 per dimension) it falls,
/// and near the most a squashed action can have (0.69 per dimension, ln 2 being the uniform
/// action's) it rises, from the same start on the same batches. A target that is ignored
/// moves both the same way. log σ is held at or below −2, so the policy's entropy per
/// dimension is at most ½ ln(2πe) − 2 ≈ −0.58: far from either target, so that the sign of
/// each α step does not rest on one small batch's estimate.
fn alpha_follows_the_target_entropy<B: Backend>(be: &B) {
    let mut alphas = Vec::new();
    for target in [-4.0, 0.69] {
        let cfg = SacConfig {
            target_entropy_per_dim: target,
            log_std_bounds: (-20.0, -2.0),
            ..small_sac_config(true)
        };
        let (_, mut replay, mut batch) = small_sac(be, 9);
        let mut sac = Sac::new(be, cfg, 3, 2, 4, 9).unwrap();
        for _ in 0..5 {
            replay.sample(be, 9, &mut batch).unwrap();
            sac.update(be, &batch).unwrap();
        }
        alphas.push(be.read(view(&sac.log_alpha, 1)).unwrap()[0].exp());
    }
    assert!(alphas[0] < 0.5 && alphas[1] > 0.5, "α from 0.5 at targets −4 and 0.69: {alphas:?}");
}

/// TD3's delay d = 2: the first critic step leaves the actor and every target network as they
/// were; the second moves them all.
fn policy_delay_holds_actor_and_targets<B: Backend>(be: &B) {
    let mut td3 = small_td3(be, 5);
    let (_, mut replay, mut batch) = small_sac(be, 5);
    let snapshot = |t: &swarmrl::algo::td3::Td3<B>| -> Vec<Vec<f32>> {
        [
            t.actor.params_view(),
            t.actor_target.params_view(),
            t.q1.target.params_view(),
            t.q2.target.params_view(),
            t.q1.net.params_view(),
        ]
        .into_iter()
        .map(|v| be.read(v).unwrap())
        .collect()
    };
    let names = ["actor", "actor target", "q1 target", "q2 target", "q1"];
    let s0 = snapshot(&td3);
    replay.sample(be, 5, &mut batch).unwrap();
    td3.update(be, &batch).unwrap();
    let s1 = snapshot(&td3);
    for i in 0..4 {
        assert_eq!(s0[i], s1[i], "{} moved on the first critic step", names[i]);
    }
    assert_ne!(s0[4], s1[4], "the critic did not learn");
    replay.sample(be, 5, &mut batch).unwrap();
    td3.update(be, &batch).unwrap();
    let s2 = snapshot(&td3);
    for i in 0..4 {
        assert_ne!(s1[i], s2[i], "{} did not move on the second step", names[i]);
    }
}

/// REDQ's target is the minimum over the pair of target critics drawn for that update. Each
/// target critic is made a constant c_k (all weights 0, the output bias c_k) and α ≈ 0, so
/// y = r + γ(1 − d)·min(c_i, c_j) names the pair's minimum, update by update.
fn redq_targets_take_the_minimum_of_the_drawn_pair<B: Backend>(be: &B) {
    let n = 5;
    let c = [5.0f32, 1.0, 4.0, 2.0, 3.0];
    let mut cfg = small_sac_config(false);
    cfg.critics = n;
    let (_, mut replay, mut batch) = small_sac(be, 13);
    let mut sac = Sac::new(be, cfg, 3, 2, 4, 13).unwrap();
    be.write(view(&sac.log_alpha, 1), &[-60.0]).unwrap();
    let mut mins = Vec::new();
    for u in 0..12 {
        for (k, q) in sac.critics.iter().enumerate() {
            let layout = &q.target.layers[q.target.layers.len() - 1];
            let mut p = vec![0.0; q.target.num_params()];
            p[layout.b_off] = c[k];
            be.write(q.target.params_view(), &p).unwrap();
        }
        replay.sample(be, 13, &mut batch).unwrap();
        sac.update(be, &batch).unwrap();
        let (i, j) = target_pair(13, u, n);
        let m = c[i].min(c[j]);
        mins.push(m);
        let r = be.read(view(&batch.reward, 33)).unwrap();
        let d = be.read(view(&batch.terminated, 33)).unwrap();
        let y = be.read(view(&sac.y, 33)).unwrap();
        for row in 0..33 {
            let want = r[row] + 0.99 * (1.0 - d[row]) * m;
            assert!((y[row] - want).abs() < 1e-5, "update {u} row {row}: y {} want {want}", y[row]);
        }
    }
    mins.dedup();
    assert!(mins.len() > 3, "the drawn pairs hardly changed: {mins:?}");
}

/// With every critic the same network, REDQ's ensemble of four learns exactly what SAC's twin
/// critics learn: the minimum of equal values is their mean, and each critic regresses on
/// the same target. The actor's step agrees to rounding (four quarter gradients against one).
fn redq_with_equal_critics_is_sac<B: Backend>(be: &B) {
    let (mut twin, mut replay, mut batch) = small_sac(be, 17);
    let mut cfg = small_sac_config(true);
    cfg.critics = 4;
    let mut redq = Sac::new(be, cfg, 3, 2, 4, 17).unwrap();
    let q = |s: &Sac<B>, k: usize, target: bool| {
        let c = &s.critics[k];
        be.read(if target { c.target.params_view() } else { c.net.params_view() }).unwrap()
    };
    let (net, target) = (q(&twin, 0, false), q(&twin, 0, true));
    be.write(twin.critics[1].net.params_view(), &net).unwrap();
    be.write(twin.critics[1].target.params_view(), &target).unwrap();
    for c in &redq.critics {
        be.write(c.net.params_view(), &net).unwrap();
        be.write(c.target.params_view(), &target).unwrap();
    }
    let close = |a: &[f32], b: &[f32], what: &str| {
        let worst = a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0f32, f32::max);
        assert!(worst < 1e-5, "{what} differs by {worst}");
    };
    for u in 0..4 {
        replay.sample(be, 17, &mut batch).unwrap();
        twin.update(be, &batch).unwrap();
        redq.update(be, &batch).unwrap();
        for k in 0..4 {
            if u == 0 {
                // The first targets and regressions see one actor: bit for bit the same.
                assert_eq!(q(&redq, k, false), q(&twin, 0, false), "critic {k}");
                assert_eq!(q(&redq, k, true), q(&twin, 0, true), "target {k}");
            } else {
                close(&q(&redq, k, false), &q(&twin, 0, false), "a critic");
            }
        }
    }
    let a = be.read(redq.actor.params_view()).unwrap();
    let b = be.read(twin.actor.params_view()).unwrap();
    let start = Sac::new(be, small_sac_config(true), 3, 2, 4, 17).unwrap();
    let a0 = be.read(start.actor.params_view()).unwrap();
    assert_ne!(a0, b, "the actor did not move");
    close(&a, &b, "the actor");
}

/// One vector step of two envs into `replay`: rewards unique to the step and env, and the
/// episode ends that `ends` names, as (env, terminated).
fn push_step<B: Backend>(be: &B, replay: &mut Replay<B>, t: usize, ends: &[(usize, bool)]) {
    let reward = [1.0 + 0.5 * t as f32, -2.0 + 0.25 * t as f32];
    let (mut terminated, mut truncated) = ([false; 2], [false; 2]);
    for &(e, term) in ends {
        if term {
            terminated[e] = true;
        } else {
            truncated[e] = true;
        }
    }
    let obs = [t as f32, t as f32 + 0.5];
    let st = swarmrl::env::Step {
        obs: &obs,
        reward: &reward,
        terminated: &terminated,
        truncated: &truncated,
        final_obs: &obs,
    };
    record(be, replay, &obs, &[0.1, -0.1], &st).unwrap();
}

/// The returns to go: G_t = r_t + γG_{t+1} over each episode, written when it ends (truncated
/// or terminated); rows of running episodes, and rows the ring overwrote, hold NO_RETURN; a
/// batch draws each row's return with the row; and a checkpoint taken mid-episode resumes the
/// same column.
fn returns_to_go_are_written_when_episodes_end<B: Backend>(be: &B) {
    use swarmrl::algo::replay::NO_RETURN;
    let gamma = 0.9f32;
    // Env 0 ends at steps 2 (truncated) and 6 (terminated); env 1 at step 5 and then runs on.
    let ends = |t: usize| -> Vec<(usize, bool)> {
        match t {
            2 => vec![(0, false)],
            5 => vec![(1, true)],
            6 => vec![(0, true)],
            _ => vec![],
        }
    };
    let (steps, cap) = (8, 11);
    let make = || Replay::new(be, cap, 1, 1).unwrap().with_returns(be, gamma).unwrap();
    let mut replay = make();
    let mut resumed = None;
    for t in 0..steps {
        push_step(be, &mut replay, t, &ends(t));
        if let Some(r) = resumed.as_mut() {
            push_step(be, r, t, &ends(t));
        }
        if t == 4 {
            let mut snap = swarmrl::checkpoint::Snapshot::new();
            replay.save(be, &mut snap, true).unwrap();
            let mut r = make();
            assert!(r.load(be, &snap).unwrap());
            resumed = Some(r);
        }
    }
    // The host's sums, per absolute row 2t + e.
    let mut want = vec![NO_RETURN; 2 * steps];
    for e in 0..2 {
        let mut start = 0;
        for t in 0..steps {
            if ends(t).iter().any(|x| x.0 == e) {
                let mut g = 0.0f32;
                for u in (start..=t).rev() {
                    g = [1.0 + 0.5 * u as f32, -2.0 + 0.25 * u as f32][e] + gamma * g;
                    want[2 * u + e] = g;
                }
                start = t + 1;
            }
        }
    }
    // The ring holds the newest 11 of 16 rows: absolute rows 5..16 at their row mod 11.
    let column = |r: &Replay<B>| be.read(view(&r.returns.as_ref().unwrap().column, cap)).unwrap();
    let got = column(&replay);
    for abs in 2 * steps - cap..2 * steps {
        assert_eq!(got[abs % cap], want[abs], "the return to go of row {abs}");
    }
    let known = got.iter().filter(|&&g| g != NO_RETURN).count();
    assert!(known > 2 && known < cap, "{known} of {cap} rows known: a trivial case");
    // Row 4 (env 0's first episode) was written at step 2 and overwritten at step 7 by a row
    // whose episode runs.
    assert_eq!(got[4], want[15]);
    assert_eq!(got[4], NO_RETURN);
    assert_eq!(column(resumed.as_ref().unwrap()), got, "the column after a resume");

    // A batch's returns follow its rows: each reward names its row.
    let mut batch = Batch::new(be, 64, 1, 1).unwrap();
    replay.sample(be, 3, &mut batch).unwrap();
    let (rew, ret) =
        (be.read(view(&batch.reward, 64)).unwrap(), be.read(view(&batch.ret, 64)).unwrap());
    for (r, g) in rew.iter().zip(&ret) {
        let abs = (0..2 * steps)
            .find(|&a| [1.0 + 0.5 * (a / 2) as f32, -2.0 + 0.25 * (a / 2) as f32][a % 2] == *r);
        assert_eq!(
            *g,
            want[abs.expect("a sampled reward names its row")],
            "the return of reward {r}"
        );
    }
}

backend_suite!(
    redq_targets_take_the_minimum_of_the_drawn_pair,
    redq_with_equal_critics_is_sac,
    fixed_alpha_stays_fixed,
    alpha_follows_the_target_entropy,
    policy_delay_holds_actor_and_targets,
    late_action_critic_gradients,
    truncation_bootstraps,
    termination_does_not_bootstrap,
    target_network_lags,
    seeding_is_reproducible,
    split_batches_keep_rows_whole,
    the_anchor_holds_the_actor_near_its_start,
    the_conservative_term_follows_its_decay,
    the_actor_steps_at_its_own_learning_rate,
    the_actor_rate_warms_up,
    the_deployed_policy_is_the_actors_average,
    pretraining_moves_only_the_critics,
    evaluations_leave_training_unchanged,
    returns_to_go_are_written_when_episodes_end,
);

/// SAC with LayerNorm critics: its five updates agree across the backends in every
/// diagnostic, and differ from those of plain critics.
#[test]
#[ignore = "needs a GPU adapter (lavapipe will do)"]
fn layer_norm_sac_updates_agree_across_backends() {
    let mut cfg = small_sac_config(true);
    cfg.critic_layer_norm = true;
    let cpu = ln_diag(&common::cpu(), cfg.clone());
    let gpu = ln_diag(common::gpu(), cfg);
    for ((name, a), (_, b)) in cpu.iter().zip(&gpu) {
        assert!((a - b).abs() <= 1e-3 * a.abs().max(1.0), "{name}: cpu {a} gpu {b}");
    }
    let plain = diag(&common::cpu(), 21, 5);
    assert_ne!(format!("{plain:?}"), format!("{cpu:?}"), "LayerNorm changed nothing");
}

fn ln_diag<B: Backend>(be: &B, cfg: SacConfig) -> Vec<(&'static str, f64)> {
    let (_, mut replay, mut batch) = small_sac(be, 21);
    let mut sac = Sac::new(be, cfg, 3, 2, 4, 21).unwrap();
    let plain = Sac::new(be, small_sac_config(true), 3, 2, 4, 21).unwrap();
    assert_eq!(
        sac.critics[0].net.num_params(),
        plain.critics[0].net.num_params() + 2 * (17 + 9),
        "γ and β for each hidden layer"
    );
    for _ in 0..5 {
        replay.sample(be, 21, &mut batch).unwrap();
        sac.update(be, &batch).unwrap();
    }
    sac.diagnostics(be).unwrap().values
}

/// The same five SAC updates on the GPU and the CPU agree in every diagnostic.
#[test]
#[ignore = "needs a GPU adapter (lavapipe will do)"]
fn sac_updates_agree_across_backends() {
    let gpu = common::gpu();
    let cpu = diag(&common::cpu(), 21, 5);
    let gpu = diag(gpu, 21, 5);
    for ((name, a), (_, b)) in cpu.iter().zip(&gpu) {
        assert!((a - b).abs() <= 1e-3 * a.abs().max(1.0), "{name}: cpu {a} gpu {b}");
    }
    assert!(cpu.iter().any(|(n, v)| *n == "critic_loss" && *v > 1e-3));
}

/// The log lines of SAC with gSDE (`sde_sample_freq` = `every`) on 8 host pendulums.
fn sde_pendulum_lines<B: Backend>(be: &B, every: usize) -> Vec<Vec<(&'static str, f64)>> {
    use swarmrl::algo::offpolicy::{LoopConfig, OffPolicyLearner};
    use swarmrl::env::{self, Randomization};
    use swarmrl::train::session::{self, LogLine, Session};
    let mut c = swarmrl::config::Config::default();
    let every = format!("sac.sde_sample_freq={every}");
    let sets = ["sac.hidden=[24, 16]", "sac.lr=1e-3", "sac.use_sde=true", every.as_str()];
    c.apply_sets(&sets).unwrap();
    let (n, steps) = (8usize, 640u64);
    let mut sac = Sac::new(be, SacConfig::from_config(&c).unwrap(), 3, 1, n, 13).unwrap();
    let mut host = env::make("pendulum", n, 13, &Randomization::none()).unwrap();
    let lc = LoopConfig {
        steps,
        learning_starts: 96,
        buffer_size: 4096,
        batch_size: 37,
        utd: 0.5,
        train_every: 2,
        log_interval: 128,
        seed: 13,
        warmup_with_policy: true,
        obs_norm: None,
        prior_fraction: 0.0,
        action_noise: 0.0,
        returns_gamma: None,
        eval: None,
    };
    let mut learner = OffPolicyLearner::new(be, &mut sac, host.as_mut(), &lc).unwrap();
    let mut lines = Vec::new();
    let on_log = &mut |line: &LogLine| {
        lines.push(line.metrics.clone());
        Ok(())
    };
    session::train(be, &mut learner, Session::new(steps, on_log)).unwrap();
    lines
}

/// SAC with gSDE on the pendulum, on the GPU and on the CPU from the same seed, with draws at
/// episode starts and every 4 steps: the first log lines agree metric by metric (the
/// exploration matrices come from the host's streams, so both sides explore alike from the
/// first step, the warm-up included).
#[test]
#[ignore = "needs a GPU adapter (lavapipe will do)"]
fn sac_with_sde_agrees_on_gpu_and_cpu() {
    let gpu = common::gpu();
    for every in [0usize, 4] {
        let (cpu_lines, gpu_lines) =
            (sde_pendulum_lines(&common::cpu(), every), sde_pendulum_lines(gpu, every));
        assert_eq!(cpu_lines.len(), gpu_lines.len());
        let get = |l: &[(&str, f64)], k: &str| l.iter().find(|m| m.0 == k).map(|m| m.1);
        let mut compared = 0;
        for (i, (c, g)) in cpu_lines.iter().zip(&gpu_lines).enumerate().take(3) {
            for k in ["critic_loss", "actor_loss", "mean_q", "entropy", "alpha", "episode_return"] {
                let (cv, gv) = (get(c, k), get(g, k));
                assert_eq!(cv.is_some(), gv.is_some(), "every {every}, line {i}: {k} on one side");
                if let (Some(cv), Some(gv)) = (cv, gv) {
                    eprintln!("every {every}, line {i}: {k} cpu {cv} gpu {gv}");
                    assert!(
                        (gv - cv).abs() <= 1e-3 * cv.abs().max(1e-2),
                        "every {every}, line {i}: {k} cpu {cv} gpu {gv}"
                    );
                    compared += 1;
                }
            }
        }
        assert!(compared >= 8, "every {every}: only {compared} metrics compared");
    }
}

fn small_td3<B: Backend>(be: &B, seed: u64) -> swarmrl::algo::td3::Td3<B> {
    use swarmrl::algo::nets::ActionInput;
    use swarmrl::algo::td3::{Td3, Td3Config};
    let cfg = Td3Config {
        lr: 1e-3,
        gamma: 0.99,
        tau: 0.05,
        batch_size: 33,
        hidden: vec![17, 9],
        twin: true,
        policy_delay: 2,
        target_noise: true,
        target_noise_std: 0.2,
        target_noise_clip: 0.5,
        exploration_noise: 0.1,
        critic_action: ActionInput::Input,
        ou_noise: false,
    };
    Td3::new(be, cfg, 3, 2, 4, seed).unwrap()
}

/// The diagnostics after each 50 of `updates` updates of `agent` on the replay of `small_sac`.
fn train<B: Backend, A: Agent<B>>(
    be: &B,
    agent: &mut A,
    seed: u64,
    updates: usize,
) -> Vec<Vec<(&'static str, f64)>> {
    let (_, mut replay, mut batch) = small_sac(be, seed);
    let mut diags = Vec::new();
    for u in 1..=updates {
        replay.sample(be, seed, &mut batch).unwrap();
        agent.update(be, &batch).unwrap();
        if u % 50 == 0 {
            diags.push(agent.diagnostics(be).unwrap().values);
        }
    }
    diags
}

fn sac_params<B: Backend>(be: &B, s: &Sac<B>) -> Vec<Vec<f32>> {
    [
        s.actor.params_view(),
        s.critics[0].net.params_view(),
        s.critics[1].net.params_view(),
        view(&s.log_alpha, 1),
    ]
    .into_iter()
    .map(|v| be.read(v).unwrap())
    .collect()
}

fn td3_params<B: Backend>(be: &B, t: &swarmrl::algo::td3::Td3<B>) -> Vec<Vec<f32>> {
    [t.actor.params_view(), t.q1.net.params_view(), t.q2.net.params_view()]
        .into_iter()
        .map(|v| be.read(v).unwrap())
        .collect()
}

/// The largest difference between the CPU's and the GPU's values, relative to max(|cpu|, 0.1).
fn max_rel_diff(cpu: &[f32], gpu: &[f32]) -> f64 {
    assert_eq!(cpu.len(), gpu.len());
    cpu.iter()
        .zip(gpu)
        .map(|(&a, &b)| (a - b).abs() as f64 / (a.abs() as f64).max(0.1))
        .fold(0.0, f64::max)
}

/// The acceptance test of the GPU path for the off-policy family: 200 updates of SAC and of TD3
/// (twin critics, delay 2, target smoothing) from the same seed and replay on the software
/// adapter and on the CPU backend: the losses and diagnostics every 50 updates, and every
/// parameter of the actor and both critics at the end, agree within float tolerance, while
/// training moved them.
#[test]
#[ignore = "needs a GPU adapter (lavapipe will do)"]
fn sac_and_td3_train_alike_on_both_backends() {
    let gpu = common::gpu();
    let cpu = common::cpu();
    let updates = 200;
    let (mut sac_c, mut sac_g) = (small_sac(&cpu, 31).0, small_sac(gpu, 31).0);
    let sac_start = sac_params(&cpu, &sac_c);
    let (dc, dg) = (train(&cpu, &mut sac_c, 31, updates), train(gpu, &mut sac_g, 31, updates));
    let (pc, pg) = (sac_params(&cpu, &sac_c), sac_params(gpu, &sac_g));
    let (mut td3_c, mut td3_g) = (small_td3(&cpu, 32), small_td3(gpu, 32));
    let td3_start = td3_params(&cpu, &td3_c);
    let (tc, tg) = (train(&cpu, &mut td3_c, 32, updates), train(gpu, &mut td3_g, 32, updates));
    let (qc, qg) = (td3_params(&cpu, &td3_c), td3_params(gpu, &td3_g));
    for (algo, (dc, dg), (pc, pg), start) in
        [("sac", (&dc, &dg), (&pc, &pg), &sac_start), ("td3", (&tc, &tg), (&qc, &qg), &td3_start)]
    {
        for (k, (a, b)) in dc.iter().zip(dg.iter()).enumerate() {
            for ((name, x), (_, y)) in a.iter().zip(b) {
                assert!(
                    (x - y).abs() <= 1e-3 * x.abs().max(1.0),
                    "{algo} {name} after {} updates: cpu {x} gpu {y}",
                    50 * (k + 1)
                );
            }
        }
        let names = ["actor", "q1", "q2", "log_alpha"];
        for (i, ((a, b), s)) in pc.iter().zip(pg.iter()).zip(start).enumerate() {
            let d = max_rel_diff(a, b);
            eprintln!(
                "{algo} {}: largest relative cpu/gpu difference after {updates} updates {d:.2e}",
                names[i]
            );
            assert!(d < 1e-4, "{algo} {}: cpu and gpu parameters differ by {d:.2e}", names[i]);
            assert!(max_rel_diff(a, s) > 1e-2, "{algo} {}: training did not move it", names[i]);
        }
        let last = &dc[dc.len() - 1];
        let get = |n: &str| last.iter().find(|(k, _)| *k == n).map(|x| x.1);
        assert!(get("critic_loss").unwrap() > 1e-4, "{algo}: a trivial critic loss");
        assert!(get("actor_loss").is_some(), "{algo}: no actor loss logged");
    }
}

/// `train_every = 4` takes the same updates as 1, four at a time every fourth vector step (SB3's
/// train_freq = 4, gradient_steps = 4), so it ends with as many updates but other weights.
#[test]
fn train_every_batches_the_same_number_of_updates() {
    use swarmrl::algo::offpolicy::{LoopConfig, OffPolicyLearner};
    use swarmrl::train::session::{self, Session};
    let be = common::cpu();
    let run = |train_every: u64| {
        let mut sac = Sac::new(&be, small_sac_config(true), 3, 1, 1, 4).unwrap();
        let mut env = env::make("pendulum", 1, 4, &Randomization::none()).unwrap();
        let lc = LoopConfig {
            steps: 300,
            learning_starts: 100,
            buffer_size: 1000,
            batch_size: 33,
            train_every,
            log_interval: 50,
            seed: 4,
            ..lcfg()
        };
        let mut learner = OffPolicyLearner::new(&be, &mut sac, env.as_mut(), &lc).unwrap();
        session::train(&be, &mut learner, Session::new(lc.steps, &mut |_| Ok(()))).unwrap();
        (sac.updates(), be.read(sac.actor.params_view()).unwrap())
    };
    let (every, w1) = run(1);
    let (fourth, w4) = run(4);
    assert_eq!(every, 201, "one update per env step from step 100 to 300");
    assert_eq!(fourth, every);
    assert_ne!(w1, w4, "the updates saw other data, so the weights must differ");
    let line = format!("{:?}", LoopConfig { train_every: 0, ..lcfg() }.validate().unwrap_err());
    assert!(line.contains("train_every"), "{line}");
}

fn lcfg() -> swarmrl::algo::offpolicy::LoopConfig {
    swarmrl::algo::offpolicy::LoopConfig {
        steps: 10,
        learning_starts: 0,
        buffer_size: 10,
        batch_size: 1,
        utd: 1.0,
        train_every: 1,
        log_interval: 1,
        seed: 0,
        warmup_with_policy: false,
        obs_norm: None,
        prior_fraction: 0.0,
        action_noise: 0.0,
        returns_gamma: None,
        eval: None,
    }
}

/// On the GPU a whole update, the batch's sampling included, is recorded into one command
/// encoder and submitted once, and nothing is read back, for SAC and for TD3 on its actor step.
#[test]
#[ignore = "needs a GPU adapter (lavapipe will do)"]
fn a_gpu_update_is_one_submission_and_reads_nothing_back() {
    common::gpu();
    // A device of its own: the shared one counts the submissions of tests running beside it.
    let own = swarmrl::backend::device::open_gpu().unwrap().unwrap();
    let gpu = &own;
    let (mut sac, mut replay, mut batch) = small_sac(gpu, 41);
    let mut td3 = small_td3(gpu, 41);
    let agents: [&mut dyn Agent<_>; 2] = [&mut sac, &mut td3];
    for agent in agents {
        for k in 0..2 {
            gpu.flush().unwrap();
            let ((d0, s0), r0) = (gpu.counters(), gpu.read_backs());
            replay.sample(gpu, 41, &mut batch).unwrap();
            agent.update(gpu, &batch).unwrap();
            gpu.flush().unwrap();
            let ((d1, s1), r1) = (gpu.counters(), gpu.read_backs());
            assert!(d1 - d0 > 20, "update {k}: only {} dispatches", d1 - d0);
            assert_eq!(s1 - s0, 1, "update {k}: {} submissions", s1 - s0);
            assert_eq!(r1, r0, "update {k} read back from the device");
        }
    }
}

/// A batch split between two buffers takes its first rows from the replay and the rest from the
/// prior data, each row whole (its observation, action, reward and next observation from one
/// transition), and each buffer counts only its own draws.
fn split_batches_keep_rows_whole<B: Backend>(be: &B) {
    let fill = |n: usize, tag: f32| -> Replay<B> {
        let mut r = Replay::new(be, n, 3, 2).unwrap();
        // Every field of row i encodes (tag, i), so a mixed-up row shows.
        let obs: Vec<f32> = (0..n * 3).map(|k| tag + (k / 3) as f32 * 1e-3).collect();
        let act: Vec<f32> = (0..n * 2).map(|k| tag + (k / 2) as f32 * 1e-3).collect();
        let rew: Vec<f32> = (0..n).map(|i| tag + i as f32 * 1e-3).collect();
        r.push(be, &obs, &act, &rew, &vec![0.0; n], &obs).unwrap();
        r
    };
    let (mut real, mut prior) = (fill(41, 10.0), fill(29, 20.0));
    let mut batch = Batch::new(be, 37, 3, 2).unwrap();
    use swarmrl::rng::stream;
    real.sample_rows(be, 5, stream::REPLAY, &mut batch, 0..28).unwrap();
    prior.sample_rows(be, 5, stream::PRIOR, &mut batch, 28..37).unwrap();
    assert_eq!((real.sample_counter, prior.sample_counter), (28, 9));
    let rew = be.read(view(&batch.reward, 37)).unwrap();
    let obs = be.read(view(&batch.obs, 37 * 3)).unwrap();
    let act = be.read(view(&batch.act, 37 * 2)).unwrap();
    let next = be.read(view(&batch.next_obs, 37 * 3)).unwrap();
    for (r, &v) in rew.iter().enumerate() {
        let tag = if r < 28 { 10.0 } else { 20.0 };
        assert!((v - tag).abs() < 0.1, "row {r} came from the wrong buffer: {v}");
        for c in 0..3 {
            assert_eq!(obs[r * 3 + c], v, "row {r}'s observation is another transition's");
            assert_eq!(next[r * 3 + c], v, "row {r}'s next observation");
        }
        assert_eq!(act[r * 2], v, "row {r}'s action");
    }
    let distinct = |rows: &[f32]| {
        rows.iter().map(|v| v.to_bits()).collect::<std::collections::HashSet<_>>().len()
    };
    assert!(distinct(&rew[..28]) > 15 && distinct(&rew[28..]) > 4, "the draws are not spread");
    let err = real.sample_rows(be, 5, stream::REPLAY, &mut batch, 30..38).unwrap_err();
    assert!(format!("{err}").contains("rows 30..38"), "{err}");
}

/// The behaviour-cloning anchor holds the actor near the policy it started from: with a large
/// weight the deterministic actions move far less over the same updates than without it.
fn the_anchor_holds_the_actor_near_its_start<B: Backend>(be: &B) {
    let drift = |weight: f32| -> f64 {
        let (mut sac, mut replay, mut batch) = small_sac(be, 13);
        sac.cfg.bc_weight = weight;
        sac.cfg.bc_decay = 1_000_000;
        sac.set_anchor(be).unwrap();
        let probe = be.upload(&rand_vec(20 * 3, -1.0, 1.0, 77)).unwrap();
        let before = sac.act(be, view(&probe, 60), 20, false).unwrap();
        for _ in 0..120 {
            replay.sample(be, 13, &mut batch).unwrap();
            sac.update(be, &batch).unwrap();
        }
        let after = sac.act(be, view(&probe, 60), 20, false).unwrap();
        before.iter().zip(&after).map(|(a, b)| (a - b).abs() as f64).sum::<f64>() / 40.0
    };
    let (free, held) = (drift(0.0), drift(300.0));
    assert!(free > 0.01, "without the anchor the actor barely moved ({free})");
    assert!(held < 0.2 * free, "anchored drift {held} against {free} without");
}

/// The conservative term reaches the critics at the weight of its schedule: with a decay of
/// one actor update, the first update is that of the held weight, bit for bit, and the second
/// is that of no term at all from the same state; a held weight changes both.
fn the_conservative_term_follows_its_decay<B: Backend>(be: &B) {
    let run = |weight: f32, decay: u64, updates: usize| {
        let (_, mut replay, mut batch) = small_sac(be, 23);
        let mut cfg = small_sac_config(true);
        cfg.cql_weight = weight;
        cfg.cql_decay = decay;
        let mut sac = Sac::new(be, cfg, 3, 2, 4, 23).unwrap();
        for _ in 0..updates {
            replay.sample(be, 7, &mut batch).unwrap();
            sac.update(be, &batch).unwrap();
        }
        be.read(sac.critics[0].net.params_view()).unwrap()
    };
    assert_eq!(run(5.0, 1, 1), run(5.0, 0, 1), "the first update is at the full weight");
    assert_ne!(run(5.0, 0, 1), run(0.0, 0, 1), "the term changed nothing");
    assert_ne!(run(5.0, 1, 2), run(5.0, 0, 2), "the weight did not decay");
    // From the first update's state on, the decayed run's second update is a plain one: the
    // same as a run whose term is off from its second update (weight 5 falling over 1 update
    // is 0 there, as a weight of 0 is).
    let mut cfg = small_sac_config(true);
    cfg.cql_weight = 5.0;
    cfg.cql_decay = 1;
    let (_, mut replay, mut batch) = small_sac(be, 23);
    let mut sac = Sac::new(be, cfg, 3, 2, 4, 23).unwrap();
    replay.sample(be, 7, &mut batch).unwrap();
    sac.update(be, &batch).unwrap();
    sac.cfg.cql_weight = 0.0;
    replay.sample(be, 7, &mut batch).unwrap();
    sac.update(be, &batch).unwrap();
    let off = be.read(sac.critics[0].net.params_view()).unwrap();
    assert_eq!(run(5.0, 1, 2), off, "the second update still carried the term");
}

/// `actor_lr` moves the actor alone: after one update from the same start on the same batch,
/// the critics and α are those of the run without it, bit for bit, and every actor weight that
/// moved took Adam's first step, lr·g/(|g| + ε), at a tenth of its size.
fn the_actor_steps_at_its_own_learning_rate<B: Backend>(be: &B) {
    let step = |actor_lr: Option<f32>| {
        let (_, mut replay, mut batch) = small_sac(be, 21);
        let mut cfg = small_sac_config(true);
        cfg.actor_lr = actor_lr;
        let mut sac = Sac::new(be, cfg, 3, 2, 4, 21).unwrap();
        let before = sac_params(be, &sac);
        replay.sample(be, 5, &mut batch).unwrap();
        sac.update(be, &batch).unwrap();
        (before, sac_params(be, &sac))
    };
    let (start, same) = step(None);
    let (start_slow, slow) = step(Some(1e-4));
    assert_eq!(start, start_slow, "both runs start from the same weights");
    assert_eq!(same[1..], slow[1..], "the critics and α do not follow the actor's rate");
    let (mut moved, mut checked) = (0, 0);
    for ((w0, fast), slow) in start[0].iter().zip(&same[0]).zip(&slow[0]) {
        let (d_fast, d_slow) = ((fast - w0) as f64, (slow - w0) as f64);
        if d_fast.abs() > 5e-4 {
            checked += 1;
            let ratio = d_slow / d_fast;
            assert!((ratio - 0.1).abs() < 1e-2, "actor step ratio {ratio}, expected 0.1");
        }
        moved += (d_fast != 0.0) as usize;
    }
    assert!(
        checked > start[0].len() / 2,
        "{checked} of {} actor weights took a full step",
        start[0].len()
    );
    assert!(moved >= checked);
}

/// The actor's warm-up: its first step is a quarter of the full one over 4 updates (Adam's first
/// step is lr·ĝ/|ĝ|, so the ratio is the rates'), and the rate is full from the fourth update on.
fn the_actor_rate_warms_up<B: Backend>(be: &B) {
    let step = |warmup: u64| {
        let (_, mut replay, mut batch) = small_sac(be, 23);
        let mut cfg = small_sac_config(true);
        cfg.actor_lr_warmup = warmup;
        let mut sac = Sac::new(be, cfg, 3, 2, 4, 23).unwrap();
        let before = be.read(sac.actor.params_view()).unwrap();
        replay.sample(be, 5, &mut batch).unwrap();
        sac.update(be, &batch).unwrap();
        (before, be.read(sac.actor.params_view()).unwrap(), sac)
    };
    let (start, full, _) = step(0);
    let (_, warm, sac) = step(4);
    let lr = sac.cfg.lr;
    let rates: Vec<f32> = (0..6).map(|k| sac.actor_rate(k)).collect();
    assert_eq!(rates, [0.25 * lr, 0.5 * lr, 0.75 * lr, lr, lr, lr]);
    let mut checked = 0;
    for ((w0, f), w) in start.iter().zip(&full).zip(&warm) {
        let (d_full, d_warm) = ((f - w0) as f64, (w - w0) as f64);
        if d_full.abs() > 5e-4 {
            checked += 1;
            let ratio = d_warm / d_full;
            assert!((ratio - 0.25).abs() < 1e-2, "actor step ratio {ratio}, expected 0.25");
        }
    }
    assert!(
        checked > start.len() / 2,
        "{checked} of {} actor weights took a full step",
        start.len()
    );
}

/// With `actor_average`, the deterministic policy (acted and exported) is ψ̄ ← τ̄ψ + (1 − τ̄)ψ̄
/// over the actor's updates, folded here on the host in f64 from the actor's own parameters;
/// training itself is that of the same run without it, bit for bit.
fn the_deployed_policy_is_the_actors_average<B: Backend>(be: &B) {
    let tau = 0.3;
    let run = |average: f32| {
        let (_, mut replay, mut batch) = small_sac(be, 29);
        let mut cfg = small_sac_config(true);
        cfg.actor_average = average;
        let mut sac = Sac::new(be, cfg, 3, 2, 4, 29).unwrap();
        // A start that is not the constructor's, as a fine-tune's pretrained policy.
        let start = rand_vec(sac.actor.num_params(), -0.4, 0.4, 290);
        sac.set_actor_params(be, &start).unwrap();
        let mut want: Vec<f64> = start.iter().map(|&x| x as f64).collect();
        for _ in 0..6 {
            replay.sample(be, 5, &mut batch).unwrap();
            sac.update(be, &batch).unwrap();
            let actor = be.read(sac.actor.params_view()).unwrap();
            for (w, &p) in want.iter_mut().zip(&actor) {
                *w = tau as f64 * p as f64 + (1.0 - tau as f64) * *w;
            }
        }
        let obs = rand_vec(5 * 3, -1.0, 1.0, 291);
        let buf = be.upload(&obs).unwrap();
        let acted = sac.act(be, view(&buf, obs.len()), 5, false).unwrap();
        let exported = sac.export(be).unwrap();
        (sac, want, acted, exported)
    };
    let (avg, want, acted, exported) = run(tau);
    let (plain, _, plain_acted, plain_exported) = run(0.0);
    let actor = be.read(avg.actor.params_view()).unwrap();
    assert_eq!(actor, be.read(plain.actor.params_view()).unwrap(), "the average changed training");
    let got = be.read(avg.deployed().params_view()).unwrap();
    common::assert_close("ψ̄", &got, &want, 1e-6);
    // Where the actor moved, ψ̄ lies strictly between its start and the actor.
    let start = rand_vec(actor.len(), -0.4, 0.4, 290);
    let moved: Vec<usize> =
        (0..actor.len()).filter(|&i| (actor[i] - start[i]).abs() > 2e-3).collect();
    assert!(moved.len() > actor.len() / 3, "the actor moved at {} weights", moved.len());
    for &i in &moved {
        let (s, a, g) = (start[i], actor[i], got[i]);
        assert!(
            (g - s) * (a - s) > 0.0 && (g - s).abs() < (a - s).abs(),
            "ψ̄[{i}] {g}, ψ {a}, start {s}"
        );
    }
    assert_ne!(acted, plain_acted, "the deterministic action is the actor's, not the average's");
    assert_eq!(exported, avg.deployed().state_dict(be).unwrap());
    assert_ne!(exported, plain_exported);
    assert_eq!(plain_exported, plain.actor.state_dict(be).unwrap());
    let mut cfg = small_sac_config(true);
    cfg.actor_average = 1.5;
    let bad = Sac::new(be, cfg, 3, 2, 4, 29).err().expect("τ̄ = 1.5 was accepted");
    assert!(format!("{bad}").contains("actor_average"), "{bad}");
}

/// Pretraining on prior data with a critic-only warm-up moves the critics and leaves the actor
/// and α where they were.
fn pretraining_moves_only_the_critics<B: Backend>(be: &B) {
    use swarmrl::algo::offpolicy::{LoopConfig, OffPolicyLearner};
    let mut cfg = small_sac_config(true);
    cfg.actor_warmup = 30;
    let mut sac = Sac::new(be, cfg, 3, 1, 2, 8).unwrap();
    let actor = be.read(sac.actor.params_view()).unwrap();
    let critic = be.read(sac.critics[0].net.params_view()).unwrap();
    let mut sim = env::make("pendulum", 2, 8, &Randomization::none()).unwrap();
    let prior =
        swarmrl::algo::offpolicy::collect(be, &mut sac, sim.as_mut(), 101, 8, None, 1, 0.0, None)
            .unwrap();
    assert_eq!(prior.filled, 102, "whole vector steps of 2 envs");
    let mut env = env::make("pendulum", 1, 8, &Randomization::none()).unwrap();
    let lc =
        LoopConfig { steps: 100, buffer_size: 200, batch_size: 33, prior_fraction: 0.5, ..lcfg() };
    let mut learner = OffPolicyLearner::new(be, &mut sac, env.as_mut(), &lc).unwrap();
    learner.set_prior(prior).unwrap();
    learner.pretrain(be, 30).unwrap();
    drop(learner);
    assert_eq!(sac.updates(), 30);
    assert_eq!(be.read(sac.actor.params_view()).unwrap(), actor, "the actor moved");
    let moved = be.read(sac.critics[0].net.params_view()).unwrap();
    assert!(
        moved.iter().zip(&critic).any(|(a, b)| (a - b).abs() > 1e-4),
        "the critic did not learn"
    );
    let bad = LoopConfig { prior_fraction: 1.5, ..lcfg() }.validate().unwrap_err();
    assert!(format!("{bad}").contains("1.5"), "{bad}");
}

/// Evaluations during training run on envs of their own: the trained weights are those of the
/// same run without them, the curve has a point at step 0, every `every` steps and at the end,
/// and its last point is the final policy's evaluation.
fn evaluations_leave_training_unchanged<B: Backend>(be: &B) {
    use swarmrl::algo::offpolicy::{EvalPlan, LoopConfig, OffPolicyLearner};
    use swarmrl::train::session::{self, Session};
    let plan = EvalPlan {
        every: 120,
        episodes: 3,
        env: "pendulum".into(),
        randomization: Randomization::shifted(),
        seed: 99,
    };
    let run = |eval: Option<EvalPlan>| {
        let mut sac = Sac::new(be, small_sac_config(true), 3, 1, 3, 6).unwrap();
        let mut env = env::make("pendulum", 1, 6, &Randomization::none()).unwrap();
        let lc = LoopConfig {
            steps: 300,
            learning_starts: 50,
            buffer_size: 400,
            batch_size: 33,
            log_interval: 100,
            seed: 6,
            eval,
            ..lcfg()
        };
        let mut learner = OffPolicyLearner::new(be, &mut sac, env.as_mut(), &lc).unwrap();
        session::train(be, &mut learner, Session::new(lc.steps, &mut |_| Ok(()))).unwrap();
        let curve = learner.curve().to_vec();
        drop(learner);
        (be.read(sac.actor.params_view()).unwrap(), curve, sac)
    };
    let (plain, none, _) = run(None);
    let (watched, curve, mut sac) = run(Some(plan.clone()));
    assert!(none.is_empty());
    assert_eq!(plain, watched, "evaluating changed what was trained");
    let steps: Vec<u64> = curve.iter().map(|c| c.0).collect();
    assert_eq!(steps, [0, 120, 240, 300]);
    let buf = be.zeros(9).unwrap();
    let last = env::evaluate(
        &mut |o: &[f32], n: usize| {
            be.write(view(&buf, o.len()), o)?;
            sac.act(be, view(&buf, o.len()), n, false)
        },
        "pendulum",
        3,
        99,
        &plan.randomization,
    )
    .unwrap();
    assert_eq!(curve[3].1, last.mean);
    assert_ne!(curve[0].1, curve[3].1, "training did not change the evaluation");
}

/// Action noise is N(0, σ²) clipped to the action bounds, and σ = 0 leaves the actions and the
/// stream untouched, so a run without it draws what it drew before the setting existed.
#[test]
fn action_noise_is_clipped_gaussian_and_absent_at_zero() {
    use swarmrl::algo::offpolicy::{add_action_noise, LoopConfig};
    use swarmrl::rng::Stream;
    let mut s = Stream::new(11, 0x0F00_0003);
    let before = s.to_words();
    let mut a: Vec<f32> = (0..999).map(|i| (i as f32 / 499.0) - 1.0).collect();
    let kept = a.clone();
    add_action_noise(&mut a, 0.0, &mut s);
    assert_eq!(a, kept);
    assert_eq!(s.to_words(), before, "σ = 0 drew from the stream");
    // At 0 the noise is the Gaussian itself: its std is σ within sampling error (4001 draws).
    let mut z = vec![0.0f32; 4001];
    add_action_noise(&mut z, 0.3, &mut s);
    let m = z.iter().map(|&x| x as f64).sum::<f64>() / z.len() as f64;
    let sd = (z.iter().map(|&x| (x as f64 - m).powi(2)).sum::<f64>() / z.len() as f64).sqrt();
    assert!(m.abs() < 0.03 && (sd - 0.3).abs() < 0.02, "mean {m}, std {sd}");
    // Near a bound, some draws are clipped to it and none passes it.
    let mut hi = vec![0.95f32; 1001];
    add_action_noise(&mut hi, 0.3, &mut s);
    assert!(hi.iter().all(|&x| (-1.0..=1.0).contains(&x)));
    assert!(hi.iter().filter(|&&x| x == 1.0).count() > 300, "too few draws clipped");
    assert!(hi.iter().any(|&x| x < 0.8), "the noise did not spread the actions");
    let bad = LoopConfig { action_noise: -0.1, ..lcfg() }.validate().unwrap_err();
    assert!(format!("{bad}").contains("-0.1"), "{bad}");
}

/// The conservative weight falls linearly over `cql_decay` actor updates and is held without
/// a decay.
#[test]
fn the_conservative_weight_decays_linearly() {
    use swarmrl::algo::sac::conservative_weight;
    assert_eq!(conservative_weight(5.0, 0.0, 0, 123_456), 5.0);
    assert_eq!(conservative_weight(5.0, 0.0, 400, 0), 5.0);
    assert_eq!(conservative_weight(5.0, 0.0, 400, 100), 3.75);
    assert_eq!(conservative_weight(5.0, 0.0, 400, 399), 5.0 * (1.0 - 399.0 / 400.0));
    assert_eq!(conservative_weight(5.0, 0.0, 400, 400), 0.0);
    assert_eq!(conservative_weight(5.0, 0.0, 400, 9_000), 0.0);
    // Toward a weight it then holds.
    assert_eq!(conservative_weight(5.0, 1.0, 400, 100), 4.0);
    assert_eq!(conservative_weight(5.0, 1.0, 400, 400), 1.0);
    assert_eq!(conservative_weight(5.0, 1.0, 400, 9_000), 1.0);
}
