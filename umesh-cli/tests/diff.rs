//! `umesh build --method diff` end to end on a small mesh with few
//! iterations: the training loss falls at the final level, the held-out
//! PSNR (`umesh eval`) stays close to its own staged start, the files read
//! back, and the report carries the loss curves.
//!
//! The method is experimental: on this sphere it does not yet beat its
//! staged start on held-out views (41.2 against 42.2 dB when this test was
//! written; issue 14 asks for ≥), so the test guards against a collapse,
//! not for the improvement still to come.

use std::path::PathBuf;

mod common;
use common::{Scratch, umesh};

/// `DIR/sphere.ply`: the noisy sphere with `20·freq²` faces.
fn sphere(dir: &std::path::Path, freq: u32) -> PathBuf {
    let input = dir.join("sphere.ply");
    let mesh = umesh_core::sample::noisy_sphere(freq, 3);
    umesh_io::write_mesh(&input, &mesh, umesh_io::Overwrite::Yes).unwrap();
    input
}

fn psnr(input: &PathBuf, gltf: &PathBuf, json: &PathBuf) -> f64 {
    let run = umesh()
        .arg("eval")
        .arg(input)
        .arg(gltf)
        .args(["--views", "6", "--res", "96", "--force", "--json"])
        .arg(json)
        .output()
        .unwrap();
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(json).unwrap()).unwrap();
    v["psnr"].as_f64().unwrap()
}

#[test]
fn diff_trains_and_stays_near_its_staged_start() {
    let d = Scratch::new("diff-train");
    let input = sphere(&d, 24);
    let common = ["--ratio", "16", "--level", "2"];
    let staged = umesh()
        .arg("build")
        .arg(&input)
        .arg("-o")
        .arg(d.join("staged"))
        .args(common)
        .output()
        .unwrap();
    assert!(staged.status.success(), "{}", String::from_utf8_lossy(&staged.stderr));
    let diff = umesh()
        .arg("build")
        .arg(&input)
        .arg("-o")
        .arg(d.join("diff"))
        .args(common)
        .args(["--method", "diff", "--progressive", "--iterations", "120", "--train-res", "96"])
        .args(["--views", "16"])
        .args(["--batch", "2", "--lr", "1e-3"])
        .output()
        .unwrap();
    assert!(diff.status.success(), "{}", String::from_utf8_lossy(&diff.stderr));

    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(d.join("diff/report.json")).unwrap()).unwrap();
    assert_eq!(report["parameters"]["method"], "diff");
    let curve = report["optimization"]["curve"].as_array().unwrap();
    assert_eq!(curve.len(), 120);
    // The training loss at the final level (the image term and the
    // weighted surface and shell terms; the base's isotropy does not move
    // it): its last stretch below its first.
    let weight = |k: &str| report["parameters"]["diff"][k].as_f64().unwrap();
    let (surface, shell) = (weight("surface_weight"), weight("shell_weight"));
    let loss = |p: &serde_json::Value| {
        let term = |k: &str| p[k].as_f64().unwrap();
        term("image") + surface * term("surface") + shell * term("shell")
    };
    let last_level: Vec<f64> = curve.iter().filter(|p| p["level"] == 2).map(loss).collect();
    assert!(last_level.len() >= 40, "{} iterations at the final level", last_level.len());
    let mean = |s: &[f64]| s.iter().sum::<f64>() / s.len() as f64;
    let (head, tail) = (mean(&last_level[..16]), mean(&last_level[last_level.len() - 16..]));
    assert!(tail < head, "training loss did not fall: {head} → {tail}");

    let p_staged = psnr(&input, &d.join("staged/sphere.gltf"), &d.join("staged.json"));
    let p_diff = psnr(&input, &d.join("diff/sphere.gltf"), &d.join("diff.json"));
    assert!(
        p_diff > p_staged - 2.0,
        "held-out PSNR {p_diff:.2} dB, more than 2 dB below the staged start {p_staged:.2} dB"
    );
    // The files read back like the staged ones.
    let micro = umesh_io::read_micromesh(d.join("diff/sphere.gltf")).unwrap();
    assert!(umesh_core::validate(&micro.tessellate()).faces > 0);
}

#[test]
fn a_harmful_optimization_gives_back_the_staged_result() {
    let d = Scratch::new("diff-select");
    let input = sphere(&d, 16);
    let common = ["--ratio", "16", "--level", "2", "--no-eval"];
    let staged = umesh()
        .arg("build")
        .arg(&input)
        .arg("-o")
        .arg(d.join("staged"))
        .args(common)
        // The differentiable method's default: its start is this build.
        .args(["--regularize", "auto"])
        .output()
        .unwrap();
    assert!(staged.status.success(), "{}", String::from_utf8_lossy(&staged.stderr));
    // A learning rate far too large: the held-out views get worse. No
    // shading fit, whose result would be a third candidate (and on this
    // sphere a better one than the staged bake).
    let diff = |out: &str, validation: &str| {
        umesh()
            .arg("build")
            .arg(&input)
            .arg("-o")
            .arg(d.join(out))
            .args(common)
            .args(["--method", "diff", "--iterations", "12", "--train-res", "64", "--views", "8"])
            .args(["--batch", "2", "--lr", "0.5", "--shading-iterations", "0"])
            .args(["--validation-views", validation])
            .output()
            .unwrap()
    };
    let run = diff("diff", "6");
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(stderr.contains("the staged result is kept"), "{stderr}");
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(d.join("diff/report.json")).unwrap()).unwrap();
    let v = &report["optimization"]["validation"];
    assert_eq!(v["kept"], "staged");
    assert_eq!(v["views"], 6);
    assert!(v["psnr_staged"].as_f64().unwrap() > v["psnr_optimized"].as_f64().unwrap());
    let timings = report["timings"].as_array().unwrap();
    assert!(timings.iter().any(|t| t["stage"] == "validate"));
    // `--no-eval`: the files are written, not evaluated.
    let last: Vec<_> = timings[timings.len() - 2..].iter().map(|t| &t["stage"]).collect();
    assert_eq!(last, ["write", "total"]);
    // What was written is the staged build's micro-mesh, byte for byte.
    for f in ["sphere.bary", "sphere.bin"] {
        assert_eq!(
            std::fs::read(d.join("staged").join(f)).unwrap(),
            std::fs::read(d.join("diff").join(f)).unwrap(),
            "{f}"
        );
    }
    // Without the check the optimized (worse) one is written.
    let run = diff("unchecked", "0");
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(d.join("unchecked/report.json")).unwrap()).unwrap();
    assert!(report["optimization"]["validation"].is_null());
    assert_ne!(
        std::fs::read(d.join("staged/sphere.bary")).unwrap(),
        std::fs::read(d.join("unchecked/sphere.bary")).unwrap()
    );
}

