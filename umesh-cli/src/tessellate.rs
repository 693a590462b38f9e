//! `umesh tessellate`: the flat micro-mesh tessellation of any mesh, uniform
//! or with per-face levels, written as GLB to look at.

use anyhow::{Context, Result, bail};
use clap::Args;
use std::path::PathBuf;
use umesh_core::{CleanupParams, TriMesh, cleanup, glam::Vec3, micro::MAX_LEVEL, weld};
use umesh_io::Overwrite;
use umesh_subdiv::{Tessellation, repair_levels};

/// Arguments of `umesh tessellate`.
#[derive(Args, Debug)]
pub struct TessellateArgs {
    /// Input mesh (.obj, .ply, .gltf, .glb, optionally .gz).
    mesh: PathBuf,
    /// Uniform subdivision level (0–5).
    #[arg(long, short, default_value_t = 3, value_parser = clap::value_parser!(u8).range(0..=5))]
    level: u8,
    /// Per-face levels: a text file of whitespace-separated integers, one
    /// per input face in file order (overrides --level). Faces are only
    /// welded then, never dropped, so that the order holds.
    #[arg(long, value_name = "FILE")]
    levels: Option<PathBuf>,
    /// Output GLB (its folder is created if missing).
    #[arg(long, short)]
    output: PathBuf,
    /// Replace an existing output.
    #[arg(long)]
    force: bool,
}

pub fn run(args: &TessellateArgs) -> Result<()> {
    if !args.force && args.output.exists() {
        return Err(umesh_io::Error::Exists { path: args.output.clone() }.into());
    }
    let mut mesh: TriMesh = crate::read_input(Some(&args.mesh))?;
    let mut levels = match &args.levels {
        None => {
            let clean = cleanup(&mut mesh, &CleanupParams::default());
            crate::ensure_faces(&mesh, &clean, Some(&args.mesh))?;
            vec![args.level; mesh.face_count()]
        }
        Some(file) => {
            weld(&mut mesh, None);
            if mesh.face_count() == 0 {
                bail!("{}: the mesh has no face", args.mesh.display());
            }
            read_levels(file, mesh.face_count())?
        }
    };
    let raised = repair_levels(&mesh, &mut levels);
    if raised > 0 {
        eprintln!(
            "umesh: note: raised {raised} faces so that neighbours differ by at most one level"
        );
    }
    let spinner =
        crate::progress::Spinner::new(format!("tessellating, writing {}", args.output.display()));
    let tess =
        Tessellation::new(&mesh, levels).with_context(|| format!("{}", args.mesh.display()))?;
    let mut positions = vec![Vec3::ZERO; tess.vertex_count()];
    tess.subdivision().apply(&mesh.positions, &mut positions);
    let micro = TriMesh::new(positions, tess.triangles().to_vec());
    let overwrite = if args.force { Overwrite::Yes } else { Overwrite::No };
    if let Some(dir) = args.output.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        crate::watch_temporaries(dir);
    }
    umesh_io::write_mesh(&args.output, &micro, overwrite)?;
    spinner.finish();
    println!(
        "{}: {} base faces → {} micro-triangles, {} micro-vertices (max level {})",
        args.output.display(),
        mesh.face_count(),
        micro.face_count(),
        micro.vertex_count(),
        tess.topology().max_level()
    );
    Ok(())
}

fn read_levels(file: &PathBuf, faces: usize) -> Result<Vec<u8>> {
    let text =
        std::fs::read_to_string(file).with_context(|| format!("reading {}", file.display()))?;
    let text = text.strip_prefix('\u{feff}').unwrap_or(&text);
    let mut levels = Vec::with_capacity(faces);
    for (n, line) in text.lines().enumerate() {
        for word in line.split_whitespace() {
            let l: u8 = word.parse().ok().filter(|&l| l <= MAX_LEVEL).with_context(|| {
                format!("{}:{}: '{word}' is not a level 0–{MAX_LEVEL}", file.display(), n + 1)
            })?;
            levels.push(l);
        }
    }
    if levels.len() != faces {
        bail!("{}: {} levels for a mesh of {faces} faces", file.display(), levels.len());
    }
    Ok(levels)
}
