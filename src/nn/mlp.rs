//! The multilayer perceptron: any depth and width, one flat parameter buffer.
//!
//! Layout: layer l's weight `[out, inp]` row-major, then its bias `[out]`, layer after layer.
//! That is exactly the order and shape of a PyTorch `nn.Sequential(Linear, act, Linear, ...)`
//! state_dict (`0.weight`, `0.bias`, `2.weight`, ...), so export is a copy.

use crate::backend::{Activation, Backend, Linear, LinearBackward, View};
use crate::checkpoint::Snapshot;
use crate::error::{Error, Result};
use crate::rng::Stream;

#[derive(Clone, Debug, PartialEq)]
pub struct MlpSpec {
    /// Layer widths from input to output, e.g. `[3, 256, 256, 1]`.
    pub sizes: Vec<usize>,
    pub hidden: Activation,
    pub output: Activation,
}

impl MlpSpec {
    pub fn new(sizes: &[usize], hidden: Activation, output: Activation) -> Self {
        MlpSpec { sizes: sizes.to_vec(), hidden, output }
    }
    pub fn inp(&self) -> usize {
        self.sizes[0]
    }
    pub fn out(&self) -> usize {
        *self.sizes.last().expect("an MlpSpec has at least two sizes")
    }
    pub fn num_params(&self) -> usize {
        self.sizes.windows(2).map(|w| w[0] * w[1] + w[1]).sum()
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

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LayerLayout {
    pub inp: usize,
    pub out: usize,
    pub w_off: usize,
    pub b_off: usize,
    pub act: Activation,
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
    out_w: usize,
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
    /// The output of hidden layer `l` (after its activation).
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
                let act = if l + 1 == n { spec.output } else { spec.hidden };
                LayerLayout { inp, out, w_off, b_off, act }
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
        for ly in &self.layers {
            outputs.push(be.zeros(capacity * ly.out)?);
            grads.push(be.zeros(capacity * ly.out)?);
        }
        Ok(Cache { capacity, batch: 0, outputs, grads, out_w: self.spec.out() })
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
            let lin = Linear { batch, inp: ly.inp, out: ly.out, act: ly.act };
            let input =
                if l == 0 { x } else { View::new(&cache.outputs[l - 1], 0, batch * ly.inp) };
            let y = View::new(&cache.outputs[l], 0, batch * ly.out);
            be.linear_forward(
                lin,
                input,
                View::new(&self.params, ly.w_off, ly.out * ly.inp),
                View::new(&self.params, ly.b_off, ly.out),
                y,
            )?;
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
            let lin = Linear { batch, inp: ly.inp, out: ly.out, act: ly.act };
            let input =
                if l == 0 { x } else { View::new(&cache.outputs[l - 1], 0, batch * ly.inp) };
            let dx_l =
                if l == 0 { dx } else { Some(View::new(&cache.grads[l - 1], 0, batch * ly.inp)) };
            be.linear_backward(
                lin,
                LinearBackward {
                    x: input,
                    w: View::new(&self.params, ly.w_off, ly.out * ly.inp),
                    y: View::new(&cache.outputs[l], 0, batch * ly.out),
                    dy: View::new(&cache.grads[l], 0, batch * ly.out),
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
        Ok(self
            .layers
            .iter()
            .enumerate()
            .flat_map(|(l, ly)| {
                [
                    (
                        format!("{}.weight", 2 * l),
                        vec![ly.out, ly.inp],
                        host[ly.w_off..ly.b_off].to_vec(),
                    ),
                    (
                        format!("{}.bias", 2 * l),
                        vec![ly.out],
                        host[ly.b_off..ly.b_off + ly.out].to_vec(),
                    ),
                ]
            })
            .collect())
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
