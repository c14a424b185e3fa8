//! What the network sees and computes: tokens from an initial fix ([`tokens`]), the
//! 100-token window ([`window`]), the weights blob and the f32 reference and integer forward
//! passes ([`inference`], where the network's dimensions are defined once).

pub mod inference;
pub mod tokens;
pub mod window;
