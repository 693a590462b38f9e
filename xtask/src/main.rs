//! `cargo xtask`: project automation — `tidy`, `dataset`, `ci`.

use anyhow::{Context, Result, bail, ensure};
use std::path::PathBuf;
use std::process::{Command, ExitCode};

fn cargo(args: &[&str]) -> Result<()> {
    let status = Command::new(env!("CARGO")).args(args).status().context("running cargo")?;
    if !status.success() {
        bail!("cargo {} failed", args.join(" "));
    }
    Ok(())
}

fn dataset(data: Option<PathBuf>) -> Result<()> {
    let root = xtask::workspace_root();
    let data = data.unwrap_or_else(|| root.join("../shared/data"));
    cargo(&["build", "--release", "--quiet", "-p", "umesh-cli"])?;
    let umesh = root.join("target/release/umesh");
    xtask::dataset::run(&data, &umesh)?;
    let n = xtask::readme::run(&root.join("README.md"), &data, &umesh)?;
    println!("README check: {n} passed, 0 failed");
    Ok(())
}

/// Everything CI runs, in order; `.ci/run` is `cargo xtask ci`, so this is
/// the one definition.
fn ci() -> Result<()> {
    println!("== fmt");
    cargo(&["fmt", "--all", "--check"])?;
    println!("== clippy");
    cargo(&["clippy", "--workspace", "--all-targets", "--", "-D", "warnings"])?;
    println!("== tests: cargo test --workspace (the README's test command)");
    cargo(&["test", "--workspace"])?;
    println!("== docs");
    let status = Command::new(env!("CARGO"))
        .args(["doc", "--workspace", "--no-deps", "--quiet"])
        .env("RUSTDOCFLAGS", "-D warnings")
        .status()
        .context("running cargo doc")?;
    if !status.success() {
        bail!("cargo doc found warnings");
    }
    println!("== tidy");
    xtask::tidy::run(&xtask::workspace_root())?;
    println!("== dataset");
    dataset(None)
}

/// `cargo xtask bench dataset|ablation [flags]`.
fn bench_table(which: &str, rest: &[&str]) -> Result<()> {
    let root = xtask::workspace_root();
    let mut data = root.join("../shared/data");
    let (mut meshes, mut methods, mut peers) = (None, None, Vec::new());
    let mut level = 3u8;
    let mut it = rest.iter();
    while let Some(&flag) = it.next() {
        let mut value = || it.next().copied().with_context(|| format!("{flag} needs a value"));
        match flag {
            "--data" => data = PathBuf::from(value()?),
            "--meshes" => meshes = Some(value()?.split(',').map(String::from).collect::<Vec<_>>()),
            "--methods" if which == "dataset" => {
                methods = Some(
                    value()?
                        .split(',')
                        .map(|m| match m {
                            "staged" => Ok(umesh_opt::Method::Staged),
                            "diff" => Ok(umesh_opt::Method::Diff),
                            _ => bail!("--methods: unknown method {m:?} (staged, diff)"),
                        })
                        .collect::<Result<Vec<_>>>()?,
                );
            }
            "--peer" if which == "dataset" => peers.push(xtask::table::Peer::parse(value()?)?),
            "--level" if which == "lod" => {
                level = value()?.parse().context("--level: a level 0..=4")?;
                ensure!(
                    level <= 4,
                    "--level: the uniform level must be 0..=4 (LOD goes one above)"
                );
            }
            _ => bail!("bench {which}: unknown option {flag:?}"),
        }
    }
    let results = if which == "dataset" {
        xtask::table::dataset(&xtask::table::DatasetOptions {
            data,
            meshes,
            methods: methods.unwrap_or_else(|| vec![umesh_opt::Method::Staged]),
            peers,
            out: root.join("target/bench/dataset"),
        })?
    } else if which == "lod" {
        xtask::table::lod(&data, meshes.as_deref(), level, &root.join("target/bench/lod"))?
    } else {
        xtask::table::ablation(&data, meshes.as_deref(), &root.join("target/bench/ablation"))?
    };
    if !results.failures.is_empty() {
        bail!("{} of the runs failed (listed above)", results.failures.len());
    }
    Ok(())
}

fn run() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    match args.iter().map(String::as_str).collect::<Vec<_>>().as_slice() {
        ["tidy"] => {
            xtask::tidy::run(&xtask::workspace_root())?;
            println!("tidy: ok");
            Ok(())
        }
        ["dataset"] => dataset(None),
        ["readme"] => {
            let root = xtask::workspace_root();
            cargo(&["build", "--release", "--quiet", "-p", "umesh-cli"])?;
            let n = xtask::readme::run(
                &root.join("README.md"),
                &root.join("../shared/data"),
                &root.join("target/release/umesh"),
            )?;
            println!("README check: {n} passed, 0 failed");
            Ok(())
        }
        ["bench", which @ ("dataset" | "ablation" | "lod"), rest @ ..] => bench_table(which, rest),
        ["bench", "staged"] => {
            let root = xtask::workspace_root();
            xtask::bench::staged(&root.join("../shared/data"), &root.join("target/bench/staged"))
        }
        ["sample", freq, out] => {
            let f: u32 = freq.parse().context("FREQ must be a positive integer")?;
            let mesh = umesh_core::sample::noisy_sphere(f, 1);
            umesh_io::write_mesh(out, &mesh, umesh_io::Overwrite::Yes)?;
            println!("{out}: {} faces", mesh.face_count());
            Ok(())
        }
        ["dataset", "--data", dir] => dataset(Some(PathBuf::from(dir))),
        ["ci"] => ci(),
        _ => bail!(
            "usage: cargo xtask <command>\n\n  tidy                 dependency edges, //! headers, no ignored tests\n  \
             dataset [--data DIR] info vs MANIFEST.md, builds, peer files, the README's umesh commands\n  \
             readme               run the README's umesh commands (also part of dataset)\n  \
             ci                   what CI runs: fmt, clippy, tests, docs, tidy, dataset\n  \
             bench staged         build + eval every dataset mesh; table in target/bench/staged/\n  \
             bench dataset [--data DIR] [--meshes a,b] [--methods staged,diff] [--peer NAME=PATH]…\n                       \
             Table 1: every method and peer under one eval; target/bench/dataset/\n  \
             bench lod [--data DIR] [--meshes a,b] [--level L]\n                       \
             adaptive levels against uniform L at equal size; target/bench/lod/\n  \
             bench ablation [--data DIR] [--meshes a,b]\n                       \
             Table 2: diff with one part off at a time (default: nefertiti); target/bench/ablation/\n  \
             sample FREQ OUT      write the noisy sphere with 20·FREQ² faces (benchmark inputs)"
        ),
    }
}

fn main() -> ExitCode {
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("xtask: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
