//! Request authentication with a pre-shared rig key: HMAC-SHA256 (RFC 2104, FIPS 180-4) over
//! the camera the request is for, the method, path, SHA-256 of the body, a timestamp and a
//! nonce; nonces are remembered for the accepted time window so a captured request cannot be
//! replayed to the same node, and the camera name keeps it from being replayed to another
//! node of the rig (every node has the same key, each its own nonce memory).
//!
//! ```text
//! x-gsis-time:        <unix ms of the sender>
//! x-gsis-nonce:       <32 hex digits, random>
//! x-gsis-body-sha256: hex(SHA-256(body))
//! x-gsis-signature:   hex(HMAC-SHA256(key, "GSIS-HMAC-SHA256\n" camera "\n" method "\n"
//!                                           path "\n" body-sha256 "\n" time "\n" nonce))
//! ```
//!
//! The body's SHA-256 travels in a header so that a node checks the signature from the
//! headers alone, before it reads a byte of the body: a stranger without the key never gets
//! a body read (nor a connection held while it trickles in). The body is then checked
//! against the signed SHA-256.
//!
//! Replies to an authenticated request carry `x-gsis-signature` over the status, the request's
//! nonce and the SHA-256 of the reply body, so the coordinator only trusts metadata (and
//! hence the frame checksums) that the node holding the key sent.

use std::collections::HashMap;
use std::path::Path;
use std::sync::Mutex;

use crate::error::{Error, Result};
use hmac::{Hmac, Mac};
use sha2::{Digest, Sha256};

type HmacSha256 = Hmac<Sha256>;

/// Header with the sender's Unix time, ms.
pub const TIME_HEADER: &str = "x-gsis-time";
/// Header with the request's nonce.
pub const NONCE_HEADER: &str = "x-gsis-nonce";
/// Header with the HMAC, hex.
pub const SIGNATURE_HEADER: &str = "x-gsis-signature";
/// Header with the SHA-256 of the request body, hex.
pub const BODY_HEADER: &str = "x-gsis-body-sha256";
/// Domain-separation prefix of the signed request text.
pub const SCHEME: &str = "GSIS-HMAC-SHA256";
/// Shortest key accepted, bytes (128 bits).
pub const MIN_KEY_BYTES: usize = 16;

/// Lower-case hex of `bytes`.
pub fn hex(bytes: &[u8]) -> String {
    const DIGITS: &[u8; 16] = b"0123456789abcdef";
    let mut s = String::with_capacity(bytes.len() * 2);
    for &b in bytes {
        s.push(DIGITS[(b >> 4) as usize] as char);
        s.push(DIGITS[(b & 15) as usize] as char);
    }
    s
}

/// Bytes of a hex string (either case), or `None` if it is not hex of whole bytes.
pub fn unhex(s: &str) -> Option<Vec<u8>> {
    if s.len() % 2 != 0 {
        return None;
    }
    let digit = |c: u8| (c as char).to_digit(16).map(|d| d as u8);
    s.as_bytes().chunks(2).map(|p| Some(digit(p[0])? << 4 | digit(p[1])?)).collect()
}

/// SHA-256 of `bytes`, hex.
pub fn sha256_hex(bytes: &[u8]) -> String {
    hex(&Sha256::digest(bytes))
}

/// The rig's pre-shared key. Its `Debug` never shows the bytes, so it cannot reach a log by
/// accident.
#[derive(Clone)]
pub struct Key(Vec<u8>);

impl std::fmt::Debug for Key {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Key(<{} bytes, redacted>)", self.0.len())
    }
}

impl Key {
    /// A key from raw bytes (at least [`MIN_KEY_BYTES`]).
    pub fn from_bytes(bytes: &[u8]) -> Result<Key> {
        if bytes.len() < MIN_KEY_BYTES {
            return Err(Error::param(
                "key",
                format!("{} bytes is too short; use at least {MIN_KEY_BYTES} random bytes", bytes.len()),
            ));
        }
        Ok(Key(bytes.to_vec()))
    }

