//! The house keeps its shape: no module of either crate imports one that imports it back, and
//! the library's three parts depend one way (`results` on `method` on `robot`).

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

/// Each module of the crate under `root` (by path, `a::b`) and the modules it names through
/// `crate::` or `super::`, outside its tests.
fn imports(root: &Path) -> BTreeMap<String, BTreeSet<String>> {
    let mut files = Vec::new();
    let mut dirs = vec![root.to_path_buf()];
    while let Some(d) = dirs.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() && p.file_name().unwrap() != "bin" {
                dirs.push(p);
            } else if p.extension().is_some_and(|x| x == "rs") {
                files.push(p);
            }
        }
    }
    let mut out = BTreeMap::new();
    for f in files {
        let rel = f.strip_prefix(root).unwrap().with_extension("");
        let parts: Vec<String> = rel
            .components()
            .map(|c| c.as_os_str().to_string_lossy().into_owned())
            .filter(|p| !matches!(p.as_str(), "mod" | "lib" | "main"))
            .collect();
        let text = std::fs::read_to_string(&f).unwrap();
        let code = text.split("#[cfg(test)]\nmod tests").next().unwrap();
        let mut named = BTreeSet::new();
        for (prefix, base) in [
            ("crate::", Vec::new()),
            ("super::", parts[..parts.len().saturating_sub(1)].to_vec()),
        ] {
            for (i, _) in code.match_indices(prefix) {
                let path: String = code[i + prefix.len()..]
                    .chars()
                    .take_while(|c| c.is_ascii_lowercase() || *c == '_' || *c == ':')
                    .collect();
                let mut full = base.clone();
                full.extend(path.split("::").filter(|s| !s.is_empty()).map(String::from));
                named.insert(full.join("::"));
            }
        }
        out.insert(parts.join("::"), named);
    }
    // Each name resolved to the longest module it starts with.
    let modules: BTreeSet<String> = out.keys().cloned().collect();
    out.into_iter()
        .map(|(m, named)| {
            let deps = named
                .iter()
                .filter_map(|n| {
                    let p: Vec<&str> = n.split("::").collect();
                    (1..=p.len())
                        .rev()
                        .map(|k| p[..k].join("::"))
                        .find(|c| modules.contains(c))
                })
                .filter(|d| *d != m && !d.is_empty())
                .collect();
            (m, deps)
        })
        .collect()
}

/// A module on a cycle, with the cycle, if there is one.
fn cycle(graph: &BTreeMap<String, BTreeSet<String>>) -> Option<Vec<String>> {
    fn visit(
        m: &str,
        graph: &BTreeMap<String, BTreeSet<String>>,
        path: &mut Vec<String>,
        done: &mut BTreeSet<String>,
    ) -> Option<Vec<String>> {
        if let Some(i) = path.iter().position(|p| p == m) {
            return Some(path[i..].to_vec());
        }
        if !done.insert(m.to_string()) {
            return None;
        }
        path.push(m.to_string());
        for d in graph.get(m).into_iter().flatten() {
            if let Some(c) = visit(d, graph, path, done) {
                return Some(c);
            }
        }
        path.pop();
        None
    }
    let mut done = BTreeSet::new();
    graph
        .keys()
        .find_map(|m| visit(m, graph, &mut Vec::new(), &mut done))
}

#[test]
fn no_module_imports_one_that_imports_it_back() {
    let here = Path::new(env!("CARGO_MANIFEST_DIR"));
    for root in ["src", "nodes/src"] {
        let graph = imports(&here.join(root));
        assert!(graph.len() > 10, "{root}: {} modules", graph.len());
        assert_eq!(cycle(&graph), None, "{root}");
    }
}

#[test]
fn the_three_parts_depend_one_way() {
    let graph = imports(&Path::new(env!("CARGO_MANIFEST_DIR")).join("src"));
    let rank = |m: &str| match m.split("::").next() {
        Some("robot") => Some(0),
        Some("method") => Some(1),
        Some("results") => Some(2),
        _ => None,
    };
    for (m, deps) in &graph {
        for d in deps {
            if let (Some(a), Some(b)) = (rank(m), rank(d)) {
                assert!(a >= b, "{m} imports {d}, a later part");
            }
        }
    }
}

#[test]
fn a_cycle_is_found() {
    let g: BTreeMap<String, BTreeSet<String>> = [("a", "b"), ("b", "c"), ("c", "a"), ("d", "a")]
        .into_iter()
        .map(|(m, d)| (m.to_string(), BTreeSet::from([d.to_string()])))
        .collect();
    let c = cycle(&g).expect("a cycle");
    assert_eq!(c.len(), 3, "{c:?}");
}
