//! End-to-end tests of the `umesh` binary: output schema, exit codes, errors.

mod common;
use common::{Scratch, umesh};

#[test]
fn info_json_has_the_stable_keys() {
    let s = Scratch::new("cli");
    let path = s.join("split_cube.obj");
    umesh_io::write_mesh(&path, &umesh_core::zoo::duplicated_vertices(), umesh_io::Overwrite::Yes)
        .unwrap();
    let out = umesh().args(["info", "--json"]).arg(&path).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    for key in [
        "file",
        "faces",
        "vertices",
        "vertices_welded",
        "boundary_edges",
        "boundary_loops",
        "non_manifold_edges",
        "components",
        "watertight",
        "genus",
        "bbox_min",
        "bbox_max",
    ] {
        assert!(v.get(key).is_some(), "missing key {key}");
    }
    assert_eq!(v["vertices"], 24);
    assert_eq!(v["vertices_welded"], 8);
    assert_eq!(v["watertight"], true);
    assert_eq!(v["genus"], 0);
    assert_eq!(v["cleanup"]["vertices_welded"], 16);
}

#[test]
fn info_without_files_reports_the_sample() {
    let out = umesh().arg("info").output().unwrap();
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(text.contains("<sample>") && text.contains("watertight          yes"), "{text}");
}

#[test]
fn a_bad_file_fails_with_its_name_and_line_but_others_are_reported() {
    let s = Scratch::new("cli");
    let bad = s.join("bad.obj");
    std::fs::write(&bad, "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 7\n").unwrap();
    let good = s.join("tet.ply");
    umesh_io::write_mesh(&good, &umesh_core::zoo::tetrahedron(), umesh_io::Overwrite::Yes).unwrap();
    let out = umesh().args(["info", "--json"]).arg(&bad).arg(&good).output().unwrap();
    assert_eq!(out.status.code(), Some(1));
    let stderr = String::from_utf8(out.stderr).unwrap();
    assert!(stderr.contains("bad.obj:4:") && stderr.contains("vertex 7"), "{stderr}");
    let lines: Vec<serde_json::Value> = String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 2);
    assert!(lines[0]["error"].is_string());
    assert_eq!(lines[1]["faces"], 4);
    let missing = umesh().args(["info", "/no/such/file.obj"]).output().unwrap();
    assert_eq!(missing.status.code(), Some(1));
}

#[test]
fn tessellate_writes_a_watertight_mixed_tessellation() {
    let s = Scratch::new("cli");
    let input = s.join("tess_cube.obj");
    umesh_io::write_mesh(&input, &umesh_core::zoo::cube(), umesh_io::Overwrite::Yes).unwrap();
    let levels = s.join("tess_levels.txt");
    std::fs::write(&levels, "3 0 0 0\n0 0 0 0 0 0 0 0\n").unwrap();
    let out = s.join("tess_cube.glb");
    let run = umesh()
        .arg("tessellate")
        .arg(&input)
        .arg("--levels")
        .arg(&levels)
        .arg("-o")
        .arg(&out)
        .output()
        .unwrap();
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let m = umesh_io::read_mesh(&out).unwrap().mesh;
    let mut welded = m.clone();
    umesh_core::weld(&mut welded, None);
    assert!(umesh_core::validate(&welded).is_watertight());
    // The output exists now: without --force it is kept and the run fails.
    let again = umesh()
        .arg("tessellate")
        .arg(&input)
        .arg("-l")
        .arg("1")
        .arg("-o")
        .arg(&out)
        .output()
        .unwrap();
    assert_eq!(again.status.code(), Some(1));
    assert_eq!(umesh_io::read_mesh(&out).unwrap().mesh, m);
    let bad = s.join("tess_bad_levels.txt");
    std::fs::write(&bad, "1 2 x").unwrap();
    let run = umesh()
        .arg("tessellate")
        .arg(&input)
        .arg("--levels")
        .arg(&bad)
        .arg("-o")
        .arg(s.join("x.glb"))
        .output()
        .unwrap();
    assert!(String::from_utf8_lossy(&run.stderr).contains("tess_bad_levels.txt:1: 'x'"));
}

#[test]
fn render_writes_pngs() {
    let s = Scratch::new("cli");
    let dir = s.join("renders");
    let mesh = s.join("render_cube.ply");
    umesh_io::write_mesh(&mesh, &umesh_core::zoo::cube(), umesh_io::Overwrite::Yes).unwrap();
    let run = umesh()
        .arg("render")
        .arg(&mesh)
        .args(["--views", "3", "--res", "32", "-o"])
        .arg(&dir)
        .output()
        .unwrap();
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let mut names: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    names.sort();
    assert_eq!(names, vec!["view_000.png", "view_001.png", "view_002.png"]);
    let bytes = std::fs::read(dir.join("view_000.png")).unwrap();
    assert!(bytes.starts_with(b"\x89PNG"));
    let bad = umesh()
        .arg("render")
        .arg(&mesh)
        .args(["--views", "3", "--view", "5", "-o"])
        .arg(&dir)
        .output()
        .unwrap();
    assert_eq!(bad.status.code(), Some(1));
}

