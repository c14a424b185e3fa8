//! The three training routes, their optimiser and schedule, validation, checkpoints and resume.
//!
//! - SPRVO: supervised from scratch (Laplace heteroscedastic loss on standardized labels).
//! - SSL: JEPA pretraining: a prediction branch (masked tokens' MP projection replaced by the
//!   MASK embedding) through encoder, decoder and head must match the target branch's encoder
//!   representations (the same encoder on the unmasked sequence, no EMA) on the masked tokens;
//!   VICReg variance and covariance on the target branch's encoder representations.
//! - FNT: the SSL encoder (token embedding + encoder blocks) frozen, decoder and head new,
//!   supervised loss.
//!
//! AdamW, no weight decay on the embedding tables and LayerNorm parameters; linear warm-up then
//! cosine decay to 10 % of the base rate. Every step draws its batch with the run's own saved
//! random generator and re-seeds the dropout streams from the seed and the step number, so a
//! run resumed from its checkpoint continues exactly like an uninterrupted one. Steps are
//! data-parallel over `workers` threads (the CPU backend runs each on one core).

use crate::batch::{Batch, Sequence, SequenceSet};
use crate::checksum::{verify_checksum, write_checksum};
use crate::config::{learning_rate, StageConfig, TrainConfig};
use crate::dropout;
use crate::error::TrainError;
use crate::loss::{covariance_term, gather_rows, laplace_nll, laplace_nll_sum, mask_tensor, satellite_means, sector_mask, variance_term};
use crate::network::{Decoder, DleModel};
use burn::module::{Module, ModuleMapper, Param, ParamGroup};
use burn::optim::{AdamWConfig, GradientsAccumulator, GradientsParams, ModuleOptimizer};
use burn::prelude::*;
use host_gnss::rng::Rng;
use serde::{Deserialize, Serialize};
use shared_model::learned::window::{MeanStd, WINDOW};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// The training routes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Route {
    /// Supervised from scratch.
    Sprvo,
    /// Self-supervised pretraining.
    Ssl,
    /// Finetuning on a frozen SSL encoder.
    Fnt,
}

impl Route {
    fn stage(self, cfg: &TrainConfig) -> StageConfig {
        match self {
            Route::Sprvo => cfg.supervised,
            Route::Ssl => cfg.pretraining,
            Route::Fnt => cfg.finetuning,
        }
    }
}

/// Metrics of one epoch.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EpochMetrics {
    /// 1-based epoch.
    pub epoch: usize,
    /// Mean training loss of the epoch.
    pub train_loss: f64,
    /// Learning rate at the epoch's last step.
    pub learning_rate: f64,
    /// Training throughput (token positions of the batches per second, padding excluded).
    pub tokens_per_s: f64,
    /// Validation loss (Laplace NLL, or the SSL loss for SSL).
    pub val_loss: Option<f64>,
    /// Validation mean absolute error of the corrections (m), supervised routes.
    pub val_mae_m: Option<f64>,
    /// Share of validation errors inside the predicted ±σ band, supervised routes.
    pub val_sigma_coverage: Option<f64>,
}

/// What [`train`] reports while it runs.
#[derive(Debug, Clone, Copy)]
pub enum TrainProgress {
    /// A step has finished (for a progress bar).
    Step(StepProgress),
    /// An epoch has finished, validated and been checkpointed.
    Epoch(EpochMetrics),
}

/// Progress of a step, for a progress bar.
#[derive(Debug, Clone, Copy)]
pub struct StepProgress {
    /// 1-based epoch.
    pub epoch: usize,
    /// Epochs in all.
    pub epochs: usize,
    /// Step within the epoch (1-based).
    pub step: usize,
    /// Steps per epoch.
    pub steps: usize,
    /// Running mean loss of the epoch.
    pub loss: f64,
    /// Current learning rate.
    pub learning_rate: f64,
    /// Tokens per second so far in the epoch.
    pub tokens_per_s: f64,
}

/// Saved with every checkpoint.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct TrainState {
    route: Route,
    epochs_done: usize,
    steps_done: usize,
    rng: Rng,
    history: Vec<EpochMetrics>,
}

