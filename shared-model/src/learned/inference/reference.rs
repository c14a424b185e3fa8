//! The f32 reference forward pass: the same network as the trainer's burn model, one token
//! row at a time. Attention scores are formed one query row at a time (never a
//! `window × window × heads` tensor), and keys/values of padding are never computed.

use super::blob::{Blob, BlobError, Cursor, LinearF32};
use super::kernels::{layer_norm, linear, linear_rows, relu, row_output, softmax};
use super::{Activations, HeadOutputs, Row, CONSTELLATIONS, DECODER_BLOCKS, D_FF, D_MODEL, ENCODER_BLOCKS, HEADS, HEAD_DIM, HEAD_HIDDEN, OUTPUTS};
use crate::learned::tokens::MP_INDICATORS;
use crate::learned::window::{WindowTensors, WINDOW};
use core::ops::Range;

/// Working memory of a forward pass (4 × window × d_model f32, 51 KiB): the token embedding
/// (later the decoder stream), the encoder stream, and the keys and values of one attention.
#[derive(Clone, Debug)]
pub struct Scratch {
    embedded: Activations,
    x: Activations,
    k: Activations,
    v: Activations,
}

impl Default for Scratch {
    fn default() -> Self {
        Self::new()
    }
}

impl Scratch {
    /// Zeroed scratch (a `const fn`, so that firmware can place it in a `static`).
    pub const fn new() -> Self {
        let z = [[0.0; D_MODEL]; WINDOW];
        Scratch { embedded: z, x: z, k: z, v: z }
    }
}

/// Token embedding of the valid positions of `t`, into `out`.
pub(super) fn embed(c: &mut Cursor<'_>, t: &WindowTensors, out: &mut Activations) -> Result<(), BlobError> {
    let constellation = c.table(CONSTELLATIONS, D_MODEL)?;
    let satellite = c.table(WINDOW, D_MODEL)?;
    let time = c.linear(D_MODEL, 1)?;
    let velocity = c.linear(D_MODEL, 3)?;
    let angles = c.linear(D_MODEL, 4)?;
    let mp = c.linear(D_MODEL, MP_INDICATORS)?;
    for (i, row) in out.iter_mut().enumerate().take(t.len) {
        let cons = usize::from(t.constellation.get(i).copied().unwrap_or(0));
        let sat = usize::from(t.satellite.get(i).copied().unwrap_or(0));
        for ((r, a), b) in row.iter_mut().zip(constellation.slice(cons * D_MODEL, D_MODEL).iter()).zip(satellite.slice(sat * D_MODEL, D_MODEL).iter()) {
            *r = a + b;
        }
        // Summed in the trainer's order: tables, time, velocity, angles, MP indicators (the
        // four projections of one output in turn, the same additions as one layer at a time).
        let (time_x, velocity_x, angles_x, mp_x) = (
            t.time.get(i..i + 1).unwrap_or(&[]),
            t.velocity.get(i).map_or(&[][..], |v| v),
            t.angles.get(i).map_or(&[][..], |v| v),
            t.mp.get(i).map_or(&[][..], |v| v),
        );
        let projections = row.iter_mut().zip(linear_rows(&time)).zip(linear_rows(&velocity)).zip(linear_rows(&angles)).zip(linear_rows(&mp));
        for ((((r, (wt, bt)), (wv, bv)), (wa, ba)), (wm, bm)) in projections {
            *r += row_output(wt, bt, time_x);
            *r += row_output(wv, bv, velocity_x);
            *r += row_output(wa, ba, angles_x);
            *r += row_output(wm, bm, mp_x);
        }
    }
    Ok(())
}

/// Sees the values at the quantization points of the integer path (calibration): the input
/// of every integer linear ([`super::blob::INT8_LINEARS`] index) and the output of those
/// whose output is requantized (after ReLU where one follows).
pub trait Observer {
    /// Input row of linear `linear`.
    fn input(&mut self, linear: usize, values: &[f32]);
    /// Output row of linear `linear`.
    fn output(&mut self, linear: usize, values: &[f32]);
    /// Attention probabilities of query `row` and `head` over the keys (window positions) in
    /// attention layer `layer` (counted in compute order: encoder self-attentions, then per
    /// decoder block its self- and cross-attention). Ignored unless implemented.
    fn attention(&mut self, layer: usize, row: usize, head: usize, probabilities: &[f32]) {
        let _ = (layer, row, head, probabilities);
    }
}

