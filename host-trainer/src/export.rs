//! Export of a trained model into the `shared-model` weights blob
//! (`shared_model::learned::inference::blob` documents the layout): the f32 parameters in compute
//! order, then the integer section with per-channel int8 weights and activation scales
//! calibrated by running the f32 reference pass of `shared-model` over training windows.

use crate::error::TrainError;
use crate::network::DleModel;
use burn::module::{Module, ModuleVisitor, Param};
use host_gnss::prepare::Stats;
use shared_model::learned::inference::blob::{Blob, Role, ATTENTIONS, BLOB_BYTES, DIMENSIONS, INT8_LINEARS, MAGIC, VERSION};
use shared_model::learned::inference::kernels::WEIGHT_ONE;
use shared_model::learned::inference::reference::{forward_observed, Observer, Scratch};
use shared_model::learned::inference::requant::{multiplier_and_shift, quantize, QMAX};
use shared_model::learned::inference::{HeadOutputs, DECODER_BLOCKS, ENCODER_BLOCKS, OUTPUTS};
use shared_model::learned::window::WindowTensors;
use shared_model::wire::crc32::crc32;
use std::collections::BTreeMap;

/// Share of calibration values inside the quantization range of each activation.
pub const CALIBRATION_QUANTILE: f64 = 0.9999;

/// A parameter tensor: shape and values.
type Tensor = (Vec<usize>, Vec<f32>);

fn parameters(model: &DleModel) -> BTreeMap<String, Tensor> {
    /// Module path while visiting (burn enters every field, parameters included).
    struct Collect(Vec<String>, BTreeMap<String, Tensor>);
    impl ModuleVisitor for Collect {
        fn enter_module(&mut self, name: &str, _: &str) {
            self.0.push(name.to_string());
        }
        fn exit_module(&mut self, _: &str, _: &str) {
            self.0.pop();
        }
        fn visit_float<const D: usize>(&mut self, param: &Param<burn::Tensor<D>>) {
            let t = param.val();
            self.1.insert(self.0.join("."), (t.dims().to_vec(), t.into_data().try_to_vec::<f32>().unwrap_or_default()));
        }
    }
    let mut c = Collect(Vec::new(), BTreeMap::new());
    model.visit(&mut c);
    c.1
}

/// One layer of the f32 section: a table, a linear (burn stores `[in, out]`), a LayerNorm.
enum Layer {
    Table(String),
    Linear(String),
    Norm(String),
}

/// The f32 section's layers in compute order, named by their burn module paths.
fn layers() -> Vec<Layer> {
    use Layer::*;
    let attention = |p: &str| ["query", "key", "value", "output"].map(|n| Linear(format!("{p}.{n}")));
    let feed_forward = |p: &str| [Linear(format!("{p}.feed_forward.inner")), Linear(format!("{p}.feed_forward.outer")), Norm(format!("{p}.norm_feed_forward"))];
    let e = "encoder.embedding";
    let mut l = vec![Table(format!("{e}.constellation_embedding")), Table(format!("{e}.satellite_embedding"))];
    l.extend(["time", "velocity", "angles", "mp"].map(|n| Linear(format!("{e}.{n}"))));
    for b in 0..ENCODER_BLOCKS {
        let p = format!("encoder.blocks.{b}");
        l.extend(attention(&format!("{p}.attention")));
        l.push(Norm(format!("{p}.norm_attention")));
        l.extend(feed_forward(&p));
    }
    for b in 0..DECODER_BLOCKS {
        let p = format!("decoder.blocks.{b}");
        l.extend(attention(&format!("{p}.self_attention")));
        l.push(Norm(format!("{p}.norm_self")));
        l.extend(attention(&format!("{p}.cross_attention")));
        l.push(Norm(format!("{p}.norm_cross")));
        l.extend(feed_forward(&p));
    }
    l.extend([Linear("decoder.head.hidden".into()), Linear("decoder.head.output".into())]);
    l
}

/// A linear in blob orientation: weights `[out][in]`, bias.
struct LinearParams {
    out: usize,
    inputs: usize,
    weight: Vec<f32>,
    bias: Vec<f32>,
}

fn get<'a>(p: &'a BTreeMap<String, Tensor>, name: &str) -> Result<&'a Tensor, TrainError> {
    p.get(name).ok_or_else(|| TrainError::Export(format!("the model has no parameter {name}")))
}

