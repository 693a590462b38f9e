//! The differentiable construction (Dou et al. 2024, §3–4.1): base offsets
//! `Ō` and micro-displacements `D̄`, reparameterized by `(I + λ₁L)` and
//! `(I + λ₂L^ℓ)`, optimized end to end so that renders of the micro-mesh
//! match renders of the original, with the shell-variance and isotropy
//! regularizers.
//!
//! One iteration: solve `O = A₁⁻¹Ō`, `D = A₂⁻¹D̄`; tessellate
//! `V^ℓ = S(V+O) + (S N) ⊙ D`; render a batch of training views and take
//! the image loss (L2 by default, the paper's L1 on request) against the
//! cached reference renders of the original;
//! backward through the renderer and the tessellation; add the
//! regularizers' gradients; pull back through the two solves; step
//! UniformAdam on `Ō` and `D̄`. At each milestone the level rises by one:
//! directions are recomputed from the offset base (detached), every
//! existing micro-vertex is re-expressed on its new line so that none
//! jumps, new micro-vertices start from their parents' displacement (or,
//! started from the staged bake, from the bake's surface point), the
//! Laplacians are rebuilt (the base one at the offset positions, the
//! micro-mesh one at the new level) and the learning rates decay. The last
//! iterations freeze `Ō` and anneal `D̄`'s rate to 0.
//!
//! Determinism: the view order comes from the seed, and every stage (the
//! renderer's backward, the solves, the tessellation) is deterministic for
//! a given thread count, so a seed and a thread count give bit-identical
//! results.

use crate::losses::{NormalMatch, ShellVariance, SurfaceFit, isotropy_loss};
use crate::optim::OptimizerState;
use crate::optim::{Adam, Optimizer, UniformAdam};
use glam::{DVec3, Vec3};
use serde::{Deserialize, Serialize};
use std::time::{Duration, Instant};
use umesh_bake::{Directions, MicroSurface};
use umesh_core::{
    Camera, EdgeTopology, MicroMesh, MicroTopology, Progress, SplitMix64, TriMesh, camera,
    vertex_normals,
};
use umesh_laplace::{Form, Precision, Reparam, ReparamParams, SolveScratch};
use umesh_lod::micro_face_count;
use umesh_raster::{
    BackwardScratch, Geometry, GeometryGrad, Image, RenderParams, RenderSaved, Renderer, Sh9,
    l1_loss, l2_loss,
};
use umesh_subdiv::{Saved, Tessellation, init_new_displacements, repair_levels_on, resample};

/// How the optimization starts.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Init {
    /// The staged bake's displacements (our improvement over the paper).
    #[default]
    Staged,
    /// Zero displacement on the decimated base (the paper's start).
    Zero,
}

/// The precision of the micro-mesh's reparameterization solves, two per
/// render iteration.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum SolvePrecision {
    /// The factor kept and solved in `f32` (the default): the solves are
    /// bound by reading the factor, and read half as much (BENCHMARKS.md,
    /// session 16); a solve is accurate to about `1e-7` relative, far
    /// below an optimizer step.
    #[default]
    Single,
    /// `f64` throughout.
    Double,
}

impl SolvePrecision {
    fn of_factor(self) -> Precision {
        match self {
            Self::Single => Precision::Single,
            Self::Double => Precision::Double,
        }
    }
}

/// The image term of the loss.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum ImageLoss {
    /// Mean absolute difference (the paper's).
    L1,
    /// Mean squared difference: what PSNR measures (the default, measured
    /// better on nefertiti, ogre and igea, BENCHMARKS.md).
    #[default]
    L2,
}

impl ImageLoss {
    /// The loss of `image` against `reference`, its gradient into `grad`.
    fn eval(self, image: &Image, reference: &Image, grad: &mut Vec<Vec3>) -> f64 {
        match self {
            Self::L1 => l1_loss(image, reference, grad),
            Self::L2 => l2_loss(image, reference, grad),
        }
    }
}

/// Options of [`optimize`]; the defaults are the paper's schedule.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DiffParams {
    /// Iterations in all.
    pub iterations: u32,
    /// Iterations at which the level rises by one (the first `level` are
    /// used), for a run of 1600 iterations; scaled to `iterations`.
    pub milestones: Vec<u32>,
    /// Learning rate of `D̄` at the start.
    pub lr: f64,
    /// `Ō`'s learning rate at the start, as a multiple of `lr` (0 keeps the
    /// base mesh where the staged construction put it).
    pub offsets_lr_scale: f64,
    /// Multiplier of `Ō`'s rate at each milestone.
    pub decay_offsets: f64,
    /// Multiplier of `D̄`'s rate at each milestone.
    pub decay_displacements: f64,
    /// The last iterations, with `Ō` frozen and `D̄`'s rate annealed to 0.
    pub final_iterations: u32,
    /// λ₁ of `(I + λ₁L)` on the base mesh.
    pub lambda_base: f64,
    /// λ₂ of `(I + λ₂L^ℓ)` on the micro-mesh.
    pub lambda_disp: f64,
    /// The image term: the paper's L1, or L2.
    pub loss: ImageLoss,
    /// Weight of the shell-variance loss.
    pub shell_weight: f64,
    /// Weight of the isotropy loss.
    pub iso_weight: f64,
    /// Weight of the surface term in the render iterations
    /// ([`SurfaceFit`], as in the shading fit: the original's vertices on
    /// the micro-surface, here `mean r²` in normalized units, each vertex
    /// matched to its closest point where each level starts; 0: off). It
    /// holds the geometry error that the image term alone lets grow.
    pub surface_weight: f64,
    /// Iterations of the shading fit that runs once the final level is
    /// reached, before the renders ([`NormalMatch`]: every micro-vertex's
    /// normal pulled towards the original's interpolated normal at its
    /// point, anchored to where it starts; 0: off).
    pub shading_iterations: u32,
    /// The shading fit's step (Adam on the displacements), in mean
    /// micro-edge lengths.
    pub shading_lr: f64,
    /// Weight of the shading fit's anchor (`mean |p − p₀|² / e²` against
    /// `mean |n − t|²`).
    pub shading_anchor: f64,
    /// Weight of the shading fit's surface term ([`SurfaceFit`]: the
    /// original's vertices on the micro-surface, `mean r² / e²` against
    /// `mean |n − t|²`; 0: off).
    pub shading_surface: f64,
    /// Training views (a Fibonacci sphere).
    pub views: usize,
    /// Views per iteration.
    pub batch: usize,
    /// Training image size.
    pub train_res: u32,
    /// Seed of the view order.
    pub seed: u64,
    /// Each render iteration clips `∂/∂D̄` at this quantile of its
    /// magnitudes (1: off). UniformAdam divides every step by the largest
    /// `√m̂₂`, which a few rare spikes (the antialiasing's, mostly) set at
    /// over 100× the 99.9th percentile: unclipped, nine displacements in
    /// ten move by less than 1/1,000 of the rate.
    pub clip_quantile: f64,
    /// Further candidates of the held-out selection: the render loop's
    /// change from the shading fit's result with its smooth part (the
    /// change's image under `(I + λ₂L^ℓ)⁻¹`) scaled by each of these
    /// (in `[0, 1)`; 1 is the loop's own result). The smooth part is a
    /// swelling of the surface that moves the outlines more than it helps
    /// the shading. Needs the shading fit and the reparameterization; none
    /// with adaptive levels.
    pub smooth_scales: Vec<f64>,
    /// Start from the staged bake or from zero.
    pub init: Init,
    /// Raise the level at the milestones (off: start at the final level).
    pub progressive: bool,
    /// Reparameterize and use UniformAdam (off: λ = 0 and plain Adam).
    pub reparam: bool,
    /// Held-out views on which the optimized micro-mesh, the staged one and
    /// the shading fit's result are compared at the end, the best one kept
    /// ([`crate::select`]); 0 keeps the optimized one unchecked.
    pub validation_views: usize,
    /// The held-out selection keeps only candidates whose geometry error
    /// (`umesh eval`'s `error_avg`) is at most this many times that of
    /// what the staged method builds with the same options (≥ 1; infinity:
    /// PSNR alone).
    pub max_distance_ratio: f64,
    /// Narrow each result's bounds, base vertex by base vertex, to within
    /// the staged bake's ([`MicroMesh::narrow_to_shell_of`]; started from
    /// the staged bake with the base mesh in place): the shell is never
    /// thicker than the staged build's.
    pub within_staged_shell: bool,
    /// The precision of the micro-mesh's solves (the base mesh's, which
    /// is small, are always `f64`).
    pub solve_precision: SolvePrecision,
}

impl Default for DiffParams {
    /// Chosen by measurement on nefertiti, ogre and igea (BENCHMARKS.md),
    /// not the paper's schedule: from the staged bake, the shading fit,
    /// then the paper's 1600 iterations but all at the final level, with
    /// 192 views, the L2 image loss, the surface term and the rate annealed
    /// over the last seven eighths (nefertiti +0.62 dB over the staged
    /// build in session 10; the paper's progressive schedule ended 0.2 dB
    /// lower). The paper's schedule is `progressive: true`,
    /// `final_iterations: 200`, `views: 48`, `lr: 2e-3`, `loss:
    /// ImageLoss::L1`, `shading_iterations: 0`, `surface_weight: 0`,
    /// `clip_quantile: 1`.
    fn default() -> Self {
        Self {
            // The paper's. 800 against 400 (BENCHMARKS.md, session 11):
            // +0.01 / +0.03 / +0.08 dB on nefertiti / ogre / igea; with
            // the outline's gradients (session 22) and the surface term
            // (session 23) more iterations pay again: 1600 against 800,
            // ogre +0.16 dB.
            iterations: 1600,
            milestones: vec![50, 150, 400, 800],
            // Measured on nefertiti (BENCHMARKS.md): from the staged bake,
            // moving the base costs more than it gains (the isotropy loss
            // slides the micro-surface with it). With the gradient clipped
            // the steps are about 100× larger than unclipped at the same
            // rate: 3e-6 against 1e-5 (session 14); unclipped, 1e-4. With
            // the long cosine anneal (session 23) 9e-6: 6e-6 and 1.2e-5
            // gave ogre 0.06 and 0.24 dB less (800 iterations, before the
            // surface term).
            lr: 9e-6,
            offsets_lr_scale: 0.0,
            decay_offsets: 0.8,
            decay_displacements: 0.95,
            // Session 23 (BENCHMARKS.md): the rate annealed along a cosine
            // over the last seven eighths from 3× the old constant one,
            // whose anneal took the last eighth.
            final_iterations: Self::default_final_iterations(1600, false),
            lambda_base: 10.0,
            // Swept on nefertiti before the shading fit's surface term
            // (BENCHMARKS.md, session 10): 0.3 / 1 / 3 / 10 / 30 gave
            // 44.94 / 45.06 / 45.03 / 44.98 / 44.73 dB.
            lambda_disp: 1.0,
            // PSNR is a mean squared difference: L2 let the render loop
            // help on all three meshes where L1 cost igea and ogre.
            loss: ImageLoss::L2,
            shell_weight: 10.0,
            iso_weight: 100.0,
            // Session 23 (BENCHMARKS.md): without it ogre's optimized
            // micro-mesh lay 1.46× as far from the input as the staged
            // build (the selection kept a damped one at 1.18×), with 300
            // 1.07× and 0.03 dB more; 1000 held it at 0.75× for 0.13 dB.
            surface_weight: 300.0,
            shading_iterations: 200,
            shading_lr: 3e-3,
            shading_anchor: 3.0,
            // Measured on nefertiti (BENCHMARKS.md): 0.5 / 1 / 2 / 10 gave
            // 44.93 / 45.14 / 44.99 / the staged bake, from the fit alone.
            shading_surface: 1.0,
            views: 192,
            batch: 4,
            // The evaluation's resolution: 256² gave 0.4–0.5 dB less.
            train_res: 512,
            seed: 0,
            // Session 14 (BENCHMARKS.md): clipped, the loop raises the
            // interior's PSNR by up to 3 dB (igea), and with the smooth
            // part of its change scaled down the outlines keep their place.
            clip_quantile: 0.99,
            smooth_scales: vec![0.5, 0.375, 0.25, 0.125, 0.0],
            init: Init::Staged,
            progressive: false,
            reparam: true,
            // 16 views measure a difference of means to about ±0.15 dB
            // (per-view differences scatter by 0.5–0.6 dB on nefertiti).
            validation_views: 48,
            max_distance_ratio: 1.2,
            // Measured (BENCHMARKS.md, session 11): the shells become
            // thinner than the staged build's for 0.01–0.03 dB.
            within_staged_shell: true,
            // Session 16 (BENCHMARKS.md): 0.67–0.69× the solve time.
            solve_precision: SolvePrecision::Single,
        }
    }
}

/// What can stop the optimization.
#[derive(Debug, thiserror::Error, PartialEq)]
#[non_exhaustive]
pub enum DiffError {
    /// An option is out of range.
    #[error("optimizer option {name} = {value} is out of range ({expected})")]
    Parameter {
        /// The option.
        name: &'static str,
        /// Its value.
        value: f64,
        /// What is allowed.
        expected: &'static str,
    },
    /// A loss term became NaN or infinite.
    #[error("the {term} loss is not finite at iteration {iteration}")]
    NonFinite {
        /// The iteration.
        iteration: u32,
        /// The term (`image`, `shell`, `iso`, or `gradient`).
        term: &'static str,
    },
    /// A Laplacian could not be factorized.
    #[error("reparameterization at iteration {iteration}: {source}")]
    Reparam {
        /// The iteration.
        iteration: u32,
        /// The solver's error.
        source: umesh_laplace::Error,
    },
    /// The level assignment was refused.
    #[error("levels: {0}")]
    Levels(#[from] umesh_core::LevelError),
    /// A checkpoint does not belong to this run.
    #[error("the checkpoint does not belong to this run: {0}")]
    Resume(String),
    /// Saving a checkpoint failed.
    #[error("saving the checkpoint of iteration {iteration}: {message}")]
    Checkpoint {
        /// The iteration.
        iteration: u32,
        /// What went wrong.
        message: String,
    },
}

impl DiffParams {
    /// The default [`DiffParams::final_iterations`] of a run of
    /// `iterations`: seven eighths of it at the final level, the paper's
    /// last eighth with its progressive schedule, whose last level starts
    /// at half the run.
    #[must_use]
    pub const fn default_final_iterations(iterations: u32, progressive: bool) -> u32 {
        // 7/8 of the run, rounded down, without overflow.
        if progressive { iterations / 8 } else { iterations / 8 * 7 + iterations % 8 * 7 / 8 }
    }

