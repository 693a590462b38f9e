//! Stage timings of the renderer, for profiling:
//! `cargo run --release -p umesh-raster --example profile -- [FREQ] [RES] [REPS] [mitsuba]`.
//!
//! Prints the median and the minimum over `REPS` calls (default 20) of the
//! projection, the rasterization, the whole forward pass (and the median
//! of each of its stages), forward + L1 + backward, and a prepared view
//! with its L1 loss (the normals and the clusters' boxes made outside the
//! timing, as Mitsuba's `params.update()` makes its normals and BVH) on an
//! icosphere of frequency `FREQ` (default 224: 1,003,520 triangles) at
//! `RES`² (default 512), positions moved before every call.
//!
//! With `mitsuba`, the scene of `../shared/bench/bench_mitsuba.py` on the
//! mesh of its `meshgen.py FREQ` (`umesh_core::sample::peer_bench_scene`):
//! the triangles on the pixels Mitsuba's forward pass is timed on. Also
//! prints how many triangles the prepared view's occlusion test skipped,
//! and the rasterizer's time with and without that test, one call of each
//! in turn.

use std::time::Instant;
use umesh_core::{
    Camera,
    camera::DEFAULT_FOV,
    glam::Vec3,
    sample::{icosphere, peer_bench_scene},
};
use umesh_raster::{
    BackwardScratch, ClusterBounds, Cull, EdgeMesh, ForwardTimes, Frame, Geometry, Image,
    Occluders, Projected, Rasterizer, RenderParams, RenderSaved, Renderer, Sh9, l1_loss,
    project_into,
};

