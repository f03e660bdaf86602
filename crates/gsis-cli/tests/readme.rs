//! README.md's demo table is what `gsis demo` prints: the block after `<!-- demo-table -->`
//! equals the table of a fresh demo line for line (the simulation is seeded, so the figures
//! repeat; the timing line after the table is left out).

use std::process::Command;

#[test]
fn readme_demo_table_is_what_demo_prints() {
    let readme = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../../README.md")).unwrap();
    let block =
        readme.split("<!-- demo-table -->").nth(1).expect("README.md has a <!-- demo-table --> marker");
    let block = block.trim_start().strip_prefix("```\n").expect("a code block follows the marker");
    let documented: Vec<&str> = block[..block.find("```").unwrap()].lines().collect();

    let tmp = tempfile::tempdir().unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_gsis"))
        .args(["demo", "-q", "--out"])
        .arg(tmp.path().join("demo"))
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let stdout = String::from_utf8(out.stdout).unwrap();
    let printed: Vec<&str> = stdout
        .lines()
        .skip_while(|l| !l.starts_with("quantity"))
        .take_while(|l| !l.trim().is_empty())
        .collect();
    assert!(printed.len() >= 6, "no table in:\n{stdout}");
    assert_eq!(documented, printed, "README.md's demo table differs from what `gsis demo` prints now");
}
