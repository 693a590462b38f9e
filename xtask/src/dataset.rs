//! `cargo xtask dataset`: runs `umesh info --json` over every mesh in
//! `shared/data/meshes` and compares each figure with the table in
//! `shared/data/MANIFEST.md`. A missing data folder is a failure, not a skip.

use anyhow::{Context, Result, bail, ensure};
use serde_json::Value;
use std::path::Path;
use std::process::Output;
use umesh_core::{MicroMesh, TriMesh};

/// One row of the MANIFEST table.
#[derive(Debug, Clone, PartialEq)]
pub struct Expected {
    /// File name inside `meshes/`.
    pub file: String,
    /// Triangles.
    pub faces: u64,
    /// Vertices stored in the file.
    pub vertices: u64,
    /// Vertices after bit-identical welding.
    pub vertices_welded: u64,
    /// Closed, manifold, consistently oriented.
    pub watertight: bool,
    /// Boundary edges.
    pub boundary_edges: u64,
    /// Boundary loops.
    pub boundary_loops: u64,
    /// Non-manifold edges.
    pub non_manifold_edges: u64,
    /// Connected components.
    pub components: u64,
    /// Genus where defined.
    pub genus: Option<u64>,
    /// Bounding box, each coordinate with its printed tolerance.
    pub bbox: [(f64, f64); 6],
}

/// Parses the mesh table of MANIFEST.md.
///
/// # Errors
/// When a row does not have the expected columns.
pub fn parse_manifest(text: &str) -> Result<Vec<Expected>> {
    let mut out = Vec::new();
    for line in text.lines().filter(|l| l.starts_with("| shared/data/meshes/")) {
        let cells: Vec<&str> = line.trim_matches('|').split('|').map(str::trim).collect();
        ensure!(cells.len() == 11, "MANIFEST row has {} columns, expected 11: {line}", cells.len());
        let int = |s: &str| -> Result<u64> {
            let digits: String = s
                .replace("**", "")
                .replace(',', "")
                .trim()
                .chars()
                .take_while(char::is_ascii_digit)
                .collect();
            digits.parse().with_context(|| format!("not a count: {s:?}"))
        };
        // "49 (2)", or a bare "0" for a closed mesh.
        let (be, loops) = cells[6].split_once('(').unwrap_or((cells[6], "0"));
        let genus = if cells[9].contains('–') || cells[9].contains('-') {
            None
        } else {
            Some(int(cells[9])?)
        };
        let nums: Vec<(f64, f64)> = cells[10]
            .replace('−', "-")
            .split(|c: char| !(c.is_ascii_digit() || c == '.' || c == '-'))
            .filter(|s| !s.is_empty() && *s != "-")
            .map(|s| {
                let decimals = s.split_once('.').map_or(0, |(_, d)| d.len());
                let v: f64 = s.parse().with_context(|| format!("bad bbox number {s:?}"))?;
                Ok((v, 0.51 * 10f64.powi(-(decimals as i32))))
            })
            .collect::<Result<_>>()?;
        ensure!(nums.len() == 6, "bbox column has {} numbers: {}", nums.len(), cells[10]);
        out.push(Expected {
            file: cells[0].rsplit('/').next().unwrap_or(cells[0]).to_string(),
            faces: int(cells[2])?,
            vertices: int(cells[3])?,
            vertices_welded: int(cells[4])?,
            watertight: cells[5].contains("yes"),
            boundary_edges: int(be)?,
            boundary_loops: int(loops)?,
            non_manifold_edges: int(cells[7])?,
            components: int(cells[8])?,
            genus,
            bbox: [nums[0], nums[1], nums[2], nums[3], nums[4], nums[5]],
        });
    }
    Ok(out)
}