fn linear_params(p: &BTreeMap<String, Tensor>, name: &str) -> Result<LinearParams, TrainError> {
    let (shape, w) = get(p, &format!("{name}.weight"))?;
    let (_, bias) = get(p, &format!("{name}.bias"))?;
    let (inputs, out) = (shape[0], shape[1]);
    let weight = (0..out).flat_map(|o| (0..inputs).map(move |i| w[i * out + o])).collect();
    Ok(LinearParams { out, inputs, weight, bias: bias.clone() })
}

fn put_f32s(blob: &mut Vec<u8>, values: impl IntoIterator<Item = f32>) {
    for v in values {
        blob.extend_from_slice(&v.to_le_bytes());
    }
}

fn put_i32s(blob: &mut Vec<u8>, values: impl IntoIterator<Item = i32>) {
    for v in values {
        blob.extend_from_slice(&v.to_le_bytes());
    }
}

/// Header, statistics and f32 section, plus the integer linears in compute order.
fn float_part(model: &DleModel, stats: &Stats) -> Result<(Vec<u8>, Vec<LinearParams>), TrainError> {
    let p = parameters(model);
    let mut blob = Vec::with_capacity(BLOB_BYTES);
    blob.extend_from_slice(&MAGIC);
    put_i32s(&mut blob, [VERSION as i32, BLOB_BYTES as i32]);
    put_i32s(&mut blob, DIMENSIONS.map(|d| d as i32));
    let moments = std::iter::once(stats.time).chain(stats.velocity).chain(stats.mp).chain([stats.correction]);
    put_f32s(&mut blob, moments.flat_map(|m| [m.mean, m.std]).chain(stats.cn0_template));
    let mut integer = Vec::new();
    for layer in layers() {
        match layer {
            Layer::Table(name) => put_f32s(&mut blob, get(&p, &format!("{name}.weight"))?.1.iter().copied()),
            Layer::Norm(name) => {
                put_f32s(&mut blob, get(&p, &format!("{name}.gamma"))?.1.iter().copied());
                put_f32s(&mut blob, get(&p, &format!("{name}.beta"))?.1.iter().copied());
            }
            Layer::Linear(name) => {
                let l = linear_params(&p, &name)?;
                put_f32s(&mut blob, l.weight.iter().chain(&l.bias).copied());
                if !name.starts_with("encoder.embedding") && !name.starts_with("decoder.head") {
                    integer.push(l);
                }
            }
        }
    }
    let shapes: Vec<(usize, usize)> = integer.iter().map(|l| (l.out, l.inputs)).collect();
    if shapes != INT8_LINEARS.map(Role::shape) {
        return Err(TrainError::Export(format!(
            "the model's dimensions differ from this build's {DIMENSIONS:?} (d_model, heads, d_ff, encoder, decoder, head hidden, window); the 500k variant needs shared-model's feature `wide-network` (dlepvt: --features wide-network)"
        )));
    }
    Ok((blob, integer))
}

/// |value| histogram with logarithmic bins (1e-6 … 1e6, 64 bins per decade) for quantiles.
#[derive(Clone)]
struct Histogram {
    bins: Vec<u64>,
    count: u64,
}

const DECADES: f64 = 12.0;
const PER_DECADE: f64 = 64.0;

impl Histogram {
    fn new() -> Self {
        Histogram { bins: vec![0; (DECADES * PER_DECADE) as usize + 1], count: 0 }
    }
    fn add(&mut self, values: &[f32]) {
        for v in values {
            let a = f64::from(v.abs()).max(1e-6);
            let bin = (((a.log10() + 6.0) * PER_DECADE).ceil() as usize).min(self.bins.len() - 1);
            self.bins[bin] += 1;
            self.count += 1;
        }
    }
    /// Upper edge of the bin holding quantile `q` (a small positive floor when empty).
    fn quantile(&self, q: f64) -> f64 {
        let target = (q * self.count as f64).ceil() as u64;
        let mut seen = 0;
        for (b, n) in self.bins.iter().enumerate() {
            seen += n;
            if seen >= target && seen > 0 {
                return 10f64.powf(b as f64 / PER_DECADE - 6.0);
            }
        }
        1e-6
    }
}

struct Calibration {
    inputs: Vec<Histogram>,
    outputs: Vec<Histogram>,
}

impl Observer for Calibration {
    fn input(&mut self, linear: usize, values: &[f32]) {
        if let Some(h) = self.inputs.get_mut(linear) {
            h.add(values);
        }
    }
    fn output(&mut self, linear: usize, values: &[f32]) {
        if let Some(h) = self.outputs.get_mut(linear) {
            h.add(values);
        }
    }
}

