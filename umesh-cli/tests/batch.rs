//! `umesh batch` end to end: two shards over four meshes (one invalid), the
//! merge of their summaries, reruns that skip finished meshes, and a batch
//! killed in the middle of a build and run again.

use serde_json::Value;
use std::path::Path;
use std::time::{Duration, Instant};

mod common;
use common::{Scratch, umesh};

fn sphere(path: &Path, freq: u32) {
    let mesh = umesh_core::sample::noisy_sphere(freq, 2);
    umesh_io::write_mesh(path, &mesh, umesh_io::Overwrite::Yes).unwrap();
}

fn summary(path: &Path) -> Value {
    serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap()
}

fn indices(s: &Value) -> Vec<u64> {
    s["meshes"].as_array().unwrap().iter().map(|e| e["index"].as_u64().unwrap()).collect()
}

fn status_of(s: &Value, folder: &str) -> String {
    s["meshes"]
        .as_array()
        .unwrap()
        .iter()
        .find(|e| e["folder"] == folder)
        .map(|e| e["status"].as_str().unwrap().to_string())
        .unwrap_or_default()
}

#[test]
fn two_shards_cover_the_list_once_and_report_the_bad_mesh() {
    let dir = Scratch::new("batch-shards");
    let meshes = dir.join("in");
    std::fs::create_dir_all(&meshes).unwrap();
    sphere(&meshes.join("a.ply"), 6);
    sphere(&meshes.join("b.obj"), 7);
    sphere(&meshes.join("d.ply"), 8);
    std::fs::write(meshes.join("c.obj"), "v 0 0 0\nv 1 0 0\nf 1 2 9\n").unwrap();
    let out = dir.join("out");
    let shard = |i: u32| {
        umesh()
            .arg("batch")
            .arg(&meshes)
            .arg("-o")
            .arg(&out)
            .args(["--shard", &format!("{i}/2"), "--no-eval", "-l", "2"])
            .output()
            .unwrap()
    };
    // In name order a, b, c, d: shard 0 takes a and c (the bad one), shard 1
    // takes b and d.
    let s0 = shard(0);
    assert_eq!(s0.status.code(), Some(1), "a failed mesh fails the shard");
    assert!(String::from_utf8_lossy(&s0.stderr).contains("c.obj"), "the bad mesh is named");
    let s1 = shard(1);
    assert!(s1.status.success(), "{}", String::from_utf8_lossy(&s1.stderr));
    let (j0, j1) = (
        summary(&out.join("summary-shard-0-of-2.json")),
        summary(&out.join("summary-shard-1-of-2.json")),
    );
    assert_eq!(indices(&j0), [0, 2]);
    assert_eq!(indices(&j1), [1, 3]);
    assert_eq!(status_of(&j0, "a"), "ok");
    assert_eq!(status_of(&j0, "c"), "failed");
    let error = j0["meshes"][1]["error"].as_str().unwrap();
    assert!(error.contains("c.obj:3") && error.contains("vertex 9"), "{error}");
    assert_eq!(status_of(&j1, "b"), "ok");
    assert_eq!(status_of(&j1, "d"), "ok");
    for name in ["a", "b", "d"] {
        assert!(out.join(name).join(format!("{name}.gltf")).is_file());
        assert!(out.join(name).join("report.json").is_file());
    }
    assert!(!out.join("c").join("report.json").exists());
    // The merge has every mesh once; it fails because one mesh failed.
    let merged = umesh().args(["batch", "--merge"]).arg(&out).output().unwrap();
    assert_eq!(merged.status.code(), Some(1));
    let all = summary(&out.join("summary.json"));
    assert_eq!(indices(&all), [0, 1, 2, 3]);
    assert_eq!((all["ok"].as_u64(), all["failed"].as_u64()), (Some(3), Some(1)));
    let md = std::fs::read_to_string(out.join("summary.md")).unwrap();
    assert!(md.contains("| 2 |") && md.contains("failed"), "{md}");
    // A rerun skips what is complete and tries the bad mesh again.
    let report = out.join("a").join("report.json");
    let before = std::fs::metadata(&report).unwrap().modified().unwrap();
    let again = shard(0);
    assert_eq!(again.status.code(), Some(1));
    let j0 = summary(&out.join("summary-shard-0-of-2.json"));
    assert_eq!(status_of(&j0, "a"), "skipped");
    assert_eq!(status_of(&j0, "c"), "failed");
    assert_eq!(std::fs::metadata(&report).unwrap().modified().unwrap(), before);
    // An incomplete folder (a listed file gone) is built again.
    std::fs::remove_file(out.join("b").join("b.bary")).unwrap();
    let s1 = shard(1);
    assert!(s1.status.success());
    let j1 = summary(&out.join("summary-shard-1-of-2.json"));
    assert_eq!((status_of(&j1, "b").as_str(), status_of(&j1, "d").as_str()), ("ok", "skipped"));
    assert!(out.join("b").join("b.bary").is_file());
}

#[test]
fn a_killed_batch_resumes_where_it_stopped() {
    let dir = Scratch::new("batch-killed");
    // A text list, relative to its own folder, with a repeated stem.
    std::fs::create_dir_all(dir.join("x")).unwrap();
    sphere(&dir.join("small.ply"), 6);
    sphere(&dir.join("x/big.ply"), 90);
    sphere(&dir.join("x/small.ply"), 7);
    std::fs::write(dir.join("list.txt"), "# meshes\nsmall.ply\n\nx/big.ply\nx/small.ply\n")
        .unwrap();
    let out = dir.join("out");
    let mut child = umesh()
        .arg("batch")
        .arg(dir.join("list.txt"))
        .arg("-o")
        .arg(&out)
        .args(["--no-eval", "-l", "3"])
        .stderr(std::process::Stdio::null())
        .stdout(std::process::Stdio::null())
        .spawn()
        .unwrap();
    // Kill it once the first mesh is done, while the big one builds.
    let t = Instant::now();
    while !out.join("small/report.json").exists() && t.elapsed() < Duration::from_secs(120) {
        std::thread::sleep(Duration::from_millis(5));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(out.join("small/report.json").is_file());
    let rerun = umesh()
        .arg("batch")
        .arg(dir.join("list.txt"))
        .arg("-o")
        .arg(&out)
        .args(["--no-eval", "-l", "3"])
        .output()
        .unwrap();
    assert!(rerun.status.success(), "{}", String::from_utf8_lossy(&rerun.stderr));
    let s = summary(&out.join("summary.json"));
    assert_eq!(indices(&s), [0, 1, 2]);
    assert_eq!(status_of(&s, "small"), "skipped");
    assert_eq!(status_of(&s, "big"), "ok");
    assert_eq!(status_of(&s, "small-2"), "ok");
    // No staging folder of the killed build is left once it is rebuilt.
    let leftovers: Vec<_> = std::fs::read_dir(out.join("big"))
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().ends_with(".tmp"))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
}
