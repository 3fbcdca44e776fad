//! The one rule of dependencies (docs/architecture.md), checked on the
//! source: the stages — the modules that turn frames into robot commands,
//! and the tools built only from them — never import the layers that compose
//! them (`config`, `runtime`, `cli`, `view`, `operator`, `nodes`, `rig`), and
//! the graph of the crate's top-level modules has no cycle.
//!
//! Every `crate::<module>` path in code counts (in `use` items, grouped
//! `use crate::{a, b}` included, and in expressions); comments and doc comments
//! do not.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

use crate::common;

/// Stages: they take their own settings types and know nothing above them.
const STAGES: &[&str] = &[
    "checks", "geometry", "frames", "camera", "vision", "control", "drive", "link", "sim", "fixture", "record",
];
/// The layers that compose the stages.
const COMPOSERS: &[&str] = &["config", "runtime", "cli", "view", "operator", "nodes", "rig"];

/// Top-level module → (module it names → first file that names it).
type Graph = BTreeMap<String, BTreeMap<String, String>>;

fn top_module(rel: &Path) -> Option<String> {
    let mut parts = rel.components().map(|c| c.as_os_str().to_string_lossy().into_owned());
    let first = parts.next()?;
    match first.strip_suffix(".rs") {
        Some("lib" | "main") => None,
        Some(stem) => Some(stem.to_string()),
        None => Some(first),
    }
}

/// Source text without comments (line comments, doc comments, block comments);
/// string literals are kept, which never hold `crate::` paths in this crate.
fn strip_comments(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    let mut rest = text;
    while !rest.is_empty() {
        if let Some(after) = rest.strip_prefix("//") {
            rest = after.find('\n').map_or("", |i| &after[i..]);
        } else if let Some(after) = rest.strip_prefix("/*") {
            rest = after.find("*/").map_or("", |i| &after[i + 2..]);
        } else {
            let c = rest.chars().next().expect("non-empty");
            out.push(c);
            rest = &rest[c.len_utf8()..];
        }
    }
    out
}

fn ident_at(s: &str) -> &str {
    let end = s
        .find(|c: char| !(c.is_ascii_alphanumeric() || c == '_'))
        .unwrap_or(s.len());
    &s[..end]
}

/// The top-level modules a piece of code names through `crate::`.
fn named_modules(code: &str) -> BTreeSet<String> {
    let mut out = BTreeSet::new();
    for (i, _) in code.match_indices("crate::") {
        // `swarmrig::crate` cannot occur; skip identifiers that merely end in `crate`.
        if code[..i].ends_with(|c: char| c.is_ascii_alphanumeric() || c == '_') {
            continue;
        }
        let after = code[i + "crate::".len()..].trim_start();
        if let Some(group) = after.strip_prefix('{') {
            // `use crate::{a::x, b, c::{d, e}}`: the first identifier of each top-level item.
            let mut depth = 0;
            let mut item_start = true;
            for (j, c) in group.char_indices() {
                match c {
                    '{' => depth += 1,
                    '}' if depth == 0 => break,
                    '}' => depth -= 1,
                    ',' if depth == 0 => item_start = true,
                    c if item_start && (c.is_ascii_alphabetic() || c == '_') => {
                        out.insert(ident_at(&group[j..]).to_string());
                        item_start = false;
                    }
                    _ => {}
                }
            }
        } else {
            let name = ident_at(after);
            if !name.is_empty() {
                out.insert(name.to_string());
            }
        }
    }
    out
}

fn graph() -> Graph {
    let src = common::root().join("src");
    let mut graph = Graph::new();
    let mut stack = vec![src.clone()];
    while let Some(dir) = stack.pop() {
        for entry in std::fs::read_dir(&dir).expect("read src") {
            let path = entry.expect("entry").path();
            if path.is_dir() {
                stack.push(path);
                continue;
            }
            if path.extension().is_none_or(|e| e != "rs") {
                continue;
            }
            let rel = path.strip_prefix(&src).expect("under src");
            let Some(module) = top_module(rel) else { continue };
            let code = strip_comments(&std::fs::read_to_string(&path).expect("read source"));
            let deps = graph.entry(module.clone()).or_default();
            for dep in named_modules(&code) {
                if dep != module {
                    deps.entry(dep).or_insert_with(|| rel.display().to_string());
                }
            }
        }
    }
    graph
}

/// A cycle through the graph, if there is one.
fn find_cycle(graph: &Graph) -> Option<Vec<String>> {
    fn visit(node: &str, graph: &Graph, done: &mut BTreeSet<String>, path: &mut Vec<String>) -> Option<Vec<String>> {
        if let Some(at) = path.iter().position(|n| n == node) {
            let mut cycle = path[at..].to_vec();
            cycle.push(node.to_string());
            return Some(cycle);
        }
        if done.contains(node) {
            return None;
        }
        path.push(node.to_string());
        for dep in graph.get(node).into_iter().flat_map(|d| d.keys()) {
            if let Some(c) = visit(dep, graph, done, path) {
                return Some(c);
            }
        }
        path.pop();
        done.insert(node.to_string());
        None
    }
    let mut done = BTreeSet::new();
    graph.keys().find_map(|n| visit(n, graph, &mut done, &mut Vec::new()))
}

#[test]
fn the_scanner_sees_grouped_and_inline_paths_but_not_comments() {
    let code = strip_comments(
        "use crate::{vision::X, checks, control::{a, b}};\n/// [`crate::config::Settings`]\n\
         let x = crate::drive::step(); /* crate::runtime */ // crate::view\n",
    );
    let names: Vec<_> = named_modules(&code).into_iter().collect();
    assert_eq!(names, ["checks", "control", "drive", "vision"]);
    let mut g = Graph::new();
    for (a, b) in [("a", "b"), ("b", "c"), ("c", "a")] {
        g.entry(a.into()).or_default().insert(b.into(), String::new());
    }
    assert_eq!(find_cycle(&g).map(|c| c.join(" → ")).as_deref(), Some("a → b → c → a"));
}

#[test]
fn stages_never_import_the_layers_that_compose_them() {
    let graph = graph();
    for stage in STAGES {
        assert!(graph.contains_key(*stage), "no module `{stage}` under src/");
    }
    let mut offences = Vec::new();
    for (module, deps) in &graph {
        if !STAGES.contains(&module.as_str()) {
            continue;
        }
        for (dep, file) in deps {
            if COMPOSERS.contains(&dep.as_str()) {
                offences.push(format!("src/{file}: `{module}` imports `crate::{dep}`"));
            }
        }
    }
    assert!(
        offences.is_empty(),
        "stages import their composers:\n{}",
        offences.join("\n")
    );
}

#[test]
fn top_level_modules_form_no_cycle() {
    let graph = graph();
    if let Some(cycle) = find_cycle(&graph) {
        let steps: Vec<String> = cycle
            .windows(2)
            .map(|w| format!("{} → {} (src/{})", w[0], w[1], graph[&w[0]][&w[1]]))
            .collect();
        panic!("import cycle:\n{}", steps.join("\n"));
    }
}
