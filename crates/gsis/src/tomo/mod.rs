//! Tomographic reconstruction of one cross-section per Z from few views (Sect. 2.6 of the paper).

pub mod geometry;
pub mod phantom;
pub mod projector;

pub use geometry::Geometry;
pub use projector::{Projector, Support};
