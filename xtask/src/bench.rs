//! `cargo xtask bench staged`: the staged baseline over the dataset — per
//! mesh one construction and one evaluation, in-process through the same
//! library calls as `umesh build` and `umesh eval` (typed results, no JSON
//! parsing), timed, with the metrics in a table. Writes
//! `target/bench/staged/results.md` and `results.json`.

use anyhow::{Context, Result};
use serde::Serialize;
use std::path::Path;
use std::time::Instant;
use umesh_eval::{EvalParams, Evaluation, evaluate};
use umesh_opt::{BuildParams, BuildReport, construct};

/// One row of the results.
#[derive(Serialize)]
struct Row {
    mesh: String,
    build_seconds: f64,
    eval_seconds: f64,
    report: BuildReport,
    eval: Evaluation,
}

fn fmt_psnr(x: f64) -> String {
    if x.is_finite() { format!("{x:.2}") } else { "inf".into() }
}

/// Runs the staged benchmark over `data/meshes`, writing into `out`.
///
/// # Errors
/// When the data is missing, a mesh cannot be read or built, or an output
/// cannot be written.
pub fn staged(data: &Path, out: &Path) -> Result<()> {
    let files = crate::table::meshes(data, None)?;
    std::fs::create_dir_all(out)?;
    let mut rows = Vec::new();
    let mut table = String::from(
        "| mesh | faces | base faces | micro-faces | build (s) | PSNR (dB) | masked | shell volume | error avg | error max | isotropy base / micro |\n|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|\n",
    );
    let params = BuildParams::default();
    let eval_params = EvalParams::default();
    for file in &files {
        let name = file.file_name().unwrap_or_default().to_string_lossy().into_owned();
        let original = umesh_io::read_mesh(file)?.mesh;
        let t = Instant::now();
        let built = construct(original.clone(), &params, &|_, _, _| {})
            .with_context(|| format!("building {name}"))?;
        let build_seconds = t.elapsed().as_secs_f64();
        // Evaluate what a user would read back: the files' precision is the
        // micro-mesh's (values are UNORM11 steps already).
        let mut original = original;
        umesh_core::cleanup(&mut original, &umesh_core::CleanupParams::default());
        let t = Instant::now();
        let e = evaluate(&original, &built.micro, &eval_params, &|_, _, _| {})
            .with_context(|| format!("evaluating {name}"))?;
        let eval_seconds = t.elapsed().as_secs_f64();
        table.push_str(&format!(
            "| {name} | {} | {} | {} | {build_seconds:.2} | {} | {} | {:.3e} | {:.3e} | {:.3e} | {:.3} / {:.3} |\n",
            built.report.counts.input_faces,
            e.base_faces,
            e.micro_faces,
            fmt_psnr(e.psnr),
            fmt_psnr(e.psnr_masked),
            e.shell_volume,
            e.error.avg,
            e.error.max,
            e.isotropy_base,
            e.isotropy_micro,
        ));
        println!("{name}: built in {build_seconds:.2} s, PSNR {}", fmt_psnr(e.psnr));
        rows.push(Row { mesh: name, build_seconds, eval_seconds, report: built.report, eval: e });
    }
    std::fs::write(out.join("results.md"), &table)?;
    std::fs::write(out.join("results.json"), serde_json::to_vec_pretty(&rows)?)?;
    println!("\n{table}\nwritten to {}", out.display());
    Ok(())
}
