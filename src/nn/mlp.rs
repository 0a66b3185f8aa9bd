//! The multilayer perceptron: any depth and width, one flat parameter buffer.
//!
//! Layout: layer l's weight `[out, inp]` row-major, then its bias `[out]`, layer after layer.
//! That is exactly the order and shape of a PyTorch `nn.Sequential(Linear, act, Linear, ...)`
//! state_dict (`0.weight`, `0.bias`, `2.weight`, ...), so export is a copy.
//!
//! With [`MlpSpec::layer_norm`], each hidden layer is `Linear → LayerNorm → act` (the critics of
//! RLPD, Ball et al. 2023), and the norm's γ `[out]` and β `[out]` follow that layer's bias: the
//! order of `nn.Sequential(Linear, LayerNorm, act, Linear, ...)` (`0.weight`, `0.bias`,
//! `1.weight` = γ, `1.bias` = β, `3.weight`, ...). The output layer has no norm.

use crate::backend::{
    Activation, Backend, LayerNorm, LayerNormBackward, Linear, LinearBackward, View,
};
use crate::checkpoint::Snapshot;
use crate::error::{Error, Result};
use crate::rng::Stream;

#[derive(Clone, Debug, PartialEq)]
pub struct MlpSpec {
    /// Layer widths from input to output, e.g. `[3, 256, 256, 1]`.
    pub sizes: Vec<usize>,
    pub hidden: Activation,
    pub output: Activation,
    /// Normalise each hidden layer's pre-activation over its units (LayerNorm with learned γ
    /// and β, PyTorch's eps of 1e-5) before the hidden activation.
    pub layer_norm: bool,
}

impl MlpSpec {
    /// A plain MLP: no layer norm.
    pub fn new(sizes: &[usize], hidden: Activation, output: Activation) -> Self {
        MlpSpec { sizes: sizes.to_vec(), hidden, output, layer_norm: false }
    }
    /// The same network with a LayerNorm in every hidden layer.
    pub fn with_layer_norm(mut self) -> Self {
        self.layer_norm = true;
        self
    }
    pub fn inp(&self) -> usize {
        self.sizes[0]
    }
    pub fn out(&self) -> usize {
        *self.sizes.last().expect("an MlpSpec has at least two sizes")
    }
    pub fn num_params(&self) -> usize {
        let linear: usize = self.sizes.windows(2).map(|w| w[0] * w[1] + w[1]).sum();
        let hidden = self.sizes.get(1..self.sizes.len().saturating_sub(1)).unwrap_or(&[]);
        linear + if self.layer_norm { hidden.iter().map(|&h| 2 * h).sum() } else { 0 }
    }
}

/// How the parameters start.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Init {
    /// PyTorch's `nn.Linear` default: W, b ~ U(−1/√inp, 1/√inp) (Kaiming-uniform with a = √5).
    TorchDefault,
    /// Orthogonal W with the given gain per layer (hidden, output) and zero bias, as in the PPO
    /// implementations surveyed by Andrychowicz et al. 2021 (gain √2 hidden, 0.01 policy head).
    Orthogonal { hidden_gain: f32, output_gain: f32 },
}

/// Where one layer's parameters sit in the flat buffer, and its activation. A layer with a norm
/// computes `act(LayerNorm(x Wᵀ + b))`, the linear part without an activation of its own.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LayerLayout {
    pub inp: usize,
    pub out: usize,
    pub w_off: usize,
    pub b_off: usize,
    /// The norm's γ `[out]`, followed by its β `[out]`, for a hidden layer with a norm.
    pub ln_off: Option<usize>,
    pub act: Activation,
}

impl LayerLayout {
    /// The activation the linear part applies itself: none when a norm follows it.
    fn linear_act(&self) -> Activation {
        if self.ln_off.is_some() {
            Activation::Identity
        } else {
            self.act
        }
    }
    /// The norm over `batch` rows of this layer, with the layer's activation fused.
    fn norm(&self, batch: usize) -> LayerNorm {
        LayerNorm::new(batch, self.out, self.act)
    }
}

