//! Tessellation benchmarks: a 15,680-face base (icosphere, frequency 28) at
//! uniform level 4 — 4.01M micro-triangles, 2.0M micro-vertices: the
//! one-off topology build, the forward pass (positions changed before every
//! call) and the backward pass.

use criterion::{Criterion, criterion_group, criterion_main};
use glam::Vec3;
use umesh_core::{sample::icosphere, vertex_normals};
use umesh_subdiv::{Saved, Tessellation};

fn bench(c: &mut Criterion) {
    let base = icosphere(28);
    assert_eq!(base.face_count(), 15_680);
    let mut group = c.benchmark_group("tessellate_L4");
    group.sample_size(10);
    group.bench_function("topology_build", |b| {
        b.iter(|| Tessellation::uniform(&base, 4).unwrap().vertex_count())
    });
    let tess = Tessellation::uniform(&base, 4).unwrap();
    assert_eq!(tess.triangles().len(), 15_680 * 256);
    let n = tess.vertex_count();
    let dirs = vertex_normals(&base);
    let d: Vec<f32> = (0..n).map(|i| 0.01 * (i as f32 * 0.001).sin()).collect();
    let mut saved = Saved::default();
    let mut out = vec![Vec3::ZERO; n];
    let mut offset = base.positions.clone();
    let mut k = 0u32;
    group.sample_size(30);
    group.bench_function("forward", |b| {
        b.iter(|| {
            k += 1;
            let s = 1.0 + 1e-4 * (k % 5) as f32;
            for (o, p) in offset.iter_mut().zip(&base.positions) {
                *o = *p * s;
            }
            tess.forward(&offset, &dirs, &d, &mut saved, &mut out);
        })
    });
    let g: Vec<Vec3> = out.iter().map(|p| *p * 0.5).collect();
    let mut go = vec![Vec3::ZERO; base.vertex_count()];
    let mut gd = vec![0f32; n];
    group.bench_function("backward", |b| b.iter(|| tess.backward(&saved, &g, &mut go, &mut gd)));
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
