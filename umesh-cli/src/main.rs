//! The `umesh` command-line tool: argument parsing, reports and exit codes
//! over the umesh libraries. Each subcommand lives in its own module.

mod build;
mod eval;
mod info;
mod render;
mod tessellate;

use clap::{Parser, Subcommand};
use std::process::ExitCode;

/// Converts high-resolution triangle meshes into micro-meshes.
#[derive(Parser, Debug)]
#[command(name = "umesh", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Build a micro-mesh (glTF + .bary) from a mesh.
    Build(build::BuildArgs),
    /// Measure a micro-mesh against its original (PSNR, shell, error, isotropy).
    Eval(eval::EvalArgs),
    /// Report the size, topology and defects of mesh files.
    Info(info::InfoArgs),
    /// Render a mesh from the training views as sRGB PNGs.
    Render(render::RenderArgs),
    /// Write the flat micro-mesh tessellation of a mesh as GLB.
    Tessellate(tessellate::TessellateArgs),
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
    let name = input.map_or("<sample>".to_string(), |p| p.display().to_string());
    anyhow::bail!(
        "{name}: no usable face is left after cleanup ({} with bad indices, {} with non-finite corners, {} degenerate, {} duplicate faces dropped)",
        report.out_of_range_faces,
        report.non_finite_faces,
        report.degenerate_faces,
        report.duplicate_faces
    )
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Build(args) => build::run(&args).map(|()| ExitCode::SUCCESS),
        Command::Eval(args) => eval::run(&args).map(|()| ExitCode::SUCCESS),
        Command::Info(args) => info::run(&args),
        Command::Render(args) => render::run(&args).map(|()| ExitCode::SUCCESS),
        Command::Tessellate(args) => tessellate::run(&args).map(|()| ExitCode::SUCCESS),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("umesh: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