/// Observes nothing.
impl Observer for () {
    fn input(&mut self, _: usize, _: &[f32]) {}
    fn output(&mut self, _: usize, _: &[f32]) {}
}

/// The f32 cursor and the integer-linear index of a pass, with its observer.
struct Pass<'a, 'o, O: Observer> {
    c: Cursor<'a>,
    observer: &'o mut O,
    linear: usize,
    attention: usize,
}

impl<'a, O: Observer> Pass<'a, '_, O> {
    /// The next integer-path linear (its index, its weights).
    fn linear(&mut self, out: usize, inputs: usize) -> Result<(usize, LinearF32<'a>), BlobError> {
        let index = self.linear;
        self.linear += 1;
        Ok((index, self.c.linear(out, inputs)?))
    }
}

/// `x[i] = LN(x[i] + Attention(x[i], memory))` for the query `rows`, keys and values from the
/// first `len` rows of `memory` (or `x`); `k`, `v` scratch.
fn attention_block<O: Observer>(
    p: &mut Pass<'_, '_, O>,
    x: &mut Activations,
    memory: Option<&Activations>,
    len: usize,
    rows: Range<usize>,
    k: &mut Activations,
    v: &mut Activations,
) -> Result<(), BlobError> {
    let ((iq, wq), (ik, wk), (iv, wv), (io, wo)) =
        (p.linear(D_MODEL, D_MODEL)?, p.linear(D_MODEL, D_MODEL)?, p.linear(D_MODEL, D_MODEL)?, p.linear(D_MODEL, D_MODEL)?);
    let norm = p.c.norm()?;
    let layer = p.attention;
    p.attention += 1;
    {
        let memory: &Activations = memory.unwrap_or(x);
        for ((m, kr), vr) in memory.iter().zip(k.iter_mut()).zip(v.iter_mut()).take(len) {
            linear(&wk, m, kr);
            linear(&wv, m, vr);
            p.observer.input(ik, m);
            p.observer.input(iv, m);
            p.observer.output(ik, kr);
            p.observer.output(iv, vr);
        }
    }
    let scale = libm::sqrtf(HEAD_DIM as f32);
    let mut scores = [0.0f32; WINDOW];
    for (i, row) in x.iter_mut().enumerate().take(rows.end).skip(rows.start) {
        let mut q: Row = [0.0; D_MODEL];
        linear(&wq, row, &mut q);
        p.observer.input(iq, row);
        p.observer.output(iq, &q);
        let mut attended: Row = [0.0; D_MODEL];
        for h in 0..HEADS {
            let dims = h * HEAD_DIM..(h + 1) * HEAD_DIM;
            let (Some(qh), Some(scores)) = (q.get(dims.clone()), scores.get_mut(..len)) else { continue };
            for (s, kr) in scores.iter_mut().zip(k.iter()) {
                *s = qh.iter().zip(kr.get(dims.clone()).unwrap_or(&[])).fold(0.0, |a, (x, y)| a + x * y) / scale;
            }
            softmax(scores);
            p.observer.attention(layer, i, h, scores);
            for (s, vr) in scores.iter().zip(v.iter()) {
                for (a, vv) in attended.get_mut(dims.clone()).unwrap_or(&mut []).iter_mut().zip(vr.get(dims.clone()).unwrap_or(&[])) {
                    *a += s * vv;
                }
            }
        }
        p.observer.input(io, &attended);
        let mut projected: Row = [0.0; D_MODEL];
        linear(&wo, &attended, &mut projected);
        for (r, p) in row.iter_mut().zip(projected) {
            *r += p;
        }
        layer_norm(&norm, row);
    }
    Ok(())
}

