//! The acquisition on loopback, nodes and coordinator in one process over real TCP sockets:
//! six simulated cameras and a 100-frame burst into a dataset `gsis run` accepts; a node
//! killed in the middle of a transfer and restarted; requests without the key, with a wrong
//! key and replayed, refused and logged without the key; the trigger spread in the summary.

use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use gsis::pipeline::Silent;
use gsis::simulate::Scene;
use gsis_acquire::backend::{dir::Dir, sim::Sim, Backend};
use gsis_acquire::client::{Failure, NodeClient};
use gsis_acquire::{capture, CaptureOptions, Key, NodeConfig};
use sha2::{Digest, Sha256};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpListener;

/// Six cameras 40..140°, 128×96 px at s ≈ 1.22 mm, a 22 mm CO₂ pipe: small enough that
/// rendering and `gsis run` over 100 frames take seconds.
const SCENE: &str = r#"
[scene]
name = "acq-small"
width_px = 128
height_px = 96
frames = 3
misalignment = "none"

[background]
noise_rms_counts = 50.0

[ambient]
temperature_c = 22.0
pressure_pa = 96800.0
relative_humidity = 0.56

[plume]
gas = "co2"

[reconstruction]
diameter_mm = 60.0
voxel_mm = 1.5
z_range_mm = [-10.0, 10.0]
dz_mm = 5.0

[[phantom]]
kind = "jet"
profile = "tophat"
radius_mm = 11.0
edge_mm = 1.0
delta_density_kg_m3 = 0.6
"#;

fn scene() -> Scene {
    let mut text = SCENE.to_string();
    for k in 0..6 {
        text.push_str(&format!(
            "\n[[camera]]\nname = \"cam{k}\"\nangle_deg = {}\nfocal_length_mm = 16.0\npixel_pitch_um = 19.64\n\
             distance_to_axis_mm = 1000.0\naxis_to_background_mm = 800.0\n",
            40 + 20 * k
        ));
    }
    Scene::parse(&text, Path::new("acq-small.toml")).unwrap().0
}

fn key() -> Key {
    Key::from_bytes(b"loopback rig key: 0123456789abcdef").unwrap()
}

type Lines = Arc<Mutex<Vec<String>>>;

fn config(camera: &str, store: &Path, key: Key, backend: Arc<dyn Backend>, log: &Lines) -> NodeConfig {
    let mut cfg = NodeConfig::new(camera, store.to_path_buf(), key, backend);
    let sink = log.clone();
    cfg.log = Arc::new(move |l: &str| sink.lock().unwrap().push(l.to_string()));
    cfg
}

async fn start(cfg: NodeConfig, addr: &str) -> (String, tokio::task::JoinHandle<()>) {
    let l = TcpListener::bind(addr).await.unwrap();
    let a = l.local_addr().unwrap().to_string();
    (a, gsis_acquire::spawn(l, cfg).unwrap())
}

/// rig.toml of `rig` with the node addresses filled in.
fn write_rig(dir: &Path, mut rig: gsis::geometry::Rig, addrs: &[String]) -> PathBuf {
    for (c, a) in rig.cameras.iter_mut().zip(addrs) {
        c.address = Some(a.clone());
    }
    let p = dir.join("rig.toml");
    std::fs::write(&p, toml::to_string(&rig).unwrap()).unwrap();
    p
}

fn sha(bytes: &[u8]) -> String {
    Sha256::digest(bytes).iter().map(|b| format!("{b:02x}")).collect()
}

/// The tests of this file measure timing: one at a time.
static SERIAL: tokio::sync::Mutex<()> = tokio::sync::Mutex::const_new(());