/// The result of a training run.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TrainOutcome {
    /// Route.
    pub route: Route,
    /// Trainable and frozen parameters of the model.
    pub parameters: usize,
    /// Training sequences and their labelled newest-epoch tokens.
    pub train_sequences: usize,
    /// Validation sequences.
    pub validation_sequences: usize,
    /// Per epoch.
    pub history: Vec<EpochMetrics>,
}

/// Data of a run.
pub struct TrainData {
    /// Training sequences.
    pub train: SequenceSet,
    /// Validation sequences.
    pub validation: SequenceSet,
}

fn optimizer(stage: &StageConfig) -> ModuleOptimizer {
    // No weight decay on the embedding tables (`*_embedding`) and LayerNorms (`norm_*`).
    let no_decay = ParamGroup::from_any_predicates(vec!["_embedding", "norm_"]);
    AdamWConfig::new().with_weight_decay(stage.weight_decay as f32).init().with_group(no_decay, AdamWConfig::new().with_weight_decay(0.0).build(), None)
}

/// Where a run keeps its files.
pub struct RunFiles {
    dir: PathBuf,
}

impl RunFiles {
    /// Files under `dir`.
    pub fn new(dir: &Path) -> Self {
        RunFiles { dir: dir.to_path_buf() }
    }
    fn checkpoint(&self) -> PathBuf {
        self.dir.join("checkpoint")
    }
    /// The final model (burnpack).
    pub fn model(&self) -> PathBuf {
        self.dir.join("model.bpk")
    }
    /// The metrics JSON.
    pub fn metrics(&self) -> PathBuf {
        self.dir.join("metrics.json")
    }
    /// The training curve CSV.
    pub fn curve(&self) -> PathBuf {
        self.dir.join("curve.csv")
    }
}

/// Writes model, optimizer and state into a fresh folder, then swaps it in for the previous
/// checkpoint, so that an interruption leaves either the old or the new checkpoint whole.
fn save_checkpoint(files: &RunFiles, model: &DleModel, optim: &ModuleOptimizer, state: &TrainState) -> Result<(), TrainError> {
    let dir = files.checkpoint();
    let tmp = dir.with_extension("tmp");
    let old = dir.with_extension("old");
    let _ = std::fs::remove_dir_all(&tmp);
    std::fs::create_dir_all(&tmp).map_err(|e| TrainError::file(&tmp, e))?;
    model.clone().save_file(tmp.join("model.bpk")).map_err(|e| TrainError::file(&tmp, format!("{e:?}")))?;
    optim.save(tmp.join("optimizer.bpk")).map_err(|e| TrainError::file(&tmp, format!("{e:?}")))?;
    write_checksum(&tmp.join("model.bpk"))?;
    write_checksum(&tmp.join("optimizer.bpk"))?;
    let json = serde_json::to_string_pretty(state).map_err(|e| TrainError::file(&tmp, e))?;
    std::fs::write(tmp.join("state.json"), json).map_err(|e| TrainError::file(&tmp, e))?;
    let _ = std::fs::remove_dir_all(&old);
    if dir.exists() {
        std::fs::rename(&dir, &old).map_err(|e| TrainError::file(&dir, e))?;
    }
    std::fs::rename(&tmp, &dir).map_err(|e| TrainError::file(&dir, e))?;
    let _ = std::fs::remove_dir_all(&old);
    Ok(())
}

/// A fresh model of the route (FNT: encoder of the SSL model at `encoder_from`, frozen).
fn fresh_model(route: Route, cfg: &TrainConfig, encoder_from: Option<&Path>, device: &Device) -> Result<DleModel, TrainError> {
    device.seed(cfg.seed);
    Ok(match route {
        Route::Sprvo => DleModel::supervised(&cfg.model, device),
        Route::Ssl => DleModel::self_supervised(&cfg.model, device),
        Route::Fnt => {
            let path = encoder_from.ok_or_else(|| TrainError::Setup("the fnt route needs --encoder <SSL model.bpk>".into()))?;
            verify_checksum(path)?;
            let ssl = DleModel::self_supervised(&cfg.model, device)
                .try_load_file(path)
                .map_err(|e| TrainError::file(path, format!("cannot load the SSL model: {e:?}")))?;
            DleModel { encoder: ssl.encoder.freeze(), decoder: Decoder::new(&cfg.model, 2, cfg.model.decoder_dropout_finetune, device) }
        }
    })
}

