//! Ray-traced forward model (Sect. 2.8 of the paper, docs/dataset.md sections 1–6): phantoms of Δρ,
//! BOS images rendered through them with known truth, calibration images with an injected
//! misalignment, built-in and user scenes.
//!
//! Flow: a [`Scene`] (built-in via [`builtin_scene`] or a file via [`Scene::load`]) →
//! [`simulate`] traces every camera ([`raytrace`]), renders its images ([`render`]) and the
//! expected figures ([`truth`]) → a [`Simulation`] that the CLI writes as a dataset.

pub mod background;
pub mod builtin;
pub mod dataset;
pub mod field;
pub mod flow_cases;
pub mod optics;
pub mod phantom;
pub mod raytrace;
pub mod render;
pub mod rng;
pub mod scene;
pub mod shapes;
pub mod slice_phantom;
pub mod special;
pub mod truth;
pub mod write;

pub use builtin::{builtin_scene, BUILTIN_SCENES};
pub use dataset::{simulate, simulate_with, Simulation};
pub use field::{CameraConditions, Field, RandomBounds};
pub use phantom::{Blob, Jet, Phantom, Profile};
pub use scene::{Misalignment, Scene};
pub use write::write_dataset;

crate::error::stage_error!("simulation", wraps {
    /// A file, configuration or other stage's error met while simulating.
    Other(Box<crate::Error>),
});

/// `?` on the library's error, or a stage's, keeps it whole under [`Error::Other`].
macro_rules! other {
    ($($from:ty),+) => {
        $(impl From<$from> for Error {
            fn from(e: $from) -> Self {
                Error::Other(Box::new(e.into()))
            }
        })+
    };
}
other!(crate::Error, crate::flow::Error, crate::poisson::Error, crate::tomo::Error, crate::align::Error);
