//! `cargo xtask bench staged`: the staged baseline over the dataset — one
//! `umesh build` and one `umesh eval` per mesh, timed, with the metrics in a
//! table. Writes `target/bench/staged/results.md` and `results.json`.

use anyhow::{Context, Result, bail};
use serde_json::{Value, json};
use std::path::Path;
use std::time::Instant;

/// Runs the staged benchmark over `data/meshes` with the binary `umesh`,
/// writing into `out`.
///
/// # Errors
/// When the data is missing, a command fails, or an output cannot be written.
pub fn staged(data: &Path, umesh: &Path, out: &Path) -> Result<()> {
    let meshes = data.join("meshes");
    let mut files: Vec<_> = std::fs::read_dir(&meshes)
        .with_context(|| format!("the benchmark needs {}", meshes.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_file())
        .collect();
    files.sort();
    std::fs::create_dir_all(out)?;
    let mut rows = Vec::new();
    let mut table = String::from(
        "| mesh | faces | base faces | micro-faces | build (s) | PSNR (dB) | masked | shell volume | error avg | error max | isotropy base / micro |\n|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|\n",
    );
    for file in &files {
        let name = file.file_name().unwrap_or_default().to_string_lossy().into_owned();
        let dir = out.join("builds").join(&name);
        let t = Instant::now();
        let build = std::process::Command::new(umesh)
            .arg("build")
            .arg(file)
            .arg("-o")
            .arg(&dir)
            .args(["--name", "m", "--force"])
            .output()?;
        let build_s = t.elapsed().as_secs_f64();
        if !build.status.success() {
            bail!("{name}: umesh build failed: {}", String::from_utf8_lossy(&build.stderr));
        }
        let metrics = dir.join("eval.json");
        let eval = std::process::Command::new(umesh)
            .arg("eval")
            .arg(file)
            .arg(dir.join("m.gltf"))
            .arg("--json")
            .arg(&metrics)
            .arg("--force")
            .output()?;
        if !eval.status.success() {
            bail!("{name}: umesh eval failed: {}", String::from_utf8_lossy(&eval.stderr));
        }
        let m: Value = serde_json::from_slice(&std::fs::read(&metrics)?)?;
        let report: Value = serde_json::from_slice(&std::fs::read(dir.join("report.json"))?)?;
        let num = |v: &Value| v.as_f64().map_or_else(|| v.to_string(), |x| format!("{x:.2}"));
        table.push_str(&format!(
            "| {name} | {} | {} | {} | {build_s:.2} | {} | {} | {:.3e} | {:.3e} | {:.3e} | {:.3} / {:.3} |\n",
            report["counts"]["input_faces"],
            m["base_faces"],
            m["micro_faces"],
            num(&m["psnr"]),
            num(&m["psnr_masked"]),
            m["shell_volume"].as_f64().unwrap_or(f64::NAN),
            m["error_avg"].as_f64().unwrap_or(f64::NAN),
            m["error_max"].as_f64().unwrap_or(f64::NAN),
            m["isotropy_base"].as_f64().unwrap_or(f64::NAN),
            m["isotropy_micro"].as_f64().unwrap_or(f64::NAN),
        ));
        println!("{name}: built in {build_s:.2} s, PSNR {}", num(&m["psnr"]));
        rows.push(json!({ "mesh": name, "build_seconds": build_s, "report": report, "eval": m }));
    }
    std::fs::write(out.join("results.md"), &table)?;
    std::fs::write(out.join("results.json"), serde_json::to_vec_pretty(&rows)?)?;
    println!("\n{table}\nwritten to {}", out.display());
    Ok(())
}
