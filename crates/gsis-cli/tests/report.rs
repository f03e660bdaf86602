//! The report (`index.html`) in a real browser: headless Chromium loads the report of a run
//! of the example dataset and of a stream, and the test checks that the page logs no console
//! message (the page's own script logs every picture that fails to load, so a failed request
//! is one), that every link and picture resolves to a file of the output and every output
//! file is linked, that no external resource is asked for, and that every number shown equals
//! summary.json's at the JSON pointer the page names for it. The screenshots are kept in
//! `target/test-artefacts/` for a person to look at.
//!
//! Chromium is found as `$GSIS_CHROMIUM`, else `chromium`, `chromium-browser` or
//! `google-chrome` on PATH. Without one the test is skipped with a message, unless
//! `GSIS_TEST_BROWSER` is set (as `.ci/run` does): then it fails.

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

#[path = "common/schema.rs"]
mod schema;

/// summary.json in `out` checked against docs/summary.schema.json (without a browser too).
fn assert_summary_valid(out: &Path) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../docs/summary.schema.json");
    let schema: serde_json::Value = serde_json::from_slice(&std::fs::read(&root).unwrap()).unwrap();
    let summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap();
    let errors = schema::validate(&schema, &summary);
    assert!(errors.is_empty(), "summary.json breaks docs/summary.schema.json:\n{}", errors.join("\n"));
}

fn gsis() -> Command {
    Command::new(env!("CARGO_BIN_EXE_gsis"))
}

fn example() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/lab-pipe-independent")
}

/// Where the screenshots are kept: `target/test-artefacts/` of the workspace (or of
/// `$CARGO_TARGET_DIR`).
fn artefacts() -> PathBuf {
    let target = std::env::var_os("CARGO_TARGET_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../../target"));
    let dir = target.join("test-artefacts");
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn chromium() -> Option<PathBuf> {
    if let Some(p) = std::env::var_os("GSIS_CHROMIUM") {
        return Some(PathBuf::from(p));
    }
    let path = std::env::var_os("PATH")?;
    for dir in std::env::split_paths(&path) {
        for name in ["chromium", "chromium-browser", "google-chrome"] {
            let p = dir.join(name);
            if p.is_file() {
                return Some(p);
            }
        }
    }
    None
}

/// The browser, or `None` (skip) when there is none and `GSIS_TEST_BROWSER` is not set.
fn browser_or_skip() -> Option<PathBuf> {
    match chromium() {
        Some(p) => Some(p),
        None if std::env::var_os("GSIS_TEST_BROWSER").is_some() => {
            panic!("GSIS_TEST_BROWSER is set but no chromium was found (set GSIS_CHROMIUM or install Debian's chromium)")
        }
        None => {
            eprintln!(
                "SKIPPED: the report's browser test needs Chromium (Debian: apt-get install chromium, or set \
                 GSIS_CHROMIUM); set GSIS_TEST_BROWSER=1 to make its absence a failure"
            );
            None
        }
    }
}

/// A writable copy of the example's rig and images, with `frames` frames (copies of the
/// first under the next names).
fn copy_example(tmp: &Path, frames: usize) -> PathBuf {
    let ds = tmp.join("ds");
    std::fs::create_dir_all(&ds).unwrap();
    std::fs::copy(example().join("rig.toml"), ds.join("rig.toml")).unwrap();
    for k in 0..6 {
        let cam = format!("cam{k}");
        std::fs::create_dir_all(ds.join(&cam)).unwrap();
        std::fs::copy(example().join(&cam).join("reference.png"), ds.join(&cam).join("reference.png"))
            .unwrap();
        for f in 1..=frames {
            std::fs::copy(
                example().join(&cam).join("frame_0001.png"),
                ds.join(&cam).join(format!("frame_{f:04}.png")),
            )
            .unwrap();
        }
    }
    ds
}

