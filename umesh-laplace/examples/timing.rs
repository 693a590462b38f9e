//! Wall and CPU time of one-off and repeated reparameterization steps, in
//! double and single precision, on an
//! icosphere of frequency F (`10F² + 2` vertices), for BENCHMARKS.md:
//! `cargo run --release -p umesh-laplace --example timing -- F [REPS]`.
//! Run it under `/usr/bin/time -v` for the peak memory.

use std::time::Instant;
use umesh_laplace::{Precision, Reparam, ReparamParams};

/// Process CPU time (user + system) in seconds, from /proc/self/stat.
fn cpu_seconds() -> f64 {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    let fields: Vec<&str> = stat.rsplit(')').next().unwrap_or("").split_whitespace().collect();
    let field = |i: usize| fields.get(i).and_then(|v| v.parse::<f64>().ok()).unwrap_or(0.0);
    (field(11) + field(12)) / 100.0
}

fn timed(what: &str, reps: usize, mut f: impl FnMut()) {
    let (w, c) = (Instant::now(), cpu_seconds());
    for _ in 0..reps {
        f();
    }
    let per = |s: f64| s * 1e3 / reps as f64;
    println!(
        "{what:<10} {:>8.1} ms wall {:>8.1} ms CPU",
        per(w.elapsed().as_secs_f64()),
        per(cpu_seconds() - c)
    );
}

fn main() {
    let mut args = std::env::args().skip(1);
    let f: u32 = args.next().and_then(|a| a.parse().ok()).unwrap_or(100);
    let reps: usize = args.next().and_then(|a| a.parse().ok()).unwrap_or(10);
    let mesh = umesh_core::sample::icosphere(f);
    let n = mesh.vertex_count();
    let rhs: Vec<f64> = (0..3 * n).map(|i| (i as f64 * 0.01).sin()).collect();
    // One reparameterization alive at a time, so that the peak memory is
    // that of one.
    for (what, parallel, precision) in [
        ("", true, Precision::Double),
        (" f32", true, Precision::Single),
        (" 1t", false, Precision::Double),
        (" 1t f32", false, Precision::Single),
    ] {
        let mut r = None;
        let params = ReparamParams { parallel, precision, ..ReparamParams::default() };
        timed(&format!("new{what}"), 1, || r = Some(Reparam::new(&mesh, &params).unwrap()));
        let mut r = r.unwrap();
        if what.is_empty() {
            println!("n = {n}, nnz(A) = {}, factor entries = {}", r.nnz().0, r.nnz().1);
        }
        timed(&format!("refactor{what}"), reps, || r.refactor(&mesh.positions).unwrap());
        let mut x = rhs.clone();
        timed(&format!("solve3{what}"), reps, || {
            x.copy_from_slice(&rhs);
            r.from_differential(&mut x, 3).unwrap();
        });
        let mut x1 = rhs[..n].to_vec();
        timed(&format!("solve1{what}"), reps, || {
            x1.copy_from_slice(&rhs[..n]);
            r.from_differential(&mut x1, 1).unwrap();
        });
    }
}