/// `x[i] = LN(x[i] + FF(x[i]))` for `rows`.
fn feed_forward_block<O: Observer>(p: &mut Pass<'_, '_, O>, x: &mut Activations, rows: Range<usize>) -> Result<(), BlobError> {
    let ((i_inner, inner), (i_outer, outer)) = (p.linear(D_FF, D_MODEL)?, p.linear(D_MODEL, D_FF)?);
    let norm = p.c.norm()?;
    for row in x.iter_mut().take(rows.end).skip(rows.start) {
        let mut hidden = [0.0f32; D_FF];
        linear(&inner, row, &mut hidden);
        relu(&mut hidden);
        p.observer.input(i_inner, row);
        p.observer.output(i_inner, &hidden);
        p.observer.input(i_outer, &hidden);
        let mut f: Row = [0.0; D_MODEL];
        linear(&outer, &hidden, &mut f);
        for (r, v) in row.iter_mut().zip(f) {
            *r += v;
        }
        layer_norm(&norm, row);
    }
    Ok(())
}

/// Head outputs for every position of `t` (zeros on padding).
pub fn forward(blob: &Blob<'_>, t: &WindowTensors, s: &mut Scratch, out: &mut HeadOutputs) -> Result<(), BlobError> {
    forward_observed(blob, t, 0, s, out, &mut ())
}

/// Head outputs for positions `first..` of `t` only (the rest zero): the last decoder block
/// and the head skip the other query rows, which nothing downstream reads; the outputs
/// computed are those of [`forward`], bit for bit.
pub fn forward_from(blob: &Blob<'_>, t: &WindowTensors, first: usize, s: &mut Scratch, out: &mut HeadOutputs) -> Result<(), BlobError> {
    forward_observed(blob, t, first, s, out, &mut ())
}

/// [`forward_from`], showing `observer` the values at the integer path's quantization points.
pub fn forward_observed<O: Observer>(
    blob: &Blob<'_>,
    t: &WindowTensors,
    first: usize,
    s: &mut Scratch,
    out: &mut HeadOutputs,
    observer: &mut O,
) -> Result<(), BlobError> {
    let mut p = Pass { c: blob.f32_cursor(), observer, linear: 0, attention: 0 };
    let len = t.len.min(WINDOW);
    embed(&mut p.c, t, &mut s.embedded)?;
    s.x = s.embedded;
    for _ in 0..ENCODER_BLOCKS {
        attention_block(&mut p, &mut s.x, None, len, 0..len, &mut s.k, &mut s.v)?;
        feed_forward_block(&mut p, &mut s.x, 0..len)?;
    }
    for block in 0..DECODER_BLOCKS {
        let rows = if block + 1 == DECODER_BLOCKS { first.min(len)..len } else { 0..len };
        attention_block(&mut p, &mut s.embedded, None, len, rows.clone(), &mut s.k, &mut s.v)?;
        attention_block(&mut p, &mut s.embedded, Some(&s.x), len, rows.clone(), &mut s.k, &mut s.v)?;
        feed_forward_block(&mut p, &mut s.embedded, rows)?;
    }
    head(&mut p.c, &s.embedded, first.min(len)..len, out, linear)
}

/// The MLP head (f32 in both passes) on `rows` of the decoder stream, its linears by `linear`
/// (which must give [`linear`]'s values: the integer pass's kernels bring their own).
pub(super) fn head(
    c: &mut Cursor<'_>,
    x: &Activations,
    rows: Range<usize>,
    out: &mut HeadOutputs,
    linear: fn(&LinearF32<'_>, &[f32], &mut [f32]),
) -> Result<(), BlobError> {
    let (hidden_layer, output_layer) = (c.linear(HEAD_HIDDEN, D_MODEL)?, c.linear(OUTPUTS, HEAD_HIDDEN)?);
    *out = [[0.0; OUTPUTS]; WINDOW];
    for (row, o) in x.iter().zip(out.iter_mut()).take(rows.end).skip(rows.start) {
        let mut hidden = [0.0f32; HEAD_HIDDEN];
        linear(&hidden_layer, row, &mut hidden);
        relu(&mut hidden);
        linear(&output_layer, &hidden, o);
    }
    Ok(())
}
