//! A camera node: an HTTP/1.1 server (hyper over tokio) that answers only signed requests
//! ([`crate::auth`]), fires the camera at scheduled instants ([`crate::trigger`]), keeps every
//! frame with its SHA-256 in its [`Store`] until acknowledged, and reports its clock,
//! temperature and free disk ([`crate::wire`] lists the API).

use std::convert::Infallible;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use crate::error::{Error, Result};
use bytes::Bytes;
use http_body_util::{BodyExt, Limited};
use hyper::body::Incoming;
use hyper::header::{HeaderValue, CONTENT_LENGTH, CONTENT_RANGE, CONTENT_TYPE, RANGE};
use hyper::{Method, Request, Response, StatusCode};
use hyper_util::rt::{TokioIo, TokioTimer};
use tokio::net::TcpListener;

use crate::auth::{
    sign_response, Key, Presented, Refusal, Verifier, BODY_HEADER, NONCE_HEADER, SIGNATURE_HEADER,
    TIME_HEADER,
};
use crate::backend::Backend;
use crate::body::{parse_range, Reply};
use crate::clock::now_unix_ns;
use crate::store::Store;
use crate::trigger::{RealtimeGuard, Trigger};
use crate::wire::{
    valid_name, Ack, AckReply, CaptureReply, CaptureRequest, FrameMeta, Status, MAX_REQUEST_BYTES,
};

/// Where a node's log lines go (the command line prints them to stderr).
pub type Log = Arc<dyn Fn(&str) + Send + Sync>;

/// Everything a node needs.
#[derive(Clone)]
pub struct NodeConfig {
    /// The camera it serves (`[[camera]] name`).
    pub camera: String,
    /// Frame store folder.
    pub store_dir: PathBuf,
    /// The rig's key.
    pub key: Key,
    /// The camera backend.
    pub backend: Arc<dyn Backend>,
    /// What fires the exposure.
    pub trigger: Trigger,
    /// Accepted difference between a request's timestamp and the node's clock, ms (default
    /// 120 000); nonces are remembered this long.
    pub window_ms: u64,
    /// Bandwidth limit of file transfers, bytes/s (default none).
    pub send_rate_bytes_s: Option<u64>,
    /// Added to the system clock, ns: simulates a node whose clock is off (tests; 0 on a rig).
    pub clock_skew_ns: i64,
    /// Thermal sysfs folder (default `/sys/class/thermal`).
    pub thermal_root: PathBuf,
    /// Longest wait for a GPIO edge per frame (default 60 s).
    pub gpio_timeout: Duration,
    /// Connections open without a signed request yet (default 64): beyond it the oldest such
    /// connection is closed, so strangers holding connections cannot starve signed requests.
    pub max_unauthenticated: usize,
    /// Connections open in all (default 512, under the usual limit of 1024 open files).
    pub max_connections: usize,
    /// Time a connection may take to send a request's headers (default 10 s).
    pub header_timeout: Duration,
    /// Time a signed request may take to send its body (default 10 s).
    pub body_timeout: Duration,
    /// Log sink.
    pub log: Log,
}

impl NodeConfig {
    /// A node with the defaults: scheduled trigger, 120 s window, no bandwidth limit, log to stderr.
    pub fn new(camera: &str, store_dir: PathBuf, key: Key, backend: Arc<dyn Backend>) -> Self {
        NodeConfig {
            camera: camera.to_string(),
            store_dir,
            key,
            backend,
            trigger: Trigger::Schedule,
            window_ms: 120_000,
            send_rate_bytes_s: None,
            clock_skew_ns: 0,
            thermal_root: PathBuf::from("/sys/class/thermal"),
            gpio_timeout: Duration::from_secs(60),
            max_unauthenticated: 64,
            max_connections: 512,
            header_timeout: Duration::from_secs(10),
            body_timeout: Duration::from_secs(10),
            log: Arc::new(|l: &str| eprintln!("gsis node: {l}")),
        }
    }
}

