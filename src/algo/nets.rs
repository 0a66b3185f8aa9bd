//! The networks the off-policy algorithms share: a Q-critic with its target copy, and the
//! plumbing to run it on a batch and get ∇ₐQ back.
//!
//! The action enters either at the input, Q([s, a]) (Fujimoto et al. 2018), or after the first
//! hidden layer, Q([relu(W₁s + b₁), a]) (Lillicrap et al. 2015, Section 7: "actions were not
//! included until the 2nd hidden layer of Q"), DDPG's own critic.

use crate::backend::{view, Activation, Backend, Columns, View};
use crate::checkpoint::Snapshot;
use crate::error::{Error, Result};
use crate::nn::{Adam, AdamConfig, Cache, Init, Mlp, MlpSpec};

/// Where the critic takes the action.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ActionInput {
    Input,
    FirstHidden,
}

impl ActionInput {
    pub fn parse(key: &str, s: &str) -> Result<Self> {
        match s {
            "input" => Ok(ActionInput::Input),
            "first_hidden" => Ok(ActionInput::FirstHidden),
            _ => Err(Error::Config(format!(
                "{key} must be \"input\" or \"first_hidden\", got \"{s}\""
            ))),
        }
    }
}

/// The first layer on s alone, when the action joins after it.
pub struct ObsLayer<B: Backend> {
    pub net: Mlp<B>,
    pub target: Mlp<B>,
    pub opt: Adam<B>,
    pub cache: Cache<B>,
    pub obs: B::Buffer,
}

pub struct Critic<B: Backend> {
    /// Q over [s, a], or over [h₁, a] with `first`.
    pub net: Mlp<B>,
    pub target: Mlp<B>,
    pub opt: Adam<B>,
    pub cache: Cache<B>,
    pub first: Option<ObsLayer<B>>,
    /// The rows `net` reads ([s, a] or [h₁, a]), and dL/d of them.
    pub input: B::Buffer,
    pub d_input: B::Buffer,
    pub obs_dim: usize,
    pub act_dim: usize,
    /// Width of the part before the action: obs_dim, or h₁.
    lead: usize,
}

fn with_target<B: Backend>(
    be: &B,
    sizes: &[usize],
    out: Activation,
    layer_norm: bool,
    seed: u64,
    stream: u32,
) -> Result<(Mlp<B>, Mlp<B>)> {
    let spec = MlpSpec::new(sizes, Activation::Relu, out);
    let spec = if layer_norm { spec.with_layer_norm() } else { spec };
    let net = Mlp::new(be, spec.clone(), Init::TorchDefault, seed, stream)?;
    // The target starts as an exact copy (Lillicrap et al. 2015, Algorithm 1).
    let target = Mlp::from_params(be, spec, &be.read(net.params_view())?)?;
    Ok((net, target))
}

