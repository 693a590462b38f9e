//! The construction pipeline as one library call: clean → normalize →
//! construct → back to the input's units, with one parameter struct checked
//! before any work, a progress callback, and a typed, serializable report.
//! `umesh build` is read → [`construct`] → write; benchmarks call the same
//! function in-process.

use crate::diff::{
    CurvePoint, DiffError, DiffParams, DiffTimings, Hooks, Init, Start, optimize_with,
};
use crate::select::{Kept, Validation};
use serde::Serialize;
use std::time::Instant;
use umesh_bake::{
    BakeError, Boundaries, Directions, Regularization, Staged, StagedParams, build_staged_with,
};
use umesh_core::{
    CleanupParams, CleanupReport, MicroMesh, Normalization, Progress, TriMesh, cleanup,
};
use umesh_lod::{BudgetError, GainTable, LodKind, LodParamError, LodParams, uniform_level_errors};

/// Construction methods.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize)]
#[serde(rename_all = "lowercase")]
#[non_exhaustive]
pub enum Method {
    /// Decimate, bake along directions, fit bounds, quantize.
    #[default]
    Staged,
    /// The staged result (or its base with zero displacement) optimized end
    /// to end through the differentiable renderer (Dou et al. 2024).
    Diff,
}

/// How the staged decimation treats the input's boundaries.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum BoundaryMode {
    /// On an input with boundaries, decimate with them locked and with them
    /// free to move along themselves, bake both, and keep the one that
    /// renders closer to the input on held-out views (neither is better on
    /// every mesh: BENCHMARKS.md).
    #[default]
    Auto,
    /// Locked (freed only where the budget cannot be met otherwise).
    Locked,
    /// Free to move along themselves (locked only where that misses the
    /// budget).
    Free,
}

/// What the choice between locked and free boundaries measured.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct BoundaryChoice {
    /// Held-out views.
    pub views: usize,
    /// Their image size.
    pub resolution: u32,
    /// Mean PSNR with boundaries locked (dB).
    pub psnr_locked: f64,
    /// Mean PSNR with boundaries free (dB).
    pub psnr_free: f64,
    /// The one kept.
    pub kept: BoundaryMode,
    /// Seconds the bake not kept and the renders took.
    pub seconds: f64,
}

/// How strongly the staged decimation evens out the base's triangles
/// (the default depends on the method: [`BuildParams::regularization_mode`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum RegularizationMode {
    /// Decimate with light and with full regularization, bake both, and
    /// keep the full one where it renders closer to the input on held-out
    /// views with a shell no larger (it is better on some meshes and worse
    /// on most: BENCHMARKS.md).
    Auto,
    /// meshopt's `RegularizeLight`.
    Light,
    /// meshopt's `Regularize`.
    Full,
}

/// What the choice between light and full regularization measured.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RegularizationChoice {
    /// Held-out views.
    pub views: usize,
    /// Their image size.
    pub resolution: u32,
    /// Mean PSNR with light regularization (dB).
    pub psnr_light: f64,
    /// Mean PSNR with full regularization (dB).
    pub psnr_full: f64,
    /// Shell volume with light regularization (normalized units: the
    /// input's bounding-box diagonal is 1).
    pub shell_light: f64,
    /// Shell volume with full regularization (normalized units).
    pub shell_full: f64,
    /// The one kept: full where it renders closer with a shell no larger.
    pub kept: RegularizationMode,
    /// Seconds the bake not kept and the renders took.
    pub seconds: f64,
}

/// Held-out views and their size for [`BoundaryMode::Auto`].
const BOUNDARY_VIEWS: usize = 16;
/// See [`BOUNDARY_VIEWS`].
const BOUNDARY_RESOLUTION: u32 = 256;
/// Held-out views and their size for [`RegularizationMode::Auto`]: fewer
/// views, or smaller ones, ranked skull's two bases the other way round
/// from `umesh eval` (BENCHMARKS.md, session 19).
const REGULARIZATION_VIEWS: usize = 48;
/// See [`REGULARIZATION_VIEWS`].
const REGULARIZATION_RESOLUTION: u32 = 512;
/// A candidate base this far from the face budget (a fraction of it) is
/// compared only when the other one is no nearer.
const BUDGET_SLACK: f64 = 0.03;

/// Options of [`construct`].
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct BuildParams {
    /// Construction method.
    pub method: Method,
    /// Input faces per base face (≥ 1).
    pub ratio: f32,
    /// Subdivision level of every base face (0..=5).
    pub level: u8,
    /// Search distance along a direction, in mean base edge lengths (> 0).
    pub bound: f32,
    /// Displacement directions of the staged bake.
    pub directions: Directions,
    /// Fold the direction bounds into positions and directions.
    pub fold_bounds: bool,
    /// Let decimation drop components it collapses (by default every
    /// component of the input keeps faces).
    pub allow_dropped_components: bool,
    /// How decimation treats the input's boundaries.
    pub boundaries: BoundaryMode,
    /// How strongly decimation evens out the base's triangles; `None`: the
    /// method's default ([`Self::regularization_mode`]).
    pub regularization: Option<RegularizationMode>,
    /// Pull the micro-mesh (staged, and with `--method diff` the result
    /// too) onto the input vertices it misses most (sharp creases, narrow
    /// ridges and grooves; `umesh_bake` docs).
    pub snap_outliers: bool,
    /// Options of the differentiable method (used with [`Method::Diff`]).
    pub diff: DiffParams,
    /// Adaptive levels of detail: with a criterion other than uniform (or a
    /// budget), `level` is the highest level a face may reach.
    pub lod: LodParams,
}

