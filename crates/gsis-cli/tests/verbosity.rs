//! `-q` and `-v` mean the same on every command: `-q` prints nothing but errors and a
//! command's results, `-v` adds each step's wall time; the steps that run long report their
//! progress (docs/dataset.md section 7). stderr is a pipe here, so progress shows as log lines.

use std::path::Path;
use std::process::{Command, Output};

#[path = "common/small_scene.rs"]
mod small_scene;
use small_scene::SMALL;

fn gsis(args: &[&str]) -> Output {
    let o = Command::new(env!("CARGO_BIN_EXE_gsis")).args(args).output().unwrap();
    assert!(o.status.success(), "gsis {args:?}: {}", String::from_utf8_lossy(&o.stderr));
    o
}

fn text(b: &[u8]) -> String {
    String::from_utf8(b.to_vec()).unwrap()
}

fn p(path: &Path) -> &str {
    path.to_str().unwrap()
}

/// `stage: X s` lines of stderr.
fn timed(stderr: &str, stage: &str) -> usize {
    let head = format!("{stage}: ");
    stderr
        .lines()
        .filter(|l| {
            l.strip_prefix(&head).and_then(|r| r.strip_suffix(" s")).is_some_and(|x| x.parse::<f64>().is_ok())
        })
        .count()
}

#[test]
fn quiet_and_verbose_mean_the_same_on_every_command() {
    let dir = tempfile::tempdir().unwrap();
    let scene = dir.path().join("small.toml");
    std::fs::write(&scene, SMALL).unwrap();

    // simulate: the rendering reports one step a camera and the truth one a slice.
    let ds = dir.path().join("ds");
    let o = gsis(&["simulate", p(&scene), "--out", p(&ds)]);
    let err = text(&o.stderr);
    assert!(err.contains("] simulate: cameras (2 steps)"), "{err}");
    assert!(err.contains("] simulate: truth (5 steps)"), "{err}");
    assert_eq!(timed(&err, "simulate: cameras"), 1, "{err}");
    assert!(text(&o.stdout).starts_with(&format!(
        "wrote {} (small-two-cameras: 2 cameras, 1 frame(s), 160×120 px)",
        ds.display()
    )));
    // run: -v adds the options and each stage's wall time on stderr; stdout keeps the results.
    let out = dir.path().join("out");
    let o = gsis(&["run", p(&ds), "--out", p(&out), "-v"]);
    let (stdout, err) = (text(&o.stdout), text(&o.stderr));
    assert!(stdout.starts_with("grid: ") && !stdout.contains("options used"), "{stdout}");
    assert!(err.contains("options used: {"), "{err}");
    for stage in ["flow", "tomo", "total"] {
        assert!(
            err.lines().any(|l| l.starts_with(&format!("{stage}: ")) && l.ends_with(" s CPU)")),
            "{stage}: {err}"
        );
    }
    let o = gsis(&["run", p(&ds), "--out", p(&out), "-q"]);
    assert!(o.stderr.is_empty() && o.stdout.is_empty(), "{}{}", text(&o.stdout), text(&o.stderr));
    let quiet = dir.path().join("ds-quiet");
    let o = gsis(&["simulate", p(&scene), "--out", p(&quiet), "-q"]);
    assert!(o.stderr.is_empty() && o.stdout.is_empty(), "{}{}", text(&o.stdout), text(&o.stderr));
    assert!(quiet.join("left/frame_0001.png").is_file());

    let (reference, frame) = (ds.join("left/reference.png"), ds.join("left/frame_0001.png"));
    let w = dir.path().join("w.npy");
    let flow = |extra: &[&str]| {
        let mut a = vec!["flow", p(&reference), p(&frame), "--out", p(&w)];
        a.extend_from_slice(extra);
        gsis(&a)
    };
    // A 160×120 pair takes well under a second: by default flow prints nothing.
    let o = flow(&[]);
    assert!(o.stderr.is_empty() && o.stdout.is_empty(), "{}", text(&o.stderr));
    let o = flow(&["-v"]);
    let err = text(&o.stderr);
    assert_eq!(timed(&err, "flow: displacement"), 1, "{err}");
    assert!(err.contains("] flow: displacement\n"), "-v marks the start in a log: {err}");
    // The options as summary.json writes them (JSON), not as Rust prints its values.
    assert!(err.contains("options used: {") && err.contains("\"method\": \"farneback\""), "{err}");
    assert!(err.contains("\"winsize\": 31") && !err.contains("Params {"), "{err}");
    let o = flow(&["--quiet"]);
    assert!(o.stderr.is_empty() && o.stdout.is_empty(), "{}", text(&o.stderr));

    let rho = dir.path().join("rho.npy");
    let rig = ds.join("rig.toml");
    let integrate = |flag: &str| {
        gsis(&["integrate", p(&w), "--rig", p(&rig), "--camera", "left", "--out", p(&rho), flag])
    };
    let err = text(&integrate("--verbose").stderr);
    assert_eq!(timed(&err, "integrate: Poisson solve"), 1, "{err}");
    let o = integrate("-q");
    assert!(o.stderr.is_empty() && o.stdout.is_empty(), "{}", text(&o.stderr));

    // tomo on two rows of the line integral (the two cameras' views of one slice).
    let r = gsis::io::npy::read_npy(&rho).unwrap().into_dimensionality::<ndarray::Ix2>().unwrap();
    let sino = ndarray::stack(ndarray::Axis(0), &[r.row(60), r.row(60)]).unwrap();
    let sino_path = dir.path().join("sino.npy");
    gsis::io::npy::write_npy(&sino_path, &sino).unwrap();
    let slice = dir.path().join("slice.npy");
    let tomo = |flag: &str| {
        gsis(&[
            "tomo",
            p(&sino_path),
            "--angles-deg",
            "45,135",
            "--pixel-mm",
            "0.5",
            "--out",
            p(&slice),
            "--method",
            "sart",
            flag,
        ])
    };
    let err = text(&tomo("-v").stderr);
    assert_eq!(timed(&err, "tomo sart"), 1, "{err}");
    assert!(err.contains("tomo sart: 2 angles, 160 bins of 0.5 mm, 160×160 voxels of 0.5000 mm"), "{err}");
    let o = tomo("-q");
    assert!(o.stderr.is_empty() && o.stdout.is_empty(), "{}", text(&o.stderr));

    // import-displacement: its one line says what was read; -q drops it.
    let piv = dir.path().join("vectors.txt");
    let mut rows = String::new();
    for y in [10, 20, 30] {
        for x in [10, 20, 30, 40] {
            rows.push_str(&format!("{x} {y} 0.5 -0.25\n"));
        }
    }
    std::fs::write(&piv, rows).unwrap();
    let imported = dir.path().join("imported.npy");
    let import = |flag: &str| {
        let mut a = vec!["import-displacement", p(&piv), "--source", "openpiv", "--shape", "40x50", "--out"];
        a.push(p(&imported));
        if !flag.is_empty() {
            a.push(flag);
        }
        gsis(&a)
    };
    let err = text(&import("").stderr);
    assert!(err.contains("4×3 vectors") && err.contains("-> 40×50 px"), "{err}");
    let o = import("-q");
    assert!(o.stderr.is_empty() && o.stdout.is_empty(), "{}", text(&o.stderr));
}
