//! Model and training configuration, read from TOML (`config/train.toml` holds the paper's
//! Table 2 defaults).

use crate::error::TrainError;
use serde::{Deserialize, Serialize};
use shared_model::learned::inference::{DECODER_BLOCKS, D_FF, D_MODEL, ENCODER_BLOCKS, HEADS, HEAD_HIDDEN};

/// Architecture.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelConfig {
    /// Embedding dimension.
    pub d_model: usize,
    /// Attention heads.
    pub heads: usize,
    /// Feed-forward hidden dimension.
    pub d_ff: usize,
    /// Encoder blocks.
    pub encoder_blocks: usize,
    /// Decoder blocks.
    pub decoder_blocks: usize,
    /// Hidden width of the MLP head.
    pub head_hidden: usize,
    /// Encoder dropout.
    pub encoder_dropout: f64,
    /// Decoder dropout during SSL.
    pub decoder_dropout_ssl: f64,
    /// Decoder dropout in supervised training and finetuning.
    pub decoder_dropout_finetune: f64,
}

impl Default for ModelConfig {
    /// The dimensions of this build's `shared-model` network, where they are defined
    /// (`shared_model::learned::inference`), and the paper's dropout.
    fn default() -> Self {
        ModelConfig {
            d_model: D_MODEL,
            heads: HEADS,
            d_ff: D_FF,
            encoder_blocks: ENCODER_BLOCKS,
            decoder_blocks: DECODER_BLOCKS,
            head_hidden: HEAD_HIDDEN,
            encoder_dropout: 0.1,
            decoder_dropout_ssl: 0.0,
            decoder_dropout_finetune: 0.1,
        }
    }
}

impl ModelConfig {
    /// Whether this architecture is the one this build's `shared-model` runs (so that a model
    /// trained with it can be exported and evaluated); the error names every dimension that
    /// differs.
    pub fn check_against_network(&self) -> Result<(), TrainError> {
        let network = ModelConfig::default();
        let dims = |m: &ModelConfig| {
            [
                ("d_model", m.d_model),
                ("heads", m.heads),
                ("d_ff", m.d_ff),
                ("encoder_blocks", m.encoder_blocks),
                ("decoder_blocks", m.decoder_blocks),
                ("head_hidden", m.head_hidden),
            ]
        };
        let differ: Vec<String> =
            dims(self).iter().zip(dims(&network)).filter(|(a, b)| a.1 != b.1).map(|((name, a), (_, b))| format!("{name} {a} (the network has {b})")).collect();
        if differ.is_empty() {
            return Ok(());
        }
        Err(TrainError::Setup(format!(
            "the model's dimensions are not this build's shared-model network: {} (the 500k configurations run on a build with --features wide-network, the others on the default build)",
            differ.join(", ")
        )))
    }
}

/// Optimisation of one training stage (the paper's Table 2 row).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StageConfig {
    /// Base learning rate (after warm-up).
    pub base_lr: f64,
    /// AdamW weight decay (not applied to embeddings and LayerNorm).
    pub weight_decay: f64,
    /// Share of the steps spent in linear warm-up.
    pub warmup_fraction: f64,
    /// Epochs.
    pub epochs: usize,
    /// Sequences per batch.
    pub batch_size: usize,
}

/// The SSL objective (JEPA masking and VICReg weights).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SslConfig {
    /// Share of the sky (azimuth) of the masked sector.
    pub sector_fraction: f64,
    /// Tokens below this elevation (deg) inside the sector are masked.
    pub max_elevation_deg: f64,
    /// VICReg invariance weight.
    pub invariance: f64,
    /// VICReg variance weight.
    pub variance: f64,
    /// VICReg covariance weight.
    pub covariance: f64,
}

impl Default for SslConfig {
    fn default() -> Self {
        SslConfig { sector_fraction: 0.25, max_elevation_deg: 40.0, invariance: 1.0, variance: 1.0, covariance: 0.01 }
    }
}

/// Everything `dlepvt train` needs besides the data.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    /// Architecture.
    #[serde(default)]
    pub model: ModelConfig,
    /// SSL pretraining stage.
    pub pretraining: StageConfig,
    /// Finetuning stage (encoder frozen).
    pub finetuning: StageConfig,
    /// Supervised training from scratch.
    pub supervised: StageConfig,
    /// SSL objective.
    #[serde(default)]
    pub ssl: SslConfig,
    /// Sequences per epoch; default: one per epoch-end position of the training data.
    pub samples_per_epoch: Option<usize>,
    /// Random seed (initialisation, sampling, dropout).
    #[serde(default)]
    pub seed: u64,
    /// Threads sharing each supervised batch (data parallel; SSL uses one).
    #[serde(default = "one_worker")]
    pub workers: usize,
}