impl Default for BuildParams {
    fn default() -> Self {
        Self {
            method: Method::Staged,
            ratio: 64.0,
            level: 4,
            bound: 0.5,
            directions: Directions::MaxVisibility,
            fold_bounds: true,
            allow_dropped_components: false,
            boundaries: BoundaryMode::Auto,
            regularization: None,
            snap_outliers: true,
            diff: DiffParams::default(),
            lod: LodParams::default(),
        }
    }
}

impl BuildParams {
    /// Largest bounding-box diagonal of an input: beyond it, directions in
    /// input units (of the order of the diagonal) and shell vectors could
    /// overflow `f32` when written back.
    pub const MAX_DIAGONAL: f64 = 1e36;

    /// The regularization used: the one asked for, or the method's default,
    /// [`RegularizationMode::Auto`] for [`Method::Diff`] (the second bake
    /// and the renders cost seconds of a build of minutes) and
    /// [`RegularizationMode::Light`] for [`Method::Staged`] (they would
    /// more than double its time).
    #[must_use]
    pub fn regularization_mode(&self) -> RegularizationMode {
        self.regularization.unwrap_or(match self.method {
            Method::Diff => RegularizationMode::Auto,
            Method::Staged => RegularizationMode::Light,
        })
    }

    fn staged(&self) -> StagedParams {
        StagedParams {
            ratio: self.ratio,
            level: self.level,
            levels: None,
            bound_factor: self.bound,
            directions: self.directions,
            allow_dropped_components: self.allow_dropped_components,
            boundaries: match self.boundaries {
                BoundaryMode::Free => Boundaries::FreeFirst,
                BoundaryMode::Auto | BoundaryMode::Locked => Boundaries::LockedFirst,
            },
            regularization: match self.regularization_mode() {
                RegularizationMode::Full => Regularization::Full,
                RegularizationMode::Auto | RegularizationMode::Light => Regularization::Light,
            },
            snap_outliers: self.snap_outliers,
        }
    }

    /// Checks every option.
    ///
    /// # Errors
    /// The first option out of range.
    pub fn validate(&self) -> Result<(), BuildError> {
        self.staged().validate().map_err(BuildError::Parameter)?;
        if self.method == Method::Diff {
            self.diff.validate().map_err(BuildError::Diff)?;
        }
        self.lod.validate().map_err(BuildError::LodParameter)?;
        Ok(())
    }
}

/// What can stop a construction.
#[derive(Debug, thiserror::Error, PartialEq)]
#[non_exhaustive]
pub enum BuildError {
    /// An option is out of range.
    #[error(transparent)]
    Parameter(BakeError),
    /// Cleanup removed every face.
    #[error(
        "no usable face is left after cleanup ({} with bad indices, {} with non-finite corners, {} degenerate, {} duplicate faces dropped)",
        .0.out_of_range_faces, .0.non_finite_faces, .0.degenerate_faces, .0.duplicate_faces
    )]
    NoFaces(CleanupReport),
    /// All points of the input coincide.
    #[error("the input has no extent (all its points coincide)")]
    NoExtent,
    /// The input is too large for single precision.
    #[error(
        "the input's bounding-box diagonal {diagonal:e} exceeds {max:e}: its micro-mesh could not be written in single precision (scale it down first)",
        max = BuildParams::MAX_DIAGONAL
    )]
    TooLarge {
        /// The diagonal, in input units.
        diagonal: f64,
    },
    /// Construction failed.
    #[error(transparent)]
    Bake(BakeError),
    /// The differentiable optimization failed.
    #[error(transparent)]
    Diff(DiffError),
    /// An adaptive level-of-detail option is out of range.
    #[error(transparent)]
    LodParameter(LodParamError),
    /// The micro-face budget cannot be met.
    #[error(transparent)]
    Budget(BudgetError),
}

/// Wall time of one stage.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Timing {
    /// Stage name.
    pub stage: &'static str,
    /// Seconds.
    pub seconds: f64,
}

/// Sizes before and after construction.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Counts {
    /// Faces of the input as read.
    pub input_faces: usize,
    /// Faces after cleanup.
    pub cleaned_faces: usize,
    /// Connected components after cleanup.
    pub components: usize,
    /// Base faces asked for.
    pub target_base_faces: usize,
    /// Base faces.
    pub base_faces: usize,
    /// Base vertices.
    pub base_vertices: usize,
    /// Micro-faces of the tessellation.
    pub micro_faces: usize,
    /// Micro-vertices.
    pub micro_vertices: usize,
    /// Base faces per level 0..=5.
    pub level_histogram: [usize; 6],
    /// Micro-vertices that fell back to the closest point.
    pub bake_fallbacks: usize,
    /// Staged micro-vertices pulled onto input vertices they missed.
    pub outliers_snapped: usize,
    /// Inverted prismoids of the staged bake repaired by widening bounds.
    pub prismoids_unfolded: usize,
    /// Faces dropped to repair non-manifold edges of the base.
    pub non_manifold_faces_dropped: usize,
    /// Base vertex copies added to repair non-manifold vertices.
    pub vertices_split: usize,
    /// Components that decimation collapsed and that were restored.
    pub components_restored: usize,
    /// Components without a face in the base mesh.
    pub components_dropped: usize,
    /// Components decimated again on their own, with more faces, because
    /// global decimation left them non-manifold.
    pub components_mended: usize,
    /// Boundary loops (holes and open borders) of the cleaned input.
    pub input_boundary_loops: usize,
    /// Boundary loops of the base mesh.
    pub base_boundary_loops: usize,
    /// Whether decimation freed the boundaries to meet the face budget.
    pub boundaries_freed: bool,
}

