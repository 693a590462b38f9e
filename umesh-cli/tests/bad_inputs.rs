//! The CLI under bad input (issue 12): every case gets a result or a clear
//! error (exit 1 naming the file, exit 2 for a bad flag), never an abort,
//! panic, hang or silent garbage, and nothing half-written is left behind.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

mod common;
use common::{Scratch, umesh};

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// No Rust panic, no C abort, no signal.
fn no_crash(o: &Output) {
    let e = stderr(o);
    assert!(!e.contains("panicked") && o.status.code().is_some(), "crashed: {e}");
}

fn files_in(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .map(|r| r.flatten().map(|e| e.file_name().to_string_lossy().into_owned()).collect())
        .unwrap_or_default();
    v.sort();
    v
}

fn build(input: &Path, out: &Path, extra: &[&str]) -> Output {
    umesh().arg("build").arg(input).arg("-o").arg(out).args(extra).output().unwrap()
}

#[test]
fn tiny_meshes_build_instead_of_aborting() {
    let d = Scratch::new("bad-tiny");
    let cases = [
        ("tri.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n"),
        ("quad.obj", "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3\nf 1 3 4\n"),
        ("open_tet.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 3 2\nf 1 2 4\nf 2 3 4\n"),
        ("nan.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nv nan 0 0\nf 1 2 3\nf 1 2 4\n"),
    ];
    for (name, text) in cases {
        let input = d.join(name);
        std::fs::write(&input, text).unwrap();
        let out = d.join(format!("{name}.out"));
        let run = build(&input, &out, &["--level", "2"]);
        no_crash(&run);
        assert!(run.status.success(), "{name}: {}", stderr(&run));
        let stem = name.trim_end_matches(".obj");
        assert!(umesh_io::read_micromesh(out.join(format!("{stem}.gltf"))).is_ok(), "{name}");
    }
}

#[test]
fn bad_flags_are_usage_errors_before_any_work() {
    let d = Scratch::new("bad-flags");
    let input = d.join("tri.obj");
    std::fs::write(&input, "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n").unwrap();
    for flags in [
        &["--bound=-1"][..],
        &["--bound", "nan"],
        &["--bound", "inf"],
        &["--level", "9"],
        &["--ratio", "0.5"],
        &["--ratio", "nan"],
        &["--clip-quantile", "0"],
        &["--clip-quantile", "1.5"],
        &["--smooth-scales", "0.5,1"],
        &["--smooth-scales", "0.5,,0"],
        &["--smooth-scales", ""],
    ] {
        let run = build(&input, &d.join("out"), flags);
        no_crash(&run);
        assert_eq!(run.status.code(), Some(2), "{flags:?}: {}", stderr(&run));
        assert!(!d.join("out").exists(), "{flags:?} created the output folder");
    }
    // A missing input is refused before any output appears too.
    let run = build(&d.join("missing.obj"), &d.join("out2"), &[]);
    assert_eq!(run.status.code(), Some(1));
    assert!(stderr(&run).contains("missing.obj"));
    assert!(!d.join("out2").exists());
}

/// A small built micro-mesh to evaluate.
fn built(d: &Path) -> (PathBuf, PathBuf) {
    let input = d.join("s.ply");
    umesh_io::write_mesh(&input, &umesh_core::sample::noisy_sphere(6, 1), umesh_io::Overwrite::Yes)
        .unwrap();
    let out = d.join("built");
    let run = build(&input, &out, &["--ratio", "8", "--level", "1"]);
    assert!(run.status.success(), "{}", stderr(&run));
    (input, out.join("s.gltf"))
}

