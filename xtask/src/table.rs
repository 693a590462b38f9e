//! `cargo xtask bench dataset` and `cargo xtask bench ablation`: the paper's
//! Table 1 (every mesh, every method, and any peer tool's files, under one
//! `umesh eval`) and Table 2 (the differentiable method's ablations on a
//! chosen subset). Builds run in-process through the same library calls as
//! `umesh build`; every micro-mesh is written and read back, so sizes are
//! the files' and metrics are measured on what a user gets. Writes
//! `results.md` and `results.json` under `target/bench/dataset/` (or
//! `ablation/`), with each micro-mesh in a folder per mesh and method.

use anyhow::{Context, Result, bail};
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::time::Instant;
use umesh_core::{CleanupParams, MicroMesh, Normalization, TriMesh, cleanup};
use umesh_eval::{EvalParams, Evaluation, evaluate, geometry_error};
use umesh_io::{MicromeshOptions, Overwrite};
use umesh_opt::{BuildParams, Method, construct};

/// One measured micro-mesh.
#[derive(Clone, Debug, Serialize)]
pub struct Row {
    /// Input file name.
    pub mesh: String,
    /// `staged`, `diff`, an ablation, or a peer's name.
    pub method: String,
    /// Wall seconds of the construction (`None` for a peer's files).
    pub build_seconds: Option<f64>,
    /// Mean geometry error of the base mesh (input vertices to the base
    /// mesh, over the input diagonal).
    pub base_error_avg: f64,
    /// The evaluation of the micro-mesh as read back from its files.
    pub eval: Evaluation,
    /// Bytes of the `.bary` and of the glTF part.
    pub bary_bytes: u64,
    /// Bytes of the glTF part (`.gltf` + `.bin`, or `.glb`).
    pub base_bytes: u64,
}

/// A row that could not be measured.
#[derive(Clone, Debug, Serialize)]
pub struct Failure {
    /// Input file name.
    pub mesh: String,
    /// Method or peer.
    pub method: String,
    /// What went wrong.
    pub error: String,
}

/// Everything a table run produced.
#[derive(Debug, Default, Serialize)]
pub struct Results {
    /// Measured rows, mesh by mesh.
    pub rows: Vec<Row>,
    /// Rows that failed.
    pub failures: Vec<Failure>,
}

/// A peer tool's outputs: `template` with `{mesh}` replaced by the input's
/// stem names a micro-mesh file or a folder holding exactly one.
#[derive(Clone, Debug)]
pub struct Peer {
    /// Column name.
    pub name: String,
    /// Path template.
    pub template: String,
}

impl Peer {
    /// Parses `NAME=PATH` (`PATH` defaults to `PATH/{mesh}` without `{mesh}`).
    ///
    /// # Errors
    /// Without `=` or with an empty name.
    pub fn parse(spec: &str) -> Result<Self> {
        let Some((name, path)) = spec.split_once('=') else {
            bail!("--peer wants NAME=PATH, got {spec:?}");
        };
        if name.is_empty() || path.is_empty() {
            bail!("--peer wants NAME=PATH, got {spec:?}");
        }
        let template =
            if path.contains("{mesh}") { path.to_string() } else { format!("{path}/{{mesh}}") };
        Ok(Self { name: name.to_string(), template })
    }

    /// The peer's micro-mesh for input stem `stem`, if it has one.
    ///
    /// # Errors
    /// A folder that holds several micro-mesh files.
    pub fn file(&self, stem: &str) -> Result<Option<PathBuf>> {
        let path = PathBuf::from(self.template.replace("{mesh}", stem));
        if path.is_file() {
            return Ok(Some(path));
        }
        for ext in ["gltf", "glb"] {
            let p = path.with_extension(ext);
            if p.is_file() && !path.is_dir() {
                return Ok(Some(p));
            }
        }
        if !path.is_dir() {
            return Ok(None);
        }
        let mut found: Vec<PathBuf> = std::fs::read_dir(&path)?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| {
                let name = p.to_string_lossy();
                (name.ends_with(".gltf") || name.ends_with(".glb")) && !name.ends_with(".tess.glb")
            })
            .collect();
        found.sort();
        match found.len() {
            0 => Ok(None),
            1 => Ok(found.pop()),
            _ => bail!("{}: several micro-mesh files; name one in --peer", path.display()),
        }
    }
}

