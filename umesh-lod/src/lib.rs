//! umesh-lod: adaptive level of detail — which base faces of a micro-mesh
//! deserve another subdivision level (Dou et al. 2024, §3.4.3, Algorithm 1;
//! DESIGN.md §6).
//!
//! A [`Criterion`] measures an error per base face of a tessellated
//! micro-mesh. Measured at two levels, it gives each face a *gain*: by
//! default the error that level ℓ removes per micro-triangle it adds
//! ([`Gain::PerTriangle`]), or the paper's `r_f = (δ^{ℓ−1} − δ^ℓ) /
//! δ^{ℓ−1}`, the share of the face's error it removes ([`Gain::Relative`]).
//! A face whose gain from ℓ − 1 to ℓ is below the threshold `τ` is not worth
//! level ℓ: it keeps ℓ − 1 and stops there. Where every level's gain is
//! known ([`GainTable`]), gains per micro-triangle go one step further: a
//! face takes the level that minimizes its error plus `τ` per
//! micro-triangle, which looks past a level that gains little before one
//! that gains much.
//! Three criteria implement the trait:
//!
//! - [`Visual`] (Algorithm 1): the micro-mesh is hard-rasterized from the
//!   training views; each pixel's L1 error against the original's render
//!   goes to the base face of the triangle it shows. One rasterization per
//!   view and level serves every face (triangle ids → base faces).
//! - [`Chamfer`]: the geometric criterion of the paper's ablation, the
//!   area-weighted two-sided distance between the micro-mesh and the
//!   original, attributed to base faces.
//! - [`Uniform`]: every face gains the same from a level (every face
//!   reaches the top level, or none does).
//!
//! A [`GainTable`] holds the gains of every face at every level; it turns a
//! threshold into a level assignment (repaired so that neighbours differ by
//! at most one, [`umesh_subdiv::repair_levels`]), and a micro-face budget
//! into the threshold whose assignment lands nearest to it (bisection).
//! The renderer knows nothing of micro-meshes: the criteria map its
//! triangle ids back to base faces with the tessellation's face index.
//!
//! # Example
//!
//! ```
//! use umesh_core::{sample::icosphere, vertex_normals, MicroTopology};
//! use umesh_lod::{uniform_level_errors, Chamfer, Criterion, Gain, GainTable};
//!
//! // A faceted base of a sphere, with zero displacement: finer levels do
//! // not bring it closer to the sphere, so no face needs them.
//! let base = icosphere(1);
//! let sphere = icosphere(4);
//! let topo = MicroTopology::uniform(&base, 3).unwrap();
//! let d = vec![0.0f32; topo.vertex_count()];
//! let chamfer = Chamfer::new(&sphere);
//! let errors = uniform_level_errors(&chamfer, &base, &vertex_normals(&base), &d, 3).unwrap();
//! let table = GainTable::from_level_errors(&errors, Gain::Relative, chamfer.scale());
//! assert!(table.levels(&base, 0.05).iter().all(|&l| l == 0));
//! ```
#![deny(missing_docs)]
#![deny(clippy::unwrap_used, clippy::expect_used, clippy::panic, clippy::missing_panics_doc)]

mod criteria;
mod table;

pub use criteria::{Chamfer, Uniform, Visual};
pub use table::{BudgetError, Choice, GainTable, micro_face_count, nearest, thresholds};

use glam::Vec3;
use serde::Serialize;
use umesh_core::{LevelError, MicroTopology, TriMesh};
use umesh_subdiv::{Saved, Tessellation, resample};

/// A tessellated micro-mesh as a criterion sees it.
#[derive(Clone, Copy, Debug)]
pub struct Tessellated<'a> {
    /// The micro-triangles and their (displaced) vertices.
    pub mesh: &'a TriMesh,
    /// The base face of every micro-triangle.
    pub faces: &'a [u32],
    /// Base faces.
    pub base_faces: usize,
}

/// A per-base-face error of a tessellated micro-mesh (lower is better).
pub trait Criterion: Sync {
    /// The criterion's name (`visual`, `chamfer`, `uniform`).
    fn name(&self) -> &'static str;

    /// The error of every base face of `micro` (`micro.base_faces`
    /// entries, each ≥ 0).
    fn face_errors(&self, micro: &Tessellated<'_>) -> Vec<f64>;

    /// The error of a micro-mesh wrong by one unit everywhere (the
    /// original's covered pixels, its area): what [`Gain::PerTriangle`]
    /// divides by, so that thresholds mean the same on every mesh.
    fn scale(&self) -> f64;
}

/// How a face's improvement from one level to the next is measured.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Gain {
    /// The error removed per added micro-triangle,
    /// `(δ^{ℓ−1} − δ^ℓ) · F / (scale · added)` (F base faces): thresholds
    /// then compare the same thing at every level and on every face, so a
    /// budget goes where it removes the most error per micro-triangle. The
    /// default: at equal size it measured 0.1–0.9 dB above the paper's
    /// relative gain (BENCHMARKS.md, LOD).
    #[default]
    PerTriangle,
    /// The paper's `r_f = (δ^{ℓ−1} − δ^ℓ) / δ^{ℓ−1}` (Algorithm 1).
    Relative,
}

