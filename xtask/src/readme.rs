//! The README, followed literally: every `umesh …` line of its `sh` code
//! blocks runs, in order, in a scratch folder with the built binary first
//! on the PATH. The placeholder inputs the examples name (`scan.ply`,
//! `sculpt.obj`, `sky.exr`, …) are links to dataset files there, so the
//! commands run exactly as written. Part of `cargo xtask dataset`.

use anyhow::{Context, Result, bail};
use std::path::{Path, PathBuf};

/// The `umesh …` command lines of the `sh` code blocks of `markdown`, in
/// order.
#[must_use]
pub fn commands(markdown: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut in_sh = false;
    for line in markdown.lines() {
        let t = line.trim();
        if let Some(lang) = t.strip_prefix("```") {
            in_sh = !in_sh && (lang == "sh" || lang == "bash");
            continue;
        }
        if in_sh && t.starts_with("umesh ") {
            out.push(t.to_string());
        }
    }
    out
}

/// Placeholder name in the README → dataset file (relative to `data`).
const INPUTS: &[(&str, &str)] = &[
    ("scan.ply", "meshes/igea.ply"),
    ("assets/scan.ply", "meshes/igea.ply"),
    ("assets/sculpt.obj", "meshes/nefertiti.obj"),
    ("sculpt.obj", "meshes/nefertiti.obj"),
    ("scan.obj.gz", "meshes/motorBike.obj.gz"),
    ("nefertiti.obj", "meshes/nefertiti.obj"),
    ("sky.exr", "env/KernerEnvLatLong.exr"),
    ("sky.hdr", "env/venice_sunset_1k.hdr"),
    (
        "other_tool/nefertiti.gltf",
        "peer-outputs/micromesh-tools/nefertiti_const_l4_r64/const_l4_r64_nefertiti.gltf",
    ),
    (
        "other_tool/const_l4_r64_nefertiti.bin",
        "peer-outputs/micromesh-tools/nefertiti_const_l4_r64/const_l4_r64_nefertiti.bin",
    ),
    (
        "other_tool/const_l4_r64_nefertiti.bary",
        "peer-outputs/micromesh-tools/nefertiti_const_l4_r64/const_l4_r64_nefertiti.bary",
    ),
];

fn link(target: &Path, at: &Path) -> Result<()> {
    if let Some(dir) = at.parent() {
        std::fs::create_dir_all(dir)?;
    }
    let target = target
        .canonicalize()
        .with_context(|| format!("the README check needs {}", target.display()))?;
    std::os::unix::fs::symlink(&target, at).with_context(|| format!("linking {}", at.display()))
}

/// Runs the README's `umesh` commands (see the module docs) with the binary
/// `umesh` and the dataset at `data`; returns how many ran.
///
/// # Errors
/// When the data is missing or a command fails (its line, exit code and
/// stderr are in the error).
pub fn run(readme: &Path, data: &Path, umesh: &Path) -> Result<usize> {
    let text =
        std::fs::read_to_string(readme).with_context(|| format!("reading {}", readme.display()))?;
    let lines = commands(&text);
    if lines.is_empty() {
        bail!("{}: no `umesh` command found in its sh code blocks", readme.display());
    }
    // Removed when dropped, also when a command fails.
    let folder = tempfile::Builder::new().prefix("umesh-readme-").tempdir()?;
    let scratch = folder.path();
    for (name, file) in INPUTS {
        link(&data.join(file), &scratch.join(name))?;
    }
    for entry in std::fs::read_dir(data.join("meshes"))? {
        let p = entry?.path();
        if p.extension().is_some_and(|e| e == "obj") {
            link(&p, &scratch.join("meshes").join(p.file_name().unwrap_or_default()))?;
        }
    }
    let bin_dir: PathBuf =
        umesh.canonicalize()?.parent().map(Path::to_path_buf).unwrap_or_default();
    let path = format!("{}:{}", bin_dir.display(), std::env::var("PATH").unwrap_or_default());
    for line in &lines {
        let out = std::process::Command::new("bash")
            .args(["-c", line])
            .current_dir(scratch)
            .env("PATH", &path)
            .stdin(std::process::Stdio::null())
            .output()
            .with_context(|| format!("running {line}"))?;
        if !out.status.success() {
            bail!(
                "README command failed (exit {:?}): {line}\n{}",
                out.status.code(),
                String::from_utf8_lossy(&out.stderr)
            );
        }
        println!("ok    README: {line}");
    }
    Ok(lines.len())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn commands_come_from_sh_blocks_only() {
        let md = "text umesh no\n```sh\numesh build a -o b   # c\ncargo x\n```\n```text\numesh: error\n```\n```rust\numesh x\n```\n```sh\n  umesh eval a b\n```\n";
        assert_eq!(commands(md), vec!["umesh build a -o b   # c", "umesh eval a b"]);
    }

    #[test]
    fn the_readme_has_commands_for_every_subcommand() {
        let text = std::fs::read_to_string(crate::workspace_root().join("README.md")).unwrap();
        let cmds = commands(&text);
        for sub in ["build", "eval", "info", "render", "tessellate"] {
            assert!(cmds.iter().any(|c| c.starts_with(&format!("umesh {sub}"))), "{sub}");
        }
        // Every placeholder input the commands use is provided.
        for c in &cmds {
            for word in c.split_whitespace().skip(2).take_while(|w| !w.starts_with('#')) {
                let looks_like_input =
                    [".ply", ".obj", ".exr", ".hdr", ".gz"].iter().any(|e| word.ends_with(e));
                if looks_like_input && !word.contains('*') {
                    assert!(INPUTS.iter().any(|(n, _)| n == &word), "{c}: {word} is not provided");
                }
            }
        }
    }
}