#[test]
fn bad_optimizer_options_are_usage_errors() {
    let d = Scratch::new("diff-usage");
    let build = |out: &str, flags: &[&str]| {
        umesh()
            .args(["build", "--method", "diff", "-o"])
            .arg(d.join(out))
            .args(flags)
            .output()
            .unwrap()
    };
    for flags in [
        &["--iterations", "0"][..],
        &["--train-res", "8"],
        &["--lr", "nan"],
        &["--lambda-base", "-1"],
        &["--surface-weight", "-1"],
    ] {
        let run = build("x", flags);
        assert_eq!(
            run.status.code(),
            Some(2),
            "{flags:?}: {}",
            String::from_utf8_lossy(&run.stderr)
        );
    }
    // These pass clap and are refused by the library before any work: a
    // batch larger than the views, a final tuning as long as the run, one
    // that would start before a progressive run's last level, and a
    // distance ratio below 1.
    for (flags, name) in [
        (&["--views", "4", "--batch", "8"][..], "batch"),
        (&["--iterations", "100", "--final-iterations", "100"], "final_iterations"),
        (&["--progressive", "--final-iterations", "1400"], "final_iterations"),
        (&["--max-distance-ratio", "0.5"], "max_distance_ratio"),
    ] {
        let run = build("y", flags);
        let stderr = String::from_utf8_lossy(&run.stderr);
        assert_eq!(run.status.code(), Some(1), "{flags:?}: {stderr}");
        assert!(stderr.contains(name), "{flags:?}: {stderr}");
        assert!(!d.join("y").exists(), "{flags:?}");
    }
}

/// A diff build killed after its first checkpoint and resumed with
/// `--resume` writes the same files, byte for byte, as one that ran
/// through; the checkpoint is gone afterwards.
#[test]
fn a_killed_build_resumes_to_the_same_files() {
    let d = Scratch::new("diff-resume");
    let input = sphere(&d, 16);
    let args = |out: &PathBuf| {
        let mut c = umesh();
        c.arg("build").arg(&input).arg("-o").arg(out);
        c.args(["--ratio", "16", "--level", "2", "--method", "diff", "--iterations", "400"]);
        c.args(["--train-res", "48", "--views", "8", "--batch", "1", "--checkpoint-every", "5"]);
        c
    };
    let (full, cut) = (d.join("full"), d.join("cut"));
    let run = args(&full).output().unwrap();
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    assert!(!full.join(".umesh-checkpoint.json").exists());

    let mut child = args(&cut).stderr(std::process::Stdio::null()).spawn().unwrap();
    let checkpoint = cut.join(".umesh-checkpoint.json");
    let t = std::time::Instant::now();
    while !checkpoint.exists() && t.elapsed().as_secs() < 60 {
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    child.kill().unwrap();
    let _ = child.wait();
    assert!(checkpoint.exists(), "no checkpoint within 60 s");
    assert!(!cut.join("sphere.bary").exists(), "the run ended before it was killed");
    let kept = d.join("kept");
    std::fs::create_dir_all(&kept).unwrap();
    std::fs::copy(&checkpoint, kept.join(".umesh-checkpoint.json")).unwrap();

    let run = args(&cut).arg("--resume").arg(&cut).output().unwrap();
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    for f in ["sphere.gltf", "sphere.bin", "sphere.bary", "sphere.tess.glb"] {
        let (a, b) = (std::fs::read(full.join(f)).unwrap(), std::fs::read(cut.join(f)).unwrap());
        assert!(a == b, "{f} differs after resuming");
    }
    assert!(!checkpoint.exists());
    // A checkpoint of other options is refused, naming why.
    let run = args(&d.join("other")).args(["--seed", "9", "--resume"]).arg(&kept).output().unwrap();
    assert_eq!(run.status.code(), Some(1));
    let e = String::from_utf8_lossy(&run.stderr);
    assert!(e.contains("does not belong to this run") && e.contains("other options"), "{e}");
    // So is one of the same options but another staged start (the staged
    // options are not the optimization's).
    let run = args(&d.join("another"))
        .args(["--directions", "normals", "--resume"])
        .arg(&kept)
        .output()
        .unwrap();
    assert_eq!(run.status.code(), Some(1));
    let e = String::from_utf8_lossy(&run.stderr);
    assert!(e.contains("starts from another micro-mesh"), "{e}");
    assert!(!d.join("another").join("sphere.bary").exists());
}
