//! The library's modules stand on floors, and a module uses only what stands below it (or its own
//! submodules): the basics (errors, limits, files, the grasp geometry, a network's input words, the RNG,
//! the median, progress reporting, output claiming, PyTorch files), then the metric and the decoder,
//! the networks and the npz reader, the datasets, the protocols, the loader of models, scoring a
//! dataset (`eval`), the view pipeline, the predictor, training, drawing, and at the top the commands'
//! engines (`bench`, `reproduce`). The command line (`src/cli/`) stands on all of it. docs/architecture.md
//! draws the same picture; a second test names the lines the networks must never cross.
//! This test reads every library file's `crate::<module>` paths (tests excluded) and fails on an arrow
//! that points up or sideways, or on a module the table does not place.

use std::collections::BTreeMap;

const FLOORS: &[&[&str]] = &[
    &["allocator", "clock", "error", "files", "limits", "threads"],
    &[
        "grasp",
        "input",
        "rng",
        "stats",
        "progress",
        "output",
        "interrupt",
        "torch_file",
        "onnx",
    ],
    &["metric", "decode", "lock"],
    &["model", "npz"],
    &["dataset"],
    &["protocol", "camera"],
    &["loader"],
    &["eval"],
    &["pipeline"],
    &["predictor"],
    &["train"],
    &["visualize"],
    &["bench", "reproduce"],
];

/// Lines that must hold whatever the floors become: the networks know no data, protocol, scoring,
/// training or loading (docs/architecture.md).
const FORBIDDEN: &[(&str, &[&str])] = &[(
    "model",
    &[
        "pipeline",
        "protocol",
        "Protocol",
        "dataset",
        "train",
        "eval",
        "loader",
        "predictor",
    ],
)];

/// Items of the crate root everyone may use (`crate::Result`, `crate::VERSION`, ...).
const ROOT_ITEMS: &[&str] = &["Result", "Error", "VERSION", "GIT_COMMIT", "build_id"];

fn floor(module: &str) -> Option<usize> {
    FLOORS.iter().position(|f| f.contains(&module))
}

#[test]
fn every_module_uses_only_what_stands_below_it() {
    let src = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut wrong: BTreeMap<String, Vec<String>> = BTreeMap::new();
    for entry in walkdir::WalkDir::new(&src).sort_by_file_name() {
        let entry = entry.unwrap();
        let rel = entry
            .path()
            .strip_prefix(&src)
            .unwrap()
            .to_string_lossy()
            .replace('\\', "/");
        if !rel.ends_with(".rs") || rel.starts_with("cli/") || rel == "main.rs" || rel == "lib.rs" {
            continue;
        }
        let module = rel
            .split('/')
            .next()
            .unwrap()
            .trim_end_matches(".rs")
            .to_string();
        let Some(own) = floor(&module) else {
            wrong
                .entry(rel)
                .or_default()
                .push(format!("{module} is on no floor"));
            continue;
        };
        let text = std::fs::read_to_string(entry.path()).unwrap();
        let code = text.split("#[cfg(test)]").next().unwrap();
        for name in used_modules(code) {
            if name == module || ROOT_ITEMS.contains(&name.as_str()) {
                continue;
            }
            match floor(&name) {
                Some(f) if f < own => {}
                Some(_) => wrong
                    .entry(rel.clone())
                    .or_default()
                    .push(format!("uses {name}")),
                None => wrong
                    .entry(rel.clone())
                    .or_default()
                    .push(format!("uses {name}, on no floor")),
            }
        }
    }
    for list in wrong.values_mut() {
        list.dedup();
    }
    assert!(
        wrong.is_empty(),
        "arrows that do not point down: {wrong:#?}"
    );
}

/// The crate root stands on the lowest floor: what it re-exports (`pub use`) and what its own items use
/// come from the basics alone, so every module may use the root without an arrow pointing up.
#[test]
fn the_crate_root_uses_only_the_lowest_floor() {
    let lib = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("src/lib.rs");
    let text = std::fs::read_to_string(lib).unwrap();
    let mut wrong = Vec::new();
    for line in text.lines().filter(|l| l.starts_with("pub use ")) {
        let module = line["pub use ".len()..]
            .split("::")
            .next()
            .unwrap_or_default()
            .trim_start_matches("crate::");
        if floor(module) != Some(0) {
            wrong.push(line.to_string());
        }
    }
    for name in used_modules(&text) {
        if floor(&name).is_some_and(|f| f > 0) {
            wrong.push(format!("uses {name}"));
        }
    }
    assert!(
        wrong.is_empty(),
        "the root reaches above the lowest floor: {wrong:#?}"
    );
}

