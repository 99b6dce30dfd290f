//! docs/cli.md is the command line's own help, so it cannot drift: this
//! test regenerates it from `selfsense --help` and `selfsense help COMMAND`
//! (every command, nested ones included) and compares. After changing a
//! command's help, rewrite the file with
//! `SELFSENSE_BLESS=1 cargo test --workspace --test e2e -- docs::`.

#![allow(clippy::unwrap_used, reason = "test helpers panic on purpose")]

use std::fmt::Write as _;

use selfsense_tests::{selfsense, workspace_root};

/// Help is wrapped at this width, whatever the terminal.
const COLUMNS: &str = "100";

fn help(path: &[String]) -> String {
    let mut cmd = selfsense().env("COLUMNS", COLUMNS);
    if path.is_empty() {
        cmd = cmd.arg("--help");
    } else {
        cmd = cmd.arg("help").args(path);
    }
    cmd.run_ok().stdout
}

/// The subcommands a help text lists under `Commands:` (without `help`).
fn subcommands(help: &str) -> Vec<String> {
    let Some(start) = help.find("\nCommands:\n") else {
        return Vec::new();
    };
    help[start + "\nCommands:\n".len()..]
        .lines()
        .take_while(|l| !l.is_empty())
        .filter(|l| l.starts_with("  ") && !l.starts_with("   "))
        .filter_map(|l| l.split_whitespace().next())
        .filter(|name| *name != "help")
        .map(str::to_owned)
        .collect()
}

fn reference() -> String {
    let mut md = String::from(
        "# Command reference\n\nGenerated from the command line itself (`selfsense --help` and \
         `selfsense help COMMAND`); a test keeps it current. `selfsense` runs the model \
         commands through `selfsense-torch`, so both executables answer alike.\n",
    );
    let mut queue: Vec<Vec<String>> = vec![Vec::new()];
    while let Some(path) = queue.pop() {
        let text = help(&path);
        let title = if path.is_empty() {
            "selfsense".to_owned()
        } else {
            format!("selfsense {}", path.join(" "))
        };
        let _ = write!(md, "\n## `{title}`\n\n```text\n{}\n```\n", text.trim_end());
        // Depth first, in the order the help lists them.
        for name in subcommands(&text).into_iter().rev() {
            let mut next = path.clone();
            next.push(name);
            queue.push(next);
        }
    }
    md
}

#[test]
fn the_command_reference_is_the_commands_own_help() {
    let expected = reference();
    let path = workspace_root().join("docs/cli.md");
    if std::env::var_os("SELFSENSE_BLESS").is_some() {
        std::fs::write(&path, &expected).unwrap();
        return;
    }
    let current = std::fs::read_to_string(&path).unwrap_or_default();
    if current != expected {
        let first = current
            .lines()
            .zip(expected.lines())
            .position(|(a, b)| a != b)
            .unwrap_or(current.lines().count().min(expected.lines().count()));
        panic!(
            "docs/cli.md differs from the command line's help from line {} on:\n  file: {:?}\n  help: {:?}\nRewrite it with SELFSENSE_BLESS=1 cargo test --workspace --test e2e -- docs::",
            first + 1,
            current.lines().nth(first).unwrap_or(""),
            expected.lines().nth(first).unwrap_or("")
        );
    }
    // Every command is in it.
    for name in [
        "sim", "record", "import", "info", "recover", "label", "dataset", "export", "train",
        "infer", "bench",
    ] {
        assert!(
            current.contains(&format!("## `selfsense {name}`")),
            "{name}"
        );
    }
}
