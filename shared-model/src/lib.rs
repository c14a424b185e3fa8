//! DLE-PVT shared core: everything the host and the Cortex-M co-processor compute alike.
//!
//! `#![no_std]`, no allocator, no panics on any input: every fallible operation returns a
//! `Result`, capacities are compile-time constants ([`MAX_SATS`]), and all floating-point
//! transcendental functions come from `libm` so that host and MCU give bit-identical results.
//!
//! The folders are the pipeline's layers, each using only those before it in this list
//! (README.md beside this crate draws the data flow and states each folder's contract):
//! [`gnss`] (time, satellites, ephemerides, geometry, atmosphere, observables, clock-jump
//! repair) → [`wire`] (UBX, RTCM 3 and LNAV bytes to and from those types) → [`fix`] (the
//! initial WLS, the solver) → [`learned`] (tokens, window, network) → [`engine`] (the one
//! epoch driver, the DLE-PVT engine with MAPA, the co-processor's stream engine).
#![cfg_attr(not(test), no_std)]
#![forbid(unsafe_code)]
#![deny(clippy::unwrap_used, clippy::expect_used, clippy::panic, clippy::indexing_slicing, clippy::unreachable)]
#![cfg_attr(test, allow(clippy::unwrap_used, clippy::indexing_slicing))]

pub mod engine;
pub mod fix;
pub mod gnss;
pub mod learned;
pub mod wire;

/// Largest number of satellites tracked in one epoch (all constellations together).
pub const MAX_SATS: usize = 64;

/// Speed of light in vacuum (m/s), as used by every GNSS ICD.
pub const SPEED_OF_LIGHT: f64 = 299_792_458.0;

/// 3-vector of `f64` (ECEF metres, m/s, ...).
pub type Vec3 = nalgebra::Vector3<f64>;
/// 3×3 matrix of `f64` (rotations, position covariances).
pub type Mat3 = nalgebra::Matrix3<f64>;