/// The loss of one batch in one graph (validation; the reference for [`step_gradients`]).
/// SSL uses `rng` for the sector masks.
pub fn batch_loss(route: Route, cfg: &TrainConfig, model: &DleModel, batch: &Batch, az_el: &[&[(f32, f32); WINDOW]], rng: &mut Rng) -> Tensor<1> {
    match route {
        Route::Sprvo | Route::Fnt => {
            let out = model.forward(&batch.inputs, None);
            laplace_nll(out.output, batch.target.clone(), batch.labelled.clone())
        }
        Route::Ssl => {
            let device = batch.target.device();
            let masks: Vec<[bool; WINDOW]> =
                az_el.iter().zip(&batch.valid).map(|(ae, v)| sector_mask(ae, v, cfg.ssl.sector_fraction, cfg.ssl.max_elevation_deg, rng)).collect();
            let (_, target, _) = model.encoder.forward(&batch.inputs, None);
            let predicted = model.forward(&batch.inputs, Some(mask_tensor(&masks, &device))).output;
            let masked = flat_positions(&masks);
            let invariance = squared_difference_sum(predicted, target.clone(), &masked) * invariance_scale(cfg, masked.len());
            invariance + vicreg_spread(cfg, target, &batch.satellite, &batch.valid)
        }
    }
}

/// Sum of the squared differences of `predicted` and `target` (`[b, n, d]`) at the flat
/// positions `rows` (zero when there are none).
fn squared_difference_sum(predicted: Tensor<3>, target: Tensor<3>, rows: &[usize]) -> Tensor<1> {
    if rows.is_empty() {
        return Tensor::<1>::zeros([1], &target.device());
    }
    let diff = gather_rows(predicted, rows) - gather_rows(target, rows);
    (diff.clone() * diff).sum()
}

/// The invariance weight over the mean's count (`masked` tokens × d): the weighted invariance
/// term is [`squared_difference_sum`] times this.
fn invariance_scale(cfg: &TrainConfig, masked: usize) -> f64 {
    cfg.ssl.invariance / (masked.max(1) * cfg.model.d_model) as f64
}

/// The weighted VICReg variance and covariance terms of the target representations `z`
/// (`[b, n, d]`) of the batch's sequences.
fn vicreg_spread(cfg: &TrainConfig, z: Tensor<3>, satellite: &[[u8; WINDOW]], valid: &[[bool; WINDOW]]) -> Tensor<1> {
    variance_term(gather_rows(z.clone(), &flat_positions(valid))) * cfg.ssl.variance
        + covariance_term(satellite_means(z, satellite, valid)) * cfg.ssl.covariance
}

/// Loss and gradients of one training step on `picks`, data-parallel: the sequences are split
/// over `cfg.workers` threads, each with its own autodiff graph, and the gradients add up to
/// the whole batch's (in a fixed order: the result depends on the worker count only through
/// rounding). Worker `w` seeds its dropout stream from `step_seed` and `w`.
pub fn step_gradients(
    route: Route,
    cfg: &TrainConfig,
    model: &DleModel,
    picks: &[&Sequence],
    rng: &mut Rng,
    step_seed: u64,
    device: &Device,
) -> Result<(f64, GradientsParams), TrainError> {
    let share = picks.len().div_ceil(cfg.workers.max(1)).max(1);
    let worker_seed = |w: usize| step_seed ^ (w as u64).wrapping_mul(0xD6E8_FEB8_6659_FD93);
    let parts = match route {
        Route::Sprvo | Route::Fnt => supervised_parts(model, picks, share, &worker_seed, device)?,
        Route::Ssl => ssl_parts(cfg, model, picks, share, rng, &worker_seed, device)?,
    };
    let mut sum = GradientsAccumulator::new();
    let mut loss = 0.0;
    for (value, grads) in parts {
        loss += value;
        sum.accumulate(model, grads);
    }
    Ok((loss, sum.grads()))
}