struct Node {
    cfg: NodeConfig,
    store: Store,
    verifier: Verifier,
    capture_lock: Arc<tokio::sync::Mutex<()>>,
    /// Set when the node's task ends (aborted: a crash as far as anyone can tell): a burst in
    /// progress fires no further frame and leaves its schedule on disk for the restart.
    stopped: std::sync::atomic::AtomicBool,
}

/// Marks the node stopped when the serving task is dropped.
struct StopOnDrop(Arc<Node>);

impl Drop for StopOnDrop {
    fn drop(&mut self) {
        self.0.stopped.store(true, std::sync::atomic::Ordering::Relaxed);
    }
}

impl Node {
    fn now_ns(&self) -> i64 {
        now_unix_ns() + self.cfg.clock_skew_ns
    }
    fn log(&self, line: &str) {
        (self.cfg.log)(line)
    }
}

/// Opens the store and starts serving `listener` on the current tokio runtime. Aborting the
/// returned task stops the node at once, dropping every open connection (a crash, as far as
/// the coordinator can tell); the store keeps its frames for a restart.
pub fn spawn(listener: TcpListener, cfg: NodeConfig) -> Result<tokio::task::JoinHandle<()>> {
    if let Some(src) = cfg.backend.source_dir() {
        crate::store::check_apart(&cfg.store_dir, src)?;
    }
    let store = Store::open(&cfg.store_dir)?;
    let schedule = store.load_schedule()?;
    let verifier = Verifier::new(cfg.key.clone(), cfg.window_ms, &cfg.camera);
    let node = Arc::new(Node {
        cfg,
        store,
        verifier,
        capture_lock: Arc::new(tokio::sync::Mutex::new(())),
        stopped: std::sync::atomic::AtomicBool::new(false),
    });
    let addr = listener.local_addr().map(|a| a.to_string()).unwrap_or_else(|_| "?".into());
    node.log(&format!(
        "camera {} ({} backend, trigger {}) listening on {addr}, frames in {}",
        node.cfg.camera,
        node.cfg.backend.name(),
        node.cfg.trigger.label(),
        node.cfg.store_dir.display()
    ));
    if let Some(s) = schedule {
        resume(&node, s);
    }
    Ok(tokio::spawn(accept_loop(listener, node)))
}

/// Takes the rest of a burst that was under way when the node stopped: the frames whose
/// instant is still ahead (those whose instant passed while the node was down are lost, and
/// the coordinator reports them).
fn resume(node: &Arc<Node>, s: crate::store::Schedule) {
    let now = node.now_ns();
    let n = s.request.frames.len();
    let first =
        (0..n).find(|&i| s.request.instant_ns(i) > now && node.store.get(&s.request.frames[i]).is_none());
    let Some(i0) = first.filter(|_| s.exts.len() == n) else {
        node.log(&format!(
            "the burst of {n} frame(s) interrupted by the last stop is over; nothing to resume"
        ));
        node.store.clear_schedule();
        return;
    };
    let rest = CaptureRequest {
        frames: s.request.frames[i0..].to_vec(),
        first_at_ns: s.request.instant_ns(i0),
        period_ns: s.request.period_ns,
        settings: s.request.settings,
    };
    node.log(&format!(
        "resuming the interrupted burst: {} of {n} frame(s) still ahead, from {} in {:+.3} s",
        rest.frames.len(),
        rest.frames[0],
        rest.first_at_ns.saturating_sub(now) as f64 * 1e-9
    ));
    let exts = s.exts[i0..].to_vec();
    let guard = node.capture_lock.clone().try_lock_owned().expect("a new node runs no burst");
    let n = node.clone();
    tokio::task::spawn_blocking(move || {
        let _guard = guard;
        match burst(&n, &rest, &exts) {
            Ok(m) => n.log(&format!("resumed burst done: {} frame(s) taken", m.len())),
            Err(e) => n.log(&format!("resumed burst failed: {e}")),
        }
    });
}