/// The input's name without `.gz` and extension.
#[must_use]
pub fn stem(path: &Path) -> String {
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let name = name.strip_suffix(".gz").unwrap_or(&name).to_string();
    Path::new(&name).file_stem().map_or(name.clone(), |s| s.to_string_lossy().into_owned())
}

/// The dataset's meshes (sorted), restricted to `only` stems when given.
///
/// # Errors
/// A missing folder, or a name in `only` that is not there.
pub fn meshes(data: &Path, only: Option<&[String]>) -> Result<Vec<PathBuf>> {
    let dir = data.join("meshes");
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .with_context(|| format!("the benchmark needs {}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_file())
        .collect();
    files.sort();
    if let Some(only) = only {
        for name in only {
            if !files.iter().any(|f| &stem(f) == name) {
                bail!("--meshes: no mesh {name:?} in {}", dir.display());
            }
        }
        files.retain(|f| only.contains(&stem(f)));
    }
    Ok(files)
}

/// The base mesh's mean geometry error against `original` (cleaned), both
/// normalized the way the evaluation normalizes them.
fn base_error(original: &TriMesh, micro: &MicroMesh) -> f64 {
    let Some(unit) = Normalization::fit(original) else { return f64::NAN };
    let (mut a, mut m) = (original.clone(), micro.clone());
    unit.apply(&mut a);
    unit.apply_micro(&mut m);
    m.fold_bounds();
    geometry_error(&a, &m.base, &|_, _, _| {}).map_or(f64::NAN, |e| e.avg)
}

/// Measures the micro-mesh file `path` (ours or a peer's) against
/// `original`: the evaluation, the base mesh's mean error and the sizes of
/// its `.bary` and glTF part.
fn measure(original: &TriMesh, path: &Path) -> Result<(Evaluation, f64, u64, u64)> {
    let micro = umesh_io::read_micromesh(path)?;
    let (base, bary) = umesh_io::micromesh_files(path)?;
    let size = |p: &PathBuf| std::fs::metadata(p).map_or(0, |m| m.len());
    let e = evaluate(original, &micro, &EvalParams::default(), &|_, _, _| {})?;
    Ok((
        e,
        base_error(original, &micro),
        bary.as_ref().map_or(0, size),
        base.iter().map(size).sum(),
    ))
}

/// One method (named `label`) over every mesh into `out/<mesh>/<label>/`.
fn run_method(
    files: &[PathBuf],
    originals: &[TriMesh],
    label: &str,
    params: &BuildParams,
    out: &Path,
    results: &mut Results,
) {
    for (file, original) in files.iter().zip(originals) {
        let mesh = file.file_name().unwrap_or_default().to_string_lossy().into_owned();
        let t = Instant::now();
        let attempt = (|| -> Result<Row> {
            let raw = umesh_io::read_mesh(file)?.mesh;
            let built = construct(raw, params, &|_, _, _| {})?;
            let build_seconds = t.elapsed().as_secs_f64();
            let dir = out.join(stem(file)).join(label);
            std::fs::create_dir_all(&dir)?;
            let options = MicromeshOptions::default();
            umesh_io::write_micromesh(&dir, &stem(file), &built.micro, options, Overwrite::Yes)?;
            let (eval, base_error_avg, bary_bytes, base_bytes) =
                measure(original, &dir.join(format!("{}.gltf", stem(file))))?;
            Ok(Row {
                mesh: mesh.clone(),
                method: label.to_string(),
                build_seconds: Some(build_seconds),
                base_error_avg,
                eval,
                bary_bytes,
                base_bytes,
            })
        })();
        report(attempt, &mesh, label, results);
    }
}

fn report(attempt: Result<Row>, mesh: &str, method: &str, results: &mut Results) {
    match attempt {
        Ok(row) => {
            println!(
                "{mesh} / {method}: PSNR {:.2} dB{}",
                row.eval.psnr,
                row.build_seconds.map_or(String::new(), |s| format!(", built in {s:.1} s"))
            );
            results.rows.push(row);
        }
        Err(e) => {
            println!("{mesh} / {method}: FAILED: {e:#}");
            results.failures.push(Failure {
                mesh: mesh.into(),
                method: method.into(),
                error: format!("{e:#}"),
            });
        }
    }
}

/// Reads and cleans every input the way `umesh build` and `umesh eval` do.
fn originals(files: &[PathBuf]) -> Result<Vec<TriMesh>> {
    files
        .iter()
        .map(|f| {
            let mut m = umesh_io::read_mesh(f)?.mesh;
            cleanup(&mut m, &CleanupParams::default());
            Ok(m)
        })
        .collect()
}

/// Options of `cargo xtask bench dataset`.
#[derive(Clone, Debug)]
pub struct DatasetOptions {
    /// The data folder (with `meshes/`).
    pub data: PathBuf,
    /// Only these stems.
    pub meshes: Option<Vec<String>>,
    /// `staged`, `diff`.
    pub methods: Vec<Method>,
    /// Peers' outputs.
    pub peers: Vec<Peer>,
    /// Output folder.
    pub out: PathBuf,
}

/// Table 1.
///
/// # Errors
/// Missing data or an output that cannot be written; a mesh that fails is
/// recorded and the run goes on, and the run then fails at the end.
pub fn dataset(o: &DatasetOptions) -> Result<Results> {
    let files = meshes(&o.data, o.meshes.as_deref())?;
    let originals = originals(&files)?;
    let mut results = Results::default();
    for &method in &o.methods {
        let params = BuildParams { method, ..BuildParams::default() };
        run_method(&files, &originals, method_name(method), &params, &o.out, &mut results);
    }
    for peer in &o.peers {
        for (file, original) in files.iter().zip(&originals) {
            let mesh = file.file_name().unwrap_or_default().to_string_lossy().into_owned();
            let attempt = (|| -> Result<Option<Row>> {
                let Some(path) = peer.file(&stem(file))? else { return Ok(None) };
                let (eval, base_error_avg, bary_bytes, base_bytes) = measure(original, &path)?;
                Ok(Some(Row {
                    mesh: mesh.clone(),
                    method: peer.name.clone(),
                    build_seconds: None,
                    base_error_avg,
                    eval,
                    bary_bytes,
                    base_bytes,
                }))
            })();
            match attempt {
                Ok(None) => {}
                Ok(Some(row)) => report(Ok(row), &mesh, &peer.name, &mut results),
                Err(e) => report(Err(e), &mesh, &peer.name, &mut results),
            }
        }
    }
    write(&o.out, &results, "Dataset table (paper Table 1)")?;
    Ok(results)
}

/// The variants of the ablation table: the default differentiable build
/// and one switch off at a time.
#[must_use]
pub fn ablations() -> Vec<(&'static str, BuildParams)> {
    // The optimizer's parts are compared without the held-out selection,
    // which would hide a harmful variant behind its staged start.
    let mut base = BuildParams { method: Method::Diff, ..BuildParams::default() };
    base.diff.validation_views = 0;
    let with = |f: fn(&mut BuildParams)| {
        let mut p = base.clone();
        f(&mut p);
        p
    };
    vec![
        ("staged", BuildParams::default()),
        (
            "diff, with held-out selection",
            BuildParams { method: Method::Diff, ..BuildParams::default() },
        ),
        ("diff", base.clone()),
        ("diff, no reparameterization", with(|p| p.diff.reparam = false)),
        ("diff, no shell loss", with(|p| p.diff.shell_weight = 0.0)),
        ("diff, no isotropy loss", with(|p| p.diff.iso_weight = 0.0)),
        (
            "diff, progressive",
            with(|p| {
                p.diff.progressive = true;
                p.diff.final_iterations =
                    umesh_opt::DiffParams::default_final_iterations(p.diff.iterations, true);
            }),
        ),
        ("diff, no surface term in the render iterations", with(|p| p.diff.surface_weight = 0.0)),
        ("diff, no shading fit", with(|p| p.diff.shading_iterations = 0)),
        ("diff, no surface term in the shading fit", with(|p| p.diff.shading_surface = 0.0)),
        (
            "diff, shell not narrowed to the staged one",
            with(|p| p.diff.within_staged_shell = false),
        ),
        ("diff, L1 image loss (the paper's)", with(|p| p.diff.loss = umesh_opt::ImageLoss::L1)),
        (
            "diff, shading fit only",
            with(|p| {
                // Two render iterations at a rate that moves nothing.
                p.diff.iterations = 2;
                p.diff.final_iterations = 1;
                p.diff.lr = 1e-12;
            }),
        ),
    ]
}

/// Table 2 over `data`'s meshes named in `only` (default: nefertiti).
///
/// # Errors
/// As [`dataset`].
pub fn ablation(data: &Path, only: Option<&[String]>, out: &Path) -> Result<Results> {
    let default = ["nefertiti".to_string()];
    let files = meshes(data, Some(only.unwrap_or(&default)))?;
    let originals = originals(&files)?;
    let mut results = Results::default();
    for (i, (label, params)) in ablations().into_iter().enumerate() {
        let folder = format!("{i}-{}", label.replace([',', ' '], "-").replace("--", "-"));
        let mut part = Results::default();
        run_method(&files, &originals, &folder, &params, out, &mut part);
        for mut r in part.rows {
            r.method = label.to_string();
            results.rows.push(r);
        }
        results.failures.extend(part.failures);
    }
    write(out, &results, "Ablation table (paper Table 2)")?;
    Ok(results)
}

/// The LOD table: per mesh, uniform level `level`, then adaptive levels up
/// to `level + 1` at its micro-face count ("100 %": visual, Chamfer, the
/// paper's relative gain) and at 80 % and 60 % of it (visual), then uniform
/// `level + 1` and visual at the default threshold up to it. Meshes in
/// `only` (default: nefertiti, ogre, igea).
///
/// # Errors
/// As [`dataset`].
pub fn lod(data: &Path, only: Option<&[String]>, level: u8, out: &Path) -> Result<Results> {
    use umesh_lod::{Gain, LodKind, LodParams};
    let default = ["nefertiti".to_string(), "ogre".to_string(), "igea".to_string()];
    let files = meshes(data, Some(only.unwrap_or(&default)))?;
    let originals = originals(&files)?;
    let mut results = Results::default();
    let top = level + 1;
    let at = |level: u8, lod: LodParams| BuildParams { level, lod, ..BuildParams::default() };
    let budget = |criterion, gain, n: usize| LodParams {
        criterion,
        gain,
        micro_faces: Some(n),
        ..LodParams::default()
    };
    for (file, original) in files.iter().zip(&originals) {
        let (file, original) = (std::slice::from_ref(file), std::slice::from_ref(original));
        let uniform = format!("uniform L{level}");
        run_method(file, original, &uniform, &at(level, LodParams::default()), out, &mut results);
        let Some(n) =
            results.rows.last().filter(|r| r.method == uniform).map(|r| r.eval.micro_faces)
        else {
            continue;
        };
        let visual = |n| budget(LodKind::Visual, Gain::PerTriangle, n);
        let runs = [
            (format!("visual ≤L{top}, 100 %"), visual(n)),
            (format!("chamfer ≤L{top}, 100 %"), budget(LodKind::Chamfer, Gain::PerTriangle, n)),
            (format!("visual relative ≤L{top}, 100 %"), budget(LodKind::Visual, Gain::Relative, n)),
            (format!("visual ≤L{top}, 80 %"), visual(n * 4 / 5)),
            (format!("visual ≤L{top}, 60 %"), visual(n * 3 / 5)),
            (format!("uniform L{top}"), LodParams::default()),
            (
                format!("visual ≤L{top}, τ {}", LodParams::DEFAULT_THRESHOLD),
                LodParams { criterion: LodKind::Visual, ..LodParams::default() },
            ),
        ];
        for (label, lod) in runs {
            let folder = label.replace([',', ' ', '%', '≤', 'τ'], "-");
            let mut part = Results::default();
            run_method(file, original, &folder, &at(top, lod), out, &mut part);
            for mut r in part.rows {
                r.method.clone_from(&label);
                results.rows.push(r);
            }
            results.failures.extend(part.failures);
        }
    }
    write(out, &results, "LOD table (adaptive levels at equal size)")?;
    Ok(results)
}

fn method_name(m: Method) -> &'static str {
    match m {
        Method::Diff => "diff",
        _ => "staged",
    }
}

fn fmt(x: f64, prec: usize) -> String {
    if x.is_nan() {
        "–".into()
    } else if x.is_infinite() {
        "inf".into()
    } else {
        format!("{x:.prec$}")
    }
}

fn mean(v: &[f64]) -> f64 {
    if v.is_empty() { f64::NAN } else { v.iter().sum::<f64>() / v.len() as f64 }
}

fn median(v: &[f64]) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    match s.len() {
        0 => f64::NAN,
        n if n % 2 == 1 => s[n / 2],
        n => 0.5 * (s[n / 2 - 1] + s[n / 2]),
    }
}

