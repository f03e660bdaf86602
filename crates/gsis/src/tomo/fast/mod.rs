//! The fast paths of the TV reconstruction ([`super::regularised`]), kept apart from the
//! algorithm they speed up: each computes what the plain solver computes, only faster.
//!
//! - [`lanes`]: the primal–dual iterations of [`super::pdhg`] for four slices at once, one
//!   slice per vector lane, the projector's rows read once for all four.
//! - [`batch`]: warm-started slices of a volume grouped four by four into [`lanes`].

pub(in crate::tomo) mod batch;
pub(in crate::tomo) mod lanes;