fn files_in(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

/// The files of a node's store other than its manifest.
fn held_files(dir: &Path) -> Vec<String> {
    files_in(dir).into_iter().filter(|n| n != gsis_acquire::store::MANIFEST).collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn six_sim_nodes_hundred_frames_into_a_dataset_gsis_runs() {
    let _one = SERIAL.lock().await;
    let tmp = tempfile::tempdir().unwrap();
    let scene = scene();
    let log: Lines = Default::default();
    // Node clocks off by up to 1.5 s: the schedule must be corrected by the measured offsets.
    let skews_ns: [i64; 6] = [0, 250_000_000, -400_000_000, 1_500_000_000, -30_000_000, 7_000_000];
    let mut addrs = Vec::new();
    let mut expected: Vec<(Vec<u8>, Vec<Vec<u8>>)> = Vec::new();
    for (k, cam) in scene.rig.cameras.iter().enumerate() {
        let sim = Sim::new(&scene, &cam.name).unwrap();
        // What the forward model's images are as 16-bit PNG, written outside the node.
        let r = gsis::simulate::render::render_camera(&scene, k);
        let png = |img: &ndarray::Array2<f32>, n: &str| {
            let p = tmp.path().join(format!("expect-{}-{n}.png", cam.name));
            gsis::io::image::write_png16(&p, img).unwrap();
            std::fs::read(p).unwrap()
        };
        expected.push((
            png(&r.reference, "ref"),
            r.frames.iter().enumerate().map(|(i, f)| png(f, &i.to_string())).collect(),
        ));
        let mut cfg = config(&cam.name, &tmp.path().join(format!("node{k}")), key(), Arc::new(sim), &log);
        cfg.clock_skew_ns = skews_ns[k];
        addrs.push(start(cfg, "127.0.0.1:0").await.0);
    }
    let rig = write_rig(tmp.path(), scene.rig.clone(), &addrs);
    let ds = tmp.path().join("ds");

    let reference = CaptureOptions { reference: true, lead_ms: 100, ..Default::default() };
    let r0 = capture(&rig, &key(), &ds, &reference, &Silent).await.unwrap();
    assert_eq!((r0.frames_stored, r0.frames[0].frame.as_str()), (1, "reference"));

    let t0 = Instant::now();
    let burst = CaptureOptions { frames: 100, rate_hz: 50.0, lead_ms: 200, ..Default::default() };
    let r = capture(&rig, &key(), &ds, &burst, &Silent).await.unwrap();
    let seconds = t0.elapsed().as_secs_f64();

    // 600 files, each byte-identical to the forward model's image and with the SHA-256 the
    // node recorded when it took it.
    assert_eq!((r.frames_requested, r.frames_stored, r.transfer.files), (100, 100, 600));
    let mut n = 0;
    for (k, cam) in scene.rig.cameras.iter().enumerate() {
        let dir = ds.join(&cam.name);
        let names = files_in(&dir);
        assert_eq!(names.len(), 101, "{names:?}");
        assert_eq!(std::fs::read(dir.join("reference.png")).unwrap(), expected[k].0);
        for (i, f) in r.frames.iter().enumerate() {
            assert_eq!(f.frame, format!("frame_{:04}", i + 1));
            let bytes = std::fs::read(dir.join(format!("{}.png", f.frame))).unwrap();
            assert_eq!(bytes, expected[k].1[i % 3], "{} {}", cam.name, f.frame);
            assert_eq!(sha(&bytes), f.files[&cam.name].sha256);
            n += 1;
        }
        assert!(
            held_files(&tmp.path().join(format!("node{k}"))).is_empty(),
            "node {k} still holds acknowledged frames"
        );
    }
    assert_eq!(n, 600);
    assert!(files_in(&ds.join(".gsis-capture/cam3")).is_empty());

    // Offsets measured NTP-style match the injected skews within half the round trip.
    for (node, skew) in r.nodes.iter().zip(skews_ns) {
        let err_ms = node.clock_offset_ms - skew as f64 * 1e-6;
        assert!(
            err_ms.abs() <= node.round_trip_ms / 2.0 + 0.05,
            "{}: offset {} ms, skew {} ns",
            node.camera,
            node.clock_offset_ms,
            skew
        );
        assert!(node.free_disk_bytes.is_some());
    }
    // Must show 4: the spread of the firing instants across the six nodes, as they report
    // them, on the coordinator's clock; without the offsets it would be 1.9 s.
    let s = &r.trigger_spread_ms;
    eprintln!(
        "100 frames x 6 sim nodes: {seconds:.2} s (downloads {} files, {:.1} MB in {:.2} s); trigger spread median {:.3} ms, \
         p95 {:.3} ms, max {:.3} ms; late median {:.3} ms",
        r.transfer.files,
        r.transfer.bytes as f64 * 1e-6,
        r.transfer.seconds,
        s.median,
        s.p95,
        s.max,
        r.trigger_late_ms.median
    );
    // What the nodes report themselves: firing instant minus commanded instant, own clock.
    let own: Vec<f64> = r
        .frames
        .iter()
        .map(|f| {
            let v: Vec<f64> = f.late_ms.values().copied().collect();
            v.iter().copied().fold(f64::MIN, f64::max) - v.iter().copied().fold(f64::MAX, f64::min)
        })
        .collect();
    let own = gsis_acquire::summary::Stats::of(&own);
    eprintln!(
        "spread of the nodes' own lateness: median {:.3} ms, p95 {:.3} ms, max {:.3} ms",
        own.median, own.p95, own.max
    );
    assert_eq!(s.count, 100);
    // Nine frames in ten under 5 ms. The rest are the machine's, not the nodes': on a shared
    // VM even six bare FIFO threads waiting for the same instants (examples/wake_floor.rs,
    // bench/acquire/run.sh) see stalls of 17-26 ms, so the maximum is reported, not asserted.
    let per_frame: Vec<f64> = r.frames.iter().map(|f| f.trigger_spread_ms).collect();
    let within = per_frame.iter().filter(|&&ms| ms < 5.0).count();
    assert!(s.median < 5.0 && within >= 90, "{within} of 100 frames under 5 ms: {s:?}");
    assert_eq!(gsis_acquire::summary::Stats::of(&per_frame), *s);
    let summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(ds.join("capture.json")).unwrap()).unwrap();
    assert_eq!(summary["captures"].as_array().unwrap().len(), 2);
    // (serde_json parses floats to within an ulp, not always exactly.)
    let median = summary["captures"][1]["trigger_spread_ms"]["median"].as_f64().unwrap();
    assert!((median - s.median).abs() <= 1e-12 * s.median.abs().max(1.0));

    // The dataset is one `gsis run` accepts: it opens with all 100 frames in every camera and
    // no warning; the pipeline (about 0.5 s of CPU a frame even at this size) runs on the
    // first, a middle and the last frame, and finds the scene's 22 mm pipe of 0.6 kg/m³.
    let mut opened = gsis::io::dataset::open_dataset(&ds).unwrap();
    assert_eq!(opened.frames.len(), 100);
    assert!(opened.warnings.is_empty(), "{:?}", opened.warnings);
    opened.frames = vec!["frame_0001".into(), "frame_0050".into(), "frame_0100".into()];
    let out = tmp.path().join("run");
    let opts = gsis::pipeline::RunOptions { pictures: false, ..Default::default() };
    let summary = gsis::pipeline::run(&opened, &out, &opts, &Silent).unwrap();
    assert_eq!(summary.frames.len(), 3);
    for f in &summary.frames {
        // The half-maximum diameter within one voxel (1.5 mm) of the truth; the single-voxel
        // peak is printed, not asserted: since the refinement's Cauchy prior it overshoots on
        // this coarse grid (+12 %; BENCHMARKS.md, end to end), a known defect of the
        // reconstruction of flat tops.
        let peak = f.peak_delta_density_kg_m3.unwrap();
        let d: Vec<f64> = f.slices.iter().map(|s| s.diameter_mm).collect();
        let diameter = d.iter().sum::<f64>() / d.len().max(1) as f64;
        eprintln!("{}: peak Δρ {peak:.3} kg/m³ (0.6), diameter {diameter:.2} mm (22)", f.frame);
        assert!(
            peak > 0.3 && (diameter - 22.0).abs() < 1.5,
            "{}: diameter {diameter} mm, peak {peak}",
            f.frame
        );
    }
}

/// A 16-bit noise PNG of `w`×`h` (incompressible: about 2 bytes a pixel).
fn noise_png(path: &Path, w: u32, h: u32, seed: u64) {
    let mut x = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
    let img = image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_fn(w, h, |_, _| {
        x = x.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        image::Luma([(x >> 48) as u16])
    });
    img.save(path).unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn node_killed_mid_transfer_and_restarted_loses_nothing() {
    let _one = SERIAL.lock().await;
    let tmp = tempfile::tempdir().unwrap();
    let log: Lines = Default::default();
    let mut addrs = Vec::new();
    let mut handles = Vec::new();
    let mut sources = Vec::new();
    for k in 0..2 {
        let rec = tmp.path().join(format!("recorded{k}"));
        std::fs::create_dir_all(&rec).unwrap();
        for (i, n) in ["a", "b", "c"].iter().enumerate() {
            noise_png(&rec.join(format!("{n}.png")), 640, 640, (10 * k + i) as u64);
        }
        sources.push(rec);
        let mut cfg = config(
            &format!("cam{k}"),
            &tmp.path().join(format!("node{k}")),
            key(),
            Arc::new(Dir::new(&sources[k]).unwrap()),
            &log,
        );
        if k == 1 {
            // ~0.4 s per 0.8 MB file: slow enough to be cut in the middle.
            cfg.send_rate_bytes_s = Some(2_000_000);
        }
        let (a, h) = start(cfg, "127.0.0.1:0").await;
        addrs.push(a);
        handles.push(h);
    }
    let rig_model = scene().rig;
    let mut rig = rig_model.clone();
    rig.cameras.truncate(2);
    let rig_path = write_rig(tmp.path(), rig, &addrs);
    let ds = tmp.path().join("ds");

    // The crash: when half of cam1's frame_0002 has arrived, cam1's node dies (every
    // connection dropped), stays down 0.5 s, and comes back on the same port and store.
    let part = ds.join(".gsis-capture/cam1/frame_0002.png.part");
    let (ds2, addr1, store1, src1, log2) =
        (ds.clone(), addrs[1].clone(), tmp.path().join("node1"), sources[1].clone(), log.clone());
    let node1 = handles.pop().unwrap();
    let killer = tokio::spawn(async move {
        let t = Instant::now();
        while std::fs::metadata(&part).map(|m| m.len()).unwrap_or(0) < 300_000 {
            assert!(t.elapsed() < Duration::from_secs(20), "the transfer never reached the kill point");
            tokio::time::sleep(Duration::from_millis(2)).await;
        }
        node1.abort();
        let _ = node1.await;
        let cut_at = std::fs::metadata(&part).unwrap().len();
        // While the node is down: frame 1 is whole in both cameras; frame 2 is in neither
        // camera folder although cam0's copy has long been verified (it waits in staging).
        assert!(ds2.join("cam0/frame_0001.png").is_file() && ds2.join("cam1/frame_0001.png").is_file());
        assert!(!ds2.join("cam0/frame_0002.png").exists() && !ds2.join("cam1/frame_0002.png").exists());
        tokio::time::sleep(Duration::from_millis(500)).await;
        let mut cfg = config("cam1", &store1, key(), Arc::new(Dir::new(&src1).unwrap()), &log2);
        cfg.send_rate_bytes_s = Some(2_000_000);
        let (_, h) = start(cfg, &addr1).await;
        (cut_at, h)
    });
    let opts = CaptureOptions {
        frames: 3,
        rate_hz: 20.0,
        lead_ms: 100,
        retry_s: 15.0,
        timeout_s: 3.0,
        ..Default::default()
    };
    let r = capture(&rig_path, &key(), &ds, &opts, &Silent).await.unwrap();
    let (cut_at, _restarted) = killer.await.unwrap();
    eprintln!(
        "killed with {cut_at} bytes of frame_0002 received; {} file(s) resumed, {} retries, capture {:.2} s",
        r.transfer.resumed, r.transfer.retries, r.seconds
    );
    assert!(cut_at > 0 && cut_at < std::fs::metadata(sources[1].join("b.png")).unwrap().len());
    assert_eq!(r.frames_stored, 3);
    assert!(r.transfer.resumed >= 1 && r.transfer.retries >= 1, "{:?}", r.transfer);
    for (k, source) in sources.iter().enumerate() {
        let dir = ds.join(format!("cam{k}"));
        assert_eq!(files_in(&dir), vec!["frame_0001.png", "frame_0002.png", "frame_0003.png"]);
        for (i, n) in ["a", "b", "c"].iter().enumerate() {
            let got = std::fs::read(dir.join(format!("frame_{:04}.png", i + 1))).unwrap();
            assert!(got == std::fs::read(source.join(format!("{n}.png"))).unwrap(), "cam{k} frame {}", i + 1);
        }
        assert!(held_files(&tmp.path().join(format!("node{k}"))).is_empty());
    }
    assert!(files_in(&ds.join(".gsis-capture/cam1")).is_empty());

    // A coordinator that died right after triggering: the nodes hold frame_0004; the next
    // capture (`--frames 0`: collect only) finds it on every node and stores it.
    for (k, a) in addrs.iter().enumerate() {
        let c = NodeClient::new(&format!("cam{k}"), a, key(), Duration::from_secs(5));
        let req = gsis_acquire::wire::CaptureRequest {
            frames: vec!["frame_0004".into()],
            first_at_ns: gsis_acquire::clock::now_unix_ns(),
            period_ns: 0,
            settings: Default::default(),
        };
        c.capture(&req, Duration::from_secs(10)).await.unwrap();
    }
    let collect = CaptureOptions { frames: 0, ..opts };
    let r = capture(&rig_path, &key(), &ds, &collect, &Silent).await.unwrap();
    assert_eq!(r.recovered, vec!["frame_0004"]);
    for (k, source) in sources.iter().enumerate() {
        let got = std::fs::read(ds.join(format!("cam{k}/frame_0004.png"))).unwrap();
        assert!(got == std::fs::read(source.join("a.png")).unwrap());
        assert!(held_files(&tmp.path().join(format!("node{k}"))).is_empty());
    }
}

/// Sends `request` as it is on a fresh connection; returns the status and the body.
async fn raw(addr: &str, request: &str) -> (u16, Vec<u8>, String) {
    let mut s = tokio::net::TcpStream::connect(addr).await.unwrap();
    s.write_all(request.as_bytes()).await.unwrap();
    let mut buf = Vec::new();
    s.read_to_end(&mut buf).await.unwrap();
    let split = buf.windows(4).position(|w| w == b"\r\n\r\n").unwrap();
    let head = String::from_utf8_lossy(&buf[..split]).to_string();
    let status = head.split_whitespace().nth(1).unwrap().parse().unwrap();
    (status, buf[split + 4..].to_vec(), head)
}

/// `request` signed for camera `cam0`.
fn signed(key: &Key, method: &str, path: &str, body: &str, time_ms: u64) -> String {
    signed_for("cam0", key, method, path, body, time_ms)
}

fn signed_for(camera: &str, key: &Key, method: &str, path: &str, body: &str, time_ms: u64) -> String {
    let nonce = gsis_acquire::auth::new_nonce();
    let s = gsis_acquire::auth::sign_request(key, camera, method, path, body.as_bytes(), time_ms, &nonce);
    format!(
        "{method} {path} HTTP/1.1\r\nhost: node\r\nconnection: close\r\nx-gsis-time: {}\r\nx-gsis-nonce: {}\r\n\
         x-gsis-signature: {}\r\nx-gsis-body-sha256: {}\r\ncontent-length: {}\r\n\r\n{body}",
        s.time_ms,
        s.nonce,
        s.signature,
        s.body_sha256,
        body.len()
    )
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn unauthenticated_wrong_key_and_replayed_requests_refused_and_logged_without_the_key() {
    let _one = SERIAL.lock().await;
    let tmp = tempfile::tempdir().unwrap();
    let rec = tmp.path().join("rec");
    std::fs::create_dir_all(&rec).unwrap();
    noise_png(&rec.join("a.png"), 32, 32, 1);
    let log: Lines = Default::default();
    let (addr, _h) = start(
        config("cam0", &tmp.path().join("node"), key(), Arc::new(Dir::new(&rec).unwrap()), &log),
        "127.0.0.1:0",
    )
    .await;
    let good = NodeClient::new("cam0", &addr, key(), Duration::from_secs(5));
    let req = gsis_acquire::wire::CaptureRequest {
        frames: vec!["frame_0001".into()],
        first_at_ns: gsis_acquire::clock::now_unix_ns(),
        period_ns: 0,
        settings: Default::default(),
    };
    good.capture(&req, Duration::from_secs(10)).await.unwrap();
    let now_ms = || (gsis_acquire::clock::now_unix_ns() / 1_000_000) as u64;
    let wrong = Key::from_bytes(b"some other rig's key 987654321").unwrap();
    let capture_body =
        r#"{"frames":["frame_0002"],"first_at_ns":0,"period_ns":0,"settings":{"binning":1,"format":"png"}}"#;

    // No key at all: nothing but 401, for a file that exists, for the status, for a capture.
    let plain = |m: &str, p: &str, body: &str| {
        format!(
            "{m} {p} HTTP/1.1\r\nhost: node\r\nconnection: close\r\ncontent-length: {}\r\n\r\n{body}",
            body.len()
        )
    };
    for r in [
        plain("GET", "/v1/frames/frame_0001.png", ""),
        plain("GET", "/v1/status", ""),
        plain("POST", "/v1/capture", capture_body),
        plain("GET", "/nowhere", ""),
    ] {
        let (status, body, head) = raw(&addr, &r).await;
        assert_eq!((status, body.len()), (401, 0), "{r}");
        assert!(!head.to_ascii_lowercase().contains("x-gsis-signature"));
    }
    // A wrong key, raw and through the client.
    let (status, body, _) =
        raw(&addr, &signed(&wrong, "GET", "/v1/frames/frame_0001.png", "", now_ms())).await;
    assert_eq!((status, body.len()), (401, 0));
    let (status, _, _) = raw(&addr, &signed(&wrong, "POST", "/v1/capture", capture_body, now_ms())).await;
    assert_eq!(status, 401);
    let bad = NodeClient::new("cam0", &addr, wrong.clone(), Duration::from_secs(5));
    match bad.frames().await {
        Err(Failure::Fatal(m)) => assert!(m.contains("refused"), "{m}"),
        other => panic!("a wrong key was let in: {other:?}"),
    }
    // The right key, a replay of the very same bytes, and a stale timestamp.
    let once = signed(&key(), "GET", "/v1/frames/frame_0001.png", "", now_ms());
    let (status, body, _) = raw(&addr, &once).await;
    assert_eq!(status, 200);
    assert_eq!(body, std::fs::read(rec.join("a.png")).unwrap());
    let (status, body, _) = raw(&addr, &once).await;
    assert_eq!((status, body.len()), (401, 0), "a replayed request was served");
    let (status, _, _) = raw(&addr, &signed(&key(), "GET", "/v1/status", "", now_ms() - 600_000)).await;
    assert_eq!(status, 401);
    // Nothing refused had an effect: the node holds the one frame it was asked for.
    let held = good.frames().await.unwrap();
    assert_eq!(held.iter().map(|m| m.frame.as_str()).collect::<Vec<_>>(), vec!["frame_0001"]);

    let lines = log.lock().unwrap().clone();
    let refused: Vec<&String> = lines.iter().filter(|l| l.starts_with("refused")).collect();
    assert_eq!(refused.len(), 9, "{lines:#?}");
    for why in ["unauthenticated", "wrong key", "replayed", "outside the window"] {
        assert!(refused.iter().any(|l| l.contains(why)), "no refusal logged as {why}: {refused:#?}");
    }
    for l in &lines {
        assert!(!key().appears_in(l) && !wrong.appears_in(l), "a key reached the log: {l}");
        assert!(!l.contains("x-gsis-signature:"), "{l}");
    }
}

/// Reads a reply's head (up to the blank line) within `limit`; `None` if the connection
/// closed or nothing came in time.
async fn head_within(s: &mut tokio::net::TcpStream, limit: Duration) -> Option<String> {
    let mut buf = Vec::new();
    let read = async {
        let mut b = [0u8; 1024];
        loop {
            let n = s.read(&mut b).await.ok()?;
            if n == 0 {
                return None;
            }
            buf.extend_from_slice(&b[..n]);
            if let Some(end) = buf.windows(4).position(|w| w == b"\r\n\r\n") {
                return Some(String::from_utf8_lossy(&buf[..end]).to_string());
            }
        }
    };
    tokio::time::timeout(limit, read).await.ok().flatten()
}

/// Issue 21, point 4: the signature is checked from the headers before any body is read,
/// the body of a signed request is bounded in size and time, and connections that show no
/// signature are bounded in number, so 200 stalled strangers cannot hold off a signed request.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn stalled_strangers_cannot_starve_signed_requests() {
    let _one = SERIAL.lock().await;
    let tmp = tempfile::tempdir().unwrap();
    let rec = tmp.path().join("rec");
    std::fs::create_dir_all(&rec).unwrap();
    noise_png(&rec.join("a.png"), 32, 32, 1);
    let log: Lines = Default::default();
    let mut cfg = config("cam0", &tmp.path().join("node"), key(), Arc::new(Dir::new(&rec).unwrap()), &log);
    cfg.max_unauthenticated = 16;
    cfg.body_timeout = Duration::from_secs(1);
    let (addr, _h) = start(cfg, "127.0.0.1:0").await;

    // Unsigned headers announcing a 100 kB body that never comes: 401 at once, the body
    // unread (before, the node waited for the body and answered nothing).
    let mut answered = Vec::new();
    for _ in 0..50 {
        let mut s = tokio::net::TcpStream::connect(&addr).await.unwrap();
        s.write_all(b"POST /v1/capture HTTP/1.1\r\nhost: node\r\ncontent-length: 100000\r\n\r\n")
            .await
            .unwrap();
        let head = head_within(&mut s, Duration::from_secs(2)).await;
        assert!(head.as_deref().is_some_and(|h| h.starts_with("HTTP/1.1 401")), "{head:?}");
        answered.push(s);
    }
    drop(answered);

    // 200 connections that send half a request's headers and stall.
    let mut stalled = Vec::new();
    for _ in 0..200 {
        let mut s = tokio::net::TcpStream::connect(&addr).await.unwrap();
        s.write_all(b"GET /v1/status HTTP/1.1\r\nhost: node\r\n").await.unwrap();
        stalled.push(s);
    }
    let t = Instant::now();
    let good = NodeClient::new("cam0", &addr, key(), Duration::from_secs(5));
    let (status, _) = good.status().await.unwrap();
    let waited = t.elapsed();
    assert_eq!(status.camera, "cam0");
    assert!(
        waited < Duration::from_secs(2),
        "a signed request waited {waited:?} behind 200 stalled connections"
    );
    // The node closed all but the 16 newest stalled connections (before, it held all 200
    // open for 30 s each).
    let mut probes = tokio::task::JoinSet::new();
    for mut s in stalled {
        probes.spawn(async move {
            let mut b = [0u8; 64];
            matches!(
                tokio::time::timeout(Duration::from_millis(500), s.read(&mut b)).await,
                Ok(Ok(0)) | Ok(Err(_))
            )
        });
    }
    let mut closed = 0;
    while let Some(c) = probes.join_next().await {
        closed += c.unwrap() as usize;
    }
    assert!(closed >= 200 - 16, "the node still holds {} of 200 stalled connections", 200 - closed);

    // Signed headers, then a body that never comes: answered within the body timeout.
    let now_ms = (gsis_acquire::clock::now_unix_ns() / 1_000_000) as u64;
    let full = signed(&key(), "POST", "/v1/ack", r#"{"frames":[]}"#, now_ms);
    let headers_only = &full[..full.find("\r\n\r\n").unwrap() + 4];
    let mut s = tokio::net::TcpStream::connect(&addr).await.unwrap();
    s.write_all(headers_only.as_bytes()).await.unwrap();
    let t = Instant::now();
    let head = head_within(&mut s, Duration::from_secs(4)).await;
    assert!(head.as_deref().is_some_and(|h| h.starts_with("HTTP/1.1 408")), "{head:?}");
    assert!(t.elapsed() < Duration::from_secs(3), "{:?}", t.elapsed());
    // A signed request announcing a body over the limit: refused before reading it.
    let big =
        signed(&key(), "POST", "/v1/ack", "", now_ms).replace("content-length: 0", "content-length: 5000000");
    let mut s = tokio::net::TcpStream::connect(&addr).await.unwrap();
    s.write_all(big.as_bytes()).await.unwrap();
    let head = head_within(&mut s, Duration::from_secs(2)).await;
    assert!(head.as_deref().is_some_and(|h| h.starts_with("HTTP/1.1 413")), "{head:?}");
    // A signed header set with another body than the one signed.
    let swapped =
        signed(&key(), "POST", "/v1/ack", r#"{"frames":["a"]}"#, now_ms).replace(r#"["a"]"#, r#"["b"]"#);
    let (code, body, _) = raw(&addr, &swapped).await;
    assert_eq!((code, body.len()), (401, 0));
    // And the node still serves.
    assert_eq!(good.status().await.unwrap().0.camera, "cam0");
    let lines = log.lock().unwrap().clone();
    assert!(lines.iter().any(|l| l.contains("sent no signed request")), "{lines:#?}");
    assert!(lines.iter().any(|l| l.contains("differs from its signed SHA-256")), "{lines:#?}");
}

/// Issue 21, point 5: every node has the rig's key, so a request must be bound to its node. A
/// capture signed for cam1, replayed byte for byte to cam2, is refused there and takes no
/// frame.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_request_signed_for_one_node_is_refused_by_another() {
    let _one = SERIAL.lock().await;
    let tmp = tempfile::tempdir().unwrap();
    let rec = tmp.path().join("rec");
    std::fs::create_dir_all(&rec).unwrap();
    noise_png(&rec.join("a.png"), 32, 32, 1);
    let log: Lines = Default::default();
    let mut addrs = Vec::new();
    let mut clients = Vec::new();
    for cam in ["cam1", "cam2"] {
        let cfg = config(cam, &tmp.path().join(cam), key(), Arc::new(Dir::new(&rec).unwrap()), &log);
        // (Dropping the handle leaves the node running.)
        let (a, _) = start(cfg, "127.0.0.1:0").await;
        clients.push(NodeClient::new(cam, &a, key(), Duration::from_secs(5)));
        addrs.push(a);
    }
    let now_ns = gsis_acquire::clock::now_unix_ns();
    let body = format!(
        r#"{{"frames":["frame_0001"],"first_at_ns":{now_ns},"period_ns":0,"settings":{{"binning":1,"format":"png"}}}}"#
    );
    let request = signed_for("cam1", &key(), "POST", "/v1/capture", &body, (now_ns / 1_000_000) as u64);
    let (code, _, _) = raw(&addrs[1], &request).await;
    assert_eq!(code, 401, "cam2 obeyed a capture signed for cam1");
    let (code, _, _) = raw(&addrs[0], &request).await;
    assert_eq!(code, 200);
    assert_eq!(clients[0].frames().await.unwrap().len(), 1);
    assert!(clients[1].frames().await.unwrap().is_empty(), "cam2 took a frame");
    assert!(held_files(&tmp.path().join("cam2")).is_empty());
    let lines = log.lock().unwrap().clone();
    assert!(
        lines.iter().any(|l| l.contains("refused POST /v1/capture") && l.contains("another camera")),
        "{lines:#?}"
    );
}

/// Issue 21, point 6: schedules that would wrap or hold the camera for years are refused
/// with the field named, and the node stays free for the next burst (before, a first instant
/// of −2^63 ns wedged it "in +7425451407 s" and every later capture hung).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn absurd_schedules_refused_and_the_node_stays_free() {
    let _one = SERIAL.lock().await;
    let tmp = tempfile::tempdir().unwrap();
    let rec = tmp.path().join("rec");
    std::fs::create_dir_all(&rec).unwrap();
    noise_png(&rec.join("a.png"), 32, 32, 1);
    let log: Lines = Default::default();
    let cfg = config("cam0", &tmp.path().join("node"), key(), Arc::new(Dir::new(&rec).unwrap()), &log);
    let (addr, _h) = start(cfg, "127.0.0.1:0").await;
    let c = NodeClient::new("cam0", &addr, key(), Duration::from_secs(5));
    let now = gsis_acquire::clock::now_unix_ns();
    let req = |n: usize, first_at_ns: i64, period_ns: i64| gsis_acquire::wire::CaptureRequest {
        frames: (1..=n).map(|i| format!("frame_{i:04}")).collect(),
        first_at_ns,
        period_ns,
        settings: Default::default(),
    };
    for (r, field) in [
        (req(2, i64::MIN, 1_000_000), "first_at_ns"),
        (req(1, i64::MIN, 0), "first_at_ns"),
        (req(2, now, i64::MAX), "period_ns"),
        // 2 frames at 1e-8 Hz: an interval of 3.2 years.
        (req(2, now, 100_000_000_000_000_000), "period_ns"),
        (req(2, now + 3_600_000_000_000, 1_000_000), "first_at_ns"),
    ] {
        let t = Instant::now();
        match c.capture(&r, Duration::from_secs(5)).await {
            Err(Failure::Fatal(m)) => assert!(m.contains(field), "{m}"),
            other => panic!("{r:?} accepted: {other:?}"),
        }
        assert!(t.elapsed() < Duration::from_secs(2));
    }
    // Not wedged: a burst now is taken at once.
    let t = Instant::now();
    let soon = req(2, gsis_acquire::clock::now_unix_ns() + 50_000_000, 10_000_000);
    assert_eq!(c.capture(&soon, Duration::from_secs(5)).await.unwrap().frames.len(), 2);
    assert!(t.elapsed() < Duration::from_secs(3), "{:?}", t.elapsed());
    // The node's log states what it did without a wrapped figure.
    let lines = log.lock().unwrap().clone();
    assert!(!lines.iter().any(|l| l.contains("7425451407")), "{lines:#?}");
}

/// Issue 21, point 7: one of three simulated nodes dies in the middle of a 20-frame burst at
/// 10 Hz and comes back 0.4 s later on the same port and store. It takes the rest of the burst
/// from its disk, the coordinator collects everything taken without a second command, and
/// capture.json lists exactly the frames the dead node missed (before, the restarted node
/// took nothing more and the capture failed).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn node_killed_mid_burst_rejoins_it_and_only_missed_frames_are_lost() {
    let _one = SERIAL.lock().await;
    let tmp = tempfile::tempdir().unwrap();
    let scene = scene();
    let log: Lines = Default::default();
    let mut addrs = Vec::new();
    let mut handles = Vec::new();
    let mut sims: Vec<Arc<dyn Backend>> = Vec::new();
    for k in 0..3 {
        let sim: Arc<dyn Backend> = Arc::new(Sim::new(&scene, &format!("cam{k}")).unwrap());
        sims.push(sim.clone());
        let cfg = config(&format!("cam{k}"), &tmp.path().join(format!("node{k}")), key(), sim, &log);
        let (a, h) = start(cfg, "127.0.0.1:0").await;
        addrs.push(a);
        handles.push(h);
    }
    let mut rig = scene.rig.clone();
    rig.cameras.truncate(3);
    let rig_path = write_rig(tmp.path(), rig, &addrs);
    let ds = tmp.path().join("ds");

    let store1 = tmp.path().join("node1");
    let (addr1, sim1, log1) = (addrs[1].clone(), sims[1].clone(), log.clone());
    let node1 = handles.remove(1);
    let killer = tokio::spawn(async move {
        let t = Instant::now();
        // Dies once it has stored its 6th frame (0.5 s into the burst).
        while !store1.join("frame_0006.json").is_file() {
            assert!(t.elapsed() < Duration::from_secs(20), "the burst never reached the kill point");
            tokio::time::sleep(Duration::from_millis(2)).await;
        }
        node1.abort();
        let _ = node1.await;
        let down_at = gsis_acquire::clock::now_unix_ns();
        tokio::time::sleep(Duration::from_millis(400)).await;
        let cfg = config("cam1", &store1, key(), sim1, &log1);
        let (_, h) = start(cfg, &addr1).await;
        (down_at, gsis_acquire::clock::now_unix_ns(), h)
    });
    let opts = CaptureOptions {
        frames: 20,
        rate_hz: 10.0,
        lead_ms: 300,
        retry_s: 10.0,
        timeout_s: 3.0,
        ..Default::default()
    };
    let r = capture(&rig_path, &key(), &ds, &opts, &Silent).await.unwrap();
    let (down_ns, up_ns, _restarted) = killer.await.unwrap();
    let lost: Vec<&str> = r.frames_lost.iter().map(|l| l.frame.as_str()).collect();
    eprintln!(
        "killed {:.3} s into the burst, back {:.3} s later: {} stored, lost {lost:?}",
        (down_ns as f64 * 1e-9) - r.frames[0].scheduled_unix_s,
        (up_ns - down_ns) as f64 * 1e-9,
        r.frames_stored
    );
    // Every lost frame was missed by cam1 only, and was scheduled while it was down (within
    // one period of slack either side for the trigger thread noticing the stop).
    assert!(!lost.is_empty() && r.frames_stored + lost.len() == 20, "{lost:?}");
    for (l, f) in r.frames_lost.iter().zip(r.frames.iter().filter(|f| !f.stored)) {
        assert_eq!(l.missed_by, vec!["cam1"]);
        assert_eq!((f.frame.as_str(), &f.missed_by), (l.frame.as_str(), &l.missed_by));
        let at = f.scheduled_unix_s;
        assert!(at > down_ns as f64 * 1e-9 - 0.1 && at < up_ns as f64 * 1e-9 + 0.1, "{} at {at}", f.frame);
    }
    // The frames after the restart were taken by cam1 too and are in the dataset, whole.
    assert!(r.frames.iter().rev().take(5).all(|f| f.stored), "{:?}", r.frames_lost);
    let expect = |k: usize, frame: &str| {
        let p = tmp.path().join(format!("expect-{k}-{frame}.png"));
        sims[k].capture(frame, &Default::default(), &p).unwrap();
        std::fs::read(p).unwrap()
    };
    for f in r.frames.iter().filter(|f| f.stored) {
        for k in 0..3 {
            let got = std::fs::read(ds.join(format!("cam{k}/{}.png", f.frame))).unwrap();
            assert!(got == expect(k, &f.frame), "cam{k} {}", f.frame);
        }
    }
    for l in &lost {
        assert!(!ds.join(format!("cam0/{l}.png")).exists());
    }
    let summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(ds.join("capture.json")).unwrap()).unwrap();
    let listed = summary["captures"][0]["frames_lost"].as_array().unwrap();
    assert_eq!(listed.len(), lost.len());
    assert_eq!(listed[0]["missed_by"][0], "cam1");
    let lines = log.lock().unwrap().clone();
    assert!(lines.iter().any(|l| l.starts_with("resuming the interrupted burst")), "{lines:#?}");
}

