//! The one rule of dependencies (docs/architecture.md), checked on the
//! source: the stages — the modules that turn frames into robot commands,
//! and the tools built only from them — never import the layers that compose
//! them (`config`, `runtime`, `cli`, `view`, `operator`, `nodes`, `rig`), and
//! the graph of the crate's top-level modules has no cycle.
//!
//! Every `crate::<module>` path in code counts, and every `super::` chain
//! that reaches the crate root (in `use` items, grouped `use crate::{a, b}`
//! included, and in expressions); comments, doc comments, strings and
//! character literals do not. A glob or a renaming of the crate root is
//! refused, since the rule could not follow it.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

use crate::common;

/// Stages: they take their own settings types and know nothing above them.
const STAGES: &[&str] = &[
    "checks", "errors", "geometry", "keys", "refusals", "frames", "camera", "vision", "control", "drive", "link",
    "sim", "fixture", "record", "tags",
];
/// The layers that compose the stages.
const COMPOSERS: &[&str] = &["config", "runtime", "cli", "view", "operator", "nodes", "bridge", "rig"];

/// Top-level module → (module it names → first file that names it).
type Graph = BTreeMap<String, BTreeMap<String, String>>;

/// The module path of a source file: `vision/settings.rs` → `[vision, settings]`,
/// `vision/mod.rs` → `[vision]`, `lib.rs` → `[]`.
fn module_path(rel: &Path) -> Vec<String> {
    let mut parts: Vec<String> = rel
        .components()
        .map(|c| c.as_os_str().to_string_lossy().into_owned())
        .collect();
    let last = parts.pop().unwrap_or_default();
    match last.strip_suffix(".rs") {
        Some("mod") => {}
        Some("lib" | "main") if parts.is_empty() => {}
        Some(stem) => parts.push(stem.to_string()),
        None => parts.push(last),
    }
    parts
}

fn is_ident(c: u8) -> bool {
    c.is_ascii_alphanumeric() || c == b'_'
}

/// Source text with comments, string and character literals blanked out
/// (lifetimes are kept: they hold no paths).
fn code_only(text: &str) -> String {
    let b = text.as_bytes();
    let mut out = String::with_capacity(text.len());
    let mut i = 0;
    while i < b.len() {
        let rest = &text[i..];
        let word_start = i == 0 || !is_ident(b[i - 1]);
        if rest.starts_with("//") {
            i += rest.find('\n').unwrap_or(rest.len());
        } else if rest.starts_with("/*") {
            // Block comments nest.
            let (mut depth, mut j) = (0usize, i);
            while j < b.len() {
                if text[j..].starts_with("/*") {
                    depth += 1;
                    j += 2;
                } else if text[j..].starts_with("*/") {
                    depth -= 1;
                    j += 2;
                    if depth == 0 {
                        break;
                    }
                } else {
                    j += 1;
                }
            }
            i = j;
            out.push(' ');
        } else if let Some(len) = raw_string_len(rest).filter(|_| word_start) {
            i += len;
            out.push_str("\"\"");
        } else if b[i] == b'"' {
            let mut j = i + 1;
            while j < b.len() && b[j] != b'"' {
                j += if b[j] == b'\\' { 2 } else { 1 };
            }
            i = (j + 1).min(b.len());
            out.push_str("\"\"");
        } else if b[i] == b'\'' {
            // A character literal ('x', '\n', '\u{…}'), or a lifetime ('a).
            let close = if b.get(i + 1) == Some(&b'\\') {
                text[i + 2..].find('\'').map(|k| i + 2 + k)
            } else {
                let c = rest[1..].chars().next().map_or(0, char::len_utf8);
                (c > 0 && b.get(i + 1 + c) == Some(&b'\'')).then_some(i + 1 + c)
            };
            match close {
                Some(end) => {
                    i = end + 1;
                    out.push_str("' '");
                }
                None => {
                    out.push('\'');
                    i += 1;
                }
            }
        } else {
            let c = rest.chars().next().expect("non-empty");
            out.push(c);
            i += c.len_utf8();
        }
    }
    out
}

/// The length of a raw string literal (`r"…"`, `r#"…"#`, `br"…"`) at the start of `s`.
fn raw_string_len(s: &str) -> Option<usize> {
    let prefix = if s.starts_with("br") {
        2
    } else if s.starts_with('r') {
        1
    } else {
        return None;
    };
    let hashes = s[prefix..].len() - s[prefix..].trim_start_matches('#').len();
    let body = prefix + hashes;
    if !s[body..].starts_with('"') {
        return None;
    }
    let close = format!("\"{}", "#".repeat(hashes));
    Some(
        s[body + 1..]
            .find(&close)
            .map_or(s.len(), |k| body + 1 + k + close.len()),
    )
}

fn ident_at(s: &str) -> &str {
    let end = s
        .find(|c: char| !(c.is_ascii_alphanumeric() || c == '_'))
        .unwrap_or(s.len());
    &s[..end]
}

/// The first identifier of each top-level item of a `{…}` group.
fn group_heads(group: &str) -> Vec<String> {
    let mut heads = Vec::new();
    let (mut depth, mut item_start) = (0, true);
    for (j, c) in group.char_indices() {
        match c {
            '{' => depth += 1,
            '}' if depth == 0 => break,
            '}' => depth -= 1,
            ',' if depth == 0 => item_start = true,
            '*' if depth == 0 && item_start => {
                heads.push("*".into());
                item_start = false;
            }
            c if item_start && (c.is_ascii_alphabetic() || c == '_') => {
                heads.push(ident_at(&group[j..]).to_string());
                item_start = false;
            }
            _ => {}
        }
    }
    heads
}

