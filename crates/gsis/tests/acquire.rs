//! Acquisition over real TCP sockets on localhost: camera nodes serving recorded frames, and
//! the collector storing a frame only when every camera delivered it whole.

use std::net::TcpListener;
use std::path::Path;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

use gsis::acquire::{capture_frame, serve, CaptureOptions, FrameSource};
use gsis::geometry::Rig;

fn png(path: &Path, w: u32, h: u32, seed: u16) {
    let img = image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_fn(w, h, |x, y| {
        image::Luma([((x * 37 + y * 101) as u16).wrapping_mul(seed)])
    });
    img.save(path).unwrap();
}

/// Starts a node on an ephemeral localhost port serving `dir`; returns its address.
fn node(dir: &Path) -> String {
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = listener.local_addr().unwrap().to_string();
    let source = FrameSource::Folder(dir.to_path_buf());
    std::thread::spawn(move || serve(listener, source, Arc::new(AtomicBool::new(false))));
    addr
}

/// A node that announces a checksum its bytes do not have (a torn or mixed transfer).
fn lying_node() -> String {
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = listener.local_addr().unwrap().to_string();
    std::thread::spawn(move || {
        for s in listener.incoming().flatten() {
            use std::io::{BufRead, Write};
            let mut s2 = s.try_clone().unwrap();
            let mut line = String::new();
            std::io::BufReader::new(s).read_line(&mut line).unwrap();
            s2.write_all(b"GSIS1 OK 5 0000000000000000\nhello").unwrap();
        }
    });
    addr
}

fn rig(addresses: &[String]) -> Rig {
    let mut text = String::new();
    for (k, a) in addresses.iter().enumerate() {
        text.push_str(&format!(
            "[[camera]]\nname = \"cam{k}\"\nangle_deg = {}\nfocal_length_mm = 16.0\npixel_pitch_um = 9.82\n\
             distance_to_axis_mm = 1000.0\naxis_to_background_mm = 800.0\naddress = \"{a}\"\n",
            40 + 20 * k
        ));
    }
    gsis::io::rig::parse_rig(&text, Path::new("rig.toml")).unwrap().rig
}

#[test]
fn every_camera_delivers_and_files_are_byte_identical() {
    let tmp = tempfile::tempdir().unwrap();
    let (nodes, ds) = (tmp.path().join("nodes"), tmp.path().join("ds"));
    let mut addrs = Vec::new();
    for k in 0..3 {
        let d = nodes.join(format!("n{k}"));
        std::fs::create_dir_all(&d).unwrap();
        png(&d.join("frame_0001.png"), 64, 48, 3 + k as u16);
        std::fs::create_dir_all(ds.join(format!("cam{k}"))).unwrap();
        png(&ds.join(format!("cam{k}/reference.png")), 64, 48, 1);
        addrs.push(node(&d));
    }
    let opts = CaptureOptions { lead_ms: 50, ..Default::default() };
    let got = capture_frame(&rig(&addrs), &ds, "frame_0001", &opts).unwrap();
    assert_eq!(got.len(), 3);
    for (k, d) in got.iter().enumerate() {
        let sent = std::fs::read(nodes.join(format!("n{k}/frame_0001.png"))).unwrap();
        let stored = std::fs::read(ds.join(format!("cam{k}/frame_0001.png"))).unwrap();
        assert_eq!(sent, stored);
        assert_eq!(d.size, (64, 48));
    }
    // A second capture of the same name is refused rather than overwriting data.
    let e = capture_frame(&rig(&addrs), &ds, "frame_0001", &opts).unwrap_err().to_string();
    assert!(e.contains("exists already"), "{e}");
}

#[test]
fn a_failing_camera_stores_nothing_and_is_named() {
    let tmp = tempfile::tempdir().unwrap();
    let (nodes, ds) = (tmp.path().join("nodes"), tmp.path().join("ds"));
    let mut addrs = Vec::new();
    for k in 0..2 {
        let d = nodes.join(format!("n{k}"));
        std::fs::create_dir_all(&d).unwrap();
        // cam1's node has the frame at the wrong size.
        png(&d.join("frame_0002.png"), if k == 1 { 32 } else { 64 }, 48, 5);
        std::fs::create_dir_all(ds.join(format!("cam{k}"))).unwrap();
        png(&ds.join(format!("cam{k}/reference.png")), 64, 48, 1);
        addrs.push(node(&d));
    }
    addrs.push(lying_node());
    std::fs::create_dir_all(ds.join("cam2")).unwrap();
    let opts = CaptureOptions { lead_ms: 10, ..Default::default() };
    let e = capture_frame(&rig(&addrs), &ds, "frame_0002", &opts).unwrap_err().to_string();
    assert!(e.contains("cam1") && e.contains("32×48"), "{e}");
    assert!(e.contains("cam2") && e.contains("checksum"), "{e}");
    assert!(!e.contains("`cam0`"), "cam0 delivered: {e}");
    for k in 0..3 {
        assert!(!ds.join(format!("cam{k}/frame_0002.png")).exists(), "a partial frame was stored");
    }
    // A missing frame on a node is reported with the node's own message.
    let e = capture_frame(&rig(&addrs[..1]), &ds, "frame_0009", &opts).unwrap_err().to_string();
    assert!(e.contains("no frame `frame_0009`"), "{e}");
    // A node that is not there.
    let dead = {
        let l = TcpListener::bind("127.0.0.1:0").unwrap();
        l.local_addr().unwrap().to_string()
    };
    let e = capture_frame(&rig(&[dead]), &ds, "frame_0003", &opts).unwrap_err().to_string();
    assert!(e.contains("cam0") && e.contains("connect"), "{e}");
}