/// The blob of `model` with feature statistics `stats`, its integer scales calibrated on
/// `calibration` windows (training data).
pub fn export_blob(model: &DleModel, stats: &Stats, calibration: &[&WindowTensors]) -> Result<Vec<u8>, TrainError> {
    let (float_blob, linears) = float_part(model, stats)?;
    // A provisional integer section (unit scales) makes the float part parseable.
    let mut provisional = float_blob.clone();
    for l in &linears {
        integer_record(&mut provisional, l, 1.0, 1.0);
    }
    put_i32s(&mut provisional, (0..ATTENTIONS).flat_map(|_| [1 << 30, 31]));
    seal(&mut provisional);
    let blob = Blob::parse(&provisional).map_err(|e| TrainError::Export(format!("internal: provisional blob refused: {e}")))?;
    let mut cal = Calibration { inputs: vec![Histogram::new(); linears.len()], outputs: vec![Histogram::new(); linears.len()] };
    let mut scratch = Box::new(Scratch::new());
    let mut out: Box<HeadOutputs> = Box::new([[0.0; OUTPUTS]; shared_model::learned::window::WINDOW]);
    for t in calibration {
        forward_observed(&blob, t, 0, &mut scratch, &mut out, &mut cal).map_err(|e| TrainError::Export(e.to_string()))?;
    }
    let scale = |h: &Histogram| (h.quantile(CALIBRATION_QUANTILE) / f64::from(QMAX)) as f32;
    let mut in_scales: Vec<f32> = cal.inputs.iter().map(scale).collect();
    let out_scales: Vec<f32> = INT8_LINEARS.iter().zip(&cal.outputs).map(|(role, h)| if role.requantized() { scale(h) } else { 0.0 }).collect();
    for (k, role) in INT8_LINEARS.iter().enumerate().skip(1) {
        // The outer layer takes the int8 output of the inner one as it is.
        if *role == Role::Outer {
            in_scales[k] = out_scales[k - 1];
        }
    }
    let mut blob = float_blob;
    for (k, l) in linears.iter().enumerate() {
        integer_record(&mut blob, l, in_scales[k], out_scales[k]);
    }
    // The weighted values of an attention (scale of its Value layer / WEIGHT_ONE, a
    // probability of 1) feed its Output layer.
    for (k, role) in INT8_LINEARS.iter().enumerate() {
        if *role == Role::Output {
            let real = f64::from(out_scales[k - 1]) / (f64::from(WEIGHT_ONE) * f64::from(in_scales[k]));
            let (m, s) = multiplier_and_shift(real).ok_or_else(|| TrainError::Export(format!("attention scale {real} cannot be requantized")))?;
            put_i32s(&mut blob, [m, s]);
        }
    }
    seal(&mut blob);
    Blob::parse(&blob).map_err(|e| TrainError::Export(format!("exported blob refused: {e}")))?;
    Ok(blob)
}

/// Appends the integer record of `l` with input scale `s_in` and output scale `s_out`
/// (0: dequantized output).
fn integer_record(blob: &mut Vec<u8>, l: &LinearParams, s_in: f32, s_out: f32) {
    let weight_scales: Vec<f32> =
        (0..l.out).map(|o| (l.weight[o * l.inputs..(o + 1) * l.inputs].iter().fold(0.0f32, |m, w| m.max(w.abs())) / QMAX as f32).max(1e-12)).collect();
    put_f32s(blob, [s_in, s_out]);
    for (row, &scale) in l.weight.chunks(l.inputs).zip(&weight_scales) {
        blob.extend(row.iter().map(|&w| quantize(w, scale) as u8));
    }
    let accumulator_scale: Vec<f64> = weight_scales.iter().map(|&w| f64::from(s_in) * f64::from(w)).collect();
    put_i32s(blob, l.bias.iter().zip(&accumulator_scale).map(|(b, a)| (f64::from(*b) / a).round().clamp(i32::MIN as f64, i32::MAX as f64) as i32));
    let requant: Vec<(i32, i32)> =
        accumulator_scale.iter().map(|a| if s_out > 0.0 { multiplier_and_shift(a / f64::from(s_out)).unwrap_or((1 << 30, 62)) } else { (0, 0) }).collect();
    put_i32s(blob, requant.iter().map(|r| r.0));
    put_i32s(blob, requant.iter().map(|r| r.1));
    put_f32s(blob, accumulator_scale.iter().map(|&a| a as f32));
}

/// Appends the CRC-32 of everything before it.
fn seal(blob: &mut Vec<u8>) {
    let crc = crc32(blob);
    blob.extend_from_slice(&crc.to_le_bytes());
}
