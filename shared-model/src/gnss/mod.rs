//! GNSS measurement models: time scales, satellites, broadcast ephemerides and the satellite
//! states they give, geometry, atmosphere, SD/UD observables and receiver clock-jump repair.
//! Functions of one epoch's data; the only state across epochs is [`clock_jump::ClockJumpRepair`].

pub mod atmosphere;
pub mod clock_jump;
pub mod ephemeris;
pub mod geoid;
pub mod geometry;
pub mod observables;
pub mod satellite;
pub mod selftest;
pub mod time;
