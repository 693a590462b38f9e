//! Stage timings of one forward pass, for profiling:
//! `cargo run --release -p umesh-raster --example profile -- [FREQ] [RES]`.

use std::time::Instant;
use umesh_core::{Camera, camera::DEFAULT_FOV, glam::Vec3, sample::icosphere};
use umesh_raster::{
    Cull, Frame, Image, Projected, Rasterizer, RenderParams, RenderSaved, Renderer, Sh9,
    project_into,
};

fn main() {
    let mut args = std::env::args().skip(1);
    let f: u32 = args.next().and_then(|a| a.parse().ok()).unwrap_or(224);
    let res: u32 = args.next().and_then(|a| a.parse().ok()).unwrap_or(512);
    let mesh = icosphere(f);
    let renderer = Renderer::new(&mesh);
    let cam = Camera::framing(Vec3::new(0.3, 0.4, 1.0), 1.0, DEFAULT_FOV);
    let sh = Sh9::default_environment();
    let params = RenderParams { width: res, height: res, ..Default::default() };
    let (mut saved, mut img) = (RenderSaved::default(), Image::default());
    for _ in 0..3 {
        renderer.forward(&mesh.positions, &cam, &sh, &params, &mut saved, &mut img);
    }
    let reps = 10;
    let t = Instant::now();
    for _ in 0..reps {
        renderer.forward(&mesh.positions, &cam, &sh, &params, &mut saved, &mut img);
    }
    println!("forward: {:.1} ms", t.elapsed().as_secs_f64() * 1e3 / reps as f64);
    let m = cam.view_projection(1.0);
    let mut pv = vec![Projected::default(); mesh.vertex_count()];
    let t = Instant::now();
    for _ in 0..reps {
        project_into(&mesh.positions, &m, res, res, &mut pv);
    }
    println!("project: {:.1} ms", t.elapsed().as_secs_f64() * 1e3 / reps as f64);
    let (mut frame, mut r) = (Frame::default(), Rasterizer::default());
    let t = Instant::now();
    for _ in 0..reps {
        frame.reset(res, res);
        r.rasterize_into(&pv, &mesh.triangles, Cull::None, &mut frame);
    }
    println!("rasterize: {:.1} ms", t.elapsed().as_secs_f64() * 1e3 / reps as f64);
}