#[test]
fn eval_checks_its_options_and_outputs_first() {
    let d = Scratch::new("bad-eval");
    let (input, gltf) = built(&d);
    let eval =
        |extra: &[&str]| umesh().arg("eval").arg(&input).arg(&gltf).args(extra).output().unwrap();
    let run = eval(&["--views", "1000000"]);
    no_crash(&run);
    assert_eq!(run.status.code(), Some(2), "{}", stderr(&run));
    let run = eval(&["--res", "4"]);
    assert_eq!(run.status.code(), Some(2));
    // An existing --json target fails before the evaluation, and no image
    // is written.
    let json = d.join("m.json");
    std::fs::write(&json, "{}").unwrap();
    let images = d.join("imgs");
    let run = eval(&[
        "--views",
        "2",
        "--res",
        "16",
        "--json",
        json.to_str().unwrap(),
        "--images",
        images.to_str().unwrap(),
    ]);
    assert_eq!(run.status.code(), Some(1));
    assert!(
        stderr(&run).contains("m.json") && stderr(&run).contains("--force"),
        "{}",
        stderr(&run)
    );
    assert!(files_in(&images).is_empty(), "{:?}", files_in(&images));
    // --images naming a file.
    let run = eval(&["--views", "2", "--res", "16", "--images", json.to_str().unwrap()]);
    assert_eq!(run.status.code(), Some(1));
    assert!(stderr(&run).contains("m.json"), "{}", stderr(&run));
    // An existing view image is found before the work.
    std::fs::create_dir_all(&images).unwrap();
    std::fs::write(images.join("view_001.png"), b"x").unwrap();
    let run = eval(&["--views", "2", "--res", "16", "--images", images.to_str().unwrap()]);
    assert_eq!(run.status.code(), Some(1));
    assert!(stderr(&run).contains("view_001.png"));
    assert_eq!(files_in(&images), vec!["view_001.png"]);
}

#[test]
fn inputs_beyond_single_precision_are_refused() {
    let d = Scratch::new("bad-huge");
    let input = d.join("huge.obj");
    std::fs::write(
        &input,
        "v -2e38 0 0\nv 2e38 0 0\nv 0 2e38 0\nv 0 0 2e38\nf 1 2 3\nf 1 3 4\nf 2 4 3\nf 1 4 2\n",
    )
    .unwrap();
    let out = d.join("out");
    let run = build(&input, &out, &[]);
    no_crash(&run);
    assert_eq!(run.status.code(), Some(1), "{}", stderr(&run));
    assert!(
        stderr(&run).contains("huge.obj") && stderr(&run).contains("diagonal"),
        "{}",
        stderr(&run)
    );
    assert!(files_in(&out).is_empty(), "{:?}", files_in(&out));
}

#[test]
fn a_byte_order_mark_does_not_shift_obj_indices() {
    let d = Scratch::new("bad-bom");
    let input = d.join("bom.obj");
    // Four vertices, the last unused: with the BOM misread, the first `v`
    // line would be lost and the face would silently use the wrong ones.
    std::fs::write(&input, "\u{feff}v 0 0 0\nv 1 0 0\nv 0 1 0\nv 5 5 5\nf 1 2 3\n").unwrap();
    let run = umesh().args(["info", "--json"]).arg(&input).output().unwrap();
    assert!(run.status.success(), "{}", stderr(&run));
    let v: serde_json::Value = serde_json::from_slice(&run.stdout).unwrap();
    assert_eq!(v["vertices"], 4);
    assert_eq!(v["bbox_max"], serde_json::json!([1.0, 1.0, 0.0]));
}

#[test]
fn tessellate_refuses_an_empty_mesh_and_creates_its_folder() {
    let d = Scratch::new("bad-tess");
    let input = d.join("degenerate.obj");
    std::fs::write(&input, "v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\n").unwrap();
    let out = d.join("sub/dir/t.glb");
    let run = umesh().arg("tessellate").arg(&input).arg("-o").arg(&out).output().unwrap();
    assert_eq!(run.status.code(), Some(1));
    assert!(stderr(&run).contains("degenerate.obj") && stderr(&run).contains("no usable face"));
    assert!(!out.exists());
    let good = d.join("tet.obj");
    umesh_io::write_mesh(&good, &umesh_core::zoo::tetrahedron(), umesh_io::Overwrite::Yes).unwrap();
    let run =
        umesh().arg("tessellate").arg(&good).args(["-l", "1", "-o"]).arg(&out).output().unwrap();
    assert!(run.status.success(), "{}", stderr(&run));
    assert!(out.exists());
}

