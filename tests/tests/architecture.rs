//! ARCHITECTURE.md keeps a row per workspace member, and dependencies point
//! one way: app → model → labeler → recorder.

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

#[test]
fn dependencies_point_one_way() {
    // Each crate may depend only on those after it in this chain.
    let chain = ["app", "model", "labeler", "recorder"];
    for (i, member) in chain.iter().enumerate() {
        let manifest =
            std::fs::read_to_string(workspace_root().join(member).join("Cargo.toml")).unwrap();
        for (j, other) in chain.iter().enumerate() {
            let depends = manifest.contains(&format!("selfsense-{other}.workspace"));
            let name = if *other == "app" {
                "selfsense.workspace".to_owned()
            } else {
                String::new()
            };
            let depends_on_app = !name.is_empty() && manifest.contains(&name);
            assert!(
                !(depends || depends_on_app) || j > i,
                "{member} depends on {other}, against app → model → labeler → recorder"
            );
        }
    }
    let tch_users: Vec<&str> = chain
        .iter()
        .copied()
        .filter(|m| {
            std::fs::read_to_string(workspace_root().join(m).join("Cargo.toml"))
                .unwrap()
                .contains("tch.workspace")
        })
        .collect();
    assert_eq!(
        tch_users,
        ["model"],
        "only model (and app through it) may need libtorch"
    );
}