pub struct Mlp<B: Backend> {
    pub spec: MlpSpec,
    pub layers: Vec<LayerLayout>,
    pub params: B::Buffer,
    pub grads: B::Buffer,
}

/// Activations of one forward pass, kept for the backward pass, and the gradient scratch.
pub struct Cache<B: Backend> {
    capacity: usize,
    batch: usize,
    outputs: Vec<B::Buffer>,
    grads: Vec<B::Buffer>,
    /// Per layer, the norm's buffers where it has one.
    norms: Vec<Option<NormCache<B>>>,
    out_w: usize,
}

/// What a layer norm keeps between the passes: its input `z` (the linear part's output, before
/// the norm), its row statistics `[batch, 2]`, and dL/dz for the linear part's backward pass.
struct NormCache<B: Backend> {
    z: B::Buffer,
    stats: B::Buffer,
    dz: B::Buffer,
}

impl<B: Backend> Cache<B> {
    /// The batch of the last forward pass.
    pub fn batch(&self) -> usize {
        self.batch
    }
    /// The network's output `[batch, out]` after `forward`.
    pub fn output(&self) -> View<'_, B::Buffer> {
        let last = self.outputs.last().expect("an MLP has at least one layer");
        View::new(last, 0, self.batch * self.out_width())
    }
    /// Where the caller writes dL/d(output) before `backward`; overwritten by it.
    pub fn output_grad(&self) -> View<'_, B::Buffer> {
        let last = self.grads.last().expect("an MLP has at least one layer");
        View::new(last, 0, self.batch * self.out_width())
    }
    /// The output of hidden layer `l` (after its norm, where it has one, and its activation).
    pub fn layer_output(&self, l: usize, width: usize) -> View<'_, B::Buffer> {
        View::new(&self.outputs[l], 0, self.batch * width)
    }
    fn out_width(&self) -> usize {
        self.out_w
    }
}

impl<B: Backend> Mlp<B> {
    pub fn new(be: &B, spec: MlpSpec, init: Init, seed: u64, stream: u32) -> Result<Self> {
        let host = Self::init_params(&spec, init, seed, stream)?;
        Self::from_params(be, spec, &host)
    }

    /// Builds the network around given parameters (a checkpoint or an export being read back).
    pub fn from_params(be: &B, spec: MlpSpec, params: &[f32]) -> Result<Self> {
        if spec.sizes.len() < 2 || spec.sizes.contains(&0) {
            return Err(Error::Config(format!(
                "an MLP needs at least an input and an output width, all positive; got {:?}",
                spec.sizes
            )));
        }
        if params.len() != spec.num_params() {
            return Err(Error::shape(
                "Mlp::from_params",
                format!(
                    "{} parameters given, network {:?} has {}",
                    params.len(),
                    spec.sizes,
                    spec.num_params()
                ),
            ));
        }
        let layers = Self::layout(&spec);
        Ok(Mlp { params: be.upload(params)?, grads: be.zeros(params.len())?, layers, spec })
    }

    pub fn layout(spec: &MlpSpec) -> Vec<LayerLayout> {
        let n = spec.sizes.len() - 1;
        let mut off = 0;
        (0..n)
            .map(|l| {
                let (inp, out) = (spec.sizes[l], spec.sizes[l + 1]);
                let w_off = off;
                let b_off = w_off + inp * out;
                off = b_off + out;
                let last = l + 1 == n;
                let ln_off = (spec.layer_norm && !last).then_some(off);
                if ln_off.is_some() {
                    off += 2 * out;
                }
                let act = if last { spec.output } else { spec.hidden };
                LayerLayout { inp, out, w_off, b_off, ln_off, act }
            })
            .collect()
    }