/// What cleanup changed in the input.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CleanupCounts {
    /// Vertices merged by welding.
    pub vertices_welded: usize,
    /// Faces with an out-of-range index dropped.
    pub out_of_range_faces: usize,
    /// Faces with a non-finite corner dropped.
    pub non_finite_faces: usize,
    /// Degenerate faces dropped.
    pub degenerate_faces: usize,
    /// Duplicate faces dropped.
    pub duplicate_faces: usize,
    /// Faces reoriented.
    pub faces_flipped: usize,
}

/// The typed report of a construction: what `report.json` holds besides
/// the file names and sizes (docs/reports.md).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct BuildReport {
    /// The options used (the regularization resolved).
    pub parameters: BuildParams,
    /// Wall time per stage, in order, ending with `total`.
    pub timings: Vec<Timing>,
    /// Sizes.
    pub counts: Counts,
    /// What cleanup changed.
    pub cleanup: CleanupCounts,
    /// meshopt's decimation error, relative to the mesh extent.
    pub decimation_relative_error: f32,
    /// Shell volume in normalized units (the input's bounding-box diagonal
    /// is 1).
    pub shell_volume: f64,
    /// Shell volume in the input's units.
    pub shell_volume_input_units: f64,
    /// Prismoids of negative volume.
    pub inverted_prismoids: usize,
    /// The differentiable optimization (for [`Method::Diff`]).
    pub optimization: Option<OptimizationReport>,
    /// The adaptive level choice (absent with uniform levels).
    pub lod: Option<LodReport>,
    /// The choice between locked and free boundaries (with
    /// [`BoundaryMode::Auto`] on an input with boundaries).
    pub boundaries: Option<BoundaryChoice>,
    /// The choice between light and full regularization (with
    /// [`RegularizationMode::Auto`], where the two bases differ).
    pub regularization: Option<RegularizationChoice>,
    /// Things the user should know although the build succeeded.
    pub warnings: Vec<String>,
}

/// What the differentiable optimization did.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct OptimizationReport {
    /// Loss curves, one point per iteration.
    pub curve: Vec<CurvePoint>,
    /// Stage times.
    pub timings: DiffTimings,
    /// The shading fit (absent when off).
    pub shading: Option<crate::diff::ShadingFit>,
    /// The held-out comparison with the staged start (absent with
    /// `validation_views: 0`).
    pub validation: Option<Validation>,
}

/// What the adaptive level choice did.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct LodReport {
    /// The criterion.
    pub criterion: LodKind,
    /// The threshold used (given, or found for the budget; `None`: −∞, no
    /// face stopped below the top level).
    pub threshold: Option<f32>,
    /// The micro-face budget, if one was given.
    pub micro_faces_target: Option<usize>,
    /// Micro-faces of the chosen assignment.
    pub micro_faces: usize,
    /// Micro-faces with every face at the top level.
    pub micro_faces_uniform: usize,
    /// Seconds spent measuring the criterion and choosing (staged: the
    /// whole choice; diff: the staged prediction of the threshold, the
    /// decisions being in the loop's refactorization time).
    pub seconds: f64,
    /// The differentiable method's decisions (empty for staged).
    pub steps: Vec<crate::diff::LodStep>,
}

/// The result of [`construct`].
#[derive(Clone, Debug)]
pub struct Built {
    /// The micro-mesh in the input's units.
    pub micro: MicroMesh,
    /// Its dequantized tessellation (input units).
    pub tessellation: TriMesh,
    /// The report.
    pub report: BuildReport,
}

/// Seconds since `t` besides the stages of `kept`, the bake a choice keeps
/// (they are reported as that bake's own stages).
fn seconds_besides(t: Instant, kept: &Staged) -> f64 {
    let kept_stages: f64 = kept.timings.iter().map(|(_, d)| d.as_secs_f64()).sum();
    (t.elapsed().as_secs_f64() - kept_stages).max(0.0)
}

