//! `index.html` of a run's output folder: the pictures inline and links to every file, so a
//! run can be looked at in a browser without ParaView.

use std::path::Path;

use crate::error::Result;

/// One entry of the index page.
#[derive(Debug, Clone, PartialEq)]
pub struct IndexEntry {
    /// Heading of the entry.
    pub title: String,
    /// Path of the file relative to the folder of `index.html` (forward slashes).
    pub file: String,
    /// A line of explanation under the heading (may be empty).
    pub caption: String,
}

/// Escapes text for HTML (also inside double-quoted attributes).
fn escape(s: &str) -> String {
    let mut o = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => o.push_str("&amp;"),
            '<' => o.push_str("&lt;"),
            '>' => o.push_str("&gt;"),
            '"' => o.push_str("&quot;"),
            '\'' => o.push_str("&#39;"),
            c => o.push(c),
        }
    }
    o
}

/// Percent-encodes what a relative URL cannot hold as is (spaces, `#`, `?`, `%`, non-ASCII).
fn href(path: &str) -> String {
    let mut o = String::new();
    for b in path.bytes() {
        if b.is_ascii_alphanumeric() || b"/-_.~".contains(&b) {
            o.push(b as char);
        } else {
            o.push_str(&format!("%{b:02X}"));
        }
    }
    o
}

/// Writes `out_dir/index.html`, titled `title`: `.png` entries shown inline, every entry
/// linked. Atomic.
pub fn write_index_html(out_dir: &Path, title: &str, entries: &[IndexEntry]) -> Result<()> {
    let mut s = String::new();
    s.push_str("<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n");
    s.push_str(&format!("<title>{}</title>\n", escape(title)));
    s.push_str(
        "<style>body{font-family:sans-serif;margin:2em;max-width:1100px}\
         figure{margin:1.5em 0}img{max-width:100%;border:1px solid #ccc}\
         figcaption{color:#444}</style>\n</head>\n<body>\n",
    );
    s.push_str(&format!("<h1>{}</h1>\n", escape(title)));
    let files: Vec<&IndexEntry> =
        entries.iter().filter(|e| !e.file.to_ascii_lowercase().ends_with(".png")).collect();
    if !files.is_empty() {
        s.push_str("<h2>Files</h2>\n<ul>\n");
        for e in &files {
            s.push_str(&format!("<li><a href=\"{}\">{}</a>", href(&e.file), escape(&e.title)));
            if !e.caption.is_empty() {
                s.push_str(&format!(" — {}", escape(&e.caption)));
            }
            s.push_str("</li>\n");
        }
        s.push_str("</ul>\n");
    }
    for e in entries.iter().filter(|e| e.file.to_ascii_lowercase().ends_with(".png")) {
        s.push_str(&format!(
            "<figure>\n<h2>{t}</h2>\n<a href=\"{h}\"><img src=\"{h}\" alt=\"{t}\"></a>\n",
            t = escape(&e.title),
            h = href(&e.file)
        ));
        if !e.caption.is_empty() {
            s.push_str(&format!("<figcaption>{}</figcaption>\n", escape(&e.caption)));
        }
        s.push_str("</figure>\n");
    }
    s.push_str(&format!("<p><small>gsis {}</small></p>\n</body>\n</html>\n", crate::VERSION));
    crate::io::atomic_write(&out_dir.join("index.html"), s.as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn escapes_and_links() {
        let dir = std::env::temp_dir().join(format!("gsis-html-{}", std::process::id()));
        let entries = vec![
            IndexEntry {
                title: "Δρ <section>".into(),
                file: "frame 1/slice.png".into(),
                caption: "a & b".into(),
            },
            IndexEntry {
                title: "Volume".into(),
                file: "frame_0001/density.vti".into(),
                caption: String::new(),
            },
        ];
        write_index_html(&dir, "Run \"x\"", &entries).unwrap();
        let s = std::fs::read_to_string(dir.join("index.html")).unwrap();
        assert!(s.contains("<title>Run &quot;x&quot;</title>"));
        assert!(s.contains("<img src=\"frame%201/slice.png\""));
        assert!(s.contains("Δρ &lt;section&gt;"));
        assert!(s.contains("a &amp; b"));
        assert!(s.contains("<a href=\"frame_0001/density.vti\">Volume</a>"));
        std::fs::remove_dir_all(&dir).ok();
    }
}
