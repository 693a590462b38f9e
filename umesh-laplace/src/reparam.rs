//! The reparameterization value: `A = c₀I + c₁L` with its Cholesky factor,
//! mapping parameters to their "differential" coordinates and back
//! (Nicolet et al. 2021, §4–5).
//!
//! `to_differential(x) = A x`; `from_differential(u) = A⁻¹ u`; and because
//! `A` is symmetric the gradient pull-back through `x = A⁻¹u` is
//! `∂Φ/∂u = A⁻¹ ∂Φ/∂x`, the same solve ([`Reparam::pull_back`]).
//!
//! Multi-column data is row-major `n × k` (`[x₀ y₀ z₀ x₁ y₁ z₁ …]`, the
//! memory layout of `[DVec3]`), so per-vertex vectors need no transposition.

use crate::Error;
use crate::laplacian::{Pattern, Weights, edge_weights};
use crate::supernodal::{SolveScratch, Supernodal};
use faer::Side;
use faer::sparse::linalg::SupernodalThreshold;
use faer::sparse::linalg::cholesky::{
    CholeskySymbolicParams, SymbolicCholesky, SymmetricOrdering, factorize_symbolic_cholesky,
};
use faer::sparse::{SparseColMatRef, SymbolicSparseColMatRef};
use glam::{DVec3, Vec3};
use umesh_core::TriMesh;

/// Which matrix is factorized.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Form {
    /// `A = I + λL`, λ ≥ 0 (the micro-mesh paper's form).
    Lambda(f64),
    /// `A = (1 − α)I + αL`, α ∈ [0, 1) (large-steps' `alpha` form).
    Alpha(f64),
}

impl Form {
    fn coefficients(self) -> Result<(f64, f64), Error> {
        match self {
            Form::Lambda(l) if l >= 0.0 && l.is_finite() => Ok((1.0, l)),
            Form::Alpha(a) if (0.0..1.0).contains(&a) => Ok((1.0 - a, a)),
            Form::Lambda(l) => Err(Error::Lambda { lambda: l }),
            Form::Alpha(a) => Err(Error::Alpha { alpha: a }),
        }
    }
}

/// Options of [`Reparam::new`].
#[derive(Clone, Debug, PartialEq)]
pub struct ReparamParams {
    /// Laplacian weights.
    pub weights: Weights,
    /// Matrix form and its coefficient.
    pub form: Form,
    /// Factorize and solve on rayon's threads, concurrently over disjoint
    /// subtrees of the elimination tree (the module docs of `supernodal`);
    /// `false` runs everything on the calling thread.
    pub parallel: bool,
    /// The precision the factor is kept and solved in.
    pub precision: Precision,
}

impl Default for ReparamParams {
    fn default() -> Self {
        Self {
            weights: Weights::Cotangent,
            form: Form::Lambda(10.0),
            parallel: true,
            precision: Precision::Double,
        }
    }
}

/// The precision of a factor and of its solves.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Precision {
    /// `f64` throughout.
    #[default]
    Double,
    /// Factorized in `f64`, then kept in `f32` and solved in `f32`: half the
    /// factor's memory, and a solve, which is bound by reading the factor,
    /// reads half as much. The right-hand side is rounded to `f32` and the
    /// result widened back, so a solve is accurate to about `1e-7`
    /// relative instead of `1e-15` (tested to `2e-6`). For solves that
    /// steer an optimization, whose step is far larger than that.
    Single,
}

/// The factor's values, in the precision of [`ReparamParams::precision`].
enum Factor {
    Double(Vec<f64>),
    Single(Vec<f32>),
}

/// `A = c₀I + c₁L` of one mesh topology, factorized.
pub struct Reparam {
    pattern: Pattern,
    params: ReparamParams,
    coefficients: (f64, f64),
    weights: Vec<f64>,
    values: Vec<f64>,
    symbolic: SymbolicCholesky<usize>,
    supernodal: Supernodal,
    factor: Factor,
    /// Whether the factor holds the factorization of `values` (false after a
    /// failed refactorization: solves are refused).
    factored: bool,
}

impl std::fmt::Debug for Reparam {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Reparam")
            .field("n", &self.pattern.n)
            .field("nnz", &self.pattern.nnz())
            .field("factor_nnz", &self.supernodal.len_val())
            .field("params", &self.params)
            .finish()
    }
}

