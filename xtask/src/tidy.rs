//! `cargo xtask tidy`: repository rules that no compiler checks.
//!
//! - Crate dependency edges are exactly those allowed by the table in ARCHITECTURE.md
//!   (dependencies point inward to `umesh-core`; nothing depends on
//!   `umesh-cli` or `xtask`).
//! - Every Rust file opens with a `//!` header saying what it is.
//! - No test is switched off with the ignore attribute, and none expects a
//!   panic (errors are values: test the `Err`).
//! - Only `umesh-io` (and the binaries) may touch files from library code.
//! - `unsafe` appears only in `umesh-laplace/src/supernodal*`.
//! - Every library's `lib.rs` and the CLI's `main.rs` deny `unwrap`,
//!   `expect` and `panic!` outside tests (and libraries undocumented
//!   panics), so that no user input can reach a panic.

use anyhow::{Context, Result, bail};
use std::path::{Path, PathBuf};

/// Every library crate (what the binaries may use).
const LIBRARIES: &[&str] = &[
    "umesh-core",
    "umesh-subdiv",
    "umesh-laplace",
    "umesh-raster",
    "umesh-query",
    "umesh-bake",
    "umesh-lod",
    "umesh-eval",
    "umesh-opt",
    "umesh-io",
];

/// Internal crates each crate may depend on (ARCHITECTURE.md).
pub const ALLOWED_EDGES: &[(&str, &[&str])] = &[
    ("umesh-core", &[]),
    ("umesh-subdiv", &["umesh-core"]),
    ("umesh-laplace", &["umesh-core"]),
    ("umesh-raster", &["umesh-core"]),
    ("umesh-query", &["umesh-core"]),
    ("umesh-bake", &["umesh-core", "umesh-query"]),
    // LOD knows nothing of the optimizer (nor of baking).
    ("umesh-lod", &["umesh-core", "umesh-subdiv", "umesh-raster", "umesh-query"]),
    // Evaluation depends on no construction crate.
    ("umesh-eval", &["umesh-core", "umesh-raster", "umesh-query"]),
    (
        "umesh-opt",
        &[
            "umesh-core",
            "umesh-subdiv",
            "umesh-laplace",
            "umesh-raster",
            "umesh-query",
            "umesh-bake",
            "umesh-lod",
        ],
    ),
    ("umesh-io", &["umesh-core", "umesh-subdiv"]),
    ("umesh-cli", LIBRARIES),
    ("xtask", LIBRARIES),
];

/// Runs every tidy check over the workspace at `root`; the error lists every
/// violation found.
///
/// # Errors
/// When a rule is broken or a file cannot be read.
pub fn run(root: &Path) -> Result<()> {
    let mut problems = Vec::new();
    check_edges(root, &mut problems)?;
    for file in rust_files(root)? {
        let text = std::fs::read_to_string(&file)
            .with_context(|| format!("reading {}", file.display()))?;
        let rel = file.strip_prefix(root).unwrap_or(&file).display().to_string();
        check_file(&rel, &text, &mut problems);
    }
    for lib in LIBRARIES {
        let path = root.join(lib).join("src/lib.rs");
        if let Ok(text) = std::fs::read_to_string(&path)
            && !text.contains(&["#![deny(", NO_PANIC, ", clippy::missing_panics_doc)]"].concat())
        {
            problems.push(format!(
                "{lib}/src/lib.rs: must deny {NO_PANIC}, clippy::missing_panics_doc"
            ));
        }
    }
    let cli = std::fs::read_to_string(root.join("umesh-cli/src/main.rs")).unwrap_or_default();
    if !cli.contains(&["#![deny(", NO_PANIC, ")]"].concat()) {
        problems.push(format!("umesh-cli/src/main.rs: must deny {NO_PANIC}"));
    }
    if problems.is_empty() {
        Ok(())
    } else {
        bail!("tidy found {} problem(s):\n  {}", problems.len(), problems.join("\n  "))
    }
}

/// The lints that keep panics off every path from user input.
const NO_PANIC: &str = "clippy::unwrap_used, clippy::expect_used, clippy::panic";

