//! Adaptive levels of detail end to end: `umesh build --micro-faces` lands
//! within 3 % of the budget with mixed levels that read back, tessellate
//! closed and manifold, and are reported; an unreachable budget is refused
//! with the nearest counts and leaves nothing behind; the differentiable
//! method meets a budget too.

use std::path::Path;

mod common;
use common::{Scratch, umesh};

/// Builds into `dir` with `args`; the report.
fn build(dir: &Path, args: &[&str]) -> serde_json::Value {
    let out =
        umesh().args(["build", "--no-eval", "--force", "-o"]).arg(dir).args(args).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&std::fs::read(dir.join("report.json")).unwrap()).unwrap()
}

fn check_file(dir: &Path, report: &serde_json::Value) -> Vec<u8> {
    let m = umesh_io::read_micromesh(dir.join("sample.gltf")).unwrap();
    let mut t = m.tessellate();
    umesh_core::weld(&mut t, None);
    let r = umesh_core::validate(&t);
    assert!(r.is_watertight() && r.non_manifold_vertices.is_empty());
    assert_eq!(t.face_count() as u64, report["counts"]["micro_faces"].as_u64().unwrap());
    let levels = m.topology.levels().to_vec();
    let hist: Vec<u64> =
        (0..=5).map(|l| levels.iter().filter(|&&x| x == l).count() as u64).collect();
    let want: Vec<u64> = report["counts"]["level_histogram"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_u64().unwrap())
        .collect();
    assert_eq!(hist, want);
    levels
}

#[test]
fn a_budget_gives_mixed_levels_within_three_percent() {
    let s = Scratch::new("lod");
    let uniform = build(&s.join("uniform"), &["--level", "3"]);
    let n = uniform["counts"]["micro_faces"].as_u64().unwrap();
    assert!(uniform["lod"].is_null());
    for criterion in ["visual", "chamfer"] {
        let dir = s.join(criterion);
        let r = build(
            &dir,
            &[
                "--level",
                "4",
                "--lod",
                criterion,
                "--lod-views",
                "12",
                "--lod-res",
                "128",
                "--micro-faces",
                &n.to_string(),
            ],
        );
        let got = r["counts"]["micro_faces"].as_u64().unwrap();
        assert!(got.abs_diff(n) * 100 <= n * 3, "{criterion}: {got} for {n}");
        assert_eq!(r["lod"]["criterion"], criterion);
        assert_eq!(r["lod"]["micro_faces"], got);
        assert_eq!(r["lod"]["micro_faces_target"], n);
        let levels = check_file(&dir, &r);
        let distinct = (0..=5u8).filter(|l| levels.contains(l)).count();
        assert!(distinct >= 2, "{criterion}: one level only");
        assert!(levels.iter().all(|&l| l <= 4));
    }
    // A threshold instead of a budget: a higher one stops more faces.
    let low = build(
        &s.join("t-low"),
        &[
            "--level",
            "4",
            "--lod",
            "visual",
            "--lod-views",
            "12",
            "--lod-res",
            "128",
            "--lod-threshold",
            "0.00001",
        ],
    );
    let high = build(
        &s.join("t-high"),
        &[
            "--level",
            "4",
            "--lod",
            "visual",
            "--lod-views",
            "12",
            "--lod-res",
            "128",
            "--lod-threshold",
            "0.0003",
        ],
    );
    let count = |r: &serde_json::Value| r["counts"]["micro_faces"].as_u64().unwrap();
    assert!(count(&high) < count(&low), "{} vs {}", count(&high), count(&low));
}

#[test]
fn an_unreachable_budget_is_refused_and_leaves_nothing() {
    let s = Scratch::new("lod");
    let dir = s.join("unreachable");
    let out = umesh()
        .args(["build", "--no-eval", "--level", "2", "--micro-faces", "100000000", "-o"])
        .arg(&dir)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("100000000 micro-faces within 3 %") && err.contains("nearest"), "{err}");
    assert!(!dir.join("report.json").exists() && !dir.join("sample.bary").exists());
    let bad = umesh().args(["build", "--micro-faces", "0", "-o"]).arg(&dir).output().unwrap();
    assert!(!bad.status.success());
    let bad = umesh().args(["build", "--lod-threshold", "nan", "-o"]).arg(&dir).output().unwrap();
    assert!(!bad.status.success());
}

#[test]
fn the_differentiable_method_meets_a_budget() {
    let s = Scratch::new("lod");
    let dir = s.join("diff");
    let r = build(
        &dir,
        &[
            "--method",
            "diff",
            "--progressive",
            "--level",
            "3",
            "--iterations",
            "64",
            "--views",
            "8",
            "--train-res",
            "64",
            "--lod-views",
            "8",
            "--lod-res",
            "64",
            "--validation-views",
            "0",
            "--micro-faces",
            "60000",
        ],
    );
    let got = r["counts"]["micro_faces"].as_u64().unwrap();
    assert!(got.abs_diff(60000) * 100 <= 60000 * 3, "{got}");
    let steps = r["lod"]["steps"].as_array().unwrap();
    // Milestones at levels 1 and 2, and the final decision at level 3.
    assert_eq!(steps.len(), 3, "{steps:?}");
    assert_eq!(steps.last().unwrap()["micro_faces"], got);
    check_file(&dir, &r);

    // At the final level from the start (the default schedule): the run
    // starts from the staged bake's adaptive levels.
    let dir = s.join("diff-final");
    let r = build(
        &dir,
        &[
            "--method",
            "diff",
            "--level",
            "3",
            "--iterations",
            "16",
            "--views",
            "8",
            "--train-res",
            "64",
            "--lod-views",
            "8",
            "--lod-res",
            "64",
            "--micro-faces",
            "40000",
        ],
    );
    let got = r["counts"]["micro_faces"].as_u64().unwrap();
    assert!(got.abs_diff(40000) * 100 <= 40000 * 3, "{got}");
    assert_eq!(r["lod"]["steps"].as_array().unwrap().len(), 1);
    let levels = check_file(&dir, &r);
    assert!((0..=3u8).filter(|l| levels.contains(l)).count() >= 2);
}
