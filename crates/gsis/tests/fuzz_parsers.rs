//! Fuzzing of the three parsers that read what users and other programs hand to gsis:
//! rig.toml (structured mutations of a valid rig, and random bytes), image files (random and
//! mutated PNG bytes through the dataset's image reader, header checks included) and `.npy`.
//! Each property is only "returns, never panics, and an error names the file": the ordinary
//! suite runs a short seeded pass; the ignored `long_*` tests run as many cases as
//! `PROPTEST_CASES` says (issue 21's long run):
//!
//! `PROPTEST_CASES=300000 cargo test --release -p gsis --test fuzz_parsers -- --ignored`

use std::path::Path;

use gsis::io::image::decode_luminance;
use gsis::io::npy::parse_npy;
use gsis::io::rig::parse_rig;
use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};

const RIG: &str = r#"[rig]
model = "parallel"
wavelength_nm = 550.0

[ambient]
temperature_c = 22.0
pressure_pa = 96800.0
relative_humidity = 0.56

[plume]
gladstone_dale_m3_per_kg = 2.29e-4
gas = "co2"

[reconstruction]
diameter_mm = 60.0
voxel_mm = 0.5
z_range_mm = [-10.0, 10.0]

[alignment]
markers = 5
marker_spacing_mm = 50.0

[[camera]]
name = "cam0"
angle_deg = 40.0
focal_length_mm = 16.0
pixel_pitch_um = 9.82
distance_to_axis_mm = 1000.0
axis_to_background_mm = 800.0
principal_point_px = [319.5, 239.5]

[[camera]]
name = "cam1"
angle_deg = 60.0
focal_length_mm = 16.0
pixel_pitch_um = 9.82
distance_to_axis_mm = 1000.0
axis_to_background_mm = 800.0
object_pixel_mm = 0.6
z_axis_in_image = "down"

[[beam]]
name = "b"
origin_mm = [-500.0, 0.0, 0.0]
direction = [1.0, 0.0, 0.0]
"#;

/// Values that break parsers and validators: non-finite, huge, tiny, wrong types, empty.
const HOSTILE: [&str; 22] = [
    "nan",
    "inf",
    "-inf",
    "1e300",
    "-1e300",
    "1e-300",
    "0",
    "-0.0",
    "-1",
    "18446744073709551616",
    "\"\"",
    "\"x\"",
    "[]",
    "[1.0]",
    "[nan, inf, 0]",
    "{}",
    "true",
    "1979-05-27",
    "'''\n'''",
    "[[1]]",
    "\"\u{0}\"",
    "0x7fffffff",
];

fn runner(cases: u32, seed: u8) -> TestRunner {
    let config = Config { cases, failure_persistence: None, max_shrink_iters: 256, ..Config::default() };
    TestRunner::new_with_rng(config, TestRng::from_seed(RngAlgorithm::ChaCha, &[seed; 32]))
}

/// Cases from `PROPTEST_CASES` for the long run (default: the short pass's count).
fn long_cases(default: u32) -> u32 {
    std::env::var("PROPTEST_CASES").ok().and_then(|v| v.parse().ok()).unwrap_or(default)
}

/// One mutation of rig.toml's text, line-structured.
#[derive(Debug, Clone)]
enum RigEdit {
    /// Replace the value of line `line` with a hostile or random one.
    Value(usize, String),
    /// Drop a line.
    Drop(usize),
    /// Duplicate a line.
    Dup(usize),
    /// Rename the key of a line (a misspelling).
    Rename(usize, String),
    /// Insert raw bytes at a character position.
    Insert(usize, String),
}

fn rig_edit() -> impl Strategy<Value = RigEdit> {
    let value = prop_oneof![
        proptest::sample::select(&HOSTILE[..]).prop_map(str::to_string),
        any::<f64>().prop_map(|v| format!("{v:e}")),
        any::<i64>().prop_map(|v| v.to_string()),
        "[a-z\"\\[\\]{},.=# 0-9]{0,12}",
    ];
    prop_oneof![
        (0..80usize, value).prop_map(|(l, v)| RigEdit::Value(l, v)),
        (0..80usize).prop_map(RigEdit::Drop),
        (0..80usize).prop_map(RigEdit::Dup),
        (0..80usize, "[a-z_]{0,16}").prop_map(|(l, k)| RigEdit::Rename(l, k)),
        (0..2000usize, any::<String>()).prop_map(|(p, s)| RigEdit::Insert(p, s)),
    ]
}

fn apply(text: &str, edits: &[RigEdit]) -> String {
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    for e in edits {
        let n = lines.len().max(1);
        match e {
            RigEdit::Value(l, v) => {
                if let Some((k, _)) = lines[l % n].split_once('=') {
                    lines[l % n] = format!("{k}= {v}");
                }
            }
            RigEdit::Drop(l) if !lines.is_empty() => {
                lines.remove(l % n);
            }
            RigEdit::Dup(l) if !lines.is_empty() => {
                let x = lines[l % n].clone();
                lines.insert(l % n, x);
            }
            RigEdit::Rename(l, k) => {
                if let Some((_, v)) = lines[l % n].split_once('=') {
                    lines[l % n] = format!("{k} ={v}");
                }
            }
            RigEdit::Insert(p, s) => {
                let mut t = lines.join("\n");
                let mut at = p % (t.len() + 1);
                while !t.is_char_boundary(at) {
                    at -= 1;
                }
                t.insert_str(at, s);
                lines = t.lines().map(str::to_string).collect();
            }
            _ => {}
        }
    }
    lines.join("\n")
}