/// Compares one `umesh info --json` object with its MANIFEST row; returns
/// the mismatches.
#[must_use]
pub fn compare(expected: &Expected, got: &Value) -> Vec<String> {
    let mut bad = Vec::new();
    let mut count = |key: &str, want: u64| {
        if got[key].as_u64() != Some(want) {
            bad.push(format!("{key}: umesh says {}, MANIFEST says {want}", got[key]));
        }
    };
    count("faces", expected.faces);
    count("vertices", expected.vertices);
    count("vertices_welded", expected.vertices_welded);
    count("boundary_edges", expected.boundary_edges);
    count("boundary_loops", expected.boundary_loops);
    count("non_manifold_edges", expected.non_manifold_edges);
    count("components", expected.components);
    if got["watertight"].as_bool() != Some(expected.watertight) {
        bad.push(format!(
            "watertight: umesh says {}, MANIFEST says {}",
            got["watertight"], expected.watertight
        ));
    }
    if got["genus"].as_u64() != expected.genus {
        bad.push(format!("genus: umesh says {}, MANIFEST says {:?}", got["genus"], expected.genus));
    }
    for (k, &(want, tol)) in expected.bbox.iter().enumerate() {
        let key = if k < 3 { "bbox_min" } else { "bbox_max" };
        let v = got[key][k % 3].as_f64();
        if v.is_none_or(|v| (v - want).abs() > tol) {
            bad.push(format!("{key}[{}]: umesh says {:?}, MANIFEST says {want} ± {tol}", k % 3, v));
        }
    }
    bad
}

/// Runs the check with the `umesh` binary at `umesh` over `data`.
///
/// # Errors
/// When the data folder or manifest is missing, a file fails to load, or
/// any figure disagrees.
pub fn run(data: &Path, umesh: &Path) -> Result<()> {
    let manifest_path = data.join("MANIFEST.md");
    let manifest = std::fs::read_to_string(&manifest_path).with_context(|| {
        format!(
            "the dataset check needs {} (shared/data beside the checkout)",
            manifest_path.display()
        )
    })?;
    let rows = parse_manifest(&manifest)?;
    ensure!(!rows.is_empty(), "{} lists no meshes", manifest_path.display());
    let files: Vec<_> = rows.iter().map(|r| data.join("meshes").join(&r.file)).collect();
    let output = std::process::Command::new(umesh)
        .arg("info")
        .arg("--json")
        .args(&files)
        .output()
        .with_context(|| format!("running {}", umesh.display()))?;
    let stdout = String::from_utf8(output.stdout).context("umesh info printed non-UTF-8")?;
    let objects: Vec<Value> = stdout
        .lines()
        .map(serde_json::from_str)
        .collect::<Result<_, _>>()
        .context("umesh info --json output")?;
    ensure!(
        objects.len() == rows.len(),
        "umesh info printed {} objects for {} files",
        objects.len(),
        rows.len()
    );
    let mut failures = Vec::new();
    for (row, obj) in rows.iter().zip(&objects) {
        if let Some(err) = obj.get("error") {
            failures.push(format!("{}: failed to load: {err}", row.file));
            continue;
        }
        let bad = compare(row, obj);
        if bad.is_empty() {
            println!(
                "ok    {:<20} {} faces, {} vertices",
                row.file, row.faces, row.vertices_welded
            );
        } else {
            println!("FAIL  {}", row.file);
            failures.extend(bad.into_iter().map(|b| format!("{}: {b}", row.file)));
        }
    }
    let builds = check_builds(data, umesh, &rows, &objects, &mut failures)?;
    let peers = check_peer_outputs(data, &mut failures)?;
    let lod = check_lod_build(data, umesh, &rows, &objects, &mut failures)?;
    if !failures.is_empty() {
        bail!("dataset check: {} failure(s):\n  {}", failures.len(), failures.join("\n  "));
    }
    println!("dataset check: {} passed, 0 failed", rows.len() + builds + peers + lod);
    Ok(())
}

/// `umesh build INPUT -o OUT --name m --force EXTRA…`.
fn run_build(umesh: &Path, input: &Path, out: &Path, extra: &[&str]) -> Result<Output> {
    std::process::Command::new(umesh)
        .arg("build")
        .arg(input)
        .arg("-o")
        .arg(out)
        .args(["--name", "m", "--force"])
        .args(extra)
        .output()
        .with_context(|| format!("running {} build", umesh.display()))
}