fn time(name: &str, reps: usize, mut f: impl FnMut(usize)) {
    f(0);
    let mut ms: Vec<f64> = (1..=reps)
        .map(|k| {
            let t = Instant::now();
            f(k);
            t.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    ms.sort_by(f64::total_cmp);
    println!("{name:>20}: median {:6.1} ms, min {:6.1} ms", ms[ms.len() / 2], ms[0]);
}

fn main() {
    let mut args = std::env::args().skip(1);
    let f: u32 = args.next().and_then(|a| a.parse().ok()).unwrap_or(224);
    let res: u32 = args.next().and_then(|a| a.parse().ok()).unwrap_or(512);
    let reps: usize = args.next().and_then(|a| a.parse().ok()).unwrap_or(20).max(1);
    let (mesh, cam) = match args.next().as_deref() {
        None => (icosphere(f), Camera::framing(Vec3::new(0.3, 0.4, 1.0), 1.0, DEFAULT_FOV)),
        Some("mitsuba") => peer_bench_scene(f),
        Some(other) => {
            eprintln!("profile: the fourth argument is `mitsuba` or nothing, got {other:?}");
            std::process::exit(2);
        }
    };
    println!("{} triangles, {res}², {reps} calls", mesh.face_count());
    let renderer = Renderer::new(&mesh);
    let sh = Sh9::default_environment();
    let params = RenderParams { width: res, height: res, ..Default::default() };
    let moved = |k: usize| -> Vec<Vec3> {
        let s = 1.0 + 1e-3 * (k % 7) as f32;
        mesh.positions.iter().map(|p| *p * s).collect()
    };
    let positions: Vec<Vec<Vec3>> = (0..7).map(moved).collect();
    let m = cam.view_projection(1.0);
    let mut pv = vec![Projected::default(); mesh.vertex_count()];
    time("project", reps, |k| project_into(&positions[k % 7], &m, res, res, &mut pv));
    let (mut frame, mut r) = (Frame::default(), Rasterizer::default());
    time("rasterize", reps, |_| {
        frame.reset(res, res);
        r.rasterize_into(&pv, &mesh.triangles, Cull::None, &mut frame);
    });
    let (mut saved, mut img) = (RenderSaved::default(), Image::default());
    let mut stages: Vec<ForwardTimes> = Vec::with_capacity(reps);
    time("forward", reps, |k| {
        renderer.forward(&positions[k % 7], &cam, &sh, &params, &mut saved, &mut img);
        if k > 0 {
            stages.push(saved.times());
        }
    });
    // The forward pass's stages, medians over the same calls.
    let ms = |d: std::time::Duration| d.as_secs_f64() * 1e3;
    let stage = |name: &str, f: &dyn Fn(&ForwardTimes) -> std::time::Duration| {
        let mut v: Vec<f64> = stages.iter().map(|t| ms(f(t))).collect();
        v.sort_by(f64::total_cmp);
        println!("{name:>20}  median {:6.2} ms", v[v.len() / 2]);
    };
    stage("- project", &|t| t.project);
    stage("- snap", &|t| t.raster.snap);
    stage("- triangles", &|t| t.raster.triangles);
    stage("- resolve", &|t| t.raster.resolve);
    stage("- normals", &|t| t.normals);
    stage("- shade", &|t| t.shade);
    stage("- antialias", &|t| t.antialias);
    stage("- blend", &|t| t.blend);
    // A checksum of the last image and of a gradient, to check that a
    // faster renderer draws the same bits.
    renderer.forward(&positions[1], &cam, &sh, &params, &mut saved, &mut img);
    let covered = saved.frame.triangle.iter().filter(|&&t| t != umesh_raster::EMPTY).count();
    println!("{:>20}  {covered} of {} pixels (pose 1)", "covered", saved.frame.triangle.len());
    let fnv = |bits: &mut dyn Iterator<Item = u32>| {
        bits.fold(0xcbf2_9ce4_8422_2325u64, |h, b| (h ^ u64::from(b)).wrapping_mul(0x100_0000_01b3))
    };
    let image_sum = fnv(&mut img.data.iter().flat_map(|c| c.to_array()).map(f32::to_bits));
    let reference = Image::filled(res, res, Vec3::splat(0.3));
    let (mut g, mut grad) = (Vec::new(), vec![Vec3::ZERO; mesh.vertex_count()]);
    let mut scratch = BackwardScratch::default();
    time("forward + backward", reps, |k| {
        renderer.forward(&positions[k % 7], &cam, &sh, &params, &mut saved, &mut img);
        l1_loss(&img, &reference, &mut g);
        if let Err(e) = renderer.backward(&saved, &g, &mut scratch, &mut grad) {
            eprintln!("{e}");
        }
    });
    renderer.forward(&positions[1], &cam, &sh, &params, &mut saved, &mut img);
    l1_loss(&img, &reference, &mut g);
    if let Err(e) = renderer.backward(&saved, &g, &mut scratch, &mut grad) {
        eprintln!("{e}");
    }
    // Mitsuba's split (`../shared/bench/bench_mitsuba.py`): its forward
    // time has the vertex normals already computed (`params.update()`
    // recomputes them with the BVH) and includes the L1 loss. Here: the
    // normals and clusters' boxes prepared per pose outside the timing,
    // then a view and its L1 loss.
    let geometries: Vec<Geometry> = positions
        .iter()
        .map(|p| {
            let mut g = Geometry::default();
            renderer.prepare(p, &mut g);
            g
        })
        .collect();
    time("prepared + L1", reps, |k| {
        renderer.forward_prepared(&geometries[k % 7], &cam, &sh, &params, &mut saved, &mut img);
        l1_loss(&img, &reference, &mut g);
    });
    let skipped = saved.skipped_triangles();
    println!("{:>20}  {skipped} of {} triangles (prepared)", "skipped", mesh.face_count());
    // The rasterizer with and without the occlusion test, one call of each
    // in turn on the same projected poses, so that the machine's slow and
    // quick minutes fall on both alike.
    let edges = EdgeMesh::new(&mesh);
    let views: Vec<(Vec<Projected>, ClusterBounds)> = positions
        .iter()
        .map(|p| {
            let mut pv = vec![Projected::default(); mesh.vertex_count()];
            project_into(p, &m, res, res, &mut pv);
            let mut bounds = ClusterBounds::default();
            edges.bound_clusters(p, &mut bounds);
            (pv, bounds)
        })
        .collect();
    let mut bounds = ClusterBounds::default();
    time("bound clusters", reps, |k| edges.bound_clusters(&positions[k % 7], &mut bounds));
    let mut ms = [Vec::new(), Vec::new()];
    for k in 0..2 * (reps + 1) {
        let (pv, bounds) = &views[(k / 2) % 7];
        frame.resize(res, res);
        let t = Instant::now();
        if k % 2 == 0 {
            r.rasterize_with_silhouettes(pv, &edges, Cull::None, &mut frame);
        } else {
            let occluders = Occluders { bounds, matrix: &m };
            r.rasterize_occluded(pv, &edges, occluders, Cull::None, &mut frame);
        }
        if k >= 2 {
            ms[k % 2].push(t.elapsed().as_secs_f64() * 1e3);
        }
    }
    for (name, v) in ["rasterize, plain", "rasterize, occluded"].iter().zip(&mut ms) {
        v.sort_by(f64::total_cmp);
        println!("{name:>20}: median {:6.2} ms, min {:6.2} ms (in turn)", v[v.len() / 2], v[0]);
    }
    let grad_sum = fnv(&mut grad.iter().flat_map(|c| c.to_array()).map(f32::to_bits));
    println!("checksums: image {image_sum:016x}, gradient {grad_sum:016x}");
}