impl Gain {
    /// The name used on the command line and in reports.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::PerTriangle => "per-triangle",
            Self::Relative => "relative",
        }
    }

    /// Each face's gain from errors `coarse` to `fine` with `added` more
    /// micro-triangles, for a criterion of `scale`. A face with no error at
    /// either level (not seen, or exact) gets `f32::MIN`: nothing shows it
    /// gains, so it stops at any threshold above `-∞` rather than moving
    /// with every face whose gain is exactly 0.
    ///
    /// # Panics
    /// When the lengths differ.
    #[must_use]
    pub fn of(self, coarse: &[f64], fine: &[f64], added: &[f64], scale: f64) -> Vec<f32> {
        assert!(
            coarse.len() == fine.len() && fine.len() == added.len(),
            "one error and count per face at both levels"
        );
        let faces = coarse.len() as f64;
        coarse
            .iter()
            .zip(fine)
            .zip(added)
            .map(|((&c, &f), &a)| {
                if !(c > 0.0 && c.is_finite() && f.is_finite()) {
                    return f32::MIN;
                }
                match self {
                    Self::Relative => ((c - f) / c) as f32,
                    Self::PerTriangle => ((c - f) * faces / (scale * a.max(1.0))) as f32,
                }
            })
            .collect()
    }
}

/// The criteria, for configuration.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum LodKind {
    /// Every face at the same level (no adaptation).
    #[default]
    Uniform,
    /// The visual criterion (Algorithm 1).
    Visual,
    /// The Chamfer-distance criterion.
    Chamfer,
}

impl LodKind {
    /// The name used on the command line and in reports.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::Uniform => "uniform",
            Self::Visual => "visual",
            Self::Chamfer => "chamfer",
        }
    }
}

/// The micro-mesh of `topology` with displacements `d`, tessellated:
/// `(S P) + (S N) d` with its triangles and their base faces.
fn tessellate(
    base: &TriMesh,
    directions: &[Vec3],
    topology: MicroTopology,
    d: &[f32],
) -> (TriMesh, Vec<u32>) {
    let tess = Tessellation::from_topology(topology);
    let mut positions = vec![Vec3::ZERO; tess.vertex_count()];
    tess.forward(&base.positions, directions, d, &mut Saved::default(), &mut positions);
    (TriMesh::new(positions, tess.triangles().to_vec()), tess.triangle_faces().to_vec())
}

/// `criterion`'s face errors of the uniform tessellations at levels
/// `0..=max_level` of one displacement field `d`, given on the uniform
/// `max_level` topology of `base` (its level-ℓ prefix is the level-ℓ
/// field: ids are level-major). Entry ℓ holds level ℓ's errors.
///
/// # Errors
/// When `max_level` is above the maximum or `base` has bad faces.
///
/// # Panics
/// When `d` is not one value per micro-vertex of that topology, or
/// `directions` not one per base vertex.
pub fn uniform_level_errors(
    criterion: &dyn Criterion,
    base: &TriMesh,
    directions: &[Vec3],
    d: &[f32],
    max_level: u8,
) -> Result<Vec<Vec<f64>>, LevelError> {
    let top = MicroTopology::uniform(base, max_level)?;
    assert_eq!(d.len(), top.vertex_count(), "one displacement per micro-vertex");
    (0..=max_level)
        .map(|level| {
            let topo = MicroTopology::uniform(base, level)?;
            let n = topo.vertex_count();
            let (mesh, faces) = tessellate(base, directions, topo, &d[..n]);
            Ok(criterion.face_errors(&Tessellated {
                mesh: &mesh,
                faces: &faces,
                base_faces: base.face_count(),
            }))
        })
        .collect()
}