/// The micro-mesh a build wrote into `out`, and its tessellation welded
/// and validated.
fn read_back(
    out: &Path,
) -> Result<(MicroMesh, TriMesh, umesh_core::ValidationReport), umesh_io::Error> {
    let micro = umesh_io::read_micromesh(out.join("m.gltf"))?;
    let mut tess = micro.tessellate();
    umesh_core::weld(&mut tess, None);
    let report = umesh_core::validate(&tess);
    Ok((micro, tess, report))
}

/// Whether `umesh info` found the input closed (no boundary, manifold).
fn closed(info: &Value) -> bool {
    info["boundary_edges"].as_u64() == Some(0) && info["non_manifold_edges"].as_u64() == Some(0)
}

/// `umesh build` of every mesh: the files must load back, and the
/// tessellation must be watertight where the input was.
fn check_builds(
    data: &Path,
    umesh: &Path,
    rows: &[Expected],
    info: &[Value],
    failures: &mut Vec<String>,
) -> Result<usize> {
    // Removed when dropped, whichever way this returns.
    let scratch = tempfile::Builder::new().prefix("umesh-dataset-build-").tempdir()?;
    let out = scratch.path().join("out");
    let mut count = 0;
    for (row, obj) in rows.iter().zip(info) {
        let input = data.join("meshes").join(&row.file);
        let run = run_build(umesh, &input, &out, &[])?;
        count += 1;
        if !run.status.success() {
            let err = String::from_utf8_lossy(&run.stderr);
            // A clear error is acceptable; a crash is not.
            if err.contains("panicked") || !err.contains("error") {
                failures.push(format!("{}: umesh build crashed: {err}", row.file));
            } else {
                println!("ok    {:<20} build refused: {}", row.file, err.trim());
            }
            continue;
        }
        if let Err(e) = check_report_html(&out) {
            failures.push(format!("{}: report.html: {e}", row.file));
        }
        let (micro, tess, r) = match read_back(&out) {
            Ok(x) => x,
            Err(e) => {
                failures.push(format!("{}: the built micro-mesh does not load: {e}", row.file));
                continue;
            }
        };
        if closed(obj) && r.boundary_edges.len() + r.non_manifold_edges.len() > 0 {
            failures.push(format!(
                "{}: closed input, but the tessellation has {} boundary and {} non-manifold edges",
                row.file,
                r.boundary_edges.len(),
                r.non_manifold_edges.len()
            ));
        } else {
            println!(
                "ok    {:<20} build: {} base faces, {} micro-faces",
                row.file,
                micro.base.face_count(),
                tess.face_count()
            );
        }
    }
    Ok(count)
}

/// `umesh build --micro-faces` of nefertiti at the uniform level-4 count
/// with levels up to 5: within 3 % of the budget, more than one level, and
/// the file loads back and tessellates as closed as the input.
fn check_lod_build(
    data: &Path,
    umesh: &Path,
    rows: &[Expected],
    info: &[Value],
    failures: &mut Vec<String>,
) -> Result<usize> {
    let file = "nefertiti.obj";
    let Some(k) = rows.iter().position(|r| r.file == file) else {
        failures.push(format!("{file} is not in MANIFEST.md"));
        return Ok(0);
    };
    let scratch = tempfile::Builder::new().prefix("umesh-dataset-lod-").tempdir()?;
    let out = scratch.path().join("out");
    let budget: usize = 1560 * 256;
    let extra = ["--no-eval", "--level", "5", "--micro-faces", &budget.to_string()];
    let run = run_build(umesh, &data.join("meshes").join(file), &out, &extra)?;
    if !run.status.success() {
        failures
            .push(format!("{file}: LOD build failed: {}", String::from_utf8_lossy(&run.stderr)));
        return Ok(1);
    }
    match read_back(&out) {
        Err(e) => failures.push(format!("{file}: the LOD micro-mesh does not load: {e}")),
        Ok((m, tess, r)) => {
            let levels = m.topology.levels();
            let distinct = (0..=5u8).filter(|l| levels.contains(l)).count();
            let n = tess.face_count();
            if n.abs_diff(budget) * 100 > budget * 3
                || distinct < 2
                || (closed(&info[k]) && !r.is_watertight())
                || !r.non_manifold_edges.is_empty()
            {
                failures.push(format!(
                    "{file}: LOD build has {n} micro-faces for a budget of {budget}, {distinct} levels, {} boundary and {} non-manifold edges",
                    r.boundary_edges.len(),
                    r.non_manifold_edges.len()
                ));
            } else {
                println!(
                    "ok    {file:<20} LOD build: {n} micro-faces for {budget}, {distinct} levels"
                );
            }
        }
    }
    Ok(1)
}