/// The columns: name, value of a row, precision (`usize::MAX` = scientific).
type Column = (&'static str, fn(&Row) -> f64, usize);

const COLUMNS: [Column; 12] = [
    ("base faces", |r| r.eval.base_faces as f64, 0),
    ("μ-faces", |r| r.eval.micro_faces as f64, 0),
    ("bytes", |r| (r.bary_bytes + r.base_bytes) as f64, 0),
    ("base error avg", |r| r.base_error_avg, usize::MAX),
    ("isotropy base", |r| r.eval.isotropy_base, 3),
    ("PSNR", |r| r.eval.psnr, 2),
    ("PSNR masked", |r| r.eval.psnr_masked, 2),
    ("shell volume", |r| r.eval.shell_volume, usize::MAX),
    ("error avg", |r| r.eval.error.avg, usize::MAX),
    ("error max", |r| r.eval.error.max, usize::MAX),
    ("inverted", |r| r.eval.inverted_prismoids as f64, 0),
    ("time (s)", |r| r.build_seconds.unwrap_or(f64::NAN), 1),
];

fn cell(x: f64, prec: usize) -> String {
    if prec == usize::MAX && x.is_finite() { format!("{x:.3e}") } else { fmt(x, prec.min(6)) }
}

/// The markdown table: one row per mesh and method, then the mean and the
/// median of every method over its meshes.
#[must_use]
pub fn markdown(results: &Results, title: &str) -> String {
    let mut s = format!("# {title}\n\n");
    s.push_str(
        "`umesh eval` defaults (16 views, 512², seed 0) on each micro-mesh as read back from its files.\n\n",
    );
    s.push_str("| mesh | method |");
    for (name, _, _) in COLUMNS {
        s.push_str(&format!(" {name} |"));
    }
    s.push_str("\n|---|---|");
    s.push_str(&"---:|".repeat(COLUMNS.len()));
    s.push('\n');
    for r in &results.rows {
        s.push_str(&format!("| {} | {} |", r.mesh, r.method));
        for (_, f, p) in COLUMNS {
            s.push_str(&format!(" {} |", cell(f(r), p)));
        }
        s.push('\n');
    }
    let mut methods: Vec<&str> = Vec::new();
    for r in &results.rows {
        if !methods.contains(&r.method.as_str()) {
            methods.push(&r.method);
        }
    }
    // The meshes every method (and peer) has: aggregates over them compare
    // like with like when a peer covers only part of the dataset.
    let common: Vec<&str> = results
        .rows
        .iter()
        .map(|r| r.mesh.as_str())
        .filter(|mesh| {
            methods.iter().all(|m| results.rows.iter().any(|r| r.mesh == *mesh && r.method == *m))
        })
        .fold(Vec::new(), |mut v, m| {
            if !v.contains(&m) {
                v.push(m);
            }
            v
        });
    let partial = methods
        .iter()
        .any(|m| results.rows.iter().filter(|r| r.method == *m).count() > common.len());
    let sets: Vec<(&str, Option<&[&str]>)> =
        if partial { vec![("", None), (", common", Some(&common))] } else { vec![("", None)] };
    for (label, only) in sets {
        for (agg, f) in [("mean", mean as fn(&[f64]) -> f64), ("median", median)] {
            for m in &methods {
                let rows: Vec<&Row> = results
                    .rows
                    .iter()
                    .filter(|r| r.method == *m && only.is_none_or(|o| o.contains(&r.mesh.as_str())))
                    .collect();
                s.push_str(&format!("| **{agg}{label}** ({} meshes) | {m} |", rows.len()));
                for (_, g, p) in COLUMNS {
                    let v: Vec<f64> = rows.iter().map(|r| g(r)).filter(|x| !x.is_nan()).collect();
                    s.push_str(&format!(" {} |", cell(f(&v), p.max(1))));
                }
                s.push('\n');
            }
        }
    }
    for f in &results.failures {
        s.push_str(&format!("\nFAILED {} / {}: {}\n", f.mesh, f.method, f.error));
    }
    s
}

fn write(out: &Path, results: &Results, title: &str) -> Result<()> {
    std::fs::create_dir_all(out)?;
    let md = markdown(results, title);
    std::fs::write(out.join("results.md"), &md)?;
    std::fs::write(out.join("results.json"), serde_json::to_vec_pretty(results)?)?;
    println!("\n{md}\nwritten to {}", out.display());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_ablation_is_a_valid_build() {
        for (label, params) in ablations() {
            assert!(params.validate().is_ok(), "{label}: {:?}", params.validate());
        }
    }

    #[test]
    fn peer_templates() {
        let p = Peer::parse("mmt=/x/{mesh}_const").unwrap();
        assert_eq!(p.template, "/x/{mesh}_const");
        assert_eq!(Peer::parse("mmt=/x").unwrap().template, "/x/{mesh}");
        assert!(Peer::parse("mmt").is_err());
        assert!(Peer::parse("=x").is_err());
    }

    #[test]
    fn medians_and_names() {
        assert_eq!(median(&[3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(&[4.0, 1.0, 2.0, 3.0]), 2.5);
        assert!(median(&[]).is_nan());
        assert_eq!(stem(Path::new("a/motorBike.obj.gz")), "motorBike");
        assert_eq!(cell(1234.0, usize::MAX), "1.234e3");
    }

    fn row(mesh: &str, method: &str, psnr: f64) -> Row {
        Row {
            mesh: mesh.into(),
            method: method.into(),
            build_seconds: None,
            base_error_avg: 0.0,
            eval: Evaluation {
                psnr,
                psnr_masked: psnr,
                per_view: vec![(psnr, psnr)],
                silhouettes: umesh_eval::ErrorSplit::default(),
                shell_volume: 0.0,
                inverted_prismoids: 0,
                error: umesh_eval::GeometryError { avg: 0.0, max: 0.0, percentiles: Vec::new() },
                isotropy_base: 0.0,
                isotropy_micro: 0.0,
                base_faces: 1,
                micro_faces: 1,
                level_histogram: [0; 6],
                images: Vec::new(),
                level_maps: Vec::new(),
            },
            bary_bytes: 0,
            base_bytes: 0,
        }
    }

    #[test]
    fn a_peer_with_fewer_meshes_gets_aggregates_over_the_common_ones() {
        let results = Results {
            rows: vec![
                row("a", "staged", 40.0),
                row("b", "staged", 50.0),
                row("c", "staged", 30.0),
                row("a", "peer", 41.0),
                row("b", "peer", 49.0),
            ],
            failures: Vec::new(),
        };
        let md = markdown(&results, "t");
        let line = |start: &str| md.lines().find(|l| l.starts_with(start)).unwrap().to_string();
        assert!(line("| **mean** (3 meshes) | staged |").contains("| 40.00 |"));
        assert!(line("| **mean, common** (2 meshes) | staged |").contains("| 45.00 |"));
        assert!(line("| **mean, common** (2 meshes) | peer |").contains("| 45.00 |"));
        assert!(line("| **median, common** (2 meshes) | staged |").contains("| 45.00 |"));
        // Every method on every mesh: no common rows.
        let full = Results { rows: results.rows[..2].to_vec(), failures: Vec::new() };
        assert!(!markdown(&full, "t").contains("common"));
    }
}