    /// Checks every option.
    ///
    /// # Errors
    /// The first option out of range.
    pub fn validate(&self) -> Result<(), DiffError> {
        let bad = |name, value: f64, expected| Err(DiffError::Parameter { name, value, expected });
        if self.iterations == 0 || self.iterations > 1_000_000 {
            return bad("iterations", f64::from(self.iterations), "1..=1000000");
        }
        if !(self.lr > 0.0 && self.lr.is_finite()) {
            return bad("lr", self.lr, "a finite number > 0");
        }
        for (name, v) in [
            ("decay_offsets", self.decay_offsets),
            ("decay_displacements", self.decay_displacements),
        ] {
            if !(v > 0.0 && v <= 1.0) {
                return bad(name, v, "(0, 1]");
            }
        }
        for (name, v) in [
            ("lambda_base", self.lambda_base),
            ("lambda_disp", self.lambda_disp),
            ("shell_weight", self.shell_weight),
            ("iso_weight", self.iso_weight),
            ("surface_weight", self.surface_weight),
            ("shading_lr", self.shading_lr),
            ("shading_anchor", self.shading_anchor),
            ("shading_surface", self.shading_surface),
            ("offsets_lr_scale", self.offsets_lr_scale),
        ] {
            if !(v >= 0.0 && v.is_finite()) {
                return bad(name, v, "a finite number ≥ 0");
            }
        }
        if !(self.clip_quantile > 0.0 && self.clip_quantile <= 1.0) {
            return bad("clip_quantile", self.clip_quantile, "(0, 1]");
        }
        if let Some(&v) = self.smooth_scales.iter().find(|v| !(0.0..1.0).contains(*v)) {
            return bad("smooth_scales", v, "each in [0, 1)");
        }
        if self.max_distance_ratio.is_nan() || self.max_distance_ratio < 1.0 {
            return bad("max_distance_ratio", self.max_distance_ratio, "at least 1");
        }
        if self.validation_views > 4096 {
            return bad("validation_views", self.validation_views as f64, "0..=4096");
        }
        if self.views == 0 || self.views > 4096 {
            return bad("views", self.views as f64, "1..=4096");
        }
        if self.batch == 0 || self.batch > self.views {
            return bad("batch", self.batch as f64, "1..=views");
        }
        if !(16..=4096).contains(&self.train_res) {
            return bad("train_res", f64::from(self.train_res), "16..=4096");
        }
        if self.final_iterations >= self.iterations {
            return bad("final_iterations", f64::from(self.final_iterations), "< iterations");
        }
        // Progressive: the final tuning (and with adaptive levels its last
        // decision) starts after the last level is reached.
        if self.progressive
            && let Some(&last) = scaled_milestones(&self.milestones, self.iterations).last()
            && self.iterations - self.final_iterations <= last
        {
            return bad(
                "final_iterations",
                f64::from(self.final_iterations),
                "fewer than the iterations after the last milestone with --progressive",
            );
        }
        if self.milestones.windows(2).any(|w| w[0] >= w[1]) {
            return bad("milestones", 0.0, "strictly ascending");
        }
        Ok(())
    }
}

/// One point of the loss curves.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CurvePoint {
    /// Iteration.
    pub iteration: u32,
    /// Level of the tessellation.
    pub level: u8,
    /// Mean image loss over the batch ([`DiffParams::loss`]).
    pub image: f64,
    /// Shell-variance loss (unweighted).
    pub shell: f64,
    /// Isotropy loss (unweighted).
    pub iso: f64,
    /// Surface term (unweighted; 0 with [`DiffParams::surface_weight`] 0).
    pub surface: f64,
    /// Learning rate of `Ō` (0 when frozen).
    pub lr_offsets: f64,
    /// Learning rate of `D̄`.
    pub lr_displacements: f64,
}

/// Wall time per stage of the optimization, in seconds.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct DiffTimings {
    /// Reference renders of the original.
    pub reference: f64,
    /// Tessellation forward and backward.
    pub tessellation: f64,
    /// Renderer forward passes (and the image loss).
    pub render_forward: f64,
    /// Renderer backward passes.
    pub render_backward: f64,
    /// The solves of the reparameterization.
    pub solves: f64,
    /// Factorizations at the milestones (and subdivision).
    pub refactorizations: f64,
    /// Regularizers (the surface term included) and optimizer steps.
    pub optimizer: f64,
    /// The shading fit.
    pub shading: f64,
    /// Fitting the bounds, quantizing and casting every candidate of the
    /// held-out selection (the optimized one, the damped ones, the shading
    /// fit's result).
    pub finish: f64,
    /// Seconds per iteration at each level (mean).
    pub per_iteration: Vec<(u8, f64)>,
}

/// The result of [`optimize`].
#[derive(Clone, Debug)]
pub struct DiffOutcome {
    /// The fitted, quantized micro-mesh (normalized units).
    pub micro: MicroMesh,
    /// Loss curves, one point per iteration.
    pub curve: Vec<CurvePoint>,
    /// Stage times.
    pub timings: DiffTimings,
    /// The level-of-detail decisions, in order (empty without LOD).
    pub lod: Vec<LodStep>,
    /// The shading fit (`None` when off).
    pub shading: Option<ShadingFit>,
    /// The micro-mesh right after the shading fit, finished as `micro` is
    /// (`None` when off): a candidate of the held-out selection.
    pub shaded: Option<MicroMesh>,
    /// The candidates of [`DiffParams::smooth_scales`], each with its
    /// scale, finished as `micro` is (empty without them).
    pub damped: Vec<(f64, MicroMesh)>,
}

/// Adaptive levels of detail in the loop (the paper's strategy (i)): at
/// each milestone, before the level rises, every face still subdividing is
/// measured between its level and the one below; a face whose gain is
/// below the threshold goes back to the level below and stops there. Once
/// more when the final tuning starts (then, with a budget, the threshold
/// is the one that lands the count nearest to it).
#[derive(Clone, Copy)]
pub struct Lod<'a> {
    /// The criterion.
    pub criterion: &'a dyn umesh_lod::Criterion,
    /// How its gains are measured.
    pub gain: umesh_lod::Gain,
    /// The threshold `τ` at the milestones.
    pub threshold: f32,
    /// A micro-face budget for the last decision.
    pub micro_faces: Option<usize>,
    /// The levels to start from when the run starts at the final level
    /// (`None`: every face at it).
    pub levels: Option<&'a [u8]>,
}

/// One level-of-detail decision of the loop.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LodStep {
    /// The iteration it was taken before.
    pub iteration: u32,
    /// The level of the faces measured.
    pub level: u8,
    /// Faces measured (those still subdividing).
    pub measured: usize,
    /// Faces that went back one level and stopped.
    pub stopped: usize,
    /// The threshold applied (`None`: −∞, no face stopped by it).
    pub threshold: Option<f32>,
    /// Micro-faces after the decision (and the level rise, at a milestone).
    pub micro_faces: usize,
}

/// The state of a run at the start of an iteration: a run resumed from it
/// (same inputs, options and thread count) ends with the same micro-mesh
/// as one that never stopped.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Checkpoint {
    /// Format version ([`Checkpoint::VERSION`]).
    pub version: u32,
    /// The run's options and target level (a resume must use the same).
    pub options: String,
    /// Base vertices of the run (a resume must have the same base).
    pub base_vertices: usize,
    /// A digest of the run's start (base mesh, staged micro-mesh and
    /// displacements, parts; [`Start::digest`]): the staged options that
    /// shape it (ratio, bound, directions, boundaries, regularization) and
    /// the input are not in `options`, and a resume must start from the
    /// same micro-mesh. (Defaulted so that an older checkpoint reads, and
    /// is refused by its version.)
    #[serde(default)]
    pub start: String,
    /// The iteration to run next.
    pub iteration: u32,
    /// The current level.
    pub level: u8,
    /// `Ō`, flat.
    pub o_bar: Vec<f64>,
    /// `D̄`.
    pub d_bar: Vec<f64>,
    /// `Ō`'s optimizer.
    pub optimizer_offsets: OptimizerState,
    /// `D̄`'s optimizer.
    pub optimizer_displacements: OptimizerState,
    /// Learning rates (after milestone decays).
    pub lr_offsets: f64,
    /// Learning rate of `D̄`.
    pub lr_displacements: f64,
    /// The view order's generator state, permutation and position.
    pub view_rng: u64,
    /// The current permutation of the views.
    pub view_order: Vec<usize>,
    /// The next entry of the permutation.
    pub view_next: usize,
    /// The current directions.
    pub directions: Vec<[f32; 3]>,
    /// The base positions and displacements the current level's Laplacians
    /// were built from.
    pub level_positions: Vec<[f32; 3]>,
    /// See `level_positions`.
    pub level_d: Vec<f64>,
    /// The last evaluation's base offsets (a milestone re-expresses them).
    pub offsets: Vec<[f64; 3]>,
    /// The last evaluation's base positions.
    pub positions: Vec<[f32; 3]>,
    /// The last evaluation's displacements.
    pub d: Vec<f64>,
    /// The loss curves so far.
    pub curve: Vec<CurvePoint>,
    /// Per-face levels (adaptive levels of detail; empty: uniform `level`).
    pub levels: Vec<u8>,
    /// Faces that stopped subdividing.
    pub stopped: Vec<bool>,
    /// Level-of-detail decisions so far.
    pub lod: Vec<LodStep>,
    /// The shading fit, once it has run.
    #[serde(default)]
    pub shading: Option<ShadingFit>,
    /// Whether the current level still starts from the staged bake's
    /// micro-vertices on the input (no milestone or level change since).
    #[serde(default)]
    pub anchor_on_input: bool,
    /// The base positions right after the shading fit, once it has run
    /// (with adaptive levels: never): with `shaded_d`, the shading fit's
    /// candidate, finished at the end.
    #[serde(default)]
    pub shaded_positions: Option<Vec<[f32; 3]>>,
    /// The displacements right after the shading fit, once it has run
    /// (what [`DiffParams::smooth_scales`] measure the loop's change from).
    #[serde(default)]
    pub shaded_d: Option<Vec<f64>>,
}

impl Checkpoint {
    /// The format written by this version.
    pub const VERSION: u32 = 6;
}

/// Where a run's checkpoints go: `Err` stops the run with its message.
pub type SaveCheckpoint<'a> = &'a dyn Fn(&Checkpoint) -> Result<(), String>;

/// Checkpoints of [`optimize_with`].
#[derive(Default)]
pub struct Hooks<'a> {
    /// Every this many iterations (0: never), `save` gets the state at the
    /// start of that iteration.
    pub checkpoint_every: u32,
    /// Where checkpoints go (a failure stops the run with its message).
    pub save: Option<SaveCheckpoint<'a>>,
    /// Continue from this state instead of the start.
    pub resume: Option<&'a Checkpoint>,
}

/// Search bound (in mean base edge lengths) when the staged micro-mesh is
/// recast onto the optimizer's lines: its surface is within a fraction of
/// that of every line.
const STAGED_BOUND: f32 = 0.5;

/// A start for [`optimize`]: the base mesh, and where displacements begin.
pub struct Start<'a> {
    /// The (normalized) base mesh.
    pub base: &'a TriMesh,
    /// A micro-mesh on `base` whose positions give the starting
    /// displacements (the staged bake), or `None` for zero.
    pub staged: Option<&'a MicroMesh>,
    /// How directions are computed: at the start without a staged
    /// micro-mesh (with one, its directions are kept, so that no
    /// micro-vertex moves), and at every milestone from the offset base.
    pub directions: Directions,
    /// The input part of every base face (`umesh_bake::Staged::parts`):
    /// re-expressing a micro-mesh casts each part onto itself, as the
    /// staged bake does. `None`: one part.
    pub parts: Option<&'a [u32]>,
    /// The staged bake's displacements on the lines of its own directions
    /// (`umesh_bake::Staged::displacements`): used as they are, they are
    /// exactly on the input's surface. Without them the staged micro-mesh
    /// is cast onto.
    pub displacements: Option<&'a [f32]>,
    /// Adaptive levels of detail (`None`: every face reaches the level).
    pub lod: Option<Lod<'a>>,
    /// The part of every face of the original, in the ids of `parts`
    /// (`umesh_bake::Staged::input_parts`), for carrying the original's
    /// detail into the result; `None`: one part.
    pub input_parts: Option<&'a [u32]>,
    /// Pull each finished micro-mesh onto the original's vertices it misses
    /// most (sharp creases, narrow ridges), as the staged build does
    /// (`umesh_bake::snap_outliers_of`).
    pub snap_outliers: bool,
}

impl Start<'_> {
    /// A digest (64-bit FNV-1a) of what the run starts from: the base
    /// mesh, the staged micro-mesh's directions, bounds and values, its
    /// displacements and the parts. Two starts with the same digest start
    /// the same run.
    #[must_use]
    pub fn digest(&self) -> u64 {
        let mut h = Fnv(0xcbf2_9ce4_8422_2325);
        h.vec3s(&self.base.positions);
        h.words(self.base.triangles.len(), self.base.triangles.iter().flatten().copied());
        if let Some(m) = self.staged {
            h.vec3s(&m.directions);
            for v in [&m.bias, &m.scale, &m.values] {
                h.floats(v);
            }
        }
        if let Some(d) = self.displacements {
            h.floats(d);
        }
        if let Some(p) = self.parts {
            h.words(p.len(), p.iter().copied());
        }
        h.0
    }
}