/// Runs `work(w, item)` for every item on a thread of its own; the results in item order.
fn on_workers<I: Send, R: Send>(items: Vec<I>, work: impl Fn(usize, I) -> R + Sync) -> Result<Vec<R>, TrainError> {
    std::thread::scope(|scope| {
        let work = &work;
        let handles: Vec<_> = items.into_iter().enumerate().map(|(w, item)| scope.spawn(move || work(w, item))).collect();
        handles.into_iter().map(|h| h.join()).collect::<Result<Vec<_>, _>>()
    })
    .map_err(|_| TrainError::Worker)
}

/// Supervised shares: each worker's part of the Laplace sum divided by the whole batch's
/// labelled count.
fn supervised_parts(
    model: &DleModel,
    picks: &[&Sequence],
    share: usize,
    worker_seed: &(dyn Fn(usize) -> u64 + Sync),
    device: &Device,
) -> Result<Vec<(f64, GradientsParams)>, TrainError> {
    let labelled = picks.iter().map(|s| s.labelled.iter().filter(|&&l| l).count()).sum::<usize>().max(1) as f64;
    on_workers(picks.chunks(share).collect(), |w, chunk| {
        dropout::seed(worker_seed(w));
        let model = &own_graph(model);
        let batch = Batch::new(chunk, device);
        let out = model.forward(&batch.inputs, None);
        let loss = laplace_nll_sum(out.output, batch.target, batch.labelled) / labelled;
        (scalar(loss.clone()), GradientsParams::from_grads(loss.backward(), model))
    })
}

/// One SSL worker's two branches, kept for its backward pass.
struct SslBranches {
    model: DleModel,
    target: Tensor<3>,
    invariance: Tensor<1>,
}

/// SSL shares. The invariance term is a sum over masked tokens: each worker takes its part,
/// divided by the batch's masked count and d. The VICReg variance and covariance span the whole
/// batch: the workers' target representations are gathered (detached) into one leaf, the two
/// terms and their gradient with respect to it computed once, and every worker back-propagates
/// its rows `g` of that gradient through its own graph as `sum(target · g)`, which gives the
/// whole batch's gradients. The masks are drawn from `rng` in sequence order, as in
/// [`batch_loss`].
fn ssl_parts(
    cfg: &TrainConfig,
    model: &DleModel,
    picks: &[&Sequence],
    share: usize,
    rng: &mut Rng,
    worker_seed: &(dyn Fn(usize) -> u64 + Sync),
    device: &Device,
) -> Result<Vec<(f64, GradientsParams)>, TrainError> {
    let masks: Vec<[bool; WINDOW]> =
        picks.iter().map(|s| sector_mask(&s.az_el, &s.tensors.valid, cfg.ssl.sector_fraction, cfg.ssl.max_elevation_deg, rng)).collect();
    let scale = invariance_scale(cfg, flat_positions(&masks).len());
    let branches = on_workers(picks.chunks(share).zip(masks.chunks(share)).collect(), |w, (chunk, chunk_masks)| {
        dropout::seed(worker_seed(w));
        let model = own_graph(model);
        let batch = Batch::new(chunk, device);
        let (_, target, _) = model.encoder.forward(&batch.inputs, None);
        let predicted = model.forward(&batch.inputs, Some(mask_tensor(chunk_masks, device))).output;
        let invariance = squared_difference_sum(predicted, target.clone(), &flat_positions(chunk_masks)) * scale;
        SslBranches { model, target, invariance }
    })?;
    let whole = Tensor::cat(branches.iter().map(|b| b.target.clone().detach()).collect(), 0).require_grad();
    let valid: Vec<[bool; WINDOW]> = picks.iter().map(|s| s.tensors.valid).collect();
    let satellite: Vec<[u8; WINDOW]> = picks.iter().map(|s| s.tensors.satellite).collect();
    let spread = vicreg_spread(cfg, whole.clone(), &satellite, &valid);
    let spread_value = scalar(spread.clone());
    let upstream = whole.grad(&spread.backward()).ok_or_else(|| TrainError::Setup("the VICReg terms gave no gradient".into()))?;
    let upstream = Tensor::<3>::from_data(upstream.into_data(), device);
    let mut offset = 0;
    let items: Vec<(SslBranches, Tensor<3>)> = branches
        .into_iter()
        .map(|b| {
            let len = b.target.dims()[0];
            offset += len;
            let rows = upstream.clone().narrow(0, offset - len, len);
            (b, rows)
        })
        .collect();
    let mut parts = on_workers(items, |_, (b, rows)| {
        let loss = b.invariance.clone() + (b.target * rows).sum();
        (scalar(b.invariance), GradientsParams::from_grads(loss.backward(), &b.model))
    })?;
    if let Some(first) = parts.first_mut() {
        first.0 += spread_value;
    }
    Ok(parts)
}

