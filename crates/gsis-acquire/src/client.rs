//! The coordinator's side of one node: signed HTTP/1.1 requests (hyper client over tokio, a
//! fresh connection per request so a restarted node is simply reached again), replies whose
//! signature is checked, and file downloads that resume with `Range` after a broken transfer.

use std::path::Path;
use std::time::Duration;

use bytes::Bytes;
use http_body_util::{BodyExt, Full};
use hyper::body::Incoming;
use hyper::header::{CONTENT_RANGE, CONTENT_TYPE, HOST, RANGE};
use hyper::{Request, Response, StatusCode};
use hyper_util::rt::TokioIo;
use serde::de::DeserializeOwned;
use tokio::io::AsyncWriteExt;

use crate::auth::{
    new_nonce, sign_request, verify_response, Key, BODY_HEADER, NONCE_HEADER, SIGNATURE_HEADER, TIME_HEADER,
};
use crate::clock::{now_unix_ns, Exchange};
use crate::wire::{Ack, AckReply, CaptureReply, CaptureRequest, FrameMeta, Status};

/// Largest JSON reply read, bytes.
const MAX_REPLY_BYTES: usize = 64 << 20;

/// Why a request failed.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Failure {
    /// The node could not be reached or the connection broke: worth retrying.
    Transient(String),
    /// The node refused or answered wrongly: retrying will not help.
    Fatal(String),
}

impl std::fmt::Display for Failure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Failure::Transient(m) | Failure::Fatal(m) => f.write_str(m),
        }
    }
}

/// One node of the rig, as the coordinator sees it.
#[derive(Debug, Clone)]
pub struct NodeClient {
    /// Camera name.
    pub camera: String,
    /// `host:port`.
    pub address: String,
    key: Key,
    /// Time allowed to connect and for each read, per request.
    pub timeout: Duration,
}

impl NodeClient {
    /// A client of the node of `camera` at `address`.
    pub fn new(camera: &str, address: &str, key: Key, timeout: Duration) -> Self {
        NodeClient { camera: camera.to_string(), address: address.to_string(), key, timeout }
    }

    async fn send(
        &self,
        method: &str,
        path: &str,
        body: Vec<u8>,
        range_from: Option<u64>,
        wait: Duration,
    ) -> Result<(Response<Incoming>, String, i64), Failure> {
        let t = |what: &str, e: &dyn std::fmt::Display| {
            Failure::Transient(format!("{} ({}): {what}: {e}", self.camera, self.address))
        };
        let stream = tokio::time::timeout(self.timeout, tokio::net::TcpStream::connect(&self.address))
            .await
            .map_err(|_| t("connect", &"timed out"))?
            .map_err(|e| t("connect", &e))?;
        let _ = stream.set_nodelay(true);
        let (mut sender, conn) = hyper::client::conn::http1::handshake(TokioIo::new(stream))
            .await
            .map_err(|e| t("handshake", &e))?;
        tokio::spawn(async move {
            let _ = conn.await;
        });
        let nonce = new_nonce();
        let s = sign_request(
            &self.key,
            &self.camera,
            method,
            path,
            &body,
            (now_unix_ns() / 1_000_000) as u64,
            &nonce,
        );
        let mut req = Request::builder()
            .method(method)
            .uri(path)
            .header(HOST, self.address.as_str())
            .header(TIME_HEADER, s.time_ms.to_string())
            .header(NONCE_HEADER, &s.nonce)
            .header(SIGNATURE_HEADER, &s.signature)
            .header(BODY_HEADER, &s.body_sha256);
        if !body.is_empty() {
            req = req.header(CONTENT_TYPE, "application/json");
        }
        if let Some(from) = range_from {
            req = req.header(RANGE, format!("bytes={from}-"));
        }
        let req =
            req.body(Full::new(Bytes::from(body))).map_err(|e| Failure::Fatal(format!("request: {e}")))?;
        // The clock exchange starts here, with the connection open, so that both legs are one
        // transit each (connecting first would lengthen only the outward leg).
        let t0 = now_unix_ns();
        let resp = tokio::time::timeout(wait, sender.send_request(req))
            .await
            .map_err(|_| t(&format!("{method} {path}"), &"no reply in time"))?
            .map_err(|e| t(&format!("{method} {path}"), &e))?;
        Ok((resp, nonce, t0))
    }

    /// A signed JSON request; the reply must carry a valid signature. Returns the reply and
    /// the coordinator's send and receive instants (ns).
    pub async fn json<T: DeserializeOwned>(
        &self,
        method: &str,
        path: &str,
        body: Vec<u8>,
        wait: Duration,
    ) -> Result<(T, i64, i64), Failure> {
        let (resp, nonce, t0) = self.send(method, path, body, None, wait).await?;
        let t3 = now_unix_ns();
        let status = resp.status();
        let sig = resp.headers().get(SIGNATURE_HEADER).and_then(|v| v.to_str().ok()).map(str::to_string);
        let bytes = tokio::time::timeout(
            wait,
            http_body_util::Limited::new(resp.into_body(), MAX_REPLY_BYTES).collect(),
        )
        .await
        .map_err(|_| Failure::Transient(format!("{}: reply to {path} stalled", self.camera)))?
        .map_err(|e| Failure::Transient(format!("{}: reply to {path}: {e}", self.camera)))?
        .to_bytes();
        if status == StatusCode::UNAUTHORIZED {
            return Err(Failure::Fatal(format!(
                "{} ({}) refused the request: wrong rig key, or its clock is off by more than its window",
                self.camera, self.address
            )));
        }
        let authentic =
            sig.as_deref().is_some_and(|s| verify_response(&self.key, status.as_u16(), &nonce, &bytes, s));
        if !authentic {
            return Err(Failure::Fatal(format!(
                "{} ({}): reply to {path} is not signed with the rig key",
                self.camera, self.address
            )));
        }
        if !status.is_success() {
            let msg = serde_json::from_slice::<serde_json::Value>(&bytes)
                .ok()
                .and_then(|v| v["error"].as_str().map(str::to_string))
                .unwrap_or_else(|| status.to_string());
            return Err(Failure::Fatal(format!("{} ({}): {path}: {msg}", self.camera, self.address)));
        }
        let v = serde_json::from_slice(&bytes)
            .map_err(|e| Failure::Fatal(format!("{}: reply to {path}: {e}", self.camera)))?;
        Ok((v, t0, t3))
    }

