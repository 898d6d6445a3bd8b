//! The documentation against the repository: the lab notebook's citations (every
//! configuration file an entry of the notebook (docs/experiments/*.md, one file per month)
//! cites is either in the repository or listed in the index's section "Configs cited here that
//! the repository does not hold", whose runs are marked not reproducible there, and every
//! script of docs/experiments it cites is committed); every relative link of the README and the book resolves; the book's
//! command-line reference is what the binary's `--help` says.

use bodyguard_tests::bin;
use std::path::{Path, PathBuf};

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
    let index = std::fs::read_to_string(root().join("docs/experiments/README.md")).unwrap();
    let section = "## Configs cited here that the repository does not hold";
    let start = index.find(section).expect("the notebook lists the configs it cannot hold");
    let end = index[start + section.len()..]
        .find("\n## ")
        .map_or(index.len(), |k| start + section.len() + k);
    let listed = &index[start..end];
    // The index and every month's entries.
    let mut text = index.clone();
    let mut months: Vec<PathBuf> = std::fs::read_dir(root().join("docs/experiments"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "md") && !p.ends_with("README.md"))
        .collect();
    months.sort();
    assert!(!months.is_empty(), "the notebook has its entries in month files");
    for m in &months {
        text.push_str(&std::fs::read_to_string(m).unwrap());
    }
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

/// Every markdown file of the README and the book.
fn doc_files() -> Vec<PathBuf> {
    fn walk(dir: &Path, out: &mut Vec<PathBuf>) {
        for e in std::fs::read_dir(dir).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                walk(&p, out);
            } else if p.extension().is_some_and(|x| x == "md") {
                out.push(p);
            }
        }
    }
    let mut v = vec![root().join("README.md"), root().join("docs/experiments/README.md")];
    walk(&root().join("docs/book/src"), &mut v);
    v
}

/// The targets of the markdown links and images of `text` outside code (fenced blocks and
/// inline code spans), links that span lines included.
fn link_targets(text: &str) -> Vec<String> {
    let mut prose = String::new();
    let mut fence = false;
    for line in text.lines() {
        if line.trim_start().starts_with("```") {
            fence = !fence;
            continue;
        }
        if !fence {
            // Inline code spans out.
            let mut inside = false;
            for c in line.chars() {
                if c == '`' {
                    inside = !inside;
                } else if !inside {
                    prose.push(c);
                }
            }
            prose.push(' ');
        }
    }
    let mut out = Vec::new();
    let mut rest = prose.as_str();
    while let Some(k) = rest.find("](") {
        let after = &rest[k + 2..];
        let end = after.find(')').unwrap_or(after.len());
        out.push(after[..end].trim().to_string());
        rest = &after[end..];
    }
    out
}

#[test]
fn every_relative_link_of_the_readme_and_the_book_resolves() {
    let mut broken = Vec::new();
    let mut checked = 0;
    for file in doc_files() {
        let text = std::fs::read_to_string(&file).unwrap();
        for t in link_targets(&text) {
            if t.is_empty() || t.starts_with('#') || t.contains("://") || t.starts_with("mailto:") {
                continue;
            }
            let path = t.split('#').next().unwrap();
            checked += 1;
            if !file.parent().unwrap().join(path).exists() {
                broken.push(format!("{}: {t}", file.strip_prefix(root()).unwrap().display()));
            }
        }
    }
    assert!(checked > 50, "links were found: {checked}");
    assert!(broken.is_empty(), "links that resolve to nothing:\n{}", broken.join("\n"));
}

#[test]
fn the_link_checker_sees_links_across_lines_and_skips_code() {
    let t = "see [a\nlink](x.md#y), `[not](code.md)`, ![img](p.png)\n```\n[no](fence.md)\n```\n";
    assert_eq!(link_targets(t), ["x.md#y", "p.png"]);
}

/// Every command's `--help`, depth first, as the book's reference page.
fn cli_reference() -> String {
    fn help(args: &[String]) -> String {
        let out = bin("bodyguard").args(args).arg("--help").output().unwrap();
        assert!(out.status.success(), "bodyguard {args:?} --help");
        String::from_utf8(out.stdout).unwrap()
    }
    fn visit(args: Vec<String>, out: &mut String) {
        let text = help(&args);
        let title =
            std::iter::once("bodyguard".to_string()).chain(args.clone()).collect::<Vec<_>>();
        out.push_str(&format!("\n## `{}`\n\n```text\n{}```\n", title.join(" "), text));
        let head = "\nCommands:\n";
        let Some(start) = text.find(head) else { return };
        for line in text[start + head.len()..].lines().take_while(|l| l.starts_with("  ")) {
            let name = line.split_whitespace().next().unwrap();
            if name != "help" {
                let mut next = args.clone();
                next.push(name.to_string());
                visit(next, out);
            }
        }
    }
    let mut out = String::from(
        "# Command-line reference\n\nEvery command's `--help`, as the binary prints it. Generated: \
         `BODYGUARD_UPDATE_DOCS=1 cargo test --test docs` rewrites this page, and the test fails \
         while it differs from the binary.\n",
    );
    visit(Vec::new(), &mut out);
    out
}