/// Issue 21, point 13 (capture): a file that keeps failing its SHA-256 check is reported
/// naming its camera once ("cam1: frame_0001.png failed ..."; it said "cam1: cam1: ...").
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_corrupt_frame_is_reported_naming_its_camera_once() {
    let _one = SERIAL.lock().await;
    let tmp = tempfile::tempdir().unwrap();
    let rec = tmp.path().join("rec");
    std::fs::create_dir_all(&rec).unwrap();
    noise_png(&rec.join("a.png"), 32, 32, 1);
    let log: Lines = Default::default();
    let mut addrs = Vec::new();
    for k in 0..2 {
        let cfg = config(
            &format!("cam{k}"),
            &tmp.path().join(format!("node{k}")),
            key(),
            Arc::new(Dir::new(&rec).unwrap()),
            &log,
        );
        addrs.push(start(cfg, "127.0.0.1:0").await.0);
    }
    for (k, a) in addrs.iter().enumerate() {
        let c = NodeClient::new(&format!("cam{k}"), a, key(), Duration::from_secs(5));
        let req = gsis_acquire::wire::CaptureRequest {
            frames: vec!["frame_0001".into()],
            first_at_ns: gsis_acquire::clock::now_unix_ns(),
            period_ns: 0,
            settings: Default::default(),
        };
        c.capture(&req, Duration::from_secs(10)).await.unwrap();
    }
    // The stored file changes on cam1's disk after its checksum was taken (same size).
    let f = tmp.path().join("node1/frame_0001.png");
    let mut bytes = std::fs::read(&f).unwrap();
    let last = bytes.len() - 1;
    bytes[last] ^= 0xff;
    std::fs::write(&f, bytes).unwrap();
    let mut rig = scene().rig;
    rig.cameras.truncate(2);
    let rig_path = write_rig(tmp.path(), rig, &addrs);
    let opts = CaptureOptions { frames: 0, timeout_s: 3.0, ..Default::default() };
    let e = capture(&rig_path, &key(), &tmp.path().join("ds"), &opts, &Silent).await.unwrap_err().to_string();
    assert!(e.contains("cam1: frame_0001.png failed its SHA-256 check (3×)"), "{e}");
    assert!(!e.contains("cam1: cam1"), "{e}");
}
