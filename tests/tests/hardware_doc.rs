//! docs/HARDWARE.md, the owner's path from the box to a first trot, stays true to the program:
//! every `slimdog` command in its shell blocks names a subcommand that exists and only options
//! that subcommand's `--help` lists; and the commands that need no robot (checking the
//! description, the link budget) run as written against the shipped description.

#![allow(clippy::unwrap_used)] // test helpers panic on failure by design

use std::path::Path;
use std::process::Command;

/// The `slimdog ...` command lines of the document's ```sh blocks, as words.
fn commands(doc: &str) -> Vec<Vec<String>> {
    let mut out = Vec::new();
    let mut in_sh = false;
    for line in doc.lines() {
        let t = line.trim();
        if t.starts_with("```") {
            in_sh = t == "```sh";
            continue;
        }
        if in_sh && let Some(rest) = t.strip_prefix("./target/release/slimdog ") {
            let words: Vec<String> = rest
                .split('#')
                .next()
                .unwrap_or_default()
                .split_whitespace()
                .map(String::from)
                .collect();
            out.push(words);
        }
    }
    out
}

fn doc() -> String {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../docs/HARDWARE.md");
    std::fs::read_to_string(&path).unwrap()
}

#[test]
fn every_command_of_the_hardware_guide_exists_with_the_options_it_shows() {
    let doc = doc();
    let cmds = commands(&doc);
    // check, link-budget, firmware flash, drive, run.
    assert!(cmds.len() >= 5, "{cmds:?}");
    let slimdog = slimdog_tests::bin("slimdog");
    for words in &cmds {
        // The subcommand path: the words before the first option or argument that is not a
        // subcommand (`firmware flash`).
        let mut path: Vec<&str> = vec![words[0].as_str()];
        if words[0] == "firmware" {
            path.push(words[1].as_str());
        }
        let help = Command::new(&slimdog)
            .args(&path)
            .arg("--help")
            .output()
            .unwrap();
        assert!(help.status.success(), "slimdog {path:?} --help failed");
        let text = String::from_utf8_lossy(&help.stdout);
        for w in words.iter().filter(|w| w.starts_with("--")) {
            assert!(
                text.contains(&format!("{w} ")) || text.contains(&format!("{w}\n")),
                "docs/HARDWARE.md: `slimdog {}` uses {w}, which `slimdog {} --help` does not list:\n{text}",
                words.join(" "),
                path.join(" ")
            );
        }
    }
}

#[test]
fn the_guides_checks_run_as_written_against_the_shipped_description() {
    let doc = doc();
    let slimdog = slimdog_tests::bin("slimdog");
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let mut ran = 0;
    for words in commands(&doc) {
        if !matches!(words[0].as_str(), "check" | "link-budget") {
            continue;
        }
        // The owner's copy of the description is the shipped one, unchanged.
        let args: Vec<String> = words
            .iter()
            .map(|w| {
                if w == "my-slimdog.toml" {
                    "config/slimdog.toml".to_string()
                } else {
                    w.clone()
                }
            })
            .collect();
        let out = Command::new(&slimdog)
            .args(&args)
            .current_dir(&root)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "slimdog {}: {}",
            args.join(" "),
            String::from_utf8_lossy(&out.stderr)
        );
        ran += 1;
    }
    assert_eq!(ran, 2, "check and link-budget");
}