/// Serves until the process ends (the command line's `gsis node`).
pub async fn serve(listener: TcpListener, cfg: NodeConfig) -> Result<()> {
    spawn(listener, cfg)?.await.map_err(|e| Error::failed("node", e.to_string()))
}

/// A connection that has not yet presented a signed request.
struct Unproven {
    task: tokio::task::AbortHandle,
    signed: Arc<std::sync::atomic::AtomicBool>,
}

async fn accept_loop(listener: TcpListener, node: Arc<Node>) {
    use std::sync::atomic::{AtomicBool, Ordering};
    let mut conns = tokio::task::JoinSet::new();
    let mut unproven: std::collections::VecDeque<Unproven> = std::collections::VecDeque::new();
    let mut evicted = 0u64;
    let _stop = StopOnDrop(node.clone());
    loop {
        let (stream, peer) = match listener.accept().await {
            Ok(x) => x,
            Err(e) => {
                node.log(&format!("accept failed: {e}"));
                tokio::time::sleep(Duration::from_millis(50)).await;
                continue;
            }
        };
        let _ = stream.set_nodelay(true);
        while conns.try_join_next().is_some() {}
        unproven.retain(|c| !c.task.is_finished() && !c.signed.load(Ordering::Relaxed));
        // Room for the newcomer: the oldest connection that has shown no signature goes first
        // (a signed request sends its headers at once, so it is never the oldest waiting).
        let full = |u: &std::collections::VecDeque<Unproven>, open: usize| {
            u.len() >= node.cfg.max_unauthenticated.max(1) || open >= node.cfg.max_connections.max(1)
        };
        while full(&unproven, conns.len()) {
            let Some(old) = unproven.pop_front() else { break };
            old.task.abort();
            evicted += 1;
            if evicted == 1 || evicted % 1000 == 0 {
                node.log(&format!(
                    "closed {evicted} connection(s) that sent no signed request (limit {} such, {} in all)",
                    node.cfg.max_unauthenticated, node.cfg.max_connections
                ));
            }
            // An aborted task ends at its next poll; count it gone now.
            while conns.try_join_next().is_some() {}
        }
        if conns.len() >= node.cfg.max_connections.max(1) {
            // Every open connection is signed: refuse the newcomer by closing it.
            drop(stream);
            continue;
        }
        let signed = Arc::new(AtomicBool::new(false));
        let (node_c, flag, header_timeout) = (node.clone(), signed.clone(), node.cfg.header_timeout);
        let task = conns.spawn(async move {
            let svc = hyper::service::service_fn(move |req| {
                let (node, flag) = (node_c.clone(), flag.clone());
                async move { Ok::<_, Infallible>(handle(node, peer, req, &flag).await) }
            });
            let _ = hyper::server::conn::http1::Builder::new()
                .timer(TokioTimer::new())
                .header_read_timeout(header_timeout)
                .serve_connection(TokioIo::new(stream), svc)
                .await;
        });
        unproven.push_back(Unproven { task, signed });
    }
}

/// An unsigned reply with no body that closes the connection (to requests that are not
/// signed: nothing more is read from them).
fn plain(status: StatusCode) -> Response<Reply> {
    let mut r = Response::new(Reply::empty());
    *r.status_mut() = status;
    r.headers_mut().insert(hyper::header::CONNECTION, HeaderValue::from_static("close"));
    r
}

/// A JSON reply signed for the request with `nonce`.
fn json(node: &Node, nonce: &str, status: StatusCode, body: Vec<u8>) -> Response<Reply> {
    let sig = sign_response(node.verifier.key(), status.as_u16(), nonce, &body);
    let mut r = Response::new(Reply::new(body, None));
    *r.status_mut() = status;
    let h = r.headers_mut();
    h.insert(CONTENT_TYPE, HeaderValue::from_static("application/json"));
    if let Ok(v) = HeaderValue::from_str(&sig) {
        h.insert(SIGNATURE_HEADER, v);
    }
    r
}

fn error_body(message: &str) -> Vec<u8> {
    serde_json::to_vec(&serde_json::json!({ "error": message })).expect("serialises")
}