#[test]
fn collapsed_components_are_kept_and_reported() {
    let d = Scratch::new("bad-components");
    let mut mesh = umesh_core::sample::icosphere(12);
    for k in 0..10 {
        let small = umesh_core::sample::icosphere(1);
        let off = mesh.vertex_count() as u32;
        let shift = umesh_core::Vec3::new(2.0 + 0.1 * k as f32, 0.0, 0.0);
        mesh.positions.extend(small.positions.iter().map(|p| *p * 0.02 + shift));
        mesh.triangles.extend(small.triangles.iter().map(|t| t.map(|i| i + off)));
    }
    let input = d.join("spheres.ply");
    umesh_io::write_mesh(&input, &mesh, umesh_io::Overwrite::Yes).unwrap();
    let out = d.join("out");
    let run = build(&input, &out, &["--ratio", "1000000", "--level", "1"]);
    assert!(run.status.success(), "{}", stderr(&run));
    assert!(
        stderr(&run).contains("warning") && stderr(&run).contains("components"),
        "{}",
        stderr(&run)
    );
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("report.json")).unwrap()).unwrap();
    assert!(!report["warnings"].as_array().unwrap().is_empty());
    assert_eq!(report["counts"]["components"], 11);
    let micro = umesh_io::read_micromesh(out.join("spheres.gltf")).unwrap();
    assert_eq!(umesh_core::validate(&micro.base).components, 11);
    // Allowed to drop: fewer components, said so.
    let run = build(
        &input,
        &out,
        &["--ratio", "1000000", "--level", "1", "--force", "--allow-dropped-components"],
    );
    assert!(run.status.success(), "{}", stderr(&run));
    let micro = umesh_io::read_micromesh(out.join("spheres.gltf")).unwrap();
    assert!(umesh_core::validate(&micro.base).components < 11);
    assert!(stderr(&run).contains("no face in the base mesh"), "{}", stderr(&run));
}

#[test]
fn a_failed_build_leaves_no_partial_set() {
    let d = Scratch::new("bad-partial");
    let input = d.join("tet.obj");
    umesh_io::write_mesh(&input, &umesh_core::zoo::tetrahedron(), umesh_io::Overwrite::Yes)
        .unwrap();
    let out = d.join("out");
    // report.json is a non-empty folder: the last rename fails.
    std::fs::create_dir_all(out.join("report.json/keep")).unwrap();
    let run = build(&input, &out, &["--force", "--level", "1"]);
    no_crash(&run);
    assert_eq!(run.status.code(), Some(1), "{}", stderr(&run));
    assert_eq!(files_in(&out), vec!["report.json"], "{}", stderr(&run));
}

#[test]
fn an_interrupted_build_removes_its_temporary_files() {
    let d = Scratch::new("bad-interrupt");
    let input = d.join("big.ply");
    umesh_io::write_mesh(
        &input,
        &umesh_core::sample::noisy_sphere(60, 1),
        umesh_io::Overwrite::Yes,
    )
    .unwrap();
    let out = d.join("out");
    std::fs::create_dir_all(&out).unwrap();
    let mut child = umesh()
        .arg("build")
        .arg(&input)
        .arg("-o")
        .arg(&out)
        .args(["--level", "3", "--ratio", "4"])
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // Wait for the staging folder (the write stage), then SIGTERM.
    let start = std::time::Instant::now();
    let staging = loop {
        if let Some(s) = files_in(&out).into_iter().find(|f| f.starts_with(".umesh-build")) {
            break Some(s);
        }
        if child.try_wait().unwrap().is_some() || start.elapsed().as_secs() > 120 {
            break None;
        }
        std::thread::sleep(std::time::Duration::from_millis(5));
    };
    if staging.is_some() {
        let status =
            Command::new("kill").arg("-TERM").arg(child.id().to_string()).status().unwrap();
        assert!(status.success());
    }
    let status = child.wait().unwrap();
    let left = files_in(&out);
    if staging.is_some() && status.code() == Some(130) {
        eprintln!("interrupted while writing");
        assert!(left.is_empty(), "{left:?}");
    } else {
        // The build finished before the signal landed: the set is complete.
        assert!(left.iter().all(|f| !f.ends_with(".tmp")), "{left:?}");
    }
}