impl Reparam {
    /// Builds the pattern, the symbolic analysis and every buffer for
    /// `mesh`'s topology, then factorizes at `mesh`'s positions.
    ///
    /// # Errors
    /// An invalid parameter or mesh, or a matrix that is not positive definite.
    pub fn new(mesh: &TriMesh, params: &ReparamParams) -> Result<Self, Error> {
        let coefficients = params.form.coefficients()?;
        if coefficients.0 <= 0.0 && params.weights == Weights::Uniform {
            return Err(Error::Alpha { alpha: 1.0 });
        }
        let n = mesh.positions.len();
        if let Some(f) = mesh.triangles.iter().position(|t| t.iter().any(|&i| i as usize >= n)) {
            return Err(Error::IndexOutOfRange { face: f });
        }
        let pattern = Pattern::new(mesh);
        // AMD: geometric nested dissection was tried and gave the same fill
        // (±2%) and no faster factorization or solve on icospheres of 100k
        // and 655k vertices (ARCHITECTURE.md). Always supernodal: the
        // numeric factorization and the solves are ours (`supernodal`).
        let symbolic = factorize_symbolic_cholesky(
            pattern_ref(&pattern),
            Side::Lower,
            SymmetricOrdering::Amd,
            CholeskySymbolicParams {
                supernodal_flop_ratio_threshold: SupernodalThreshold::FORCE_SUPERNODAL,
                ..Default::default()
            },
        )
        .map_err(|e| Error::Factorization(format!("{e:?}")))?;
        let threads = if params.parallel { rayon::current_num_threads() } else { 1 };
        let supernodal = Supernodal::new(&symbolic, &pattern.col_ptr, &pattern.row_idx, threads)?;
        let mut this = Self {
            weights: vec![0.0; pattern.edges.len()],
            values: vec![0.0; pattern.nnz()],
            factor: match params.precision {
                Precision::Double => Factor::Double(vec![0.0; supernodal.len_val()]),
                Precision::Single => Factor::Single(Vec::new()),
            },
            pattern,
            params: params.clone(),
            coefficients,
            symbolic,
            supernodal,
            factored: false,
        };
        this.refactor(&mesh.positions)?;
        Ok(this)
    }

    /// Matrix order.
    #[must_use]
    pub fn len(&self) -> usize {
        self.pattern.n
    }

