//! `umesh build`: any mesh to a micro-mesh that NVIDIA's tools read —
//! glTF (`NAME.gltf` + `.bin`, or `.glb`) with `NV_displacement_micromap`,
//! `NAME.bary`, the dequantized tessellation `NAME.tess.glb`, and
//! `report.json` (docs/reports.md). Read → `umesh_opt::construct` → write.
//!
//! The outputs appear together or not at all: they are written into a
//! staging folder inside the output folder and renamed into place at the
//! end; a failure or an interrupt removes the staging folder.

use anyhow::{Context, Result, bail};
use clap::{Args, ValueEnum};
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::time::Instant;
use umesh_io::bary::Layout;
use umesh_io::{BaryValues, MicromeshOptions, Overwrite};
use umesh_opt::{
    BoundaryMode, BuildParams, BuildReport, Directions, Method, RegularizationMode, construct_with,
};

/// Construction methods.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum MethodArg {
    /// Decimate, bake along directions, fit bounds, quantize.
    Staged,
    /// Differentiable construction, experimental: the staged result
    /// optimized end to end through the differentiable renderer (Dou et
    /// al. 2024), then checked on held-out views against the staged one
    /// and the better written (the staged one on 2 of the 11 dataset
    /// meshes when last run over all of them: BENCHMARKS.md).
    Diff,
}

/// Starts of the differentiable method.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum InitArg {
    /// The staged bake.
    Staged,
    /// The decimated base with zero displacement (the paper's start).
    Zero,
}

/// Image losses of the differentiable construction.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum LossArg {
    /// Mean absolute difference (the paper's).
    L1,
    /// Mean squared difference, what PSNR measures.
    L2,
}

/// Precisions of the differentiable construction's solves.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum PrecisionArg {
    /// The factor kept and solved in f32: the solves read half as much
    /// (about 0.7× their time), accurate to about 1e-7 relative.
    Single,
    /// f64 throughout.
    Double,
}

/// Level-of-detail criteria.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum LodArg {
    /// Every base face at --level.
    Uniform,
    /// Visual (Dou et al. 2024, Algorithm 1): a face keeps the level below
    /// the first one whose gain in image error over the training views is
    /// below --lod-threshold.
    Visual,
    /// The same with the Chamfer distance to the input instead of the image
    /// error.
    Chamfer,
}

/// How LOD gains are measured.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum LodGainArg {
    /// The error a level removes per micro-triangle it adds.
    PerTriangle,
    /// The share of the face's error it removes (the paper's r_f).
    Relative,
}

/// `.bary` value layouts.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum LayoutArg {
    /// u-major (read by every tool).
    Umajor,
    /// NVIDIA's bird curve.
    Bird,
}

/// Displacement directions.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum DirectionsArg {
    /// The direction every incident face sees best (fewer folded
    /// prismoids, a thinner shell).
    MaxVisibility,
    /// Area-weighted vertex normals.
    Normals,
}

/// How decimation treats the input's boundaries.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum BoundariesArg {
    /// Bake with boundaries locked and free to move along themselves, keep
    /// the one that renders closer to the input on held-out views.
    Auto,
    /// Locked (an open scan keeps its outline exactly).
    Locked,
    /// Free to move along themselves; the smallest holes close.
    Free,
}

/// How strongly decimation evens out the base's triangles.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum RegularizeArg {
    /// Bake with light and with full regularization, keep the full one
    /// where it renders closer to the input on held-out views with a shell
    /// no larger.
    Auto,
    /// meshopt's light regularization (the better one on most meshes).
    Light,
    /// meshopt's full regularization: more even triangles, more
    /// geometric error.
    Full,
}

/// `.bary` value encodings.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum ValuesArg {
    /// eR11_unorm_packed_align32: dense 11-bit values (what micromesh-tools
    /// writes; the smallest uncompressed file).
    Packed,
    /// eR11_unorm_pack16: one value per u16.
    Pack16,
}

/// A finite number (parsed as `T`) that `ok` accepts; `what` names the
/// range in the error.
fn parse_finite<T: std::str::FromStr + Copy + Into<f64>>(
    s: &str,
    ok: fn(f64) -> bool,
    what: &str,
) -> Result<T, String> {
    let r: T = s.parse().map_err(|_| format!("'{s}' is not a number"))?;
    let x: f64 = r.into();
    if x.is_finite() && ok(x) { Ok(r) } else { Err(format!("{s} is not a finite number {what}")) }
}

/// A finite number ≥ 1.
fn parse_ratio(s: &str) -> Result<f32, String> {
    parse_finite(s, |r| r >= 1.0, "≥ 1")
}

/// A finite number > 0.
fn parse_positive(s: &str) -> Result<f32, String> {
    parse_finite(s, |r| r > 0.0, "> 0")
}