/// 64-bit FNV-1a over little-endian words (stable across builds, unlike
/// `std`'s hasher). Every sequence is preceded by its length (the
/// triangles' by their count).
struct Fnv(u64);

impl Fnv {
    fn word(&mut self, w: u32) {
        for b in w.to_le_bytes() {
            self.0 = (self.0 ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3);
        }
    }

    fn words(&mut self, len: usize, words: impl Iterator<Item = u32>) {
        self.word(len as u32);
        words.for_each(|w| self.word(w));
    }

    fn floats(&mut self, v: &[f32]) {
        self.words(v.len(), v.iter().map(|x| x.to_bits()));
    }

    /// As [`Fnv::floats`] of the coordinates, flat.
    fn vec3s(&mut self, v: &[Vec3]) {
        self.words(3 * v.len(), v.iter().flat_map(|p| p.to_array()).map(f32::to_bits));
    }
}

/// Renders `mesh` from every camera (one renderer, one saved state, the
/// normals computed once), each image kept in half precision.
fn render_views(
    mesh: &TriMesh,
    cameras: &[Camera],
    sh: &Sh9,
    params: &RenderParams,
) -> Vec<HalfImage> {
    let renderer = Renderer::new(mesh);
    let mut geometry = Geometry::default();
    renderer.prepare(&mesh.positions, &mut geometry);
    let mut saved = RenderSaved::default();
    let mut img = Image::default();
    cameras
        .iter()
        .map(|cam| {
            renderer.forward_prepared(&geometry, cam, sh, params, &mut saved, &mut img);
            HalfImage::of(&img)
        })
        .collect()
}

/// A reference render in half precision: half the memory of `f32` (the
/// 192 references of igea at 512² took 600 MB), for a relative error of
/// 2⁻¹¹, which is some 30 dB below the differences the loss sees.
#[derive(Clone, Debug)]
struct HalfImage {
    width: u32,
    height: u32,
    /// RGB, row-major.
    data: Vec<half::f16>,
}

impl HalfImage {
    fn of(img: &Image) -> Self {
        use half::slice::HalfFloatSliceExt;
        let flat: &[f32] = bytemuck::cast_slice(&img.data);
        let mut data = vec![half::f16::ZERO; flat.len()];
        data.convert_from_f32_slice(flat);
        Self { width: img.width, height: img.height, data }
    }

    /// Back to `f32` into `out` (its buffer reused).
    fn expand_into(&self, out: &mut Image) {
        use half::slice::HalfFloatSliceExt;
        out.width = self.width;
        out.height = self.height;
        out.data.resize(self.data.len() / 3, Vec3::ZERO);
        self.data.convert_to_f32_slice(bytemuck::cast_slice_mut(&mut out.data));
    }
}

/// Directions of `mesh`'s vertices of the kind `kind`.
fn directions_of(mesh: &TriMesh, kind: Directions) -> Vec<Vec3> {
    match kind {
        Directions::MaxVisibility => umesh_bake::max_visibility_directions(mesh),
        Directions::Normals => vertex_normals(mesh),
    }
}

/// Views in a seeded order: a fresh permutation per pass over the set.
struct ViewOrder {
    rng: SplitMix64,
    order: Vec<usize>,
    next: usize,
}

impl ViewOrder {
    fn new(count: usize, seed: u64) -> Self {
        Self { rng: SplitMix64::new(seed), order: (0..count).collect(), next: count }
    }

    fn take(&mut self) -> usize {
        if self.next == self.order.len() {
            for i in (1..self.order.len()).rev() {
                let j = self.rng.below(i + 1);
                self.order.swap(i, j);
            }
            self.next = 0;
        }
        self.next += 1;
        self.order[self.next - 1]
    }
}

/// The state of one level: tessellation, its Laplacian, renderer and sets.
struct Level {
    level: u8,
    tess: Tessellation,
    renderer: Renderer,
    shell: ShellVariance,
    reparam: Option<Reparam>,
    /// The render iterations' surface term, matched on the level's start.
    surface: Option<SurfaceFit>,
}

/// The original's vertices and their area-weighted normals, for the render
/// iterations' surface term.
struct SurfacePoints<'a> {
    original: &'a TriMesh,
    normals: Vec<Vec3>,
}

/// The original's shading, for [`NormalMatch`] targets: the original, its
/// surface and its area-weighted vertex normals.
struct ShadingSource<'a> {
    original: &'a TriMesh,
    surface: umesh_query::Surface,
    normals: Vec<Vec3>,
}

impl<'a> ShadingSource<'a> {
    fn new(original: &'a TriMesh) -> Self {
        Self {
            original,
            surface: umesh_query::Surface::new(original),
            normals: vertex_normals(original),
        }
    }

    /// The original's shading normal at the point of its surface closest to
    /// each of `points` (zero where there is none).
    fn targets(&self, points: &[Vec3]) -> Vec<Vec3> {
        use rayon::prelude::*;
        points
            .par_iter()
            .with_min_len(1024)
            .map_init(umesh_query::Scratch::default, |scratch, &p| {
                let Some(hit) = self.surface.closest_point(p, scratch) else {
                    return Vec3::ZERO;
                };
                let t = self.original.triangles[hit.face as usize];
                let [a, b, c] = t.map(|i| self.original.positions[i as usize]);
                let w = barycentric(hit.point, a, b, c);
                let n = self.normals[t[0] as usize] * w[0]
                    + self.normals[t[1] as usize] * w[1]
                    + self.normals[t[2] as usize] * w[2];
                n.normalize_or_zero()
            })
            .collect()
    }
}

/// What the shading fit did.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ShadingFit {
    /// Iteration of the run it ran before.
    pub iteration: u32,
    /// Steps taken.
    pub steps: u32,
    /// Micro-vertices with a target (the others' target was more than 60°
    /// off their own normal: another side's, at a thin part or a fold).
    pub targets: usize,
    /// `mean |n − t|²` before and after.
    pub loss_before: f64,
    /// After.
    pub loss_after: f64,
    /// Mean distance a micro-vertex moved, in mean micro-edge lengths.
    pub moved: f64,
    /// The original's vertices matched to the micro-surface by the surface
    /// term (0 without it).
    #[serde(default)]
    pub surface_points: usize,
    /// The surface term `weight · mean r² / e²` before and after.
    #[serde(default)]
    pub surface_before: f64,
    /// After.
    #[serde(default)]
    pub surface_after: f64,
}

/// The shading fit: `params.shading_iterations` Adam steps on the
/// displacements `d` of `lvl` (in place) minimizing `mean |n − t|²` plus the
/// anchor ([`NormalMatch`]), the targets taken where the micro-vertices are
/// now. Deterministic for a thread count.
#[allow(clippy::too_many_arguments)]
fn fit_shading(
    lvl: &Level,
    positions: &[Vec3],
    directions: &[Vec3],
    d: &mut [f64],
    source: &ShadingSource,
    params: &DiffParams,
    w: &mut Work,
    iteration: u32,
) -> Result<ShadingFit, DiffError> {
    let n = lvl.tess.vertex_count();
    let d32: Vec<f32> = to_f32(d);
    let mut start = vec![Vec3::ZERO; n];
    lvl.tess.forward(positions, directions, &d32, &mut w.saved, &mut start);
    let micro = TriMesh::new(start, lvl.tess.triangles().to_vec());
    let mut targets = source.targets(&micro.positions);
    for (t, own) in targets.iter_mut().zip(vertex_normals(&micro)) {
        if t.dot(own) < 0.5 {
            *t = Vec3::ZERO;
        }
    }
    let with_target = targets.iter().filter(|t| **t != Vec3::ZERO).count();
    let nm = NormalMatch::anchored(
        &micro.triangles,
        targets,
        micro.positions.clone(),
        params.shading_anchor as f32,
    );
    let unit = f64::from(nm.unit());
    let surface = (params.shading_surface > 0.0).then(|| {
        SurfaceFit::new(
            &micro,
            &source.original.positions,
            &source.normals,
            params.shading_surface as f32,
            unit as f32,
        )
    });
    let mut opt = Adam::new(n, params.shading_lr * unit);
    let mut fit = ShadingFit {
        iteration,
        targets: with_target,
        surface_points: surface.as_ref().map_or(0, SurfaceFit::len),
        ..ShadingFit::default()
    };
    let nb = positions.len();
    w.micro_pos.resize(n, Vec3::ZERO);
    for step in 0..=params.shading_iterations {
        w.d32.clear();
        w.d32.extend(d.iter().map(|&x| x as f32));
        lvl.tess.forward(positions, directions, &w.d32, &mut w.saved, &mut w.micro_pos);
        w.g_micro.clear();
        w.g_micro.resize(n, Vec3::ZERO);
        let loss = nm.loss_and_grad(&w.micro_pos, 1.0, &mut w.g_micro);
        let on_surface =
            surface.as_ref().map_or(0.0, |s| s.loss_and_grad(&w.micro_pos, 1.0, &mut w.g_micro));
        if !(loss.total() + on_surface).is_finite() {
            return Err(DiffError::NonFinite { iteration, term: "shading" });
        }
        if step == 0 {
            fit.loss_before = loss.normal;
            fit.surface_before = on_surface;
        }
        if step == params.shading_iterations {
            fit.loss_after = loss.normal;
            fit.surface_after = on_surface;
            break;
        }
        w.g_d.resize(n, 0.0);
        w.g_offsets.resize(nb, Vec3::ZERO);
        lvl.tess.backward(&w.saved, &w.g_micro, &mut w.g_offsets, &mut w.g_d);
        w.g_d64.clear();
        w.g_d64.extend(w.g_d.iter().map(|&x| f64::from(x)));
        if w.g_d64.iter().any(|g| !g.is_finite()) {
            return Err(DiffError::NonFinite { iteration, term: "shading gradient" });
        }
        opt.step(d, &w.g_d64);
        fit.steps += 1;
    }
    fit.moved = w
        .micro_pos
        .iter()
        .zip(&micro.positions)
        .map(|(a, b)| f64::from(a.distance(*b)))
        .sum::<f64>()
        / n.max(1) as f64
        / unit;
    Ok(fit)
}

/// Barycentric weights of `p` (on the triangle's plane) in `a b c`, clamped
/// to the triangle; the first corner's for a degenerate one.
pub(crate) fn barycentric(p: Vec3, a: Vec3, b: Vec3, c: Vec3) -> [f32; 3] {
    let (e1, e2, d) = (b - a, c - a, p - a);
    let (d11, d12, d22) = (e1.dot(e1), e1.dot(e2), e2.dot(e2));
    let (d1, d2) = (d.dot(e1), d.dot(e2));
    let den = d11 * d22 - d12 * d12;
    if den.abs() <= f32::MIN_POSITIVE {
        return [1.0, 0.0, 0.0];
    }
    let v = ((d22 * d1 - d12 * d2) / den).clamp(0.0, 1.0);
    let w = ((d11 * d2 - d12 * d1) / den).clamp(0.0, 1.0 - v);
    [1.0 - v - w, v, w]
}

/// What the objective needs besides the parameters and the level.
struct Objective<'a> {
    v_base: &'a [Vec3],
    triangles: &'a [[u32; 3]],
    cameras: &'a [Camera],
    references: &'a [HalfImage],
    sh: &'a Sh9,
    render: &'a RenderParams,
    loss: ImageLoss,
    shell_weight: f64,
    iso_weight: f64,
    surface_weight: f64,
}

/// The objective's buffers, reused across iterations; after
/// [`Objective::evaluate`], the state and gradients of that evaluation.
#[derive(Default)]
struct Work {
    /// `O = A₁⁻¹ Ō`, flat and per vertex.
    o_flat: Vec<f64>,
    offsets: Vec<DVec3>,
    /// `D = A₂⁻¹ D̄`, and as `f32`.
    d: Vec<f64>,
    d32: Vec<f32>,
    /// `V + O`.
    positions: Vec<Vec3>,
    micro_pos: Vec<Vec3>,
    saved: Saved,
    /// The micro-mesh's positions and normals, shared by the batch's views.
    geometry: Geometry,
    /// The batch's gradients before they reach the positions.
    sums: GeometryGrad,
    rsaved: RenderSaved,
    scratch: BackwardScratch,
    img: Image,
    /// The batch view's reference, expanded to `f32`.
    reference: Image,
    d_img: Vec<Vec3>,
    g_micro: Vec<Vec3>,
    g_offsets: Vec<Vec3>,
    g_d: Vec<f32>,
    g_o64: Vec<f64>,
    g_d64: Vec<f64>,
    /// The gradients with respect to `Ō` and `D̄`.
    g_obar: Vec<f64>,
    g_dbar: Vec<f64>,
    solve_scratch: SolveScratch,
    /// The clipping quantile's buffers.
    magnitudes: Magnitudes,
}

/// The loss terms of one evaluation, unweighted (the gradients carry the
/// weights).
struct Terms {
    image: f64,
    shell: f64,
    iso: f64,
    surface: f64,
}