    pub fn init_params(spec: &MlpSpec, init: Init, seed: u64, stream: u32) -> Result<Vec<f32>> {
        let mut host = vec![0.0f32; spec.num_params()];
        let layers = Self::layout(spec);
        let n = layers.len();
        for (l, ly) in layers.iter().enumerate() {
            // Each layer draws from its own stream so that widths elsewhere do not shift it.
            let mut s = Stream::new(seed, stream.wrapping_add(l as u32));
            match init {
                Init::TorchDefault => {
                    let bound = 1.0 / (ly.inp as f32).sqrt();
                    for v in &mut host[ly.w_off..ly.b_off + ly.out] {
                        *v = s.uniform(-bound, bound);
                    }
                }
                Init::Orthogonal { hidden_gain, output_gain } => {
                    let gain = if l + 1 == n { output_gain } else { hidden_gain };
                    let w = orthogonal(ly.out, ly.inp, gain, &mut s);
                    host[ly.w_off..ly.b_off].copy_from_slice(&w);
                }
            }
            // γ = 1 and β = 0, as nn.LayerNorm starts.
            if let Some(g) = ly.ln_off {
                host[g..g + ly.out].fill(1.0);
            }
        }
        Ok(host)
    }

    pub fn num_params(&self) -> usize {
        self.spec.num_params()
    }
    /// Saves the parameters under `{name}.params`.
    pub fn save(&self, be: &B, snap: &mut Snapshot, name: &str) -> Result<()> {
        snap.put_f32(format!("{name}.params"), be.read(self.params_view())?);
        Ok(())
    }

    /// Loads what [`Mlp::save`] wrote; a network of another shape is an error naming it.
    pub fn load(&self, be: &B, snap: &Snapshot, name: &str) -> Result<()> {
        be.write(self.params_view(), snap.f32(&format!("{name}.params"), self.num_params())?)
    }

