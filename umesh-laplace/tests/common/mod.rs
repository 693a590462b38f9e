//! Helpers shared by the Large Steps reference tests of umesh-laplace and
//! umesh-opt: the reference folder, a minimal OBJ reader for its two meshes,
//! and relative comparison of JSON arrays.

use glam::Vec3;
use serde_json::Value;
use std::path::PathBuf;
use umesh_core::TriMesh;

/// `umesh-laplace/tests/reference`.
pub fn reference_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../umesh-laplace/tests/reference")
}

/// Positions (`v`) and triangles (`f`, 1-based) of a reference OBJ.
pub fn load_obj(name: &str) -> TriMesh {
    let text = std::fs::read_to_string(reference_dir().join(name)).unwrap();
    let mut m = TriMesh::default();
    for line in text.lines() {
        let w: Vec<&str> = line.split_whitespace().collect();
        match w.first() {
            Some(&"v") => m.positions.push(Vec3::new(
                w[1].parse().unwrap(),
                w[2].parse().unwrap(),
                w[3].parse().unwrap(),
            )),
            Some(&"f") => {
                let i = |s: &str| s.split('/').next().unwrap().parse::<u32>().unwrap() - 1;
                m.triangles.push([i(w[1]), i(w[2]), i(w[3])]);
            }
            _ => {}
        }
    }
    m
}

/// All numbers of a (nested) JSON array, in order.
pub fn flat(v: &Value) -> Vec<f64> {
    match v {
        Value::Array(a) => a.iter().flat_map(flat).collect(),
        Value::Number(n) => vec![n.as_f64().unwrap()],
        _ => panic!("not numeric: {v}"),
    }
}

/// Asserts `got ≈ want` to `tol` relative to `want`'s largest entry.
pub fn assert_close(what: &str, got: &[f64], want: &Value, tol: f64) {
    let want = flat(want);
    assert_eq!(got.len(), want.len(), "{what}: length");
    let scale = want.iter().fold(0f64, |m, v| m.max(v.abs())).max(f64::MIN_POSITIVE);
    let worst = got.iter().zip(&want).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
    assert!(worst <= tol * scale, "{what}: max error {worst:e} > {tol:e} × {scale:e}");
}