/// Checks a request's signature from its headers, before any of its body is read; returns
/// the request's authenticated parts or the refusal.
pub fn authenticate(
    verifier: &Verifier,
    method: &str,
    path: &str,
    headers: &hyper::HeaderMap,
    now_ms: u64,
) -> std::result::Result<crate::auth::Authentic, Refusal> {
    let header = |name: &str| headers.get(name).and_then(|v| v.to_str().ok());
    verifier.verify_headers(
        method,
        path,
        Presented {
            time: header(TIME_HEADER),
            nonce: header(NONCE_HEADER),
            signature: header(SIGNATURE_HEADER),
            body_sha256: header(BODY_HEADER),
        },
        now_ms,
    )
}

/// Why a signed request's body could not be read.
enum BodyError {
    TooLarge,
    Slow,
    Broken,
}

async fn read_body(
    body: Incoming,
    declared: Option<u64>,
    timeout: Duration,
) -> std::result::Result<Bytes, BodyError> {
    if declared.is_some_and(|n| n > MAX_REQUEST_BYTES as u64) {
        return Err(BodyError::TooLarge);
    }
    match tokio::time::timeout(timeout, Limited::new(body, MAX_REQUEST_BYTES).collect()).await {
        Err(_) => Err(BodyError::Slow),
        Ok(Ok(c)) => Ok(c.to_bytes()),
        Ok(Err(e)) if e.is::<http_body_util::LengthLimitError>() => Err(BodyError::TooLarge),
        Ok(Err(_)) => Err(BodyError::Broken),
    }
}

async fn handle(
    node: Arc<Node>,
    peer: SocketAddr,
    req: Request<Incoming>,
    signed: &std::sync::atomic::AtomicBool,
) -> Response<Reply> {
    let received_ns = node.now_ns();
    let (parts, body) = req.into_parts();
    let method = parts.method.clone();
    let path = parts.uri.path_and_query().map(|p| p.as_str().to_string()).unwrap_or_else(|| "/".into());
    let now_ms = (received_ns / 1_000_000).max(0) as u64;
    let auth = match authenticate(&node.verifier, method.as_str(), &path, &parts.headers, now_ms) {
        Ok(a) => a,
        Err(why) => {
            // What was refused and why; never a header's value (the signature is derived from
            // the key, and a mistyped key may have been pasted into one).
            node.log(&format!("refused {method} {path} from {peer}: {why}"));
            return plain(StatusCode::UNAUTHORIZED);
        }
    };
    signed.store(true, std::sync::atomic::Ordering::Relaxed);
    let nonce = auth.nonce.clone();
    let declared =
        parts.headers.get(CONTENT_LENGTH).and_then(|v| v.to_str().ok()).and_then(|v| v.parse().ok());
    let fail = |status: StatusCode, m: String| {
        node.log(&format!("refused {method} {path} from {peer}: {m}"));
        let mut r = json(&node, &nonce, status, error_body(&m));
        r.headers_mut().insert(hyper::header::CONNECTION, HeaderValue::from_static("close"));
        r
    };
    let body = match read_body(body, declared, node.cfg.body_timeout).await {
        Ok(b) => b,
        Err(BodyError::TooLarge) => {
            return fail(StatusCode::PAYLOAD_TOO_LARGE, format!("body over {MAX_REQUEST_BYTES} bytes"))
        }
        Err(BodyError::Slow) => {
            let s = node.cfg.body_timeout.as_secs_f64();
            return fail(StatusCode::REQUEST_TIMEOUT, format!("body not received within {s:.1} s"));
        }
        Err(BodyError::Broken) => return fail(StatusCode::BAD_REQUEST, "body unreadable".into()),
    };
    if let Err(why) = auth.check_body(&body) {
        node.log(&format!("refused {method} {path} from {peer}: {why}"));
        return plain(StatusCode::UNAUTHORIZED);
    }
    let reply = |status: StatusCode, body: Vec<u8>| json(&node, &nonce, status, body);
    let route = path.split('?').next().unwrap_or("");
    match (&method, route) {
        (&Method::GET, "/v1/status") => {
            let status = Status {
                camera: node.cfg.camera.clone(),
                backend: node.cfg.backend.name().to_string(),
                trigger: node.cfg.trigger.label(),
                received_ns,
                sent_ns: 0,
                temperature_c: crate::health::temperature_c(&node.cfg.thermal_root),
                free_disk_bytes: crate::health::free_disk_bytes(node.store.dir()),
                stored_frames: node.store.count(),
                capturing: node.capture_lock.try_lock().is_err(),
                version: crate::VERSION.to_string(),
            };
            let status = Status { sent_ns: node.now_ns(), ..status };
            reply(StatusCode::OK, serde_json::to_vec(&status).expect("serialises"))
        }
        (&Method::GET, "/v1/frames") => match node.store.list() {
            Ok(list) => reply(StatusCode::OK, serde_json::to_vec(&list).expect("serialises")),
            Err(e) => reply(StatusCode::INTERNAL_SERVER_ERROR, error_body(&e.to_string())),
        },
        (&Method::GET, r) if r.starts_with("/v1/frames/") => {
            let file = &r["/v1/frames/".len()..];
            send_file(&node, &nonce, file, parts.headers.get(RANGE)).await
        }
        (&Method::POST, "/v1/capture") => {
            let (status, body) = capture(&node, &body).await;
            reply(status, body)
        }
        (&Method::POST, "/v1/ack") => match parse_ack(&body) {
            Ok(ack) => {
                let mut r = AckReply { removed: Vec::new(), unknown: Vec::new() };
                for f in ack.frames {
                    if node.store.remove(&f) {
                        r.removed.push(f);
                    } else {
                        r.unknown.push(f);
                    }
                }
                let held = node.store.count();
                // One line per burst rather than per frame: when the store is empty again.
                if !r.removed.is_empty() && held == 0 {
                    node.log("every frame acknowledged; the store is empty");
                }
                reply(StatusCode::OK, serde_json::to_vec(&r).expect("serialises"))
            }
            Err(e) => reply(StatusCode::BAD_REQUEST, error_body(&e)),
        },
        _ => reply(StatusCode::NOT_FOUND, error_body(&format!("no such request: {method} {route}"))),
    }
}

