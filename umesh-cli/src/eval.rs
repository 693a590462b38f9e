//! `umesh eval`: measures a micro-mesh — ours or another tool's — against
//! its original with the metrics of `umesh_eval`: PSNR on held-out views,
//! shell volume, geometry error, isotropy and size. Every output path is
//! checked before the evaluation starts.

use anyhow::{Result, bail};
use clap::Args;
use serde::Serialize;
use std::path::{Path, PathBuf};
use umesh_core::{CleanupParams, cleanup, glam::Vec3};
use umesh_eval::{EvalParams, Evaluation, evaluate};
use umesh_io::Overwrite;

/// Arguments of `umesh eval`.
#[derive(Args, Debug)]
pub struct EvalArgs {
    /// The original mesh.
    original: PathBuf,
    /// The micro-mesh (.gltf or .glb with NV_displacement_micromap and its .bary).
    micromesh: PathBuf,
    /// Evaluation views (1–4096).
    #[arg(long, default_value_t = 16, value_parser = clap::value_parser!(u16).range(1..=4096))]
    views: u16,
    /// Image width and height in pixels (8–8192).
    #[arg(long, default_value_t = 512, value_parser = clap::value_parser!(u32).range(8..=8192))]
    res: u32,
    /// Environment map (.exr or .hdr); the built-in sky otherwise.
    #[arg(long, value_name = "FILE")]
    env: Option<PathBuf>,
    /// Seed of the evaluation views.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Write the metrics as JSON to this file.
    #[arg(long, value_name = "OUT")]
    json: Option<PathBuf>,
    /// Write side-by-side images (original | micro-mesh | error) per view
    /// into this folder (created if missing).
    #[arg(long, value_name = "DIR")]
    images: Option<PathBuf>,
    /// Write DIR/report.html (metrics, and per view the original, the
    /// micro-mesh, the error heat map and the level map as PNGs in
    /// DIR/report-views/), readable offline; DIR is created if missing.
    #[arg(long, value_name = "DIR")]
    html: Option<PathBuf>,
    /// Replace existing outputs.
    #[arg(long)]
    force: bool,
}

use crate::html::heat;

/// File names of per-view images: `view_000.png` …, with as many digits as
/// the last index needs (at least three), so that they sort in view order.
pub(crate) fn view_file(index: usize, count: usize) -> String {
    let width = count.saturating_sub(1).max(1).ilog10() as usize + 1;
    format!("view_{index:0w$}.png", w = width.max(3))
}

/// The JSON report: the evaluation's keys plus what was compared.
#[derive(Serialize)]
struct EvalFile<'a> {
    original: String,
    micromesh: String,
    views: u16,
    resolution: u32,
    seed: u64,
    #[serde(flatten)]
    evaluation: &'a Evaluation,
    bary_bytes: u64,
    base_bytes: u64,
}

/// Refuses, before any work, outputs that could not be written.
fn check_outputs(args: &EvalArgs) -> Result<()> {
    if let Some(out) = &args.json {
        if out.is_dir() {
            bail!("{}: --json names a folder, not a file", out.display());
        }
        if !args.force && out.exists() {
            return Err(umesh_io::Error::Exists { path: out.clone() }.into());
        }
    }
    if let Some(dir) = &args.images {
        if dir.exists() && !dir.is_dir() {
            bail!("{}: --images names a file, not a folder", dir.display());
        }
        if !args.force {
            let count = usize::from(args.views);
            if let Some(p) = (0..count).map(|v| dir.join(view_file(v, count))).find(|p| p.exists())
            {
                return Err(umesh_io::Error::Exists { path: p }.into());
            }
        }
        std::fs::create_dir_all(dir)
            .map_err(|e| anyhow::anyhow!("{}: cannot create the folder: {e}", dir.display()))?;
    }
    if let Some(dir) = &args.html {
        if dir.exists() && !dir.is_dir() {
            bail!("{}: --html names a file, not a folder", dir.display());
        }
        let page = dir.join("report.html");
        let views = dir.join(crate::html::VIEWS_DIR);
        if !args.force
            && let Some(p) = [page, views].into_iter().find(|p| p.exists())
        {
            return Err(umesh_io::Error::Exists { path: p }.into());
        }
        std::fs::create_dir_all(dir)
            .map_err(|e| anyhow::anyhow!("{}: cannot create the folder: {e}", dir.display()))?;
    }
    Ok(())
}