/// The top-level modules that code in module `path` names, through `crate::…`
/// or a `super::` chain that reaches the crate root; or what it does that the
/// rule cannot follow (a glob or a renaming of the crate root).
fn named_modules(code: &str, path: &[String]) -> Result<BTreeSet<String>, String> {
    let mut out = BTreeSet::new();
    let bytes = code.as_bytes();
    // Inline modules (`mod tests { … }`) deepen the path `super` counts from.
    let (mut depth, mut inline, mut pending_mod): (usize, Vec<(String, usize)>, Option<String>) = (0, Vec::new(), None);
    let mut i = 0;
    while i < code.len() {
        let rest = &code[i..];
        let boundary = i == 0 || !(is_ident(bytes[i - 1]) || bytes[i - 1] == b':');
        match bytes[i] {
            b'{' => {
                depth += 1;
                if let Some(name) = pending_mod.take() {
                    inline.push((name, depth));
                }
            }
            b'}' => {
                if inline.last().is_some_and(|(_, d)| *d == depth) {
                    inline.pop();
                }
                depth = depth.saturating_sub(1);
            }
            b';' => pending_mod = None,
            _ => {}
        }
        if boundary && rest.starts_with("mod ") {
            let name = ident_at(rest["mod ".len()..].trim_start());
            if !name.is_empty() {
                pending_mod = Some(name.to_string());
            }
        }
        if boundary && (rest.starts_with("crate as ") || rest.starts_with("crate::{self")) {
            return Err("renames the crate root".into());
        }
        let (ups, after) = if boundary && rest.starts_with("crate::") {
            (usize::MAX, &rest["crate::".len()..])
        } else if boundary && rest.starts_with("super::") {
            let (mut ups, mut after) = (0, rest);
            while let Some(a) = after.strip_prefix("super::") {
                ups += 1;
                after = a.trim_start();
            }
            (ups, after)
        } else {
            i += rest.chars().next().map_or(1, char::len_utf8);
            continue;
        };
        i += rest.len() - after.len();
        // A file is module `path`, an inline module one deeper; `super` is the parent.
        if ups < path.len() + inline.len() {
            // Still inside the file's own top-level module.
            continue;
        }
        let after = after.trim_start();
        let heads = match after.strip_prefix('{') {
            Some(group) => group_heads(group),
            None if after.starts_with('*') => vec!["*".to_string()],
            None => vec![ident_at(after).to_string()],
        };
        for head in heads {
            match head.as_str() {
                "*" => return Err("imports everything from the crate root".into()),
                "" | "self" => {}
                name => {
                    out.insert(name.to_string());
                }
            }
        }
    }
    Ok(out)
}

fn graph() -> Graph {
    let src = common::root().join("src");
    let mut graph = Graph::new();
    let mut stack = vec![src.clone()];
    let mut refused = Vec::new();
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
            let modules = module_path(rel);
            let code = code_only(&std::fs::read_to_string(&path).expect("read source"));
            let named = match named_modules(&code, &modules) {
                Ok(named) => named,
                Err(why) => {
                    refused.push(format!("src/{}: {why}", rel.display()));
                    continue;
                }
            };
            // The crate root (lib.rs, main.rs) declares the modules; it may name them all.
            let Some(module) = modules.first() else { continue };
            let deps = graph.entry(module.clone()).or_default();
            for dep in named {
                if &dep != module {
                    deps.entry(dep).or_insert_with(|| rel.display().to_string());
                }
            }
        }
    }
    assert!(
        refused.is_empty(),
        "imports the rule cannot follow:\n{}",
        refused.join("\n")
    );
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
fn the_scanner_sees_grouped_inline_and_super_paths_but_not_comments_or_strings() {
    let code = code_only(
        "use crate::{vision::X, checks, control::{a, b}};\n/// [`crate::config::Settings`]\n\
         let x = crate::drive::step(); /* crate::runtime /* nested */ crate::view */ // crate::view\n\
         let k = \"swarmrig/{}/camera/*/*\"; let r = r#\"crate::cli\"#; let c = '\"'; let l: &'a str;\n\
         let after = crate::sim::run();",
    );
    let top = ["stage".to_string()];
    let names: Vec<_> = named_modules(&code, &top).unwrap().into_iter().collect();
    assert_eq!(names, ["checks", "control", "drive", "sim", "vision"]);
    // `super` from a top-level file is the crate root; from a submodule, its own module.
    let nested = ["vision".to_string(), "settings".to_string()];
    let code = "use super::detect; use super::super::config::Settings; use super::{a, b};";
    let names: Vec<_> = named_modules(code, &nested).unwrap().into_iter().collect();
    assert_eq!(names, ["config"]);
    let names: Vec<_> = named_modules("use super::{runtime, geometry::Pose2};", &top)
        .unwrap()
        .into_iter()
        .collect();
    assert_eq!(names, ["geometry", "runtime"]);
    assert!(named_modules("use crate::*;", &top).is_err());
    assert!(named_modules("use super::*;", &top).is_err());
    assert!(named_modules("use crate as root;", &top).is_err());
    assert!(
        named_modules("use super::*;", &nested).is_ok(),
        "a glob of its own module"
    );
    assert_eq!(module_path(Path::new("vision/mod.rs")), ["vision"]);
    assert_eq!(module_path(Path::new("checks.rs")), ["checks"]);
    assert!(module_path(Path::new("lib.rs")).is_empty());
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
