//! Kirchhoff: equation-based, acausal modelling in Rust.
pub use kirchhoff_dae as dae;