fn write_images(dir: &Path, e: &Evaluation, res: u32, overwrite: Overwrite) -> Result<()> {
    crate::watch_temporaries(dir);
    let r = res as usize;
    for (v, (a, b)) in e.images.iter().enumerate() {
        let mut px = vec![Vec3::ZERO; 3 * r * r];
        for y in 0..r {
            for x in 0..r {
                let (pa, pb) = (a.data[y * r + x], b.data[y * r + x]);
                px[y * 3 * r + x] = pa;
                px[y * 3 * r + r + x] = pb;
                px[y * 3 * r + 2 * r + x] = heat(pa, pb);
            }
        }
        let path = dir.join(view_file(v, e.images.len()));
        umesh_io::write_png(path, 3 * res, res, &px, overwrite)?;
    }
    Ok(())
}

/// Writes `dir/report.html` and its view images.
fn write_html(
    dir: &Path,
    args: &EvalArgs,
    report: &EvalFile<'_>,
    e: &Evaluation,
    overwrite: Overwrite,
) -> Result<()> {
    use crate::html::Metric;
    crate::watch_temporaries(dir);
    let json = serde_json::to_value(report)?;
    let options = serde_json::json!({
        "original": report.original,
        "micromesh": report.micromesh,
        "views": report.views,
        "resolution": report.resolution,
        "seed": report.seed,
    });
    let metrics = vec![
        Metric::new("PSNR (dB)", "psnr"),
        Metric::new("PSNR, covered pixels (dB)", "psnr_masked"),
        Metric::new("silhouette band's share of the squared error", "silhouette_error_share"),
        Metric::new("PSNR, only the silhouette band's error (dB)", "psnr_silhouettes_only"),
        Metric::new("PSNR, only the interior's error (dB)", "psnr_interior_only"),
        Metric::new(
            "inner edges' share of the interior's squared error",
            "interior_edge_error_share",
        ),
        Metric::new("inner edges' share of the interior's pixels", "interior_edge_pixel_share"),
        Metric::new("PSNR, only the inner edges' error (dB)", "psnr_interior_edges_only"),
        Metric::new("pixels only the original covers", "coverage_missed"),
        Metric::new("pixels only the micro-mesh covers", "coverage_extra"),
        Metric::new("geometry error, mean (/ diagonal)", "error_avg"),
        Metric::new("geometry error, max (/ diagonal)", "error_max"),
        Metric::new("shell volume (normalized)", "shell_volume"),
        Metric::new("inverted prismoids", "inverted_prismoids"),
        Metric::new("isotropy, base mesh", "isotropy_base"),
        Metric::new("isotropy, micro-mesh", "isotropy_micro"),
        Metric::new("base faces", "base_faces"),
        Metric::new("micro-faces", "micro_faces"),
        Metric::new(".bary bytes", "bary_bytes"),
        Metric::new("glTF bytes", "base_bytes"),
    ];
    if args.force {
        crate::html::remove_views(dir)?;
    }
    let views = crate::html::write_views(dir, e, args.res, overwrite)?;
    crate::html::write(
        dir,
        &crate::html::Report {
            title: format!("{}: umesh eval", args.micromesh.display()),
            json: &json,
            parameters: Some(&options),
            metrics,
            curve: None,
            evaluation: Some(e),
            views: &views,
        },
        overwrite,
    )?;
    Ok(())
}

