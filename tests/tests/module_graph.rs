//! No import circle between the modules of a crate: within every workspace crate, the modules
//! that name each other (`crate::a::...`, `super::b::...`, grouped `use crate::{a, b}`) form
//! no cycle. A module and its own submodules may name each other (a parent declares its
//! children); the nodes are the crate's top-level modules and, inside each module, its
//! submodules among themselves. Test code (`#[cfg(test)]` items) is left out.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

type Module = Vec<String>;

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().expect("workspace root")
}

/// The source with comments, string and char literals blanked out (lifetimes kept).
fn code_only(src: &str) -> String {
    let b = src.as_bytes();
    let mut out = String::with_capacity(src.len());
    let mut i = 0;
    while i < b.len() {
        let c = b[i] as char;
        let next = b.get(i + 1).map(|&x| x as char);
        if c == '/' && next == Some('/') {
            while i < b.len() && b[i] != b'\n' {
                i += 1;
            }
        } else if c == '/' && next == Some('*') {
            let mut depth = 0;
            while i < b.len() {
                if b[i] == b'/' && b.get(i + 1) == Some(&b'*') {
                    depth += 1;
                    i += 2;
                } else if b[i] == b'*' && b.get(i + 1) == Some(&b'/') {
                    depth -= 1;
                    i += 2;
                    if depth == 0 {
                        break;
                    }
                } else {
                    i += 1;
                }
            }
        } else if c == 'r' && (next == Some('"') || next == Some('#')) && !ident_before(b, i) {
            // A raw string r"..." or r#"..."#.
            let mut j = i + 1;
            let mut hashes = 0;
            while b.get(j) == Some(&b'#') {
                hashes += 1;
                j += 1;
            }
            if b.get(j) != Some(&b'"') {
                out.push(c);
                i += 1;
                continue;
            }
            j += 1;
            loop {
                if j >= b.len() {
                    break;
                }
                if b[j] == b'"' && (0..hashes).all(|k| b.get(j + 1 + k) == Some(&b'#')) {
                    j += 1 + hashes;
                    break;
                }
                j += 1;
            }
            out.push_str("\"\"");
            i = j;
        } else if c == '"' {
            i += 1;
            while i < b.len() && b[i] != b'"' {
                i += if b[i] == b'\\' { 2 } else { 1 };
            }
            i += 1;
            out.push_str("\"\"");
        } else if c == '\'' {
            // A char literal ('x', '\n', '\u{..}') or a lifetime ('a).
            let close = if next == Some('\\') {
                src[i + 3..].find('\'').map(|k| i + 3 + k)
            } else {
                let ch_len = src[i + 1..].chars().next().map_or(1, char::len_utf8);
                (b.get(i + 1 + ch_len) == Some(&b'\'')).then_some(i + 1 + ch_len)
            };
            match close {
                Some(end) => {
                    out.push_str("' '");
                    i = end + 1;
                }
                None => {
                    out.push(c);
                    i += 1;
                }
            }
        } else {
            out.push(c);
            i += c.len_utf8().max(1);
            // Multi-byte characters: copy the rest of their bytes.
            while i < b.len() && (b[i] & 0xC0) == 0x80 {
                i += 1;
            }
        }
    }
    out
}

fn ident_before(b: &[u8], i: usize) -> bool {
    i > 0 && (b[i - 1].is_ascii_alphanumeric() || b[i - 1] == b'_')
}

/// `code` without its `#[cfg(test)]` items (the attribute, then the item to its `;` or the end
/// of its braces).
fn without_tests(code: &str) -> String {
    let mut out = String::new();
    let mut rest = code;
    while let Some(k) = rest.find("#[cfg(test)]") {
        out.push_str(&rest[..k]);
        let item = &rest[k..];
        let (mut depth, mut end) = (0usize, item.len());
        for (j, ch) in item.char_indices() {
            match ch {
                '{' => depth += 1,
                '}' => {
                    depth = depth.saturating_sub(1);
                    if depth == 0 {
                        end = j + 1;
                        break;
                    }
                }
                ';' if depth == 0 => {
                    end = j + 1;
                    break;
                }
                _ => {}
            }
        }
        rest = &item[end..];
    }
    out.push_str(rest);
    out
}