#[test]
fn build_writes_every_output_and_refuses_to_overwrite() {
    let s = Scratch::new("cli");
    let input = s.join("build_in.ply");
    umesh_io::write_mesh(
        &input,
        &umesh_core::sample::noisy_sphere(10, 2),
        umesh_io::Overwrite::Yes,
    )
    .unwrap();
    let dir = s.join("build_out");
    let run = umesh()
        .arg("build")
        .arg(&input)
        .args(["--ratio", "8", "--level", "2", "-o"])
        .arg(&dir)
        .output()
        .unwrap();
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    for f in ["build_in.gltf", "build_in.bin", "build_in.bary", "build_in.tess.glb", "report.json"]
    {
        assert!(dir.join(f).exists(), "{f} missing");
    }
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("report.json")).unwrap()).unwrap();
    assert_eq!(
        report["counts"]["micro_faces"],
        report["counts"]["base_faces"].as_u64().unwrap() * 16
    );
    assert!(report["shell_volume"].as_f64().unwrap() > 0.0);
    // The CLI's stages around the library's: reading first, writing and
    // evaluating before `total`, which covers every stage.
    let timings = report["timings"].as_array().unwrap();
    let stages: Vec<&str> = timings.iter().map(|t| t["stage"].as_str().unwrap()).collect();
    assert_eq!(stages[0], "read");
    assert_eq!(stages[stages.len() - 3..], ["write", "evaluate", "total"]);
    let seconds: Vec<f64> = timings.iter().map(|t| t["seconds"].as_f64().unwrap()).collect();
    let (total, parts) = seconds.split_last().unwrap();
    assert!(parts.iter().all(|&s| s >= 0.0));
    assert!(parts.iter().sum::<f64>() <= *total * (1.0 + 1e-9), "{timings:?}");
    assert!(seconds[stages.len() - 2] > 0.0, "the evaluation took no time");
    let micro = umesh_io::read_micromesh(dir.join("build_in.gltf")).unwrap();
    let tess = umesh_io::read_mesh(dir.join("build_in.tess.glb")).unwrap().mesh;
    for (a, b) in micro.positions().iter().zip(&tess.positions) {
        assert!(a.distance(*b) < 1e-5);
    }
    let again = umesh().arg("build").arg(&input).arg("-o").arg(&dir).output().unwrap();
    assert_eq!(again.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&again.stderr).contains("already exists"));
    // Unfolded bounds, pack16 values and GLB output: the same micro-mesh.
    let run = umesh()
        .arg("build")
        .arg(&input)
        .args(["--ratio", "8", "--level", "3", "--unfolded-bounds", "--bary-values", "pack16"])
        .args(["--glb", "--force", "-o"])
        .arg(&dir)
        .output()
        .unwrap();
    assert!(run.status.success());
    let unfolded = umesh_io::read_micromesh(dir.join("build_in.glb")).unwrap();
    assert!(!unfolded.is_folded());
    let bary_bytes = || std::fs::metadata(dir.join("build_in.bary")).unwrap().len();
    let pack16 = bary_bytes();
    let run = umesh()
        .arg("build")
        .arg(&input)
        .args(["--ratio", "8", "--level", "3", "--glb", "--force", "-o"])
        .arg(&dir)
        .output()
        .unwrap();
    assert!(run.status.success());
    let folded = umesh_io::read_micromesh(dir.join("build_in.glb")).unwrap();
    assert!(folded.is_folded());
    for (a, b) in folded.positions().iter().zip(unfolded.positions()) {
        assert!(a.distance(b) < 1e-5, "{a} vs {b}");
    }
    // Packed values: 11 bits instead of 16, each triangle padded to 32 bits
    // (64 bytes instead of 90 for the 45 values of a level-3 triangle).
    assert!(bary_bytes() * 4 < pack16 * 3, "{} vs {pack16}", bary_bytes());
}

#[test]
fn eval_reports_the_stable_keys_and_images() {
    let s = Scratch::new("cli");
    let input = s.join("eval_in.ply");
    umesh_io::write_mesh(
        &input,
        &umesh_core::sample::noisy_sphere(10, 4),
        umesh_io::Overwrite::Yes,
    )
    .unwrap();
    let dir = s.join("eval_build");
    let run = umesh()
        .arg("build")
        .arg(&input)
        .args(["--ratio", "8", "--level", "2", "-o"])
        .arg(&dir)
        .output()
        .unwrap();
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let json_path = s.join("eval.json");
    let images = s.join("eval_images");
    let run = umesh()
        .arg("eval")
        .arg(&input)
        .arg(dir.join("eval_in.gltf"))
        .args(["--views", "2", "--res", "48", "--json"])
        .arg(&json_path)
        .arg("--images")
        .arg(&images)
        .output()
        .unwrap();
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&json_path).unwrap()).unwrap();
    for key in [
        "psnr",
        "psnr_masked",
        "silhouette_error_share",
        "psnr_silhouettes_only",
        "psnr_interior_only",
        "interior_edge_error_share",
        "interior_edge_pixel_share",
        "psnr_interior_edges_only",
        "coverage_missed",
        "coverage_extra",
        "shell_volume",
        "inverted_prismoids",
        "error_avg",
        "error_max",
        "isotropy_base",
        "isotropy_micro",
        "bary_bytes",
        "base_faces",
        "micro_faces",
        "level_histogram",
        "per_view_psnr",
    ] {
        assert!(v.get(key).is_some(), "missing {key}");
    }
    assert!(v["psnr"].as_f64().unwrap() > 25.0, "{}", v["psnr"]);
    let share = v["silhouette_error_share"].as_f64().unwrap();
    assert!((0.0..=1.0).contains(&share), "{share}");
    assert!(v["error_avg"].as_f64().unwrap() < 0.01);
    assert_eq!(v["per_view_psnr"].as_array().unwrap().len(), 2);
    assert!(images.join("view_001.png").exists());
}
