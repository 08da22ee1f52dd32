//! docs/cli.md is every command's `--help`, generated from the command line's own definition: this
//! test rebuilds it from the binary and fails when the file differs (`REGENERATE=1 cargo test --test
//! cli_doc` writes it anew).

mod common;

use common::*;

/// The subcommands a help text lists under `Commands:` (`help` itself left out).
fn subcommands(help: &str) -> Vec<String> {
    let mut names = Vec::new();
    let mut inside = false;
    for line in help.lines() {
        if line.trim_end() == "Commands:" {
            inside = true;
            continue;
        }
        if inside {
            if !line.starts_with("  ") {
                break;
            }
            // A command's line starts two spaces in; its description's continuation lines further.
            if line.as_bytes().get(2).is_some_and(|b| *b != b' ') {
                let name = line.split_whitespace().next().unwrap_or_default();
                if name != "help" {
                    names.push(name.to_string());
                }
            }
        }
    }
    names
}

fn help_of(path: &[String]) -> String {
    let mut args: Vec<&str> = path.iter().map(String::as_str).collect();
    args.push("--help");
    let out = cfra(&args);
    assert!(out.status.success(), "{args:?}: {}", stderr(&out));
    stdout(&out)
}

/// `path`'s help, then each of its subcommands' in the order the help lists them.
fn document(path: Vec<String>, text: &mut String) {
    let help = help_of(&path);
    let title = if path.is_empty() {
        "cfra".to_string()
    } else {
        format!("cfra {}", path.join(" "))
    };
    let level = "#".repeat(path.len().min(2) + 1);
    text.push_str(&format!(
        "{level} `{title}`\n\n```text\n{}\n```\n\n",
        help.trim_end()
    ));
    for name in subcommands(&help) {
        let mut child = path.clone();
        child.push(name);
        document(child, text);
    }
}

fn generated() -> String {
    let mut text = String::from(
        "<!-- Generated from `cfra --help` and every subcommand's help by tests/cli_doc.rs; \
         `REGENERATE=1 cargo test --test cli_doc` rewrites it. -->\n\n",
    );
    document(Vec::new(), &mut text);
    text
}

#[test]
fn cli_reference_matches_the_binary() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("docs/cli.md");
    let text = generated();
    if std::env::var_os("REGENERATE").is_some() {
        std::fs::write(&path, &text).unwrap();
        return;
    }
    let on_disk = std::fs::read_to_string(&path).unwrap_or_default();
    assert!(
        on_disk == text,
        "docs/cli.md is stale: run `REGENERATE=1 cargo test --test cli_doc`"
    );
}

/// Every command that takes a protocol names all six in its help.
#[test]
fn every_protocol_flag_names_the_protocols() {
    let text = generated();
    for section in text.split("\n#").filter(|s| s.contains("--protocol <")) {
        for p in cfra::protocol::ALL {
            assert!(
                section.contains(p.name()),
                "{} does not name {}",
                section.lines().next().unwrap_or_default(),
                p.name()
            );
        }
    }
}
