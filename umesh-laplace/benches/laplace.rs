//! Laplacian benchmarks on icospheres with 100,002 and 655,362 vertices
//! (cotangent, λ = 10): assembly, faer's symbolic analysis, the whole
//! `Reparam::new` (pattern, symbolic analysis, our schedule, first
//! factorization), numeric refactorization with moved positions, 3-column
//! and 1-column solves, in double and in single precision
//! (`Precision::Single`); and, as baselines in the same run, the one-thread
//! schedule and faer's own numeric factorization and solve.
//! `UMESH_BENCH_SMALL=1` runs only the 100k mesh.

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::sparse::linalg::cholesky::{LltRef, SymmetricOrdering, factorize_symbolic_cholesky};
use faer::{Conj, Par, Side};
use umesh_core::sample::icosphere;
use umesh_laplace::{Form, Pattern, Precision, Reparam, ReparamParams, Weights, edge_weights};

fn bench(c: &mut Criterion) {
    let mut group = c.benchmark_group("laplace");
    group.sample_size(10);
    let sizes: &[u32] =
        if std::env::var_os("UMESH_BENCH_SMALL").is_some() { &[100] } else { &[100, 256] };
    for &f in sizes {
        let mesh = icosphere(f);
        let n = mesh.vertex_count();
        let params = ReparamParams {
            weights: Weights::Cotangent,
            form: Form::Lambda(10.0),
            ..Default::default()
        };
        group.bench_function(BenchmarkId::new("assembly", n), |b| {
            b.iter(|| {
                let p = Pattern::new(&mesh);
                let mut w = vec![0.0; p.edges.len()];
                edge_weights(&p, &mesh.positions, Weights::Cotangent, &mut w);
                let mut v = vec![0.0; p.nnz()];
                p.fill(&w, 1.0, 10.0, &mut v);
                v[0]
            })
        });
        let pattern = Pattern::new(&mesh);
        let sym = pattern.symbolic();
        group.bench_function(BenchmarkId::new("symbolic", n), |b| {
            b.iter(|| {
                factorize_symbolic_cholesky(
                    sym.as_ref(),
                    Side::Lower,
                    SymmetricOrdering::Amd,
                    Default::default(),
                )
                .unwrap()
                .len_val()
            })
        });
        group.bench_function(BenchmarkId::new("new", n), |b| {
            b.iter(|| Reparam::new(&mesh, &params).unwrap().nnz())
        });
        let mut r = Reparam::new(&mesh, &params).unwrap();
        // Positions change before every refactorization, as in the optimizer.
        let mut k = 0u32;
        let mut moved = mesh.positions.clone();
        group.bench_function(BenchmarkId::new("refactor", n), |b| {
            b.iter(|| {
                k += 1;
                let s = 1.0 + 1e-3 * (k % 7) as f32;
                for (m, p) in moved.iter_mut().zip(&mesh.positions) {
                    *m = *p * glam::Vec3::new(s, 1.0, 1.0 / s);
                }
                r.refactor(&moved).unwrap();
            })
        });
        let rhs: Vec<f64> = (0..3 * n).map(|i| (i as f64 * 0.01).sin()).collect();
        let mut x = rhs.clone();
        group.bench_function(BenchmarkId::new("solve3", n), |b| {
            b.iter(|| {
                x.copy_from_slice(&rhs);
                r.from_differential(&mut x, 3).unwrap();
            })
        });
        let mut x1 = rhs[..n].to_vec();
        group.bench_function(BenchmarkId::new("solve1", n), |b| {
            b.iter(|| {
                x1.copy_from_slice(&rhs[..n]);
                r.from_differential(&mut x1, 1).unwrap();
            })
        });
        let single = ReparamParams { precision: Precision::Single, ..params.clone() };
        let r32 = Reparam::new(&mesh, &single).unwrap();
        group.bench_function(BenchmarkId::new("solve3_f32", n), |b| {
            b.iter(|| {
                x.copy_from_slice(&rhs);
                r32.from_differential(&mut x, 3).unwrap();
            })
        });
        group.bench_function(BenchmarkId::new("solve1_f32", n), |b| {
            b.iter(|| {
                x1.copy_from_slice(&rhs[..n]);
                r32.from_differential(&mut x1, 1).unwrap();
            })
        });
        drop(r32);
        // Baselines in the same run: single-threaded schedule, and faer's
        // own numeric factorization and solve on the same symbolic analysis.
        let mut rs =
            Reparam::new(&mesh, &ReparamParams { parallel: false, ..params.clone() }).unwrap();
        group.bench_function(BenchmarkId::new("refactor_1thread", n), |b| {
            b.iter(|| rs.refactor(&moved).unwrap())
        });
        group.bench_function(BenchmarkId::new("solve3_1thread", n), |b| {
            b.iter(|| {
                x.copy_from_slice(&rhs);
                rs.from_differential(&mut x, 3).unwrap();
            })
        });
        let (symbolic, _) = r.factor();
        let mut l = vec![0.0; symbolic.len_val()];
        let mut scratch = MemBuffer::new(
            symbolic
                .factorize_numeric_llt_scratch::<f64>(Par::Seq, Default::default())
                .or(symbolic.solve_in_place_scratch::<f64>(3, Par::Seq)),
        );
        group.bench_function(BenchmarkId::new("refactor_faer", n), |b| {
            b.iter(|| {
                let _ = symbolic
                    .factorize_numeric_llt(
                        &mut l,
                        r.matrix(),
                        Side::Lower,
                        Default::default(),
                        Par::Seq,
                        MemStack::new(&mut scratch),
                        Default::default(),
                    )
                    .unwrap();
            })
        });
        let mut y = faer::Mat::<f64>::zeros(n, 3);
        group.bench_function(BenchmarkId::new("solve3_faer", n), |b| {
            b.iter(|| {
                y.fill(1.0);
                LltRef::new(symbolic, &l).solve_in_place_with_conj(
                    Conj::No,
                    y.as_mut(),
                    Par::Seq,
                    MemStack::new(&mut scratch),
                );
            })
        });
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
