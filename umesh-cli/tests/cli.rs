//! End-to-end tests of the `umesh` binary: output schema, exit codes, errors.

use std::path::PathBuf;
use std::process::Command;

fn umesh() -> Command {
    Command::new(env!("CARGO_BIN_EXE_umesh"))
}

fn temp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("umesh-cli-test-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d.join(name)
}

#[test]
fn info_json_has_the_stable_keys() {
    let path = temp("split_cube.obj");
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
    let bad = temp("bad.obj");
    std::fs::write(&bad, "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 7\n").unwrap();
    let good = temp("tet.ply");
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
