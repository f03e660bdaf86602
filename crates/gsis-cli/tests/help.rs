//! The command line's help: the top-level description names every command, and every command
//! takes the same `-q/--quiet` and `-v/--verbose`.

use std::process::Command;

fn help(args: &[&str]) -> String {
    let o = Command::new(env!("CARGO_BIN_EXE_gsis")).args(args).arg("--help").output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    String::from_utf8(o.stdout).unwrap()
}

/// The commands of `gsis --help`'s "Commands:" list (but `help`).
fn commands() -> Vec<String> {
    let top = help(&[]);
    let list = top.split("\nCommands:\n").nth(1).unwrap().split("Options:").next().unwrap().to_string();
    let names: Vec<String> = list
        .lines()
        .filter(|l| l.starts_with("  ") && !l.starts_with("    "))
        .filter_map(|l| l.split_whitespace().next().map(str::to_string))
        .filter(|n| n != "help")
        .collect();
    assert!(names.len() >= 12, "{names:?}");
    names
}

#[test]
fn about_names_every_command() {
    let top = help(&[]);
    let about = top.split("\n\n").next().unwrap().replace('\n', " ");
    for c in commands() {
        assert!(about.contains(&c), "the top-level about does not name `{c}`: {about}");
    }
}

#[test]
fn every_command_takes_quiet_and_verbose() {
    for c in commands() {
        let h = help(&[&c]);
        assert!(h.contains("-q, --quiet") && h.contains("-v, --verbose"), "gsis {c} lacks -q/-v:\n{h}");
    }
}

#[test]
fn defaults_are_stated_one_way() {
    // Each option's text: "(default X)" in the prose, never clap's "[default: X]" beside it.
    for c in commands() {
        let h = help(&[&c]);
        for opt in h.split("\n  -").skip(1) {
            let text = opt.split_whitespace().collect::<Vec<_>>().join(" ");
            let prose = text.contains("(default") || text.contains("default)") || text.contains("default:");
            let clap = text.contains("[default:");
            assert!(
                !(clap && text.matches("default").count() > 1 && prose),
                "gsis {c}: the default twice: {text}"
            );
        }
    }
}
