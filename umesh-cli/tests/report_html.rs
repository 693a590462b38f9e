//! report.html of `umesh build` (staged and diff) and `umesh eval --html`:
//! every section is there, every file it references exists, and every
//! number in its metrics table is report.json's (to the digits shown).

use serde_json::Value;
use std::path::Path;

mod common;
use common::{Scratch, umesh};

/// Every `attr="…"` value in `html`.
fn attributes<'a>(html: &'a str, attr: &str) -> Vec<&'a str> {
    let pat = format!(" {attr}=\"");
    html.match_indices(&pat)
        .filter_map(|(i, _)| {
            let rest = &html[i + pat.len()..];
            rest.find('"').map(|end| &rest[..end])
        })
        .collect()
}

/// `(key, shown)` of every metrics cell.
fn cells(html: &str) -> Vec<(String, String)> {
    let pat = "<td class=\"n\" data-key=\"";
    html.match_indices(pat)
        .map(|(i, _)| {
            let rest = &html[i + pat.len()..];
            let (key, rest) = rest.split_once("\">").unwrap();
            let (shown, _) = rest.split_once("</td>").unwrap();
            (key.to_string(), shown.to_string())
        })
        .collect()
}

fn lookup<'a>(json: &'a Value, key: &str) -> &'a Value {
    key.split('.').fold(json, |v, k| match k.parse::<usize>() {
        Ok(i) => &v[i],
        Err(_) => &v[k],
    })
}

/// `shown` is `value` written to the digits shown (half a unit of the
/// last digit), or equal for integers.
fn agrees(shown: &str, value: &Value) -> bool {
    let Some(x) = value.as_f64() else { return false };
    let Ok(y) = shown.parse::<f64>() else { return false };
    let (mantissa, exp) = shown.split_once('e').unwrap_or((shown, "0"));
    let decimals = mantissa.split_once('.').map_or(0, |(_, d)| d.len()) as i32;
    let exp: i32 = exp.parse().unwrap();
    let tol = 0.5 * 10f64.powi(exp - decimals) * (1.0 + 1e-9) + 1e-300;
    (x - y).abs() <= tol
}

/// Checks one report folder; returns the page.
fn check(dir: &Path, json: &Value, sections: &[&str]) -> String {
    let html = std::fs::read_to_string(dir.join("report.html")).unwrap();
    assert!(html.starts_with("<!DOCTYPE html>") && html.trim_end().ends_with("</html>"));
    assert!(!html.contains("<script"), "the report needs no script");
    for s in sections {
        assert!(html.contains(&format!("id=\"{s}\"")), "section {s} missing");
    }
    let refs: Vec<&str> =
        attributes(&html, "src").into_iter().chain(attributes(&html, "href")).collect();
    for r in &refs {
        assert!(!r.contains("://"), "{r}: the report must open offline");
        let p = dir.join(r);
        assert!(p.is_file(), "{r} is referenced but missing");
        let bytes = std::fs::read(&p).unwrap();
        assert!(bytes.starts_with(b"\x89PNG"), "{r} is not a PNG");
    }
    let cells = cells(&html);
    assert!(cells.len() >= 8, "{} metric cells", cells.len());
    for (key, shown) in &cells {
        let v = lookup(json, key);
        assert!(agrees(shown, v), "{key}: table shows {shown}, report.json has {v}");
    }
    html
}

#[test]
fn a_staged_build_writes_a_report_whose_numbers_are_report_json() {
    let dir = Scratch::new("html-staged");
    let out = umesh().args(["build", "-o"]).arg(&dir).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let json: Value =
        serde_json::from_slice(&std::fs::read(dir.join("report.json")).unwrap()).unwrap();
    let html = check(&dir, &json, &["metrics", "parameters", "views"]);
    // 16 views, four panels each, and every one listed in report.json.
    let images = attributes(&html, "src");
    assert_eq!(images.len(), 64);
    let files: Vec<&str> =
        json["files"].as_array().unwrap().iter().map(|f| f.as_str().unwrap()).collect();
    for f in files.iter() {
        assert!(dir.join(f).is_file(), "{f} listed but missing");
    }
    for img in &images {
        assert!(files.contains(img), "{img} not listed in report.json");
    }
    assert!(files.contains(&"report.html"));
    assert!(json["evaluation"]["psnr"].as_f64().unwrap() > 30.0);
    // The pictures are small: a few MB at most.
    let bytes: u64 = images.iter().map(|i| std::fs::metadata(dir.join(i)).unwrap().len()).sum();
    assert!(bytes < 4_000_000, "{bytes} bytes of images");
    // A rebuild with --force replaces the images; without it, refuses.
    let again = umesh().args(["build", "-o"]).arg(&dir).output().unwrap();
    assert!(!again.status.success());
    let forced = umesh().args(["build", "--force", "-o"]).arg(&dir).output().unwrap();
    assert!(forced.status.success(), "{}", String::from_utf8_lossy(&forced.stderr));
}