impl Objective<'_> {
    /// The loss at `(Ō, D̄)` over the views `batch` (the mean image loss plus the
    /// weighted regularizers) and its gradient with respect to `Ō` and `D̄`
    /// into `w.g_obar` and `w.g_dbar`: solves, tessellation, renders and
    /// their backward, the tessellation's backward, the regularizers, and
    /// the pull-back through the solves (`A` is symmetric).
    #[allow(clippy::too_many_arguments)]
    fn evaluate(
        &self,
        lvl: &Level,
        reparam_base: Option<&Reparam>,
        directions: &[Vec3],
        (o_bar, d_bar): (&[f64], &[f64]),
        batch: &[usize],
        w: &mut Work,
        timings: &mut DiffTimings,
        it: u32,
    ) -> Result<Terms, DiffError> {
        let nb = self.v_base.len();
        // Solves: O = A₁⁻¹ Ō, D = A₂⁻¹ D̄.
        let t = Instant::now();
        solve_into(reparam_base, o_bar, 3, &mut w.o_flat, &mut w.solve_scratch, it)?;
        w.offsets.clear();
        w.offsets.extend(w.o_flat.chunks_exact(3).map(|c| DVec3::new(c[0], c[1], c[2])));
        solve_into(lvl.reparam.as_ref(), d_bar, 1, &mut w.d, &mut w.solve_scratch, it)?;
        timings.solves += t.elapsed().as_secs_f64();

        // Tessellate.
        let t = Instant::now();
        w.positions.clear();
        w.positions.extend(self.v_base.iter().zip(&w.offsets).map(|(v, o)| *v + o.as_vec3()));
        w.d32.clear();
        w.d32.extend(w.d.iter().map(|&x| x as f32));
        let n = lvl.tess.vertex_count();
        w.micro_pos.resize(n, Vec3::ZERO);
        lvl.tess.forward(&w.positions, directions, &w.d32, &mut w.saved, &mut w.micro_pos);
        timings.tessellation += t.elapsed().as_secs_f64();

        // Render the batch: the image loss and its gradient with respect to
        // V^ℓ. The views share the vertex normals, and their gradients go
        // through the normals once, after the last view.
        let t = Instant::now();
        lvl.renderer.prepare(&w.micro_pos, &mut w.geometry);
        w.sums.clear(&w.geometry);
        timings.render_forward += t.elapsed().as_secs_f64();
        // The backward's only failure is a mismatched state, which this
        // loop cannot produce; treat it as a non-finite gradient.
        let mismatch = |_| DiffError::NonFinite { iteration: it, term: "gradient" };
        let mut image = 0.0;
        for &v in batch {
            let t = Instant::now();
            let cam = &self.cameras[v];
            self.references[v].expand_into(&mut w.reference);
            lvl.renderer.forward_prepared(
                &w.geometry,
                cam,
                self.sh,
                self.render,
                &mut w.rsaved,
                &mut w.img,
            );
            image += self.loss.eval(&w.img, &w.reference, &mut w.d_img);
            timings.render_forward += t.elapsed().as_secs_f64();
            let t = Instant::now();
            lvl.renderer
                .backward_prepared(&w.rsaved, &w.geometry, &w.d_img, &mut w.scratch, &mut w.sums)
                .map_err(mismatch)?;
            timings.render_backward += t.elapsed().as_secs_f64();
        }
        let t = Instant::now();
        w.g_micro.resize(n, Vec3::ZERO);
        lvl.renderer
            .geometry_backward(&w.geometry, &w.sums, &mut w.scratch, &mut w.g_micro)
            .map_err(mismatch)?;
        timings.render_backward += t.elapsed().as_secs_f64();
        let inv_batch = 1.0 / batch.len().max(1) as f32;
        for g in &mut w.g_micro {
            *g *= inv_batch;
        }
        image /= batch.len().max(1) as f64;
        let t = Instant::now();
        let surface = lvl
            .surface
            .as_ref()
            .map_or(0.0, |s| s.loss_and_grad(&w.micro_pos, self.surface_weight, &mut w.g_micro));
        timings.optimizer += t.elapsed().as_secs_f64();

        // Backward through the tessellation, then the regularizers.
        let t = Instant::now();
        w.g_d.resize(n, 0.0);
        w.g_offsets.resize(nb, Vec3::ZERO);
        lvl.tess.backward(&w.saved, &w.g_micro, &mut w.g_offsets, &mut w.g_d);
        timings.tessellation += t.elapsed().as_secs_f64();
        let t = Instant::now();
        let shell = lvl.shell.loss_and_grad(&w.d32, self.shell_weight, &mut w.g_d);
        let iso = isotropy_loss(&w.positions, self.triangles, self.iso_weight, &mut w.g_offsets);
        for (term, x) in [("image", image), ("shell", shell), ("iso", iso), ("surface", surface)] {
            if !x.is_finite() {
                return Err(DiffError::NonFinite { iteration: it, term });
            }
        }
        w.g_o64.clear();
        w.g_o64.extend(w.g_offsets.iter().flat_map(|v| v.as_dvec3().to_array()));
        w.g_d64.clear();
        w.g_d64.extend(w.g_d.iter().map(|&x| f64::from(x)));
        if w.g_o64.iter().chain(&w.g_d64).any(|g| !g.is_finite()) {
            return Err(DiffError::NonFinite { iteration: it, term: "gradient" });
        }
        timings.optimizer += t.elapsed().as_secs_f64();

        // Pull back through the solves (A symmetric).
        let t = Instant::now();
        solve_into(reparam_base, &w.g_o64, 3, &mut w.g_obar, &mut w.solve_scratch, it)?;
        solve_into(lvl.reparam.as_ref(), &w.g_d64, 1, &mut w.g_dbar, &mut w.solve_scratch, it)?;
        timings.solves += t.elapsed().as_secs_f64();
        Ok(Terms { image, shell, iso, surface })
    }
}

/// A micro-surface as base positions and displacements.
type Displaced = (Vec<Vec3>, Vec<f64>);

fn reparam_of(
    mesh: &TriMesh,
    lambda: f64,
    precision: Precision,
    iteration: u32,
) -> Result<Reparam, DiffError> {
    let params = ReparamParams { form: Form::Lambda(lambda), precision, ..Default::default() };
    Reparam::new(mesh, &params).map_err(|source| DiffError::Reparam { iteration, source })
}

fn to_f32(x: &[f64]) -> Vec<f32> {
    x.iter().map(|&v| v as f32).collect()
}

/// Optimizes the micro-mesh of `original` (normalized, cleaned) from
/// `start` to uniform level `level`.
///
/// Progress: stage `"optimize"`, then `"optimize L<level> <loss>"` per
/// iteration (iterations done of all).
///
/// # Errors
/// Bad options, a Laplacian that cannot be factorized, or a loss that
/// stops being finite (named with its iteration and term).
pub fn optimize(
    original: &TriMesh,
    start: &Start<'_>,
    level: u8,
    params: &DiffParams,
    progress: Progress<'_>,
) -> Result<DiffOutcome, DiffError> {
    optimize_with(original, start, level, params, progress, &Hooks::default())
}

