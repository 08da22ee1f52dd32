//! ONNX export: a graph builder that the networks describe their inference pass with (`model/*`'s
//! `export` functions), and the model file it becomes (`cfra export`).
//!
//! The graph uses standard operators of opset 17 only (Conv, ConvTranspose, BatchNormalization, Relu,
//! MaxPool, ReduceMean, Softmax, MatMul, Add, Mul, Div, Reshape, Transpose, Concat, Split), every weight
//! an initializer in float32. The input `x` is (batch, C, S, S) with the batch dynamic; the outputs `q`,
//! `cos`, `sin` and `width` are (batch, 1, S, S) each, as cfra's maps (`width` is the opening divided by
//! the width scale the metadata states). The protobuf is encoded by prost from the schema's messages
//! (`proto.rs`).

pub mod proto;

use candle_core::{Result, Tensor};
use candle_nn::{BatchNorm, Conv2d, ConvTranspose2d, Linear};
use proto::{attribute_type, data_type, Attribute};

/// The opset the graphs are written for.
pub const OPSET: i64 = 17;
/// The IR version of opset 17 (ONNX 1.12).
pub const IR_VERSION: i64 = 8;

/// A graph being described: nodes in order, and the weights as initializers.
#[derive(Debug, Default)]
pub struct Graph {
    nodes: Vec<proto::Node>,
    initializers: Vec<proto::Tensor>,
    names: usize,
}

/// A named value of the graph.
pub type Value = String;

fn int(name: &str, i: i64) -> Attribute {
    Attribute {
        name: Some(name.into()),
        r#type: Some(attribute_type::INT),
        i: Some(i),
        ..Default::default()
    }
}

fn ints(name: &str, v: &[usize]) -> Attribute {
    Attribute {
        name: Some(name.into()),
        r#type: Some(attribute_type::INTS),
        ints: v.iter().map(|&x| x as i64).collect(),
        ..Default::default()
    }
}

fn float(name: &str, f: f32) -> Attribute {
    Attribute {
        name: Some(name.into()),
        r#type: Some(attribute_type::FLOAT),
        f: Some(f),
        ..Default::default()
    }
}

impl Graph {
    fn fresh(&mut self, hint: &str) -> Value {
        self.names += 1;
        format!("{hint}_{}", self.names)
    }

    /// A node of one output.
    pub fn node(&mut self, op: &str, inputs: &[&str], attribute: Vec<Attribute>) -> Value {
        let out = self.fresh(&op.to_lowercase());
        self.nodes.push(proto::Node {
            input: inputs.iter().map(|s| s.to_string()).collect(),
            output: vec![out.clone()],
            name: Some(out.clone()),
            op_type: Some(op.into()),
            attribute,
        });
        out
    }

    /// A float32 initializer of this shape.
    pub fn constant(&mut self, hint: &str, dims: &[usize], values: &[f32]) -> Value {
        let name = self.fresh(hint);
        self.initializers.push(proto::Tensor {
            dims: dims.iter().map(|&d| d as i64).collect(),
            data_type: Some(data_type::FLOAT),
            name: Some(name.clone()),
            raw_data: Some(values.iter().flat_map(|v| v.to_le_bytes()).collect()),
        });
        name
    }

    /// An int64 initializer (shapes, axes, split sizes).
    pub fn int64s(&mut self, hint: &str, values: &[i64]) -> Value {
        let name = self.fresh(hint);
        self.initializers.push(proto::Tensor {
            dims: vec![values.len() as i64],
            data_type: Some(data_type::INT64),
            name: Some(name.clone()),
            raw_data: Some(values.iter().flat_map(|v| v.to_le_bytes()).collect()),
        });
        name
    }

    /// A candle tensor as an initializer.
    pub fn weight(&mut self, hint: &str, t: &Tensor) -> Result<Value> {
        let values = t
            .flatten_all()?
            .to_dtype(candle_core::DType::F32)?
            .to_vec1()?;
        Ok(self.constant(hint, t.dims(), &values))
    }

    /// `x`, the weight and the bias (where there is one) as a node's inputs.
    fn weighted(&mut self, x: &str, weight: &Tensor, bias: Option<&Tensor>) -> Result<Vec<Value>> {
        let mut inputs = vec![x.to_string(), self.weight("w", weight)?];
        if let Some(b) = bias {
            inputs.push(self.weight("b", b)?);
        }
        Ok(inputs)
    }

