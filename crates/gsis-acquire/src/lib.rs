//! Acquisition for gsis: camera nodes and a coordinator that triggers the ring together and
//! collects every frame into the dataset layout of docs/dataset.md section 3 (the paper's Sect.
//! 2.2: six Raspberry Pi 4B with HQ cameras on a Wi-Fi hotspot, triggered together).
//!
//! A node ([`node`]) serves HTTP/1.1 (hyper over tokio) to signed requests only
//! ([`auth`]: HMAC-SHA256 with the rig's pre-shared key, timestamp and nonce against replay),
//! fires its camera ([`backend`]: `rpicam-still`, the forward model, or recorded files) at a
//! scheduled instant or a GPIO edge ([`trigger`]), and keeps each frame with its SHA-256 in
//! its [`store`] until the coordinator acknowledges it. The coordinator ([`capture`])
//! measures each node's clock offset ([`clock`]), schedules the burst on its own clock,
//! downloads with verification and resume ([`client`]), stores a frame only when every
//! camera's copy is verified, and writes [`summary`] records to `DATASET/capture.json`.
#![deny(missing_docs)]
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod auth;
pub mod backend;
pub mod body;
pub mod capture;
pub mod client;
pub mod clock;
pub mod error;
pub mod health;
pub mod node;
pub mod store;
pub mod summary;
pub mod trigger;
pub mod wire;

pub use auth::Key;
pub use capture::{capture, CaptureOptions};
pub use error::{Error, Result};
pub use node::{serve, spawn, NodeConfig};

/// Version, reported by nodes and in summaries.
pub const VERSION: &str = env!("CARGO_PKG_VERSION");

/// A multi-threaded tokio runtime for the blocking entry points.
fn runtime() -> crate::Result<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .map_err(|e| crate::Error::failed("runtime", e.to_string()))
}

/// Binds `listen` (`host:port`) and serves the node until the process ends (`gsis node`).
pub fn run_node(listen: &str, cfg: NodeConfig) -> crate::Result<()> {
    runtime()?.block_on(async {
        let l = tokio::net::TcpListener::bind(listen)
            .await
            .map_err(|e| crate::Error::param("listen", format!("cannot listen on {listen}: {e}")))?;
        // spawn opens the store (and refuses it, if it is not the node's) before it says the
        // node is listening.
        let node = spawn(l, cfg)?;
        node.await.map_err(|e| crate::Error::failed("node", e.to_string()))
    })
}

/// [`capture()`] on its own runtime (`gsis capture`).
pub fn capture_blocking(
    rig_path: &std::path::Path,
    key: &Key,
    out: &std::path::Path,
    opts: &CaptureOptions,
    progress: &dyn gsis::pipeline::Progress,
) -> crate::Result<summary::CaptureRecord> {
    runtime()?.block_on(capture(rig_path, key, out, opts, progress))
}
