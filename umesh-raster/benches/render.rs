//! Renderer benchmarks at 512²: 1M triangles (icosphere, frequency 224)
//! forward, and forward + L1 loss + backward; 4M triangles (frequency 448)
//! forward. Positions change before every call (only the topology is
//! precomputed). At 1M triangles also a batch of 4 views of one pose with
//! its gradients summed, as the diff loop's iteration renders them: each
//! view on its own (`forward` + `backward`) and the views sharing one
//! prepared geometry (`prepare`, `forward_prepared`, `backward_prepared`,
//! `geometry_backward`); and a view of a prepared pose with its L1 loss,
//! the vertices moved, their normals and their clusters' boxes made
//! outside the timing, as Mitsuba's `params.update()` recomputes its
//! normals and BVH (what its forward time leaves out).
//! In `render_512_peer_scene`, the forward pass and a prepared view with
//! its L1 loss at 1M triangles in the scene where
//! `../shared/bench/bench_mitsuba.py` times Mitsuba 3
//! (`umesh_core::sample::peer_bench_scene`): issue 18's comparison, on the
//! same pixels. `UMESH_BENCH_SMALL=1` skips the 4M mesh.

use criterion::{
    BenchmarkGroup, BenchmarkId, Criterion, criterion_group, criterion_main, measurement::WallTime,
};
use glam::Vec3;
use umesh_core::{
    Camera,
    camera::DEFAULT_FOV,
    sample::{icosphere, peer_bench_scene},
};
use umesh_raster::{
    BackwardScratch, Geometry, GeometryGrad, Image, RenderParams, RenderSaved, Renderer, Sh9,
    l1_loss,
};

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
            // Mitsuba's split of the work (`../shared/bench/bench_mitsuba.py`):
            // the vertices moved, their normals and clusters' boxes made
            // outside the timing (its `params.update()`), then one view and
            // its L1 loss.
            let poses: Vec<Geometry> = (0..7)
                .map(|_| {
                    moved(&mut pos);
                    let mut g = Geometry::default();
                    renderer.prepare(&pos, &mut g);
                    g
                })
                .collect();
            bench_prepared_l1(&mut group, &renderer, &poses, &camera, &sh);
            drop(poses);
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
            let cameras = [(0.3, 0.4, 1.0), (-1.0, 0.2, 0.1), (0.1, -1.0, -0.5), (0.7, 0.7, -0.6)]
                .map(|(x, y, z)| Camera::framing(Vec3::new(x, y, z), 1.0, DEFAULT_FOV));
            let mut sum = vec![Vec3::ZERO; mesh.vertex_count()];
            group.bench_function(BenchmarkId::new("batch4_plain", tris), |b| {
                b.iter(|| {
                    moved(&mut pos);
                    sum.fill(Vec3::ZERO);
                    for cam in &cameras {
                        renderer.forward(&pos, cam, &sh, &params, &mut saved, &mut img);
                        l1_loss(&img, &reference, &mut gimg);
                        renderer.backward(&saved, &gimg, &mut scratch, &mut grad).unwrap();
                        for (s, g) in sum.iter_mut().zip(&grad) {
                            *s += *g;
                        }
                    }
                })
            });
            let (mut geometry, mut sums) = (Geometry::default(), GeometryGrad::default());
            group.bench_function(BenchmarkId::new("batch4_prepared", tris), |b| {
                b.iter(|| {
                    moved(&mut pos);
                    renderer.prepare(&pos, &mut geometry);
                    sums.clear(&geometry);
                    for cam in &cameras {
                        renderer
                            .forward_prepared(&geometry, cam, &sh, &params, &mut saved, &mut img);
                        l1_loss(&img, &reference, &mut gimg);
                        renderer
                            .backward_prepared(&saved, &geometry, &gimg, &mut scratch, &mut sums)
                            .unwrap();
                    }
                    renderer.geometry_backward(&geometry, &sums, &mut scratch, &mut sum).unwrap();
                })
            });
        }
    }
    group.finish();

    // Mitsuba's scene: its bumpy sphere, frame and camera.
    let mut group = c.benchmark_group("render_512_peer_scene");
    group.sample_size(10);
    let (mesh, camera) = peer_bench_scene(224);
    let tris = mesh.face_count();
    let renderer = Renderer::new(&mesh);
    let (mut saved, mut img) = (RenderSaved::default(), Image::default());
    // Seven poses made in advance, as `bench_mitsuba.py` scales its
    // vertices by 1 + 0.001 k before each call; the prepared ones with
    // their normals and clusters' boxes, as Mitsuba's `params.update()`
    // computes its normals and BVH untimed.
    let poses: Vec<Vec<Vec3>> = (0..7)
        .map(|k| mesh.positions.iter().map(|p| *p * (1.0 + 1e-3 * k as f32)).collect())
        .collect();
    let geometries: Vec<Geometry> = poses
        .iter()
        .map(|p| {
            let mut g = Geometry::default();
            renderer.prepare(p, &mut g);
            g
        })
        .collect();
    let mut pose = 0;
    group.bench_function(BenchmarkId::new("forward", tris), |b| {
        b.iter(|| {
            pose = (pose + 1) % poses.len();
            renderer.forward(&poses[pose], &camera, &sh, &params, &mut saved, &mut img);
        })
    });
    bench_prepared_l1(&mut group, &renderer, &geometries, &camera, &sh);
    group.finish();
}

/// `forward_prepared_l1`: a view of each of `poses` in turn, with its L1
/// loss against a flat grey image.
fn bench_prepared_l1(
    group: &mut BenchmarkGroup<'_, WallTime>,
    renderer: &Renderer,
    poses: &[Geometry],
    camera: &Camera,
    sh: &Sh9,
) {
    let params = RenderParams::default();
    let reference = Image::filled(params.width, params.height, Vec3::splat(0.3));
    let (mut saved, mut img, mut gimg) = (RenderSaved::default(), Image::default(), Vec::new());
    let mut pose = 0;
    let id = BenchmarkId::new("forward_prepared_l1", renderer.triangles().len());
    group.bench_function(id, |b| {
        b.iter(|| {
            pose = (pose + 1) % poses.len();
            renderer.forward_prepared(&poses[pose], camera, sh, &params, &mut saved, &mut img);
            l1_loss(&img, &reference, &mut gimg)
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