#[test]
fn no_eval_builds_have_a_report_without_views() {
    let dir = Scratch::new("html-no-eval");
    let out = umesh().args(["build", "--no-eval", "-l", "2", "-o"]).arg(&dir).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let json: Value =
        serde_json::from_slice(&std::fs::read(dir.join("report.json")).unwrap()).unwrap();
    assert!(json.get("evaluation").is_none());
    let html = check(&dir, &json, &["metrics", "parameters"]);
    assert!(!html.contains("id=\"views\""));
    assert!(!dir.join("report-views").exists());
}

#[test]
fn an_lod_build_report_shows_its_levels() {
    let dir = Scratch::new("html-lod");
    let args = ["build", "--no-eval", "-l", "3", "--micro-faces", "30000", "--lod-views", "8"];
    let out = umesh().args(args).args(["--lod-res", "64", "-o"]).arg(&dir).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let json: Value =
        serde_json::from_slice(&std::fs::read(dir.join("report.json")).unwrap()).unwrap();
    let html = check(&dir, &json, &["metrics", "parameters"]);
    assert!(html.contains("counts.level_histogram.") && html.contains("lod.micro_faces_uniform"));
    assert!(html.contains("lod.micro_faces_target"));
}

#[test]
fn a_diff_build_report_has_its_loss_curves() {
    let dir = Scratch::new("html-diff");
    let out = umesh()
        .args(["build", "--method", "diff", "--progressive", "-l", "2", "--iterations", "8"])
        .args(["--views", "4", "--batch", "1", "--train-res", "32", "-o"])
        .arg(&dir)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let json: Value =
        serde_json::from_slice(&std::fs::read(dir.join("report.json")).unwrap()).unwrap();
    let html = check(&dir, &json, &["metrics", "parameters", "loss", "views"]);
    assert_eq!(html.matches("<svg").count(), 3, "L1, shell and isotropy curves");
    assert!(html.contains("level 1"), "the level changes are marked");
}

#[test]
fn eval_html_writes_the_same_report_for_any_micromesh() {
    let dir = Scratch::new("html-eval");
    let built = dir.join("built");
    let input = dir.join("sphere.ply");
    umesh_io::write_mesh(
        &input,
        &umesh_core::sample::noisy_sphere(12, 1),
        umesh_io::Overwrite::Yes,
    )
    .unwrap();
    let out = umesh()
        .arg("build")
        .arg(&input)
        .args(["--no-eval", "-l", "2", "-o"])
        .arg(&built)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let page = dir.join("page");
    let json_path = dir.join("eval.json");
    let run = || {
        umesh()
            .arg("eval")
            .arg(&input)
            .arg(built.join("sphere.gltf"))
            .args(["--views", "3", "--res", "64", "--html"])
            .arg(&page)
            .arg("--json")
            .arg(&json_path)
            .output()
            .unwrap()
    };
    let out = run();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let json: Value = serde_json::from_slice(&std::fs::read(&json_path).unwrap()).unwrap();
    let html = check(&page, &json, &["metrics", "parameters", "views"]);
    assert_eq!(attributes(&html, "src").len(), 12);
    // The page is refused before any work when it exists.
    std::fs::remove_file(&json_path).unwrap();
    let again = run();
    assert!(!again.status.success());
    assert!(String::from_utf8_lossy(&again.stderr).contains("report.html"));
    assert!(!json_path.exists(), "nothing was written");
}