/// The staged options with the boundary mode resolved: with
/// [`BoundaryMode::Auto`] on an input with boundaries, both modes are
/// baked and the one that renders closer to `mesh` on held-out views is
/// kept (returned too, to be reused). Locked on a tie, and where locked
/// boundaries were freed anyway to meet the budget.
fn choose_boundaries(
    mesh: &TriMesh,
    params: &BuildParams,
    progress: Progress<'_>,
) -> Result<(StagedParams, Option<BoundaryChoice>, Option<Staged>), BuildError> {
    let locked = params.staged();
    if params.boundaries != BoundaryMode::Auto || umesh_core::validate(mesh).boundary_loops == 0 {
        return Ok((locked, None, None));
    }
    let t = Instant::now();
    let a = umesh_bake::build_staged(mesh, &locked, progress).map_err(BuildError::Bake)?;
    if a.decimation.boundaries_freed {
        return Ok((locked, None, Some(a)));
    }
    let free = StagedParams { boundaries: Boundaries::FreeFirst, ..locked.clone() };
    let b = umesh_bake::build_staged(mesh, &free, progress).map_err(BuildError::Bake)?;
    if !b.decimation.boundaries_freed {
        // The free attempt missed the budget and fell back to locking.
        return Ok((locked, None, Some(a)));
    }
    progress("boundaries", 0, 1);
    let (psnr_locked, psnr_free) =
        crate::select::compare(mesh, &a.micro, &b.micro, BOUNDARY_VIEWS, BOUNDARY_RESOLUTION);
    progress("boundaries", 1, 1);
    let keep_free = psnr_free > psnr_locked;
    let seconds = seconds_besides(t, if keep_free { &b } else { &a });
    let choice = BoundaryChoice {
        views: BOUNDARY_VIEWS,
        resolution: BOUNDARY_RESOLUTION,
        psnr_locked,
        psnr_free,
        kept: if keep_free { BoundaryMode::Free } else { BoundaryMode::Locked },
        seconds,
    };
    Ok(if keep_free { (free, Some(choice), Some(b)) } else { (locked, Some(choice), Some(a)) })
}

/// The staged options with the regularization resolved: with
/// [`RegularizationMode::Auto`], the staged micro-mesh (`built`, made with
/// `staged`'s light regularization, or baked here) and one decimated with
/// full regularization are rendered from held-out views, and the fully
/// regularized one is kept (returned too, to be reused) where it renders
/// closer to the input with a shell no larger: a tight shell is the other
/// half of the goal, and igea's full base renders better inside a shell
/// 21 % larger (BENCHMARKS.md, session 19). Light on a tie, when both
/// decimations gave the same micro-mesh, when the fully regularized base
/// is further from the face budget than the slack and the light one, and
/// when its bake fails. The last of the four results is the light one's
/// micro-mesh where the full one is kept: what `--method staged` writes.
fn choose_regularization(
    mesh: &TriMesh,
    params: &BuildParams,
    staged: StagedParams,
    built: Option<Staged>,
    progress: Progress<'_>,
) -> Result<Chosen, BuildError> {
    if params.regularization_mode() != RegularizationMode::Auto {
        return Ok((staged, None, built, None));
    }
    let t = Instant::now();
    let a = match built {
        Some(a) => a,
        None => umesh_bake::build_staged(mesh, &staged, progress).map_err(BuildError::Bake)?,
    };
    let full = StagedParams { regularization: Regularization::Full, ..staged.clone() };
    // The second bake is only a candidate: where it fails (a base that
    // cannot be made manifold, say), the light one stands.
    let Ok(b) = umesh_bake::build_staged(mesh, &full, progress) else {
        return Ok((staged, None, Some(a), None));
    };
    let off = |s: &Staged| {
        let d = &s.decimation;
        d.faces.abs_diff(d.target_faces) as f64 / d.target_faces.max(1) as f64
    };
    if a.micro == b.micro || off(&b) > off(&a).max(BUDGET_SLACK) {
        return Ok((staged, None, Some(a), None));
    }
    progress("regularization", 0, 1);
    let (psnr_light, psnr_full) = crate::select::compare(
        mesh,
        &a.micro,
        &b.micro,
        REGULARIZATION_VIEWS,
        REGULARIZATION_RESOLUTION,
    );
    progress("regularization", 1, 1);
    let (shell_light, shell_full) = (a.micro.shell_volume().0, b.micro.shell_volume().0);
    let keep_full = psnr_full > psnr_light && shell_full <= shell_light;
    let seconds = seconds_besides(t, if keep_full { &b } else { &a });
    let choice = RegularizationChoice {
        views: REGULARIZATION_VIEWS,
        resolution: REGULARIZATION_RESOLUTION,
        psnr_light,
        psnr_full,
        shell_light,
        shell_full,
        kept: if keep_full { RegularizationMode::Full } else { RegularizationMode::Light },
        seconds,
    };
    Ok(if keep_full {
        (full, Some(choice), Some(b), Some(a.micro))
    } else {
        (staged, Some(choice), Some(a), None)
    })
}

/// What [`choose_regularization`] returns: the staged options, the choice,
/// the bake of the options (when made), and `--method staged`'s micro-mesh
/// where it is not that bake.
type Chosen = (StagedParams, Option<RegularizationChoice>, Option<Staged>, Option<MicroMesh>);

/// Builds the micro-mesh of `mesh` (as read; positions in any units).
///
/// Progress stages: `"clean"`, then the method's (`"decimate"`, `"bvh"`,
/// `"bake"` for staged).
///
/// # Errors
/// Options out of range (before any work), an input that cleanup empties,
/// an input without extent or too large for `f32`, or a failed
/// construction.
pub fn construct(
    mesh: TriMesh,
    params: &BuildParams,
    progress: Progress<'_>,
) -> Result<Built, BuildError> {
    construct_with(mesh, params, progress, &Hooks::default())
}