/// [`optimize`] with checkpoints: saved every `hooks.checkpoint_every`
/// iterations, and resumed from `hooks.resume`.
///
/// # Errors
/// As [`optimize`]; also a checkpoint of another run, or a failed save.
#[allow(clippy::too_many_lines)]
pub fn optimize_with(
    original: &TriMesh,
    start: &Start<'_>,
    level: u8,
    params: &DiffParams,
    progress: Progress<'_>,
    hooks: &Hooks<'_>,
) -> Result<DiffOutcome, DiffError> {
    params.validate()?;
    let lod_options =
        start.lod.map(|l| (l.criterion.name(), l.gain, l.threshold, l.micro_faces, l.levels));
    let fingerprint = format!("{params:?} level {level} lod {lod_options:?}");
    let start_digest = format!("{:016x}", start.digest());
    let mut timings = DiffTimings::default();
    let base = start.base;
    let nb = base.vertex_count();
    let sh = Sh9::default_environment();
    let render =
        RenderParams { width: params.train_res, height: params.train_res, ..Default::default() };

    // Reference renders of the original, once.
    let t = Instant::now();
    let cameras: Vec<Camera> = camera::training_views(params.views, camera::DEFAULT_FOV);
    let references = render_views(original, &cameras, &sh, &render);
    timings.reference = t.elapsed().as_secs_f64();
    // The original's shading, for the shading-normal loss's targets.
    let shading = (params.shading_iterations > 0).then(|| ShadingSource::new(original));
    let points = (params.surface_weight > 0.0).then(|| SurfacePoints {
        original,
        normals: shading.as_ref().map_or_else(|| vertex_normals(original), |s| s.normals.clone()),
    });

    // The schedule: milestones that raise the level.
    let first_level = if params.progressive { 0 } else { level };
    let milestones: Vec<u32> = if params.progressive {
        scaled_milestones(&params.milestones, params.iterations)
            .into_iter()
            .take(usize::from(level))
            .collect()
    } else {
        Vec::new()
    };
    let last_level = first_level + milestones.len() as u8;
    let freeze_at = params.iterations - params.final_iterations;

    // Parameters at the first level.
    let v_base: Vec<Vec3> = base.positions.clone();
    // The staged bake's own directions: projecting its micro-vertices onto
    // other lines would move them off the surface before the first step
    // (−1.3 dB on nefertiti with maximum-visibility staged directions).
    let mut directions = match start.staged {
        Some(m) if m.directions.len() == nb => m.directions.clone(),
        _ => directions_of(base, start.directions),
    };
    // The staged micro-mesh expressed on these lines: each of its
    // micro-vertices cast along its line onto its surface (projecting the
    // dequantized positions would move them: the file's lines, between
    // the shell's bottom and top, are not these).
    let top: Option<(&MicroTopology, Vec<f64>)> = start.staged.map(|m| {
        if let Some(d) = start.displacements.filter(|d| d.len() == m.topology.vertex_count()) {
            return (&m.topology, d.iter().map(|&x| f64::from(x)).collect());
        }
        let positions = m.positions();
        let onto =
            MicroSurface { topology: &m.topology, positions: &positions, parts: start.parts };
        let d = umesh_bake::bake_onto(base, &directions, &m.topology, &onto, STAGED_BOUND);
        (&m.topology, d.into_iter().map(f64::from).collect())
    });
    // The staged bake's detail per micro-vertex: its displacement minus
    // the mean of its parents'.
    let staged_detail: Option<Vec<f32>> = top.as_ref().map(|(topo, d)| {
        (0..topo.vertex_count() as u32)
            .map(|id| match topo.parents(id) {
                Some([a, b]) => (d[id as usize] - 0.5 * (d[a as usize] + d[b as usize])) as f32,
                None => 0.0,
            })
            .collect()
    });
    // A checkpoint is checked before any costly work, and its level is the
    // one built (a resumed run builds no other).
    let refuse = |why: String| Err(DiffError::Resume(why));
    if let Some(c) = hooks.resume {
        if c.version != Checkpoint::VERSION {
            return refuse(format!(
                "format version {}, this build reads {}",
                c.version,
                Checkpoint::VERSION
            ));
        }
        if c.options != fingerprint {
            return refuse(format!("it was made with other options ({})", c.options));
        }
        if c.base_vertices != nb || c.o_bar.len() != 3 * nb || c.directions.len() != nb {
            return refuse(format!(
                "its base mesh has {} vertices, this one {nb}",
                c.base_vertices
            ));
        }
        if c.start != start_digest {
            return refuse(
                "it starts from another micro-mesh (another input, or other staged options: ratio, bound, directions, boundaries, regularization)".into(),
            );
        }
        if c.iteration >= params.iterations || c.level < first_level || c.level > last_level {
            return refuse(format!(
                "iteration {} at level {} is outside this run",
                c.iteration, c.level
            ));
        }
        directions = c.directions.iter().map(|&v| Vec3::from(v)).collect();
    }
    let t = Instant::now();
    let tess = match hooks.resume {
        Some(c) if !c.levels.is_empty() => {
            if c.levels.len() != base.face_count() {
                return refuse(format!(
                    "its levels do not fit this base mesh ({} faces)",
                    c.levels.len()
                ));
            }
            Tessellation::new(base, c.levels.clone())?
        }
        _ => match start.lod.and_then(|l| l.levels) {
            Some(levels) if hooks.resume.is_none() && first_level == level => {
                Tessellation::new(base, levels.to_vec())?
            }
            _ => Tessellation::uniform(base, hooks.resume.map_or(first_level, |c| c.level))?,
        },
    };
    let mut stopped: Vec<bool> = match hooks.resume {
        Some(c) if c.stopped.len() == base.face_count() => c.stopped.clone(),
        _ => vec![false; base.face_count()],
    };
    let mut lod_steps: Vec<LodStep> = hooks.resume.map(|c| c.lod.clone()).unwrap_or_default();
    let edges = EdgeTopology::new(base);
    // What the current level's Laplacians are built from.
    let mut anchor: (Vec<Vec3>, Vec<f64>) = match hooks.resume {
        Some(c) => {
            if c.level_d.len() != tess.vertex_count() || c.d_bar.len() != tess.vertex_count() {
                return refuse(format!("its level {} does not fit this base mesh", c.level));
            }
            (c.level_positions.iter().map(|&v| Vec3::from(v)).collect(), c.level_d.clone())
        }
        None => {
            let d = match &top {
                // Level-major ids: the first level's vertices are a prefix of
                // the staged topology's when it is at least as fine.
                Some((staged_topo, d))
                    if staged_topo.levels() != tess.topology().levels()
                        && tess.topology().levels().iter().any(|&l| l != first_level) =>
                {
                    // Adaptive start levels: the staged values at their points.
                    let d32 = to_f32(d);
                    let r = resample(staged_topo, &d32, tess.topology());
                    r.into_iter().map(f64::from).collect()
                }
                Some((staged_topo, d)) if staged_topo.max_level() >= first_level => {
                    d[..tess.vertex_count()].to_vec()
                }
                _ => vec![0.0; tess.vertex_count()],
            };
            (v_base.clone(), d)
        }
    };
    let first_iteration = hooks.resume.map_or(0, |c| c.iteration);
    // The level starts on the input: the result can carry the input's detail
    // between its micro-vertices (`rebake_with_detail`).
    let mut anchor_on_input = match hooks.resume {
        Some(c) => c.anchor_on_input,
        None => top.is_some() && first_level == last_level,
    };
    let (d, mut lvl) = new_level(
        &anchor.0,
        &directions,
        tess,
        anchor.1.clone(),
        (params, points.as_ref()),
        first_iteration,
    )?;
    let mut reparam_base = if params.reparam {
        Some(reparam_of(base, params.lambda_base, Precision::Double, 0)?)
    } else {
        None
    };
    if let Some(c) = hooks.resume
        && c.level > first_level
        && let Some(r) = reparam_base.as_mut()
    {
        r.refactor(&anchor.0)
            .map_err(|source| DiffError::Reparam { iteration: c.iteration, source })?;
    }
    timings.refactorizations += t.elapsed().as_secs_f64();

    // Differential coordinates and optimizers.
    let mut o_bar: Vec<f64> = vec![0.0; 3 * nb];
    let mut d_bar: Vec<f64> = to_differential(lvl.reparam.as_ref(), &d, 1);
    let mut lr_o = params.lr * params.offsets_lr_scale;
    let mut lr_d = params.lr;
    let make_opt = |len: usize, lr: f64| -> Box<dyn Optimizer + Send> {
        if params.reparam {
            Box::new(UniformAdam::new(len, lr))
        } else {
            Box::new(Adam::new(len, lr))
        }
    };
    let mut opt_o = make_opt(3 * nb, lr_o);
    let mut opt_d = make_opt(d_bar.len(), lr_d);

    // Buffers.
    let mut views = ViewOrder::new(params.views, params.seed);
    let mut w = Work { d, positions: v_base.clone(), ..Work::default() };
    w.offsets = vec![DVec3::ZERO; nb];
    let objective = Objective {
        v_base: &v_base,
        triangles: &base.triangles,
        cameras: &cameras,
        references: &references,
        sh: &sh,
        render: &render,
        loss: params.loss,
        shell_weight: params.shell_weight,
        iso_weight: params.iso_weight,
        surface_weight: params.surface_weight,
    };
    let mut curve = Vec::with_capacity(params.iterations as usize);
    if let Some(c) = hooks.resume {
        o_bar.clone_from(&c.o_bar);
        d_bar.clone_from(&c.d_bar);
        (lr_o, lr_d) = (c.lr_offsets, c.lr_displacements);
        opt_o = make_opt(3 * nb, lr_o);
        opt_d = make_opt(d_bar.len(), lr_d);
        if !opt_o.restore(&c.optimizer_offsets) || !opt_d.restore(&c.optimizer_displacements) {
            return refuse("its optimizer states do not fit".into());
        }
        views = ViewOrder {
            rng: SplitMix64::new(c.view_rng),
            order: c.view_order.clone(),
            next: c.view_next,
        };
        if views.order.len() != params.views || views.next > params.views {
            return refuse("its view order does not fit".into());
        }
        match (&c.shaded_positions, &c.shaded_d) {
            (None, None) => {}
            (Some(p), Some(d)) if p.len() == nb && d.len() == lvl.tess.vertex_count() => {}
            _ => return refuse("its shading fit's candidate does not fit".into()),
        }
        w.offsets = c.offsets.iter().map(|&o| DVec3::from(o)).collect();
        w.positions = c.positions.iter().map(|&p| Vec3::from(p)).collect();
        w.d.clone_from(&c.d);
        curve.clone_from(&c.curve);
    }
    let mut level_time: Vec<(u8, Duration, u32)> = Vec::new();
    let mut shading_fit: Option<ShadingFit> = hooks.resume.and_then(|c| c.shading.clone());
    // The shading fit's result (base positions and displacements): a
    // candidate of the held-out selection, finished with the others at the
    // end.
    let mut shaded: Option<Displaced> = hooks.resume.and_then(|c| {
        let positions = c.shaded_positions.as_ref()?;
        Some((positions.iter().map(|&p| Vec3::from(p)).collect(), c.shaded_d.clone()?))
    });
    let finish = Finish {
        base,
        original,
        parts: start.parts,
        input_parts: start.input_parts,
        snap_outliers: start.snap_outliers,
        shell: start.staged.filter(|_| params.within_staged_shell),
    };
    // The shading fit, and its result as a candidate of the held-out
    // selection; with adaptive levels none (the last decision may change
    // the levels, and the candidates would differ in size). The final
    // level's lines, anchor and start no longer change after it, so the
    // candidate is finished at the end like the others.
    let shading_phase = |lvl: &Level,
                         directions: &[Vec3],
                         w: &mut Work,
                         timings: &mut DiffTimings,
                         iteration: u32|
     -> Result<Option<(ShadingFit, Option<Displaced>)>, DiffError> {
        let Some(source) = &shading else { return Ok(None) };
        let t = Instant::now();
        let mut d = std::mem::take(&mut w.d);
        let base_now = w.positions.clone();
        let fit = fit_shading(lvl, &base_now, directions, &mut d, source, params, w, iteration);
        w.d = d;
        let fit = fit?;
        timings.shading += t.elapsed().as_secs_f64();
        Ok(Some((fit, start.lod.is_none().then(|| (base_now, w.d.clone())))))
    };
    // At the start when that is the final level.
    if hooks.resume.is_none()
        && first_level == last_level
        && let Some((fit, candidate)) = shading_phase(&lvl, &directions, &mut w, &mut timings, 0)?
    {
        (shading_fit, shaded) = (Some(fit), candidate);
        d_bar = to_differential(lvl.reparam.as_ref(), &w.d, 1);
    }

    progress("optimize", 0, u64::from(params.iterations));
    for it in first_iteration..params.iterations {
        if let Some(save) = hooks.save
            && hooks.checkpoint_every > 0
            && it > first_iteration
            && it % hooks.checkpoint_every == 0
        {
            let v3 = |v: &[Vec3]| v.iter().map(|p| p.to_array()).collect();
            let c = Checkpoint {
                version: Checkpoint::VERSION,
                options: fingerprint.clone(),
                base_vertices: nb,
                start: start_digest.clone(),
                iteration: it,
                level: lvl.level,
                o_bar: o_bar.clone(),
                d_bar: d_bar.clone(),
                optimizer_offsets: opt_o.state(),
                optimizer_displacements: opt_d.state(),
                lr_offsets: lr_o,
                lr_displacements: lr_d,
                view_rng: views.rng.state(),
                view_order: views.order.clone(),
                view_next: views.next,
                directions: v3(&directions),
                level_positions: v3(&anchor.0),
                level_d: anchor.1.clone(),
                offsets: w.offsets.iter().map(|o| o.to_array()).collect(),
                positions: v3(&w.positions),
                d: w.d.clone(),
                curve: curve.clone(),
                levels: if start.lod.is_some() {
                    lvl.tess.topology().levels().to_vec()
                } else {
                    Vec::new()
                },
                stopped: stopped.clone(),
                lod: lod_steps.clone(),
                shading: shading_fit.clone(),
                anchor_on_input,
                shaded_positions: shaded.as_ref().map(|(p, _)| v3(p)),
                shaded_d: shaded.as_ref().map(|(_, d)| d.clone()),
            };
            save(&c).map_err(|message| DiffError::Checkpoint { iteration: it, message })?;
        }
        let it_start = Instant::now();
        // Milestone: raise the level.
        if milestones.contains(&it) {
            let t = Instant::now();
            // The micro-mesh now, expressed on the new directions' lines by
            // casting them onto it (projection would move its vertices).
            let d32 = to_f32(&w.d);
            let mut now = vec![Vec3::ZERO; lvl.tess.vertex_count()];
            lvl.tess.forward(&w.positions, &directions, &d32, &mut w.saved, &mut now);
            let surface =
                MicroSurface { topology: lvl.tess.topology(), positions: &now, parts: start.parts };
            let offset_base = TriMesh::new(w.positions.clone(), base.triangles.clone());
            // Adaptive levels: faces not worth their level go back one and
            // stop; the others rise.
            let next_levels = match &start.lod {
                Some(lod) if lvl.level > 0 => {
                    let now = Decision { topology: lvl.tess.topology(), d: &d32, edges: &edges };
                    let (levels, step) = lod_decide(
                        lod,
                        &offset_base,
                        &directions,
                        &now,
                        &mut stopped,
                        Some(last_level),
                        it,
                    )?;
                    lod_steps.push(step);
                    levels
                }
                _ => vec![lvl.level + 1; base.face_count()],
            };
            directions = directions_of(&offset_base, start.directions);
            let tess = Tessellation::new(base, next_levels)?;
            let topo = tess.topology();
            let mut d_new =
                umesh_bake::bake_onto(&offset_base, &directions, topo, &surface, STAGED_BOUND);
            // New micro-vertices: the mean of their two parents (the paper),
            // plus, started from the staged bake, the bake's detail at that
            // vertex (its displacement minus its parents' mean there).
            let first_new = topo.vertex_count_at(topo.max_level() - 1);
            init_new_displacements(topo, &mut d_new, first_new);
            if let (Some(detail), Some((staged_topo, _))) = (&staged_detail, &top) {
                // Found by its point: with adaptive levels the staged
                // topology's numbering is not this one's.
                let ls = staged_topo.max_level();
                for (id, x) in d_new.iter_mut().enumerate().skip(first_new) {
                    let o = topo.origin(id as u32);
                    if o.level <= ls && o.face != umesh_core::NONE {
                        let shift = ls - o.level;
                        let sid =
                            staged_topo.vertex_id(o.face as usize, o.u << shift, o.v << shift);
                        *x += detail[sid as usize];
                    }
                }
            }
            let d64: Vec<f64> = d_new.iter().map(|&x| f64::from(x)).collect();
            anchor = (w.positions.clone(), d64.clone());
            anchor_on_input = false;
            (w.d, lvl) =
                new_level(&w.positions, &directions, tess, d64, (params, points.as_ref()), it)?;
            if let Some(r) = reparam_base.as_mut() {
                r.refactor(&w.positions)
                    .map_err(|source| DiffError::Reparam { iteration: it, source })?;
            }
            let o_flat: Vec<f64> = w.offsets.iter().flat_map(|o| o.to_array()).collect();
            o_bar = to_differential(reparam_base.as_ref(), &o_flat, 3);
            d_bar = to_differential(lvl.reparam.as_ref(), &w.d, 1);
            // The level was just raised: it no longer starts on the input.
            if lvl.level == last_level
                && let Some((fit, candidate)) =
                    shading_phase(&lvl, &directions, &mut w, &mut timings, it)?
            {
                (shading_fit, shaded) = (Some(fit), candidate);
                d_bar = to_differential(lvl.reparam.as_ref(), &w.d, 1);
            }
            lr_o *= params.decay_offsets;
            lr_d *= params.decay_displacements;
            opt_o = make_opt(3 * nb, lr_o);
            opt_d = make_opt(d_bar.len(), lr_d);
            timings.refactorizations += t.elapsed().as_secs_f64();
        }
        // Adaptive levels: the last decision, as the final tuning starts.
        if it == freeze_at
            && let Some(lod) = &start.lod
            && lvl.level > 0
        {
            let t = Instant::now();
            let offset_base = TriMesh::new(w.positions.clone(), base.triangles.clone());
            let d32 = to_f32(&w.d);
            let now = Decision { topology: lvl.tess.topology(), d: &d32, edges: &edges };
            let (levels, step) =
                lod_decide(lod, &offset_base, &directions, &now, &mut stopped, None, it)?;
            lod_steps.push(step);
            if levels != lvl.tess.topology().levels() {
                let tess = Tessellation::new(base, levels)?;
                let d_new = resample(lvl.tess.topology(), &d32, tess.topology());
                let d64: Vec<f64> = d_new.iter().map(|&x| f64::from(x)).collect();
                anchor = (w.positions.clone(), d64.clone());
                anchor_on_input = false;
                (w.d, lvl) =
                    new_level(&w.positions, &directions, tess, d64, (params, points.as_ref()), it)?;
                d_bar = to_differential(lvl.reparam.as_ref(), &w.d, 1);
                opt_d = make_opt(d_bar.len(), lr_d);
            }
            timings.refactorizations += t.elapsed().as_secs_f64();
        }
        let frozen = it >= freeze_at;
        let lr_d_now = if frozen {
            let x = f64::from(it - freeze_at) / f64::from(params.final_iterations.max(1));
            lr_d * 0.5 * (1.0 + (std::f64::consts::PI * x).cos())
        } else {
            lr_d
        };
        opt_d.set_lr(lr_d_now);

        let batch: Vec<usize> = (0..params.batch).map(|_| views.take()).collect();
        let Terms { image, shell, iso, surface } = objective.evaluate(
            &lvl,
            reparam_base.as_ref(),
            &directions,
            (&o_bar, &d_bar),
            &batch,
            &mut w,
            &mut timings,
            it,
        )?;
        let t = Instant::now();
        if !frozen && lr_o > 0.0 {
            opt_o.step(&mut o_bar, &w.g_obar);
        }
        if params.clip_quantile < 1.0 {
            clip_at_quantile(&mut w.g_dbar, params.clip_quantile, &mut w.magnitudes);
        }
        opt_d.step(&mut d_bar, &w.g_dbar);
        timings.optimizer += t.elapsed().as_secs_f64();

        curve.push(CurvePoint {
            iteration: it,
            level: lvl.level,
            image,
            shell,
            iso,
            surface,
            lr_offsets: if frozen { 0.0 } else { lr_o },
            lr_displacements: lr_d_now,
        });
        match level_time.last_mut() {
            Some((l, dur, k)) if *l == lvl.level => {
                *dur += it_start.elapsed();
                *k += 1;
            }
            _ => level_time.push((lvl.level, it_start.elapsed(), 1)),
        }
        let stage = format!("optimize L{} {image:.4}", lvl.level);
        progress(&stage, u64::from(it) + 1, u64::from(params.iterations));
    }
    debug_assert_eq!(lvl.level, last_level);
    timings.per_iteration =
        level_time.iter().map(|(l, dur, k)| (*l, dur.as_secs_f64() / f64::from(*k))).collect();

    // The last parameters.
    solve_into(
        reparam_base.as_ref(),
        &o_bar,
        3,
        &mut w.o_flat,
        &mut w.solve_scratch,
        params.iterations,
    )?;
    for (p, (v, c)) in w.positions.iter_mut().zip(v_base.iter().zip(w.o_flat.chunks_exact(3))) {
        *p = *v + DVec3::new(c[0], c[1], c[2]).as_vec3();
    }
    solve_into(lvl.reparam.as_ref(), &d_bar, 1, &mut w.d, &mut w.solve_scratch, params.iterations)?;
    let mut damped_d: Vec<(f64, Vec<f64>)> = Vec::new();
    if let (Some((_, d0)), Some(r)) = (&shaded, lvl.reparam.as_ref())
        && d0.len() == w.d.len()
        && !params.smooth_scales.is_empty()
    {
        let change: Vec<f64> = w.d.iter().zip(d0).map(|(d, d0)| d - d0).collect();
        let mut smooth = Vec::new();
        solve_into(Some(r), &change, 1, &mut smooth, &mut w.solve_scratch, params.iterations)?;
        damped_d = params.smooth_scales.iter().map(|&s| (s, damp(&w.d, &smooth, s))).collect();
    }
    // The loop's state is freed before the results are finished: the
    // reference renders, the factorizations, the renderer and the render
    // buffers (igea: about 0.5 GB), while each finish builds surfaces of a
    // million micro-triangles (BENCHMARKS.md, session 15).
    drop(references);
    drop(shading);
    drop(reparam_base);
    drop((opt_o, opt_d));
    let Level { tess, .. } = lvl;
    let Work { positions, d, mut saved, .. } = w;

    // Every candidate fitted and quantized.
    let t = Instant::now();
    let from = anchor_on_input.then_some(&anchor);
    let shared = finish.shared(&tess, &directions, from, &mut saved);
    let micro = finish.micro_mesh(&tess, &positions, &directions, &d, &shared, &mut saved);
    let damped = damped_d
        .into_iter()
        .map(|(scale, d)| {
            (scale, finish.micro_mesh(&tess, &positions, &directions, &d, &shared, &mut saved))
        })
        .collect();
    let shaded =
        shaded.map(|(p, d)| finish.micro_mesh(&tess, &p, &directions, &d, &shared, &mut saved));
    timings.finish = t.elapsed().as_secs_f64();
    Ok(DiffOutcome { micro, shaded, damped, curve, timings, lod: lod_steps, shading: shading_fit })
}