#[test]
fn gltf_uris_outside_the_folder_are_refused() {
    let d = Scratch::new("bad-uri");
    let gltf = r#"{"asset":{"version":"2.0"},"buffers":[{"uri":"../../../../etc/passwd","byteLength":36}],
        "bufferViews":[{"buffer":0,"byteLength":36}],
        "accessors":[{"bufferView":0,"componentType":5126,"count":3,"type":"VEC3","min":[0,0,0],"max":[1,1,1]}],
        "meshes":[{"primitives":[{"attributes":{"POSITION":0}}]}],"nodes":[{"mesh":0}],"scenes":[{"nodes":[0]}]}"#;
    let path = d.join("evil.gltf");
    std::fs::write(&path, gltf).unwrap();
    let run = umesh().arg("info").arg(&path).output().unwrap();
    assert_eq!(run.status.code(), Some(1));
    assert!(
        stderr(&run).contains("evil.gltf") && stderr(&run).contains("outside"),
        "{}",
        stderr(&run)
    );
    let run = umesh().args(["info", "--allow-outside-uris"]).arg(&path).output().unwrap();
    no_crash(&run);
    assert!(!stderr(&run).contains("outside the glTF's folder"), "{}", stderr(&run));
}

#[test]
fn messages_and_help_read_well() {
    let help = umesh().arg("--help").output().unwrap();
    let text = String::from_utf8_lossy(&help.stdout);
    assert!(text.starts_with("Converts high-resolution triangle meshes"), "{text}");
    for sub in ["eval", "render"] {
        let h = umesh().args([sub, "--help"]).output().unwrap();
        assert!(String::from_utf8_lossy(&h.stdout).contains("(8–8192)"), "{sub}");
    }
    let h = umesh().args(["build", "--help"]).output().unwrap();
    assert!(String::from_utf8_lossy(&h.stdout).contains("-l, --level"));

    let d = Scratch::new("bad-messages");
    let one = d.join("one.obj");
    std::fs::write(&one, "v 0 0 0\nf 1 2 3\n").unwrap();
    let run = umesh().arg("info").arg(&one).output().unwrap();
    let e = stderr(&run);
    assert!(e.contains("only 1 vertex is defined") && !e.contains("vertexs"), "{e}");
    let tri = d.join("tri.obj");
    std::fs::write(&tri, "v 0 0 1e30\nv 1e30 0 0\nv 0 1e-30 0\nf 1 2 3\n").unwrap();
    let run = umesh().arg("info").arg(&tri).output().unwrap();
    let out = String::from_utf8_lossy(&run.stdout);
    assert!(out.contains("edges in 1 loop\n") || out.contains("3 edges in 1 loop"), "{out}");
    assert!(out.contains("1.0000e30") && out.contains("1.0000e-30"), "{out}");
    let bad = d.join("bad.gltf");
    std::fs::write(&bad, "{\"asset\": 3}").unwrap();
    let run = umesh().arg("info").arg(&bad).output().unwrap();
    assert_eq!(stderr(&run).matches("invalid glTF").count(), 1, "{}", stderr(&run));
    // Faces whose edges are all degenerate are not "watertight".
    let dots = d.join("dots.obj");
    std::fs::write(&dots, "v 0 0 0\nf 1 1 1\n").unwrap();
    let run = umesh().arg("info").arg(&dots).output().unwrap();
    assert!(String::from_utf8_lossy(&run.stdout).contains("watertight          no"));
}

#[test]
fn view_files_sort_in_view_order_past_a_thousand() {
    let d = Scratch::new("bad-views");
    let tet = d.join("tet.obj");
    umesh_io::write_mesh(&tet, &umesh_core::zoo::tetrahedron(), umesh_io::Overwrite::Yes).unwrap();
    let run = umesh()
        .arg("render")
        .arg(&tet)
        .args(["--views", "1001", "--view", "7", "--res", "8", "-o"])
        .arg(&d)
        .output()
        .unwrap();
    assert!(run.status.success(), "{}", stderr(&run));
    assert!(d.join("view_0007.png").exists(), "{:?}", files_in(&d));
}

#[test]
fn reports_record_paths_relative_to_the_output_folder() {
    let d = Scratch::new("bad-relative");
    let (_, gltf) = built(&d);
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(gltf.parent().unwrap().join("report.json")).unwrap())
            .unwrap();
    assert_eq!(report["input"], "../s.ply");
    // Inside the output folder: report.html's images are in report-views/.
    for f in report["files"].as_array().unwrap() {
        let f = f.as_str().unwrap();
        assert!(!f.starts_with('/') && !f.contains(".."), "{f}");
        assert!(!f.contains('/') || f.starts_with("report-views/"), "{f}");
    }
    assert!(report.get("shell_volume_rel").is_none());
}
