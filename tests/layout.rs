//! The tree's layout rules, checked on the sources themselves:
//!
//! - no module of a crate imports a module that imports it back (directly
//!   or through others): each crate's modules form a graph without cycles;
//! - the crates depend on each other in one direction only: the kernel
//!   crate on no other Phitrace crate, the protocol crate on the kernel
//!   crate, the coprocessor on those two, never on host code.
//!
//! A module's edges are the `crate::` and `super::` paths of its code (uses
//! and inline paths), resolved to the longest module path that exists;
//! `pub use` re-exports are a facade, not a use, and are left out.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Every `.rs` file under `dir`.
fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            rust_files(&path, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
}

/// The module path of a file below a crate's `src`: `render/device/mic.rs`
/// is `render::device::mic`, a `mod.rs` is its folder, the root is "".
fn module_of(src: &Path, file: &Path, root_file: &str) -> String {
    let rel = file.strip_prefix(src).unwrap();
    let mut parts: Vec<String> = rel.iter().map(|p| p.to_string_lossy().into_owned()).collect();
    let last = parts.pop().unwrap();
    if last != "mod.rs" && last != root_file {
        parts.push(last.trim_end_matches(".rs").to_string());
    }
    parts.join("::")
}

/// The code of a file without comments, without `pub use` lines and
/// without its unit tests (a `#[cfg(test)]` module at the end of the file,
/// whose `super` is the file's module itself).
fn code(text: &str) -> String {
    let mut out = String::new();
    let mut in_pub_use = false;
    for line in text.lines() {
        if line.starts_with("#[cfg(test)]") {
            break;
        }
        let line = line.split("//").next().unwrap_or("");
        let t = line.trim_start();
        if t.starts_with("pub use ") || t.starts_with("pub(crate) use ") || t.starts_with("pub(super) use ") {
            in_pub_use = !t.contains(';');
            continue;
        }
        if in_pub_use {
            in_pub_use = !t.contains(';');
            continue;
        }
        out.push_str(line);
        out.push('\n');
    }
    out
}

/// The paths starting with `crate::` or `super::` in `code`, with braces
/// expanded one level (`crate::a::{b, c::d}` gives `a::b` and `a::c::d`),
/// relative to the crate root.
fn paths(code: &str, module: &str) -> Vec<String> {
    let mut found = Vec::new();
    let bytes = code.as_bytes();
    for start in ["crate::", "super::"] {
        let mut at = 0;
        while let Some(i) = code[at..].find(start) {
            let i = at + i;
            at = i + start.len();
            if i > 0 && (bytes[i - 1].is_ascii_alphanumeric() || bytes[i - 1] == b'_' || bytes[i - 1] == b':') {
                continue;
            }
            // The base module: the crate root, or the parent of `module` for each `super::`.
            let mut base: Vec<&str> =
                if start == "crate::" { Vec::new() } else { module.split("::").filter(|s| !s.is_empty()).collect() };
            let mut rest = &code[i..];
            if start == "crate::" {
                rest = &rest["crate::".len()..];
            } else {
                while let Some(r) = rest.strip_prefix("super::") {
                    base.pop();
                    rest = r;
                }
            }
            let prefix: String = rest.chars().take_while(|c| c.is_alphanumeric() || *c == '_' || *c == ':').collect();
            let prefix = prefix.trim_end_matches(':');
            let join = |tail: &str| {
                let mut p: Vec<&str> = base.clone();
                p.extend(tail.split("::").filter(|s| !s.is_empty()));
                p.join("::")
            };
            let after = &rest[prefix.len()..];
            if let Some(group) = after.strip_prefix("::{").or_else(|| after.strip_prefix('{')) {
                let group = &group[..group.find('}').unwrap_or(group.len())];
                for item in group.split(',') {
                    let item = item.trim().split(" as ").next().unwrap_or("").trim();
                    let item = item.split("::{").next().unwrap_or(item);
                    found.push(join(&format!("{prefix}::{item}")));
                }
            } else {
                found.push(join(prefix));
            }
        }
    }
    found
}

/// The longest module of `modules` that `path` starts with.
fn resolve<'m>(path: &str, modules: &'m BTreeSet<String>) -> Option<&'m String> {
    let parts: Vec<&str> = path.split("::").collect();
    (0..=parts.len()).rev().find_map(|n| modules.get(&parts[..n].join("::")))
}

/// A cycle in `edges`, if there is one, as the modules along it.
fn find_cycle(edges: &BTreeMap<String, BTreeSet<String>>) -> Option<Vec<String>> {
    fn visit(
        m: &str,
        edges: &BTreeMap<String, BTreeSet<String>>,
        state: &mut BTreeMap<String, u8>,
        stack: &mut Vec<String>,
    ) -> Option<Vec<String>> {
        state.insert(m.to_string(), 1);
        stack.push(m.to_string());
        for n in edges.get(m).into_iter().flatten() {
            match state.get(n.as_str()).copied().unwrap_or(0) {
                1 => {
                    let from = stack.iter().position(|s| s == n).unwrap();
                    let mut cycle = stack[from..].to_vec();
                    cycle.push(n.clone());
                    return Some(cycle);
                }
                0 => {
                    if let Some(c) = visit(n, edges, state, stack) {
                        return Some(c);
                    }
                }
                _ => {}
            }
        }
        stack.pop();
        state.insert(m.to_string(), 2);
        None
    }
    let mut state = BTreeMap::new();
    for m in edges.keys() {
        if state.get(m.as_str()).copied().unwrap_or(0) == 0 {
            if let Some(c) = visit(m, edges, &mut state, &mut Vec::new()) {
                return Some(c);
            }
        }
    }
    None
}

