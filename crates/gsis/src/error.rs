//! Error type shared by the library's stages: each variant names the file or key at fault.

use std::path::PathBuf;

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
    /// A parameter is out of its valid range.
    #[error("invalid parameter {name}: {reason}")]
    Param {
        /// The parameter's name.
        name: String,
        /// Why it is invalid.
        reason: String,
    },
    /// A stage could not produce a result from valid-looking input.
    #[error("{stage}: {reason}")]
    Stage {
        /// The stage (`flow`, `align`, `tomo`, ...), with the camera or frame where known.
        stage: String,
        /// What failed.
        reason: String,
    },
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
    /// `Ok` where `ok` holds, else a parameter error on `name` with the reason `why` gives.
    pub(crate) fn check(ok: bool, name: &str, why: impl FnOnce() -> String) -> Result<()> {
        if ok {
            Ok(())
        } else {
            Err(Error::param(name, why()))
        }
    }
    /// `error` met at `context` (a stage with its camera and frame, or a file), kept whole.
    pub fn within(context: impl std::fmt::Display, error: Error) -> Self {
        Error::In { context: context.to_string(), error: Box::new(error) }
    }
    /// The error a stage raised, under every context the pipeline added to it.
    pub fn innermost(&self) -> &Error {
        match self {
            Error::In { error, .. } => error.innermost(),
            other => other,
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

    #[test]
    fn a_stage_error_keeps_its_kind_under_the_pipeline_context() {
        let stage = Error::param("spline_degree", "4 is not 3 or 5");
        let e =
            Error::within("flow (cam2, frame_0003, refinement)", Error::within("cam2/frame_0003.png", stage));
        assert_eq!(
            e.to_string(),
            "flow (cam2, frame_0003, refinement): cam2/frame_0003.png: invalid parameter spline_degree: 4 is not 3 or 5"
        );
        assert!(matches!(e.innermost(), Error::Param { name, .. } if name == "spline_degree"));
    }
}
