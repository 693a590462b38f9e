//! `umesh build`: any mesh to a micro-mesh that NVIDIA's tools read —
//! glTF (`NAME.gltf` + `.bin`, or `.glb`) with `NV_displacement_micromap`,
//! `NAME.bary`, the dequantized tessellation `NAME.tess.glb`, and
//! `report.json` (parameters, timings, counts, sizes, shell volume).

use anyhow::{Context, Result, bail};
use clap::{Args, ValueEnum};
use indicatif::{ProgressBar, ProgressStyle};
use serde_json::json;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::Instant;
use umesh_bake::{StagedParams, build_staged};
use umesh_core::{CleanupParams, Normalization, cleanup};
use umesh_io::bary::Layout;
use umesh_io::{MicromeshOptions, Overwrite};

/// Construction methods.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Method {
    /// Decimate, bake along directions, fit bounds, quantize.
    Staged,
}

/// `.bary` value layouts.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum LayoutArg {
    /// u-major (read by every tool).
    Umajor,
    /// NVIDIA's bird curve.
    Bird,
}

/// Arguments of `umesh build`.
#[derive(Args, Debug)]
pub struct BuildArgs {
    /// Input mesh (.obj, .ply, .gltf, .glb, optionally .gz); the built-in
    /// sample when omitted.
    input: Option<PathBuf>,
    /// Output folder (created if missing).
    #[arg(long, short)]
    output: PathBuf,
    /// Construction method.
    #[arg(long, value_enum, default_value_t = Method::Staged)]
    method: Method,
    /// Input faces per base face.
    #[arg(long, default_value_t = 64.0)]
    ratio: f32,
    /// Subdivision level of every base face (0–5).
    #[arg(long, default_value_t = 4)]
    level: u8,
    /// Fold the direction bounds into positions and directions (what
    /// micromesh-tools expects).
    #[arg(long)]
    fold_bounds: bool,
    /// Write one .glb instead of .gltf + .bin.
    #[arg(long)]
    glb: bool,
    /// Value layout of the .bary.
    #[arg(long, value_enum, default_value_t = LayoutArg::Umajor)]
    layout: LayoutArg,
    /// Search distance along a direction, in mean base edge lengths.
    #[arg(long, default_value_t = 0.5)]
    bound: f32,
    /// Output base name (default: the input's file stem).
    #[arg(long)]
    name: Option<String>,
    /// Replace existing outputs.
    #[arg(long)]
    force: bool,
}

fn stem(path: &Path) -> String {
    let name =
        path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_else(|| "mesh".into());
    let name = name.strip_suffix(".gz").unwrap_or(&name).to_string();
    Path::new(&name).file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or(name)
}