/// Every `.rs` file under `src` with its module path (`train/launcher.rs` -> `train::launcher`,
/// `train/mod.rs` -> `train`, `lib.rs` / `main.rs` -> the crate root).
fn modules(src: &Path) -> BTreeMap<PathBuf, Module> {
    fn walk(dir: &Path, out: &mut Vec<PathBuf>) {
        for e in std::fs::read_dir(dir).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                walk(&p, out);
            } else if p.extension().is_some_and(|x| x == "rs") {
                out.push(p);
            }
        }
    }
    let mut files = Vec::new();
    walk(src, &mut files);
    files
        .into_iter()
        .map(|p| {
            let rel = p.strip_prefix(src).unwrap().with_extension("");
            let mut m: Module = rel.iter().map(|s| s.to_string_lossy().into_owned()).collect();
            if matches!(m.last().map(String::as_str), Some("lib" | "main" | "mod")) {
                m.pop();
            }
            (p, m)
        })
        .collect()
}

/// The module paths `code` (of module `me`) names, each as the segments after `crate::` or
/// resolved from `super::` (`me`'s parent: in `a/b.rs`, module `a::b`, it is `a`; in
/// `a/mod.rs`, module `a`, the crate root), grouped imports expanded.
fn named(code: &str, me: &Module) -> Vec<Module> {
    fn path_at(s: &str) -> Vec<String> {
        s.split("::")
            .map(|seg| {
                seg.chars().take_while(|c| c.is_alphanumeric() || *c == '_').collect::<String>()
            })
            .take_while(|seg: &String| !seg.is_empty())
            .collect()
    }
    let mut out = Vec::new();
    for (key, prefix) in
        [("crate::", Vec::new()), ("super::", me[..me.len().saturating_sub(1)].to_vec())]
    {
        for (k, _) in code.match_indices(key) {
            if k > 0 && {
                let c = code.as_bytes()[k - 1];
                c.is_ascii_alphanumeric() || c == b'_'
            } {
                continue;
            }
            let after = &code[k + key.len()..];
            if let Some(group) = after.strip_prefix('{') {
                let end = group.find('}').unwrap_or(group.len());
                for item in group[..end].split(',') {
                    let p = path_at(item.trim());
                    if !p.is_empty() {
                        out.push(prefix.iter().cloned().chain(p).collect());
                    }
                }
            } else {
                let p = path_at(after);
                if !p.is_empty() {
                    out.push(prefix.iter().cloned().chain(p).collect());
                }
            }
        }
    }
    out
}

/// The edges between modules of one crate at the granularity the check uses: from where the
/// two paths part, one level down on each side (siblings under their common parent).
fn edges(src: &Path) -> BTreeSet<(Module, Module)> {
    let mods = modules(src);
    let known: BTreeSet<Module> = mods.values().cloned().collect();
    let mut out = BTreeSet::new();
    for (file, me) in &mods {
        let code = without_tests(&code_only(&std::fs::read_to_string(file).unwrap()));
        for path in named(&code, me) {
            let Some(target) =
                (1..=path.len()).rev().map(|k| path[..k].to_vec()).find(|p| known.contains(p))
            else {
                continue;
            };
            let common = me.iter().zip(&target).take_while(|(a, b)| a == b).count();
            if common == me.len() || common == target.len() {
                continue; // the module itself, an ancestor or a descendant
            }
            out.insert((me[..=common].to_vec(), target[..=common].to_vec()));
        }
    }
    out
}

