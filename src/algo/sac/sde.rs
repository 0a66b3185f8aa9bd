//! gSDE exploration for SAC (Raffin et al. 2022, "Smooth Exploration for Robotic Reinforcement
//! Learning", CoRL), as Stable-Baselines3's SAC defines it: the pre-squash action is
//! u = μ(s) + f(s)·θ with f(s) the actor's last hidden features (detached), θ = e^L ⊙ Z, L a
//! learned log σ matrix `[features, A]` and Z standard normal. Given s, u is Gaussian with
//! σ_j(s)² = Σ_i f_i² e^{2 L_ij} (+ SB3's ε), so log π(a|s) = Σ_j log N(u_j; μ_j, σ_j(s)²) −
//! Σ_j log(1 − tanh²u_j), and the deterministic action stays tanh(μ(s)).
//!
//! Collection holds one Z per env, redrawn for every env every `sde_sample_freq` vector steps,
//! or, with 0, for one env at the start of each of its episodes. Training draws one Z
//! for the whole batch before every gradient step (SB3's `actor.reset_noise()`), shared by the
//! passes over s and s′, and the actor loss reaches L through θ and through σ(s). Both draws
//! come from host streams, so the GPU and the CPU explore alike and a resumed run draws what
//! the uninterrupted one would.

use crate::backend::{view, Backend, Sde, Squash, View};
use crate::checkpoint::Snapshot;
use crate::error::{Error, Result};
use crate::nn::{Adam, AdamConfig, Cache};
use crate::rng::{stream, Stream};

/// L's starting value: SB3's SAC `log_std_init` with gSDE.
pub const LOG_STD_INIT: f32 = -3.0;

/// L with its gradient and optimiser, the exploration draws and their streams.
pub(crate) struct SacSde<B: Backend> {
    /// Width of f(s), the actor's last hidden layer.
    pub(crate) latent: usize,
    act_dim: usize,
    /// The index of that layer among the actor's outputs.
    layer: usize,
    /// `sde_sample_freq`.
    every: usize,
    pub(crate) log_std: B::Buffer,
    grad: B::Buffer,
    opt: Adam<B>,
    /// Collection's Z, one per env `[rows, latent, A]`, and which envs draw anew at their next
    /// step (each at the start, and with `every = 0` after its episode ends).
    pub(crate) z_explore: B::Buffer,
    fresh: Vec<bool>,
    /// Vector steps explored so far.
    steps: u64,
    pub(crate) explore_rng: Stream,
    /// The update's Z `[latent, A]`, spread over the batch `[batch, latent, A]` by a gather of
    /// row 0 (`zero_rows`).
    z_update: B::Buffer,
    pub(crate) z_batch: B::Buffer,
    zero_rows: B::Buffer,
    pub(crate) update_rng: Stream,
    /// dL/dε `[batch, A]`.
    d_noise: B::Buffer,
}

