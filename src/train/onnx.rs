//! ONNX export of a trained deterministic policy.
//!
//! `policy.safetensors` holds only the MLP's weights: whoever deploys it has to rebuild the
//! network and re-implement the observation normaliser, the squash (tanh, or a clip) and the
//! scaling to the env's action box exactly as the trainer does, and one forgotten step silently
//! gives a different controller from the one the evaluation measured. An ONNX file carries that
//! whole observation-to-action map as one graph, so onnxruntime (or TensorRT, or a robot's C++
//! runtime) runs the evaluated policy with nothing to re-implement and no Python or PyTorch.
//!
//! The graph keeps to what every mainstream runtime loads: standard `ai.onnx` operators at
//! opset 17 and IR version 8, float32 throughout, a symbolic batch dimension so one file serves
//! a single robot or thousands of envs. Weights are stored as trained, bit for bit and under
//! their state-dict names (`0.weight`, ...), with `Gemm(transB = 1)` reading them in PyTorch's
//! `[out, in]` layout, so a file can be checked against the safetensors it came from. The
//! normaliser's `sqrt(var + 1e-8)` is folded into a constant computed in f64, as the trainer
//! computes it, which keeps the graph within float32 rounding of the trainer's actions.
//!
//! The protobuf is encoded by `prost` with message types generated from ONNX's own schema
//! ([`proto`], from `onnx.proto` beside this file) rather than by hand, so the wire format is
//! the schema's by construction and a file can be decoded back ([`decode_model`]) to test it.

#[path = "onnx_proto.rs"]
pub mod proto;

use prost::Message;

use crate::backend::Squash;
use proto::attribute_proto::AttributeType;
use proto::tensor_proto::DataType;
use proto::tensor_shape_proto::{dimension, Dimension};
use proto::type_proto;
use proto::{
    AttributeProto, GraphProto, ModelProto, NodeProto, OperatorSetIdProto, StringStringEntryProto,
    TensorProto, TensorShapeProto, TypeProto, ValueInfoProto,
};

/// The ONNX IR version written: 8 (ONNX 1.10+, onnxruntime 1.10+).
pub const IR_VERSION: i64 = 8;
/// The `ai.onnx` operator set the graph is written against.
pub const OPSET_VERSION: i64 = 17;
/// The graph's input: float32 `[batch, obs_dim]` raw observations.
pub const INPUT_NAME: &str = "obs";
/// The graph's output: float32 `[batch, act_dim]` actions in the env's box.
pub const OUTPUT_NAME: &str = "action";
/// The name of the symbolic batch dimension of [`INPUT_NAME`] and [`OUTPUT_NAME`].
pub const BATCH_DIM: &str = "batch";
/// The hidden activations a policy may have.
pub const ACTIVATIONS: &[&str] = &["relu", "tanh", "elu", "identity"];

/// The trainer's normaliser constants (`algo::normalizer`): ε under the square root and the
/// clip of the normalised observation.
const NORM_EPS: f64 = 1e-8;
const NORM_CLIP: f32 = 10.0;

/// One linear layer: weights row-major `[out, in]`, bias `[out]`, `out`, `in`.
pub type Layer<'a> = (&'a [f32], &'a [f32], usize, usize);

/// A deterministic policy as the trainer evaluates it:
/// `action = tanh(mlp(clip((obs − mean) / sqrt(var + 1e-8), −10, 10))) · scale + bias`, the
/// normaliser only where `obs_mean` and `obs_var` are given, `activation` between layers (not
/// after the last), and `clip(·, −1, 1)` in place of tanh for a [`Squash::Clip`] policy.
pub struct OnnxPolicy<'a> {
    /// The layers in order, each `(W row-major [out, in], b, out, in)`.
    pub layers: Vec<Layer<'a>>,
    /// The hidden activation: one of [`ACTIVATIONS`].
    pub activation: &'a str,
    pub obs_mean: Option<&'a [f32]>,
    pub obs_var: Option<&'a [f32]>,
    /// `(high − low) / 2` per action dim.
    pub action_scale: &'a [f32],
    /// `(high + low) / 2` per action dim.
    pub action_bias: &'a [f32],
    /// How the last layer's output becomes an action in [−1, 1].
    pub squash: Squash,
    /// Written as the model's `producer_version` (the producer is `swarmrl`).
    pub producer_version: &'a str,
}