    /// A convolution or transposed convolution node: the common attributes (square kernels, strides,
    /// pads and dilations) and `extra`.
    fn convolution(
        &mut self,
        op: &str,
        inputs: Vec<Value>,
        kernel: &[usize],
        (stride, padding, dilation): (usize, usize, usize),
        extra: Attribute,
    ) -> Value {
        let inputs: Vec<&str> = inputs.iter().map(String::as_str).collect();
        let p = padding;
        self.node(
            op,
            &inputs,
            vec![
                ints("kernel_shape", kernel),
                ints("strides", &[stride, stride]),
                ints("pads", &[p, p, p, p]),
                ints("dilations", &[dilation, dilation]),
                extra,
            ],
        )
    }

    pub fn conv(&mut self, x: &str, layer: &Conv2d) -> Result<Value> {
        let c = layer.config();
        let inputs = self.weighted(x, layer.weight(), layer.bias())?;
        let geometry = (c.stride, c.padding, c.dilation);
        let kernel = &layer.weight().dims()[2..];
        let group = int("group", c.groups as i64);
        Ok(self.convolution("Conv", inputs, kernel, geometry, group))
    }

    pub fn conv_transpose(&mut self, x: &str, layer: &ConvTranspose2d) -> Result<Value> {
        let c = layer.config();
        let inputs = self.weighted(x, layer.weight(), layer.bias())?;
        let geometry = (c.stride, c.padding, c.dilation);
        let kernel = &layer.weight().dims()[2..];
        let output_padding = ints("output_padding", &[c.output_padding, c.output_padding]);
        Ok(self.convolution("ConvTranspose", inputs, kernel, geometry, output_padding))
    }

    /// Batch normalisation with its running statistics (inference).
    pub fn batch_norm(&mut self, x: &str, bn: &BatchNorm) -> Result<Value> {
        let c = bn.running_mean().dims()[0];
        let (scale, shift) = match bn.weight_and_bias() {
            Some((w, b)) => (self.weight("gamma", w)?, self.weight("beta", b)?),
            None => (
                self.constant("gamma", &[c], &vec![1.0; c]),
                self.constant("beta", &[c], &vec![0.0; c]),
            ),
        };
        let mean = self.weight("mean", bn.running_mean())?;
        let var = self.weight("var", bn.running_var())?;
        Ok(self.node(
            "BatchNormalization",
            &[x, &scale, &shift, &mean, &var],
            vec![float("epsilon", bn.eps() as f32)],
        ))
    }

    /// `x W^T (+ b)` over the last axis.
    pub fn linear(&mut self, x: &str, layer: &Linear) -> Result<Value> {
        let w = self.weight("w", &layer.weight().t()?.contiguous()?)?;
        let y = self.node("MatMul", &[x, &w], vec![]);
        Ok(match layer.bias() {
            Some(b) => {
                let b = self.weight("b", b)?;
                self.node("Add", &[&y, &b], vec![])
            }
            None => y,
        })
    }

    pub fn relu(&mut self, x: &str) -> Value {
        self.node("Relu", &[x], vec![])
    }

    pub fn add(&mut self, a: &str, b: &str) -> Value {
        self.node("Add", &[a, b], vec![])
    }

    pub fn mul(&mut self, a: &str, b: &str) -> Value {
        self.node("Mul", &[a, b], vec![])
    }

    /// `x * s` for a number `s`.
    pub fn scale(&mut self, x: &str, s: f32) -> Value {
        let s = self.constant("s", &[], &[s]);
        self.mul(x, &s)
    }

    /// Max pooling with a square `k` window and stride `k`.
    pub fn max_pool(&mut self, x: &str, k: usize) -> Value {
        self.node(
            "MaxPool",
            &[x],
            vec![ints("kernel_shape", &[k, k]), ints("strides", &[k, k])],
        )
    }

    /// The mean over `axes`, those axes kept (`keepdims`) or dropped.
    pub fn mean(&mut self, x: &str, axes: &[usize], keepdims: bool) -> Value {
        self.node(
            "ReduceMean",
            &[x],
            vec![ints("axes", axes), int("keepdims", keepdims as i64)],
        )
    }

    /// The sum over `axes`, kept (ReduceSum takes its axes as an input from opset 13).
    pub fn sum_keep(&mut self, x: &str, axes: &[i64]) -> Value {
        let a = self.int64s("axes", axes);
        self.node("ReduceSum", &[x, &a], vec![int("keepdims", 1)])
    }

    /// The shape of `x` as a value (int64), read at run time.
    pub fn shape(&mut self, x: &str) -> Value {
        self.node("Shape", &[x], vec![])
    }

    pub fn div(&mut self, a: &str, b: &str) -> Value {
        self.node("Div", &[a, b], vec![])
    }

