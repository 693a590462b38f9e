//! Property tests of the Laplacian and the reparameterization over randomly
//! perturbed meshes of the zoo and icospheres: symmetry, zero row sums,
//! positive semidefiniteness, solve residuals, refactorization against a
//! fresh factorization, and the gradient pull-back against finite
//! differences.

use glam::Vec3;
use proptest::prelude::*;
use umesh_core::{TriMesh, sample, zoo};
use umesh_laplace::{Form, Reparam, ReparamParams, Weights, laplacian};

fn meshes() -> Vec<TriMesh> {
    let mut v: Vec<TriMesh> = zoo::all().into_iter().map(|(_, m)| m).collect();
    v.push(sample::icosphere(3));
    v
}

fn perturbed(mesh: &TriMesh, seed: u64, amount: f32) -> TriMesh {
    let mut m = mesh.clone();
    let mut s = seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1;
    let mut next = || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        (s >> 11) as f32 / (1u64 << 53) as f32 - 0.5
    };
    for p in &mut m.positions {
        *p += Vec3::new(next(), next(), next()) * amount;
    }
    m
}

fn weights() -> impl Strategy<Value = Weights> {
    prop_oneof![Just(Weights::Uniform), Just(Weights::Cotangent)]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    #[test]
    fn laplacian_is_symmetric_psd_with_zero_row_sums(which in 0usize..14, seed in any::<u64>(), w in weights()) {
        let mesh = perturbed(&meshes()[which], seed, 0.2);
        let l = laplacian(&mesh, w).to_dense();
        let n = mesh.vertex_count();
        let scale = (0..n).map(|i| l[(i, i)].abs()).fold(1.0, f64::max);
        for i in 0..n {
            let mut sum = 0.0;
            for j in 0..n {
                prop_assert_eq!(l[(i, j)], l[(j, i)]);
                sum += l[(i, j)];
            }
            prop_assert!(sum.abs() <= 1e-10 * scale);
        }
        // xᵀLx ≥ 0 for random x.
        for k in 0..4u64 {
            let x: Vec<f64> = (0..n).map(|i| ((i as f64 + 1.0) * (k as f64 + 0.37) * 12.9898).sin()).collect();
            let q: f64 = (0..n).map(|i| (0..n).map(|j| x[i] * l[(i, j)] * x[j]).sum::<f64>()).sum();
            prop_assert!(q >= -1e-9 * scale * n as f64, "xᵀLx = {}", q);
        }
    }

    #[test]
    fn solves_refactors_and_pullbacks_are_exact(which in 0usize..14, seed in any::<u64>(), w in weights(), lambda in 0.0f64..50.0) {
        let base = meshes()[which].clone();
        let params = ReparamParams { weights: w, form: Form::Lambda(lambda), ..Default::default() };
        let mut r = Reparam::new(&base, &params).unwrap();
        let moved = perturbed(&base, seed, 0.1);
        r.refactor(&moved.positions).unwrap();
        let fresh = Reparam::new(&moved, &params).unwrap();
        let n = base.vertex_count();
        let b: Vec<f64> = (0..3 * n).map(|i| ((i as f64) * 0.77 + seed as f64 * 1e-3).cos()).collect();
        let (mut x, mut y) = (b.clone(), b.clone());
        r.from_differential(&mut x, 3).unwrap();
        fresh.from_differential(&mut y, 3).unwrap();
        let norm_b = b.iter().map(|v| v * v).sum::<f64>().sqrt();
        let diff = x.iter().zip(&y).map(|(a, b)| (a - b).powi(2)).sum::<f64>().sqrt();
        let norm_x = x.iter().map(|v| v * v).sum::<f64>().sqrt();
        prop_assert!(diff <= 1e-12 * norm_x.max(1.0), "refactor vs fresh: {}", diff);
        let mut ax = vec![0.0; 3 * n];
        r.to_differential(&x, 3, &mut ax);
        let res = ax.iter().zip(&b).map(|(a, b)| (a - b).powi(2)).sum::<f64>().sqrt();
        prop_assert!(res <= 1e-8 * norm_b, "residual {}", res);

        // Φ(u) = Σ wᵢ (A⁻¹u)ᵢ²/2 has ∂Φ/∂u = A⁻¹ (w ⊙ A⁻¹u): compare the
        // pull-back with central differences along a few coordinates.
        let wts: Vec<f64> = (0..3 * n).map(|i| 1.0 + (i % 5) as f64).collect();
        let phi = |r: &mut Reparam, u: &[f64]| {
            let mut x = u.to_vec();
            r.from_differential(&mut x, 3).unwrap();
            x.iter().zip(&wts).map(|(x, w)| 0.5 * w * x * x).sum::<f64>()
        };
        let u = b.clone();
        let mut g = u.clone();
        r.from_differential(&mut g, 3).unwrap();
        for (gi, wi) in g.iter_mut().zip(&wts) {
            *gi *= wi;
        }
        r.pull_back(&mut g, 3).unwrap();
        let h = 1e-5;
        for i in [0, n, 3 * n - 1] {
            let (mut up, mut dn) = (u.clone(), u.clone());
            up[i] += h;
            dn[i] -= h;
            let fd = (phi(&mut r, &up) - phi(&mut r, &dn)) / (2.0 * h);
            prop_assert!((fd - g[i]).abs() <= 1e-6 * (1.0 + g[i].abs()), "fd {} vs {}", fd, g[i]);
        }
    }
}

