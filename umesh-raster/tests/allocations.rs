//! The backward pass allocates nothing that scales with the mesh once its
//! scratch is warm: dhat's counting global allocator measures the bytes
//! asked for during a second call (the reference implementation, which allocates
//! vertex-sized buffers per call, shows the measurement can fail).

use glam::Vec3;
use umesh_core::{Camera, camera::DEFAULT_FOV, sample::icosphere};
use umesh_raster::{BackwardScratch, Image, RenderParams, RenderSaved, Renderer, Sh9};

#[global_allocator]
static ALLOCATOR: dhat::Alloc = dhat::Alloc;

/// Bytes allocated so far.
fn allocated() -> u64 {
    dhat::HeapStats::get().total_bytes
}

#[test]
fn a_warm_backward_pass_allocates_nothing_that_scales() {
    let _profiler = dhat::Profiler::builder().testing().build();
    let mesh = icosphere(96);
    let renderer = Renderer::new(&mesh);
    let cam = Camera::framing(Vec3::new(0.3, 0.4, 1.0), 1.1, DEFAULT_FOV);
    let sh = Sh9::default_environment();
    let params = RenderParams { width: 128, height: 128, ..Default::default() };
    let (mut saved, mut img) = (RenderSaved::default(), Image::default());
    renderer.forward(&mesh.positions, &cam, &sh, &params, &mut saved, &mut img);
    let d_image = vec![Vec3::splat(0.01); 128 * 128];
    let mut grad = vec![Vec3::ZERO; mesh.vertex_count()];
    let mut scratch = BackwardScratch::default();
    renderer.backward(&saved, &d_image, &mut scratch, &mut grad).unwrap();
    let vertex_buffer = (mesh.vertex_count() * std::mem::size_of::<Vec3>()) as u64;

    let before = allocated();
    renderer.backward(&saved, &d_image, &mut scratch, &mut grad).unwrap();
    let warm = allocated() - before;
    assert!(warm < vertex_buffer / 16, "a warm backward pass allocated {warm} bytes");

    let before = allocated();
    renderer.backward_reference(&mesh.positions, &sh, &params, &saved, &d_image, &mut grad);
    let reference = allocated() - before;
    assert!(reference > 2 * vertex_buffer, "the reference allocated only {reference} bytes");
}
