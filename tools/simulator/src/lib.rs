//! The DLE-PVT urban multipath simulator: unlimited labelled and unlabelled scenarios with
//! exact truth, written as ordinary RINEX + manifest so every tool reads them unchanged.

pub mod city;
pub mod generate;
pub mod output;
pub mod signal;
pub mod trajectory;