/// Flat positions (`s · WINDOW + i`) where `flags[s][i]` is set.
fn flat_positions(flags: &[[bool; WINDOW]]) -> Vec<usize> {
    flags.iter().enumerate().flat_map(|(s, f)| (0..WINDOW).filter(move |&i| f[i]).map(move |i| s * WINDOW + i)).collect()
}

/// `model` with every float parameter a fresh autodiff leaf (the same ids, values and gradient
/// tracking). burn merges the graphs of tensors that share a node and runs a merged graph's
/// backward passes one at a time; workers on their own leaves keep their graphs apart.
fn own_graph(model: &DleModel) -> DleModel {
    struct Reroot;
    impl ModuleMapper for Reroot {
        fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
            param.map(|t| {
                let tracked = t.is_require_grad();
                t.detach().set_require_grad(tracked)
            })
        }
    }
    model.clone().map(&mut Reroot)
}

fn scalar(t: Tensor<1>) -> f64 {
    t.into_data().try_to_vec::<f32>().map(|v| f64::from(v[0])).unwrap_or(f64::NAN)
}

/// Sequences per validation batch.
const VALIDATION_BATCH: usize = 256;

/// Sums of one worker's validation batches.
#[derive(Default)]
struct ValidationSums {
    loss: f64,
    batches: usize,
    abs_err_m: f64,
    inside: usize,
    labelled: usize,
}

impl ValidationSums {
    fn add(mut self, other: ValidationSums) -> ValidationSums {
        self.loss += other.loss;
        self.batches += other.batches;
        self.abs_err_m += other.abs_err_m;
        self.inside += other.inside;
        self.labelled += other.labelled;
        self
    }
}

/// One validation batch's sums. SSL draws batch `k`'s sector masks from a stream of its own,
/// so that the result does not depend on how batches are spread over workers.
fn validation_batch(route: Route, cfg: &TrainConfig, model: &DleModel, k: usize, chunk: &[Sequence], correction: &MeanStd, device: &Device) -> ValidationSums {
    let refs: Vec<&Sequence> = chunk.iter().collect();
    let batch = Batch::new(&refs, device);
    let mut sums = ValidationSums { batches: 1, ..ValidationSums::default() };
    if route == Route::Ssl {
        let az_el: Vec<&[(f32, f32); WINDOW]> = chunk.iter().map(|s| &s.az_el).collect();
        let mut rng = Rng::new(cfg.seed ^ 0x5A11 ^ (k as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15));
        sums.loss = scalar(batch_loss(route, cfg, model, &batch, &az_el, &mut rng));
        return sums;
    }
    let output = model.forward(&batch.inputs, None).output;
    sums.loss = scalar(laplace_nll(output.clone(), batch.target, batch.labelled));
    let out = output.into_data().try_to_vec::<f32>().unwrap_or_default();
    for (s, seq) in chunk.iter().enumerate() {
        for i in (0..WINDOW).filter(|&i| seq.labelled[i]) {
            let (pred, log_sigma) = (out[(s * WINDOW + i) * 2], out[(s * WINDOW + i) * 2 + 1]);
            let err = (seq.target[i] - pred).abs();
            sums.abs_err_m += f64::from(err * correction.std);
            sums.inside += usize::from(err <= log_sigma.exp());
            sums.labelled += 1;
        }
    }
    sums
}