/// The module graph of one crate: its files (filtered) under `src`.
fn module_graph(src: &Path, root_file: &str, keep: impl Fn(&Path) -> bool) -> BTreeMap<String, BTreeSet<String>> {
    let mut files = Vec::new();
    rust_files(src, &mut files);
    files.retain(|f| keep(f.strip_prefix(src).unwrap()));
    let modules: BTreeSet<String> = files.iter().map(|f| module_of(src, f, root_file)).collect();
    let mut edges: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for f in &files {
        let m = module_of(src, f, root_file);
        let text = std::fs::read_to_string(f).unwrap();
        for p in paths(&code(&text), &m) {
            if let Some(target) = resolve(&p, &modules) {
                if *target != m && !target.is_empty() {
                    edges.entry(m.clone()).or_default().insert(target.clone());
                }
            }
        }
        edges.entry(m).or_default();
    }
    edges
}

#[test]
fn modules_import_without_cycles() {
    let r = root();
    let is_bin = |p: &Path| p == Path::new("main.rs") || p.starts_with("cli");
    let crates: Vec<(&str, BTreeMap<String, BTreeSet<String>>)> = vec![
        ("phitrace (library)", module_graph(&r.join("host/src"), "lib.rs", |p| !is_bin(p))),
        ("phitrace (binary)", module_graph(&r.join("host/src"), "main.rs", is_bin)),
        ("phitrace-shared", module_graph(&r.join("shared/src"), "lib.rs", |_| true)),
        ("phitrace-protocol", module_graph(&r.join("shared/protocol/src"), "lib.rs", |_| true)),
        ("phitrace-coprocessor", module_graph(&r.join("coprocessor/src"), "lib.rs", |_| true)),
    ];
    for (name, edges) in &crates {
        assert!(edges.len() > 2 || !name.starts_with("phitrace ("), "{name}: no modules found");
        if let Some(cycle) = find_cycle(edges) {
            panic!("{name}: modules import each other: {}", cycle.join(" -> "));
        }
    }
}

/// The check finds a cycle where there is one, and resolves `super::` and
/// grouped paths (so that it cannot pass by seeing nothing).
#[test]
fn the_cycle_check_sees_cycles() {
    let a = code("use crate::b::{Thing, c::Other};\npub use crate::d::X;\nfn f() { super::e::g(); }\n");
    let mut found = paths(&a, "x::a");
    found.sort();
    assert_eq!(found, ["b::Thing", "b::c::Other", "x::e::g"]);
    let mut edges = BTreeMap::new();
    edges.insert("a".to_string(), BTreeSet::from(["b".to_string()]));
    edges.insert("b".to_string(), BTreeSet::from(["c".to_string()]));
    edges.insert("c".to_string(), BTreeSet::from(["a".to_string()]));
    assert_eq!(find_cycle(&edges), Some(vec!["a".into(), "b".into(), "c".into(), "a".into()]));
    edges.get_mut("c").unwrap().clear();
    assert_eq!(find_cycle(&edges), None);
    // The library's graph has the edges the code has: the mic device uses the offload client.
    let lib = module_graph(&root().join("host/src"), "lib.rs", |p| !p.starts_with("cli") && p != Path::new("main.rs"));
    assert!(lib["render::device::mic"].contains("offload"), "{:?}", lib["render::device::mic"]);
}

/// The Phitrace crates each depends on, from its manifest.
fn phitrace_dependencies(manifest: &str) -> BTreeSet<String> {
    let text = std::fs::read_to_string(root().join(manifest)).unwrap();
    let doc: toml::Table = text.parse().unwrap();
    let mut deps = BTreeSet::new();
    for table in ["dependencies", "dev-dependencies", "build-dependencies"] {
        if let Some(t) = doc.get(table).and_then(|t| t.as_table()) {
            deps.extend(t.keys().filter(|k| k.starts_with("phitrace")).cloned());
        }
    }
    deps
}

#[test]
fn crates_depend_in_one_direction() {
    let set = |v: &[&str]| v.iter().map(|s| s.to_string()).collect::<BTreeSet<String>>();
    assert_eq!(phitrace_dependencies("shared/Cargo.toml"), set(&[]), "the kernel crate depends on no other");
    assert_eq!(phitrace_dependencies("shared/protocol/Cargo.toml"), set(&["phitrace-shared"]));
    assert_eq!(
        phitrace_dependencies("coprocessor/Cargo.toml"),
        set(&["phitrace-protocol", "phitrace-shared"]),
        "the coprocessor reaches no host code"
    );
}
