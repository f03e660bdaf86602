//! The wire protocol between `gsis capture` and a camera node: one text line per request and
//! reply, then the image bytes, with a length and a checksum so a torn transfer is never taken
//! for a frame.
//!
//! ```text
//! client → node:  GSIS1 CAPTURE <name> <fire_at_unix_ms>\n     (or GSIS1 PING\n)
//! node → client:  GSIS1 OK <bytes> <fnv1a64 hex>\n<bytes of the encoded image>
//!            or:  GSIS1 ERR <message>\n
//! ```

use std::io::{BufRead, Write};

/// First word of every line, with the protocol version.
pub const MAGIC: &str = "GSIS1";
/// Largest image a node may send (a 16-bit 4056×3040 frame is ~25 MB; leave room).
pub const MAX_IMAGE_BYTES: u64 = 256 << 20;

/// 64-bit FNV-1a of `bytes` (Fowler–Noll–Vo; enough to catch torn or mixed transfers, not an
/// integrity guarantee against an adversary).
pub fn fnv1a64(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= b as u64;
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h
}

/// A request to a node.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Request {
    /// Is the node alive?
    Ping,
    /// Take (or fetch) the frame `name`, exposing at `fire_at_unix_ms` (so that every node of
    /// the ring fires together); `reference` names the background frame.
    Capture {
        /// Frame name (file stem), e.g. `frame_0003` or `reference`.
        name: String,
        /// Wall-clock time to fire, ms since the Unix epoch.
        fire_at_unix_ms: u64,
    },
}

/// A frame name is a safe file stem: letters, digits, `_`, `-`, 1..64 characters.
pub fn valid_name(name: &str) -> bool {
    !name.is_empty()
        && name.len() <= 64
        && name.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-')
}

impl Request {
    /// The request's line, with its newline.
    pub fn line(&self) -> String {
        match self {
            Request::Ping => format!("{MAGIC} PING\n"),
            Request::Capture { name, fire_at_unix_ms } => {
                format!("{MAGIC} CAPTURE {name} {fire_at_unix_ms}\n")
            }
        }
    }

    /// Parses a request line; the error says what is wrong with it.
    pub fn parse(line: &str) -> Result<Self, String> {
        let parts: Vec<&str> = line.split_whitespace().collect();
        match parts.as_slice() {
            [MAGIC, "PING"] => Ok(Request::Ping),
            [MAGIC, "CAPTURE", name, at] => {
                if !valid_name(name) {
                    return Err(format!("invalid frame name `{name}`"));
                }
                let fire_at_unix_ms = at.parse().map_err(|_| format!("invalid fire time `{at}`"))?;
                Ok(Request::Capture { name: name.to_string(), fire_at_unix_ms })
            }
            [m, ..] if *m != MAGIC => Err(format!("not a gsis request (expected {MAGIC}, got `{m}`)")),
            _ => Err(format!("malformed request `{}`", line.trim())),
        }
    }
}

/// Writes an OK reply with `image`.
pub fn write_ok(w: &mut impl Write, image: &[u8]) -> std::io::Result<()> {
    writeln!(w, "{MAGIC} OK {} {:016x}", image.len(), fnv1a64(image))?;
    w.write_all(image)?;
    w.flush()
}

/// Writes an error reply (one line; newlines in `message` are flattened).
pub fn write_err(w: &mut impl Write, message: &str) -> std::io::Result<()> {
    writeln!(w, "{MAGIC} ERR {}", message.replace(['\n', '\r'], " "))?;
    w.flush()
}

/// Reads a reply: the image bytes, checked against the announced length and checksum.
pub fn read_reply(r: &mut impl BufRead) -> Result<Vec<u8>, String> {
    let mut line = String::new();
    r.read_line(&mut line).map_err(|e| format!("reading the reply: {e}"))?;
    if line.is_empty() {
        return Err("the node closed the connection without replying".into());
    }
    let parts: Vec<&str> = line.split_whitespace().collect();
    match parts.as_slice() {
        [MAGIC, "OK", len, sum] => {
            let len: u64 = len.parse().map_err(|_| format!("malformed length in `{}`", line.trim()))?;
            if len > MAX_IMAGE_BYTES {
                return Err(format!(
                    "the node announces {len} bytes, more than the {MAX_IMAGE_BYTES} allowed"
                ));
            }
            let sum = u64::from_str_radix(sum, 16)
                .map_err(|_| format!("malformed checksum in `{}`", line.trim()))?;
            let mut buf = vec![0u8; len as usize];
            r.read_exact(&mut buf)
                .map_err(|e| format!("transfer ended early ({e}); {len} bytes were announced"))?;
            let got = fnv1a64(&buf);
            if got != sum {
                return Err(format!("checksum mismatch: announced {sum:016x}, received {got:016x}"));
            }
            Ok(buf)
        }
        [MAGIC, "ERR", ..] => {
            Err(format!("the node reports: {}", line.trim_start_matches(MAGIC).trim_start()[3..].trim()))
        }
        _ => Err(format!("not a gsis reply: `{}`", line.trim())),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fnv_matches_published_vectors() {
        // FNV-1a 64 test vectors (Fowler, Noll, Vo reference code).
        assert_eq!(fnv1a64(b""), 0xcbf2_9ce4_8422_2325);
        assert_eq!(fnv1a64(b"a"), 0xaf63_dc4c_8601_ec8c);
        assert_eq!(fnv1a64(b"foobar"), 0x8594_4171_f739_67e8);
    }

    #[test]
    fn request_round_trip_and_rejections() {
        let r = Request::Capture { name: "frame_0007".into(), fire_at_unix_ms: 123 };
        assert_eq!(Request::parse(&r.line()).unwrap(), r);
        assert_eq!(Request::parse(&Request::Ping.line()).unwrap(), Request::Ping);
        assert!(Request::parse("GSIS1 CAPTURE ../etc 1").unwrap_err().contains("invalid frame name"));
        assert!(Request::parse("HTTP/1.1 GET /").is_err());
        assert!(Request::parse("GSIS1 CAPTURE f x").is_err());
    }

    #[test]
    fn replies_detect_torn_and_corrupt_transfers() {
        let img = b"\x89PNG fake image bytes".to_vec();
        let mut ok = Vec::new();
        write_ok(&mut ok, &img).unwrap();
        assert_eq!(read_reply(&mut &ok[..]).unwrap(), img);
        let torn = &ok[..ok.len() - 3];
        assert!(read_reply(&mut &torn[..]).unwrap_err().contains("ended early"));
        let mut bad = ok.clone();
        *bad.last_mut().unwrap() ^= 1;
        assert!(read_reply(&mut &bad[..]).unwrap_err().contains("checksum"));
        let mut err = Vec::new();
        write_err(&mut err, "sensor\nbusy").unwrap();
        assert_eq!(read_reply(&mut &err[..]).unwrap_err(), "the node reports: sensor busy");
    }
}
