//! `umesh eval`: measures a micro-mesh — ours or another tool's — against
//! its original with the metrics of `umesh_opt::metrics`: PSNR on held-out
//! views, shell volume, geometry error, isotropy and size.

use anyhow::Result;
use clap::Args;
use serde_json::json;
use std::path::PathBuf;
use umesh_core::{CleanupParams, cleanup, glam::Vec3};
use umesh_io::Overwrite;
use umesh_opt::{EvalParams, evaluate};

/// Arguments of `umesh eval`.
#[derive(Args, Debug)]
pub struct EvalArgs {
    /// The original mesh.
    original: PathBuf,
    /// The micro-mesh (.gltf or .glb with NV_displacement_micromap and its .bary).
    micromesh: PathBuf,
    /// Evaluation views.
    #[arg(long, default_value_t = 16)]
    views: usize,
    /// Image size.
    #[arg(long, default_value_t = 512)]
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
    /// Write side-by-side images (original | micro-mesh | error) per view.
    #[arg(long, value_name = "DIR")]
    images: Option<PathBuf>,
    /// Replace existing outputs.
    #[arg(long)]
    force: bool,
}

fn number(x: f64) -> serde_json::Value {
    if x.is_finite() { json!(x) } else { json!("inf") }
}

/// Heat map of the mean absolute difference: black → red → yellow → white
/// at 0, 1/12, 1/6 and 1/4.
fn heat(a: Vec3, b: Vec3) -> Vec3 {
    let e = ((a - b).abs().element_sum() / 3.0 * 4.0).clamp(0.0, 1.0) * 3.0;
    Vec3::new(e.min(1.0), (e - 1.0).clamp(0.0, 1.0), (e - 2.0).clamp(0.0, 1.0))
}

pub fn run(args: &EvalArgs) -> Result<()> {
    anyhow::ensure!(
        args.views > 0 && (8..=8192).contains(&args.res),
        "--views must be positive and --res in 8..=8192"
    );
    // The original is cleaned like `umesh build` cleans its input (welded,
    // degenerate and duplicate faces dropped, oriented outward), so that an
    // inside-out file is not compared, normals flipped, with its outward
    // micro-mesh; positions do not move.
    let mut original = umesh_io::read_mesh(&args.original)?.mesh;
    cleanup(&mut original, &CleanupParams::default());
    crate::ensure_faces(&original, &Default::default(), Some(&args.original))?;
    let micro = umesh_io::read_micromesh(&args.micromesh)?;
    let (base_files, bary) = umesh_io::micromesh_files(&args.micromesh)?;
    let size = |p: &PathBuf| std::fs::metadata(p).map(|m| m.len()).unwrap_or(0);
    let base_bytes: u64 = base_files.iter().map(size).sum();
    let bary_bytes = bary.as_ref().map_or(0, size);
    let params = EvalParams {
        views: args.views,
        resolution: args.res,
        seed: args.seed,
        environment: crate::render::environment(args.env.as_ref())?,
        keep_images: args.images.is_some(),
        ..Default::default()
    };
    let e = evaluate(&original, &micro, &params);
    let overwrite = if args.force { Overwrite::Yes } else { Overwrite::No };
    if let Some(dir) = &args.images {
        std::fs::create_dir_all(dir)?;
        let r = args.res as usize;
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
            umesh_io::write_png(
                dir.join(format!("view_{v:03}.png")),
                3 * args.res,
                args.res,
                &px,
                overwrite,
            )?;
        }
    }
    let report = json!({
        "original": args.original.display().to_string(),
        "micromesh": args.micromesh.display().to_string(),
        "views": args.views, "resolution": args.res, "seed": args.seed,
        "psnr": number(e.psnr),
        "psnr_masked": number(e.psnr_masked),
        "per_view_psnr": e.per_view.iter().map(|v| number(v.0)).collect::<Vec<_>>(),
        "per_view_psnr_masked": e.per_view.iter().map(|v| number(v.1)).collect::<Vec<_>>(),
        "shell_volume": e.shell_volume,
        "shell_volume_rel": e.shell_volume_rel,
        "inverted_prismoids": e.inverted_prismoids,
        "error_avg": e.error.avg,
        "error_max": e.error.max,
        "error_percentiles": e.error.percentiles.iter().map(|(p, v)| (format!("p{p}"), json!(v))).collect::<serde_json::Map<_, _>>(),
        "isotropy_base": e.isotropy_base,
        "isotropy_micro": e.isotropy_micro,
        "bary_bytes": bary_bytes,
        "base_bytes": base_bytes,
        "base_faces": e.base_faces,
        "micro_faces": e.micro_faces,
        "level_histogram": e.level_histogram,
    });
    if let Some(out) = &args.json {
        let text = serde_json::to_vec_pretty(&report)?;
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
