//! Acquisition: triggering a ring of camera nodes over the network and collecting their
//! frames into a dataset safely (the paper's Sect. 2.2: Raspberry Pi camera nodes on a Wi-Fi
//! hotspot with a common trigger).
//!
//! [`collect::capture_frame`] sends every node of the rig (`[[camera]] address`) one request
//! to expose at a common instant, receives the encoded images with a length and checksum
//! ([`protocol`]), decodes each, checks its size against the camera's reference, and only then
//! writes all of them atomically; a frame missing from one camera never reaches the dataset.
//! [`node::serve`] is the node side, with a capture command or a folder of recorded frames.

pub mod collect;
pub mod node;
pub mod protocol;

pub use collect::{capture_frame, CaptureOptions, Delivered};
pub use node::{serve, FrameSource};
