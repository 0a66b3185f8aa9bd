//! The networks the off-policy algorithms share: a Q-critic over [s, a] with its target copy,
//! and the plumbing to run it on a batch and get ∇ₐQ back.

use crate::backend::{Activation, Backend, View};
use crate::error::Result;
use crate::nn::{Adam, AdamConfig, Cache, Init, Mlp, MlpSpec};

/// Q(s, a) with the action concatenated at the input (Fujimoto et al. 2018's critic).
pub struct Critic<B: Backend> {
    pub net: Mlp<B>,
    pub target: Mlp<B>,
    pub opt: Adam<B>,
    pub cache: Cache<B>,
    /// [s, a] for the batch being evaluated, and dL/d[s, a].
    pub input: B::Buffer,
    pub d_input: B::Buffer,
    pub obs_dim: usize,
    pub act_dim: usize,
}

impl<B: Backend> Critic<B> {
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        be: &B,
        obs_dim: usize,
        act_dim: usize,
        hidden: &[usize],
        opt: AdamConfig,
        batch: usize,
        seed: u64,
        stream: u32,
    ) -> Result<Self> {
        let mut sizes = vec![obs_dim + act_dim];
        sizes.extend_from_slice(hidden);
        sizes.push(1);
        let spec = MlpSpec::new(&sizes, Activation::Relu, Activation::Identity);
        let net = Mlp::new(be, spec.clone(), Init::TorchDefault, seed, stream)?;
        // The target starts as an exact copy (Lillicrap et al. 2015, Algorithm 1).
        let target = Mlp::from_params(be, spec, &be.read(net.params_view())?)?;
        Ok(Critic {
            opt: Adam::new(be, opt, net.num_params())?,
            cache: net.cache(be, batch)?,
            net,
            target,
            input: be.zeros(batch * (obs_dim + act_dim))?,
            d_input: be.zeros(batch * (obs_dim + act_dim))?,
            obs_dim,
            act_dim,
        })
    }

    fn in_view(&self, batch: usize) -> View<'_, B::Buffer> {
        View::new(&self.input, 0, batch * (self.obs_dim + self.act_dim))
    }

    /// Writes [obs, act] into the critic's input buffer.
    pub fn set_input(
        &self,
        be: &B,
        obs: View<B::Buffer>,
        act: View<B::Buffer>,
        batch: usize,
    ) -> Result<()> {
        let w = self.obs_dim + self.act_dim;
        be.copy_cols(batch, self.obs_dim, obs, self.obs_dim, 0, self.in_view(batch), w, 0, false)?;
        be.copy_cols(
            batch,
            self.act_dim,
            act,
            self.act_dim,
            0,
            self.in_view(batch),
            w,
            self.obs_dim,
            false,
        )
    }

    /// Q(s, a) of the online network on the current input; the result is `self.cache.output()`.
    pub fn forward(&mut self, be: &B, batch: usize) -> Result<()> {
        let x = View::new(&self.input, 0, batch * (self.obs_dim + self.act_dim));
        self.net.forward(be, x, batch, &mut self.cache)
    }

    /// Q⁻(s, a) of the target network on the current input, written into `out`.
    pub fn forward_target(&mut self, be: &B, batch: usize, out: View<B::Buffer>) -> Result<()> {
        let x = View::new(&self.input, 0, batch * (self.obs_dim + self.act_dim));
        self.target.forward(be, x, batch, &mut self.cache)?;
        be.copy(self.cache.output(), out)
    }

    /// Backpropagates `cache.output_grad()`: parameter gradients, and dL/d[s, a] when `with_dx`.
    pub fn backward(&mut self, be: &B, batch: usize, with_dx: bool) -> Result<()> {
        let w = self.obs_dim + self.act_dim;
        let x = View::new(&self.input, 0, batch * w);
        let dx = with_dx.then(|| View::new(&self.d_input, 0, batch * w));
        self.net.backward(be, x, &mut self.cache, dx, false)
    }

    /// Adds (or copies) the action part of dL/d[s, a] into `d_act`.
    pub fn action_grad(
        &self,
        be: &B,
        batch: usize,
        d_act: View<B::Buffer>,
        accumulate: bool,
    ) -> Result<()> {
        let w = self.obs_dim + self.act_dim;
        be.copy_cols(
            batch,
            self.act_dim,
            View::new(&self.d_input, 0, batch * w),
            w,
            self.obs_dim,
            d_act,
            self.act_dim,
            0,
            accumulate,
        )
    }

    pub fn step(&mut self, be: &B) -> Result<()> {
        self.opt.step(be, self.net.params_view(), self.net.grads_view())
    }

    pub fn soft_update(&self, be: &B, tau: f32) -> Result<()> {
        be.polyak(tau, self.net.params_view(), self.target.params_view())
    }
}