/// The parallel schedule (concurrent subtrees, private top buffers) gives
/// the factor and solves of the single-threaded one, for every column count
/// the solver specializes (1–4) and a grouped one (7).
#[test]
fn parallel_schedule_matches_sequential() {
    let mesh = sample::icosphere(45);
    let par = ReparamParams::default();
    let seq = ReparamParams { parallel: false, ..par.clone() };
    let (a, b) = (Reparam::new(&mesh, &par).unwrap(), Reparam::new(&mesh, &seq).unwrap());
    let diff =
        a.factor().1.iter().zip(b.factor().1).map(|(p, q)| (p - q).abs()).fold(0.0, f64::max);
    assert!(diff < 1e-12, "factor: {diff}");
    for k in [1usize, 2, 3, 4, 7] {
        let rhs: Vec<f64> =
            (0..k * mesh.vertex_count()).map(|i| (i as f64 * 0.013).sin()).collect();
        let (mut x, mut y) = (rhs.clone(), rhs.clone());
        a.from_differential(&mut x, k).unwrap();
        b.from_differential(&mut y, k).unwrap();
        let diff = x.iter().zip(&y).map(|(p, q)| (p - q).abs()).fold(0.0, f64::max);
        assert!(diff < 1e-12, "k = {k}: {diff}");
        let mut ax = vec![0.0; rhs.len()];
        a.to_differential(&x, k, &mut ax);
        let res = ax.iter().zip(&rhs).map(|(p, q)| (p - q).abs()).fold(0.0, f64::max);
        assert!(res < 1e-9, "k = {k}: residual {res}");
    }
}

/// Our supernodal factorization and solve agree with faer's own numeric
/// factorization and solve on faer's symbolic analysis (lower triangle of
/// every block; faer may leave the strict upper triangle of a diagonal
/// block unspecified).
#[test]
fn factor_and_solve_match_faer() {
    use faer::dyn_stack::{MemBuffer, MemStack};
    use faer::sparse::linalg::cholesky::{LltRef, SymbolicCholeskyRaw};
    for (name, mesh) in
        [("icosphere", sample::icosphere(30)), ("noisy", sample::noisy_sphere(12, 7))]
    {
        let r = Reparam::new(&mesh, &ReparamParams::default()).unwrap();
        let (symbolic, ours) = r.factor();
        let mut theirs = vec![0.0; symbolic.len_val()];
        let mut scratch = MemBuffer::new(
            symbolic.factorize_numeric_llt_scratch::<f64>(faer::Par::Seq, Default::default()),
        );
        symbolic
            .factorize_numeric_llt(
                &mut theirs,
                r.matrix(),
                faer::Side::Lower,
                Default::default(),
                faer::Par::Seq,
                MemStack::new(&mut scratch),
                Default::default(),
            )
            .unwrap();
        let SymbolicCholeskyRaw::Supernodal(sn) = symbolic.raw() else {
            panic!("{name}: simplicial")
        };
        let (mut worst, mut largest, mut p) = (0.0f64, 0.0f64, 0);
        for s in 0..sn.n_supernodes() {
            let ns = sn.supernode_end()[s] - sn.supernode_begin()[s];
            let m = ns + sn.supernode(s).pattern().len();
            for j in 0..ns {
                for i in j..m {
                    worst = worst.max((ours[p + j * m + i] - theirs[p + j * m + i]).abs());
                    largest = largest.max(theirs[p + j * m + i].abs());
                }
            }
            p += m * ns;
        }
        assert!(worst <= 1e-12 * largest, "{name}: factor differs by {worst} (largest {largest})");
        let n = r.len();
        let rhs: Vec<f64> = (0..3 * n).map(|i| (i as f64 * 0.37).cos()).collect();
        let mut x = rhs.clone();
        r.from_differential(&mut x, 3).unwrap();
        let mut y = faer::Mat::from_fn(n, 3, |i, c| rhs[i * 3 + c]);
        let mut scratch = MemBuffer::new(symbolic.solve_in_place_scratch::<f64>(3, faer::Par::Seq));
        LltRef::new(symbolic, &theirs).solve_in_place_with_conj(
            faer::Conj::No,
            y.as_mut(),
            faer::Par::Seq,
            MemStack::new(&mut scratch),
        );
        let diff = (0..n * 3).map(|i| (x[i] - y[(i / 3, i % 3)]).abs()).fold(0.0, f64::max);
        assert!(diff < 1e-10, "{name}: solve differs by {diff}");
    }
}