fn one_worker() -> usize {
    1
}

impl TrainConfig {
    /// The paper's Table 2 (pretraining 1e-4 / 0.04 / 30 % / 50 / 1000, finetuning
    /// 3e-4 / 0.01 / 10 % / 30 / 500, SPRVO 3e-4 / 0.01 / 70 % / 80 / 500), two workers.
    pub fn paper() -> Self {
        TrainConfig {
            model: ModelConfig::default(),
            pretraining: StageConfig { base_lr: 1e-4, weight_decay: 0.04, warmup_fraction: 0.3, epochs: 50, batch_size: 1000 },
            finetuning: StageConfig { base_lr: 3e-4, weight_decay: 0.01, warmup_fraction: 0.1, epochs: 30, batch_size: 500 },
            supervised: StageConfig { base_lr: 3e-4, weight_decay: 0.01, warmup_fraction: 0.7, epochs: 80, batch_size: 500 },
            ssl: SslConfig::default(),
            samples_per_epoch: None,
            seed: 0,
            workers: 2,
        }
    }
}

impl TrainConfig {
    /// Reads a configuration file and checks its model against this build's network
    /// ([`ModelConfig::check_against_network`]), before any training.
    pub fn read(path: &std::path::Path) -> Result<TrainConfig, TrainError> {
        let text = std::fs::read_to_string(path).map_err(|e| TrainError::file(path, format!("cannot read: {e}")))?;
        let cfg: TrainConfig = toml::from_str(&text).map_err(|e| TrainError::file(path, e))?;
        cfg.model.check_against_network().map_err(|e| TrainError::file(path, e))?;
        Ok(cfg)
    }
}

/// Linear warm-up to `base` over `warmup_fraction` of `total` steps, then cosine decay to
/// 10 % of `base` at the last step.
pub fn learning_rate(stage: &StageConfig, step: usize, total: usize) -> f64 {
    let total = total.max(1) as f64;
    let warm = (stage.warmup_fraction * total).max(1.0);
    let s = step as f64;
    if s < warm {
        return stage.base_lr * (s + 1.0) / warm;
    }
    let progress = ((s - warm) / (total - 1.0 - warm).max(1.0)).clamp(0.0, 1.0);
    let floor = 0.1 * stage.base_lr;
    floor + (stage.base_lr - floor) * 0.5 * (1.0 + (std::f64::consts::PI * progress).cos())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn schedule_warms_up_then_decays_to_a_tenth() {
        let s = TrainConfig::paper().supervised;
        let total = 1000;
        assert!((learning_rate(&s, 0, total) - s.base_lr / 700.0).abs() < 1e-12);
        assert!((learning_rate(&s, 699, total) - s.base_lr).abs() < 1e-12);
        assert!(learning_rate(&s, 800, total) < s.base_lr);
        assert!((learning_rate(&s, 999, total) - 0.1 * s.base_lr).abs() < 1e-9);
        let config_file = include_str!("../../config/train.toml");
        assert_eq!(toml::from_str::<TrainConfig>(config_file).unwrap(), TrainConfig::paper());
    }

    #[test]
    fn configurations_are_checked_against_the_network_at_load() {
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../config");
        for name in ["train.toml", "train-cpu.toml", "train-cpu-4x.toml", "train-cpu-8x.toml"] {
            assert_eq!(TrainConfig::read(&root.join(name)).map(|c| c.model), Ok(ModelConfig::default()), "{name}");
        }
        let wide = TrainConfig::read(&root.join("train-500k.toml"));
        if D_MODEL == 76 {
            assert!(wide.is_ok(), "{wide:?}");
        } else {
            let why = wide.unwrap_err().to_string();
            assert!(
                why.contains("train-500k.toml")
                    && why.contains("d_model 76 (the network has 32)")
                    && why.contains("head_hidden 152")
                    && why.contains("wide-network"),
                "{why}"
            );
        }
        let tiny = ModelConfig { d_model: 8, ..ModelConfig::default() };
        assert!(matches!(tiny.check_against_network(), Err(TrainError::Setup(why)) if why.contains("d_model 8")));
    }
}