/// A build's report.html has its metrics, parameters and views sections,
/// every image it shows exists as a PNG, and every number of its metrics
/// table is report.json's to the digits shown.
pub fn check_report_html(dir: &Path) -> Result<()> {
    let html = std::fs::read_to_string(dir.join("report.html"))?;
    let json: Value = serde_json::from_slice(&std::fs::read(dir.join("report.json"))?)?;
    for id in ["metrics", "parameters", "views"] {
        ensure!(html.contains(&format!("id=\"{id}\"")), "no {id} section");
    }
    let mut images = 0;
    for (i, _) in html.match_indices(" src=\"") {
        let rest = &html[i + 6..];
        let src = &rest[..rest.find('"').context("unterminated src")?];
        let bytes = std::fs::read(dir.join(src)).with_context(|| format!("{src} is missing"))?;
        ensure!(bytes.starts_with(b"\x89PNG"), "{src} is not a PNG");
        images += 1;
    }
    ensure!(images >= 4, "{images} images");
    let mut cells = 0;
    for (i, _) in html.match_indices("data-key=\"") {
        let rest = &html[i + 10..];
        let (key, rest) = rest.split_once("\">").context("bad cell")?;
        let (shown, _) = rest.split_once("</td>").context("bad cell")?;
        let value = key
            .split('.')
            .try_fold(&json, |v, k| k.parse::<usize>().map_or_else(|_| v.get(k), |i| v.get(i)))
            .and_then(Value::as_f64)
            .with_context(|| format!("{key} is not a number in report.json"))?;
        let y: f64 = shown.parse().with_context(|| format!("{key}: {shown:?} is not a number"))?;
        let (mantissa, exp) = shown.split_once('e').unwrap_or((shown, "0"));
        let decimals = mantissa.split_once('.').map_or(0, |(_, d)| d.len()) as i32;
        let exp: i32 = exp.parse()?;
        let tol = 0.5 * 10f64.powi(exp - decimals) * (1.0 + 1e-9);
        ensure!((value - y).abs() <= tol, "{key}: the page shows {shown}, report.json {value}");
        cells += 1;
    }
    ensure!(cells >= 8, "{cells} metric cells");
    Ok(())
}

