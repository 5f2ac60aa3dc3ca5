//! The library's modules depend on each other in one direction only: no module imports a module
//! that imports it back, directly or through others. The graph is read from the sources (every
//! `crate::module` path outside comments, including grouped `use crate::{a::…, b}`), so a new
//! cycle fails this test the moment it is written. Each module also uses only modules of its own
//! layer or lower ones, the layers of the README's Layout section ([`LAYERS`]).

mod common;

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

type Graph = BTreeMap<String, BTreeSet<String>>;

/// The README's layers, lowest first.
const LAYERS: [&[&str]; 6] = [
    &["error", "limits", "rng", "log", "io", "materials", "metrics"],
    &["vdb", "volume"],
    &["generate", "filters", "surface", "transport"],
    &["nn", "stencil", "repnet", "rpnn"],
    &["picture", "evaluation"],
    &["optimize"],
];

fn layer_of(module: &str) -> Option<usize> {
    LAYERS.iter().position(|layer| layer.contains(&module))
}

/// The top-level module a source file belongs to: `lib/src/io/npy.rs` → `io`, `volume.rs` → `volume`.
fn module_of(relative: &Path) -> Option<String> {
    let first = relative.components().next()?.as_os_str().to_str()?;
    let name = first.strip_suffix(".rs").unwrap_or(first);
    (name != "lib").then(|| name.to_string())
}

/// The top-level modules named by `crate::` paths in one line of code.
fn referenced_modules(code: &str, out: &mut BTreeSet<String>) {
    let ident = |s: &str| s.chars().take_while(|c| c.is_alphanumeric() || *c == '_').collect::<String>();
    let mut rest = code;
    while let Some(at) = rest.find("crate::") {
        // `super::crate::` cannot occur; a preceding identifier character means another path
        // (`printvol_crate::`), which we do not have, so no further check is needed.
        rest = &rest[at + "crate::".len()..];
        if let Some(group) = rest.strip_prefix('{') {
            // Top-level names of a group: split at depth-0 commas.
            let mut depth = 0usize;
            let mut item = String::new();
            for c in group.chars() {
                match c {
                    '{' => depth += 1,
                    '}' if depth == 0 => break,
                    '}' => depth -= 1,
                    ',' if depth == 0 => {
                        out.insert(ident(item.trim()));
                        item.clear();
                        continue;
                    }
                    _ => {}
                }
                if depth == 0 || c != '{' {
                    item.push(c);
                }
            }
            out.insert(ident(item.trim()));
        } else {
            out.insert(ident(rest));
        }
    }
}

/// The code of a line without its `//` comment (string literals holding `//` do not name modules).
fn code_part(line: &str) -> &str {
    match line.find("//") {
        Some(at) => &line[..at],
        None => line,
    }
}

fn library_graph(src: &Path) -> Graph {
    let mut graph = Graph::new();
    let mut stack = vec![src.to_path_buf()];
    while let Some(dir) = stack.pop() {
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                stack.push(path);
                continue;
            }
            if path.extension().is_none_or(|e| e != "rs") {
                continue;
            }
            let relative = path.strip_prefix(src).unwrap();
            let Some(module) = module_of(relative) else { continue };
            let text = std::fs::read_to_string(&path).unwrap();
            let mut used = BTreeSet::new();
            // Lines of a multi-line `use crate::{…}` are joined so that the group is seen whole.
            let code: String = text.lines().map(code_part).collect::<Vec<_>>().join(" ");
            referenced_modules(&code, &mut used);
            let deps = graph.entry(module.clone()).or_default();
            for m in used {
                if !m.is_empty() && m != module && m != "Error" && m != "Result" {
                    deps.insert(m);
                }
            }
        }
    }
    graph
}

/// The modules in dependency order (each after everything it uses), or a cycle.
fn layers(graph: &Graph) -> Result<Vec<String>, Vec<String>> {
    #[derive(Clone, Copy, PartialEq)]
    enum Mark {
        Open,
        Done,
    }
    fn visit(
        m: &str,
        graph: &Graph,
        marks: &mut BTreeMap<String, Mark>,
        path: &mut Vec<String>,
        order: &mut Vec<String>,
    ) -> Result<(), Vec<String>> {
        match marks.get(m) {
            Some(Mark::Done) => return Ok(()),
            Some(Mark::Open) => {
                let start = path.iter().position(|p| p == m).unwrap();
                let mut cycle = path[start..].to_vec();
                cycle.push(m.to_string());
                return Err(cycle);
            }
            None => {}
        }
        marks.insert(m.to_string(), Mark::Open);
        path.push(m.to_string());
        for d in graph.get(m).into_iter().flatten() {
            visit(d, graph, marks, path, order)?;
        }
        path.pop();
        marks.insert(m.to_string(), Mark::Done);
        order.push(m.to_string());
        Ok(())
    }
    let mut marks = BTreeMap::new();
    let mut order = Vec::new();
    for m in graph.keys() {
        visit(m, graph, &mut marks, &mut Vec::new(), &mut order)?;
    }
    Ok(order)
}

#[test]
fn library_modules_form_no_cycle() {
    let graph = library_graph(&common::repo_root().join("lib/src"));
    assert!(graph.len() >= 15, "found only {} modules: is the parser broken? {graph:?}", graph.len());
    // The graph must hold edges we know are there, or the parser sees nothing.
    for (from, to) in [("volume", "io"), ("rpnn", "stencil"), ("repnet", "stencil"), ("picture", "metrics")] {
        assert!(graph[from].contains(to), "expected {from} → {to} in {:?}", graph[from]);
    }
    match layers(&graph) {
        Ok(order) => println!("dependency order, lowest first: {}", order.join(", ")),
        Err(cycle) => panic!("module cycle: {}", cycle.join(" → ")),
    }
    let mut upward = Vec::new();
    for (from, deps) in &graph {
        let Some(l) = layer_of(from) else { panic!("module {from} is in no layer: add it to LAYERS and the README") };
        for to in deps {
            match layer_of(to) {
                Some(m) if m > l => upward.push(format!("{from} (layer {}) uses {to} (layer {})", l + 1, m + 1)),
                Some(_) => {}
                None => panic!("module {to} (used by {from}) is in no layer: add it to LAYERS and the README"),
            }
        }
    }
    assert!(upward.is_empty(), "dependencies that go up the layers: {upward:?}");
}

#[test]
fn the_parser_sees_grouped_imports_and_the_check_finds_cycles() {
    let mut used = BTreeSet::new();
    referenced_modules("use crate::{Error, io::{npy, json}, volume::Volume}; let x = crate::rng::Pcg;", &mut used);
    let names: Vec<_> = used.into_iter().collect();
    assert_eq!(names, ["Error", "io", "rng", "volume"]);
    assert_eq!(code_part("use crate::io; // crate::volume"), "use crate::io; ");
    let mut graph = Graph::new();
    graph.entry("a".into()).or_default().insert("b".into());
    graph.entry("b".into()).or_default().insert("c".into());
    graph.entry("c".into()).or_default().insert("a".into());
    assert_eq!(layers(&graph).unwrap_err(), ["a", "b", "c", "a"]);
    graph.get_mut("c").unwrap().clear();
    assert_eq!(layers(&graph).unwrap(), ["c", "b", "a"]);
}
