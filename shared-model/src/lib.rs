//! DLE-PVT shared core: everything the host and the Cortex-M co-processor compute alike.
//!
//! `#![no_std]`, no allocator, no panics on any input: every fallible operation returns a
//! `Result`, capacities are compile-time constants ([`MAX_SATS`]), and all floating-point
//! transcendental functions come from `libm` so that host and MCU give bit-identical results.
//!
//! The flow of one epoch (see `DESIGN.md`):
//! [`observables::ObsEpoch`] → [`clock_jump::ClockJumpRepair`] → [`baseline::solve_epoch`]
//! (satellite states from [`ephemeris`], geometry from [`geometry`], atmosphere from
//! [`atmosphere`] in UD mode, single differences against a base in SD mode) →
//! [`solver`] (weighted least squares for position/clocks and velocity/drift).
#![cfg_attr(not(test), no_std)]
#![forbid(unsafe_code)]
#![deny(
    clippy::unwrap_used,
    clippy::expect_used,
    clippy::panic,
    clippy::indexing_slicing,
    clippy::unreachable
)]
#![cfg_attr(test, allow(clippy::unwrap_used, clippy::indexing_slicing))]

pub mod atmosphere;
pub mod baseline;
pub mod clock_jump;
pub mod crc32;
pub mod driver;
pub mod engine;
pub mod ephemeris;
pub mod framing;
pub mod geometry;
pub mod inference;
pub mod lnav;
pub mod observables;
pub mod rtcm;
pub mod satellite;
pub mod selftest;
pub mod solver;
pub mod stream;
pub mod time;
pub mod tokens;
pub mod ubx;
pub mod window;

/// Largest number of satellites tracked in one epoch (all constellations together).
pub const MAX_SATS: usize = 64;

/// Speed of light in vacuum (m/s), as used by every GNSS ICD.
pub const SPEED_OF_LIGHT: f64 = 299_792_458.0;

/// 3-vector of `f64` (ECEF metres, m/s, ...).
pub type Vec3 = nalgebra::Vector3<f64>;
/// 3×3 matrix of `f64` (rotations, position covariances).
pub type Mat3 = nalgebra::Matrix3<f64>;