/// The per-file rules; `rel` is the path from the workspace root.
fn check_file(rel: &str, text: &str, problems: &mut Vec<String>) {
    if !text.trim_start().starts_with("//!") {
        problems.push(format!("{rel}: does not open with a `//!` header"));
    }
    // Spelled in pieces so that this file does not trip its own rules.
    let ignore = ["#[", "ignore"].concat();
    let should_panic = ["#[", "should_panic"].concat();
    let unsafe_words =
        [["unsafe", " {"].concat(), ["unsafe", " fn"].concat(), ["unsafe", " impl"].concat()];
    let fs_words =
        [["std::", "fs"].concat(), ["File::", "open"].concat(), ["File::", "create"].concat()];
    let crate_name = rel.split('/').next().unwrap_or_default();
    let library_src = LIBRARIES.contains(&crate_name) && rel.contains("/src/");
    let may_touch_files = !library_src || crate_name == "umesh-io";
    let may_be_unsafe = rel.starts_with("umesh-laplace/src/supernodal");
    for (n, line) in text.lines().enumerate() {
        let code = line.split("//").next().unwrap_or_default();
        let at = || format!("{rel}:{}", n + 1);
        if line.trim_start().starts_with(&ignore) {
            problems.push(format!("{}: ignored test (fix it or delete it)", at()));
        }
        if line.trim_start().starts_with(&should_panic) {
            problems.push(format!("{}: a test that expects a panic (test the error value)", at()));
        }
        if !may_be_unsafe && unsafe_words.iter().any(|w| code.contains(w.as_str())) {
            problems.push(format!("{}: `unsafe` outside umesh-laplace/src/supernodal", at()));
        }
        if !may_touch_files && fs_words.iter().any(|w| code.contains(w.as_str())) {
            problems.push(format!("{}: file-system access in a library other than umesh-io", at()));
        }
    }
}

fn check_edges(root: &Path, problems: &mut Vec<String>) -> Result<()> {
    for entry in std::fs::read_dir(root)? {
        let dir = entry?.path();
        let manifest = dir.join("Cargo.toml");
        if !dir.is_dir() || !manifest.exists() {
            continue;
        }
        let name = dir.file_name().unwrap_or_default().to_string_lossy().into_owned();
        if name == "fuzz" {
            continue;
        }
        let Some(&(_, allowed)) = ALLOWED_EDGES.iter().find(|(c, _)| *c == name) else {
            problems.push(format!("{name}: a crate that ARCHITECTURE.md does not list"));
            continue;
        };
        let text = std::fs::read_to_string(&manifest)?;
        for dep in internal_dependencies(&text) {
            if !allowed.contains(&dep.as_str()) {
                problems.push(format!(
                    "{name}/Cargo.toml: depends on {dep}, an edge ARCHITECTURE.md does not allow"
                ));
            }
        }
    }
    Ok(())
}

/// Names of `umesh-*` crates a manifest depends on, in any dependency table.
fn internal_dependencies(manifest: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut in_deps = false;
    for line in manifest.lines() {
        let line = line.trim();
        if line.starts_with('[') {
            in_deps = line.contains("dependencies");
            continue;
        }
        if in_deps && line.starts_with("umesh-") {
            let name: String = line
                .chars()
                .take_while(|c| c.is_alphanumeric() || *c == '-' || *c == '_')
                .collect();
            out.push(name.split('.').next().unwrap_or(&name).to_string());
        }
    }
    out
}

fn rust_files(root: &Path) -> Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    let mut stack = vec![root.to_path_buf()];
    while let Some(dir) = stack.pop() {
        for entry in std::fs::read_dir(&dir)? {
            let path = entry?.path();
            let name = path.file_name().unwrap_or_default().to_string_lossy();
            if path.is_dir() {
                if name != "target" && !name.starts_with('.') {
                    stack.push(path);
                }
            } else if name.ends_with(".rs") {
                out.push(path);
            }
        }
    }
    out.sort();
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tidy() {
        run(&crate::workspace_root()).unwrap();
    }

    #[test]
    fn each_file_rule_fires() {
        let mut p = Vec::new();
        check_file("umesh-core/src/a.rs", "fn f() {}\n", &mut p);
        assert_eq!(p.len(), 1, "{p:?}");
        let unsafe_block = ["//! x\nfn f() { ", "unsafe", " { g() } }\n"].concat();
        let mut p = Vec::new();
        check_file("umesh-raster/src/a.rs", &unsafe_block, &mut p);
        check_file("umesh-laplace/src/supernodal/factor.rs", &unsafe_block, &mut p);
        assert_eq!(p.len(), 1, "{p:?}");
        let fs = ["//! x\nfn f() { ", "std::", "fs::read(\"a\"); }\n"].concat();
        let mut p = Vec::new();
        check_file("umesh-bake/src/a.rs", &fs, &mut p);
        check_file("umesh-io/src/a.rs", &fs, &mut p);
        check_file("umesh-bake/tests/a.rs", &fs, &mut p);
        assert_eq!(p.len(), 1, "{p:?}");
        let sp = ["//! x\n", "#[", "should_panic]\nfn f() {}\n"].concat();
        let mut p = Vec::new();
        check_file("xtask/src/a.rs", &sp, &mut p);
        assert_eq!(p.len(), 1, "{p:?}");
    }

    #[test]
    fn edges_are_parsed_from_every_table() {
        let m = "[dependencies]\numesh-core.workspace = true\nglam = 1\n[dev-dependencies]\numesh-io = { path = \"x\" }\n[features]\numesh-fake = []\n";
        assert_eq!(internal_dependencies(m), vec!["umesh-core", "umesh-io"]);
    }
}