    /// Reads a key file: hex digits (e.g. 64 of them), or else the file's bytes as they are;
    /// surrounding white space is ignored.
    pub fn load(path: &Path) -> Result<Key> {
        let raw = std::fs::read(path).map_err(|e| Error::io(path, e))?;
        let text = String::from_utf8_lossy(&raw);
        let trimmed = text.trim();
        let bytes = unhex(trimmed).unwrap_or_else(|| trimmed.as_bytes().to_vec());
        Key::from_bytes(&bytes).map_err(|_| {
            Error::config(
                path,
                "(key)",
                format!(
                    "holds {} bytes; a rig key needs at least {MIN_KEY_BYTES} (e.g. 64 hex digits)",
                    bytes.len()
                ),
            )
        })
    }

    /// A fresh random 256-bit key.
    pub fn generate() -> Result<Key> {
        let mut b = [0u8; 32];
        getrandom::fill(&mut b).map_err(|e| Error::failed("key", format!("no system randomness: {e}")))?;
        Key::from_bytes(&b)
    }

    /// Writes the key as hex to a new file `path` (refuses to overwrite), readable by its owner
    /// only on Unix.
    pub fn write_new(&self, path: &Path) -> Result<()> {
        use std::io::Write;
        let mut o = std::fs::OpenOptions::new();
        o.write(true).create_new(true);
        #[cfg(unix)]
        {
            use std::os::unix::fs::OpenOptionsExt;
            o.mode(0o600);
        }
        let mut f = o.open(path).map_err(|e| Error::io(path, e))?;
        writeln!(f, "{}", hex(&self.0)).map_err(|e| Error::io(path, e))
    }

    fn mac(&self) -> HmacSha256 {
        // HMAC accepts keys of any length.
        HmacSha256::new_from_slice(&self.0).expect("HMAC takes any key length")
    }

    /// True if `needle` (hex or raw) could leak this key: used by tests of the logs.
    pub fn appears_in(&self, text: &str) -> bool {
        text.contains(&hex(&self.0)) || text.contains(&String::from_utf8_lossy(&self.0).to_string())
    }
}

fn request_text(
    camera: &str,
    method: &str,
    path: &str,
    body_sha256_hex: &str,
    time_ms: u64,
    nonce: &str,
) -> String {
    format!("{SCHEME}\n{camera}\n{method}\n{path}\n{body_sha256_hex}\n{time_ms}\n{nonce}")
}

fn response_text(status: u16, request_nonce: &str, body_sha256_hex: &str) -> String {
    format!("{SCHEME}-REPLY\n{status}\n{request_nonce}\n{body_sha256_hex}")
}

/// The three authentication headers of one request.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Signed {
    /// `x-gsis-time`, ms.
    pub time_ms: u64,
    /// `x-gsis-nonce`.
    pub nonce: String,
    /// `x-gsis-signature`.
    pub signature: String,
    /// `x-gsis-body-sha256`.
    pub body_sha256: String,
}

/// A fresh nonce: 128 random bits, hex.
pub fn new_nonce() -> String {
    let mut b = [0u8; 16];
    if getrandom::fill(&mut b).is_err() {
        // No system randomness: unique is enough for a nonce (it is not a secret).
        let t = crate::clock::now_unix_ns() as u128;
        b = (t ^ ((std::process::id() as u128) << 64)).to_le_bytes();
    }
    hex(&b)
}

/// Signs a request for the node of `camera` at time `time_ms` with `nonce`.
pub fn sign_request(
    key: &Key,
    camera: &str,
    method: &str,
    path: &str,
    body: &[u8],
    time_ms: u64,
    nonce: &str,
) -> Signed {
    let body_sha256 = sha256_hex(body);
    let mut m = key.mac();
    m.update(request_text(camera, method, path, &body_sha256, time_ms, nonce).as_bytes());
    Signed { time_ms, nonce: nonce.to_string(), signature: hex(&m.finalize().into_bytes()), body_sha256 }
}