#[test]
fn the_cli_reference_is_what_the_binary_says() {
    let path = root().join("docs/book/src/reference/cli.md");
    let want = cli_reference();
    if std::env::var_os("BODYGUARD_UPDATE_DOCS").is_some() {
        std::fs::write(&path, &want).unwrap();
    }
    let have = std::fs::read_to_string(&path).unwrap_or_default();
    assert!(
        have == want,
        "{} is not the binary's --help: rerun with BODYGUARD_UPDATE_DOCS=1 to regenerate it",
        path.display()
    );
    for cmd in
        ["## `bodyguard train`", "## `bodyguard experiment paper`", "## `bodyguard bench learner`"]
    {
        assert!(want.contains(cmd), "{cmd}");
    }
}

/// The configuration reference: per section of the TOML file, each key with its default and
/// the doc comment of its field in shared/src/config/ (one file per section).
fn config_reference() -> String {
    let mut files: Vec<_> = std::fs::read_dir(root().join("shared/src/config"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    files.sort();
    let src: String = files.iter().map(|f| std::fs::read_to_string(f).unwrap()).collect();
    let defaults: toml::Table =
        toml::from_str(&bodyguard_shared::TrainConfig::default().to_toml()).unwrap();
    let sections = [
        ("TrainFile", ""),
        ("SimConfig", "sim"),
        ("StreetConfig", "sim.street"),
        ("PieConfig", "sim.pie"),
        ("RewardWeights", "sim.weights.SCENARIO"),
        ("LearnConfig", "learn"),
        ("BcPolicy", "learn.bc_policy"),
        ("PpoConfig", "ppo"),
        ("TeacherConfig", "teacher"),
    ];
    let mut out = String::from(
        "# Configuration reference\n\nEvery key of a `bodyguard train --config FILE` file, by \
         section, with its default (`bodyguard train`'s, before the per-algorithm defaults that \
         MAPPO and IPPO apply) and what it means. Generated from the doc comments of \
         shared/src/config/: `BODYGUARD_UPDATE_DOCS=1 cargo test --test docs` rewrites this \
         page, and the test fails while it differs.\n",
    );
    for (name, section) in sections {
        let start = src.find(&format!("pub struct {name} {{")).unwrap_or_else(|| panic!("{name}"));
        let body = &src[start..start + src[start..].find("\n}").unwrap()];
        let title =
            if section.is_empty() { "top level".to_string() } else { format!("[{section}]") };
        out.push_str(&format!("\n## {title}\n\n| key | default | meaning |\n|---|---|---|\n"));
        let (mut doc, mut skip) = (Vec::new(), false);
        for line in body.lines().skip(1) {
            let l = line.trim();
            if let Some(d) = l.strip_prefix("///") {
                doc.push(d.trim().to_string());
            } else if l.starts_with("#[serde(skip)]") {
                skip = true;
            } else if let Some(field) = l.strip_prefix("pub ") {
                let key = field.split(':').next().unwrap().trim();
                let table = section
                    .split('.')
                    .filter(|s| !s.is_empty())
                    .try_fold(&defaults, |t, k| t.get(k).and_then(|v| v.as_table()));
                let default = match table.and_then(|t| t.get(key)) {
                    Some(toml::Value::Table(_)) => "(a table)".to_string(),
                    Some(v) => format!("`{v}`"),
                    None => "(none)".to_string(),
                };
                if !skip {
                    let meaning = doc.join(" ").replace('|', "\\|");
                    out.push_str(&format!("| `{key}` | {default} | {meaning} |\n"));
                }
                (doc, skip) = (Vec::new(), false);
            } else if !l.starts_with("#[") {
                doc.clear();
            }
        }
    }
    out
}

#[test]
fn the_config_reference_is_the_config_s_doc_comments() {
    let path = root().join("docs/book/src/reference/config.md");
    let want = config_reference();
    if std::env::var_os("BODYGUARD_UPDATE_DOCS").is_some() {
        std::fs::write(&path, &want).unwrap();
    }
    let have = std::fs::read_to_string(&path).unwrap_or_default();
    assert!(
        have == want,
        "{} is not the config's doc comments: rerun with BODYGUARD_UPDATE_DOCS=1 to regenerate it",
        path.display()
    );
    for key in ["| `budget` |", "| `q_coef` | `1.0` |", "| `ring_inner` |", "| `share` | `0.75` |"]
    {
        assert!(want.contains(key), "{key}");
    }
}

#[test]
fn the_notebook_s_index_lists_every_entry() {
    let index = std::fs::read_to_string(root().join("docs/experiments/README.md")).unwrap();
    let mut entries = 0;
    for e in std::fs::read_dir(root().join("docs/experiments")).unwrap() {
        let p = e.unwrap().path();
        if p.extension().is_none_or(|x| x != "md") || p.ends_with("README.md") {
            continue;
        }
        let month = p.file_name().unwrap().to_string_lossy().into_owned();
        for line in std::fs::read_to_string(&p).unwrap().lines() {
            let Some(h) = line.strip_prefix("## ") else { continue };
            let (date_commit, title) = h.split_once(": ").expect("`## DATE, COMMIT: title`");
            let date = date_commit.split(", ").next().unwrap();
            assert!(date.starts_with("20") && date.len() >= 10, "{month}: {h}");
            assert!(
                index.contains(&format!("[{}]({month}#", title.replace('|', "/"))),
                "{month}: {h} is not in the index"
            );
            entries += 1;
        }
    }
    assert!(entries > 90, "{entries} entries");
}
