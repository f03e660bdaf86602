//! The library's error: the file-shaped errors of reading and writing a dataset, the run's own,
//! and each stage's typed error ([`crate::flow::Error`], [`crate::tomo::Error`], ...) kept whole,
//! so that `?` crosses stages and a caller can still match the stage's variant.

use std::path::PathBuf;

/// Declares a stage's error type `Error` with the variants every stage has (an invalid
/// parameter with its name, a shape mismatch, a failure on valid-looking input), the
/// constructors the stage's code calls, and its `Result`. Extra variants, each with its doc
/// comment, follow `wraps`: each holds another error whole and prints as it (`transparent`),
/// with a `From` for `?`.
macro_rules! stage_error {
    ($stage:literal $(, wraps { $($(#[doc = $doc:literal])+ $wrap:ident($inner:ty),)+ })?) => {
        #[doc = concat!("What can go wrong in the ", $stage, " stage.")]
        #[derive(Debug, thiserror::Error)]
        #[non_exhaustive]
        pub enum Error {
            /// A parameter is out of its valid range.
            #[error("invalid parameter {name}: {reason}")]
            Param {
                /// The parameter's name (the key of its `[processing]` table where it has one).
                name: String,
                /// Why it is invalid.
                reason: String,
            },
            /// Two arrays that must match in shape do not.
            #[error("shape mismatch in {what}: expected {expected:?}, found {found:?}")]
            Shape {
                /// Which input.
                what: String,
                /// The shape required.
                expected: Vec<usize>,
                /// The shape given.
                found: Vec<usize>,
            },
            /// The stage could not produce a result from valid-looking input.
            #[error("{stage}: {reason}")]
            Stage {
                /// The stage, with the camera where known (`align (cam2)`).
                stage: String,
                /// What failed.
                reason: String,
            },
            $($(
                $(#[doc = $doc])+
                #[error(transparent)]
                $wrap(#[from] $inner),
            )+)?
        }

        #[doc = concat!("Result with the ", $stage, " stage's [`Error`].")]
        pub type Result<T, E = Error> = std::result::Result<T, E>;

        impl Error {
            /// A parameter error.
            pub fn param(name: impl Into<String>, reason: impl Into<String>) -> Self {
                Error::Param { name: name.into(), reason: reason.into() }
            }
            /// A failure of the stage (named with its camera where known).
            pub fn stage(stage: impl Into<String>, reason: impl Into<String>) -> Self {
                Error::Stage { stage: stage.into(), reason: reason.into() }
            }
            /// `Ok` where `ok` holds, else a parameter error on `name` with the reason `why` gives.
            // Not every stage checks its ranges through it.
            #[allow(dead_code)]
            pub(crate) fn check(ok: bool, name: &str, why: impl FnOnce() -> String) -> Result<()> {
                if ok {
                    Ok(())
                } else {
                    Err(Error::param(name, why()))
                }
            }
        }
    };
}
pub(crate) use stage_error;

/// Everything that can go wrong in gsis, with the file, key or stage it concerns.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A file could not be read or written.
    // The OS error is part of the message, not a `source`: a cause chain printed by the
    // command line would otherwise repeat it.
    #[error("{path}: {error}")]
    Io {
        /// The file concerned.
        path: PathBuf,
        /// The operating system's error.
        error: std::io::Error,
    },
    /// An image file is unreadable, truncated or of an unsupported kind.
    #[error("{path}: cannot decode image: {reason}")]
    Image {
        /// The image file.
        path: PathBuf,
        /// What the decoder said.
        reason: String,
    },
    /// A `.npy` file is malformed or holds the wrong type or shape.
    #[error("{path}: {reason}")]
    Npy {
        /// The array file.
        path: PathBuf,
        /// What is wrong with it.
        reason: String,
    },
    /// rig.toml (or a scene file) is malformed or holds an invalid value.
    #[error("{path}: {key}: {reason}")]
    Config {
        /// The configuration file.
        path: PathBuf,
        /// The offending key, dotted (`camera[2].angle_deg`).
        key: String,
        /// What is wrong with it.
        reason: String,
    },
    /// The dataset folder is missing parts or holds inconsistent images.
    #[error("{path}: {reason}")]
    Dataset {
        /// The folder or file at fault.
        path: PathBuf,
        /// What is wrong with it.
        reason: String,
    },
    /// An option of the run or of a reader is out of its valid range.
    #[error("invalid parameter {name}: {reason}")]
    Param {
        /// The parameter's name.
        name: String,
        /// Why it is invalid.
        reason: String,
    },
    /// The run could not go on (a frame with missing images, a writing thread that stopped, a
    /// report that could not be encoded).
    #[error("{stage}: {reason}")]
    Stage {
        /// The step (`write`, `summary`, ...), with the frame where known.
        stage: String,
        /// What failed.
        reason: String,
    },
    // The stages' errors print as they are: the variant adds no words, and `source()` is the
    // stage's own cause, so that a printed cause chain says each thing once.
    /// The optical-flow stage's error (displacement of the background, paper §2.1).
    #[error(transparent)]
    Flow(#[from] crate::flow::Error),
    /// The alignment stage's error (markers and the camera's pose).
    #[error(transparent)]
    Align(#[from] crate::align::Error),
    /// The field-correction stage's error (brightness, blur, mask and camera motion).
    #[error(transparent)]
    Field(#[from] crate::field::Error),
    /// The line-integral stage's error (the Poisson solve, paper eq. 4).
    #[error(transparent)]
    Poisson(#[from] crate::poisson::Error),
    /// The tomography stage's error (sinograms and reconstruction).
    #[error(transparent)]
    Tomo(#[from] crate::tomo::Error),
    /// The volume stage's error (the stacked slices and their files and pictures).
    #[error(transparent)]
    Volume(#[from] crate::volume::Error),
    /// The plume-figure stage's error.
    #[error(transparent)]
    Plume(#[from] crate::plume::Error),
    /// The simulator's error.
    #[error(transparent)]
    Simulate(#[from] crate::simulate::Error),
    /// A stage's error where the pipeline met it, kept whole (its variant with the file, key
    /// or parameter) under the camera and frame it concerns; [`Error::innermost`] reaches it.
    // Printed as `context: error`, and so not a `source`, as for `Io`.
    #[error("{context}: {error}")]
    In {
        /// Where: the stage with the camera and frame (`flow (cam2, frame_0003)`) or the file.
        context: String,
        /// The stage's own error.
        error: Box<Error>,
    },
}

/// Result with the library's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

impl Error {
    /// An I/O error on `path`.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Error::Io { path: path.into(), error: source }
    }
    /// A configuration error at `key` of the file `path`.
    pub fn config(path: impl Into<PathBuf>, key: impl Into<String>, reason: impl Into<String>) -> Self {
        Error::Config { path: path.into(), key: key.into(), reason: reason.into() }
    }
    /// A parameter error.
    pub fn param(name: impl Into<String>, reason: impl Into<String>) -> Self {
        Error::Param { name: name.into(), reason: reason.into() }
    }
    /// A dataset error at `path`.
    pub fn dataset(path: impl Into<PathBuf>, reason: impl Into<String>) -> Self {
        Error::Dataset { path: path.into(), reason: reason.into() }
    }
    /// `error` met at `context` (a stage with its camera and frame, or a file), kept whole.
    pub fn within(context: impl std::fmt::Display, error: impl Into<Error>) -> Self {
        Error::In { context: context.to_string(), error: Box::new(error.into()) }
    }
    /// The error a stage raised, under every context the pipeline added to it (and under the
    /// simulator or the volume's writers, for the file or stage error they met).
    pub fn innermost(&self) -> &Error {
        match self {
            Error::In { error, .. } => error.innermost(),
            Error::Simulate(crate::simulate::Error::Other(error))
            | Error::Volume(crate::volume::Error::File(error)) => error.innermost(),
            other => other,
        }
    }
    /// The typed error of the stage that raised this one (a [`crate::flow::Error`],
    /// [`crate::tomo::Error`], ...), under every context, for `downcast_ref`; `None` for the
    /// file-shaped errors and the run's own.
    pub fn stage_error(&self) -> Option<&(dyn std::error::Error + Send + Sync + 'static)> {
        match self.innermost() {
            Error::Flow(e) => Some(e),
            Error::Align(e) => Some(e),
            Error::Field(e) => Some(e),
            Error::Poisson(e) => Some(e),
            Error::Tomo(e) => Some(e),
            Error::Volume(e) => Some(e),
            Error::Plume(e) => Some(e),
            Error::Simulate(e) => Some(e),
            _ => None,
        }
    }
    /// The name and reason of an invalid parameter, of the run or of any stage; any other
    /// error back as it was.
    pub fn into_param(self) -> std::result::Result<(String, String), Error> {
        use crate::{align, field, flow, plume, poisson, simulate, tomo, volume};
        match self {
            Error::Param { name, reason }
            | Error::Flow(flow::Error::Param { name, reason })
            | Error::Align(align::Error::Param { name, reason })
            | Error::Field(field::Error::Param { name, reason })
            | Error::Poisson(poisson::Error::Param { name, reason })
            | Error::Tomo(tomo::Error::Param { name, reason })
            | Error::Volume(volume::Error::Param { name, reason })
            | Error::Plume(plume::Error::Param { name, reason })
            | Error::Simulate(simulate::Error::Param { name, reason }) => Ok((name, reason)),
            other => Err(other),
        }
    }
    /// A stage failure.
    pub fn stage(stage: impl Into<String>, reason: impl Into<String>) -> Self {
        Error::Stage { stage: stage.into(), reason: reason.into() }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{flow, poisson};

    #[test]
    fn a_stage_error_keeps_its_type_under_the_pipeline_context() {
        let stage = flow::Error::param("spline_degree", "4 is not 3 or 5");
        let e =
            Error::within("flow (cam2, frame_0003, refinement)", Error::within("cam2/frame_0003.png", stage));
        // The text a person reads: each context, then the stage's own words, once.
        assert_eq!(
            e.to_string(),
            "flow (cam2, frame_0003, refinement): cam2/frame_0003.png: invalid parameter spline_degree: 4 is not 3 or 5"
        );
        assert!(matches!(
            e.innermost(),
            Error::Flow(flow::Error::Param { name, .. }) if name == "spline_degree"
        ));
        let typed = e.stage_error().and_then(|s| s.downcast_ref::<flow::Error>());
        assert!(matches!(typed, Some(flow::Error::Param { name, .. }) if name == "spline_degree"));
        // A stage's variant adds no words and no second link to a printed cause chain.
        assert!(std::error::Error::source(e.innermost()).is_none());
    }

    #[test]
    fn the_refinements_poisson_error_stays_a_poisson_error_inside_the_flow_stage() {
        let e: Error =
            flow::Error::from(poisson::Error::stage("poisson", "no valid displacement pixel")).into();
        assert_eq!(e.to_string(), "poisson: no valid displacement pixel");
        assert!(matches!(&e, Error::Flow(flow::Error::Poisson(poisson::Error::Stage { reason, .. }))
            if reason == "no valid displacement pixel"));
    }

    #[test]
    fn every_stages_parameter_error_reads_as_the_runs() {
        let cases: Vec<Error> = vec![
            Error::param("threshold", "2 must lie strictly between 0 and 1"),
            crate::align::Error::param("threshold", "2 must lie strictly between 0 and 1").into(),
            crate::tomo::Error::param("threshold", "2 must lie strictly between 0 and 1").into(),
            crate::simulate::Error::param("threshold", "2 must lie strictly between 0 and 1").into(),
        ];
        for e in cases {
            assert_eq!(e.to_string(), "invalid parameter threshold: 2 must lie strictly between 0 and 1");
            let (name, reason) = e.into_param().expect("a parameter error");
            assert_eq!(
                (name.as_str(), reason.as_str()),
                ("threshold", "2 must lie strictly between 0 and 1")
            );
        }
        let file = Error::dataset("frames", "no frame is present in every camera");
        assert!(file.into_param().is_err());
    }
}