impl<B: Backend> Critic<B> {
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        be: &B,
        obs_dim: usize,
        act_dim: usize,
        hidden: &[usize],
        action_input: ActionInput,
        layer_norm: bool,
        opt: AdamConfig,
        batch: usize,
        seed: u64,
        stream: u32,
    ) -> Result<Self> {
        let (first, lead, rest) = match action_input {
            ActionInput::Input => (None, obs_dim, hidden),
            ActionInput::FirstHidden => {
                let Some((&h1, rest)) = hidden.split_first() else {
                    return Err(Error::Config("a critic that takes the action after its first hidden layer needs at least one hidden layer".into()));
                };
                let (net, target) =
                    with_target(be, &[obs_dim, h1], Activation::Relu, false, seed, stream + 0x80)?;
                let layer = ObsLayer {
                    opt: Adam::new(be, opt, net.num_params())?,
                    cache: net.cache(be, batch)?,
                    net,
                    target,
                    obs: be.zeros(batch * obs_dim)?,
                };
                (Some(layer), h1, rest)
            }
        };
        let sizes: Vec<usize> =
            std::iter::once(lead + act_dim).chain(rest.iter().copied()).chain([1]).collect();
        if layer_norm && first.is_some() {
            return Err(Error::Config(
                "LayerNorm critics take the action at the input, not after the first layer".into(),
            ));
        }
        let (net, target) =
            with_target(be, &sizes, Activation::Identity, layer_norm, seed, stream)?;
        Ok(Critic {
            opt: Adam::new(be, opt, net.num_params())?,
            cache: net.cache(be, batch)?,
            net,
            target,
            first,
            input: be.zeros(batch * (lead + act_dim))?,
            d_input: be.zeros(batch * (lead + act_dim))?,
            obs_dim,
            act_dim,
            lead,
        })
    }

    fn width(&self) -> usize {
        self.lead + self.act_dim
    }

    /// Takes the batch's observations and actions.
    pub fn set_input(
        &self,
        be: &B,
        obs: View<B::Buffer>,
        act: View<B::Buffer>,
        batch: usize,
    ) -> Result<()> {
        let w = self.width();
        let input = view(&self.input, batch * w);
        match &self.first {
            None => be.copy_cols(
                Columns {
                    rows: batch,
                    width: self.obs_dim,
                    src_cols: self.obs_dim,
                    src_col: 0,
                    dst_cols: w,
                    dst_col: 0,
                    accumulate: false,
                },
                obs,
                input,
            )?,
            Some(f) => be.copy(obs, view(&f.obs, batch * self.obs_dim))?,
        }
        be.copy_cols(
            Columns {
                rows: batch,
                width: self.act_dim,
                src_cols: self.act_dim,
                src_col: 0,
                dst_cols: w,
                dst_col: self.lead,
                accumulate: false,
            },
            act,
            input,
        )
    }

    /// With the action after the first layer: h₁ of `layer` (online or target) into the input.
    fn lead_in(&mut self, be: &B, batch: usize, target: bool) -> Result<()> {
        let w = self.width();
        if let Some(f) = &mut self.first {
            let obs = view(&f.obs, batch * self.obs_dim);
            if target {
                f.target.forward(be, obs, batch, &mut f.cache)?;
            } else {
                f.net.forward(be, obs, batch, &mut f.cache)?;
            }
            be.copy_cols(
                Columns {
                    rows: batch,
                    width: self.lead,
                    src_cols: self.lead,
                    src_col: 0,
                    dst_cols: w,
                    dst_col: 0,
                    accumulate: false,
                },
                f.cache.output(),
                view(&self.input, batch * w),
            )?;
        }
        Ok(())
    }

    /// Q(s, a) of the online network on the current input; the result is `self.cache.output()`.
    pub fn forward(&mut self, be: &B, batch: usize) -> Result<()> {
        self.lead_in(be, batch, false)?;
        let x = view(&self.input, batch * self.width());
        self.net.forward(be, x, batch, &mut self.cache)
    }

    /// Q⁻(s, a) of the target network on the current input, written into `out`.
    pub fn forward_target(&mut self, be: &B, batch: usize, out: View<B::Buffer>) -> Result<()> {
        self.lead_in(be, batch, true)?;
        let x = view(&self.input, batch * self.width());
        self.target.forward(be, x, batch, &mut self.cache)?;
        be.copy(self.cache.output(), out)
    }

    /// Backpropagates `cache.output_grad()` through the last online `forward`: parameter
    /// gradients, and dL/d(input) when `with_dx` (always, with the action after the first layer,
    /// whose gradient flows on into that layer).
    pub fn backward(&mut self, be: &B, batch: usize, with_dx: bool) -> Result<()> {
        self.backward_adding(be, batch, with_dx, false)
    }

    /// [`Critic::backward`], adding the parameter gradients to those already held when
    /// `accumulate` (a loss with two passes over different inputs).
    pub fn backward_adding(
        &mut self,
        be: &B,
        batch: usize,
        with_dx: bool,
        accumulate: bool,
    ) -> Result<()> {
        let w = self.width();
        let x = view(&self.input, batch * w);
        let dx = (with_dx || self.first.is_some()).then(|| view(&self.d_input, batch * w));
        self.net.backward(be, x, &mut self.cache, dx, accumulate)?;
        if let Some(f) = &mut self.first {
            be.copy_cols(
                Columns {
                    rows: batch,
                    width: self.lead,
                    src_cols: w,
                    src_col: 0,
                    dst_cols: self.lead,
                    dst_col: 0,
                    accumulate: false,
                },
                view(&self.d_input, batch * w),
                f.cache.output_grad(),
            )?;
            let obs = view(&f.obs, batch * self.obs_dim);
            f.net.backward(be, obs, &mut f.cache, None, accumulate)?;
        }
        Ok(())
    }

    /// dL/d(input) alone, for ∇ₐQ in the actor's update: no critic weight gradient, and with
    /// the action after the first layer no pass through that layer, whose input is s alone.
    pub fn backward_input(&mut self, be: &B, batch: usize) -> Result<()> {
        let w = self.width();
        let x = view(&self.input, batch * w);
        self.net.backward_input(be, x, &mut self.cache, view(&self.d_input, batch * w))
    }

    /// Adds (or copies) the action part of dL/d(input) into `d_act`.
    pub fn action_grad(
        &self,
        be: &B,
        batch: usize,
        d_act: View<B::Buffer>,
        accumulate: bool,
    ) -> Result<()> {
        let w = self.width();
        be.copy_cols(
            Columns {
                rows: batch,
                width: self.act_dim,
                src_cols: w,
                src_col: self.lead,
                dst_cols: self.act_dim,
                dst_col: 0,
                accumulate,
            },
            view(&self.d_input, batch * w),
            d_act,
        )
    }

    pub fn step(&mut self, be: &B) -> Result<()> {
        self.opt.step(be, self.net.params_view(), self.net.grads_view())?;
        if let Some(f) = &mut self.first {
            f.opt.step(be, f.net.params_view(), f.net.grads_view())?;
        }
        Ok(())
    }

    /// The online and target networks and the optimiser, under `name`.
    pub fn save(&self, be: &B, snap: &mut Snapshot, name: &str) -> Result<()> {
        self.net.save(be, snap, &format!("{name}.net"))?;
        self.target.save(be, snap, &format!("{name}.target"))?;
        self.opt.save(be, snap, &format!("{name}.opt"))?;
        if let Some(f) = &self.first {
            f.net.save(be, snap, &format!("{name}.first.net"))?;
            f.target.save(be, snap, &format!("{name}.first.target"))?;
            f.opt.save(be, snap, &format!("{name}.first.opt"))?;
        }
        Ok(())
    }

    pub fn load(&mut self, be: &B, snap: &Snapshot, name: &str) -> Result<()> {
        self.net.load(be, snap, &format!("{name}.net"))?;
        self.target.load(be, snap, &format!("{name}.target"))?;
        self.opt.load(be, snap, &format!("{name}.opt"))?;
        if let Some(f) = &mut self.first {
            f.net.load(be, snap, &format!("{name}.first.net"))?;
            f.target.load(be, snap, &format!("{name}.first.target"))?;
            f.opt.load(be, snap, &format!("{name}.first.opt"))?;
        }
        Ok(())
    }

    pub fn soft_update(&self, be: &B, tau: f32) -> Result<()> {
        be.polyak(tau, self.net.params_view(), self.target.params_view())?;
        if let Some(f) = &self.first {
            be.polyak(tau, f.net.params_view(), f.target.params_view())?;
        }
        Ok(())
    }
}