/// Runs chromium headless on `page` with `args`, killed after two minutes.
fn headless(browser: &Path, profile: &Path, page: &Path, args: &[String]) -> Output {
    let url = format!("file://{}", page.display());
    let mut child = Command::new(browser)
        .args(["--headless", "--no-sandbox", "--disable-gpu", "--no-first-run", "--hide-scrollbars"])
        .args(["--enable-logging=stderr", "--v=0", "--allow-file-access-from-files"])
        .arg(format!("--user-data-dir={}", profile.display()))
        .args(args)
        .arg(&url)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("starting chromium");
    let t0 = Instant::now();
    loop {
        if child.try_wait().unwrap().is_some() {
            break;
        }
        if t0.elapsed() > Duration::from_secs(120) {
            child.kill().ok();
            panic!("chromium did not finish within 120 s on {url}");
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    child.wait_with_output().unwrap()
}

/// The console messages chromium logged (`INFO:CONSOLE...` lines of its stderr).
fn console_lines(stderr: &[u8]) -> Vec<String> {
    String::from_utf8_lossy(stderr).lines().filter(|l| l.contains(":CONSOLE")).map(str::to_string).collect()
}

/// Every value of attribute `attr` (double-quoted) in `dom`.
fn attribute_values(dom: &str, attr: &str) -> Vec<String> {
    let needle = format!(" {attr}=\"");
    let mut out = Vec::new();
    let mut rest = dom;
    while let Some(i) = rest.find(&needle) {
        rest = &rest[i + needle.len()..];
        let end = rest.find('"').unwrap();
        out.push(unescape(&rest[..end]));
        rest = &rest[end..];
    }
    out
}

fn unescape(s: &str) -> String {
    s.replace("&quot;", "\"")
        .replace("&#39;", "'")
        .replace("&lt;", "<")
        .replace("&gt;", ">")
        .replace("&amp;", "&")
}

fn percent_decode(s: &str) -> String {
    let b = s.as_bytes();
    let mut out = Vec::new();
    let mut i = 0;
    while i < b.len() {
        if b[i] == b'%' && i + 2 < b.len() {
            out.push(u8::from_str_radix(&s[i + 1..i + 3], 16).unwrap());
            i += 3;
        } else {
            out.push(b[i]);
            i += 1;
        }
    }
    String::from_utf8(out).unwrap()
}

/// `(pointer, data-value, shown text)` of every number the page shows.
fn numbers(dom: &str) -> Vec<(String, String, String)> {
    let mut out = Vec::new();
    let mut rest = dom;
    let open = "<span class=\"num\" data-key=\"";
    while let Some(i) = rest.find(open) {
        rest = &rest[i + open.len()..];
        let k_end = rest.find('"').unwrap();
        let key = unescape(&rest[..k_end]);
        rest = &rest[k_end..];
        let v0 = rest.find("data-value=\"").unwrap() + "data-value=\"".len();
        rest = &rest[v0..];
        let v_end = rest.find('"').unwrap();
        let value = rest[..v_end].to_string();
        let t0 = rest.find('>').unwrap() + 1;
        rest = &rest[t0..];
        let t_end = rest.find("</span>").unwrap();
        out.push((key, value, rest[..t_end].to_string()));
        rest = &rest[t_end..];
    }
    out
}

/// Every file below `dir` that is not hidden, relative, `/`-separated.
fn output_files(dir: &Path, rel: &str, out: &mut Vec<String>) {
    for e in std::fs::read_dir(dir.join(rel)).unwrap() {
        let e = e.unwrap();
        let name = e.file_name().to_string_lossy().into_owned();
        if name.starts_with('.') {
            continue;
        }
        let r = if rel.is_empty() { name } else { format!("{rel}/{name}") };
        if e.file_type().unwrap().is_dir() {
            output_files(dir, &r, out);
        } else {
            out.push(r);
        }
    }
}

/// Loads `out/index.html`, checks it as the module says and keeps a screenshot named `shot`;
/// returns the DOM after the page's script ran.
fn check_report(browser: &Path, out: &Path, shot: &str) -> String {
    let tmp = tempfile::tempdir().unwrap();
    let page = out.join("index.html");
    let dom_run = headless(browser, &tmp.path().join("p1"), &page, &["--dump-dom".into()]);
    assert!(dom_run.status.success(), "chromium failed: {}", String::from_utf8_lossy(&dom_run.stderr));
    let dom = String::from_utf8(dom_run.stdout).unwrap();
    assert!(dom.contains("<h1>gsis: "), "the page did not render: {}", &dom[..dom.len().min(400)]);
    let console = console_lines(&dom_run.stderr);
    assert!(console.is_empty(), "console messages: {console:#?}");

    // Every link and picture resolves to a file of the output, none is external.
    let mut linked = Vec::new();
    for url in attribute_values(&dom, "href").into_iter().chain(attribute_values(&dom, "src")) {
        assert!(
            !url.contains("://") && !url.starts_with("//") && !url.starts_with('/'),
            "external or absolute resource {url}"
        );
        let rel = percent_decode(url.split('#').next().unwrap());
        if rel.is_empty() {
            continue;
        }
        assert!(out.join(&rel).is_file(), "link {url} does not resolve to a file in {}", out.display());
        linked.push(rel);
    }
    let mut files = Vec::new();
    output_files(out, "", &mut files);
    for f in &files {
        assert!(f == "index.html" || linked.contains(f), "{f} is not linked from index.html");
    }

    // Every number shown is summary.json's at the pointer it names, rounded as shown.
    let summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap();
    let shown = numbers(&dom);
    assert!(shown.len() > 50, "only {} numbers shown", shown.len());
    for (key, value, text) in &shown {
        let truth = summary
            .pointer(key)
            .and_then(|v| v.as_f64())
            .unwrap_or_else(|| panic!("{key} is not in summary.json"));
        let v: f64 = value.parse().unwrap();
        // serde_json's default float parser is exact only to within an ulp or so.
        assert!(
            (v - truth).abs() <= 4.0 * f64::EPSILON * truth.abs(),
            "{key}: data-value {value} but summary.json has {truth}"
        );
        let t: f64 =
            text.replace('\u{2212}', "-").parse().unwrap_or_else(|_| panic!("{key}: `{text}` is no number"));
        // Half a unit of the last digit shown.
        let mantissa = text.split(['e', 'E']).next().unwrap();
        let decimals = mantissa.split('.').nth(1).map(str::len).unwrap_or(0) as i32;
        let exp: i32 =
            text.replace('\u{2212}', "-").split(['e', 'E']).nth(1).map(|e| e.parse().unwrap()).unwrap_or(0);
        let half_ulp = 0.5 * 10f64.powi(exp - decimals);
        assert!(
            (t - truth).abs() <= half_ulp * (1.0 + 1e-9),
            "{key}: shown {text}, summary.json has {truth}"
        );
        assert!(!text.contains('-'), "{key}: `{text}` has a hyphen for a minus sign");
    }
    // Each frame's key figures are among them.
    for (i, f) in summary["frames"].as_array().unwrap().iter().enumerate() {
        assert!(shown.iter().any(|(k, ..)| *k == format!("/frames/{i}/peak_delta_density_kg_m3")));
        for j in 0..f["beams"].as_array().unwrap().len() {
            for key in ["path_length_mm", "column_density_kg_m2", "entry_mm/0", "exit_mm/2"] {
                let p = format!("/frames/{i}/beams/{j}/{key}");
                assert!(shown.iter().any(|(k, ..)| *k == p), "{p} is not shown");
            }
        }
        for k in 0..f["cameras"].as_array().unwrap().len() {
            let p = format!("/frames/{i}/cameras/{k}/background_residual_px");
            assert!(shown.iter().any(|(key, ..)| *key == p), "{p} is not shown");
        }
    }

    let png = artefacts().join(shot);
    let shot_run = headless(
        browser,
        &tmp.path().join("p2"),
        &page,
        &[format!("--screenshot={}", png.display()), "--window-size=1280,2600".into()],
    );
    assert!(shot_run.status.success(), "screenshot failed: {}", String::from_utf8_lossy(&shot_run.stderr));
    let console = console_lines(&shot_run.stderr);
    assert!(console.is_empty(), "console messages: {console:#?}");
    let bytes = std::fs::read(&png).unwrap();
    assert!(bytes.starts_with(b"\x89PNG") && bytes.len() > 10_000, "no screenshot at {}", png.display());
    eprintln!("screenshot of {} kept as {}", page.display(), png.display());
    dom
}

#[test]
fn report_of_a_run_in_a_browser() {
    let tmp = tempfile::tempdir().unwrap();
    let ds = copy_example(tmp.path(), 1);
    let out = tmp.path().join("out");
    let o =
        gsis().arg("run").arg(&ds).arg("--out").arg(&out).args(["--quiet", "--intervals"]).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_summary_valid(&out);
    let Some(browser) = browser_or_skip() else { return };
    let dom = check_report(&browser, &out, "report-run.png");
    // The title is the dataset's name, not its path; one frame has no selector.
    assert!(dom.contains("<title>gsis: ds</title>"), "title");
    assert!(!dom.contains("id=\"frame-select\""));
    assert!(dom.contains("frame_0001/profile.svg"), "the diameter and centre plot");
    assert!(dom.contains("path_length_ci95_mm/0"), "the intervals are shown");
}

#[test]
fn report_of_a_stream_in_a_browser() {
    let tmp = tempfile::tempdir().unwrap();
    let ds = copy_example(tmp.path(), 2);
    let out = tmp.path().join("out");
    let o = gsis()
        .arg("run")
        .arg(&ds)
        .arg("--out")
        .arg(&out)
        .args(["--quiet", "--stream", "--figure-format", "both"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_summary_valid(&out);
    let Some(browser) = browser_or_skip() else { return };
    let dom = check_report(&browser, &out, "report-stream.png");
    assert!(dom.contains("id=\"frame-select\""), "a stream's report has a frame selector");
    assert!(out.join("path_length.svg").is_file() && out.join("path_length.png").is_file());
    // The selector's script ran: one frame shown, the other hidden.
    let sections: Vec<&str> =
        dom.split("<section class=\"frame\"").skip(1).map(|s| &s[..s.find('>').unwrap()]).collect();
    assert_eq!(sections.len(), 2, "{sections:?}");
    assert_eq!(sections.iter().filter(|s| s.contains("hidden")).count(), 1, "{sections:?}");
}
