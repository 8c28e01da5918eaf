//! The crate's modules import each other without a circle: every `crate::` and `super::` path
//! in `src/` and `crates/obslearn-core/src/` (tests excluded) is an edge from its file's module
//! to the module it names, and the graph has no cycle. A circle makes two modules one in all
//! but name: change one, and the other moves.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

/// `world::observation` for `<src>/world/observation.rs`, `world` for `<src>/world/mod.rs`.
fn module_of(path: &Path, src: &Path) -> String {
    let relative = path.strip_prefix(src).unwrap().with_extension("");
    let mut parts: Vec<String> = relative
        .iter()
        .map(|p| p.to_string_lossy().into_owned())
        .collect();
    if parts.last().is_some_and(|p| p == "mod") {
        parts.pop();
    }
    parts.join("::")
}

fn rust_files(dir: &Path, out: &mut Vec<std::path::PathBuf>) {
    for entry in std::fs::read_dir(dir).unwrap().flatten() {
        let path = entry.path();
        if path.is_dir() {
            rust_files(&path, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
}

/// The module paths after each `prefix` in `code` (`crate::sweep::job::X` gives `sweep::job::X`;
/// `super::{a2c, a3c}` gives `a2c` and `a3c`).
fn paths_after(code: &str, prefix: &str) -> Vec<Vec<String>> {
    let is_path = |c: char| c.is_alphanumeric() || c == '_' || c == ':';
    let mut out = Vec::new();
    for (at, _) in code.match_indices(prefix) {
        if code[..at].ends_with(|c: char| c.is_alphanumeric() || c == '_') {
            continue;
        }
        let rest = &code[at + prefix.len()..];
        let end = rest.find(|c: char| !is_path(c)).unwrap_or(rest.len());
        let head: Vec<String> = rest[..end]
            .split("::")
            .filter(|s| !s.is_empty())
            .map(str::to_owned)
            .collect();
        let group = rest[end..]
            .strip_prefix('{')
            .and_then(|g| g.find('}').map(|close| &g[..close]));
        match group {
            // One level of braces: each item's leading path (an inner brace keeps its head).
            Some(items) => {
                for item in items.split(',') {
                    let item = item.trim();
                    let tail = &item[..item.find(|c: char| !is_path(c)).unwrap_or(item.len())];
                    let mut path = head.clone();
                    path.extend(tail.split("::").filter(|s| !s.is_empty()).map(str::to_owned));
                    out.push(path);
                }
            }
            None => out.push(head),
        }
    }
    out
}

/// The longest prefix of `path` that is a module of the crate.
fn module_named(path: &[String], modules: &BTreeSet<String>) -> Option<String> {
    (1..=path.len())
        .rev()
        .map(|n| path[..n].join("::"))
        .find(|m| modules.contains(m))
}

#[test]
fn no_module_imports_itself_through_others() {
    // The harness and the core it re-exports (`crate::world` in the harness is the core's
    // `world`), read as one module tree.
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut files = Vec::new();
    for src in [root.join("src"), root.join("crates/obslearn-core/src")] {
        let mut found = Vec::new();
        rust_files(&src, &mut found);
        files.extend(found.into_iter().map(|file| (module_of(&file, &src), file)));
    }
    let modules: BTreeSet<String> = files.iter().map(|(module, _)| module.clone()).collect();
    let mut imports: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for (module, file) in &files {
        let module = module.clone();
        let text = std::fs::read_to_string(file).unwrap();
        let code = text.split("#[cfg(test)]").next().unwrap();
        let parent: Vec<&str> = module.split("::").collect();
        let parent = &parent[..parent.len().saturating_sub(1)];
        let mut named: Vec<Vec<String>> = paths_after(code, "crate::");
        for path in paths_after(code, "super::") {
            named.push(parent.iter().map(|s| s.to_string()).chain(path).collect());
        }
        // A re-export (`pub use agent::Agent;` in learner/mod.rs) is an edge from the module to
        // its child, so a circle through a re-exported name shows too.
        for path in paths_after(code, "pub use ") {
            let mut child: Vec<String> = module
                .split("::")
                .filter(|s| !s.is_empty())
                .map(str::to_owned)
                .collect();
            child.extend(path);
            named.push(child);
        }
        let edges = imports.entry(module.clone()).or_default();
        for path in named {
            // A module naming its own parent reads the parent's re-exports, not a circle.
            if let Some(target) = module_named(&path, &modules)
                .filter(|t| *t != module && !module.starts_with(&format!("{t}::")) && !t.is_empty())
            {
                edges.insert(target);
            }
        }
    }
    assert!(
        imports.len() > 20,
        "read the crate's modules: {:?}",
        imports.keys()
    );
    // Depth-first search; a module met again while still on the path closes a circle.
    fn visit<'a>(
        module: &'a str,
        imports: &'a BTreeMap<String, BTreeSet<String>>,
        path: &mut Vec<&'a str>,
        done: &mut BTreeSet<&'a str>,
    ) {
        if let Some(at) = path.iter().position(|m| *m == module) {
            panic!("an import circle: {} -> {module}", path[at..].join(" -> "));
        }
        if !done.insert(module) {
            return;
        }
        path.push(module);
        for next in imports.get(module).into_iter().flatten() {
            visit(next, imports, path, done);
        }
        path.pop();
    }
    let mut done = BTreeSet::new();
    for module in imports.keys() {
        visit(module, &imports, &mut Vec::new(), &mut done);
    }
}