/// `d` with the smooth part `smooth` of its change scaled by `scale`:
/// `d − (1 − scale) · smooth`.
fn damp(d: &[f64], smooth: &[f64], scale: f64) -> Vec<f64> {
    d.iter().zip(smooth).map(|(d, s)| d - (1.0 - scale) * s).collect()
}

/// Clips every entry of `g` to `±` the `q`-quantile of the magnitudes
/// (the `⌊(n − 1)·q⌋`-th smallest; `scratch` holds the selection's
/// buffers).
fn clip_at_quantile(g: &mut [f64], q: f64, scratch: &mut Magnitudes) {
    if g.is_empty() {
        return;
    }
    let k = ((g.len() - 1) as f64 * q) as usize;
    let c = scratch.kth_smallest(g, k);
    for x in g {
        *x = x.clamp(-c, c);
    }
}

/// The buffers of [`Magnitudes::kth_smallest`].
#[derive(Debug, Default)]
struct Magnitudes {
    counts: Vec<u32>,
    values: Vec<f64>,
}

impl Magnitudes {
    /// Bits of a magnitude's pattern below its bucket's.
    const SHIFT: u32 = 48;

    /// The `k`-th smallest of the magnitudes of `g` (`k < g.len()`): the
    /// value a full selection by [`f64::total_cmp`] gives, found from a
    /// histogram of the magnitudes' top 16 bits (non-negative floats order
    /// as their bit patterns) and a selection within the one bucket that
    /// holds it, a fraction of a percent of a gradient's entries.
    fn kth_smallest(&mut self, g: &[f64], k: usize) -> f64 {
        let bucket = |x: f64| (x.abs().to_bits() >> Self::SHIFT) as usize;
        self.counts.clear();
        self.counts.resize(1 << (64 - Self::SHIFT), 0);
        for &x in g {
            self.counts[bucket(x)] += 1;
        }
        let (mut below, mut b) = (0, 0);
        for (i, &c) in self.counts.iter().enumerate() {
            if below + c as usize > k {
                b = i;
                break;
            }
            below += c as usize;
        }
        self.values.clear();
        self.values.extend(g.iter().map(|x| x.abs()).filter(|&x| bucket(x) == b));
        *self.values.select_nth_unstable_by(k - below, f64::total_cmp).1
    }
}

/// How a run's displacements become the micro-mesh it returns.
struct Finish<'a> {
    base: &'a TriMesh,
    original: &'a TriMesh,
    parts: Option<&'a [u32]>,
    input_parts: Option<&'a [u32]>,
    snap_outliers: bool,
    /// The shell every result is narrowed to (the staged bake's).
    shell: Option<&'a MicroMesh>,
}

/// What every candidate's finish shares: the input's surface, and the
/// surface of the level's start where it started on the input.
struct Shared<'a> {
    input: Option<umesh_bake::InputSurface<'a>>,
    from: Option<umesh_bake::MicroSurfaceBvh>,
}

impl<'a> Finish<'a> {
    /// The surfaces [`Finish::micro_mesh`] casts onto for every candidate
    /// on `tess` and `directions`, with `from` (the level's start on the
    /// input, as base positions and displacements) where the input's detail
    /// is carried over.
    fn shared(
        &self,
        tess: &Tessellation,
        directions: &[Vec3],
        from: Option<&(Vec<Vec3>, Vec<f64>)>,
        saved: &mut Saved,
    ) -> Shared<'a> {
        let from = from.map(|(from_base, from_d)| {
            let mut start = vec![Vec3::ZERO; tess.vertex_count()];
            tess.forward(from_base, directions, &to_f32(from_d), saved, &mut start);
            MicroSurface { topology: tess.topology(), positions: &start, parts: self.parts }.bvh()
        });
        let input = (from.is_some() || self.snap_outliers)
            .then(|| umesh_bake::InputSurface::new(self.original, self.input_parts));
        Shared { input, from }
    }

    /// Bounds fitted to `d` on `tess` over the base at `positions`, values
    /// quantized, and every micro-vertex cast along its line of the file's
    /// model onto the surface of `d`: with `shared.from` (the level's start
    /// on the input) carrying the input's detail over; inverted prismoids
    /// unfolded; narrowed to the staged bake's shell; snapped onto the
    /// outliers.
    fn micro_mesh(
        &self,
        tess: &Tessellation,
        positions: &[Vec3],
        directions: &[Vec3],
        d: &[f64],
        shared: &Shared<'_>,
        saved: &mut Saved,
    ) -> MicroMesh {
        let offset_base = TriMesh::new(positions.to_vec(), self.base.triangles.clone());
        let d32 = to_f32(d);
        let mut micro =
            MicroMesh::fit(offset_base, directions.to_vec(), tess.topology().clone(), &d32);
        // Quantizing moves every micro-vertex onto its line of the file's
        // model; cast it along that line onto the optimized surface instead.
        let mut exact = vec![Vec3::ZERO; tess.vertex_count()];
        tess.forward(&micro.base.positions, &micro.directions, &d32, saved, &mut exact);
        let onto = MicroSurface { topology: tess.topology(), positions: &exact, parts: self.parts };
        if let (Some(from), Some(input)) = (&shared.from, &shared.input) {
            // Started on the input: the optimized surface is the staged one
            // moved, and the input's shape between its micro-vertices, which
            // the piecewise-linear surface lost, is carried over.
            umesh_bake::rebake_with_detail_from(&mut micro, &onto, from, input);
        } else {
            umesh_bake::rebake_onto(&mut micro, &onto);
        }
        umesh_bake::widen_inverted_onto(&mut micro, &onto);
        if let Some(outer) = self.shell {
            // A no-op where the base mesh moved (its lines are not the
            // staged bake's).
            micro.narrow_to_shell_of(outer);
        }
        if let (true, Some(input)) = (self.snap_outliers, &shared.input) {
            // As the staged build does: onto the input vertices the
            // micro-mesh misses most (within the shell: each micro-vertex
            // moves along its line, between values 0 and 1).
            umesh_bake::snap_outliers_onto(&mut micro, input, self.parts);
        }
        micro
    }
}

/// The micro-mesh a [`lod_decide`] measures: its topology, displacements,
/// and the base mesh's edges.
struct Decision<'a> {
    topology: &'a MicroTopology,
    d: &'a [f32],
    edges: &'a EdgeTopology,
}

/// One decision of [`Lod`]: the gains of the faces still subdividing
/// (all at the top level of `now`), those below the threshold one level
/// lower and stopped, and at a `milestone` (the run's last level) the
/// others one level higher; the levels repaired. With a budget the
/// threshold is the one whose count lands nearest to it (at a milestone:
/// the given one, unless the budget could then no longer be met when
/// every remaining face reaches the last level).
fn lod_decide(
    lod: &Lod<'_>,
    offset_base: &TriMesh,
    directions: &[Vec3],
    now: &Decision<'_>,
    stopped: &mut [bool],
    milestone: Option<u8>,
    iteration: u32,
) -> Result<(Vec<u8>, LodStep), DiffError> {
    let (topology, edges) = (now.topology, now.edges);
    let top = topology.max_level();
    let active: Vec<bool> =
        topology.levels().iter().zip(stopped.iter()).map(|(&l, &s)| !s && l == top).collect();
    let gains = umesh_lod::lowering_gains(
        lod.criterion,
        lod.gain,
        offset_base,
        directions,
        topology,
        now.d,
        &active,
    )?;
    let lowered = |threshold: f32| -> Vec<u8> {
        topology
            .levels()
            .iter()
            .zip(&gains)
            .map(|(&l, &g)| if g < threshold { l - 1 } else { l })
            .collect()
    };
    let threshold = match lod.micro_faces {
        None => lod.threshold,
        Some(target) => {
            // The count after this decision, or (at a milestone) if every
            // face still subdividing then reached the last level.
            let count = |t: f32| {
                let mut l = lowered(t);
                if let Some(max) = milestone {
                    for (x, (&a, &g)) in l.iter_mut().zip(active.iter().zip(&gains)) {
                        if a && g >= t {
                            *x = max;
                        }
                    }
                }
                repair_levels_on(edges, &mut l);
                micro_face_count(edges, &l)
            };
            let candidates = umesh_lod::thresholds(gains.iter().copied());
            match milestone {
                None => candidates[umesh_lod::nearest(&candidates, target, count)],
                // A milestone's threshold never stops so many faces that
                // the budget could no longer be met: the given one, or the
                // largest below it whose projected count still reaches it.
                Some(_) if count(lod.threshold) >= target => lod.threshold,
                Some(_) => {
                    // candidates[0] = −∞; the count falls along the list.
                    let (mut lo, mut hi) = (0usize, candidates.len());
                    while hi - lo > 1 {
                        let mid = lo + (hi - lo) / 2;
                        if candidates[mid] < lod.threshold && count(candidates[mid]) >= target {
                            lo = mid;
                        } else {
                            hi = mid;
                        }
                    }
                    candidates[lo]
                }
            }
        }
    };
    let mut levels = lowered(threshold);
    let mut n = 0;
    for (f, (&a, &g)) in active.iter().zip(&gains).enumerate() {
        if a && g < threshold {
            stopped[f] = true;
            n += 1;
        }
    }
    if milestone.is_some() {
        for (l, &s) in levels.iter_mut().zip(stopped.iter()) {
            if !s {
                *l += 1;
            }
        }
    }
    repair_levels_on(edges, &mut levels);
    let step = LodStep {
        iteration,
        level: top,
        measured: active.iter().filter(|&&a| a).count(),
        stopped: n,
        threshold: threshold.is_finite().then_some(threshold),
        micro_faces: micro_face_count(edges, &levels),
    };
    Ok((levels, step))
}

/// The state of a new level: its renderer, shell sets and micro-mesh
/// Laplacian (at the micro-vertex positions of `d`).
fn new_level(
    positions: &[Vec3],
    directions: &[Vec3],
    tess: Tessellation,
    d: Vec<f64>,
    (params, points): (&DiffParams, Option<&SurfacePoints>),
    iteration: u32,
) -> Result<(Vec<f64>, Level), DiffError> {
    let level = tess.topology().max_level();
    let mut saved = Saved::default();
    let mut x = vec![Vec3::ZERO; tess.vertex_count()];
    tess.forward(positions, directions, &to_f32(&d), &mut saved, &mut x);
    let micro = TriMesh::new(x, tess.triangles().to_vec());
    let renderer = Renderer::new(&micro);
    let shell = ShellVariance::new(tess.topology());
    let reparam = if params.reparam {
        Some(reparam_of(&micro, params.lambda_disp, params.solve_precision.of_factor(), iteration)?)
    } else {
        None
    };
    // In normalized units (the original's diagonal is 1), every vertex
    // matched wherever its closest point lies: the square of the geometry
    // error `umesh eval` reports, where the shading fit's term holds each
    // vertex within a micro-edge.
    let surface =
        points.map(|p| SurfaceFit::new(&micro, &p.original.positions, &p.normals, 1.0, 1.0));
    Ok((d, Level { level, tess, renderer, shell, reparam, surface }))
}

/// Milestones given for the paper's 1600 iterations, scaled to
/// `iterations` and kept strictly ascending and inside the run.
#[must_use]
pub fn scaled_milestones(milestones: &[u32], iterations: u32) -> Vec<u32> {
    let mut out: Vec<u32> = Vec::new();
    for &m in milestones {
        let s = ((u64::from(m) * u64::from(iterations)) / 1600) as u32;
        let s = s.max(out.last().map_or(1, |l| l + 1));
        if s < iterations {
            out.push(s);
        }
    }
    out
}

/// `A x` (identity without a reparameterization).
fn to_differential(r: Option<&Reparam>, x: &[f64], k: usize) -> Vec<f64> {
    match r {
        Some(r) => {
            let mut out = vec![0.0; x.len()];
            r.to_differential(x, k, &mut out);
            out
        }
        None => x.to_vec(),
    }
}