fn check_rig(text: &str) -> Result<(), TestCaseError> {
    if let Err(e) = parse_rig(text, Path::new("fuzz/rig.toml")) {
        let m = e.to_string();
        prop_assert!(m.contains("fuzz/rig.toml"), "error does not name the file: {m}");
    }
    Ok(())
}

fn rig_structured(cases: u32, seed: u8) {
    runner(cases, seed)
        .run(&proptest::collection::vec(rig_edit(), 1..6), |edits| check_rig(&apply(RIG, &edits)))
        .unwrap();
}

fn rig_bytes(cases: u32, seed: u8) {
    runner(cases, seed)
        .run(&proptest::collection::vec(any::<u8>(), 0..400), |bytes| {
            check_rig(&String::from_utf8_lossy(&bytes))
        })
        .unwrap();
}

/// A small valid PNG of random size, colour type and depth.
fn png(w: u32, h: u32, kind: u8, seed: u64) -> Vec<u8> {
    let mut v = seed | 1;
    let mut next = move || {
        v ^= v << 13;
        v ^= v >> 7;
        v ^= v << 17;
        v as u8
    };
    let img = match kind % 4 {
        0 => image::DynamicImage::ImageLuma8(image::ImageBuffer::from_fn(w, h, |_, _| image::Luma([next()]))),
        1 => image::DynamicImage::ImageLuma16(image::ImageBuffer::from_fn(w, h, |_, _| {
            image::Luma([u16::from(next()) * 257])
        })),
        2 => image::DynamicImage::ImageRgb8(image::ImageBuffer::from_fn(w, h, |_, _| {
            image::Rgb([next(), next(), next()])
        })),
        _ => image::DynamicImage::ImageRgba8(image::ImageBuffer::from_fn(w, h, |_, _| {
            image::Rgba([next(), next(), next(), next()])
        })),
    };
    let mut out = std::io::Cursor::new(Vec::new());
    img.write_to(&mut out, image::ImageFormat::Png).unwrap();
    out.into_inner()
}

fn crc32(bytes: &[u8]) -> u32 {
    let mut c = 0xffff_ffffu32;
    for &b in bytes {
        c ^= u32::from(b);
        for _ in 0..8 {
            c = if c & 1 != 0 { 0xedb8_8320 ^ (c >> 1) } else { c >> 1 };
        }
    }
    !c
}

/// A mutation of PNG bytes.
#[derive(Debug, Clone)]
enum PngEdit {
    /// XOR a byte.
    Flip(usize, u8),
    /// Cut the file.
    Truncate(usize),
    /// New width and height in IHDR, with its CRC made right (so the decoder trusts it).
    Dims(u32, u32),
    /// New bit depth and colour type in IHDR, CRC made right.
    Format(u8, u8),
}

fn png_edit() -> impl Strategy<Value = PngEdit> {
    prop_oneof![
        (any::<usize>(), 1..=255u8).prop_map(|(i, x)| PngEdit::Flip(i, x)),
        any::<usize>().prop_map(PngEdit::Truncate),
        (any::<u32>(), any::<u32>()).prop_map(|(w, h)| PngEdit::Dims(w, h)),
        (0..8u32, 1..=64u32).prop_map(|(a, b)| PngEdit::Dims(a, b)),
        (any::<u8>(), any::<u8>()).prop_map(|(d, c)| PngEdit::Format(d, c)),
    ]
}

fn mutate_png(mut b: Vec<u8>, edits: &[PngEdit]) -> Vec<u8> {
    for e in edits {
        match *e {
            PngEdit::Flip(i, x) if !b.is_empty() => {
                let n = b.len();
                b[i % n] ^= x;
            }
            PngEdit::Truncate(i) => b.truncate(i % (b.len() + 1)),
            PngEdit::Dims(w, h) if b.len() >= 33 => {
                b[16..20].copy_from_slice(&w.to_be_bytes());
                b[20..24].copy_from_slice(&h.to_be_bytes());
                let crc = crc32(&b[12..29]);
                b[29..33].copy_from_slice(&crc.to_be_bytes());
            }
            PngEdit::Format(d, c) if b.len() >= 33 => {
                b[24] = d;
                b[25] = c;
                let crc = crc32(&b[12..29]);
                b[29..33].copy_from_slice(&crc.to_be_bytes());
            }
            _ => {}
        }
    }
    b
}