/// The gain of each face in `lower` from one level below its level in
/// `topology` to its level there, with `d` on `topology` (the coarser
/// field is `d` resampled: the fine field's values at the coarse points).
/// Faces not in `lower` (and faces at level 0) get `f32::INFINITY`.
///
/// # Errors
/// When lowering those faces makes an illegal assignment (a lowered face
/// two levels below a neighbour).
///
/// # Panics
/// When `lower` or `d` do not match `topology`.
pub fn lowering_gains(
    criterion: &dyn Criterion,
    gain: Gain,
    base: &TriMesh,
    directions: &[Vec3],
    topology: &MicroTopology,
    d: &[f32],
    lower: &[bool],
) -> Result<Vec<f32>, LevelError> {
    let levels = topology.levels();
    assert_eq!(lower.len(), levels.len(), "one flag per base face");
    let coarse_levels: Vec<u8> =
        levels.iter().zip(lower).map(|(&l, &x)| if x { l.saturating_sub(1) } else { l }).collect();
    let coarse = MicroTopology::new(base, coarse_levels)?;
    let dc = resample(topology, d, &coarse);
    let nf = base.face_count();
    // Errors and micro-triangles per face.
    let errors = |topo: MicroTopology, d: &[f32]| {
        let (mesh, faces) = tessellate(base, directions, topo, d);
        let mut count = vec![0.0f64; nf];
        for &f in &faces {
            count[f as usize] += 1.0;
        }
        let e = criterion.face_errors(&Tessellated { mesh: &mesh, faces: &faces, base_faces: nf });
        (e, count)
    };
    let (fine, n_fine) = errors(topology.clone(), d);
    let (coarse, n_coarse) = errors(coarse, &dc);
    let added: Vec<f64> = n_fine.iter().zip(&n_coarse).map(|(a, b)| a - b).collect();
    let mut g = gain.of(&coarse, &fine, &added, criterion.scale());
    for (f, gain) in g.iter_mut().enumerate() {
        if !lower[f] || levels[f] == 0 {
            *gain = f32::INFINITY;
        }
    }
    Ok(g)
}

/// Options of adaptive levels of detail.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct LodParams {
    /// The criterion ([`LodKind::Uniform`]: every face at the top level).
    pub criterion: LodKind,
    /// How gains are measured.
    pub gain: Gain,
    /// The threshold `τ` on a face's gain (used without `micro_faces`).
    pub threshold: f32,
    /// A micro-face budget: the threshold is the one whose assignment lands
    /// nearest to it, within [`LodParams::BUDGET_TOLERANCE`].
    pub micro_faces: Option<usize>,
    /// Views of the visual criterion.
    pub views: usize,
    /// Image size of the visual criterion.
    pub resolution: u32,
}

impl Default for LodParams {
    fn default() -> Self {
        Self {
            criterion: LodKind::Uniform,
            gain: Gain::PerTriangle,
            threshold: Self::DEFAULT_THRESHOLD,
            micro_faces: None,
            views: Visual::DEFAULT_VIEWS,
            resolution: Visual::DEFAULT_RESOLUTION,
        }
    }
}

/// An option of [`LodParams`] out of range.
#[derive(Debug, thiserror::Error, PartialEq)]
#[non_exhaustive]
pub enum LodParamError {
    /// The threshold is not finite.
    #[error("LOD threshold {0} is not a finite number")]
    Threshold(f32),
    /// A budget of no micro-faces.
    #[error("a micro-face budget must be at least 1")]
    Budget,
    /// Views or resolution of the visual criterion out of range.
    #[error(
        "the visual LOD criterion needs 1..=1024 views of 16..=4096 pixels ({views} views of {resolution} given)"
    )]
    Views {
        /// Views given.
        views: usize,
        /// Resolution given.
        resolution: u32,
    },
}

impl LodParams {
    /// Default threshold `τ` (BENCHMARKS.md, LOD).
    pub const DEFAULT_THRESHOLD: f32 = 3e-6;
    /// How far the micro-face count may land from a budget (relative).
    pub const BUDGET_TOLERANCE: f64 = 0.03;

    /// Whether levels adapt (a criterion other than uniform, or a budget).
    #[must_use]
    pub fn adaptive(&self) -> bool {
        self.criterion != LodKind::Uniform || self.micro_faces.is_some()
    }

    /// Checks every option.
    ///
    /// # Errors
    /// The first option out of range.
    pub fn validate(&self) -> Result<(), LodParamError> {
        if !self.threshold.is_finite() {
            return Err(LodParamError::Threshold(self.threshold));
        }
        if self.micro_faces == Some(0) {
            return Err(LodParamError::Budget);
        }
        if !(1..=1024).contains(&self.views) || !(16..=4096).contains(&self.resolution) {
            return Err(LodParamError::Views { views: self.views, resolution: self.resolution });
        }
        Ok(())
    }

    /// The criterion of these options for `original` (normalized like the
    /// micro-meshes it will judge).
    #[must_use]
    pub fn criterion_for(&self, original: &TriMesh) -> Box<dyn Criterion> {
        match self.criterion {
            LodKind::Uniform => Box::new(Uniform),
            LodKind::Visual => Box::new(Visual::new(original, self.views, self.resolution)),
            LodKind::Chamfer => Box::new(Chamfer::new(original)),
        }
    }
}