/// The metrics of one validation pass; `None` where the set is empty or has no labels.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Validation {
    /// Mean loss per batch (the route's objective).
    pub loss: Option<f64>,
    /// Mean absolute correction error over labelled positions (m); supervised routes only.
    pub mae_m: Option<f64>,
    /// Share of labelled positions whose error lies inside the predicted ±σ band.
    pub sigma_coverage: Option<f64>,
}

/// Validation: loss, and for supervised routes MAE (m) and ±σ coverage over labelled
/// positions. The batches are spread over `cfg.workers` threads.
pub fn validate(route: Route, cfg: &TrainConfig, model: &DleModel, set: &SequenceSet, correction: &MeanStd, device: &Device) -> Result<Validation, TrainError> {
    if set.sequences.is_empty() {
        return Ok(Validation::default());
    }
    let model = &model.valid();
    let workers = cfg.workers.max(1);
    let mut shares: Vec<Vec<(usize, &[Sequence])>> = vec![Vec::new(); workers];
    for (k, chunk) in set.sequences.chunks(VALIDATION_BATCH).enumerate() {
        shares[k % workers].push((k, chunk));
    }
    let parts = on_workers(shares, |_, share| {
        share.into_iter().fold(ValidationSums::default(), |sums, (k, chunk)| sums.add(validation_batch(route, cfg, model, k, chunk, correction, device)))
    })?;
    let total = parts.into_iter().fold(ValidationSums::default(), ValidationSums::add);
    let labelled = (total.labelled > 0).then_some(total.labelled as f64);
    Ok(Validation {
        loss: Some(total.loss / total.batches.max(1) as f64),
        mae_m: labelled.map(|n| total.abs_err_m / n),
        sigma_coverage: labelled.map(|n| total.inside as f64 / n),
    })
}

