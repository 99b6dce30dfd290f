//! ARCHITECTURE.md keeps a row per workspace member, dependencies point one
//! way (see [`LAYERS`]), and only the model crate and its binary link
//! libtorch.

#![allow(
    clippy::unwrap_used,
    clippy::float_cmp,
    reason = "test helpers panic on purpose; exact floats are expected"
)]

use selfsense_tests::workspace_root;

fn members() -> Vec<String> {
    let manifest = std::fs::read_to_string(workspace_root().join("Cargo.toml")).unwrap();
    let start = manifest.find("members = [").expect("workspace members");
    let list = &manifest[start + "members = [".len()..];
    let list = &list[..list.find(']').unwrap()];
    list.split(',')
        .map(|m| m.trim().trim_matches('"').to_owned())
        .filter(|m| !m.is_empty())
        .collect()
}

fn package_name(member: &str) -> String {
    let manifest =
        std::fs::read_to_string(workspace_root().join(member).join("Cargo.toml")).unwrap();
    let line = manifest.lines().find(|l| l.starts_with("name = ")).unwrap();
    line["name = ".len()..].trim_matches('"').to_owned()
}

#[test]
fn every_member_has_a_row() {
    let architecture = std::fs::read_to_string(workspace_root().join("ARCHITECTURE.md")).unwrap();
    let rows: Vec<&str> = architecture
        .lines()
        .filter(|l| l.starts_with('|'))
        .collect();
    let members = members();
    assert!(members.len() >= 5, "{members:?}");
    for member in members {
        let package = package_name(&member);
        assert!(
            rows.iter().any(|r| r.contains(&format!("`{member}/`")) && r.contains(&format!("`{package}`"))),
            "ARCHITECTURE.md has no row for `{member}/` (`{package}`)"
        );
    }
}

/// Workspace members from the top down: each may depend only on those
/// after it.
const LAYERS: [&str; 8] = [
    "app-torch",
    "app",
    "model",
    "import",
    "export",
    "labeler",
    "recorder",
    "body",
];

fn manifest(member: &str) -> String {
    std::fs::read_to_string(workspace_root().join(member).join("Cargo.toml")).unwrap()
}

/// The workspace members `member`'s manifest depends on.
fn ours(member: &str) -> Vec<&'static str> {
    let text = manifest(member);
    LAYERS
        .iter()
        .copied()
        .filter(|&other| other != member)
        .filter(|&other| {
            let package = package_name(other);
            text.lines().any(|l| {
                l.starts_with(&format!("{package}.workspace"))
                    || l.starts_with(&format!("{package} ="))
            })
        })
        .collect()
}

#[test]
fn dependencies_point_one_way() {
    for (i, member) in LAYERS.iter().enumerate() {
        for other in ours(member) {
            let j = LAYERS.iter().position(|&m| m == other).unwrap();
            assert!(
                j > i,
                "{member} depends on {other}, against {}",
                LAYERS.join(" → ")
            );
        }
    }
    assert!(
        ours("body").is_empty(),
        "the body crate depends on {:?}",
        ours("body")
    );
    // The mesh converter reads the reference files for the body alone.
    assert_eq!(ours("meshconv"), ["body"], "meshconv's crates of ours");
    // The model needs the body (its seeded generator), not the recorder.
    assert!(
        !ours("model").contains(&"recorder"),
        "model depends on recorder"
    );
    // The torch-free `selfsense` reaches no crate that links libtorch.
    assert!(!ours("app").contains(&"model"), "app depends on model");
    let links_torch = |member: &str| {
        manifest(member)
            .lines()
            .any(|l| l.starts_with("tch.") || l.starts_with("torch-sys."))
    };
    let tch_users: Vec<&str> = LAYERS.iter().copied().filter(|m| links_torch(m)).collect();
    assert_eq!(
        tch_users,
        ["app-torch", "model"],
        "only the model crate and its binary may link libtorch"
    );
}

#[test]
fn the_review_window_is_a_feature_the_model_does_without() {
    let labeler = manifest("labeler");
    for dep in ["egui", "eframe", "egui_plot"] {
        assert!(
            labeler
                .lines()
                .any(|l| l.starts_with(&format!("{dep} = {{")) && l.contains("optional = true")),
            "labeler's {dep} is not optional"
        );
    }
    assert!(
        labeler.contains("window = [\"dep:egui\""),
        "no `window` feature"
    );
    for member in ["model", "app-torch"] {
        let text = manifest(member);
        let line = text
            .lines()
            .find(|l| l.starts_with("selfsense-labeler"))
            .unwrap();
        assert!(
            !line.contains("window"),
            "{member} turns the review window on: {line}"
        );
    }
    assert!(
        manifest("app")
            .lines()
            .any(|l| l.starts_with("selfsense-labeler") && l.contains("\"window\""))
    );
}
