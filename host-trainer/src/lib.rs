//! The DLE-PVT transformer on the host (burn): architecture, training sequences, objectives,
//! the SPRVO / SSL / FNT training routes, and the export to the weights blob with its integer
//! calibration. Reads the prepared datasets, splits and statistics of `host-gnss`.

pub mod attention_softmax;
pub mod batch;
pub mod checksum;
pub mod config;
pub mod dropout;
pub mod error;
pub mod export;
pub mod loss;
pub mod network;
pub mod train;
