//! The top-level modules of `src/` depend on each other one way: no module reaches itself through
//! the `crate::X` paths of its files (comments ignored, so doc links do not count; test code counts
//! like the rest). The same check as `scripts/module_cycles.py src --code`, here so that a new cycle
//! fails the tests (issue 21). Reads the sources only: no build of anything, no external tool.

use std::collections::{BTreeMap, BTreeSet};
use std::fs;
use std::path::{Path, PathBuf};

/// Each top-level module (a `src/X.rs`, a `src/X/` folder or both) and its `.rs` files; `main.rs`
/// and `lib.rs` are the crate's roots, not modules.
fn modules(src: &Path) -> BTreeMap<String, Vec<PathBuf>> {
    let mut mods: BTreeMap<String, Vec<PathBuf>> = BTreeMap::new();
    for entry in fs::read_dir(src).expect("src/") {
        let path = entry.expect("an entry of src/").path();
        let name = path.file_name().unwrap().to_string_lossy().into_owned();
        if path.is_dir() {
            let files = mods.entry(name).or_default();
            rust_files(&path, files);
        } else if let Some(stem) = name.strip_suffix(".rs") {
            if stem != "main" && stem != "lib" {
                mods.entry(stem.to_string()).or_default().push(path);
            }
        }
    }
    mods
}

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in fs::read_dir(dir).expect("a folder of src/") {
        let path = entry.expect("an entry").path();
        if path.is_dir() {
            rust_files(&path, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
}

/// The text without `//` comments (to the end of the line; `//!` and `///` included).
fn without_comments(text: &str) -> String {
    text.lines()
        .map(|l| l.find("//").map_or(l, |i| &l[..i]))
        .collect::<Vec<_>>()
        .join("\n")
}

fn is_ident(c: char) -> bool {
    c.is_ascii_alphanumeric() || c == '_'
}

/// The first segments of the paths after each `crate::`: `crate::a::b` gives `a`,
/// `crate::{a::x, b}` gives `a` and `b` (the segments at the group's first depth).
fn crate_paths(code: &str) -> BTreeSet<String> {
    let mut found = BTreeSet::new();
    let mut rest = code;
    while let Some(i) = rest.find("crate::") {
        let before = rest[..i].chars().next_back();
        rest = &rest[i + "crate::".len()..];
        if before.is_some_and(is_ident) {
            continue; // `fat_crate::`, not this crate
        }
        if let Some(group) = rest.strip_prefix('{') {
            let (mut depth, mut start_of_path) = (1usize, true);
            let mut chars = group.char_indices().peekable();
            while let Some((k, c)) = chars.next() {
                match c {
                    '{' => depth += 1,
                    '}' => {
                        depth -= 1;
                        if depth == 0 {
                            break;
                        }
                    }
                    ',' if depth == 1 => start_of_path = true,
                    c if is_ident(c) && depth == 1 && start_of_path => {
                        let end = group[k..]
                            .find(|c| !is_ident(c))
                            .map_or(group.len(), |e| k + e);
                        found.insert(group[k..end].to_string());
                        start_of_path = false;
                        while chars.peek().is_some_and(|&(j, _)| j < end) {
                            chars.next();
                        }
                    }
                    _ => {}
                }
            }
        } else {
            let end = rest.find(|c| !is_ident(c)).unwrap_or(rest.len());
            found.insert(rest[..end].to_string());
        }
    }
    found
}

fn dependencies(src: &Path) -> BTreeMap<String, BTreeSet<String>> {
    let mods = modules(src);
    mods.iter()
        .map(|(m, files)| {
            let mut deps = BTreeSet::new();
            for f in files {
                let text = fs::read_to_string(f).unwrap_or_else(|e| panic!("{}: {e}", f.display()));
                deps.extend(
                    crate_paths(&without_comments(&text))
                        .into_iter()
                        .filter(|d| d != m && mods.contains_key(d)),
                );
            }
            (m.clone(), deps)
        })
        .collect()
}

/// A path of modules from `from` back to itself, if there is one.
fn cycle_through(from: &str, deps: &BTreeMap<String, BTreeSet<String>>) -> Option<Vec<String>> {
    // Depth-first with the path kept; each module is entered once.
    fn visit(
        at: &str,
        goal: &str,
        deps: &BTreeMap<String, BTreeSet<String>>,
        seen: &mut BTreeSet<String>,
        path: &mut Vec<String>,
    ) -> bool {
        for next in &deps[at] {
            if next == goal {
                path.push(next.clone());
                return true;
            }
            if seen.insert(next.clone()) {
                path.push(next.clone());
                if visit(next, goal, deps, seen, path) {
                    return true;
                }
                path.pop();
            }
        }
        false
    }
    let mut path = vec![from.to_string()];
    visit(from, from, deps, &mut BTreeSet::new(), &mut path).then_some(path)
}

#[test]
fn no_import_cycle_between_top_level_modules() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let deps = dependencies(&src);
    assert!(deps.len() > 10, "found only {:?} in src/", deps.keys());
    let cycles: Vec<String> = deps
        .keys()
        .filter_map(|m| cycle_through(m, &deps))
        .map(|c| c.join(" -> "))
        .collect();
    assert!(
        cycles.is_empty(),
        "import cycles between top-level modules of src/ (each module's `crate::X` uses; \
         `scripts/module_cycles.py src --code -v` lists them all):\n  {}",
        cycles.join("\n  ")
    );
}

#[test]
fn the_parser_finds_paths_and_groups_and_skips_comments() {
    let code = without_comments(
        "use crate::a::{x, y};\nuse crate::{b::z, c, d::{e, f}};\n// crate::g\nlet v = crate::h::k(); \
         my_crate::i",
    );
    let found: Vec<String> = crate_paths(&code).into_iter().collect();
    assert_eq!(found, ["a", "b", "c", "d", "h"]);
    let deps: BTreeMap<String, BTreeSet<String>> = [
        ("p", vec!["q"]),
        ("q", vec!["r"]),
        ("r", vec!["p"]),
        ("s", vec!["p"]),
    ]
    .into_iter()
    .map(|(m, d)| (m.to_string(), d.into_iter().map(String::from).collect()))
    .collect();
    assert_eq!(cycle_through("p", &deps).unwrap(), ["p", "q", "r", "p"]);
    assert_eq!(cycle_through("s", &deps), None);
}