/// `out = A⁻¹ u` (identity without a reparameterization), in reused
/// buffers: after the first iteration at a level, no allocation.
fn solve_into(
    r: Option<&Reparam>,
    u: &[f64],
    k: usize,
    out: &mut Vec<f64>,
    scratch: &mut SolveScratch,
    iteration: u32,
) -> Result<(), DiffError> {
    out.clear();
    out.extend_from_slice(u);
    if let Some(r) = r {
        r.from_differential_with(out, k, scratch)
            .map_err(|source| DiffError::Reparam { iteration, source })?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The noisy test sphere, normalized like the pipeline's inputs.
    fn unit_sphere() -> TriMesh {
        let mut m = umesh_core::sample::noisy_sphere(12, 2);
        umesh_core::Normalization::fit(&m).unwrap().apply(&mut m);
        m
    }

    /// Staged construction of `original` at `ratio` and `level`.
    fn staged_of(original: &TriMesh, ratio: f32, level: u8, d: Directions) -> umesh_bake::Staged {
        let params = umesh_bake::StagedParams { ratio, level, directions: d, ..Default::default() };
        umesh_bake::build_staged(original, &params, &|_, _, _| {}).unwrap()
    }

    /// The start the pipeline gives the optimizer from `staged`.
    fn start_of(staged: &umesh_bake::Staged, directions: Directions) -> Start<'_> {
        Start {
            base: &staged.micro.base,
            staged: Some(&staged.micro),
            directions,
            parts: Some(&staged.parts),
            displacements: Some(&staged.displacements),
            lod: None,
            input_parts: Some(&staged.input_parts),
            snap_outliers: true,
        }
    }

    /// Two steps too small to move anything.
    fn null_params() -> DiffParams {
        DiffParams {
            iterations: 2,
            final_iterations: 1,
            lr: 1e-12,
            views: 2,
            batch: 1,
            train_res: 32,
            shading_iterations: 0,
            ..Default::default()
        }
    }

    #[test]
    fn options_are_checked() {
        let d = DiffParams::default;
        assert!(d().validate().is_ok());
        for n in [1, 7, 8, 9, 800, 1599, 1600] {
            assert_eq!(DiffParams::default_final_iterations(n, false), n * 7 / 8);
            assert_eq!(DiffParams::default_final_iterations(n, true), n / 8);
            for progressive in [false, true] {
                let final_iterations = DiffParams::default_final_iterations(n, progressive);
                let p = DiffParams { iterations: n, final_iterations, progressive, ..d() };
                assert!(p.validate().is_ok() || n < 8, "{n} {progressive}");
            }
        }
        assert_eq!(DiffParams::default_final_iterations(u32::MAX, false), 3_758_096_383);
        assert!(DiffParams { max_distance_ratio: f64::INFINITY, ..d() }.validate().is_ok());
        for bad in [
            DiffParams { iterations: 0, ..d() },
            DiffParams { lr: f64::NAN, ..d() },
            DiffParams { batch: 193, ..d() },
            DiffParams { train_res: 8, ..d() },
            DiffParams { final_iterations: 1600, ..d() },
            // Progressive, the default 1400 would start before the last
            // milestone (800 of 1600).
            DiffParams { progressive: true, ..d() },
            DiffParams { surface_weight: -1.0, ..d() },
            DiffParams { surface_weight: f64::INFINITY, ..d() },
            DiffParams { milestones: vec![50, 50], ..d() },
            DiffParams { lambda_disp: -1.0, ..d() },
            DiffParams { decay_offsets: 0.0, ..d() },
            DiffParams { clip_quantile: 0.0, ..d() },
            DiffParams { clip_quantile: 1.5, ..d() },
            DiffParams { smooth_scales: vec![0.5, 1.0], ..d() },
            DiffParams { smooth_scales: vec![-0.1], ..d() },
            DiffParams { max_distance_ratio: 0.99, ..d() },
            DiffParams { max_distance_ratio: f64::NAN, ..d() },
        ] {
            assert!(matches!(bad.validate(), Err(DiffError::Parameter { .. })), "{bad:?}");
        }
    }

    #[test]
    fn results_stay_within_the_staged_shell() {
        let original = unit_sphere();
        let staged = staged_of(&original, 16.0, 2, Directions::MaxVisibility);
        let start = start_of(&staged, Directions::MaxVisibility);
        // Steps large enough to leave the staged shell.
        let params = DiffParams {
            iterations: 20,
            final_iterations: 2,
            lr: 3e-2,
            views: 4,
            batch: 1,
            train_res: 48,
            shading_iterations: 20,
            shading_lr: 0.1,
            validation_views: 0,
            ..Default::default()
        };
        let s = &staged.micro;
        let inside = |m: &MicroMesh| {
            (0..s.bias.len()).all(|v| {
                let eps = 1e-6 * (1.0 + s.bias[v].abs() + s.scale[v]);
                m.bias[v] >= s.bias[v] - eps
                    && m.bias[v] + m.scale[v] <= s.bias[v] + s.scale[v] + eps
            })
        };
        let out = optimize(&original, &start, 2, &params, &|_, _, _| {}).unwrap();
        assert!(inside(&out.micro));
        assert!(inside(out.shaded.as_ref().unwrap()));
        assert!(out.micro.shell_volume().0 <= s.shell_volume().0 * (1.0 + 1e-6));
        let free = DiffParams { within_staged_shell: false, ..params };
        let out = optimize(&original, &start, 2, &free, &|_, _, _| {}).unwrap();
        assert!(!inside(&out.micro), "the steps stayed within the shell: the test tests nothing");
    }

    #[test]
    fn the_gradient_is_clipped_at_its_quantile() {
        // 0.5, 1.5, …, 999.5 and one spike: the 99.9th percentile of the
        // 1001 magnitudes is the 1000th smallest.
        let mut g: Vec<f64> = (0..1000).map(|i| (f64::from(i) + 0.5) * (-1f64).powi(i)).collect();
        g.push(-1e9);
        let before = g.clone();
        let scratch = &mut Magnitudes::default();
        clip_at_quantile(&mut g, 0.999, scratch);
        assert_eq!(g[1000], -999.5);
        assert_eq!(g[..1000], before[..1000], "everything at or below the quantile stays");
        clip_at_quantile(&mut g, 0.5, scratch);
        assert!(g.iter().all(|x| x.abs() <= 500.5) && g[3] == -3.5 && g[999] == -500.5);
        clip_at_quantile(&mut [], 0.5, scratch);
    }

    proptest::proptest! {
        /// The histogram's selection is the full selection's value, on
        /// magnitudes over many octaves, with repeats, zeros of both signs
        /// and values that share a bucket.
        #[test]
        fn the_quantile_is_the_full_selections(
            exps in proptest::collection::vec(-40i32..40, 1..2000),
            mantissas in proptest::collection::vec(0u64..8, 2000),
            q in 0.0f64..=1.0,
        ) {
            let g: Vec<f64> = exps
                .iter()
                .zip(&mantissas)
                .map(|(&e, &m)| match m {
                    0 => 0.0,
                    1 => -0.0,
                    _ => (1.0 + m as f64 / 64.0) * 2f64.powi(e) * if e % 3 == 0 { -1.0 } else { 1.0 },
                })
                .collect();
            let k = ((g.len() - 1) as f64 * q) as usize;
            let mut all: Vec<f64> = g.iter().map(|x| x.abs()).collect();
            let want = *all.select_nth_unstable_by(k, f64::total_cmp).1;
            let got = Magnitudes::default().kth_smallest(&g, k);
            proptest::prop_assert_eq!(got.to_bits(), want.to_bits());
        }
    }

    #[test]
    fn damping_scales_the_smooth_part_of_the_change() {
        let (d, smooth) = ([1.0, 2.0, 3.0], [0.5, -1.0, 0.0]);
        assert_eq!(damp(&d, &smooth, 1.0), d);
        assert_eq!(damp(&d, &smooth, 0.0), [0.5, 3.0, 3.0]);
        assert_eq!(damp(&d, &smooth, 0.5), [0.75, 2.5, 3.0]);
    }

    #[test]
    fn milestones_scale_with_the_run() {
        let m = [50, 150, 400, 800];
        assert_eq!(scaled_milestones(&m, 1600), vec![50, 150, 400, 800]);
        assert_eq!(scaled_milestones(&m, 400), vec![12, 37, 100, 200]);
        assert_eq!(scaled_milestones(&m, 8), vec![1, 2, 3, 4]);
        assert_eq!(scaled_milestones(&m, 3), vec![1, 2]);
    }

    #[test]
    fn views_come_in_seeded_passes() {
        let mut a = ViewOrder::new(10, 3);
        let mut b = ViewOrder::new(10, 3);
        let first: Vec<usize> = (0..10).map(|_| a.take()).collect();
        let mut sorted = first.clone();
        sorted.sort_unstable();
        assert_eq!(sorted, (0..10).collect::<Vec<_>>(), "each view once per pass");
        assert_eq!(first, (0..10).map(|_| b.take()).collect::<Vec<_>>());
        let second: Vec<usize> = (0..10).map(|_| a.take()).collect();
        assert_ne!(first, second, "a new order per pass");
    }

    #[test]
    fn a_short_run_is_finite_deterministic_and_fits_a_micro_mesh() {
        let original = unit_sphere();
        let staged = staged_of(&original, 16.0, 1, Directions::MaxVisibility);
        let params = DiffParams {
            iterations: 40,
            milestones: vec![200],
            progressive: true,
            final_iterations: 5,
            views: 8,
            batch: 2,
            train_res: 48,
            ..Default::default()
        };
        let start = start_of(&staged, Directions::MaxVisibility);
        let out = optimize(&original, &start, 1, &params, &|_, _, _| {}).unwrap();
        assert_eq!(out.curve.len(), 40);
        assert_eq!(out.micro.topology.max_level(), 1);
        assert!(out.curve.iter().all(|p| p.image.is_finite()));
        // Same seed and threads: the same result.
        let again = optimize(&original, &start, 1, &params, &|_, _, _| {}).unwrap();
        assert_eq!(again.micro, out.micro);
        assert_eq!(out.timings.per_iteration.len(), 2);
    }

    /// A short progressive run (milestones at iterations 6 and 15 of 24)
    /// for the resume tests.
    fn resumable_params() -> DiffParams {
        DiffParams {
            iterations: 24,
            milestones: vec![400, 1000],
            progressive: true,
            final_iterations: 4,
            views: 5,
            batch: 2,
            train_res: 32,
            // The shading fit runs at the final level's milestone (15).
            shading_iterations: 5,
            ..Default::default()
        }
    }

    /// An uninterrupted run with a checkpoint every 4 iterations, and the
    /// checkpoints as JSON.
    fn run_saving(
        original: &TriMesh,
        start: &Start<'_>,
        params: &DiffParams,
    ) -> (DiffOutcome, Vec<String>) {
        let saved = std::cell::RefCell::new(Vec::new());
        let save = |c: &Checkpoint| -> Result<(), String> {
            saved.borrow_mut().push(serde_json::to_string(c).map_err(|e| e.to_string())?);
            Ok(())
        };
        let hooks = Hooks { checkpoint_every: 4, save: Some(&save), resume: None };
        let full = optimize_with(original, start, 2, params, &|_, _, _| {}, &hooks).unwrap();
        (full, saved.into_inner())
    }

    /// A run resumed from any checkpoint — after a milestone, mid-level,
    /// through JSON — ends with the same micro-mesh as one that never
    /// stopped; a checkpoint of other options is refused.
    #[test]
    fn a_resumed_run_ends_where_an_uninterrupted_one_does() {
        let original = unit_sphere();
        let staged = staged_of(&original, 16.0, 2, Directions::MaxVisibility);
        let params = resumable_params();
        let start = start_of(&staged, Directions::MaxVisibility);
        // Progressive (the shading fit at the last milestone), and at the
        // final level from the start (the fit before the first iteration).
        let flat = DiffParams { progressive: false, ..params.clone() };
        for p in [&params, &flat] {
            let (full, saved) = run_saving(&original, &start, p);
            assert_eq!(saved.len(), 5, "checkpoints at 4, 8, 12, 16, 20");
            assert!(full.shading.is_some() && full.shaded.is_some());
            let scales: Vec<f64> = full.damped.iter().map(|(s, _)| *s).collect();
            assert_eq!(scales, [0.5, 0.375, 0.25, 0.125, 0.0]);
            assert_ne!(full.damped[4].1, full.micro, "the smooth part of the change is removed");
            for json in &saved {
                let c: Checkpoint = serde_json::from_str(json).unwrap();
                let hooks = Hooks { resume: Some(&c), ..Hooks::default() };
                let out = optimize_with(&original, &start, 2, p, &|_, _, _| {}, &hooks).unwrap();
                assert_eq!(out.micro, full.micro, "resumed at iteration {}", c.iteration);
                assert_eq!(out.curve, full.curve);
                assert_eq!((out.shading, out.shaded), (full.shading.clone(), full.shaded.clone()));
                assert_eq!(out.damped, full.damped);
            }
        }
        let (_, saved) = run_saving(&original, &start, &params);
        let c: Checkpoint = serde_json::from_str(&saved[0]).unwrap();
        let other = DiffParams { seed: 1, ..params.clone() };
        let hooks = Hooks { resume: Some(&c), ..Hooks::default() };
        let e = optimize_with(&original, &start, 2, &other, &|_, _, _| {}, &hooks).unwrap_err();
        assert!(matches!(e, DiffError::Resume(_)), "{e}");
        // A shading fit's candidate that does not fit is refused, not finished.
        let c: Checkpoint = serde_json::from_str(saved.last().unwrap()).unwrap();
        assert!(c.shaded_positions.is_some() && c.shaded_d.is_some());
        let mut short = c.clone();
        short.shaded_positions.as_mut().unwrap().pop();
        let mut half = c.clone();
        half.shaded_positions = None;
        for bad in [&short, &half] {
            let hooks = Hooks { resume: Some(bad), ..Hooks::default() };
            let e =
                optimize_with(&original, &start, 2, &params, &|_, _, _| {}, &hooks).unwrap_err();
            assert!(e.to_string().contains("shading fit's candidate does not fit"), "{e}");
        }
    }

    /// The same with adaptive levels and a budget: decisions at the second
    /// milestone and at the final tuning; a run resumed after either has
    /// the same levels and ends with the same micro-mesh.
    #[test]
    fn a_resumed_lod_run_ends_where_an_uninterrupted_one_does() {
        let original = unit_sphere();
        let staged = staged_of(&original, 16.0, 2, Directions::MaxVisibility);
        let params = resumable_params();
        let visual = umesh_lod::Visual::new(&original, 6, 48);
        let target = staged.micro.base.face_count() * 16 * 3 / 5;
        let lod = Lod {
            criterion: &visual,
            gain: umesh_lod::Gain::PerTriangle,
            threshold: 1e-5,
            micro_faces: Some(target),
            levels: None,
        };
        let start = Start { lod: Some(lod), ..start_of(&staged, Directions::MaxVisibility) };
        let (full, saved) = run_saving(&original, &start, &params);
        assert_eq!(full.lod.len(), 2, "{:?}", full.lod);
        let got = full.micro.tessellate().face_count();
        assert!(got.abs_diff(target) * 100 <= target * 3, "{got} for {target}");
        assert!(full.micro.topology.levels().iter().any(|&l| l < 2));
        for json in &saved {
            let c: Checkpoint = serde_json::from_str(json).unwrap();
            let hooks = Hooks { resume: Some(&c), ..Hooks::default() };
            let out = optimize_with(&original, &start, 2, &params, &|_, _, _| {}, &hooks).unwrap();
            assert_eq!(out.micro, full.micro, "resumed at iteration {}", c.iteration);
            assert_eq!(out.lod, full.lod);
        }
    }

    /// Two nested spheres 0.5 % apart as separate parts: re-expressing the
    /// staged micro-mesh (cast onto, without its displacements) and the
    /// final recast keep every part on its own sphere.
    #[test]
    fn a_null_step_keeps_each_part_on_itself() {
        let mut original = umesh_core::sample::icosphere(32);
        let n = original.vertex_count() as u32;
        let inner = umesh_core::sample::icosphere(32);
        original.positions.extend(inner.positions.iter().map(|p| *p * 0.995));
        original.triangles.extend(inner.triangles.iter().map(|t| t.map(|i| i + n)));
        let staged = staged_of(&original, 64.0, 2, Directions::MaxVisibility);
        let params = null_params();
        let start = Start { displacements: None, ..start_of(&staged, Directions::MaxVisibility) };
        let out = optimize(&original, &start, 2, &params, &|_, _, _| {}).unwrap();
        let (m, x) = (&out.micro, out.micro.positions());
        for id in 0..m.topology.vertex_count() as u32 {
            let part = staged.parts[m.topology.origin(id).face as usize];
            let r = x[id as usize].length();
            // Parts are numbered in input order: the outer sphere first.
            let want =
                if part == staged.parts.iter().copied().min().unwrap() { 1.0 } else { 0.995 };
            assert!((r - want).abs() < 1e-3, "micro-vertex {id} of part {part}: radius {r}");
        }
    }

    /// The gradient of the whole objective — solves, tessellation, renders,
    /// L1, regularizers, pull-back — against central differences of the
    /// objective along random directions of `(Ō, D̄)`.
    #[test]
    fn half_precision_references_keep_eleven_bits() {
        let data: Vec<Vec3> = (0..97)
            .map(|i| {
                Vec3::new(i as f32 / 97.0, 0.8 * (i as f32 * 0.37).sin().abs(), 1e-3 * i as f32)
            })
            .collect();
        let img = Image { width: 97, height: 1, data };
        let mut back = Image::default();
        HalfImage::of(&img).expand_into(&mut back);
        assert_eq!((back.width, back.height, back.data.len()), (97, 1, 97));
        for (a, b) in img.data.iter().zip(&back.data) {
            for (x, y) in a.to_array().into_iter().zip(b.to_array()) {
                assert!((x - y).abs() <= x.abs() * 2f32.powi(-11) + 1e-7, "{x} {y}");
            }
        }
    }

    #[test]
    fn the_whole_chain_matches_finite_differences() {
        let original = unit_sphere();
        let staged = staged_of(&original, 16.0, 1, Directions::MaxVisibility);
        // λ = 10 for both solves: a directional step through a smoother
        // reparameterization flips fewer of the 48² pixels, whose hard
        // coverage a finite difference cannot follow (the code path is the
        // same for any λ).
        // The surface term at a weight where its gradient is a good part of
        // the whole (checked below).
        let params = DiffParams {
            views: 2,
            train_res: 48,
            lambda_disp: 10.0,
            surface_weight: 100.0,
            ..Default::default()
        };
        let points = SurfacePoints { original: &original, normals: vertex_normals(&original) };
        let base = &staged.micro.base;
        let nb = base.vertex_count();
        let sh = Sh9::default_environment();
        let render = RenderParams { width: 48, height: 48, ..Default::default() };
        let cameras = camera::training_views(2, camera::DEFAULT_FOV);
        let references = render_views(&original, &cameras, &sh, &render);
        let directions = staged.micro.directions.clone();
        let topo = &staged.micro.topology;
        let positions = staged.micro.positions();
        let onto =
            MicroSurface { topology: topo, positions: &positions, parts: Some(&staged.parts) };
        let d0: Vec<f64> = umesh_bake::bake_onto(base, &directions, topo, &onto, STAGED_BOUND)
            .into_iter()
            .map(f64::from)
            .collect();
        let tess = Tessellation::uniform(base, 1).unwrap();
        let (d, lvl) =
            new_level(&base.positions, &directions, tess, d0, (&params, Some(&points)), 0).unwrap();
        assert!(lvl.surface.as_ref().is_some_and(|s| !s.is_empty()));
        let reparam_base = reparam_of(base, params.lambda_base, Precision::Double, 0).unwrap();
        // Both image losses, at steps of 1e-4 and 3e-5: at 1e-5 the f32
        // rounding of the renders' outline blends (which every outline
        // pixel has since the renderer walks to the silhouette edge) is
        // 12 % of the L1 difference.
        for (loss, steps) in [(ImageLoss::L1, [1e-4, 3e-5]), (ImageLoss::L2, [1e-4, 3e-5])] {
            let objective = Objective {
                v_base: &base.positions,
                triangles: &base.triangles,
                cameras: &cameras,
                references: &references,
                sh: &sh,
                render: &render,
                loss,
                shell_weight: params.shell_weight,
                iso_weight: params.iso_weight,
                surface_weight: params.surface_weight,
            };
            let o0 = vec![0.0; 3 * nb];
            let d_bar0 = to_differential(lvl.reparam.as_ref(), &d, 1);
            let mut w = Work::default();
            let mut timings = DiffTimings::default();
            let mut eval = |o: &[f64], db: &[f64], w: &mut Work| {
                let t = objective
                    .evaluate(
                        &lvl,
                        Some(&reparam_base),
                        &directions,
                        (o, db),
                        &[0, 1],
                        w,
                        &mut timings,
                        0,
                    )
                    .unwrap();
                // The terms come unweighted, the gradients weighted.
                t.image
                    + params.shell_weight * t.shell
                    + params.iso_weight * t.iso
                    + params.surface_weight * t.surface
            };
            eval(&o0, &d_bar0, &mut w);
            let (g_o, g_d) = (w.g_obar.clone(), w.g_dbar.clone());
            let without = Objective { surface_weight: 0.0, ..objective };
            without
                .evaluate(
                    &lvl,
                    Some(&reparam_base),
                    &directions,
                    (&o0, &d_bar0),
                    &[0, 1],
                    &mut w,
                    &mut DiffTimings::default(),
                    0,
                )
                .unwrap();
            let norm = |g: &[f64]| g.iter().map(|x| x * x).sum::<f64>().sqrt();
            let share = norm(&g_d.iter().zip(&w.g_dbar).map(|(a, b)| a - b).collect::<Vec<_>>());
            assert!(share > 0.1 * norm(&g_d), "{loss:?}: surface term {share} of {}", norm(&g_d));
            let mut rng = SplitMix64::new(3);
            for (what, scale_o, scale_d) in
                [("offsets", 1.0, 0.0), ("displacements", 0.0, 1.0), ("both", 1.0, 1.0)]
            {
                let del_o: Vec<f64> = (0..o0.len()).map(|_| scale_o * (rng.unit() - 0.5)).collect();
                let del_d: Vec<f64> =
                    (0..d_bar0.len()).map(|_| scale_d * (rng.unit() - 0.5)).collect();
                let an: f64 =
                    g_o.iter().zip(&del_o).chain(g_d.iter().zip(&del_d)).map(|(g, d)| g * d).sum();
                let shifted = |h: f64| -> (Vec<f64>, Vec<f64>) {
                    let o = o0.iter().zip(&del_o).map(|(x, d)| x + h * d).collect();
                    let db = d_bar0.iter().zip(&del_d).map(|(x, d)| x + h * d).collect();
                    (o, db)
                };
                let mut probe = |h: f64| {
                    let (o, db) = shifted(h);
                    eval(&o, &db, &mut w)
                };
                // Larger steps change pixel coverage, smaller ones drown in
                // f32 rounding (measured at 1e-5: 12 % off with L1, 16 %
                // with L2; at 3e-5 within 0.5 % with L1).
                for h in steps {
                    let fd = (probe(h) - probe(-h)) / (2.0 * h);
                    assert!(
                        (fd - an).abs() <= 0.08 * fd.abs().max(an.abs()),
                        "{loss:?}, {what}, step {h}: finite difference {fd} vs analytic {an}"
                    );
                }
            }
        }
    }

    /// The distance of every micro-vertex of `m` to `surface`, ascending.
    fn sorted_distances(m: &MicroMesh, surface: &TriMesh) -> Vec<f32> {
        let surface = umesh_query::Surface::new(surface);
        let mut scratch = umesh_query::Scratch::default();
        let mut d: Vec<f32> = m
            .positions()
            .iter()
            .map(|p| surface.closest_point(*p, &mut scratch).unwrap().distance_squared.sqrt())
            .collect();
        d.sort_by(f32::total_cmp);
        d
    }

    /// The largest UNORM11 step of `m`'s lines.
    fn largest_step(m: &MicroMesh) -> f32 {
        m.scale
            .iter()
            .zip(&m.directions)
            .map(|(s, d)| s.abs() * d.length() / 2047.0)
            .fold(0.0, f32::max)
    }

    /// The shading fit turns the micro-mesh's normals towards the
    /// original's shading normals, moving its micro-vertices by a small
    /// fraction of an edge, deterministically; it is reported and timed.
    #[test]
    fn the_shading_fit_matches_normals_with_small_moves() {
        let original = unit_sphere();
        let staged = staged_of(&original, 16.0, 2, Directions::MaxVisibility);
        let start = start_of(&staged, Directions::MaxVisibility);
        let params = DiffParams { shading_iterations: 60, ..null_params() };
        let out = optimize(&original, &start, 2, &params, &|_, _, _| {}).unwrap();
        let fit = out.shading.clone().unwrap();
        assert_eq!((fit.iteration, fit.steps), (0, 60));
        assert!(fit.targets > staged.micro.topology.vertex_count() * 9 / 10, "{fit:?}");
        assert!(fit.loss_after < 0.8 * fit.loss_before, "{fit:?}");
        assert!(fit.moved > 0.0 && fit.moved < 0.1, "{fit:?}");
        assert!(out.timings.shading > 0.0);
        let again = optimize(&original, &start, 2, &params, &|_, _, _| {}).unwrap();
        assert_eq!(again.micro, out.micro);
        // Off, nothing is reported.
        let off = optimize(&original, &start, 2, &null_params(), &|_, _, _| {}).unwrap();
        assert!(off.shading.is_none());
    }

    /// A null run from the staged bake carries the input's shape between
    /// the micro-vertices back: every output micro-vertex lies on the
    /// original within a quantization step, not on the piecewise-linear
    /// surface through the staged micro-vertices.
    #[test]
    fn a_null_step_from_the_staged_bake_lands_on_the_input() {
        let original = unit_sphere();
        let staged = staged_of(&original, 16.0, 2, Directions::MaxVisibility);
        let start = start_of(&staged, Directions::MaxVisibility);
        let out = optimize(&original, &start, 2, &null_params(), &|_, _, _| {}).unwrap();
        let dist = sorted_distances(&out.micro, &original);
        let step = largest_step(&out.micro);
        let (median, p99) = (dist[dist.len() / 2], dist[dist.len() * 99 / 100]);
        assert!(median < 0.5 * step && p99 < step, "{median}, {p99} ({step})");
    }

    /// Started from the staged bake at its level, a step too small to move
    /// anything gives back the staged surface: re-expressing the bake on
    /// the optimizer's lines and quantizing the result onto the file's
    /// lines move no micro-vertex off it (projections did, by 5e-5 of the
    /// diagonal here: five quantization steps).
    #[test]
    fn a_null_step_from_the_staged_bake_keeps_every_micro_vertex() {
        let original = unit_sphere();
        for directions in [Directions::MaxVisibility, Directions::Normals] {
            let staged = staged_of(&original, 16.0, 2, directions);
            let params = null_params();
            let start = start_of(&staged, directions);
            let out = optimize(&original, &start, 2, &params, &|_, _, _| {}).unwrap();
            // Every output micro-vertex on the staged micro-mesh's surface
            // (it may slide along it: the lines differ).
            let q = sorted_distances(&out.micro, &staged.micro.tessellate());
            // Both are quantized, each within half a UNORM11 step of its
            // bounds (refitted bounds can be a little wider).
            let step = largest_step(&staged.micro);
            // Resampling a piecewise-linear surface at slid points leaves a
            // second-order residue: the median within one step, 90 % within
            // five.
            let (median, p90) = (q[q.len() / 2], q[q.len() * 9 / 10]);
            assert!(median < step && p90 < 5.0 * step, "{directions:?}: {median}, {p90} ({step})");
        }
    }
}
