//! No import cycle between the modules of pneumri-core or pneumri-rt (issue 10):
//! the `crate::MODULE` references of each source file (its unit tests left
//! out) form a directed graph that must be acyclic, so every module sits in a
//! layer above the ones it uses (docs/architecture.md).

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

/// The source without its `#[cfg(test)]` items (brace-matched, wherever they are).
fn without_test_modules(text: &str) -> String {
    let mut out = String::new();
    let mut rest = text;
    while let Some(i) = rest.find("#[cfg(test)]") {
        out.push_str(&rest[..i]);
        let after = &rest[i..];
        let Some(open) = after.find('{') else { return out };
        let mut depth = 0usize;
        let mut end = after.len();
        for (j, c) in after[open..].char_indices() {
            match c {
                '{' => depth += 1,
                '}' => {
                    depth -= 1;
                    if depth == 0 {
                        end = open + j + 1;
                        break;
                    }
                }
                _ => {}
            }
        }
        rest = &after[end..];
    }
    out.push_str(rest);
    out
}

/// module → the crate modules it refers to.
fn graph(src: &Path) -> BTreeMap<String, BTreeSet<String>> {
    let mut modules = BTreeMap::new();
    for entry in std::fs::read_dir(src).unwrap() {
        let path = entry.unwrap().path();
        let name = path.file_stem().unwrap().to_string_lossy().to_string();
        // a module is a file `name.rs` or a directory `name/` (mod.rs and its
        // submodules, taken together as one node)
        let files: Vec<std::path::PathBuf> = if path.is_dir() {
            std::fs::read_dir(&path).unwrap().map(|e| e.unwrap().path()).filter(|p| p.extension().is_some_and(|e| e == "rs")).collect()
        } else if path.extension().is_some_and(|e| e == "rs") && name != "lib" {
            vec![path.clone()]
        } else {
            continue;
        };
        // unit tests may use anything: they are not part of the layering
        let code: String = files.iter().map(|f| without_test_modules(&std::fs::read_to_string(f).unwrap())).collect();
        modules.insert(name, code);
    }
    let names: BTreeSet<String> = modules.keys().cloned().collect();
    modules
        .iter()
        .map(|(name, code)| {
            let mut deps = BTreeSet::new();
            for (i, _) in code.match_indices("crate::") {
                let rest = &code[i + "crate::".len()..];
                let ident: String = rest.chars().take_while(|c| c.is_alphanumeric() || *c == '_').collect();
                if ident != *name && names.contains(&ident) {
                    deps.insert(ident);
                }
            }
            // grouped imports: `use crate::{a, b::C}`
            for (i, _) in code.match_indices("crate::{") {
                let rest = &code[i + "crate::{".len()..];
                let group = &rest[..rest.find('}').unwrap_or(rest.len())];
                for part in group.split(',') {
                    let ident: String = part.trim().chars().take_while(|c| c.is_alphanumeric() || *c == '_').collect();
                    if ident != *name && names.contains(&ident) {
                        deps.insert(ident);
                    }
                }
            }
            (name.clone(), deps)
        })
        .collect()
}

/// A cycle of the graph, if there is one (depth-first search).
fn find_cycle(g: &BTreeMap<String, BTreeSet<String>>) -> Option<Vec<String>> {
    fn visit(n: &str, g: &BTreeMap<String, BTreeSet<String>>, state: &mut BTreeMap<String, u8>, stack: &mut Vec<String>) -> Option<Vec<String>> {
        state.insert(n.to_string(), 1);
        stack.push(n.to_string());
        for d in &g[n] {
            match state.get(d.as_str()).copied().unwrap_or(0) {
                1 => {
                    let from = stack.iter().position(|s| s == d).unwrap();
                    let mut cycle = stack[from..].to_vec();
                    cycle.push(d.clone());
                    return Some(cycle);
                }
                0 => {
                    if let Some(c) = visit(d, g, state, stack) {
                        return Some(c);
                    }
                }
                _ => {}
            }
        }
        stack.pop();
        state.insert(n.to_string(), 2);
        None
    }
    let mut state = BTreeMap::new();
    for n in g.keys() {
        if state.get(n.as_str()).copied().unwrap_or(0) == 0 {
            if let Some(c) = visit(n, g, &mut state, &mut Vec::new()) {
                return Some(c);
            }
        }
    }
    None
}

fn crate_src(name: &str) -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..").join(name).join("src")
}

#[test]
fn test_modules_are_cut_out_wherever_they_are() {
    let src = "use crate::a;\n#[cfg(test)]\nmod tests { use crate::b; fn f() { {} } }\npub fn g() { crate::c::h() }\n";
    let code = without_test_modules(src);
    assert!(code.contains("crate::a") && !code.contains("crate::b") && code.contains("crate::c"), "{code}");
}

#[test]
fn the_detector_finds_a_cycle() {
    let mut g = BTreeMap::new();
    g.insert("a".to_string(), BTreeSet::from(["b".to_string()]));
    g.insert("b".to_string(), BTreeSet::from(["c".to_string()]));
    g.insert("c".to_string(), BTreeSet::from(["a".to_string()]));
    assert_eq!(find_cycle(&g), Some(vec!["a".into(), "b".into(), "c".into(), "a".into()]));
    g.insert("c".to_string(), BTreeSet::new());
    assert_eq!(find_cycle(&g), None);
}

#[test]
fn pneumri_core_has_no_import_cycle() {
    let g = graph(&crate_src("pneumri-core"));
    assert!(g.len() > 10 && g["sim"].contains("step") && g["controller"].contains("pressure"), "{g:?}");
    assert_eq!(find_cycle(&g), None, "{g:#?}");
}

#[test]
fn pneumri_rt_has_no_import_cycle() {
    let g = graph(&crate_src("pneumri-rt"));
    assert!(g.len() > 8 && g["runner"].contains("signals"), "{g:?}");
    assert_eq!(find_cycle(&g), None, "{g:#?}");
}