    /// The node's status and the clock exchange it gave.
    pub async fn status(&self) -> Result<(Status, Exchange), Failure> {
        let (s, t0, t3): (Status, _, _) = self.json("GET", "/v1/status", Vec::new(), self.timeout).await?;
        let e = Exchange { t0_ns: t0, t1_ns: s.received_ns, t2_ns: s.sent_ns, t3_ns: t3 };
        Ok((s, e))
    }

    /// Frames the node holds.
    pub async fn frames(&self) -> Result<Vec<FrameMeta>, Failure> {
        Ok(self.json("GET", "/v1/frames", Vec::new(), self.timeout).await?.0)
    }

    /// Runs a burst; `wait` must cover the whole burst.
    pub async fn capture(&self, req: &CaptureRequest, wait: Duration) -> Result<CaptureReply, Failure> {
        let body = serde_json::to_vec(req).expect("serialises");
        Ok(self.json("POST", "/v1/capture", body, wait).await?.0)
    }

    /// Tells the node these frames are safe in the dataset.
    pub async fn ack(&self, frames: &[String]) -> Result<AckReply, Failure> {
        let body = serde_json::to_vec(&Ack { frames: frames.to_vec() }).expect("serialises");
        Ok(self.json("POST", "/v1/ack", body, self.timeout).await?.0)
    }

    /// Downloads `meta.file` into `part`, continuing after the bytes already there (`Range`),
    /// until the file has `meta.bytes`. A broken connection leaves what arrived in `part` and
    /// returns [`Failure::Transient`]; checking the SHA-256 is the caller's. Returns the byte
    /// offset this attempt started at.
    pub async fn download(&self, meta: &FrameMeta, part: &Path) -> Result<u64, Failure> {
        let io = |e: std::io::Error| Failure::Fatal(format!("{}: {e}", part.display()));
        let mut have = tokio::fs::metadata(part).await.map(|m| m.len()).unwrap_or(0);
        if have > meta.bytes {
            tokio::fs::remove_file(part).await.map_err(io)?;
            have = 0;
        }
        if have == meta.bytes {
            return Ok(have);
        }
        let path = format!("/v1/frames/{}", meta.file);
        let (resp, _, _) =
            self.send("GET", &path, Vec::new(), (have > 0).then_some(have), self.timeout).await?;
        let status = resp.status();
        let start = match status {
            StatusCode::OK => 0,
            StatusCode::PARTIAL_CONTENT => {
                let cr = resp.headers().get(CONTENT_RANGE).and_then(|v| v.to_str().ok()).unwrap_or("");
                let from: Option<u64> =
                    cr.strip_prefix("bytes ").and_then(|r| r.split('-').next()).and_then(|a| a.parse().ok());
                if from != Some(have) {
                    return Err(Failure::Fatal(format!(
                        "{}: {path}: asked from byte {have}, got `{cr}`",
                        self.camera
                    )));
                }
                have
            }
            StatusCode::UNAUTHORIZED => {
                return Err(Failure::Fatal(format!(
                    "{} ({}) refused the download: wrong rig key?",
                    self.camera, self.address
                )))
            }
            s => return Err(Failure::Fatal(format!("{} ({}): {path}: {s}", self.camera, self.address))),
        };
        let mut f = tokio::fs::OpenOptions::new()
            .create(true)
            .append(start > 0)
            .write(true)
            .truncate(start == 0)
            .open(part)
            .await
            .map_err(io)?;
        let mut body = resp.into_body();
        let result = loop {
            match tokio::time::timeout(self.timeout, body.frame()).await {
                Err(_) => {
                    break Err(Failure::Transient(format!("{}: {path}: transfer stalled", self.camera)))
                }
                Ok(None) => break Ok(()),
                Ok(Some(Err(e))) => {
                    break Err(Failure::Transient(format!("{}: {path}: connection broke: {e}", self.camera)))
                }
                Ok(Some(Ok(frame))) => {
                    if let Ok(data) = frame.into_data() {
                        f.write_all(&data).await.map_err(io)?;
                    }
                }
            }
        };
        // Keep what arrived for the next attempt.
        f.flush().await.map_err(io)?;
        f.sync_data().await.map_err(io)?;
        result?;
        let got = tokio::fs::metadata(part).await.map(|m| m.len()).map_err(io)?;
        if got != meta.bytes {
            return Err(Failure::Transient(format!(
                "{}: {path}: {got} of {} bytes arrived",
                self.camera, meta.bytes
            )));
        }
        Ok(start)
    }
}