#[test]
fn the_networks_name_no_data_protocol_training_or_loading() {
    let src = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut crossed = Vec::new();
    for (module, banned) in FORBIDDEN {
        for entry in walkdir::WalkDir::new(src.join(module)).sort_by_file_name() {
            let entry = entry.unwrap();
            if entry.path().extension().is_none_or(|e| e != "rs") {
                continue;
            }
            // Tests included: a network's own tests must not need the layers above it either.
            let text = std::fs::read_to_string(entry.path()).unwrap();
            for name in used_modules(&text) {
                if banned.contains(&name.as_str()) {
                    crossed.push(format!("{}: uses {name}", entry.path().display()));
                }
            }
        }
    }
    assert!(crossed.is_empty(), "forbidden lines crossed: {crossed:#?}");
}

/// The first path segment after each `crate::`, and each of a `crate::{a, b::c}` group's.
fn used_modules(code: &str) -> Vec<String> {
    let ident = |s: &str| -> String {
        s.trim_start()
            .chars()
            .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
            .collect()
    };
    let mut out = Vec::new();
    for (i, _) in code.match_indices("crate::") {
        let rest = &code[i + 7..];
        if let Some(group) = rest.strip_prefix('{') {
            let inner = &group[..group.find('}').unwrap_or(group.len())];
            out.extend(inner.split(',').map(ident).filter(|n| !n.is_empty()));
        } else {
            out.push(ident(rest));
        }
    }
    out.sort();
    out.dedup();
    out
}

/// No two files of one folder import each other, however indirectly: within each module folder of
/// `src/` (siblings named `super::<file>`) and in `python/src` (siblings named `crate::<file>`), the
/// files' uses form no circle.
#[test]
fn no_import_circles_among_sibling_files() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut folders: Vec<(std::path::PathBuf, &str)> = vec![(root.join("python/src"), "crate::")];
    for entry in walkdir::WalkDir::new(root.join("src")).min_depth(1) {
        let entry = entry.unwrap();
        if entry.file_type().is_dir() {
            folders.push((entry.path().to_path_buf(), "super::"));
        }
    }
    let mut circles = Vec::new();
    for (folder, prefix) in &folders {
        let mut uses: BTreeMap<String, Vec<String>> = BTreeMap::new();
        let files: Vec<String> = std::fs::read_dir(folder)
            .unwrap()
            .filter_map(|e| e.ok())
            .filter_map(|e| {
                let name = e.file_name().to_string_lossy().into_owned();
                name.strip_suffix(".rs").map(String::from)
            })
            .filter(|n| n != "mod" && n != "lib")
            .collect();
        for file in &files {
            let text = std::fs::read_to_string(folder.join(format!("{file}.rs"))).unwrap();
            let code = text.split("#[cfg(test)]").next().unwrap();
            let named: Vec<String> = files
                .iter()
                .filter(|other| *other != file)
                .filter(|other| {
                    code.contains(&format!("{prefix}{other}::"))
                        || code.contains(&format!("{prefix}{{{other}"))
                        || code.contains(&format!("{prefix}{other};"))
                })
                .cloned()
                .collect();
            uses.insert(file.clone(), named);
        }
        // A circle is a file that reaches itself.
        for start in &files {
            let mut seen = std::collections::BTreeSet::new();
            let mut stack = uses[start].clone();
            while let Some(f) = stack.pop() {
                if &f == start {
                    circles.push(format!("{}: {start}", folder.display()));
                    break;
                }
                if seen.insert(f.clone()) {
                    stack.extend(uses[&f].iter().cloned());
                }
            }
        }
    }
    assert!(
        circles.is_empty(),
        "files that import themselves through others: {circles:#?}"
    );
}

/// No library or Python-module file is over 800 lines before its tests (clippy.toml keeps the
/// functions' limits: 100 lines, 7 arguments).
#[test]
fn no_file_is_over_800_lines() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut long = Vec::new();
    for folder in ["src", "python/src"] {
        for entry in walkdir::WalkDir::new(root.join(folder)) {
            let entry = entry.unwrap();
            if entry.path().extension().is_none_or(|e| e != "rs") {
                continue;
            }
            let text = std::fs::read_to_string(entry.path()).unwrap();
            let lines = text.split("#[cfg(test)]").next().unwrap().lines().count();
            if lines > 800 {
                long.push(format!("{}: {lines}", entry.path().display()));
            }
        }
    }
    assert!(long.is_empty(), "files over 800 lines: {long:#?}");
}
