//! The shape of the code, checked so that it stays readable (issue #11): no
//! function in the workspace over 150 lines, none in the estimator's per-image
//! path over 80, and the estimator's conductor and the rendered run's module
//! under 700 lines each.
//!
//! Functions are found in rustfmt-formatted sources: a line that declares an
//! `fn` and the first later line holding only `}` at the same indentation.
//! `cargo test --release --test code_shape -- --nocapture` prints the longest.

use std::path::{Path, PathBuf};

/// One function: file, name, first line (1-based) and length in lines.
#[derive(Debug, Clone)]
struct FnSpan {
    file: String,
    name: String,
    line: usize,
    len: usize,
}

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for e in entries.flatten() {
        let p = e.path();
        let name = e.file_name();
        let name = name.to_string_lossy();
        if p.is_dir() {
            if name != "target" && !name.starts_with('.') {
                rust_files(&p, out);
            }
        } else if name.ends_with(".rs") {
            out.push(p);
        }
    }
}

fn indent_of(line: &str) -> usize {
    line.len() - line.trim_start().len()
}

/// The name of the function a line declares, if it declares one.
fn declared_fn(line: &str) -> Option<String> {
    let mut rest = line.trim_start();
    for prefix in [
        "pub(crate) ",
        "pub(super) ",
        "pub ",
        "const ",
        "async ",
        "unsafe ",
        "extern \"C\" ",
    ] {
        if let Some(r) = rest.strip_prefix(prefix) {
            rest = r;
        }
    }
    let rest = rest.strip_prefix("fn ")?;
    let name: String = rest
        .chars()
        .take_while(|c| c.is_alphanumeric() || *c == '_')
        .collect();
    (!name.is_empty()).then_some(name)
}

fn functions(path: &Path, root: &Path) -> Vec<FnSpan> {
    let text = std::fs::read_to_string(path).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    let file = path
        .strip_prefix(root)
        .unwrap_or(path)
        .display()
        .to_string();
    let mut out = Vec::new();
    for (i, line) in lines.iter().enumerate() {
        let Some(name) = declared_fn(line) else {
            continue;
        };
        let ind = indent_of(line);
        let t = line.trim_end();
        if t.ends_with('}') && t.contains('{') {
            out.push(FnSpan {
                file: file.clone(),
                name,
                line: i + 1,
                len: 1,
            });
            continue;
        }
        for (j, l) in lines.iter().enumerate().skip(i + 1) {
            let lt = l.trim_end();
            if lt.trim().is_empty() {
                continue;
            }
            if indent_of(l) < ind || (indent_of(l) == ind && lt.trim_start().starts_with("fn ")) {
                break; // a declaration without a body (trait item)
            }
            if indent_of(l) == ind && lt.trim_start() == "}" {
                out.push(FnSpan {
                    file: file.clone(),
                    name: name.clone(),
                    line: i + 1,
                    len: j - i + 1,
                });
                break;
            }
        }
    }
    out
}

fn workspace() -> (PathBuf, Vec<FnSpan>) {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let mut files = Vec::new();
    for dir in [
        "src",
        "sim",
        "estimator",
        "render",
        "frontend",
        "tests",
        "benches",
    ] {
        rust_files(&root.join(dir), &mut files);
    }
    files.sort();
    let spans = files.iter().flat_map(|f| functions(f, &root)).collect();
    (root, spans)
}

/// Where the functions one image passes through live: the estimator
/// (`feed_frame` and everything it calls), the renderer, the front end's
/// tracker and keyframe database, and the test bed's feed loop and rendered
/// pipeline. (The whole of each file is held to the bound.)
const PER_IMAGE_FILES: &[&str] = &[
    "estimator/src/",
    "render/src/",
    "frontend/src/tracker.rs",
    "frontend/src/features.rs",
    "frontend/src/database.rs",
    "src/runner.rs",
    "src/rendered/",
];

#[test]
fn no_function_over_150_lines() {
    let (_, mut spans) = workspace();
    spans.sort_by_key(|s| std::cmp::Reverse(s.len));
    for s in spans.iter().take(12) {
        eprintln!("{:4} lines  {}:{}  {}", s.len, s.file, s.line, s.name);
    }
    assert!(spans.len() > 500, "only {} functions found", spans.len());
    let long: Vec<_> = spans.iter().filter(|s| s.len > 150).collect();
    assert!(long.is_empty(), "functions over 150 lines: {long:#?}");
}

#[test]
fn per_image_functions_under_80_lines() {
    let (_, mut spans) = workspace();
    spans.retain(|s| PER_IMAGE_FILES.iter().any(|p| s.file.starts_with(p)));
    spans.sort_by_key(|s| std::cmp::Reverse(s.len));
    for s in spans.iter().take(8) {
        eprintln!("{:4} lines  {}:{}  {}", s.len, s.file, s.line, s.name);
    }
    let long: Vec<_> = spans.iter().filter(|s| s.len > 80).collect();
    assert!(
        long.is_empty(),
        "estimator functions over 80 lines: {long:#?}"
    );
}

#[test]
fn conductor_modules_under_700_lines() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    for f in ["estimator/src/estimator.rs", "src/rendered/mod.rs"] {
        let n = std::fs::read_to_string(root.join(f))
            .unwrap_or_else(|e| panic!("{f}: {e}"))
            .lines()
            .count();
        eprintln!("{f}: {n} lines");
        assert!(n <= 700, "{f} has {n} lines");
    }
}

#[test]
fn scanner_finds_functions_and_their_ends() {
    let dir = std::env::temp_dir().join(format!("code_shape_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let f = dir.join("x.rs");
    std::fs::write(
        &f,
        "pub fn a() {\n    let x = 1;\n    {\n    }\n}\n\ntrait T {\n    fn b(&self);\n    fn c(&self) -> u8 {\n        3\n    }\n}\nfn d() { }\n",
    )
    .unwrap();
    let spans = functions(&f, &dir);
    let got: Vec<(String, usize)> = spans.iter().map(|s| (s.name.clone(), s.len)).collect();
    assert_eq!(
        got,
        vec![("a".into(), 5), ("c".into(), 3), ("d".into(), 1)],
        "{spans:?}"
    );
    std::fs::remove_dir_all(&dir).ok();
}