impl<'a> OnnxPolicy<'a> {
    /// The policy held by a state dict as `policy.safetensors` stores it: `0.weight` `[out, in]`,
    /// `0.bias`, `2.weight`, ... up to the first missing `{2l}.weight`, and `obs_mean`/`obs_var`
    /// if present. Other tensors (a PPO policy's `log_std_head.*`) are ignored.
    pub fn from_state_dict(
        tensors: &'a [(String, Vec<usize>, Vec<f32>)],
        activation: &'a str,
        action_scale: &'a [f32],
        action_bias: &'a [f32],
        producer_version: &'a str,
    ) -> Result<Self, String> {
        let find = |name: &str| tensors.iter().find(|t| t.0 == name);
        let mut layers = Vec::new();
        for l in 0.. {
            let (w, b) = (format!("{}.weight", 2 * l), format!("{}.bias", 2 * l));
            let Some((_, w_shape, w_data)) = find(&w) else { break };
            let (_, b_shape, b_data) = find(&b).ok_or_else(|| format!("{w} has no {b}"))?;
            let &[out, inp] = w_shape.as_slice() else {
                return Err(format!("{w} has shape {w_shape:?}, expected [out, in]"));
            };
            if b_shape != &[out] {
                return Err(format!("{b} has shape {b_shape:?}, expected [{out}]"));
            }
            layers.push((w_data.as_slice(), b_data.as_slice(), out, inp));
        }
        if layers.is_empty() {
            return Err("no 0.weight tensor: not a policy state dict".into());
        }
        let vector = |name: &str| find(name).map(|t| t.2.as_slice());
        let policy = OnnxPolicy {
            layers,
            activation,
            obs_mean: vector("obs_mean"),
            obs_var: vector("obs_var"),
            action_scale,
            action_bias,
            squash: Squash::Tanh,
            producer_version,
        };
        policy.dims()?;
        Ok(policy)
    }

    /// `(obs_dim, act_dim)` after checking every shape, value and name, or what is wrong.
    pub fn dims(&self) -> Result<(usize, usize), String> {
        if !ACTIVATIONS.contains(&self.activation) {
            return Err(format!(
                "unknown activation '{}' (expected one of {})",
                self.activation,
                ACTIVATIONS.join(", ")
            ));
        }
        let Some(&(_, _, _, obs_dim)) = self.layers.first() else {
            return Err("the policy has no layers".into());
        };
        let mut width = obs_dim;
        for (l, &(w, b, out, inp)) in self.layers.iter().enumerate() {
            if out == 0 || inp == 0 {
                return Err(format!("layer {l} is {out}×{inp}: no dimension may be zero"));
            }
            if inp != width {
                return Err(format!("layer {l} takes {inp} inputs but gets {width}"));
            }
            let want = out.checked_mul(inp).ok_or_else(|| format!("layer {l} is too large"))?;
            if w.len() != want {
                return Err(format!(
                    "layer {l}: weight has {} values, expected {out}×{inp} = {want}",
                    w.len()
                ));
            }
            if b.len() != out {
                return Err(format!("layer {l}: bias has {} values, expected {out}", b.len()));
            }
            finite(&format!("layer {l} weight"), w)?;
            finite(&format!("layer {l} bias"), b)?;
            width = out;
        }
        let act_dim = width;
        for (name, v) in [("action_scale", self.action_scale), ("action_bias", self.action_bias)] {
            if v.len() != act_dim {
                return Err(format!("{name} has {} values, the policy outputs {act_dim}", v.len()));
            }
            finite(name, v)?;
        }
        match (self.obs_mean, self.obs_var) {
            (None, None) => {}
            (Some(mean), Some(var)) => {
                for (name, v) in [("obs_mean", mean), ("obs_var", var)] {
                    if v.len() != obs_dim {
                        return Err(format!(
                            "{name} has {} values, the policy takes {obs_dim} observations",
                            v.len()
                        ));
                    }
                    finite(name, v)?;
                }
                if let Some(i) = var.iter().position(|&v| v < 0.0) {
                    return Err(format!("obs_var[{i}] is negative ({})", var[i]));
                }
            }
            _ => return Err("obs_mean and obs_var must be given together".into()),
        }
        Ok((obs_dim, act_dim))
    }
}