    /// Whether the matrix is empty (a mesh without vertices).
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.pattern.n == 0
    }

    /// Stored entries of `A` and of its Cholesky factor.
    #[must_use]
    pub fn nnz(&self) -> (usize, usize) {
        (self.pattern.nnz(), self.supernodal.len_val())
    }

    /// Refills `A` from new positions of the same mesh and refactorizes
    /// numerically, reusing the symbolic analysis and every buffer.
    ///
    /// # Errors
    /// A position count that does not match, a non-finite position, or a
    /// matrix that is not positive definite.
    pub fn refactor(&mut self, positions: &[Vec3]) -> Result<(), Error> {
        // Whatever fails below, the old factor no longer matches the
        // positions the caller meant: refuse solves until a success.
        self.factored = false;
        if positions.len() != self.pattern.n {
            return Err(Error::TopologyMismatch { expected: self.pattern.n, got: positions.len() });
        }
        if let Some(v) = positions.iter().position(|p| !p.is_finite()) {
            return Err(Error::NonFiniteVertex { vertex: v });
        }
        edge_weights(&self.pattern, positions, self.params.weights, &mut self.weights);
        let (c0, c1) = self.coefficients;
        self.pattern.fill(&self.weights, c0, c1, &mut self.values);
        self.factorize()
    }

    fn factorize(&mut self) -> Result<(), Error> {
        self.factored = false;
        let pivot = |column| Error::NotPositiveDefinite { column };
        match &mut self.factor {
            Factor::Double(l) => self.supernodal.factorize(&self.values, l).map_err(pivot)?,
            Factor::Single(single) => {
                // The old single factor goes first, so that at most the
                // double factor and one single copy are alive.
                *single = Vec::new();
                let mut l = vec![0.0; self.supernodal.len_val()];
                self.supernodal.factorize(&self.values, &mut l).map_err(pivot)?;
                #[allow(clippy::cast_possible_truncation)]
                single.extend(l.iter().map(|&v| v as f32));
            }
        }
        self.factored = true;
        Ok(())
    }

    /// Whether a solve can run: the last (re)factorization succeeded.
    #[must_use]
    pub fn is_factored(&self) -> bool {
        self.factored
    }

    /// faer's symbolic analysis (ordering, supernodes) the factor is laid
    /// out by, and the factor's values (empty under [`Precision::Single`]:
    /// see [`Reparam::factor_single`]).
    #[must_use]
    pub fn factor(&self) -> (&SymbolicCholesky<usize>, &[f64]) {
        let values = match &self.factor {
            Factor::Double(l) => l.as_slice(),
            Factor::Single(_) => &[],
        };
        (&self.symbolic, values)
    }

    /// The factor's values under [`Precision::Single`] (empty under
    /// `Double`), laid out as [`Reparam::factor`]'s.
    #[must_use]
    pub fn factor_single(&self) -> &[f32] {
        match &self.factor {
            Factor::Double(_) => &[],
            Factor::Single(l) => l,
        }
    }

    /// The matrix `A` (full symmetric storage).
    #[must_use]
    pub fn matrix(&self) -> SparseColMatRef<'_, usize, f64> {
        SparseColMatRef::new(pattern_ref(&self.pattern), &self.values)
    }

    /// `out = A x` for row-major `n × k` data.
    ///
    /// # Panics
    /// When the lengths are not `n · k`.
    pub fn to_differential(&self, x: &[f64], k: usize, out: &mut [f64]) {
        let n = self.pattern.n;
        assert!(x.len() == n * k && out.len() == n * k, "expected {n} × {k} values");
        let (cp, ri, v) = (&self.pattern.col_ptr, &self.pattern.row_idx, &self.values);
        // A is symmetric: row j of A x gathers over column j.
        for j in 0..n {
            let o = &mut out[j * k..(j + 1) * k];
            o.fill(0.0);
            for p in cp[j]..cp[j + 1] {
                let (i, a) = (ri[p], v[p]);
                for c in 0..k {
                    o[c] += a * x[i * k + c];
                }
            }
        }
    }

    /// `u ← A⁻¹ u` for row-major `n × k` data, in buffers the solver keeps
    /// between calls (see [`Reparam::from_differential_with`] for
    /// caller-owned ones).
    ///
    /// # Errors
    /// [`Error::NotFactored`] after a failed refactorization (nothing is
    /// written), [`Error::Length`] when the length is not `n · k`.
    pub fn from_differential(&self, u: &mut [f64], k: usize) -> Result<(), Error> {
        self.solve(u, k, None)
    }

    /// [`Reparam::from_differential`] in caller-owned buffers (one per
    /// thread; reused, so a loop of solves allocates nothing after the
    /// first).
    ///
    /// # Errors
    /// As [`Reparam::from_differential`].
    pub fn from_differential_with(
        &self,
        u: &mut [f64],
        k: usize,
        scratch: &mut SolveScratch,
    ) -> Result<(), Error> {
        self.solve(u, k, Some(scratch))
    }

    fn solve(
        &self,
        u: &mut [f64],
        k: usize,
        scratch: Option<&mut SolveScratch>,
    ) -> Result<(), Error> {
        let n = self.pattern.n;
        if !self.factored {
            return Err(Error::NotFactored);
        }
        if u.len() != n * k {
            return Err(Error::Length { expected: n * k, got: u.len(), rows: n, columns: k });
        }
        if k == 0 || n == 0 {
            return Ok(());
        }
        match &self.factor {
            Factor::Double(l) => self.supernodal.solve(l, u, k, scratch),
            Factor::Single(l) => self.supernodal.solve(l, u, k, scratch),
        }
        Ok(())
    }

    /// The gradient with respect to `u` of a loss of `x = A⁻¹u`, given the
    /// gradient with respect to `x`, in place: `g ← A⁻¹ g` (A is symmetric).
    ///
    /// # Errors
    /// As [`Reparam::from_differential`].
    pub fn pull_back(&self, g: &mut [f64], k: usize) -> Result<(), Error> {
        self.from_differential(g, k)
    }

    /// [`Reparam::pull_back`] in caller-owned buffers.
    ///
    /// # Errors
    /// As [`Reparam::from_differential`].
    pub fn pull_back_with(
        &self,
        g: &mut [f64],
        k: usize,
        scratch: &mut SolveScratch,
    ) -> Result<(), Error> {
        self.from_differential_with(g, k, scratch)
    }

    /// [`Reparam::to_differential`] for per-vertex vectors.
    pub fn to_differential_vec3(&self, x: &[DVec3], out: &mut [DVec3]) {
        self.to_differential(bytemuck::cast_slice(x), 3, bytemuck::cast_slice_mut(out));
    }

    /// [`Reparam::from_differential`] for per-vertex vectors.
    ///
    /// # Errors
    /// As [`Reparam::from_differential`].
    pub fn from_differential_vec3(&self, u: &mut [DVec3]) -> Result<(), Error> {
        self.from_differential(bytemuck::cast_slice_mut(u), 3)
    }
}