async fn send_file(node: &Node, nonce: &str, file: &str, range: Option<&HeaderValue>) -> Response<Reply> {
    let Some((meta, path)) = node.store.file_path(file) else {
        return json(node, nonce, StatusCode::NOT_FOUND, error_body(&format!("no frame file `{file}` held")));
    };
    let data = match tokio::fs::read(&path).await {
        Ok(d) => Bytes::from(d),
        Err(e) => {
            return json(node, nonce, StatusCode::INTERNAL_SERVER_ERROR, error_body(&format!("{file}: {e}")))
        }
    };
    let len = data.len() as u64;
    if len != meta.bytes {
        return json(
            node,
            nonce,
            StatusCode::INTERNAL_SERVER_ERROR,
            error_body(&format!("{file}: size changed on disk")),
        );
    }
    let (status, part, content_range) = match range.and_then(|r| r.to_str().ok()) {
        Some(r) => match parse_range(r, len) {
            Some((a, b)) => (
                StatusCode::PARTIAL_CONTENT,
                data.slice(a as usize..=b as usize),
                Some(format!("bytes {a}-{b}/{len}")),
            ),
            None => {
                let mut resp = plain(StatusCode::RANGE_NOT_SATISFIABLE);
                if let Ok(v) = HeaderValue::from_str(&format!("bytes */{len}")) {
                    resp.headers_mut().insert(CONTENT_RANGE, v);
                }
                return resp;
            }
        },
        None => (StatusCode::OK, data, None),
    };
    let n = part.len();
    let mut resp = Response::new(Reply::new(part, node.cfg.send_rate_bytes_s));
    *resp.status_mut() = status;
    let h = resp.headers_mut();
    h.insert(CONTENT_TYPE, HeaderValue::from_static("application/octet-stream"));
    h.insert(CONTENT_LENGTH, HeaderValue::from(n as u64));
    if let Some(cr) = content_range.and_then(|c| HeaderValue::from_str(&c).ok()) {
        h.insert(CONTENT_RANGE, cr);
    }
    resp
}