/// A finite number ≤ 1 (a gain threshold: gains are at most 1).
fn parse_threshold(s: &str) -> Result<f32, String> {
    parse_finite(s, |r| r <= 1.0, "≤ 1")
}

/// A finite number ≥ 0.
fn parse_non_negative(s: &str) -> Result<f64, String> {
    parse_finite(s, |r| r >= 0.0, "≥ 0")
}

/// A quantile in (0, 1].
fn parse_quantile(s: &str) -> Result<f64, String> {
    parse_finite(s, |q| q > 0.0 && q <= 1.0, "in (0, 1]")
}

/// Comma-separated numbers in [0, 1), or `none`.
fn parse_scales(s: &str) -> Result<Scales, String> {
    if s.trim() == "none" {
        return Ok(Scales(Vec::new()));
    }
    s.split(',')
        .map(|x| parse_finite(x.trim(), |v| (0.0..1.0).contains(&v), "in [0, 1)"))
        .collect::<Result<_, _>>()
        .map(Scales)
}

/// The values of `--smooth-scales`.
#[derive(Clone, Debug)]
struct Scales(Vec<f64>);

/// Arguments of `umesh build`.
#[derive(Args, Debug)]
pub struct BuildArgs {
    /// Input mesh (.obj, .ply, .gltf, .glb, optionally .gz); the built-in
    /// sample when omitted.
    pub input: Option<PathBuf>,
    /// Output folder (created if missing).
    #[arg(long, short)]
    pub output: PathBuf,
    /// Output base name (default: the input's file stem).
    #[arg(long)]
    pub name: Option<String>,
    /// diff: continue from DIR/.umesh-checkpoint.json, left by a run with
    /// the same input and options (--checkpoint-every included or not) that
    /// was stopped; ends with the same files as a run that never stopped.
    #[arg(long, value_name = "DIR")]
    pub resume: Option<PathBuf>,
    /// Replace existing outputs.
    #[arg(long)]
    pub force: bool,
    /// The construction options.
    #[command(flatten)]
    pub options: BuildOptions,
}

