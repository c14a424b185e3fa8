//! One epoch's least-squares fix: the initial WLS of an epoch's measurements ([`initial`])
//! on the fixed-dimension WLS / Levenberg-Marquardt solver ([`solver`]), each fix with its
//! validity (DOPs and the χ² test, [`validity`]). No state across epochs: the solver's seed
//! is an argument.

pub mod initial;
pub mod solver;
pub mod validity;