/// Parses and checks the body of `POST /v1/capture` at node time `now_ns`: the JSON, the
/// schedule, the frame names (valid, each once) and the settings; the error says which.
pub fn parse_capture(body: &[u8], now_ns: i64) -> std::result::Result<CaptureRequest, String> {
    let req: CaptureRequest = serde_json::from_slice(body).map_err(|e| format!("capture request: {e}"))?;
    req.check_schedule(now_ns).map_err(|e| format!("schedule: {e}"))?;
    let mut seen = std::collections::HashSet::new();
    for f in &req.frames {
        if !valid_name(f) {
            return Err(format!("`{f}` is not a valid frame name (letters, digits, _ and -)"));
        }
        if !seen.insert(f) {
            return Err(format!("frame `{f}` requested twice"));
        }
    }
    req.settings.validate()?;
    Ok(req)
}

/// Parses the body of `POST /v1/ack`.
pub fn parse_ack(body: &[u8]) -> std::result::Result<Ack, String> {
    serde_json::from_slice::<Ack>(body).map_err(|e| format!("ack: {e}"))
}

async fn capture(node: &Arc<Node>, body: &[u8]) -> (StatusCode, Vec<u8>) {
    let bad = |m: String| (StatusCode::BAD_REQUEST, error_body(&m));
    let now = node.now_ns();
    let req = match parse_capture(body, now) {
        Ok(r) => r,
        Err(e) => return bad(e),
    };
    for f in &req.frames {
        if node.store.get(f).is_some() {
            return (
                StatusCode::CONFLICT,
                error_body(&format!("frame `{f}` is held and not yet acknowledged")),
            );
        }
    }
    let mut exts = Vec::new();
    for f in &req.frames {
        match node.cfg.backend.extension(f, &req.settings) {
            Ok(e) => exts.push(e),
            Err(e) => return bad(e.to_string()),
        }
    }
    // One burst at a time; the guard travels with the burst, which finishes (and stores its
    // frames) even if the coordinator hangs up. A request while one runs is refused rather
    // than queued, so nothing waits on a burst (itself bounded by the schedule's limits).
    let Ok(guard) = node.capture_lock.clone().try_lock_owned() else {
        return (
            StatusCode::CONFLICT,
            error_body("a burst is in progress on this node; try again when it ends"),
        );
    };
    // On disk before the first frame: a node that stops during the burst takes the rest of
    // it when it starts again.
    let schedule = crate::store::Schedule { request: req.clone(), exts: exts.clone() };
    if let Err(e) = node.store.save_schedule(&schedule) {
        return (StatusCode::INTERNAL_SERVER_ERROR, error_body(&e.to_string()));
    }
    node.log(&format!(
        "capture {} frame(s) {}..{} in {:+.3} s, every {:.1} ms",
        req.frames.len(),
        req.frames[0],
        req.frames[req.frames.len() - 1],
        req.first_at_ns.saturating_sub(now) as f64 * 1e-9,
        req.period_ns as f64 * 1e-6
    ));
    let n = node.clone();
    let res = tokio::task::spawn_blocking(move || {
        let _guard = guard;
        burst(&n, &req, &exts)
    })
    .await;
    match res {
        Ok(Ok(frames)) => (StatusCode::OK, serde_json::to_vec(&CaptureReply { frames }).expect("serialises")),
        Ok(Err(e)) => {
            node.log(&format!("capture failed: {e}"));
            (StatusCode::INTERNAL_SERVER_ERROR, error_body(&e.to_string()))
        }
        Err(e) => (StatusCode::INTERNAL_SERVER_ERROR, error_body(&format!("capture task: {e}"))),
    }
}