/// The construction and output options of `umesh build`, shared with
/// `umesh batch`.
#[derive(Args, Debug, Clone)]
pub struct BuildOptions {
    /// Construction method.
    #[arg(long, value_enum, default_value_t = MethodArg::Staged)]
    pub method: MethodArg,
    /// Input faces per base face (a number ≥ 1).
    #[arg(long, default_value_t = 64.0, value_parser = parse_ratio)]
    ratio: f32,
    /// Subdivision level of every base face (0–5); with --lod visual or
    /// chamfer, or --micro-faces, the highest level a face may reach.
    #[arg(long, short, default_value_t = 4, value_parser = clap::value_parser!(u8).range(0..=5))]
    level: u8,
    /// Adaptive level of detail: how each face's level is chosen (staged
    /// method). Default: uniform, or visual with --micro-faces.
    #[arg(long, value_enum)]
    lod: Option<LodArg>,
    /// How a level's gain is measured for --lod visual or chamfer.
    #[arg(long, value_enum, default_value_t = LodGainArg::PerTriangle)]
    lod_gain: LodGainArg,
    /// The gain threshold τ of --lod visual or chamfer: a face stops below
    /// the first level whose gain is less (per-triangle: error removed per
    /// added micro-triangle, in units of the mean error per pixel or
    /// distance per area; relative: the share of the face's error).
    #[arg(long, default_value_t = umesh_lod::LodParams::DEFAULT_THRESHOLD, value_parser = parse_threshold)]
    lod_threshold: f32,
    /// A micro-face budget: the threshold is found so that the micro-face
    /// count lands within 3 % of N (visual unless --lod says otherwise).
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u64).range(1..))]
    micro_faces: Option<u64>,
    /// Views of the visual LOD criterion.
    #[arg(long, default_value_t = 48, value_parser = clap::value_parser!(u16).range(1..=1024))]
    lod_views: u16,
    /// Image size of the visual LOD criterion.
    #[arg(long, default_value_t = 512, value_parser = clap::value_parser!(u32).range(16..=4096))]
    lod_res: u32,
    /// Keep the direction bounds as a directionBounds accessor instead of
    /// folding them into positions and directions (the default: value 0 is
    /// POSITION, value 1 is POSITION + direction, which every reader,
    /// micromesh-tools included, reads right).
    #[arg(long)]
    unfolded_bounds: bool,
    /// Accepted for older scripts: folded bounds are now the default.
    #[arg(long, hide = true, conflicts_with = "unfolded_bounds")]
    fold_bounds: bool,
    /// Value encoding of the .bary.
    #[arg(long, value_enum, default_value_t = ValuesArg::Packed)]
    bary_values: ValuesArg,
    /// Write one .glb instead of .gltf + .bin.
    #[arg(long)]
    glb: bool,
    /// Value layout of the .bary.
    #[arg(long, value_enum, default_value_t = LayoutArg::Umajor)]
    layout: LayoutArg,
    /// Search distance along a direction, in mean base edge lengths (> 0).
    #[arg(long, default_value_t = 0.5, value_parser = parse_positive)]
    bound: f32,
    /// Displacement directions of the base vertices.
    #[arg(long, value_enum, default_value_t = DirectionsArg::MaxVisibility)]
    directions: DirectionsArg,
    /// Let decimation drop connected components it collapses (by default
    /// every component keeps faces, even past the face budget).
    #[arg(long)]
    allow_dropped_components: bool,
    /// How decimation treats the input's boundaries (holes and open borders).
    #[arg(long, value_enum, default_value_t = BoundariesArg::Auto)]
    boundaries: BoundariesArg,
    /// How strongly decimation evens out the base's triangles [default:
    /// auto with --method diff, light with --method staged]
    #[arg(long, value_enum)]
    regularize: Option<RegularizeArg>,
    /// Keep every micro-vertex where its cast hit the input (or, with
    /// --method diff, where the optimization put it): do not pull the
    /// micro-mesh onto the input vertices it misses most (sharp creases,
    /// narrow ridges and grooves).
    #[arg(long)]
    no_snap: bool,
    /// diff: iterations in all (the paper: 1600).
    #[arg(long, default_value_t = umesh_opt::DiffParams::default().iterations, value_parser = clap::value_parser!(u32).range(1..=1_000_000))]
    iterations: u32,
    /// diff: the last iterations, in which the base is frozen and the
    /// displacements' learning rate falls to 0 along a cosine (fewer than
    /// --iterations) [default: 7/8 of --iterations; 1/8 with --progressive]
    #[arg(long, value_name = "N")]
    final_iterations: Option<u32>,
    /// diff: training views (a Fibonacci sphere; the paper: 48).
    #[arg(long, default_value_t = 192, value_parser = clap::value_parser!(u16).range(1..=4096))]
    views: u16,
    /// diff: views per iteration.
    #[arg(long, default_value_t = 4, value_parser = clap::value_parser!(u16).range(1..=4096))]
    batch: u16,
    /// diff: training image size (16–4096).
    #[arg(long, default_value_t = 512, value_parser = clap::value_parser!(u32).range(16..=4096))]
    train_res: u32,
    /// diff: λ of the base mesh's (I + λL).
    #[arg(long, default_value_t = 10.0, value_parser = parse_non_negative)]
    lambda_base: f64,
    /// diff: λ of the micro-mesh's (I + λL).
    #[arg(long, default_value_t = 1.0, value_parser = parse_non_negative)]
    lambda_disp: f64,
    /// diff: learning rate of the displacements at the start (the paper:
    /// 2e-3 for offsets and displacements; this is for the clipped
    /// gradient: with --clip-quantile 1, 1e-4).
    #[arg(long, default_value_t = umesh_opt::DiffParams::default().lr, value_parser = parse_non_negative)]
    lr: f64,
    /// diff: clip the displacements' gradient at this quantile of its
    /// magnitudes at every render iteration (1: off; a few rare spikes
    /// otherwise set UniformAdam's step for all).
    #[arg(long, default_value_t = umesh_opt::DiffParams::default().clip_quantile, value_parser = parse_quantile)]
    clip_quantile: f64,
    /// diff: precision of the micro-mesh's reparameterization solves (two
    /// per iteration; the base mesh's are always f64).
    #[arg(long, value_enum, default_value_t = PrecisionArg::Single)]
    solve_precision: PrecisionArg,
    /// diff: further held-out candidates, the render loop's change with its
    /// smooth part scaled by each of these (comma-separated, in [0, 1);
    /// `none`: no such candidates).
    #[arg(long, default_value = "0.5,0.375,0.25,0.125,0", value_parser = parse_scales)]
    smooth_scales: Scales,
    /// diff: the base offsets' learning rate as a multiple of --lr (0 keeps
    /// the staged base mesh in place).
    #[arg(long, default_value_t = 0.0, value_parser = parse_non_negative)]
    offsets_lr_scale: f64,
    /// diff: the image term of the loss (the paper: l1; l2 is what PSNR
    /// measures, and measured better).
    #[arg(long, value_enum, default_value_t = LossArg::L2)]
    loss: LossArg,
    /// diff: weight of the isotropy loss of the offset base mesh (it moves
    /// only a moving base: --offsets-lr-scale above 0).
    #[arg(long, default_value_t = 100.0, value_parser = parse_non_negative)]
    iso_weight: f64,
    /// diff: weight of the shell-variance loss.
    #[arg(long, default_value_t = 10.0, value_parser = parse_non_negative)]
    shell_weight: f64,
    /// diff: weight of the render iterations' surface term, the input's
    /// vertices on the micro-surface (as in the shading fit; it holds the
    /// geometry error the pictures alone let grow; 0: off).
    #[arg(long, default_value_t = umesh_opt::DiffParams::default().surface_weight, value_parser = parse_non_negative)]
    surface_weight: f64,
    /// diff: steps of the shading fit before the renders (each
    /// micro-vertex's normal pulled towards the normal the original is
    /// shaded with at its point, anchored where it starts; 0: off).
    #[arg(long, default_value_t = 200)]
    shading_iterations: u32,
    /// diff: the shading fit's step, in mean micro-edge lengths.
    #[arg(long, default_value_t = 3e-3, value_parser = parse_non_negative)]
    shading_lr: f64,
    /// diff: weight of the shading fit's anchor to where the micro-vertices
    /// start.
    #[arg(long, default_value_t = 3.0, value_parser = parse_non_negative)]
    shading_anchor: f64,
    /// diff: weight of the shading fit's surface term, the input's vertices
    /// on the micro-surface (0: off).
    #[arg(long, default_value_t = 1.0, value_parser = parse_non_negative)]
    shading_surface: f64,
    /// diff: let the result's shell grow past the staged bake's (by
    /// default each base vertex's bounds are narrowed to within the staged
    /// build's, so the shell is never thicker).
    #[arg(long)]
    no_staged_shell: bool,
    /// diff: seed of the view order.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// diff: where the optimization starts.
    #[arg(long, value_enum, default_value_t = InitArg::Staged)]
    init: InitArg,
    /// diff: the paper's progressive schedule — start at level 0 and raise
    /// the level at iterations 50/150/400/800 of 1600 (scaled to
    /// --iterations); by default the optimization starts at the final level
    /// from the staged bake (measured better, BENCHMARKS.md).
    #[arg(long)]
    progressive: bool,
    /// diff ablation: no reparameterization (λ = 0 and plain Adam).
    #[arg(long)]
    no_reparam: bool,
    /// diff ablation: no shell-variance loss.
    #[arg(long)]
    no_shell_loss: bool,
    /// diff ablation: no isotropy loss (a change only with
    /// --offsets-lr-scale above 0: the default base stays in place).
    #[arg(long)]
    no_iso_loss: bool,
    /// diff: held-out views (seeded, none of the training views) on which
    /// the optimized micro-mesh is compared with its staged start, the
    /// shading fit's result and the --smooth-scales candidates at the end;
    /// the best one is written (0: write the optimized one unchecked).
    #[arg(long, default_value_t = 48, value_parser = clap::value_parser!(u16).range(0..=4096))]
    validation_views: u16,
    /// diff: the held-out selection keeps only candidates whose geometry
    /// error (`umesh eval`'s error avg) is at most R times that of what
    /// --method staged writes with the same options (at least 1; `inf`:
    /// PSNR alone).
    #[arg(long, value_name = "R", default_value_t = 1.2)]
    max_distance_ratio: f64,
    /// diff: save the optimizer's state every N iterations into
    /// OUTPUT/.umesh-checkpoint.json (removed when the build completes).
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u32).range(1..))]
    pub checkpoint_every: Option<u32>,
    /// Skip the evaluation that report.json and report.html carry (PSNR
    /// over 16 views at 512², geometry error, the view images): faster,
    /// and the report then has the build's own figures only.
    #[arg(long)]
    no_eval: bool,
}