    pub fn params_view(&self) -> View<'_, B::Buffer> {
        View::new(&self.params, 0, self.num_params())
    }
    pub fn grads_view(&self) -> View<'_, B::Buffer> {
        View::new(&self.grads, 0, self.num_params())
    }

    /// Scratch for batches up to `capacity` rows.
    pub fn cache(&self, be: &B, capacity: usize) -> Result<Cache<B>> {
        let mut outputs = Vec::new();
        let mut grads = Vec::new();
        let mut norms = Vec::new();
        for ly in &self.layers {
            outputs.push(be.zeros(capacity * ly.out)?);
            grads.push(be.zeros(capacity * ly.out)?);
            norms.push(match ly.ln_off {
                Some(_) => Some(NormCache {
                    z: be.zeros(capacity * ly.out)?,
                    stats: be.zeros(capacity * 2)?,
                    dz: be.zeros(capacity * ly.out)?,
                }),
                None => None,
            });
        }
        Ok(Cache { capacity, batch: 0, outputs, grads, norms, out_w: self.spec.out() })
    }

    fn check_input(
        &self,
        op: &'static str,
        x: View<B::Buffer>,
        batch: usize,
        cache: &Cache<B>,
    ) -> Result<()> {
        if batch > cache.capacity {
            return Err(Error::shape(
                op,
                format!("batch {batch} exceeds the cache's capacity {}", cache.capacity),
            ));
        }
        if x.len != batch * self.spec.inp() {
            return Err(Error::shape(
                op,
                format!(
                    "input has {} values, expected batch {batch} × {} inputs of network {:?}",
                    x.len,
                    self.spec.inp(),
                    self.spec.sizes
                ),
            ));
        }
        let norms_match = cache.norms.len() == self.layers.len()
            && cache
                .norms
                .iter()
                .zip(&self.layers)
                .all(|(n, ly)| n.is_some() == ly.ln_off.is_some());
        if !norms_match {
            return Err(Error::shape(
                op,
                format!("the cache's layer norms are not those of network {:?}", self.spec.sizes),
            ));
        }
        Ok(())
    }

    /// Runs the network on `x: [batch, inp]`; the result is `cache.output()`.
    pub fn forward(
        &self,
        be: &B,
        x: View<B::Buffer>,
        batch: usize,
        cache: &mut Cache<B>,
    ) -> Result<()> {
        self.check_input("Mlp::forward", x, batch, cache)?;
        cache.batch = batch;
        for (l, ly) in self.layers.iter().enumerate() {
            let lin = Linear { batch, inp: ly.inp, out: ly.out, act: ly.linear_act() };
            let input =
                if l == 0 { x } else { View::new(&cache.outputs[l - 1], 0, batch * ly.inp) };
            let y = View::new(&cache.outputs[l], 0, batch * ly.out);
            // `check_input` has matched the cache's norms to the layers'.
            let norm = cache.norms[l].as_ref().zip(ly.ln_off);
            // With a norm, the linear part writes z, which the norm turns into y.
            let lin_out = match norm {
                Some((nc, _)) => View::new(&nc.z, 0, batch * ly.out),
                None => y,
            };
            be.linear_forward(
                lin,
                input,
                View::new(&self.params, ly.w_off, ly.out * ly.inp),
                View::new(&self.params, ly.b_off, ly.out),
                lin_out,
            )?;
            if let Some((nc, g_off)) = norm {
                be.layer_norm(
                    ly.norm(batch),
                    lin_out,
                    View::new(&self.params, g_off, 2 * ly.out),
                    y,
                    View::new(&nc.stats, 0, 2 * batch),
                )?;
            }
        }
        Ok(())
    }

    /// Backpropagates `cache.output_grad()` through the last forward pass (on the same `x`),
    /// writing parameter gradients into `self.grads` (added when `accumulate`) and dL/dx into
    /// `dx` when given, which the actor updates of DDPG, TD3 and SAC need for ∇ₐQ.
    pub fn backward(
        &self,
        be: &B,
        x: View<B::Buffer>,
        cache: &mut Cache<B>,
        dx: Option<View<B::Buffer>>,
        accumulate: bool,
    ) -> Result<()> {
        self.backprop(be, x, cache, dx, Some(accumulate))
    }

    /// dL/dx alone, leaving `self.grads` untouched: the actor's gradient through a critic
    /// (∇ₐQ) needs no critic weight gradient, which would be a third of the backward pass.
    pub fn backward_input(
        &self,
        be: &B,
        x: View<B::Buffer>,
        cache: &mut Cache<B>,
        dx: View<B::Buffer>,
    ) -> Result<()> {
        self.backprop(be, x, cache, Some(dx), None)
    }

    /// `param_grads`: `Some(accumulate)` to write parameter gradients, `None` to skip them.
    fn backprop(
        &self,
        be: &B,
        x: View<B::Buffer>,
        cache: &mut Cache<B>,
        dx: Option<View<B::Buffer>>,
        param_grads: Option<bool>,
    ) -> Result<()> {
        let batch = cache.batch;
        self.check_input("Mlp::backward", x, batch, cache)?;
        if let Some(d) = dx {
            if d.len != batch * self.spec.inp() {
                return Err(Error::shape(
                    "Mlp::backward",
                    format!("dx has {} values, expected {}", d.len, batch * self.spec.inp()),
                ));
            }
        }
        for l in (0..self.layers.len()).rev() {
            let ly = self.layers[l];
            let lin = Linear { batch, inp: ly.inp, out: ly.out, act: ly.linear_act() };
            let input =
                if l == 0 { x } else { View::new(&cache.outputs[l - 1], 0, batch * ly.inp) };
            let dx_l =
                if l == 0 { dx } else { Some(View::new(&cache.grads[l - 1], 0, batch * ly.inp)) };
            let (mut lin_y, mut lin_dy) = (
                View::new(&cache.outputs[l], 0, batch * ly.out),
                View::new(&cache.grads[l], 0, batch * ly.out),
            );
            // Through the norm first: dL/dy into dL/dz (and dL/dγ, dL/dβ), which the linear
            // part then takes as its output gradient, its output being z.
            if let (Some(nc), Some(g_off)) = (&cache.norms[l], ly.ln_off) {
                let z = View::new(&nc.z, 0, batch * ly.out);
                let dz = View::new(&nc.dz, 0, batch * ly.out);
                be.layer_norm_backward(
                    ly.norm(batch),
                    LayerNormBackward {
                        z,
                        gamma_beta: View::new(&self.params, g_off, 2 * ly.out),
                        y: lin_y,
                        stats: View::new(&nc.stats, 0, 2 * batch),
                        dy: lin_dy,
                        dz,
                        grads: param_grads.map(|_| View::new(&self.grads, g_off, 2 * ly.out)),
                        accumulate: param_grads.unwrap_or(false),
                    },
                )?;
                (lin_y, lin_dy) = (z, dz);
            }
            be.linear_backward(
                lin,
                LinearBackward {
                    x: input,
                    w: View::new(&self.params, ly.w_off, ly.out * ly.inp),
                    y: lin_y,
                    dy: lin_dy,
                    dx: dx_l,
                    grads: param_grads.map(|_| {
                        (
                            View::new(&self.grads, ly.w_off, ly.out * ly.inp),
                            View::new(&self.grads, ly.b_off, ly.out),
                        )
                    }),
                    accumulate: param_grads.unwrap_or(false),
                },
            )?;
        }
        Ok(())
    }

    /// The parameters as a PyTorch `nn.Sequential` state_dict: (name, shape, values).
    pub fn state_dict(&self, be: &B) -> Result<crate::nn::StateDict> {
        let host = be.read(self.params_view())?;
        // Modules per hidden layer: Linear and act, or Linear, LayerNorm and act.
        let stride = if self.spec.layer_norm { 3 } else { 2 };
        let mut sd = Vec::new();
        for (l, ly) in self.layers.iter().enumerate() {
            let i = stride * l;
            sd.push((
                format!("{i}.weight"),
                vec![ly.out, ly.inp],
                host[ly.w_off..ly.b_off].to_vec(),
            ));
            sd.push((
                format!("{i}.bias"),
                vec![ly.out],
                host[ly.b_off..ly.b_off + ly.out].to_vec(),
            ));
            if let Some(g) = ly.ln_off {
                let n = ly.out;
                sd.push((format!("{}.weight", i + 1), vec![n], host[g..g + n].to_vec()));
                sd.push((format!("{}.bias", i + 1), vec![n], host[g + n..g + 2 * n].to_vec()));
            }
        }
        Ok(sd)
    }
}

