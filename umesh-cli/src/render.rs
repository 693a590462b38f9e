//! `umesh render`: sRGB PNG renders of a mesh from the training view set,
//! with the renderer and lighting the optimizer uses.

use anyhow::{Context, Result, bail};
use clap::Args;
use std::path::PathBuf;
use umesh_core::{Camera, CleanupParams, Normalization, camera, cleanup};
use umesh_io::Overwrite;
use umesh_raster::{Image, RenderParams, RenderSaved, Renderer, Sh9};

/// Arguments of `umesh render`.
#[derive(Args, Debug)]
pub struct RenderArgs {
    /// Input mesh; the built-in sample when omitted.
    mesh: Option<PathBuf>,
    /// Number of views on the Fibonacci sphere.
    #[arg(long, default_value_t = 8)]
    views: usize,
    /// Render only view I of the set (0-based).
    #[arg(long, value_name = "I")]
    view: Option<usize>,
    /// Image width and height in pixels.
    #[arg(long, default_value_t = 512)]
    res: u32,
    /// Equirectangular environment map (.exr or .hdr); a built-in sky otherwise.
    #[arg(long, value_name = "FILE")]
    env: Option<PathBuf>,
    /// Render at 2 × 2 resolution and average.
    #[arg(long)]
    supersample: bool,
    /// Output folder (created if missing).
    #[arg(long, short)]
    output: PathBuf,
    /// Replace existing images.
    #[arg(long)]
    force: bool,
}

/// Loads an environment map and projects it to normalized SH, or the default.
pub fn environment(env: Option<&PathBuf>) -> Result<Sh9> {
    Ok(match env {
        None => Sh9::default_environment(),
        Some(path) => {
            let map = umesh_io::read_environment(path)?;
            Sh9::project_equirect(&map.texels, map.width, map.height).normalized()
        }
    })
}

pub fn run(args: &RenderArgs) -> Result<()> {
    if args.views == 0 || args.res == 0 || args.res > 8192 {
        bail!("--views must be positive and --res in 1..=8192");
    }
    if let Some(i) = args.view.filter(|&i| i >= args.views) {
        bail!("--view {i} is outside the {} views", args.views);
    }
    let mut mesh = match &args.mesh {
        Some(p) => umesh_io::read_mesh(p)?.mesh,
        None => umesh_core::sample::default_mesh(),
    };
    let clean = cleanup(&mut mesh, &CleanupParams::default());
    crate::ensure_faces(&mesh, &clean, args.mesh.as_deref())?;
    let unit = Normalization::fit(&mesh).context("the mesh has no extent to render")?;
    unit.apply(&mut mesh);
    let sh = environment(args.env.as_ref())?;
    std::fs::create_dir_all(&args.output)
        .with_context(|| format!("creating {}", args.output.display()))?;
    let cameras: Vec<Camera> = camera::training_views(args.views, camera::DEFAULT_FOV);
    let renderer = Renderer::new(&mesh);
    let params = RenderParams {
        width: args.res,
        height: args.res,
        supersample: args.supersample,
        ..Default::default()
    };
    let overwrite = if args.force { Overwrite::Yes } else { Overwrite::No };
    let (mut saved, mut image) = (RenderSaved::default(), Image::default());
    for (i, cam) in cameras.iter().enumerate() {
        if args.view.is_some_and(|v| v != i) {
            continue;
        }
        renderer.forward(&mesh.positions, cam, &sh, &params, &mut saved, &mut image);
        let path = args.output.join(format!("view_{i:03}.png"));
        umesh_io::write_png(&path, image.width, image.height, &image.data, overwrite)?;
        println!("{}", path.display());
    }
    Ok(())
}