/// [`construct`] with the differentiable method's checkpoints (`hooks`;
/// ignored by the staged method).
///
/// # Errors
/// As [`construct`]; also a checkpoint of another run or a failed save.
pub fn construct_with(
    mut mesh: TriMesh,
    params: &BuildParams,
    progress: Progress<'_>,
    hooks: &Hooks<'_>,
) -> Result<Built, BuildError> {
    params.validate()?;
    let start = Instant::now();
    let mut timings = Vec::new();
    let input_faces = mesh.face_count();
    progress("clean", 0, 1);
    let clean = cleanup(&mut mesh, &CleanupParams::default());
    progress("clean", 1, 1);
    if mesh.face_count() == 0 {
        return Err(BuildError::NoFaces(clean));
    }
    let unit = Normalization::fit(&mesh).ok_or(BuildError::NoExtent)?;
    let diagonal = 1.0 / unit.scale;
    if diagonal > BuildParams::MAX_DIAGONAL {
        return Err(BuildError::TooLarge { diagonal });
    }
    unit.apply(&mut mesh);
    timings.push(Timing { stage: "clean", seconds: start.elapsed().as_secs_f64() });

    // The staged construction is the differentiable method's start too.
    // With adaptive levels (staged method), the first cast at the top level
    // gives every level's micro-mesh (level-major prefixes), the criterion
    // measures each face's gain per level, and the chosen levels are baked.
    // The differentiable method keeps the staged start uniform: run at the
    // final level (the default), it starts from the levels the staged bake
    // would get; progressive, it decides at its milestones with the
    // threshold the staged bake needs for a budget. Either way the last
    // decision, as the final tuning starts, meets the budget.
    let mut lod_result: Option<Result<LodReport, BuildError>> = None;
    let mut start_levels: Option<Vec<u8>> = None;
    // Built once, when first needed, for the staged choice and the loop.
    let mut criterion: Option<Box<dyn umesh_lod::Criterion>> = None;
    let mut choose = |probe: umesh_bake::LevelProbe<'_>| -> Option<Vec<u8>> {
        if !params.lod.adaptive() {
            return None;
        }
        let t = Instant::now();
        progress("lod", 0, 1);
        let uniform = probe.base.face_count() * umesh_core::micro::triangles_per_face(params.level);
        let progressive = params.method == Method::Diff && params.diff.progressive;
        // A progressive run without a budget decides all in its loop.
        let choice = if progressive && params.lod.micro_faces.is_none() {
            None
        } else {
            let c = criterion.get_or_insert_with(|| params.lod.criterion_for(&mesh));
            match choose_levels(c.as_ref(), &params.lod, params.level, probe) {
                Ok(choice) => Some(choice),
                Err(e) => {
                    lod_result = Some(Err(e));
                    return None;
                }
            }
        };
        progress("lod", 1, 1);
        let threshold = choice.as_ref().map_or(params.lod.threshold, |c| c.threshold);
        lod_result = Some(Ok(LodReport {
            criterion: params.lod.criterion,
            threshold: threshold.is_finite().then_some(threshold),
            micro_faces_target: params.lod.micro_faces,
            micro_faces: choice.as_ref().map_or(uniform, |c| c.micro_faces),
            micro_faces_uniform: uniform,
            seconds: t.elapsed().as_secs_f64(),
            steps: Vec::new(),
        }));
        let levels = choice?.levels;
        if params.method == Method::Staged {
            return Some(levels);
        }
        if !progressive {
            start_levels = Some(levels);
        }
        None
    };
    let (staged_params, boundaries, chosen) = choose_boundaries(&mesh, params, progress)?;
    if let Some(b) = &boundaries {
        timings.push(Timing { stage: "boundaries", seconds: b.seconds });
    }
    let (staged_params, regularization, chosen, staged_build) =
        choose_regularization(&mesh, params, staged_params, chosen, progress)?;
    if let Some(r) = &regularization {
        timings.push(Timing { stage: "regularization", seconds: r.seconds });
    }
    let staged = match chosen {
        // Without adaptive levels the level choice would change nothing.
        Some(staged) if !params.lod.adaptive() => staged,
        _ => build_staged_with(&mesh, &staged_params, &mut choose, progress)
            .map_err(BuildError::Bake)?,
    };
    let mut lod = lod_result.transpose()?;
    timings
        .extend(staged.timings.iter().map(|(stage, d)| Timing { stage, seconds: d.as_secs_f64() }));
    let (mut micro, optimization) = match params.method {
        Method::Staged => (staged.micro, None),
        Method::Diff => {
            let t = Instant::now();
            if params.lod.adaptive() && criterion.is_none() {
                criterion = Some(params.lod.criterion_for(&mesh));
            }
            let start = Start {
                lod: criterion.as_deref().map(|c| crate::diff::Lod {
                    criterion: c,
                    gain: params.lod.gain,
                    levels: start_levels.as_deref(),
                    threshold: lod.as_ref().and_then(|r| r.threshold).unwrap_or(
                        if params.lod.micro_faces.is_some() {
                            f32::NEG_INFINITY
                        } else {
                            params.lod.threshold
                        },
                    ),
                    micro_faces: params.lod.micro_faces,
                }),
                base: &staged.micro.base,
                staged: (params.diff.init == Init::Staged).then_some(&staged.micro),
                directions: params.directions,
                parts: Some(&staged.parts),
                displacements: Some(&staged.displacements),
                input_parts: Some(&staged.input_parts),
                snap_outliers: params.snap_outliers,
            };
            let out = optimize_with(&mesh, &start, params.level, &params.diff, progress, hooks)
                .map_err(BuildError::Diff)?;
            timings.push(Timing { stage: "optimize", seconds: t.elapsed().as_secs_f64() });
            if let Some(r) = lod.as_mut() {
                r.steps.clone_from(&out.lod);
                if let Some(s) = out.lod.last() {
                    r.micro_faces = s.micro_faces;
                    r.threshold = s.threshold;
                }
            }
            // With adaptive levels the staged alternative is baked at the
            // optimized levels, so that either file has the same size.
            let relevelled = match &lod {
                Some(_) if params.diff.validation_views > 0 => {
                    let levels = out.micro.topology.levels().to_vec();
                    let p = StagedParams { levels: Some(levels), ..params.staged() };
                    Some(umesh_bake::build_staged(&mesh, &p, progress).map_err(BuildError::Bake)?)
                }
                _ => None,
            };
            let staged_alt = relevelled.as_ref().map_or(&staged.micro, |s| &s.micro);
            let (micro, validation) = if params.diff.validation_views > 0 {
                let t = Instant::now();
                progress("validate", 0, 1);
                let candidates = crate::select::Candidates {
                    staged: staged_alt,
                    optimized: &out.micro,
                    shaded: out.shaded.as_ref(),
                    damped: &out.damped,
                    // With adaptive levels the start is relevelled, and
                    // measured against itself.
                    staged_build: staged_build.as_ref().filter(|_| relevelled.is_none()),
                };
                let v = crate::select::select(
                    &mesh,
                    candidates,
                    params.diff.validation_views,
                    params.diff.train_res,
                    params.diff.max_distance_ratio,
                );
                progress("validate", 1, 1);
                timings.push(Timing { stage: "validate", seconds: t.elapsed().as_secs_f64() });
                let damped = out.damped.into_iter().find(|(s, _)| Some(*s) == v.kept_smooth_scale);
                let micro = match (v.kept, out.shaded, damped) {
                    (Kept::Shaded, Some(m), _) | (Kept::Damped, _, Some((_, m))) => m,
                    (Kept::Optimized | Kept::Shaded | Kept::Damped, _, _) => out.micro,
                    (Kept::Staged, _, _) => staged_alt.clone(),
                };
                (micro, Some(v))
            } else {
                (out.micro, None)
            };
            (
                micro,
                Some(OptimizationReport {
                    curve: out.curve,
                    timings: out.timings,
                    shading: out.shading,
                    validation,
                }),
            )
        }
    };
    let (shell_volume, inverted_prismoids) = micro.shell_volume();
    unit.invert_micro(&mut micro);
    if params.fold_bounds {
        micro.fold_bounds();
    }
    let t = Instant::now();
    let tessellation = micro.tessellate();
    timings.push(Timing { stage: "tessellate", seconds: t.elapsed().as_secs_f64() });
    timings.push(Timing { stage: "total", seconds: start.elapsed().as_secs_f64() });

    let d = &staged.decimation;
    let mut warnings = Vec::new();
    if d.components_restored > 0 {
        warnings.push(format!(
            "decimation collapsed {} of {} components; each was decimated again on its own (base mesh: {} faces, target {})",
            d.components_restored, d.components, d.faces, d.target_faces
        ));
    }
    if d.components_dropped > 0 {
        warnings.push(format!(
            "{} of {} components have no face in the base mesh (dropping was allowed)",
            d.components_dropped, d.components
        ));
    }
    if d.faces * 100 > d.target_faces * 103 {
        let freed = if d.boundaries_freed {
            "even with boundaries free to move and small holes closed"
        } else {
            "with boundaries locked"
        };
        warnings.push(format!(
            "the base mesh has {} faces, {:.0} % above the target of {}: decimation stopped {freed}; the input has {} boundary loops (holes and open borders), the base {}, and every loop keeps at least three vertices",
            d.faces,
            100.0 * (d.faces as f64 / d.target_faces as f64 - 1.0),
            d.target_faces,
            d.input_boundary_loops,
            d.boundary_loops
        ));
    } else if d.faces * 100 < d.target_faces * 97 {
        warnings.push(format!(
            "the base mesh has {} faces, {:.0} % below the target of {} (faces repaired away or merged by cleanup)",
            d.faces,
            100.0 * (1.0 - d.faces as f64 / d.target_faces as f64),
            d.target_faces
        ));
    } else if d.boundaries_freed {
        warnings.push(format!(
            "boundaries were freed to reach the target of {} faces: with them locked the base stayed more than 3 % above it; {} of the input's {} boundary loops remain (the smallest holes closed)",
            d.target_faces, d.boundary_loops, d.input_boundary_loops
        ));
    }
    if inverted_prismoids > 0 {
        warnings.push(format!("{inverted_prismoids} prismoids of the shell are inverted"));
    }
    if let Some(v) = optimization.as_ref().and_then(|o| o.validation.as_ref())
        && v.kept == Kept::Staged
    {
        warnings.push(match v.best_rejected() {
            Some((psnr, ratio)) => format!(
                "the best optimized micro-mesh on {} held-out views ({psnr:.3} dB against the staged start's {:.3} dB) lies {} as far from the input as the staged build (at most {:.2}× allowed): the staged result is kept (validation_views 0 keeps the optimized one)",
                v.views,
                v.psnr_staged,
                if ratio.is_finite() { format!("{ratio:.2}×") } else { "infinitely".into() },
                v.max_distance_ratio
            ),
            None => format!(
                "the optimized micro-mesh rendered no better than its staged start on {} held-out views ({:.3} dB against {:.3} dB): the staged result is kept (validation_views 0 keeps the optimized one)",
                v.views, v.psnr_optimized, v.psnr_staged
            ),
        });
        if lod.is_some() {
            warnings.push("the staged micro-mesh kept is baked at the optimized levels".into());
        }
    }
    if let Some(r) = &lod
        && let Some(target) = r.micro_faces_target
        && r.micro_faces.abs_diff(target) as f64 > LodParams::BUDGET_TOLERANCE * target as f64
    {
        warnings.push(format!(
            "the micro-face budget of {target} was missed: {} micro-faces (the optimization's milestones stopped {} faces before its last decision)",
            r.micro_faces,
            if r.micro_faces < target { "too many" } else { "too few" }
        ));
    }
    let report = BuildReport {
        parameters: BuildParams {
            regularization: Some(params.regularization_mode()),
            ..params.clone()
        },
        timings,
        counts: Counts {
            input_faces,
            cleaned_faces: mesh.face_count(),
            components: d.components,
            target_base_faces: d.target_faces,
            base_faces: d.faces,
            base_vertices: d.vertices,
            micro_faces: tessellation.face_count(),
            micro_vertices: tessellation.vertex_count(),
            level_histogram: micro.topology.level_histogram(),
            bake_fallbacks: staged.fallbacks,
            outliers_snapped: staged.snapped,
            prismoids_unfolded: staged.widened.before - staged.widened.after,
            non_manifold_faces_dropped: d.non_manifold_faces_dropped,
            vertices_split: d.vertices_split,
            components_restored: d.components_restored,
            components_dropped: d.components_dropped,
            components_mended: d.components_mended,
            input_boundary_loops: d.input_boundary_loops,
            base_boundary_loops: d.boundary_loops,
            boundaries_freed: d.boundaries_freed,
        },
        cleanup: CleanupCounts {
            vertices_welded: clean.vertices_welded,
            out_of_range_faces: clean.out_of_range_faces,
            non_finite_faces: clean.non_finite_faces,
            degenerate_faces: clean.degenerate_faces,
            duplicate_faces: clean.duplicate_faces,
            faces_flipped: clean.faces_flipped,
        },
        decimation_relative_error: d.relative_error,
        shell_volume,
        shell_volume_input_units: shell_volume / unit.scale.powi(3),
        inverted_prismoids,
        optimization,
        lod,
        boundaries,
        regularization,
        warnings,
    };
    Ok(Built { micro, tessellation, report })
}

