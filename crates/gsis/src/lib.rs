//! gsis: the 3D gas schlieren imaging sensor (3D-GSIS) of Imtiaz et al. (2026), tomographic
//! background-oriented schlieren from a ring of cameras to the density of a gas plume and the
//! absorption path length of remote-emission-sensing laser beams.
//!
//! The data flows one way, each stage a module that takes arrays and a geometry and returns
//! arrays:
//!
//! | stage | module | paper |
//! | --- | --- | --- |
//! | displacement `w` from reference and flow image | [`flow`] | Sect. 2.3 |
//! | gas constants, ambient state | [`physics`] | App. A, Table 1 |
//! | field conditions: brightness, masks, camera motion, refusals | [`field`] | (BOS practice; docs/dataset.md §8) |
//! | line-integrated density ρ* (Poisson) | [`poisson`] | Sect. 2.4, App. B |
//! | the spectral Poisson solver shared by [`poisson`] and the refinement of `w_ray` ([`flow::refine`]) | [`poisson::fast`] | App. B |
//! | marker alignment | [`align`] | Sect. 2.5 |
//! | slice reconstruction | [`tomo`] | Sect. 2.6 |
//! | slices to volume, outputs | [`volume`] | Sect. 2.7 |
//! | diameter, centre, beam path length | [`plume`] | Sect. 3.3 |
//! | synthetic datasets with truth | [`simulate`] | Sect. 2.8–2.9 |
//!
//! [`pipeline`] runs them in this order for every frame. Each stage's fast paths sit under it
//! (`tomo::fast`, [`poisson::fast`]), behind the algorithm they implement.
//!
//! Each stage has its own error type (`flow::Error`, `tomo::Error`, ...: an invalid parameter
//! with its name, a shape mismatch, a failure); [`Error`] holds it whole beside the errors of
//! files and keys, under the camera and frame where the pipeline met it ([`Error::innermost`]).
//!
//! The contract (rig file, dataset layout, frames, signs, outputs) is `docs/dataset.md`; its
//! conventions are restated in [`geometry`].
#![deny(missing_docs)]
// `!(x > 0.0)` is deliberate throughout: it rejects NaN, which `x <= 0.0` lets through.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod align;
pub mod error;
pub mod field;
pub mod flow;
pub mod geometry;
pub mod io;
pub mod physics;
pub mod pipeline;
pub mod plume;
pub mod poisson;
pub mod simd;
pub mod simulate;
pub mod tomo;
pub mod volume;

pub use error::{Error, Result};

/// Version of the library, written into every summary.
pub const VERSION: &str = env!("CARGO_PKG_VERSION");

/// The dataset of `data/lab-pipe-independent`, made by an independent implementation of the
/// contract (used by tests and benchmarks).
pub fn example_dataset() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/lab-pipe-independent")
}