/// A `rows × cols` matrix with orthonormal rows (or columns, whichever are fewer), times `gain`:
/// modified Gram–Schmidt on Gaussian vectors in f64, as `torch.nn.init.orthogonal_` does by QR.
fn orthogonal(rows: usize, cols: usize, gain: f32, s: &mut Stream) -> Vec<f32> {
    let (n, d) = if rows <= cols { (rows, cols) } else { (cols, rows) };
    let mut q: Vec<Vec<f64>> = Vec::with_capacity(n);
    while q.len() < n {
        let mut v: Vec<f64> = (0..d).map(|_| s.normal() as f64).collect();
        for u in &q {
            let dot: f64 = v.iter().zip(u).map(|(a, b)| a * b).sum();
            v.iter_mut().zip(u).for_each(|(a, b)| *a -= dot * b);
        }
        let norm = v.iter().map(|a| a * a).sum::<f64>().sqrt();
        if norm > 1e-6 {
            v.iter_mut().for_each(|a| *a /= norm);
            q.push(v);
        }
    }
    let mut w = vec![0.0f32; rows * cols];
    for r in 0..rows {
        for c in 0..cols {
            let v = if rows <= cols { q[r][c] } else { q[c][r] };
            w[r * cols + c] = gain * v as f32;
        }
    }
    w
}