/// The levels of `params` by `criterion` for the first cast in `probe`
/// (uniform at `level`).
fn choose_levels(
    criterion: &dyn umesh_lod::Criterion,
    params: &LodParams,
    level: u8,
    probe: umesh_bake::LevelProbe<'_>,
) -> Result<umesh_lod::Choice, BuildError> {
    let errors =
        uniform_level_errors(criterion, probe.base, probe.directions, probe.displacements, level)
            .map_err(|e| BuildError::Bake(BakeError::from(e)))?;
    let table = GainTable::from_level_errors(&errors, params.gain, criterion.scale());
    match params.micro_faces {
        Some(n) => {
            table.for_budget(probe.base, n, LodParams::BUDGET_TOLERANCE).map_err(BuildError::Budget)
        }
        None => Ok(table.choose(probe.base, params.threshold)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use umesh_core::{Vec3, sample, validate};

    #[test]
    fn the_pipeline_returns_to_input_units() {
        let mut input = sample::noisy_sphere(12, 2);
        for p in &mut input.positions {
            *p = *p * 250.0 + Vec3::new(1000.0, -20.0, 5.0);
        }
        let params = BuildParams { ratio: 16.0, level: 2, ..Default::default() };
        let built = construct(input.clone(), &params, &|_, _, _| {}).unwrap();
        let bb = built.tessellation.bounding_box().unwrap();
        let ib = input.bounding_box().unwrap();
        assert!((bb.diagonal() - ib.diagonal()).abs() < 0.02 * ib.diagonal());
        assert!(bb.center().distance(ib.center()) < 0.02 * ib.diagonal());
        assert!(validate(&built.tessellation).is_watertight());
        let r = &built.report;
        assert_eq!(r.counts.input_faces, input.face_count());
        assert_eq!(r.counts.micro_faces, built.tessellation.face_count());
        assert_eq!(r.counts.level_histogram[2], r.counts.base_faces);
        assert!((r.shell_volume_input_units / r.shell_volume - 250f64.powi(3) * 1.0).abs() > 0.0);
        assert_eq!(r.timings.last().unwrap().stage, "total");
        let json = serde_json::to_value(r).unwrap();
        assert_eq!(json["parameters"]["method"], "staged");
        // The method's default is recorded as resolved.
        assert_eq!(json["parameters"]["regularization"], "light");
        assert!(json["regularization"].is_null());
        assert!(json["counts"]["base_faces"].as_u64().unwrap() > 0);
    }

    #[test]
    fn bad_inputs_and_options_are_errors() {
        let run = |m: TriMesh, p: BuildParams| construct(m, &p, &|_, _, _| {}).err();
        let ok = sample::icosphere(4);
        let d = BuildParams::default;
        assert!(matches!(
            run(ok.clone(), BuildParams { level: 9, ..d() }),
            Some(BuildError::Parameter(_))
        ));
        assert!(matches!(
            run(ok.clone(), BuildParams { bound: -1.0, ..d() }),
            Some(BuildError::Parameter(_))
        ));
        let empty = TriMesh::new(vec![Vec3::ZERO; 3], vec![[0, 1, 2]]);
        assert!(matches!(run(empty, d()), Some(BuildError::NoFaces(_))));
        let mut huge = ok.clone();
        for p in &mut huge.positions {
            *p *= 2e38;
        }
        assert!(matches!(run(huge, d()), Some(BuildError::TooLarge { .. })));
    }

    /// A bumpy sphere with holes: 1 face in 150 removed.
    fn holed() -> TriMesh {
        let mut mesh = sample::noisy_sphere(40, 4);
        let mut rng = umesh_core::SplitMix64::new(3);
        mesh.triangles.retain(|_| rng.below(150) != 0);
        mesh
    }

    #[test]
    fn auto_boundaries_keep_the_better_rendering_of_locked_and_free() {
        let run = |boundaries| {
            let params = BuildParams { ratio: 32.0, level: 2, boundaries, ..Default::default() };
            construct(holed(), &params, &|_, _, _| {}).unwrap()
        };
        let auto = run(BoundaryMode::Auto);
        let c = auto.report.boundaries.clone().expect("a holed input is compared");
        assert_eq!((c.views, c.resolution), (BOUNDARY_VIEWS, BOUNDARY_RESOLUTION));
        assert!(c.psnr_locked.is_finite() && c.psnr_free.is_finite(), "{c:?}");
        let want =
            if c.psnr_free > c.psnr_locked { BoundaryMode::Free } else { BoundaryMode::Locked };
        assert_eq!(c.kept, want);
        // The micro-mesh kept is the one that mode builds on its own.
        let alone = run(want);
        assert!(alone.report.boundaries.is_none());
        assert_eq!(alone.micro, auto.micro);
        assert_eq!(alone.report.counts.boundaries_freed, want == BoundaryMode::Free);
        assert!(auto.report.timings.iter().any(|t| t.stage == "boundaries"));
        // A closed input has nothing to choose.
        let params = BuildParams { ratio: 32.0, level: 2, ..Default::default() };
        let closed = construct(sample::noisy_sphere(24, 4), &params, &|_, _, _| {}).unwrap();
        assert!(closed.report.boundaries.is_none());
    }

    #[test]
    fn auto_regularization_keeps_the_better_rendering_of_light_and_full() {
        let input = || sample::noisy_sphere(24, 4);
        let run = |regularization| {
            let params =
                BuildParams { ratio: 32.0, level: 2, regularization, ..Default::default() };
            construct(input(), &params, &|_, _, _| {}).unwrap()
        };
        let auto = run(Some(RegularizationMode::Auto));
        let c = auto.report.regularization.clone().expect("the two bases differ");
        assert_eq!((c.views, c.resolution), (REGULARIZATION_VIEWS, REGULARIZATION_RESOLUTION));
        assert!(c.psnr_light.is_finite() && c.psnr_full.is_finite(), "{c:?}");
        assert_ne!(c.psnr_light, c.psnr_full, "{c:?}");
        assert!(c.shell_light > 0.0 && c.shell_full > 0.0, "{c:?}");
        let want = if c.psnr_full > c.psnr_light && c.shell_full <= c.shell_light {
            RegularizationMode::Full
        } else {
            RegularizationMode::Light
        };
        assert_eq!(c.kept, want);
        assert!(auto.report.timings.iter().any(|t| t.stage == "regularization"));
        // The micro-mesh kept is the one that mode builds on its own, and
        // the other mode builds another one.
        let alone = run(Some(want));
        assert!(alone.report.regularization.is_none());
        assert_eq!(alone.micro, auto.micro);
        let other = if want == RegularizationMode::Full {
            RegularizationMode::Light
        } else {
            RegularizationMode::Full
        };
        assert_ne!(run(Some(other)).micro, auto.micro);
        // The staged method's default is light regularization, without the
        // comparison; the differentiable method's is the comparison.
        let staged = run(None);
        assert!(staged.report.regularization.is_none());
        assert_eq!(staged.micro, run(Some(RegularizationMode::Light)).micro);
        let diff = BuildParams { method: Method::Diff, ..Default::default() };
        assert_eq!(diff.regularization_mode(), RegularizationMode::Auto);
    }

    #[test]
    fn components_are_kept_and_reported() {
        let mut mesh = sample::icosphere(16);
        for k in 0..10 {
            let small = sample::icosphere(1);
            let off = mesh.vertex_count() as u32;
            mesh.positions.extend(
                small.positions.iter().map(|p| *p * 0.02 + Vec3::X * (2.0 + k as f32 * 0.1)),
            );
            mesh.triangles.extend(small.triangles.iter().map(|t| t.map(|i| i + off)));
        }
        let params = BuildParams { ratio: 1e6, level: 1, ..Default::default() };
        let built = construct(mesh, &params, &|_, _, _| {}).unwrap();
        assert_eq!(validate(&built.micro.base).components, 11);
        assert!(built.report.counts.components_restored > 0);
        assert!(!built.report.warnings.is_empty());
    }
}