/// Signature of a reply to the request with `request_nonce`.
pub fn sign_response(key: &Key, status: u16, request_nonce: &str, body: &[u8]) -> String {
    let mut m = key.mac();
    m.update(response_text(status, request_nonce, &sha256_hex(body)).as_bytes());
    hex(&m.finalize().into_bytes())
}

/// Checks a reply's signature (constant-time comparison).
pub fn verify_response(key: &Key, status: u16, request_nonce: &str, body: &[u8], signature: &str) -> bool {
    let Some(sig) = unhex(signature) else { return false };
    let mut m = key.mac();
    m.update(response_text(status, request_nonce, &sha256_hex(body)).as_bytes());
    m.verify_slice(&sig).is_ok()
}

/// Why a request was refused (logged by the node; never holds key material).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Refusal {
    /// An authentication header is absent.
    Missing(&'static str),
    /// An authentication header is not of the expected form.
    Malformed(&'static str),
    /// The timestamp lies outside the window around the node's clock.
    Stale {
        /// Sender's time minus node's time, ms.
        skew_ms: i64,
    },
    /// The HMAC does not match (wrong key, altered request, or signed for another camera).
    BadSignature,
    /// The nonce was seen before within the window.
    Replayed,
    /// The body does not have the SHA-256 the signature covers.
    BodyMismatch,
}

impl std::fmt::Display for Refusal {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Refusal::Missing(h) => write!(f, "no {h} header (unauthenticated)"),
            Refusal::Malformed(h) => write!(f, "malformed {h} header"),
            Refusal::Stale { skew_ms } => {
                write!(f, "timestamp {skew_ms:+} ms from the node's clock, outside the window")
            }
            Refusal::BadSignature => write!(
                f,
                "signature does not match (wrong key, altered request, or signed for another camera)"
            ),
            Refusal::Replayed => write!(f, "nonce already used (replayed request)"),
            Refusal::BodyMismatch => write!(f, "body differs from its signed SHA-256 (altered request)"),
        }
    }
}

/// The authentication headers a request presented (`None` where absent).
#[derive(Debug, Clone, Copy, Default)]
pub struct Presented<'a> {
    /// `x-gsis-time`.
    pub time: Option<&'a str>,
    /// `x-gsis-nonce`.
    pub nonce: Option<&'a str>,
    /// `x-gsis-signature`.
    pub signature: Option<&'a str>,
    /// `x-gsis-body-sha256`.
    pub body_sha256: Option<&'a str>,
}

/// A request whose headers carry a valid signature: its body is still to be checked with
/// [`Authentic::check_body`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Authentic {
    /// The nonce (to sign the reply).
    pub nonce: String,
    body_sha256: Vec<u8>,
}

impl Authentic {
    /// Whether `body` is the body the signature covers.
    pub fn check_body(&self, body: &[u8]) -> std::result::Result<(), Refusal> {
        // Not secret (the client sent it), so a plain comparison is fine.
        if Sha256::digest(body).as_slice() == self.body_sha256.as_slice() {
            Ok(())
        } else {
            Err(Refusal::BodyMismatch)
        }
    }
}

/// Checks the requests to one camera's node against the key and remembers nonces for
/// `window_ms` either side of the node's clock.
#[derive(Debug)]
pub struct Verifier {
    key: Key,
    camera: String,
    window_ms: u64,
    seen: Mutex<HashMap<String, u64>>,
}

impl Verifier {
    /// A verifier of requests signed for `camera`, accepting timestamps within `window_ms` of
    /// the node's clock.
    pub fn new(key: Key, window_ms: u64, camera: &str) -> Self {
        Verifier { key, camera: camera.to_string(), window_ms, seen: Mutex::new(HashMap::new()) }
    }

    /// The key (to sign replies).
    pub fn key(&self) -> &Key {
        &self.key
    }

    /// Verifies a request whose headers presented `auth` and whose body is `body`, at node
    /// time `now_ms`; on success returns the nonce (to sign the reply).
    pub fn verify(
        &self,
        method: &str,
        path: &str,
        body: &[u8],
        auth: Presented<'_>,
        now_ms: u64,
    ) -> std::result::Result<String, Refusal> {
        let a = self.verify_headers(method, path, auth, now_ms)?;
        a.check_body(body)?;
        Ok(a.nonce)
    }