/// The serialized ONNX `ModelProto` of `policy`, or why the policy is malformed.
pub fn onnx_bytes(policy: &OnnxPolicy) -> Result<Vec<u8>, String> {
    onnx_bytes_with_metadata(policy, &[])
}

/// [`onnx_bytes`] with extra `metadata_props` (the env name, the algorithm, ...); an entry whose
/// key the exporter writes itself replaces that entry.
pub fn onnx_bytes_with_metadata(
    policy: &OnnxPolicy,
    metadata: &[(&str, &str)],
) -> Result<Vec<u8>, String> {
    Ok(onnx_model(policy, metadata)?.encode_to_vec())
}

/// Decodes a serialized `ModelProto` (fields outside [`proto`]'s subset are skipped).
pub fn decode_model(bytes: &[u8]) -> Result<ModelProto, String> {
    ModelProto::decode(bytes).map_err(|e| format!("not a valid ONNX model: {e}"))
}

/// The `ModelProto` of `policy`: see the module docs and [`OnnxPolicy`] for the graph.
pub fn onnx_model(policy: &OnnxPolicy, metadata: &[(&str, &str)]) -> Result<ModelProto, String> {
    let (obs_dim, act_dim) = policy.dims()?;
    let mut g = Graph::default();
    let mut x = INPUT_NAME.to_string();

    if let (Some(mean), Some(var)) = (policy.obs_mean, policy.obs_var) {
        let std: Vec<f32> = var.iter().map(|&v| (v as f64 + NORM_EPS).sqrt() as f32).collect();
        let mean = g.constant("obs_mean", &[obs_dim], mean);
        let std = g.constant("obs_std", &[obs_dim], &std);
        let lo = g.constant("obs_clip_min", &[], &[-NORM_CLIP]);
        let hi = g.constant("obs_clip_max", &[], &[NORM_CLIP]);
        x = g.node("Sub", "obs_centered", &[&x, &mean], vec![]);
        x = g.node("Div", "obs_scaled", &[&x, &std], vec![]);
        x = g.node("Clip", "obs_normalized", &[&x, &lo, &hi], vec![]);
    }

    let last = policy.layers.len() - 1;
    for (l, &(w, b, out, inp)) in policy.layers.iter().enumerate() {
        let w = g.constant(&format!("{}.weight", 2 * l), &[out, inp], w);
        let b = g.constant(&format!("{}.bias", 2 * l), &[out], b);
        let linear = if l == last { "mean".to_string() } else { format!("linear{l}") };
        x = g.node("Gemm", &linear, &[&x, &w, &b], vec![int_attr("transB", 1)]);
        if l != last {
            let hidden = format!("hidden{l}");
            x = match policy.activation {
                "relu" => g.node("Relu", &hidden, &[&x], vec![]),
                "tanh" => g.node("Tanh", &hidden, &[&x], vec![]),
                "elu" => g.node("Elu", &hidden, &[&x], vec![float_attr("alpha", 1.0)]),
                _ => x,
            };
        }
    }

    let scale = g.constant("action_scale", &[act_dim], policy.action_scale);
    let bias = g.constant("action_bias", &[act_dim], policy.action_bias);
    x = match policy.squash {
        Squash::Tanh => g.node("Tanh", "squashed", &[&x], vec![]),
        Squash::Clip => {
            let lo = g.constant("action_clip_min", &[], &[-1.0]);
            let hi = g.constant("action_clip_max", &[], &[1.0]);
            g.node("Clip", "squashed", &[&x, &lo, &hi], vec![])
        }
    };
    x = g.node("Mul", "scaled", &[&x, &scale], vec![]);
    g.node("Add", OUTPUT_NAME, &[&x, &bias], vec![]);

    let normalizer = if policy.obs_mean.is_some() { "present" } else { "absent" };
    let mut props: Vec<(String, String)> = vec![
        ("activation".into(), policy.activation.into()),
        ("squash".into(), policy.squash.name().into()),
        ("normalizer".into(), normalizer.into()),
    ];
    for &(key, value) in metadata {
        match props.iter_mut().find(|(k, _)| k == key) {
            Some(entry) => entry.1 = value.to_string(),
            None => props.push((key.to_string(), value.to_string())),
        }
    }

    let graph = GraphProto {
        name: Some("swarmrl_policy".into()),
        doc_string: Some(format!(
            "action = {}(mlp(clip((obs - obs_mean) / obs_std, -10, 10))) * action_scale \
             + action_bias; without obs_mean the observation goes to the mlp as it is",
            match policy.squash {
                Squash::Tanh => "tanh",
                Squash::Clip => "clip_-1_1",
            }
        )),
        node: g.nodes,
        initializer: g.initializers,
        input: vec![value_info(INPUT_NAME, obs_dim, "raw observations, one row per env")],
        output: vec![value_info(OUTPUT_NAME, act_dim, "actions in the env's action box")],
        ..Default::default()
    };
    Ok(ModelProto {
        ir_version: Some(IR_VERSION),
        opset_import: vec![OperatorSetIdProto {
            domain: Some(String::new()),
            version: Some(OPSET_VERSION),
        }],
        producer_name: Some("swarmrl".into()),
        producer_version: Some(policy.producer_version.into()),
        doc_string: Some("A deterministic swarmrl policy: observations in, actions out.".into()),
        graph: Some(graph),
        metadata_props: props
            .into_iter()
            .map(|(k, v)| StringStringEntryProto { key: Some(k), value: Some(v) })
            .collect(),
        ..Default::default()
    })
}

