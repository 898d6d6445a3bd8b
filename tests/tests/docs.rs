//! The lab notebook's citations: every configuration file an entry of docs/experiments/README.md
//! cites is either in the repository or listed in its section "Configs cited here that the
//! repository does not hold" (whose runs are marked not reproducible there), and every script
//! of docs/experiments it cites is committed.

use std::path::Path;

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().expect("workspace root")
}

/// The paths ending in `ext` under `prefixes` that `text` cites.
fn cited(text: &str, prefixes: &[&str], ext: &str) -> Vec<String> {
    let mut out = Vec::new();
    for (i, _) in text.match_indices(ext) {
        let start = text[..i]
            .rfind(|c: char| !(c.is_ascii_alphanumeric() || "_./-".contains(c)))
            .map_or(0, |k| k + 1);
        let path = &text[start..i + ext.len()];
        if prefixes.iter().any(|p| path.starts_with(p)) && !out.iter().any(|o| o == path) {
            out.push(path.to_string());
        }
    }
    out
}

#[test]
fn every_config_and_script_the_notebook_cites_is_committed_or_marked_not_reproducible() {
    let text = std::fs::read_to_string(root().join("docs/experiments/README.md")).unwrap();
    let section = "## Configs cited here that the repository does not hold";
    let start = text.find(section).expect("the notebook lists the configs it cannot hold");
    let end = text[start + section.len()..]
        .find("\n## ")
        .map_or(text.len(), |k| start + section.len() + k);
    let listed = &text[start..end];
    let configs = cited(&text, &["experiments/", "docs/experiments/", "configs/"], ".toml");
    assert!(configs.len() > 10, "the notebook cites configs: {configs:?}");
    let mut missing = Vec::new();
    for c in &configs {
        let committed = root().join(c).exists();
        let marked = listed.contains(&format!("`{c}`"));
        if !committed && !marked {
            missing.push(c.clone());
        }
        assert!(!(committed && marked), "{c} is committed: take it off the not-reproducible list");
    }
    assert!(
        missing.is_empty(),
        "cited, neither committed nor marked not reproducible: {missing:?}"
    );
    for ext in [".sh", ".py"] {
        for s in cited(&text, &["docs/experiments/"], ext) {
            assert!(root().join(&s).exists(), "the notebook cites {s}, which is not committed");
        }
    }
}