    /// Reshape to the shape held by the value `shape`.
    pub fn reshape_as(&mut self, x: &str, shape: &str) -> Value {
        self.node("Reshape", &[x, shape], vec![])
    }

    pub fn softmax(&mut self, x: &str, axis: i64) -> Value {
        self.node("Softmax", &[x], vec![int("axis", axis)])
    }

    /// Reshape to `shape` (0 keeps that axis, -1 takes the rest).
    pub fn reshape(&mut self, x: &str, shape: &[i64]) -> Value {
        let s = self.int64s("shape", shape);
        self.node("Reshape", &[x, &s], vec![])
    }

    pub fn transpose(&mut self, x: &str, perm: &[usize]) -> Value {
        self.node("Transpose", &[x], vec![ints("perm", perm)])
    }

    pub fn concat(&mut self, xs: &[&str], axis: i64) -> Value {
        self.node("Concat", xs, vec![int("axis", axis)])
    }

    /// Four one-channel heads on `y`, concatenated as (B, 4, H, W) (q, cos, sin, width).
    pub fn heads(&mut self, heads: &[Conv2d; 4], y: &str) -> Result<Value> {
        let maps: Vec<Value> = heads
            .iter()
            .map(|h| self.conv(y, h))
            .collect::<Result<_>>()?;
        let maps: Vec<&str> = maps.iter().map(String::as_str).collect();
        Ok(self.concat(&maps, 1))
    }

    /// Splits `x` along `axis` into pieces of the given sizes.
    pub fn split(&mut self, x: &str, axis: i64, sizes: &[i64]) -> Vec<Value> {
        let outputs: Vec<Value> = (0..sizes.len()).map(|_| self.fresh("split")).collect();
        self.split_into(x, axis, sizes, outputs)
    }

    /// [`Graph::split`] into values of the given names (a graph's outputs).
    fn split_into(&mut self, x: &str, axis: i64, sizes: &[i64], outputs: Vec<Value>) -> Vec<Value> {
        let s = self.int64s("split", sizes);
        self.nodes.push(proto::Node {
            input: vec![x.into(), s],
            output: outputs.clone(),
            name: Some(outputs[0].clone()),
            op_type: Some("Split".into()),
            attribute: vec![int("axis", axis)],
        });
        outputs
    }
}

/// What a user needs to feed the file, written into its metadata.
#[derive(Debug, Clone)]
pub struct Metadata {
    pub entries: Vec<(String, String)>,
}

/// The model file of a graph whose input is `x` (`channels` x `size` x `size`, the batch dynamic) and
/// whose output `maps` is (batch, 4, size, size): split into `q`, `cos`, `sin` and `width`.
pub fn model_bytes(
    mut graph: Graph,
    maps: &str,
    channels: usize,
    size: usize,
    name: &str,
    metadata: &Metadata,
) -> Vec<u8> {
    use prost::Message;
    let public = ["q", "cos", "sin", "width"];
    graph.split_into(maps, 1, &[1, 1, 1, 1], public.map(String::from).to_vec());
    let info = |name: &str, dims: Vec<proto::Dimension>| proto::ValueInfo {
        name: Some(name.into()),
        r#type: Some(proto::Type {
            tensor_type: Some(proto::TypeTensor {
                elem_type: Some(data_type::FLOAT),
                shape: Some(proto::TensorShape { dim: dims }),
            }),
        }),
    };
    let dims = |c: usize| {
        let mut d = vec![proto::Dimension {
            dim_value: None,
            dim_param: Some("batch".into()),
        }];
        d.extend([c, size, size].map(|v| proto::Dimension {
            dim_value: Some(v as i64),
            dim_param: None,
        }));
        d
    };
    let model = proto::Model {
        ir_version: Some(IR_VERSION),
        opset_import: vec![proto::OperatorSetId {
            domain: Some(String::new()),
            version: Some(OPSET),
        }],
        producer_name: Some("cfra".into()),
        producer_version: Some(env!("CARGO_PKG_VERSION").into()),
        doc_string: Some(format!("{name}, exported by cfra")),
        graph: Some(proto::Graph {
            node: graph.nodes,
            name: Some(name.into()),
            initializer: graph.initializers,
            input: vec![info("x", dims(channels))],
            output: public.iter().map(|n| info(n, dims(1))).collect(),
        }),
        metadata_props: metadata
            .entries
            .iter()
            .map(|(k, v)| proto::StringStringEntry {
                key: Some(k.clone()),
                value: Some(v.clone()),
            })
            .collect(),
    };
    model.encode_to_vec()
}