pub fn run(args: &EvalArgs) -> Result<()> {
    let params = EvalParams {
        views: usize::from(args.views),
        resolution: args.res,
        seed: args.seed,
        environment: crate::render::environment(args.env.as_ref())?,
        keep_images: args.images.is_some() || args.html.is_some(),
        ..Default::default()
    };
    params.validate()?;
    check_outputs(args)?;
    // The original is cleaned like `umesh build` cleans its input (welded,
    // degenerate and duplicate faces dropped, oriented outward), so that an
    // inside-out file is not compared, normals flipped, with its outward
    // micro-mesh; positions do not move.
    let mut original = crate::read_input(Some(&args.original))?;
    let clean = cleanup(&mut original, &CleanupParams::default());
    crate::ensure_faces(&original, &clean, Some(&args.original))?;
    let spinner = crate::progress::Spinner::new(format!("reading {}", args.micromesh.display()));
    let micro = umesh_io::read_micromesh_with(&args.micromesh, &crate::read_options())?;
    spinner.finish();
    let (base_files, bary) = umesh_io::micromesh_files(&args.micromesh)?;
    let size = |p: &PathBuf| std::fs::metadata(p).map(|m| m.len()).unwrap_or(0);
    let base_bytes: u64 = base_files.iter().map(size).sum();
    let bary_bytes = bary.as_ref().map_or(0, size);
    let bar = crate::progress::Bar::new();
    let e = evaluate(&original, &micro, &params, &|s, d, t| bar.update(s, d, t))
        .map_err(|e| anyhow::anyhow!("{}: {e}", args.original.display()))?;
    bar.finish();
    let overwrite = if args.force { Overwrite::Yes } else { Overwrite::No };
    if let Some(dir) = &args.images {
        write_images(dir, &e, args.res, overwrite)?;
    }
    let report = EvalFile {
        original: args.original.display().to_string(),
        micromesh: args.micromesh.display().to_string(),
        views: args.views,
        resolution: args.res,
        seed: args.seed,
        evaluation: &e,
        bary_bytes,
        base_bytes,
    };
    if let Some(dir) = &args.html {
        write_html(dir, args, &report, &e, overwrite)?;
    }
    if let Some(out) = &args.json {
        let text = serde_json::to_vec_pretty(&report)?;
        if let Some(parent) = out.parent() {
            crate::watch_temporaries(if parent.as_os_str().is_empty() {
                Path::new(".")
            } else {
                parent
            });
        }
        umesh_io::write_atomic(out, overwrite, |w| w.write_all(&text))?;
    }
    let fmt = |x: f64| if x.is_finite() { format!("{x:.2} dB") } else { "inf".into() };
    println!("{} against {}", args.micromesh.display(), args.original.display());
    println!(
        "  PSNR                {} (masked {}) over {} views at {}²",
        fmt(e.psnr),
        fmt(e.psnr_masked),
        args.views,
        args.res
    );
    println!(
        "  silhouette band     {:.0} % of the squared error; PSNR with only its error {}, with only the interior's {}",
        100.0 * e.silhouettes.share,
        fmt(e.silhouettes.psnr_band_only),
        fmt(e.silhouettes.psnr_interior_only)
    );
    println!(
        "  inner edges         {:.0} % of the interior's squared error on {:.1} % of its pixels; PSNR with only their error {}",
        100.0 * e.silhouettes.interior_edge_error_share,
        100.0 * e.silhouettes.interior_edge_pixel_share,
        fmt(e.silhouettes.psnr_interior_edges_only)
    );
    println!(
        "  coverage            {} pixels only the original covers, {} only the micro-mesh (all views)",
        e.silhouettes.coverage_missed, e.silhouettes.coverage_extra
    );
    println!(
        "  shell volume        {:.4e} (normalized; {} inverted prismoids)",
        e.shell_volume, e.inverted_prismoids
    );
    println!(
        "  geometry error      avg {:.4e}, max {:.4e} (÷ bbox diagonal)",
        e.error.avg, e.error.max
    );
    println!("  isotropy            base {:.4}, micro {:.4}", e.isotropy_base, e.isotropy_micro);
    println!(
        "  size                {} base faces, {} micro-faces, .bary {} B, base {} B",
        e.base_faces, e.micro_faces, bary_bytes, base_bytes
    );
    println!("  levels              {:?}", e.level_histogram);
    Ok(())
}