/// Trains `route`; resumes from the checkpoint in `dir` when `resume` is set and one exists.
/// `stop_after_epochs` ends the run early (after a checkpoint), as an interruption would.
/// `progress` hears of every step and of every epoch trained by this call (not of the epochs
/// a resumed checkpoint already holds), each epoch after its checkpoint is written.
#[allow(clippy::too_many_arguments)]
pub fn train(
    route: Route,
    cfg: &TrainConfig,
    data: &TrainData,
    correction: &MeanStd,
    dir: &Path,
    resume: bool,
    encoder_from: Option<&Path>,
    stop_after_epochs: Option<usize>,
    device: &Device,
    progress: &mut dyn FnMut(TrainProgress),
) -> Result<TrainOutcome, TrainError> {
    let files = RunFiles::new(dir);
    std::fs::create_dir_all(dir).map_err(|e| TrainError::file(dir, e))?;
    let stage = route.stage(cfg);
    if data.train.sequences.is_empty() {
        return Err(TrainError::Setup("no training sequences (check the split and the datasets)".into()));
    }
    let samples = cfg.samples_per_epoch.unwrap_or(data.train.sequences.len()).max(1);
    let steps_per_epoch = samples.div_ceil(stage.batch_size.max(1));
    let total_steps = steps_per_epoch * stage.epochs;
    let mut model = fresh_model(route, cfg, encoder_from, device)?;
    let mut optim = optimizer(&stage);
    let mut state = TrainState { route, epochs_done: 0, steps_done: 0, rng: Rng::new(cfg.seed), history: Vec::new() };
    let ckpt = files.checkpoint();
    if resume && ckpt.join("state.json").exists() {
        let text = std::fs::read_to_string(ckpt.join("state.json")).map_err(|e| TrainError::file(&ckpt, e))?;
        state = serde_json::from_str(&text).map_err(|e| TrainError::file(&ckpt, e))?;
        if state.route != route {
            return Err(TrainError::file(&ckpt, format!("the checkpoint is of route {:?}, not {route:?}", state.route)));
        }
        verify_checksum(&ckpt.join("model.bpk"))?;
        verify_checksum(&ckpt.join("optimizer.bpk"))?;
        model = model.try_load_file(ckpt.join("model.bpk")).map_err(|e| TrainError::file(&ckpt, format!("{e:?}")))?;
        optim = optim.load(ckpt.join("optimizer.bpk")).map_err(|e| TrainError::file(&ckpt, format!("{e:?}")))?;
    }
    let last_epoch = stop_after_epochs.map_or(stage.epochs, |n| (state.epochs_done + n).min(stage.epochs));
    while state.epochs_done < last_epoch {
        let epoch = state.epochs_done + 1;
        let start = Instant::now();
        let (mut loss_sum, mut tokens) = (0.0, 0usize);
        let mut lr = 0.0;
        for step in 1..=steps_per_epoch {
            lr = learning_rate(&stage, state.steps_done, total_steps);
            let step_seed = cfg.seed.wrapping_mul(0x9E37_79B9).wrapping_add(state.steps_done as u64);
            let picks: Vec<&Sequence> = (0..stage.batch_size.min(samples))
                .map(|_| &data.train.sequences[(state.rng.next_u64() % data.train.sequences.len() as u64) as usize])
                .collect();
            tokens += picks.iter().map(|s| s.tensors.len).sum::<usize>();
            let (loss, grads) = step_gradients(route, cfg, &model, &picks, &mut state.rng, step_seed, device)?;
            loss_sum += loss;
            model = optim.step(lr, model, grads);
            state.steps_done += 1;
            let elapsed = start.elapsed().as_secs_f64().max(1e-9);
            progress(TrainProgress::Step(StepProgress {
                epoch,
                epochs: stage.epochs,
                step,
                steps: steps_per_epoch,
                loss: loss_sum / step as f64,
                learning_rate: lr,
                tokens_per_s: tokens as f64 / elapsed,
            }));
        }
        let tokens_per_s = tokens as f64 / start.elapsed().as_secs_f64().max(1e-9);
        let val = validate(route, cfg, &model, &data.validation, correction, device)?;
        let metrics = EpochMetrics {
            epoch,
            train_loss: loss_sum / steps_per_epoch as f64,
            learning_rate: lr,
            tokens_per_s,
            val_loss: val.loss,
            val_mae_m: val.mae_m,
            val_sigma_coverage: val.sigma_coverage,
        };
        state.history.push(metrics);
        state.epochs_done = epoch;
        save_checkpoint(&files, &model, &optim, &state)?;
        progress(TrainProgress::Epoch(metrics));
    }
    let outcome = TrainOutcome {
        route,
        parameters: model.num_params(),
        train_sequences: data.train.sequences.len(),
        validation_sequences: data.validation.sequences.len(),
        history: state.history.clone(),
    };
    if state.epochs_done == stage.epochs {
        model.clone().save_file(files.model()).map_err(|e| TrainError::file(&files.model(), format!("{e:?}")))?;
        write_checksum(&files.model())?;
        let json = serde_json::to_string_pretty(&outcome).map_err(|e| TrainError::file(&files.metrics(), e))?;
        std::fs::write(files.metrics(), json).map_err(|e| TrainError::file(&files.metrics(), e))?;
        let mut csv = String::from("epoch,train_loss,learning_rate,tokens_per_s,val_loss,val_mae_m,val_sigma_coverage\n");
        let opt = |v: Option<f64>| v.map_or(String::new(), |x| format!("{x:.6}"));
        for h in &outcome.history {
            csv += &format!(
                "{},{:.6},{:.3e},{:.0},{},{},{}\n",
                h.epoch,
                h.train_loss,
                h.learning_rate,
                h.tokens_per_s,
                opt(h.val_loss),
                opt(h.val_mae_m),
                opt(h.val_sigma_coverage)
            );
        }
        std::fs::write(files.curve(), csv).map_err(|e| TrainError::file(&files.curve(), e))?;
    }
    Ok(outcome)
}