fn check_image(bytes: &[u8], expect: Option<(usize, usize)>) -> Result<(), TestCaseError> {
    match decode_luminance(bytes, Path::new("fuzz/frame.png"), expect) {
        Ok(img) => {
            if let Some(sz) = expect {
                prop_assert_eq!(img.dim(), sz);
            }
            prop_assert!(img.iter().all(|v| v.is_finite() && *v >= 0.0 && *v <= 65535.0));
        }
        Err(e) => {
            let m = e.to_string();
            prop_assert!(m.contains("fuzz/frame.png"), "error does not name the file: {m}");
        }
    }
    Ok(())
}

fn image_mutated(cases: u32, seed: u8) {
    let strategy = (
        1..40u32,
        1..40u32,
        any::<u8>(),
        any::<u64>(),
        proptest::collection::vec(png_edit(), 0..4),
        any::<bool>(),
    );
    runner(cases, seed)
        .run(&strategy, |(w, h, kind, s, edits, sized)| {
            let bytes = mutate_png(png(w, h, kind, s), &edits);
            // The dataset reads frames against their reference's size, references against none.
            check_image(&bytes, sized.then_some((h as usize, w as usize)))
        })
        .unwrap();
}

fn image_random(cases: u32, seed: u8) {
    let strategy = (proptest::collection::vec(any::<u8>(), 0..300), any::<bool>());
    runner(cases, seed)
        .run(&strategy, |(mut bytes, png_magic)| {
            if png_magic {
                let mut b = b"\x89PNG\r\n\x1a\n".to_vec();
                b.append(&mut bytes);
                bytes = b;
            }
            check_image(&bytes, Some((4, 4)))
        })
        .unwrap();
}

/// A `.npy` of random shape and dtype text, then byte mutations.
fn npy_case() -> impl Strategy<Value = Vec<u8>> {
    let header = (
        prop_oneof![
            Just("'<f4'".to_string()),
            Just("'<f8'".to_string()),
            Just("'>f4'".to_string()),
            "'[<>|]?[a-z][0-9]{1,2}'",
            any::<String>()
        ],
        prop_oneof![Just("False"), Just("True"), Just("x")],
        prop_oneof![
            proptest::collection::vec(0..6usize, 0..4)
                .prop_map(|d| { format!("({})", d.iter().map(|x| format!("{x},")).collect::<String>()) }),
            proptest::collection::vec(any::<usize>(), 0..4)
                .prop_map(|d| format!("({})", d.iter().map(|x| format!("{x},")).collect::<String>())),
            any::<String>(),
        ],
        1..=3u8,
    );
    (
        header,
        proptest::collection::vec(any::<u8>(), 0..200),
        proptest::collection::vec((any::<usize>(), any::<u8>()), 0..3),
    )
        .prop_map(|((descr, fo, shape, version), body, flips)| {
            let h = format!("{{'descr': {descr}, 'fortran_order': {fo}, 'shape': {shape}, }}\n");
            let mut b = b"\x93NUMPY".to_vec();
            b.push(version);
            b.push(0);
            if version == 1 {
                b.extend_from_slice(&(h.len() as u16).to_le_bytes());
            } else {
                b.extend_from_slice(&(h.len() as u32).to_le_bytes());
            }
            b.extend_from_slice(h.as_bytes());
            b.extend_from_slice(&body);
            for (i, x) in flips {
                let n = b.len();
                b[i % n] ^= x;
            }
            b
        })
}

fn check_npy(bytes: &[u8]) -> Result<(), TestCaseError> {
    if let Ok(a) = parse_npy(bytes) {
        prop_assert!(a.len() * 4 <= bytes.len(), "more values than bytes");
    }
    Ok(())
}

fn npy_structured(cases: u32, seed: u8) {
    runner(cases, seed).run(&npy_case(), |b| check_npy(&b)).unwrap();
}

fn npy_random(cases: u32, seed: u8) {
    runner(cases, seed)
        .run(&proptest::collection::vec(any::<u8>(), 0..200), |mut bytes| {
            if bytes.len() > 8 {
                bytes[..6].copy_from_slice(b"\x93NUMPY");
            }
            check_npy(&bytes)
        })
        .unwrap();
}

#[test]
fn short_seeded_pass_of_every_parser() {
    rig_structured(600, 1);
    rig_bytes(600, 2);
    image_mutated(300, 3);
    image_random(600, 4);
    npy_structured(1000, 5);
    npy_random(1000, 6);
}

#[test]
#[ignore = "long fuzz run: PROPTEST_CASES=N cargo test --release -p gsis --test fuzz_parsers -- --ignored"]
fn long_rig() {
    let n = long_cases(10_000);
    rig_structured(n, 11);
    rig_bytes(n, 12);
}

#[test]
#[ignore = "long fuzz run: PROPTEST_CASES=N cargo test --release -p gsis --test fuzz_parsers -- --ignored"]
fn long_image() {
    let n = long_cases(10_000);
    image_mutated(n, 13);
    image_random(n, 14);
}

#[test]
#[ignore = "long fuzz run: PROPTEST_CASES=N cargo test --release -p gsis --test fuzz_parsers -- --ignored"]
fn long_npy() {
    let n = long_cases(10_000);
    npy_structured(n, 15);
    npy_random(n, 16);
}
