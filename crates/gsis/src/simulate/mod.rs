//! Ray-traced forward model: phantoms of Δρ, BOS images with known truth, built-in scenes (Sect. 2.8 of the paper).

pub mod background;
pub mod phantom;
pub mod raytrace;
pub mod rng;
pub mod special;