impl<B: Backend> SacSde<B> {
    /// `hidden`: the actor's hidden widths; `rows`: the most envs one exploring call carries.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn new(
        be: &B,
        hidden: &[usize],
        act_dim: usize,
        every: usize,
        opt: AdamConfig,
        rows: usize,
        batch: usize,
        seed: u64,
    ) -> Result<Self> {
        let latent = *hidden.last().ok_or_else(|| {
            Error::Config("sac.use_sde needs a hidden layer for its features".into())
        })?;
        let n = latent * act_dim;
        Ok(SacSde {
            latent,
            act_dim,
            layer: hidden.len() - 1,
            every,
            log_std: be.upload(&vec![LOG_STD_INIT; n])?,
            grad: be.zeros(n)?,
            opt: Adam::new(be, opt, n)?,
            z_explore: be.zeros(rows * n)?,
            fresh: vec![true; rows],
            steps: 0,
            explore_rng: Stream::new(seed, stream::SDE),
            z_update: be.zeros(n)?,
            z_batch: be.zeros(batch * n)?,
            zero_rows: be.zeros(batch)?,
            update_rng: Stream::new(seed, stream::SDE_UPDATE),
            d_noise: be.zeros(batch * act_dim)?,
        })
    }

    /// Whether the draws follow the steps alone, so that a loop that does not report episode
    /// ends may explore.
    pub(crate) fn needs_episode_ends(&self) -> bool {
        self.every == 0
    }

    pub(crate) fn episode_ended(&mut self, env: usize) {
        if self.every == 0 {
            if let Some(f) = self.fresh.get_mut(env) {
                *f = true;
            }
        }
    }

    fn shape(&self, rows: usize) -> Sde {
        Sde { rows, latent: self.latent, dim: self.act_dim }
    }

    fn features<'c>(&self, cache: &'c Cache<B>) -> View<'c, B::Buffer> {
        cache.layer_output(self.layer, self.latent)
    }

    /// One exploring step of `rows` envs from the actor's pass in `cache`: redraws the Z that
    /// are due, then writes a = tanh(μ + f·θ) and ξ = ε/σ(s). The cache's log σ half becomes
    /// log σ(s).
    pub(crate) fn explore(
        &mut self,
        be: &B,
        cache: &Cache<B>,
        rows: usize,
        action: View<B::Buffer>,
        noise: View<B::Buffer>,
    ) -> Result<()> {
        if rows > self.fresh.len() {
            let msg = format!("exploration matrices for {} envs, not {rows}", self.fresh.len());
            return Err(Error::shape("sac gSDE", msg));
        }
        let n = self.latent * self.act_dim;
        let due_all = self.every > 0 && self.steps.is_multiple_of(self.every as u64);
        for e in 0..rows {
            if due_all || self.fresh[e] {
                let z: Vec<f32> = (0..n).map(|_| self.explore_rng.normal()).collect();
                be.write(View::new(&self.z_explore, e * n, n), &z)?;
                self.fresh[e] = false;
            }
        }
        self.steps += 1;
        let (p, f, l) = (self.shape(rows), self.features(cache), view(&self.log_std, n));
        be.sde_log_std(p, f, l, cache.output())?;
        be.sde_sample(
            p,
            Squash::Tanh,
            f,
            l,
            view(&self.z_explore, rows * n),
            cache.output(),
            action,
            noise,
        )
    }

    /// Draws the Z of the next gradient step, one for its `batch` rows.
    pub(crate) fn resample(&mut self, be: &B, batch: usize) -> Result<()> {
        let n = self.latent * self.act_dim;
        let z: Vec<f32> = (0..n).map(|_| self.update_rng.normal()).collect();
        be.write(view(&self.z_update, n), &z)?;
        be.gather_index(n, view(&self.zero_rows, batch), view(&self.z_update, n), self.z(batch))
    }

    fn z(&self, batch: usize) -> View<'_, B::Buffer> {
        view(&self.z_batch, batch * self.latent * self.act_dim)
    }

    /// The update's sample from the actor's pass over `batch` rows in `cache`: the action, its
    /// log π and ξ, with the Z of [`SacSde::resample`].
    pub(crate) fn sample(
        &self,
        be: &B,
        cache: &Cache<B>,
        batch: usize,
        action: View<B::Buffer>,
        log_prob: View<B::Buffer>,
        noise: View<B::Buffer>,
    ) -> Result<()> {
        let n = self.latent * self.act_dim;
        let (p, f, l) = (self.shape(batch), self.features(cache), view(&self.log_std, n));
        be.sde_log_std(p, f, l, cache.output())?;
        be.sde_sample(p, Squash::Tanh, f, l, self.z(batch), cache.output(), action, noise)?;
        be.sde_tanh_log_prob(p, cache.output(), noise, log_prob)
    }

    /// From dL/da and dL/d(log π) of [`SacSde::sample`]'s rows: writes dL/dμ into the cache's
    /// output gradient (its log σ half zero: the features are detached, and the network's log
    /// σ outputs unused), and steps L by its gradient through σ(s) and through θ.
    pub(crate) fn backward(
        &mut self,
        be: &B,
        cache: &Cache<B>,
        batch: usize,
        noise: View<B::Buffer>,
        d_action: View<B::Buffer>,
        d_log_prob: View<B::Buffer>,
    ) -> Result<()> {
        let n = self.latent * self.act_dim;
        let p = self.shape(batch);
        let (f, l, g) = (self.features(cache), view(&self.log_std, n), view(&self.grad, n));
        let d_noise = view(&self.d_noise, batch * self.act_dim);
        let (heads, d_heads) = (cache.output(), cache.output_grad());
        be.sde_tanh_backward(p, heads, noise, d_action, d_log_prob, d_heads, d_noise)?;
        be.sde_log_std_backward(p, f, l, heads, d_heads, g)?;
        be.sde_noise_backward(p, f, l, self.z(batch), d_noise, g)?;
        self.opt.step(be, l, g)
    }

    pub(crate) fn save(&self, be: &B, snap: &mut Snapshot) -> Result<()> {
        let n = self.latent * self.act_dim;
        snap.put_f32("sde.log_std", be.read(view(&self.log_std, n))?);
        self.opt.save(be, snap, "sde.opt")?;
        snap.put_f32("sde.z", be.read(view(&self.z_explore, self.fresh.len() * n))?);
        snap.put_f32("sde.fresh", self.fresh.iter().map(|&f| f as u32 as f32).collect());
        snap.put_u64("sde.steps", self.steps);
        snap.put_stream("sde.explore_rng", &self.explore_rng);
        snap.put_stream("sde.update_rng", &self.update_rng);
        Ok(())
    }

    pub(crate) fn load(&mut self, be: &B, snap: &Snapshot) -> Result<()> {
        let n = self.latent * self.act_dim;
        be.write(view(&self.log_std, n), snap.f32("sde.log_std", n)?)?;
        self.opt.load(be, snap, "sde.opt")?;
        let rows = self.fresh.len();
        be.write(view(&self.z_explore, rows * n), snap.f32("sde.z", rows * n)?)?;
        let fresh = snap.f32("sde.fresh", rows)?;
        self.fresh.iter_mut().zip(fresh).for_each(|(f, &v)| *f = v != 0.0);
        self.steps = snap.u64("sde.steps")?;
        self.explore_rng = snap.stream("sde.explore_rng")?;
        self.update_rng = snap.stream("sde.update_rng")?;
        Ok(())
    }
}