/// The nodes and initializers of a graph under construction.
#[derive(Default)]
struct Graph {
    nodes: Vec<NodeProto>,
    initializers: Vec<TensorProto>,
}

impl Graph {
    /// Adds a float32 initializer; returns its name.
    fn constant(&mut self, name: &str, dims: &[usize], data: &[f32]) -> String {
        self.initializers.push(TensorProto {
            name: Some(name.into()),
            dims: dims.iter().map(|&d| d as i64).collect(),
            data_type: Some(DataType::Float as i32),
            raw_data: Some(data.iter().flat_map(|v| v.to_le_bytes()).collect()),
            ..Default::default()
        });
        name.into()
    }

    /// Adds an `op` node whose single output (and node name) is `output`; returns `output`.
    fn node(
        &mut self,
        op: &str,
        output: &str,
        inputs: &[&str],
        attribute: Vec<AttributeProto>,
    ) -> String {
        self.nodes.push(NodeProto {
            name: Some(output.into()),
            op_type: Some(op.into()),
            domain: Some(String::new()),
            input: inputs.iter().map(|s| s.to_string()).collect(),
            output: vec![output.into()],
            attribute,
            ..Default::default()
        });
        output.into()
    }
}

fn int_attr(name: &str, i: i64) -> AttributeProto {
    AttributeProto {
        name: Some(name.into()),
        r#type: Some(AttributeType::Int as i32),
        i: Some(i),
        ..Default::default()
    }
}