/// A cycle of `edges`, if any (as the modules along it).
fn cycle(edges: &BTreeSet<(Module, Module)>) -> Option<Vec<Module>> {
    let mut graph: BTreeMap<&Module, Vec<&Module>> = BTreeMap::new();
    for (a, b) in edges {
        graph.entry(a).or_default().push(b);
    }
    // Depth-first search with colours: 0 unseen, 1 on the stack, 2 done.
    fn visit<'a>(
        v: &'a Module,
        graph: &BTreeMap<&'a Module, Vec<&'a Module>>,
        colour: &mut BTreeMap<&'a Module, u8>,
        stack: &mut Vec<&'a Module>,
    ) -> Option<Vec<Module>> {
        colour.insert(v, 1);
        stack.push(v);
        for &w in graph.get(v).map_or(&[][..], Vec::as_slice) {
            match colour.get(w).copied().unwrap_or(0) {
                1 => {
                    let at = stack.iter().position(|x| *x == w).unwrap();
                    let mut c: Vec<Module> = stack[at..].iter().map(|m| (*m).clone()).collect();
                    c.push(w.clone());
                    return Some(c);
                }
                0 => {
                    if let Some(c) = visit(w, graph, colour, stack) {
                        return Some(c);
                    }
                }
                _ => {}
            }
        }
        stack.pop();
        colour.insert(v, 2);
        None
    }
    let mut colour = BTreeMap::new();
    let nodes: Vec<&Module> = graph.keys().copied().collect();
    for v in nodes {
        if colour.get(v).copied().unwrap_or(0) == 0 {
            if let Some(c) = visit(v, &graph, &mut colour, &mut Vec::new()) {
                return Some(c);
            }
        }
    }
    None
}

fn show(c: &[Module]) -> String {
    c.iter().map(|m| m.join("::")).collect::<Vec<_>>().join(" -> ")
}

#[test]
fn no_crate_has_an_import_circle_between_its_modules() {
    // The crates at the top level and the launch floor's under launch/.
    let mut crates = Vec::new();
    for dir in [root().to_path_buf(), root().join("launch")] {
        for e in std::fs::read_dir(dir).unwrap() {
            let p = e.unwrap().path();
            if p.join("Cargo.toml").exists() && p.join("src").is_dir() {
                crates.push(p);
            }
        }
    }
    assert!(crates.len() >= 10, "the workspace's crates: {crates:?}");
    let mut circles = Vec::new();
    for c in &crates {
        let e = edges(&c.join("src"));
        if let Some(cy) = cycle(&e) {
            circles.push(format!("{}: {}", c.file_name().unwrap().to_string_lossy(), show(&cy)));
        }
    }
    assert!(circles.is_empty(), "import circles:\n{}", circles.join("\n"));
}

#[test]
fn the_circle_check_finds_a_planted_circle_and_ignores_comments_strings_and_tests() {
    let dir = tempfile::tempdir().unwrap();
    let src = dir.path().join("src");
    std::fs::create_dir_all(src.join("train")).unwrap();
    let write = |p: &str, s: &str| std::fs::write(src.join(p), s).unwrap();
    write("lib.rs", "pub mod cli;\npub mod train;\npub mod report;\n");
    write("cli.rs", "use crate::train::fit;\n// crate::report is only named in a comment\nconst S: &str = \"crate::report\";\nconst R: &str = r#\"crate::report \"quoted\"\"#;\nfn f<'a>(x: &'a str) -> char { let _ = x; 'c' }\n");
    write("report.rs", "#[cfg(test)]\nmod tests { use crate::cli; }\npub fn write() {}\n");
    write("train/mod.rs", "pub mod launcher;\npub mod remote;\npub fn fit() { launcher::go(); }\n");
    write("train/launcher.rs", "use super::remote::Hosts;\npub fn go() { super::fit(); }\n");
    write("train/remote.rs", "pub struct Hosts;\n");
    let e = edges(&src);
    assert!(e.contains(&(vec!["cli".into()], vec!["train".into()])), "{e:?}");
    assert!(!e.iter().any(|(_, b)| b == &vec!["report".to_string()]), "comments, strings: {e:?}");
    assert_eq!(cycle(&e), None, "parent and child may name each other: {e:?}");
    // Planted: the remote module names the launcher back, and the report names cli.
    write("train/remote.rs", "pub struct Hosts;\nfn back() { crate::train::launcher::go(); }\n");
    let c = cycle(&edges(&src)).expect("the planted circle is found");
    assert_eq!(show(&c), "train::launcher -> train::remote -> train::launcher");
    write("train/remote.rs", "pub struct Hosts;\n");
    write(
        "train/mod.rs",
        "pub mod launcher;\npub mod remote;\nuse crate::{report, cli::x};\npub fn fit() {}\n",
    );
    let c = cycle(&edges(&src)).expect("a circle through grouped imports is found");
    assert_eq!(show(&c), "cli -> train -> cli");
}
