//! Laplacian benchmarks on icospheres with 100,002 and 655,362 vertices
//! (cotangent, λ = 10): assembly, symbolic analysis, numeric
//! refactorization with moved positions, 3-column and 1-column solves.
//! `UMESH_BENCH_SMALL=1` runs only the 100k mesh.

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use faer::Side;
use faer::sparse::linalg::cholesky::{SymmetricOrdering, factorize_symbolic_cholesky};
use umesh_core::sample::icosphere;
use umesh_laplace::{Form, Pattern, Reparam, ReparamParams, Weights, edge_weights};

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
                r.from_differential(&mut x, 3);
            })
        });
        let mut x1 = rhs[..n].to_vec();
        group.bench_function(BenchmarkId::new("solve1", n), |b| {
            b.iter(|| {
                x1.copy_from_slice(&rhs[..n]);
                r.from_differential(&mut x1, 1);
            })
        });
        let par = ReparamParams { parallel_factorization: true, ..params.clone() };
        let mut rp = Reparam::new(&mesh, &par).unwrap();
        group.bench_function(BenchmarkId::new("refactor_rayon", n), |b| {
            b.iter(|| rp.refactor(&moved).unwrap())
        });
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