fn float_attr(name: &str, f: f32) -> AttributeProto {
    AttributeProto {
        name: Some(name.into()),
        r#type: Some(AttributeType::Float as i32),
        f: Some(f),
        ..Default::default()
    }
}

/// A float32 `[batch, width]` graph input or output.
fn value_info(name: &str, width: usize, doc: &str) -> ValueInfoProto {
    let dim = |value| Dimension { value: Some(value), ..Default::default() };
    ValueInfoProto {
        name: Some(name.into()),
        doc_string: Some(doc.into()),
        r#type: Some(TypeProto {
            value: Some(type_proto::Value::TensorType(type_proto::Tensor {
                elem_type: Some(DataType::Float as i32),
                shape: Some(TensorShapeProto {
                    dim: vec![
                        dim(dimension::Value::DimParam(BATCH_DIM.into())),
                        dim(dimension::Value::DimValue(width as i64)),
                    ],
                }),
            })),
            ..Default::default()
        }),
        ..Default::default()
    }
}

fn finite(name: &str, v: &[f32]) -> Result<(), String> {
    match v.iter().position(|x| !x.is_finite()) {
        Some(i) => Err(format!("{name}[{i}] is not finite ({})", v[i])),
        None => Ok(()),
    }
}

/// `swarmrl export RUN --format onnx`: the run's `policy.safetensors` as an ONNX graph at `out`,
/// written atomically. The action scaling comes from the policy's own metadata.
pub fn export_run(run: &super::RunDir, out: &std::path::Path) -> crate::error::Result<()> {
    use crate::error::Error;
    let src = run.file("policy.safetensors");
    let (tensors, meta) = crate::train::policy::read_policy(&src)?;
    let bad = |why: String| Error::Config(format!("{}: cannot export: {why}", src.display()));
    let vector = |key: &str| -> crate::error::Result<Vec<f32>> {
        let text = meta.get(key).ok_or_else(|| bad(format!("its metadata has no {key}")))?;
        serde_json::from_str(text).map_err(|_| bad(format!("its {key} '{text}' is not a list")))
    };
    let (scale, bias) = (vector("action_scale")?, vector("action_bias")?);
    let activation = meta.get("activation").map(String::as_str).unwrap_or("relu");
    let squash = crate::train::policy::squash_of(&src, &meta)?;
    let policy =
        OnnxPolicy::from_state_dict(&tensors, activation, &scale, &bias, env!("CARGO_PKG_VERSION"))
            .map_err(bad)?;
    let policy = OnnxPolicy { squash, ..policy };
    let mut extra: Vec<(&str, &str)> = Vec::new();
    for key in ["env", "algo", "obs_last_actions"] {
        if let Some(v) = meta.get(key) {
            extra.push((key, v.as_str()));
        }
    }
    let bytes = onnx_bytes_with_metadata(&policy, &extra).map_err(bad)?;
    super::write_atomic(out, &bytes)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Linear(3, 4) → act → Linear(4, 2) with distinct values.
    fn tensors(norm: bool) -> Vec<(String, Vec<usize>, Vec<f32>)> {
        let v = |n: usize, s: f32| (0..n).map(|i| (i as f32 - 2.5) * s).collect::<Vec<_>>();
        let mut t = vec![
            ("0.weight".to_string(), vec![4, 3], v(12, 0.125)),
            ("0.bias".into(), vec![4], v(4, 0.5)),
            ("2.weight".into(), vec![2, 4], v(8, -0.25)),
            ("2.bias".into(), vec![2], vec![0.75, -1.0]),
            ("log_std_head.weight".into(), vec![2, 4], v(8, 1.0)),
        ];
        if norm {
            t.push(("obs_mean".into(), vec![3], vec![0.5, -1.0, 2.0]));
            t.push(("obs_var".into(), vec![3], vec![4.0, 0.25, 1.0]));
        }
        t
    }

    fn ops(model: &ModelProto) -> Vec<String> {
        model.graph.as_ref().unwrap().node.iter().map(|n| n.op_type.clone().unwrap()).collect()
    }

    #[test]
    fn graph_is_normaliser_then_layers_then_squash_and_scale() {
        let t = tensors(true);
        let p = OnnxPolicy::from_state_dict(&t, "elu", &[2.0, 1.0], &[0.0, 0.5], "9.9").unwrap();
        let model =
            decode_model(&onnx_bytes_with_metadata(&p, &[("env", "pendulum")]).unwrap()).unwrap();
        assert_eq!(
            ops(&model),
            ["Sub", "Div", "Clip", "Gemm", "Elu", "Gemm", "Tanh", "Mul", "Add"]
        );
        assert_eq!(model.ir_version, Some(IR_VERSION));
        assert_eq!(model.opset_import[0].version, Some(OPSET_VERSION));
        assert_eq!(model.producer_version.as_deref(), Some("9.9"));
        let graph = model.graph.unwrap();
        let w = graph.initializer.iter().find(|i| i.name.as_deref() == Some("2.weight")).unwrap();
        assert_eq!(w.dims, [2, 4]);
        let back: Vec<f32> = w
            .raw_data
            .as_ref()
            .unwrap()
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes(b.try_into().unwrap()))
            .collect();
        assert_eq!(back, t[2].2, "weights are stored bit for bit");
        assert!(graph.initializer.iter().all(|i| !i.name.as_deref().unwrap().contains("log_std")));
        assert_eq!(graph.node.last().unwrap().output, [OUTPUT_NAME]);
        let env = model.metadata_props.iter().find(|e| e.key.as_deref() == Some("env"));
        assert_eq!(env.unwrap().value.as_deref(), Some("pendulum"));
    }

    #[test]
    fn identity_and_no_normaliser_leave_those_nodes_out() {
        let t = tensors(false);
        let p = OnnxPolicy::from_state_dict(&t, "identity", &[1.0; 2], &[0.0; 2], "0").unwrap();
        let model = decode_model(&onnx_bytes(&p).unwrap()).unwrap();
        assert_eq!(ops(&model), ["Gemm", "Gemm", "Tanh", "Mul", "Add"]);
        assert_eq!(model.graph.unwrap().node[0].input[0], INPUT_NAME);
    }

    #[test]
    fn malformed_policies_are_refused_with_a_reason() {
        let t = tensors(true);
        let ok = || OnnxPolicy::from_state_dict(&t, "relu", &[1.0; 2], &[0.0; 2], "0").unwrap();
        let err = |p: OnnxPolicy| onnx_bytes(&p).unwrap_err();
        assert!(err(OnnxPolicy { activation: "gelu", ..ok() }).contains("unknown activation"));
        assert!(err(OnnxPolicy { action_scale: &[1.0], ..ok() }).contains("action_scale"));
        assert!(err(OnnxPolicy { obs_var: None, ..ok() }).contains("together"));
        assert!(err(OnnxPolicy { obs_mean: Some(&[0.0; 2]), ..ok() }).contains("obs_mean"));
        assert!(err(OnnxPolicy { obs_var: Some(&[1.0, -1.0, 1.0]), ..ok() }).contains("negative"));
        assert!(err(OnnxPolicy { layers: vec![], ..ok() }).contains("no layers"));
        let mut p = ok();
        p.layers.swap(0, 1);
        assert!(err(p).contains("inputs"));
        let mut p = ok();
        p.layers[0].0 = &t[0].2[..11];
        assert!(err(p).contains("weight has 11 values"));
        let mut p = ok();
        let nan = [f32::NAN; 4];
        p.layers[0].1 = &nan;
        assert!(err(p).contains("not finite"));
        let only_bias = vec![("0.bias".to_string(), vec![2], vec![0.0; 2])];
        assert!(OnnxPolicy::from_state_dict(&only_bias, "relu", &[], &[], "0").is_err());
    }
}
