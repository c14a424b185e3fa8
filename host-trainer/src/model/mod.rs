//! The DLE-PVT transformer on the host (burn): architecture, training sequences, objectives,
//! and the SPRVO / SSL / FNT training routes.

pub mod attention_softmax;
pub mod batch;
pub mod config;
pub mod dropout;
pub mod export;
pub mod loss;
pub mod network;
pub mod train;
