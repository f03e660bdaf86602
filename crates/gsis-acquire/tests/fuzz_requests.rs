//! Fuzzing of what a node parses from the network before and after it trusts a request:
//! the authentication headers (time, nonce, signature, body SHA-256) with the signed text,
//! the `Range` header, and the JSON bodies of `/v1/capture` and `/v1/ack`. None may panic; a
//! request is accepted only when signed with the key for this camera, and an accepted schedule
//! never wraps.
//!
//! The ordinary suite runs a seeded pass of 256 cases per property; a long run sets the count:
//! `PROPTEST_CASES=50000 cargo test --release -p gsis-acquire --test fuzz_requests`.

use gsis_acquire::auth::{new_nonce, sign_request, Key, Verifier};
use gsis_acquire::body::parse_range;
use gsis_acquire::node::{authenticate, parse_ack, parse_capture};
use gsis_acquire::wire::{MAX_BURST_NS, MAX_START_AHEAD_NS, MAX_START_BEHIND_NS};
use hyper::header::{HeaderMap, HeaderName, HeaderValue};
use proptest::prelude::*;
use proptest::test_runner::{Config, RngSeed};

/// The cases count from PROPTEST_CASES (default 256), a fixed seed, no files written.
fn config() -> Config {
    Config { rng_seed: RngSeed::Fixed(0x6753_6973_2101), failure_persistence: None, ..Config::default() }
}

const NOW_MS: u64 = 1_800_000_000_000;

fn key() -> Key {
    Key::from_bytes(b"fuzzing rig key, 32 bytes long!!").unwrap()
}

/// A header value from a kind (0..=7: the genuine one, 8: absent, 9: hex of any length, 10:
/// digits or any text, 11: the genuine one with one character changed) and random material.
fn pick(kind: u8, genuine: &str, hex: &str, text: &str, at: usize) -> Option<String> {
    match kind {
        0..=7 => Some(genuine.to_string()),
        8 => None,
        9 => Some(hex.to_string()),
        10 if at % 2 == 0 => Some(text.chars().filter(|c| c.is_ascii_digit()).collect()),
        10 => Some(text.to_string()),
        _ => {
            let mut b = genuine.as_bytes().to_vec();
            if b.is_empty() {
                return Some("0".into());
            }
            let i = at % b.len();
            b[i] = if b[i] == b'0' { b'1' } else { b'0' };
            Some(String::from_utf8(b).unwrap())
        }
    }
}