    /// Verifies the signature from the headers alone, at node time `now_ms` (the body is
    /// checked afterwards with [`Authentic::check_body`]).
    pub fn verify_headers(
        &self,
        method: &str,
        path: &str,
        auth: Presented<'_>,
        now_ms: u64,
    ) -> std::result::Result<Authentic, Refusal> {
        let time = auth.time.ok_or(Refusal::Missing(TIME_HEADER))?;
        let nonce = auth.nonce.ok_or(Refusal::Missing(NONCE_HEADER))?;
        let signature = auth.signature.ok_or(Refusal::Missing(SIGNATURE_HEADER))?;
        let body_hex = auth.body_sha256.ok_or(Refusal::Missing(BODY_HEADER))?;
        // At most 13 digits: a Unix time in ms until the year 2286, never an overflow below.
        if time.is_empty() || time.len() > 13 || !time.bytes().all(|b| b.is_ascii_digit()) {
            return Err(Refusal::Malformed(TIME_HEADER));
        }
        let time_ms: u64 = time.parse().map_err(|_| Refusal::Malformed(TIME_HEADER))?;
        if nonce.len() < 16 || nonce.len() > 64 || !nonce.bytes().all(|b| b.is_ascii_hexdigit()) {
            return Err(Refusal::Malformed(NONCE_HEADER));
        }
        let sig = unhex(signature).filter(|s| s.len() == 32).ok_or(Refusal::Malformed(SIGNATURE_HEADER))?;
        let body_sha256 = unhex(body_hex).filter(|s| s.len() == 32).ok_or(Refusal::Malformed(BODY_HEADER))?;
        let skew_ms = time_ms as i64 - now_ms.min(i64::MAX as u64) as i64;
        if skew_ms.unsigned_abs() > self.window_ms {
            return Err(Refusal::Stale { skew_ms });
        }
        let mut m = self.key.mac();
        m.update(request_text(&self.camera, method, path, &hex(&body_sha256), time_ms, nonce).as_bytes());
        m.verify_slice(&sig).map_err(|_| Refusal::BadSignature)?;
        // Only authentic requests reach the nonce store, so a stranger cannot fill it.
        let mut seen = self.seen.lock().unwrap_or_else(|p| p.into_inner());
        let horizon = now_ms.saturating_sub(self.window_ms);
        seen.retain(|_, t| *t + self.window_ms >= horizon);
        if seen.insert(nonce.to_ascii_lowercase(), time_ms).is_some() {
            return Err(Refusal::Replayed);
        }
        Ok(Authentic { nonce: nonce.to_string(), body_sha256 })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hmac_sha256_matches_rfc_4231_case_2() {
        // RFC 4231 test case 2: key "Jefe", data "what do ya want for nothing?". The key is
        // shorter than a rig key may be, so go through the MAC directly.
        let mut m = HmacSha256::new_from_slice(b"Jefe").unwrap();
        m.update(b"what do ya want for nothing?");
        assert_eq!(
            hex(&m.finalize().into_bytes()),
            "5bdcc146bf60754e6a042426089575c75a003f089d2739839dec58b964ec3843"
        );
        // FIPS 180-2 example: SHA-256("abc").
        assert_eq!(sha256_hex(b"abc"), "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad");
        assert_eq!(unhex(&hex(&[0, 1, 0xfe, 0xff])).unwrap(), vec![0, 1, 0xfe, 0xff]);
        assert!(unhex("abc").is_none() && unhex("zz").is_none());
    }

    fn presented<'a>(time: &'a str, s: &'a Signed) -> Presented<'a> {
        Presented {
            time: Some(time),
            nonce: Some(&s.nonce),
            signature: Some(&s.signature),
            body_sha256: Some(&s.body_sha256),
        }
    }

    #[test]
    fn verifier_accepts_once_and_refuses_the_rest() {
        let key = Key::from_bytes(&[7u8; 32]).unwrap();
        let v = Verifier::new(key.clone(), 1000, "cam0");
        let s =
            sign_request(&key, "cam0", "POST", "/v1/ack", b"{}", 5000, "0123456789abcdef0123456789abcdef");
        assert_eq!(v.verify("POST", "/v1/ack", b"{}", presented("5000", &s), 5200).unwrap(), s.nonce);
        assert_eq!(v.verify("POST", "/v1/ack", b"{}", presented("5000", &s), 5300), Err(Refusal::Replayed));
        let s2 =
            sign_request(&key, "cam0", "POST", "/v1/ack", b"{}", 5000, "11112222333344445555666677778888");
        let check = |body: &[u8], path: &str, time: &str, now: u64| {
            v.verify("POST", path, body, presented(time, &s2), now)
        };
        assert_eq!(check(b"{}", "/v1/capture", "5000", 5000), Err(Refusal::BadSignature));
        assert_eq!(check(b"{}", "/v1/ack", "5001", 5000), Err(Refusal::BadSignature));
        assert_eq!(check(b"{}", "/v1/ack", "5000", 7000), Err(Refusal::Stale { skew_ms: -2000 }));
        assert_eq!(check(b"{}", "/v1/ack", "soon", 5000), Err(Refusal::Malformed(TIME_HEADER)));
        let wrong = sign_request(
            &Key::from_bytes(&[8u8; 32]).unwrap(),
            "cam0",
            "POST",
            "/v1/ack",
            b"{}",
            5000,
            &s2.nonce,
        );
        assert_eq!(
            v.verify("POST", "/v1/ack", b"{}", presented("5000", &wrong), 5000),
            Err(Refusal::BadSignature)
        );
        assert_eq!(v.verify("GET", "/", b"", Presented::default(), 5000), Err(Refusal::Missing(TIME_HEADER)));
        // The refusals above did not burn the nonce: the genuine request still passes once.
        assert_eq!(check(b"{}", "/v1/ack", "5000", 5000).unwrap(), s2.nonce);
        // Signed headers with another body: the signature holds, the body check does not.
        let s3 =
            sign_request(&key, "cam0", "POST", "/v1/ack", b"{}", 5000, "99990000999900009999000099990000");
        let a = v.verify_headers("POST", "/v1/ack", presented("5000", &s3), 5000).unwrap();
        assert_eq!(a.check_body(b"{\"x\":1}"), Err(Refusal::BodyMismatch));
        assert_eq!(a.check_body(b"{}"), Ok(()));
        let no_body_hash = Presented { body_sha256: None, ..presented("5000", &s3) };
        assert_eq!(
            v.verify_headers("POST", "/v1/ack", no_body_hash, 5000),
            Err(Refusal::Missing(BODY_HEADER))
        );
        // A time of more than 13 digits is malformed, never an overflow.
        assert_eq!(
            check(b"{}", "/v1/ack", "99999999999999999999", 5000),
            Err(Refusal::Malformed(TIME_HEADER))
        );
        assert!(!format!("{key:?}").contains("0707"));
        let r = sign_response(&key, 200, &s.nonce, b"body");
        assert!(verify_response(&key, 200, &s.nonce, b"body", &r));
        assert!(!verify_response(&key, 200, &s2.nonce, b"body", &r));
        assert!(!verify_response(&key, 500, &s.nonce, b"body", &r));
    }

    #[test]
    fn key_files_hex_or_raw_and_too_short_refused() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("rig.key");
        let k = Key::generate().unwrap();
        k.write_new(&p).unwrap();
        assert!(k.write_new(&p).is_err(), "an existing key file is never overwritten");
        let back = Key::load(&p).unwrap();
        assert_eq!(back.0, k.0);
        std::fs::write(&p, "short\n").unwrap();
        let e = Key::load(&p).unwrap_err().to_string();
        assert!(e.contains("rig.key") && e.contains("at least 16"), "{e}");
    }
}
