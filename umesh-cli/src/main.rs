//! The `umesh` command-line tool: argument parsing, progress, output files
//! and exit codes over the umesh libraries. Each subcommand lives in its
//! own module; the work itself is in the libraries.
//!
//! Exit codes: 0 success, 1 an error (printed on stderr, naming the file
//! and what is wrong), 2 a usage error (clap's), 130 interrupted (Ctrl-C or
//! SIGTERM; temporary files are removed first).

#![deny(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod batch;
mod build;
mod eval;
mod html;
mod info;
mod progress;
mod render;
mod tessellate;

use clap::{Parser, Subcommand};
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Mutex;

/// Converts high-resolution triangle meshes into micro-meshes (a base mesh
/// plus one displacement per micro-vertex, glTF + .bary as NVIDIA's tools
/// read them), and measures micro-meshes against their originals.
#[derive(Parser, Debug)]
#[command(name = "umesh", version, about, long_about = None)]
struct Cli {
    /// Follow glTF buffer and micromap URIs that point outside the glTF's
    /// folder (refused by default).
    #[arg(long, global = true)]
    allow_outside_uris: bool,
    #[command(subcommand)]
    command: Command,
}

static READ_OPTIONS: std::sync::OnceLock<umesh_io::ReadOptions> = std::sync::OnceLock::new();

/// The reader options given on the command line.
pub(crate) fn read_options() -> umesh_io::ReadOptions {
    READ_OPTIONS.get().copied().unwrap_or_default()
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Build a micro-mesh (glTF + .bary) from a mesh.
    Build(build::BuildArgs),
    /// Build many meshes, one folder each, skipping finished ones; shards
    /// for job arrays (Slurm, Kubernetes Indexed Jobs).
    Batch(batch::BatchArgs),
    /// Measure a micro-mesh against its original (PSNR, shell, error, isotropy).
    Eval(eval::EvalArgs),
    /// Report the size, topology and defects of mesh files.
    Info(info::InfoArgs),
    /// Render a mesh from the training views as sRGB PNGs.
    Render(render::RenderArgs),
    /// Write the flat micro-mesh tessellation of a mesh as GLB.
    Tessellate(tessellate::TessellateArgs),
}

/// Folders whose temporary files (`.NAME.PID.tmp`, and the build staging
/// folder) are removed when the process is interrupted.
static TEMPORARY: Mutex<Vec<PathBuf>> = Mutex::new(Vec::new());

/// Registers `dir` for removal of this process's temporary files on Ctrl-C
/// or SIGTERM.
pub(crate) fn watch_temporaries(dir: &std::path::Path) {
    if let Ok(mut t) = TEMPORARY.lock() {
        t.push(dir.to_path_buf());
    }
}

/// Removes this process's temporary files from every watched folder.
fn remove_temporaries() {
    let suffix = format!(".{}.tmp", std::process::id());
    let dirs = TEMPORARY.lock().map(|t| t.clone()).unwrap_or_default();
    for dir in dirs {
        let Ok(entries) = std::fs::read_dir(&dir) else { continue };
        for e in entries.flatten() {
            let name = e.file_name().to_string_lossy().into_owned();
            if name.starts_with('.') && name.ends_with(&suffix) {
                let p = e.path();
                let _ =
                    if p.is_dir() { std::fs::remove_dir_all(&p) } else { std::fs::remove_file(&p) };
            }
        }
    }
}

/// The error as printed: the chain, and the flag that would help.
fn message(e: &anyhow::Error) -> String {
    let mut text = format!("{e:#}");
    let exists = e.chain().any(|c| {
        matches!(c.downcast_ref::<umesh_io::Error>(), Some(umesh_io::Error::Exists { .. }))
    });
    if exists {
        text.push_str(" (pass --force to overwrite)");
    }
    text
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let _ = READ_OPTIONS.set(umesh_io::ReadOptions { allow_outside_uris: cli.allow_outside_uris });
    // Best effort: without a handler the OS still ends the process, and the
    // staging folder of an interrupted build is the only thing left.
    let _ = ctrlc::set_handler(|| {
        remove_temporaries();
        eprintln!("umesh: interrupted");
        std::process::exit(130);
    });
    let result = match cli.command {
        Command::Build(args) => build::run(&args).map(|()| ExitCode::SUCCESS),
        Command::Batch(args) => {
            batch::run(&args).map(|all| if all { ExitCode::SUCCESS } else { ExitCode::FAILURE })
        }
        Command::Eval(args) => eval::run(&args).map(|()| ExitCode::SUCCESS),
        Command::Info(args) => info::run(&args),
        Command::Render(args) => render::run(&args).map(|()| ExitCode::SUCCESS),
        Command::Tessellate(args) => tessellate::run(&args).map(|()| ExitCode::SUCCESS),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            remove_temporaries();
            eprintln!("umesh: error: {}", message(&e));
            ExitCode::FAILURE
        }
    }
}

/// The name of an input for messages: its path, or the built-in sample's.
pub(crate) fn input_name(input: Option<&std::path::Path>) -> String {
    input.map_or(umesh_core::sample::SAMPLE_NAME.to_string(), |p| p.display().to_string())
}

/// Reads a mesh (or the built-in sample) with a progress line.
pub(crate) fn read_input(input: Option<&std::path::Path>) -> anyhow::Result<umesh_core::TriMesh> {
    Ok(match input {
        Some(p) => {
            let s = progress::Spinner::new(format!("reading {}", p.display()));
            let mesh = umesh_io::read_mesh_with(p, &read_options())?.mesh;
            s.finish();
            mesh
        }
        None => umesh_core::sample::default_mesh(),
    })
}

/// Fails with what cleanup removed when no face survived it.
pub(crate) fn ensure_faces(
    mesh: &umesh_core::TriMesh,
    report: &umesh_core::CleanupReport,
    input: Option<&std::path::Path>,
) -> anyhow::Result<()> {
    if mesh.face_count() > 0 {
        return Ok(());
    }
    // The same message as a build's (`BuildError::NoFaces`).
    let why = umesh_opt::BuildError::NoFaces(report.clone());
    anyhow::bail!("{}: {why}", input_name(input))
}