/// Fires the burst: this thread only waits for each instant and records it; a second thread
/// at lower scheduling priority reads the camera out and stores the frame, so that writing
/// one frame never delays the next trigger (nor, on a shared CPU, another node's).
fn burst(n: &Node, req: &CaptureRequest, exts: &[String]) -> Result<Vec<FrameMeta>> {
    let r = fire(n, req, exts);
    // A stopped node keeps the schedule for its restart; otherwise the burst is over.
    if !n.stopped.load(std::sync::atomic::Ordering::Relaxed) {
        n.store.clear_schedule();
    }
    r
}

fn fire(n: &Node, req: &CaptureRequest, exts: &[String]) -> Result<Vec<FrameMeta>> {
    let (tx, rx) = std::sync::mpsc::channel::<(usize, i64, i64)>();
    let stop = std::sync::atomic::AtomicBool::new(false);
    std::thread::scope(|s| {
        let worker = s.spawn(|| {
            lower_priority();
            let mut metas = Vec::new();
            for (i, at, fired) in rx {
                let (frame, ext) = (&req.frames[i], &exts[i]);
                let staged = match n.store.stage(frame, ext) {
                    Ok(p) => p,
                    Err(e) => {
                        stop.store(true, std::sync::atomic::Ordering::Relaxed);
                        return Err(e);
                    }
                };
                if let Err(e) = n.cfg.backend.capture(frame, &req.settings, &staged) {
                    let _ = std::fs::remove_file(&staged);
                    stop.store(true, std::sync::atomic::Ordering::Relaxed);
                    return Err(e);
                }
                let meta = FrameMeta {
                    frame: frame.clone(),
                    file: String::new(),
                    bytes: 0,
                    sha256: String::new(),
                    camera: n.cfg.camera.clone(),
                    scheduled_ns: at,
                    fired_ns: fired,
                    trigger: n.cfg.trigger.label(),
                    settings: req.settings,
                };
                match n.store.commit(&staged, ext, meta) {
                    Ok(m) => metas.push(m),
                    Err(e) => {
                        stop.store(true, std::sync::atomic::Ordering::Relaxed);
                        return Err(e);
                    }
                }
            }
            Ok(metas)
        });
        let mut trigger_error = None;
        let _realtime = RealtimeGuard::enter().map_err(|e| {
            static WARNED: std::sync::Once = std::sync::Once::new();
            WARNED.call_once(|| {
                n.log(&format!(
                    "trigger thread at normal priority (real-time FIFO refused: {e}); \
                     grant CAP_SYS_NICE or an rtprio limit for the tightest trigger"
                ))
            });
        });
        let dead = || n.stopped.load(std::sync::atomic::Ordering::Relaxed);
        for i in 0..req.frames.len() {
            if stop.load(std::sync::atomic::Ordering::Relaxed) || dead() {
                break;
            }
            let at = req.instant_ns(i);
            match n.cfg.trigger.wait(at, n.cfg.clock_skew_ns, n.cfg.gpio_timeout) {
                // A node stopped while waiting takes no more frames.
                Ok(_) if dead() => break,
                Ok(fired) => {
                    if tx.send((i, at, fired)).is_err() {
                        break;
                    }
                }
                Err(e) => {
                    trigger_error = Some(e);
                    break;
                }
            }
        }
        drop(tx);
        let stored = worker.join().map_err(|_| Error::failed("capture", "the storing thread panicked"))?;
        match (stored, trigger_error) {
            (Err(e), _) | (Ok(_), Some(e)) => Err(e),
            (Ok(m), None) => Ok(m),
        }
    })
}

/// Lowers the calling thread's priority (Linux: nice +10 for this thread only).
fn lower_priority() {
    #[cfg(target_os = "linux")]
    // SAFETY: setpriority only reads its integer arguments; on Linux `who = 0` with
    // PRIO_PROCESS names the calling thread.
    unsafe {
        libc::setpriority(libc::PRIO_PROCESS, 0, 10);
    }
}