fn pattern_ref(p: &Pattern) -> SymbolicSparseColMatRef<'_, usize> {
    SymbolicSparseColMatRef::new_checked(p.n, p.n, &p.col_ptr, None, &p.row_idx)
}

#[cfg(test)]
mod tests {
    use super::*;
    use umesh_core::zoo;

    #[test]
    fn every_zoo_mesh_solves_exactly() {
        for (name, mesh) in zoo::all() {
            for weights in [Weights::Uniform, Weights::Cotangent] {
                let params =
                    ReparamParams { weights, form: Form::Lambda(5.0), ..Default::default() };
                let r = Reparam::new(&mesh, &params).unwrap_or_else(|e| panic!("{name}: {e}"));
                let n = r.len();
                let b: Vec<f64> = (0..2 * n).map(|i| (0.3 * i as f64).cos()).collect();
                let mut x = b.clone();
                r.from_differential(&mut x, 2).unwrap();
                let mut ax = vec![0.0; 2 * n];
                r.to_differential(&x, 2, &mut ax);
                let res = ax.iter().zip(&b).map(|(a, b)| (a - b).powi(2)).sum::<f64>().sqrt();
                let norm = b.iter().map(|v| v * v).sum::<f64>().sqrt();
                assert!(res <= 1e-10 * norm, "{name} {weights:?}: {res}");
            }
        }
    }

    /// Single precision: every zoo mesh and a sphere large enough for
    /// faer's dense kernels (diagonal blocks of 64 columns and more) solve
    /// to `f32` accuracy, through the one-, three- and grouped five-column
    /// paths; the factor is kept once, in `f32`.
    #[test]
    fn single_precision_solves_to_single_accuracy() {
        let sphere = ("icosphere 48", umesh_core::sample::icosphere(48));
        for (name, mesh) in zoo::all().into_iter().chain([sphere]) {
            for lambda in [1.0, 10.0] {
                let double = ReparamParams { form: Form::Lambda(lambda), ..Default::default() };
                let single = ReparamParams { precision: Precision::Single, ..double.clone() };
                let d = Reparam::new(&mesh, &double).unwrap_or_else(|e| panic!("{name}: {e}"));
                let s = Reparam::new(&mesh, &single).unwrap_or_else(|e| panic!("{name}: {e}"));
                assert_eq!(d.nnz(), s.nnz());
                assert!(s.factor().1.is_empty() && d.factor_single().is_empty());
                assert_eq!(s.factor_single().len(), d.factor().1.len());
                let n = d.len();
                for k in [1, 3, 5] {
                    let b: Vec<f64> = (0..k * n).map(|i| (0.37 * i as f64).sin() + 0.5).collect();
                    let (mut x, mut y) = (b.clone(), b.clone());
                    d.from_differential(&mut x, k).unwrap();
                    s.from_differential(&mut y, k).unwrap();
                    let scale = x.iter().fold(0.0f64, |m, v| m.max(v.abs()));
                    let err = x.iter().zip(&y).map(|(p, q)| (p - q).abs()).fold(0.0, f64::max);
                    assert!(err <= 2e-6 * scale, "{name} λ {lambda} k {k}: {err} of {scale}");
                    if n > 1000 {
                        assert!(err > 1e-12 * scale, "{name}: the single solve ran in f64");
                    }
                }
            }
        }
    }