/// The checkpoint file of a build into `dir`.
pub(crate) fn checkpoint_path(dir: &Path) -> PathBuf {
    dir.join(".umesh-checkpoint.json")
}

pub(crate) fn stem(path: &Path) -> String {
    let name =
        path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_else(|| "mesh".into());
    let name = name.strip_suffix(".gz").unwrap_or(&name).to_string();
    Path::new(&name).file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or(name)
}

/// `path` relative to the folder `base` where both resolve (otherwise as
/// given), so that a report does not record the machine's absolute paths.
pub(crate) fn relative_to(base: &Path, path: &Path) -> String {
    let (Ok(b), Ok(p)) = (base.canonicalize(), path.canonicalize()) else {
        return path.display().to_string();
    };
    let common = b.components().zip(p.components()).take_while(|(x, y)| x == y).count();
    let mut out = PathBuf::new();
    for _ in b.components().skip(common) {
        out.push("..");
    }
    for c in p.components().skip(common) {
        out.push(c);
    }
    out.display().to_string()
}

/// File sizes of the written set.
#[derive(Serialize)]
struct Sizes {
    bary: u64,
    base: u64,
}

/// Output options recorded in the report.
#[derive(Serialize)]
struct OutputOptions {
    name: String,
    layout: LayoutArg,
    bary_values: ValuesArg,
    glb: bool,
}