pub fn run(args: &BuildArgs) -> Result<()> {
    let start = Instant::now();
    let mut timings = serde_json::Map::new();
    let name =
        args.name.clone().unwrap_or_else(|| args.input.as_deref().map_or("sample".into(), stem));
    if name.is_empty() || name.contains(['/', '\\']) {
        bail!("--name must be a plain file name, got {name:?}");
    }
    let layout = match args.layout {
        LayoutArg::Umajor => Layout::UMajor,
        LayoutArg::Bird => Layout::BirdCurve,
    };
    let base_files: Vec<String> = if args.glb {
        vec![format!("{name}.glb")]
    } else {
        vec![format!("{name}.gltf"), format!("{name}.bin")]
    };
    let outputs: Vec<PathBuf> = base_files
        .iter()
        .chain([&format!("{name}.bary"), &format!("{name}.tess.glb"), &"report.json".to_string()])
        .map(|f| args.output.join(f))
        .collect();
    if !args.force
        && let Some(p) = outputs.iter().find(|p| p.exists())
    {
        bail!("{}: already exists (pass --force to overwrite)", p.display());
    }

    let t = Instant::now();
    let mut mesh = match &args.input {
        Some(p) => umesh_io::read_mesh(p)?.mesh,
        None => umesh_core::sample::default_mesh(),
    };
    let input_faces = mesh.face_count();
    let clean = cleanup(&mut mesh, &CleanupParams::default());
    crate::ensure_faces(&mesh, &clean, args.input.as_deref())?;
    timings.insert("load_clean".into(), json!(t.elapsed().as_secs_f64()));
    let unit = Normalization::fit(&mesh).context("the input has no extent")?;
    unit.apply(&mut mesh);

    let bar = ProgressBar::new(1);
    bar.set_style(
        ProgressStyle::with_template("{msg:>10} [{bar:40}] {pos}/{len} {elapsed}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let last = Mutex::new(String::new());
    let progress = |stage: &str, done: u64, total: u64| {
        if let Ok(mut l) = last.lock()
            && *l != stage
        {
            *l = stage.to_string();
            bar.set_message(stage.to_string());
            bar.set_length(total.max(1));
        }
        bar.set_position(done);
    };
    let params = StagedParams {
        ratio: args.ratio,
        level: args.level,
        levels: None,
        bound_factor: args.bound,
    };
    let staged = build_staged(&mesh, &params, &progress)?;
    bar.finish_and_clear();
    for (stage, d) in &staged.timings {
        timings.insert((*stage).into(), json!(d.as_secs_f64()));
    }
    let mut micro = staged.micro;
    let (volume, inverted) = micro.shell_volume();
    // Back to the input's units.
    let k = (1.0 / unit.scale) as f32;
    micro.transform(k, unit.center.as_vec3());
    if args.fold_bounds {
        micro.fold_bounds();
    }

    let t = Instant::now();
    std::fs::create_dir_all(&args.output)
        .with_context(|| format!("creating {}", args.output.display()))?;
    let overwrite = if args.force { Overwrite::Yes } else { Overwrite::No };
    let written = umesh_io::write_micromesh(
        &args.output,
        &name,
        &micro,
        MicromeshOptions { glb: args.glb, layout },
        overwrite,
    )?;
    let tess = micro.tessellate();
    let tess_path = args.output.join(format!("{name}.tess.glb"));
    umesh_io::write_mesh(&tess_path, &tess, overwrite)?;
    timings.insert("write".into(), json!(t.elapsed().as_secs_f64()));
    timings.insert("total".into(), json!(start.elapsed().as_secs_f64()));

    let levels = micro.topology.levels();
    let mut histogram = [0usize; 6];
    for &l in levels {
        histogram[l as usize] += 1;
    }
    let d = &staged.decimation;
    let report = json!({
        "input": args.input.as_ref().map_or("<sample>".to_string(), |p| p.display().to_string()),
        "parameters": {
            "method": "staged", "ratio": args.ratio, "level": args.level, "bound": args.bound,
            "fold_bounds": args.fold_bounds, "layout": format!("{:?}", args.layout).to_lowercase(), "glb": args.glb,
        },
        "timings_s": timings,
        "counts": {
            "input_faces": input_faces,
            "cleaned_faces": mesh.face_count(),
            "base_faces": d.faces,
            "base_vertices": d.vertices,
            "target_base_faces": d.target_faces,
            "micro_faces": tess.face_count(),
            "micro_vertices": tess.vertex_count(),
            "level_histogram": histogram,
            "bake_fallbacks": staged.fallbacks,
            "non_manifold_faces_dropped": d.non_manifold_faces_dropped,
            "vertices_split": d.vertices_split,
        },
        "cleanup": {
            "vertices_welded": clean.vertices_welded, "degenerate_faces": clean.degenerate_faces,
            "duplicate_faces": clean.duplicate_faces, "faces_flipped": clean.faces_flipped,
        },
        "decimation_relative_error": d.relative_error,
        "sizes_bytes": { "bary": written.bary_bytes, "base": written.base_bytes },
        "shell_volume": volume,
        "shell_volume_rel": volume,
        "shell_volume_input_units": volume * f64::from(k).powi(3),
        "inverted_prismoids": inverted,
        "files": written.files.iter().chain([&tess_path]).map(|p| p.display().to_string()).collect::<Vec<_>>(),
    });
    let report_path = args.output.join("report.json");
    let text = serde_json::to_vec_pretty(&report)?;
    umesh_io::write_atomic(&report_path, overwrite, |w| w.write_all(&text))?;
    println!(
        "{}: {} base faces, {} micro-faces, shell volume {:.4e} (normalized), {:.2} s",
        args.output.join(&base_files[0]).display(),
        d.faces,
        tess.face_count(),
        volume,
        start.elapsed().as_secs_f64()
    );
    Ok(())
}