    /// The optimizer may hold one per parameter tensor across threads.
    #[test]
    fn a_failed_refactorization_refuses_solves_until_a_success() {
        let mesh = umesh_core::sample::icosphere(6);
        let mut r = Reparam::new(&mesh, &ReparamParams::default()).unwrap();
        let b: Vec<f64> = (0..3 * r.len()).map(|i| (0.2 * i as f64).sin()).collect();
        let (mut x, mut y) = (b.clone(), b.clone());
        r.from_differential(&mut x, 3).unwrap();
        let mut scratch = SolveScratch::default();
        r.from_differential_with(&mut y, 3, &mut scratch).unwrap();
        assert_eq!(x, y, "caller-owned buffers solve the same");
        let mut z = b.clone();
        r.from_differential_with(&mut z, 3, &mut scratch).unwrap();
        assert_eq!(x, z, "reused buffers solve the same");
        assert_eq!(
            r.from_differential(&mut x[1..], 3),
            Err(Error::Length {
                expected: 3 * r.len(),
                got: 3 * r.len() - 1,
                rows: r.len(),
                columns: 3
            })
        );

        let mut bad = mesh.positions.clone();
        bad[5].y = f32::NAN;
        assert!(r.refactor(&bad).is_err());
        assert!(!r.is_factored());
        let mut w = b.clone();
        assert_eq!(r.from_differential(&mut w, 3), Err(Error::NotFactored));
        assert_eq!(w, b, "a refused solve writes nothing");
        assert_eq!(r.pull_back_with(&mut w, 3, &mut scratch), Err(Error::NotFactored));
        assert!(r.refactor(&mesh.positions[1..]).is_err());
        assert_eq!(r.from_differential(&mut w, 3), Err(Error::NotFactored));
        r.refactor(&mesh.positions).unwrap();
        r.from_differential(&mut w, 3).unwrap();
        assert_eq!(w, y);
    }

    #[test]
    fn reparam_is_send_and_sync() {
        fn send_sync<T: Send + Sync>() {}
        send_sync::<Reparam>();
    }

    /// No vertices, and many isolated vertices (identity rows: a forest of
    /// one-column trees) beside a connected sphere.
    #[test]
    fn empty_meshes_and_isolated_vertices_solve() {
        let r = Reparam::new(&TriMesh::default(), &ReparamParams::default()).unwrap();
        assert!(r.is_empty());
        r.from_differential(&mut [], 3).unwrap();
        let mut mesh = umesh_core::sample::icosphere(12);
        let n0 = mesh.positions.len();
        mesh.positions.extend((0..2000).map(|i| Vec3::splat(i as f32)));
        let r = Reparam::new(&mesh, &ReparamParams::default()).unwrap();
        let b: Vec<f64> = (0..3 * r.len()).map(|i| (0.1 * i as f64).sin()).collect();
        let mut x = b.clone();
        r.from_differential(&mut x, 3).unwrap();
        assert_eq!(x[3 * n0..], b[3 * n0..], "identity rows");
        let mut ax = vec![0.0; x.len()];
        r.to_differential(&x, 3, &mut ax);
        let res = ax.iter().zip(&b).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        assert!(res < 1e-10, "residual {res}");
    }

    #[test]
    fn bad_parameters_and_meshes_are_errors() {
        let m = zoo::cube();
        let p = |form| ReparamParams { form, ..Default::default() };
        assert!(matches!(Reparam::new(&m, &p(Form::Lambda(-1.0))), Err(Error::Lambda { .. })));
        assert!(matches!(Reparam::new(&m, &p(Form::Alpha(1.0))), Err(Error::Alpha { .. })));
        let mut r = Reparam::new(&m, &p(Form::Lambda(1.0))).unwrap();
        assert_eq!(r.refactor(&[Vec3::ZERO]), Err(Error::TopologyMismatch { expected: 8, got: 1 }));
        let mut bad = m.positions.clone();
        bad[3] = Vec3::NAN;
        assert!(matches!(r.refactor(&bad), Err(Error::NonFiniteVertex { vertex: 3 })));
    }

    #[test]
    fn an_indefinite_matrix_names_its_column() {
        // λ < 0 is rejected as a parameter, so drive the factorization with an
        // indefinite matrix directly: negate one diagonal entry.
        let mesh = zoo::cube();
        let mut r = Reparam::new(&mesh, &ReparamParams::default()).unwrap();
        let d = r.pattern.diag[5];
        r.values[d] = -1.0;
        match r.factorize() {
            Err(Error::NotPositiveDefinite { column }) => assert!(column < 8),
            other => panic!("expected NotPositiveDefinite, got {other:?}"),
        }
    }
}