fn headers_of(pairs: &[(&'static str, Option<String>)]) -> HeaderMap {
    let mut h = HeaderMap::new();
    for (n, v) in pairs {
        if let Some(v) = v {
            if let Ok(v) = HeaderValue::from_str(v) {
                h.insert(HeaderName::from_static(n), v);
            }
        }
    }
    h
}

/// A genuine signed request of this shape, and its header values.
fn genuine(camera: &str, method: &str, path: &str, body: &[u8], time_ms: u64) -> [String; 4] {
    let s = sign_request(&key(), camera, method, path, body, time_ms, &new_nonce());
    [s.time_ms.to_string(), s.nonce, s.signature, s.body_sha256]
}

proptest! {
    #![proptest_config(config())]

    /// Headers mixed from a genuine request and hostile values: accepted only when all four
    /// are the genuine ones, signed for this camera, method and path; never a panic.
    #[test]
    fn authentication_headers(
        method in prop_oneof![Just("GET".to_string()), Just("POST".to_string()), "[A-Z]{1,8}"],
        path in prop_oneof![Just("/v1/status".to_string()), "/[ -~]{0,60}"],
        camera in prop_oneof![3 => Just("cam0".to_string()), 1 => "[a-z0-9]{1,6}"],
        skew_ms in prop_oneof![Just(0i64), -200_000i64..200_000, Just(i64::MIN / 2), Just(i64::MAX / 2)],
        body in proptest::collection::vec(any::<u8>(), 0..64),
        kinds in proptest::collection::vec((0u8..12, "[0-9a-fA-F]{0,80}", "[ -~]{0,40}", any::<usize>()), 4),
    ) {
        let time_ms = (NOW_MS as i64).saturating_add(skew_ms).max(0) as u64;
        let g = genuine(&camera, &method, &path, &body, time_ms);
        let vals: Vec<Option<String>> =
            (0..4).map(|i| pick(kinds[i].0, &g[i], &kinds[i].1, &kinds[i].2, kinds[i].3)).collect();
        let h = headers_of(&[
            ("x-gsis-time", vals[0].clone()),
            ("x-gsis-nonce", vals[1].clone()),
            ("x-gsis-signature", vals[2].clone()),
            ("x-gsis-body-sha256", vals[3].clone()),
        ]);
        let v = Verifier::new(key(), 120_000, "cam0");
        let r = authenticate(&v, &method, &path, &h, NOW_MS);
        let all_genuine = (0..4).all(|i| vals[i].as_deref() == Some(g[i].as_str()));
        let should = all_genuine && camera == "cam0" && skew_ms.unsigned_abs() <= 120_000;
        prop_assert_eq!(r.is_ok(), should, "{:?} {:?}", r, vals);
        if let Ok(a) = r {
            prop_assert!(a.check_body(&body).is_ok());
            let mut other = body.clone();
            other.push(1);
            prop_assert!(a.check_body(&other).is_err());
            // The same headers again: a replay.
            prop_assert!(authenticate(&v, &method, &path, &h, NOW_MS).is_err());
        }
    }

    /// `Range` values of any text against any length: a range returned lies inside the file.
    #[test]
    fn range_header(value in prop_oneof!["bytes=[0-9]{0,22}-[0-9]{0,22}", "[ -~]{0,30}"], len in any::<u64>()) {
        if let Some((a, b)) = parse_range(&value, len) {
            prop_assert!(a <= b && b < len);
        }
    }

    /// Capture bodies: arbitrary bytes, and JSON of the right shape with hostile numbers and
    /// names. An accepted schedule has every instant inside the node's bounds.
    #[test]
    fn capture_bodies(
        raw in proptest::collection::vec(any::<u8>(), 0..200),
        n in 0usize..40,
        first in prop_oneof![Just(i64::MIN), Just(i64::MAX), Just(0i64), -20_000_000_000i64..1_000_000_000_000, any::<i64>()],
        period in prop_oneof![Just(0i64), Just(i64::MAX), Just(i64::MIN), 0i64..200_000_000_000, any::<i64>()],
        name in prop_oneof![Just("frame_0001".to_string()), "[ -~]{0,70}"],
        gain in prop_oneof![Just("null".to_string()), any::<f64>().prop_map(|g| format!("{g:?}")), Just("1e400".to_string())],
        exposure in prop_oneof![Just("null".to_string()), any::<i64>().prop_map(|e| e.to_string())],
    ) {
        let now_ns = (NOW_MS * 1_000_000) as i64;
        let _ = parse_capture(&raw, now_ns);
        let frames: Vec<String> = (0..n).map(|i| if i == 0 { name.clone() } else { format!("frame_{i:04}") }).collect();
        let body = format!(
            r#"{{"frames":{},"first_at_ns":{},"period_ns":{},"settings":{{"exposure_us":{exposure},"gain":{gain},"binning":1,"format":"png"}}}}"#,
            serde_json::to_string(&frames).unwrap(),
            now_ns.saturating_add(first),
            period
        );
        if let Ok(req) = parse_capture(body.as_bytes(), now_ns) {
            let last = req.instant_ns(req.frames.len() - 1);
            prop_assert!(req.first_at_ns >= now_ns - MAX_START_BEHIND_NS && req.first_at_ns <= now_ns + MAX_START_AHEAD_NS);
            prop_assert!(last >= req.first_at_ns && last - req.first_at_ns <= MAX_BURST_NS);
        }
    }

    /// Ack bodies: arbitrary bytes and lists of arbitrary names never panic.
    #[test]
    fn ack_bodies(raw in proptest::collection::vec(any::<u8>(), 0..200), names in proptest::collection::vec("[ -~]{0,20}", 0..8)) {
        let _ = parse_ack(&raw);
        let body = serde_json::to_vec(&serde_json::json!({ "frames": names })).unwrap();
        prop_assert_eq!(parse_ack(&body).unwrap().frames, names);
    }
}
