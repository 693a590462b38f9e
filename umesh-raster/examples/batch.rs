//! A batch of 4 views of one pose, as the diff loop renders it, two ways
//! in interleaved pairs (this machine's pace moves by 20 % from one
//! minute to the next, so each pair runs in the same seconds):
//! `cargo run --release -p umesh-raster --example batch -- [FREQ] [PAIRS]`.
//!
//! Plain: `forward` + L1 + `backward` per view, the gradients summed.
//! Prepared: one `prepare`, then `forward_prepared` + L1 +
//! `backward_prepared` per view and one `geometry_backward`. On an
//! icosphere of frequency `FREQ` (default 224: 1,003,520 triangles) at
//! 512², positions moved before every pair; prints the medians, the
//! minima and the median of the pairs' ratios, and the prepared batch's
//! medians split into `prepare`, forward + L1 per view, backward per view
//! and `geometry_backward`.

use std::time::Instant;
use umesh_core::{Camera, camera::DEFAULT_FOV, glam::Vec3, sample::icosphere};
use umesh_raster::{
    BackwardScratch, Geometry, GeometryGrad, Image, RenderParams, RenderSaved, Renderer, Sh9,
    l1_loss,
};

fn main() -> Result<(), umesh_raster::BackwardError> {
    let mut args = std::env::args().skip(1);
    let f: u32 = args.next().and_then(|a| a.parse().ok()).unwrap_or(224);
    let pairs: usize = args.next().and_then(|a| a.parse().ok()).unwrap_or(30).max(1);
    let mesh = icosphere(f);
    println!("{} triangles, 512², 4 views, {pairs} pairs", mesh.face_count());
    let renderer = Renderer::new(&mesh);
    let sh = Sh9::default_environment();
    let params = RenderParams::default();
    let cameras = [(0.3, 0.4, 1.0), (-1.0, 0.2, 0.1), (0.1, -1.0, -0.5), (0.7, 0.7, -0.6)]
        .map(|(x, y, z)| Camera::framing(Vec3::new(x, y, z), 1.0, DEFAULT_FOV));
    let reference = Image::filled(512, 512, Vec3::splat(0.3));
    let (mut saved, mut img, mut d_img) = (RenderSaved::default(), Image::default(), Vec::new());
    let mut scratch = BackwardScratch::default();
    let nv = mesh.vertex_count();
    let (mut grad, mut sum) = (vec![Vec3::ZERO; nv], vec![Vec3::ZERO; nv]);
    let (mut geometry, mut sums) = (Geometry::default(), GeometryGrad::default());
    let (mut plain, mut prepared) = (Vec::new(), Vec::new());
    let mut split: [Vec<f64>; 4] = Default::default();
    // The first pair warms the buffers and is not counted.
    for k in 0..=pairs {
        let s = 1.0 + 1e-3 * (k % 7) as f32;
        let positions: Vec<Vec3> = mesh.positions.iter().map(|p| *p * s).collect();
        let t = Instant::now();
        sum.fill(Vec3::ZERO);
        for cam in &cameras {
            renderer.forward(&positions, cam, &sh, &params, &mut saved, &mut img);
            l1_loss(&img, &reference, &mut d_img);
            renderer.backward(&saved, &d_img, &mut scratch, &mut grad)?;
            for (s, g) in sum.iter_mut().zip(&grad) {
                *s += *g;
            }
        }
        let a = t.elapsed().as_secs_f64() * 1e3;
        let ms = |t: Instant| t.elapsed().as_secs_f64() * 1e3;
        let t = Instant::now();
        renderer.prepare(&positions, &mut geometry);
        sums.clear(&geometry);
        let mut parts = [ms(t), 0.0, 0.0, 0.0];
        for cam in &cameras {
            let f = Instant::now();
            renderer.forward_prepared(&geometry, cam, &sh, &params, &mut saved, &mut img);
            l1_loss(&img, &reference, &mut d_img);
            parts[1] += ms(f) / cameras.len() as f64;
            let g = Instant::now();
            renderer.backward_prepared(&saved, &geometry, &d_img, &mut scratch, &mut sums)?;
            parts[2] += ms(g) / cameras.len() as f64;
        }
        let g = Instant::now();
        renderer.geometry_backward(&geometry, &sums, &mut scratch, &mut sum)?;
        parts[3] = ms(g);
        let b = ms(t);
        if k > 0 {
            plain.push(a);
            prepared.push(b);
            for (s, p) in split.iter_mut().zip(parts) {
                s.push(p);
            }
        }
    }
    let mut ratios: Vec<f64> = plain.iter().zip(&prepared).map(|(a, b)| b / a).collect();
    for v in [&mut plain, &mut prepared, &mut ratios].into_iter().chain(&mut split) {
        v.sort_by(f64::total_cmp);
    }
    let m = pairs / 2;
    println!("   plain: median {:6.1} ms, min {:6.1} ms", plain[m], plain[0]);
    println!("prepared: median {:6.1} ms, min {:6.1} ms", prepared[m], prepared[0]);
    println!("prepared / plain, median of the pairs: {:.3}", ratios[m]);
    println!(
        "prepared, medians: prepare {:.2} ms, forward + L1 {:.2} ms per view, backward {:.2} ms per view, geometry_backward {:.2} ms",
        split[0][m], split[1][m], split[2][m], split[3][m]
    );
    Ok(())
}
