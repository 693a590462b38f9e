//! Renderer benchmarks at 512²: 1M triangles (icosphere, frequency 224)
//! forward, and forward + L1 loss + backward; 4M triangles (frequency 448)
//! forward. Positions change before every call (only the topology is
//! precomputed). `UMESH_BENCH_SMALL=1` skips the 4M mesh.

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use glam::Vec3;
use umesh_core::{Camera, camera::DEFAULT_FOV, sample::icosphere};
use umesh_raster::{BackwardScratch, Image, RenderParams, RenderSaved, Renderer, Sh9, l1_loss};

fn bench(c: &mut Criterion) {
    let mut group = c.benchmark_group("render_512");
    group.sample_size(10);
    let sh = Sh9::default_environment();
    let params = RenderParams::default();
    let camera = Camera::framing(Vec3::new(0.3, 0.4, 1.0), 1.0, DEFAULT_FOV);
    let freqs: &[u32] =
        if std::env::var_os("UMESH_BENCH_SMALL").is_some() { &[224] } else { &[224, 448] };
    for &f in freqs {
        let mesh = icosphere(f);
        let tris = mesh.face_count();
        let renderer = Renderer::new(&mesh);
        let mut pos = mesh.positions.clone();
        let (mut saved, mut img) = (RenderSaved::default(), Image::default());
        let mut k = 0u32;
        let mut moved = |pos: &mut Vec<Vec3>| {
            k += 1;
            let s = 1.0 + 1e-3 * (k % 7) as f32;
            for (p, q) in pos.iter_mut().zip(&mesh.positions) {
                *p = *q * s;
            }
        };
        group.bench_function(BenchmarkId::new("forward", tris), |b| {
            b.iter(|| {
                moved(&mut pos);
                renderer.forward(&pos, &camera, &sh, &params, &mut saved, &mut img);
            })
        });
        if f == 224 {
            let reference = Image::filled(512, 512, Vec3::splat(0.3));
            let (mut gimg, mut grad) = (Vec::new(), vec![Vec3::ZERO; mesh.vertex_count()]);
            let mut scratch = BackwardScratch::default();
            group.bench_function(BenchmarkId::new("forward_l1_backward", tris), |b| {
                b.iter(|| {
                    moved(&mut pos);
                    renderer.forward(&pos, &camera, &sh, &params, &mut saved, &mut img);
                    let loss = l1_loss(&img, &reference, &mut gimg);
                    renderer.backward(&saved, &gimg, &mut scratch, &mut grad).unwrap();
                    loss
                })
            });
            // The implementation it replaced, in the same run (the baseline).
            group.bench_function(BenchmarkId::new("forward_l1_backward_reference", tris), |b| {
                b.iter(|| {
                    moved(&mut pos);
                    renderer.forward(&pos, &camera, &sh, &params, &mut saved, &mut img);
                    let loss = l1_loss(&img, &reference, &mut gimg);
                    renderer.backward_reference(&pos, &sh, &params, &saved, &gimg, &mut grad);
                    loss
                })
            });
        }
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
