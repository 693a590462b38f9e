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
    /// Number of views on the Fibonacci sphere (1–4096).
    #[arg(long, default_value_t = 8, value_parser = clap::value_parser!(u16).range(1..=4096))]
    views: u16,
    /// Render only view I of the set (0-based).
    #[arg(long, value_name = "I")]
    view: Option<usize>,
    /// Image width and height in pixels (8–8192).
    #[arg(long, default_value_t = 512, value_parser = clap::value_parser!(u32).range(8..=8192))]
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
    let views = usize::from(args.views);
    if let Some(i) = args.view.filter(|&i| i >= views) {
        bail!("--view {i} is outside the {views} views");
    }
    if args.output.exists() && !args.output.is_dir() {
        bail!("{}: the output names a file, not a folder", args.output.display());
    }
    let selected: Vec<usize> = (0..views).filter(|&i| args.view.is_none_or(|v| v == i)).collect();
    if !args.force
        && let Some(p) = selected
            .iter()
            .map(|&i| args.output.join(crate::eval::view_file(i, views)))
            .find(|p| p.exists())
    {
        return Err(umesh_io::Error::Exists { path: p }.into());
    }
    let mut mesh = crate::read_input(args.mesh.as_deref())?;
    let clean = cleanup(&mut mesh, &CleanupParams::default());
    crate::ensure_faces(&mesh, &clean, args.mesh.as_deref())?;
    let unit = Normalization::fit(&mesh).context("the mesh has no extent to render")?;
    unit.apply(&mut mesh);
    let sh = environment(args.env.as_ref())?;
    std::fs::create_dir_all(&args.output)
        .with_context(|| format!("creating {}", args.output.display()))?;
    crate::watch_temporaries(&args.output);
    let cameras: Vec<Camera> = camera::training_views(views, camera::DEFAULT_FOV);
    let renderer = Renderer::new(&mesh);
    let params = RenderParams {
        width: args.res,
        height: args.res,
        supersample: args.supersample,
        ..Default::default()
    };
    let overwrite = if args.force { Overwrite::Yes } else { Overwrite::No };
    let (mut saved, mut image) = (RenderSaved::default(), Image::default());
    let bar = crate::progress::Bar::new();
    for (k, &i) in selected.iter().enumerate() {
        bar.update("render", k as u64, selected.len() as u64);
        renderer.forward(&mesh.positions, &cameras[i], &sh, &params, &mut saved, &mut image);
        let path = args.output.join(crate::eval::view_file(i, views));
        umesh_io::write_png(&path, image.width, image.height, &image.data, overwrite)?;
        bar.update("render", k as u64 + 1, selected.len() as u64);
        println!("{}", path.display());
    }
    bar.finish();
    Ok(())
}