/// The micromesh-tools outputs load and tessellate watertight with the
/// micro-face counts of their README, and `umesh eval`'s geometry error and
/// isotropy agree with the tool's own `.stats` (5 % and 1 %).
fn check_peer_outputs(data: &Path, failures: &mut Vec<String>) -> Result<usize> {
    let dir = data.join("peer-outputs/micromesh-tools");
    let cases = [
        ("nefertiti_const_l4_r64/const_l4_r64_nefertiti.gltf", 1560, 399_360),
        ("nefertiti_adaptive_r64_e4/adaptive_r64_e4_nefertiti.gltf", 1560, 397_994),
    ];
    let mut original = umesh_io::read_mesh(data.join("meshes/nefertiti.obj"))?.mesh;
    umesh_core::weld(&mut original, None);
    for (file, base, micro_faces) in cases {
        let path = dir.join(file);
        match umesh_io::read_micromesh(&path) {
            Err(e) => failures.push(format!("{file}: {e}")),
            Ok(m) => {
                let mut t = m.tessellate();
                umesh_core::weld(&mut t, None);
                let r = umesh_core::validate(&t);
                // The reader refuses flags that disagree with the levels; the
                // count of our decimation rule is the tool's.
                let edges = umesh_core::EdgeTopology::new(&m.base);
                let ours = umesh_lod::micro_face_count(&edges, m.topology.levels());
                if ours != micro_faces {
                    failures.push(format!("{file}: umesh-lod counts {ours} micro-faces for its levels, the tool wrote {micro_faces}"));
                }
                if m.base.face_count() != base
                    || t.face_count() != micro_faces
                    || !r.is_watertight()
                {
                    failures.push(format!("{file}: {} base faces, {} micro-faces, watertight {} (expected {base}, {micro_faces}, true)", m.base.face_count(), t.face_count(), r.is_watertight()));
                } else {
                    println!("ok    {file}: {micro_faces} micro-faces, watertight");
                }
                // The tool's own statistics: error within 5 %, isotropy within 1 %.
                let stats_path = path.parent().context("peer folder")?.join(format!(
                    "stats_{}.stats",
                    path.file_stem().and_then(|s| s.to_str()).unwrap_or_default()
                ));
                let stats = std::fs::read_to_string(&stats_path)
                    .with_context(|| format!("reading {}", stats_path.display()))?;
                let stat = |key: &str| -> Option<f64> {
                    stats
                        .lines()
                        .find_map(|l| l.strip_prefix(key).and_then(|v| v.trim().parse().ok()))
                };
                let tess = m.tessellate();
                let err = umesh_eval::geometry_error(&original, &tess, &|_, _, _| {})
                    .context("the original has no extent")?;
                let iso = umesh_eval::isotropy(&tess);
                for (key, got, tol) in [
                    ("error_avg ", err.avg, 0.05),
                    ("error_max ", err.max, 0.05),
                    ("isotropy_avg ", iso, 0.01),
                ] {
                    match stat(key) {
                        Some(want) if ((got - want) / want).abs() <= tol => {
                            println!("ok    {file}: {}= {got:.6e} (tool: {want:.6e})", key.trim());
                        }
                        want => failures.push(format!(
                            "{file}: {} = {got:e}, the tool's stats say {want:?} (tolerance {tol})",
                            key.trim()
                        )),
                    }
                }
            }
        }
    }
    Ok(cases.len())
}

#[cfg(test)]
mod tests {
    use super::*;

    const ROWS: &str = "\
| shared/data/meshes/pizza.obj | OBJ with UVs (`v/vt`) | 49,954 | 24,916 (+48,612 `vt`) | 24,916 | no | 168 (1) | 0 | 1 | 73 | (−0.598, −0.0188, −0.5723) → (0.5003, 0.0904, 0.4882) |
| shared/data/meshes/motorBike.obj.gz | OBJ, gzip | 331,653 | 132,871 | 132,871 | **no** | 49 (2) | **100,089** | 4 | – | (−0.2917, −0.3503, −0.0000) → (1.7512, 0.3323, 1.3515) |
";

    #[test]
    fn manifest_rows_parse() {
        let rows = parse_manifest(ROWS).unwrap();
        assert_eq!(rows.len(), 2);
        assert_eq!(rows[0].vertices, 24_916);
        assert_eq!(rows[0].genus, Some(73));
        assert_eq!(rows[1].non_manifold_edges, 100_089);
        assert_eq!((rows[1].boundary_edges, rows[1].boundary_loops), (49, 2));
        assert_eq!(rows[1].genus, None);
        assert!(!rows[1].watertight);
        assert_eq!(rows[1].bbox[2].0, 0.0);
        assert!((rows[1].bbox[2].1 - 0.51e-4).abs() < 1e-12);
    }

    #[test]
    fn comparison_reports_each_mismatch() {
        let rows = parse_manifest(ROWS).unwrap();
        let mut got = serde_json::json!({
            "faces": 49954, "vertices": 24916, "vertices_welded": 24916, "boundary_edges": 168,
            "boundary_loops": 1, "non_manifold_edges": 0, "components": 1, "watertight": false,
            "genus": 73, "bbox_min": [-0.598, -0.0188, -0.5723], "bbox_max": [0.5003, 0.0904, 0.4882]
        });
        assert!(compare(&rows[0], &got).is_empty());
        got["genus"] = serde_json::Value::Null;
        got["bbox_max"][1] = 0.0915.into();
        assert_eq!(compare(&rows[0], &got).len(), 2);
    }
}
