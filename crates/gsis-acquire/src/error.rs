//! Errors of acquisition: each names the file, key, node or step at fault; a failure of the
//! processing library (writing the dataset's files, decoding an image, rendering a simulated
//! frame) is kept whole as [`Error::Library`].

use std::path::PathBuf;

/// Everything that can go wrong in a capture or on a camera node.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A file or socket could not be read or written.
    // The OS error is part of the message, not a `source`: a cause chain printed by the
    // command line would otherwise repeat it.
    #[error("{path}: {error}")]
    Io {
        /// The file (or address) concerned.
        path: PathBuf,
        /// The operating system's error.
        error: std::io::Error,
    },
    /// rig.toml, the key file or a node's settings hold an invalid value.
    #[error("{path}: {key}: {reason}")]
    Config {
        /// The configuration file.
        path: PathBuf,
        /// The offending key, dotted.
        key: String,
        /// What is wrong with it.
        reason: String,
    },
    /// An option or a value received is out of its valid range.
    #[error("invalid parameter {name}: {reason}")]
    Param {
        /// The parameter's name.
        name: String,
        /// Why it is invalid.
        reason: String,
    },
    /// The dataset being written, or a folder a node serves, is missing parts or inconsistent.
    #[error("{path}: {reason}")]
    Dataset {
        /// The folder or file at fault.
        path: PathBuf,
        /// What is wrong with it.
        reason: String,
    },
    /// A step of the acquisition failed (trigger, transfer, a node's answer, the runtime).
    #[error("{step}: {reason}")]
    Failed {
        /// The step, with the node or frame where known.
        step: String,
        /// What failed.
        reason: String,
    },
    /// The processing library failed.
    #[error(transparent)]
    Library(#[from] gsis::Error),
}

/// Result with acquisition's [`Error`].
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
    /// A failed step of the acquisition.
    pub fn failed(step: impl Into<String>, reason: impl Into<String>) -> Self {
        Error::Failed { step: step.into(), reason: reason.into() }
    }
}