/// `report.json`: the library's typed report plus what the CLI wrote.
#[derive(Serialize)]
struct ReportFile<'a> {
    /// The input, relative to the output folder (or `<sample>`).
    input: String,
    #[serde(flatten)]
    build: &'a BuildReport,
    output: OutputOptions,
    sizes_bytes: Sizes,
    /// `umesh eval`'s figures for the written files (absent with
    /// `--no-eval`).
    #[serde(skip_serializing_if = "Option::is_none")]
    evaluation: Option<EvaluationEntry<'a>>,
    /// Why the evaluation failed, when it did (the build still succeeded).
    #[serde(skip_serializing_if = "Option::is_none")]
    evaluation_error: Option<String>,
    /// Files written, relative to the output folder.
    files: Vec<String>,
}

/// The evaluation in report.json: its options and `umesh eval`'s keys.
#[derive(Serialize)]
struct EvaluationEntry<'a> {
    views: usize,
    resolution: u32,
    seed: u64,
    #[serde(flatten)]
    figures: &'a umesh_eval::Evaluation,
}

/// The staging folder of one build; removed on drop.
struct Staging(PathBuf);

impl Drop for Staging {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

pub fn run(args: &BuildArgs) -> Result<()> {
    let name =
        args.name.clone().unwrap_or_else(|| args.input.as_deref().map_or("sample".into(), stem));
    if name.is_empty() || name.contains(['/', '\\']) || name.starts_with('.') {
        bail!("--name must be a plain file name not starting with '.', got {name:?}");
    }
    let defaults = umesh_opt::DiffParams::default();
    let diff = umesh_opt::DiffParams {
        iterations: args.options.iterations,
        final_iterations: args.options.final_iterations.unwrap_or(
            umesh_opt::DiffParams::default_final_iterations(
                args.options.iterations,
                args.options.progressive,
            ),
        ),
        views: usize::from(args.options.views),
        batch: usize::from(args.options.batch),
        train_res: args.options.train_res,
        lambda_base: args.options.lambda_base,
        lambda_disp: args.options.lambda_disp,
        seed: args.options.seed,
        lr: args.options.lr,
        clip_quantile: args.options.clip_quantile,
        solve_precision: match args.options.solve_precision {
            PrecisionArg::Single => umesh_opt::SolvePrecision::Single,
            PrecisionArg::Double => umesh_opt::SolvePrecision::Double,
        },
        smooth_scales: args.options.smooth_scales.0.clone(),
        init: match args.options.init {
            InitArg::Staged => umesh_opt::Init::Staged,
            InitArg::Zero => umesh_opt::Init::Zero,
        },
        progressive: args.options.progressive,
        reparam: !args.options.no_reparam,
        offsets_lr_scale: args.options.offsets_lr_scale,
        loss: match args.options.loss {
            LossArg::L1 => umesh_opt::ImageLoss::L1,
            LossArg::L2 => umesh_opt::ImageLoss::L2,
        },
        shell_weight: if args.options.no_shell_loss { 0.0 } else { args.options.shell_weight },
        iso_weight: if args.options.no_iso_loss { 0.0 } else { args.options.iso_weight },
        surface_weight: args.options.surface_weight,
        shading_iterations: args.options.shading_iterations,
        shading_lr: args.options.shading_lr,
        shading_anchor: args.options.shading_anchor,
        shading_surface: args.options.shading_surface,
        validation_views: usize::from(args.options.validation_views),
        max_distance_ratio: args.options.max_distance_ratio,
        within_staged_shell: !args.options.no_staged_shell,
        ..defaults
    };
    let params = BuildParams {
        method: match args.options.method {
            MethodArg::Staged => Method::Staged,
            MethodArg::Diff => Method::Diff,
        },
        ratio: args.options.ratio,
        level: args.options.level,
        bound: args.options.bound,
        directions: match args.options.directions {
            DirectionsArg::MaxVisibility => Directions::MaxVisibility,
            DirectionsArg::Normals => Directions::Normals,
        },
        fold_bounds: !args.options.unfolded_bounds,
        allow_dropped_components: args.options.allow_dropped_components,
        boundaries: match args.options.boundaries {
            BoundariesArg::Auto => BoundaryMode::Auto,
            BoundariesArg::Locked => BoundaryMode::Locked,
            BoundariesArg::Free => BoundaryMode::Free,
        },
        regularization: args.options.regularize.map(|r| match r {
            RegularizeArg::Auto => RegularizationMode::Auto,
            RegularizeArg::Light => RegularizationMode::Light,
            RegularizeArg::Full => RegularizationMode::Full,
        }),
        snap_outliers: !args.options.no_snap,
        diff,
        lod: umesh_lod::LodParams {
            criterion: match (args.options.lod, args.options.micro_faces) {
                (None, Some(_)) | (Some(LodArg::Visual), _) => umesh_lod::LodKind::Visual,
                (None, None) | (Some(LodArg::Uniform), _) => umesh_lod::LodKind::Uniform,
                (Some(LodArg::Chamfer), _) => umesh_lod::LodKind::Chamfer,
            },
            gain: match args.options.lod_gain {
                LodGainArg::PerTriangle => umesh_lod::Gain::PerTriangle,
                LodGainArg::Relative => umesh_lod::Gain::Relative,
            },
            threshold: args.options.lod_threshold,
            micro_faces: args.options.micro_faces.map(|n| n as usize),
            views: usize::from(args.options.lod_views),
            resolution: args.options.lod_res,
        },
    };
    params.validate()?;
    let layout = match args.options.layout {
        LayoutArg::Umajor => Layout::UMajor,
        LayoutArg::Bird => Layout::BirdCurve,
    };
    let base_files: Vec<String> = if args.options.glb {
        vec![format!("{name}.glb")]
    } else {
        vec![format!("{name}.gltf"), format!("{name}.bin")]
    };
    let mut finals: Vec<String> = base_files.clone();
    finals.extend([format!("{name}.bary"), format!("{name}.tess.glb"), "report.html".into()]);
    if !args.options.no_eval {
        finals.push(crate::html::VIEWS_DIR.into());
    }
    finals.push("report.json".into());
    if !args.force
        && let Some(p) = finals.iter().map(|f| args.output.join(f)).find(|p| p.exists())
    {
        return Err(umesh_io::Error::Exists { path: p }.into());
    }
    if args
        .input
        .as_ref()
        .is_some_and(|i| finals.iter().any(|f| same_file(i, &args.output.join(f))))
    {
        bail!("the input would be overwritten by an output of the same name");
    }

    if (args.options.checkpoint_every.is_some() || args.resume.is_some())
        && params.method != Method::Diff
    {
        bail!("--checkpoint-every and --resume are options of --method diff");
    }
    let resume: Option<umesh_opt::Checkpoint> = match &args.resume {
        Some(dir) => {
            let path = checkpoint_path(dir);
            let bytes = std::fs::read(&path)
                .with_context(|| format!("{}: cannot read the checkpoint", path.display()))?;
            Some(
                serde_json::from_slice(&bytes)
                    .with_context(|| format!("{}: not a umesh checkpoint", path.display()))?,
            )
        }
        None => None,
    };
    let checkpoint = checkpoint_path(&args.output);
    // The output folder is made and watched for temporaries once, at the
    // first checkpoint (a build that fails before it leaves no folder).
    let prepared: std::cell::OnceCell<Result<(), String>> = std::cell::OnceCell::new();
    let save = |c: &umesh_opt::Checkpoint| -> Result<(), String> {
        prepared
            .get_or_init(|| {
                std::fs::create_dir_all(&args.output).map_err(|e| e.to_string())?;
                crate::watch_temporaries(&args.output);
                Ok(())
            })
            .clone()?;
        let text = serde_json::to_vec(c).map_err(|e| e.to_string())?;
        umesh_io::write_atomic(&checkpoint, Overwrite::Yes, |w| w.write_all(&text))
            .map_err(|e| e.to_string())
    };
    let hooks = umesh_opt::Hooks {
        checkpoint_every: args.options.checkpoint_every.unwrap_or(0),
        save: args.options.checkpoint_every.is_some().then_some(&save as &dyn Fn(&_) -> _),
        resume: resume.as_ref(),
    };

    let read_at = Instant::now();
    let mesh = crate::read_input(args.input.as_deref())?;
    let read_seconds = read_at.elapsed().as_secs_f64();
    // The evaluation compares with the input cleaned the way `umesh eval`
    // cleans it.
    let original = (!args.options.no_eval).then(|| {
        let mut m = mesh.clone();
        umesh_core::cleanup(&mut m, &umesh_core::CleanupParams::default());
        m
    });
    let bar = crate::progress::Bar::new();
    let built = construct_with(mesh, &params, &|s, d, t| bar.update(s, d, t), &hooks)
        .with_context(|| crate::input_name(args.input.as_deref()))?;
    bar.finish();
    for w in &built.report.warnings {
        eprintln!("umesh: warning: {w}");
    }

    let spinner = crate::progress::Spinner::new(format!("writing {}", args.output.display()));
    std::fs::create_dir_all(&args.output)
        .with_context(|| format!("creating {}", args.output.display()))?;
    crate::watch_temporaries(&args.output);
    let staging = Staging(args.output.join(format!(".umesh-build.{}.tmp", std::process::id())));
    std::fs::create_dir_all(&staging.0)
        .with_context(|| format!("creating {}", staging.0.display()))?;
    let write_at = Instant::now();
    let written = umesh_io::write_micromesh(
        &staging.0,
        &name,
        &built.micro,
        MicromeshOptions {
            glb: args.options.glb,
            layout,
            values: match args.options.bary_values {
                ValuesArg::Packed => BaryValues::PackedAlign32,
                ValuesArg::Pack16 => BaryValues::Pack16,
            },
        },
        Overwrite::Yes,
    )?;
    let tess_name = format!("{name}.tess.glb");
    umesh_io::write_mesh(staging.0.join(&tess_name), &built.tessellation, Overwrite::Yes)?;
    let write_seconds = write_at.elapsed().as_secs_f64();
    let evaluate_at = Instant::now();
    // The evaluation measures the files as written, read back.
    let eval_params = umesh_eval::EvalParams { keep_images: true, ..Default::default() };
    // A failed evaluation does not fail the build: the files are good, the
    // report says why it has no figures.
    let mut evaluation_error = None;
    let evaluation = match &original {
        Some(original) => {
            let back = umesh_io::read_micromesh_with(
                staging.0.join(&base_files[0]),
                &crate::read_options(),
            )?;
            let bar = crate::progress::Bar::new();
            let e = umesh_eval::evaluate(original, &back, &eval_params, &|s, d, t| {
                bar.update(s, d, t);
            });
            bar.finish();
            match e {
                Ok(e) => Some(e),
                Err(e) => {
                    eprintln!("umesh: warning: the evaluation failed, report without it: {e}");
                    evaluation_error = Some(e.to_string());
                    finals.retain(|f| f != crate::html::VIEWS_DIR);
                    None
                }
            }
        }
        None => None,
    };
    let views = match &evaluation {
        Some(e) => crate::html::write_views(&staging.0, e, eval_params.resolution, Overwrite::Yes)?,
        None => Vec::new(),
    };
    let mut build = built.report;
    add_cli_stages(
        &mut build.timings,
        read_seconds,
        write_seconds,
        original.is_some().then(|| evaluate_at.elapsed().as_secs_f64()),
    );
    let report = ReportFile {
        input: args
            .input
            .as_ref()
            .map_or(umesh_core::sample::SAMPLE_NAME.to_string(), |p| relative_to(&args.output, p)),
        build: &build,
        output: OutputOptions {
            name: name.clone(),
            layout: args.options.layout,
            bary_values: args.options.bary_values,
            glb: args.options.glb,
        },
        sizes_bytes: Sizes { bary: written.bary_bytes, base: written.base_bytes },
        evaluation: evaluation.as_ref().map(|figures| EvaluationEntry {
            views: eval_params.views,
            resolution: eval_params.resolution,
            seed: eval_params.seed,
            figures,
        }),
        evaluation_error,
        files: finals
            .iter()
            .filter(|f| *f != "report.json" && *f != crate::html::VIEWS_DIR)
            .cloned()
            .chain(views.iter().flat_map(|v| v.panels.iter().map(|p| p.path.clone())))
            .collect(),
    };
    let json = serde_json::to_value(&report)?;
    let text = serde_json::to_vec_pretty(&json)?;
    let method = json["parameters"]["method"].as_str().unwrap_or("staged");
    crate::html::write(
        &staging.0,
        &crate::html::Report {
            title: format!("{name}: umesh build --method {method}"),
            json: &json,
            parameters: json.get("parameters"),
            metrics: build_metrics(&json),
            curve: build.optimization.as_ref().map(|o| o.curve.as_slice()),
            evaluation: evaluation.as_ref(),
            views: &views,
        },
        Overwrite::Yes,
    )?;
    umesh_io::write_atomic(&staging.0.join("report.json"), Overwrite::Yes, |w| w.write_all(&text))?;
    if args.force && !args.options.no_eval {
        crate::html::remove_views(&args.output)?;
    }
    // Everything is written: move it into place, report last.
    if !args.force
        && let Some(p) = finals.iter().map(|f| args.output.join(f)).find(|p| p.exists())
    {
        return Err(umesh_io::Error::Exists { path: p }.into());
    }
    let mut moved: Vec<PathBuf> = Vec::new();
    for f in &finals {
        let (from, to) = (staging.0.join(f), args.output.join(f));
        if let Err(e) = std::fs::rename(&from, &to) {
            // All or nothing: take back what was already moved.
            for p in &moved {
                let _ =
                    if p.is_dir() { std::fs::remove_dir_all(p) } else { std::fs::remove_file(p) };
            }
            bail!("{}: cannot move the output into place: {e}", to.display());
        }
        moved.push(to);
    }
    drop(staging);
    // The run is complete: its checkpoint (and the one resumed from) is done.
    if args.options.checkpoint_every.is_some() {
        let _ = std::fs::remove_file(&checkpoint);
    }
    if let Some(dir) = &args.resume {
        let _ = std::fs::remove_file(checkpoint_path(dir));
    }
    spinner.finish();
    // `build`: the report's timings, whose total is the whole run's.
    let r = &build;
    println!(
        "{}: {} base faces, {} micro-faces, shell volume {:.4e} (normalized), {:.2} s",
        args.output.join(&base_files[0]).display(),
        r.counts.base_faces,
        r.counts.micro_faces,
        r.shell_volume,
        r.timings.last().map_or(0.0, |t| t.seconds)
    );
    Ok(())
}

/// The CLI's own stages in the library's `timings` (which end with
/// `total`): `read` (the input) first, then before `total` `write` (the
/// micro-mesh and `.tess.glb` files) and `evaluate` (reading them back and
/// `umesh eval`, when it runs, with its views' images); `total` grows by
/// them, so that it is the build's wall time but for report.html and
/// report.json themselves.
fn add_cli_stages(
    timings: &mut Vec<umesh_opt::Timing>,
    read: f64,
    write: f64,
    evaluate: Option<f64>,
) {
    use umesh_opt::Timing;
    let total =
        timings.pop_if(|t| t.stage == "total").unwrap_or(Timing { stage: "total", seconds: 0.0 });
    timings.insert(0, Timing { stage: "read", seconds: read });
    timings.push(Timing { stage: "write", seconds: write });
    timings.extend(evaluate.map(|seconds| Timing { stage: "evaluate", seconds }));
    let seconds = total.seconds + read + write + evaluate.unwrap_or(0.0);
    timings.push(Timing { seconds, ..total });
}

/// The metrics table of a build's report.html (keys of report.json).
fn build_metrics(json: &serde_json::Value) -> Vec<crate::html::Metric> {
    use crate::html::Metric;
    let last = json.get("timings").and_then(|t| t.as_array()).map_or(0, |t| t.len().max(1) - 1);
    let mut metrics = vec![
        Metric::new("PSNR (dB)", "evaluation.psnr"),
        Metric::new("PSNR, covered pixels (dB)", "evaluation.psnr_masked"),
        Metric::new(
            "PSNR, only the silhouette band's error (dB)",
            "evaluation.psnr_silhouettes_only",
        ),
        Metric::new("PSNR, only the interior's error (dB)", "evaluation.psnr_interior_only"),
        Metric::new(
            "inner edges' share of the interior's squared error",
            "evaluation.interior_edge_error_share",
        ),
        Metric::new(
            "PSNR, only the inner edges' error (dB)",
            "evaluation.psnr_interior_edges_only",
        ),
        Metric::new("pixels only the original covers", "evaluation.coverage_missed"),
        Metric::new("pixels only the micro-mesh covers", "evaluation.coverage_extra"),
        Metric::new("geometry error, mean (/ diagonal)", "evaluation.error_avg"),
        Metric::new("geometry error, max (/ diagonal)", "evaluation.error_max"),
        Metric::new("shell volume (normalized)", "shell_volume"),
        Metric::new("shell volume (input units)", "shell_volume_input_units"),
        Metric::new("inverted prismoids", "inverted_prismoids"),
        Metric::new("isotropy, base mesh", "evaluation.isotropy_base"),
        Metric::new("isotropy, micro-mesh", "evaluation.isotropy_micro"),
        Metric::new("input faces", "counts.input_faces"),
        Metric::new("base faces", "counts.base_faces"),
        Metric::new("target base faces", "counts.target_base_faces"),
        Metric::new("micro-faces", "counts.micro_faces"),
        Metric::new(".bary bytes", "sizes_bytes.bary"),
        Metric::new("glTF bytes", "sizes_bytes.base"),
        Metric::new("build time (s)", format!("timings.{last}.seconds")),
    ];
    // Adaptive levels: how many faces got each level, and the choice.
    if json.get("lod").is_some_and(serde_json::Value::is_object) {
        const LABELS: [&str; 6] = [
            "base faces at level 0",
            "base faces at level 1",
            "base faces at level 2",
            "base faces at level 3",
            "base faces at level 4",
            "base faces at level 5",
        ];
        for (level, label) in LABELS.iter().enumerate() {
            let key = format!("counts.level_histogram.{level}");
            if crate::html::lookup(json, &key).and_then(serde_json::Value::as_u64).unwrap_or(0) > 0
            {
                metrics.push(Metric::new(label, key));
            }
        }
        metrics
            .push(Metric::new("micro-faces with every face at --level", "lod.micro_faces_uniform"));
        for (label, key) in
            [("LOD threshold τ", "lod.threshold"), ("micro-face budget", "lod.micro_faces_target")]
        {
            if crate::html::lookup(json, key).is_some_and(serde_json::Value::is_number) {
                metrics.push(Metric::new(label, key));
            }
        }
    }
    metrics
}

/// Whether two paths name the same existing file.
fn same_file(a: &Path, b: &Path) -> bool {
    matches!((a.canonicalize(), b.canonicalize()), (Ok(x), Ok(y)) if x == y)
}
