//! UniformAdam against the public Large Steps implementation: three steps
//! from `u0 = M v` with constant, varying and 1-D gradients, comparing the
//! parameters, both moments, `max √m̂₂` and `x = M⁻¹u` after every step, in
//! the `f64` (to 1e-9) and `f32` (to 1e-5) blocks of the reference files
//! kept in `umesh-laplace/tests/reference/`.

#[path = "../../umesh-laplace/tests/common/mod.rs"]
mod common;

use common::{assert_close, load_obj, reference_dir};
use serde_json::Value;
use umesh_laplace::{Form, Reparam, ReparamParams, Weights};
use umesh_opt::{Optimizer, UniformAdam};

fn gradient(kind: &str, n: usize, k: usize, t: u32) -> Vec<f64> {
    let t = f64::from(t);
    (0..n)
        .flat_map(|i| {
            (0..k).map(move |c| {
                let phase = 0.37 * i as f64 + 1.1 * c as f64 + 0.5;
                if kind == "const" {
                    phase.sin()
                } else {
                    (1.0 + 0.5 * t) * (phase + 0.9 * t).sin()
                }
            })
        })
        .collect()
}

#[test]
fn three_uniform_adam_steps_match_large_steps() {
    let p = |weights, form| ReparamParams { weights, form, ..Default::default() };
    let cases = [
        ("icosphere1_lambda19.json", "icosphere1.obj", p(Weights::Uniform, Form::Lambda(19.0))),
        ("grid7_lambda19.json", "grid7.obj", p(Weights::Uniform, Form::Lambda(19.0))),
        ("icosphere1_alpha0.9.json", "icosphere1.obj", p(Weights::Uniform, Form::Alpha(0.9))),
        (
            "icosphere1_lambda19_cotan.json",
            "icosphere1.obj",
            p(Weights::Cotangent, Form::Lambda(19.0)),
        ),
    ];
    for (file, mesh, params) in cases {
        let json: Value =
            serde_json::from_str(&std::fs::read_to_string(reference_dir().join(file)).unwrap())
                .unwrap();
        let mesh = load_obj(mesh);
        let n = mesh.vertex_count();
        let m = Reparam::new(&mesh, &params).unwrap();
        let v: Vec<f64> = mesh.positions.iter().flat_map(|p| p.to_array().map(f64::from)).collect();
        let lr = json["meta"]["lr"].as_f64().unwrap();
        for (block, tol) in [("f64", 1e-9), ("f32", 1e-5)] {
            for (key, kind, k) in [
                ("adam_const", "const", 3),
                ("adam_varying", "varying", 3),
                ("adam_scalar", "varying", 1),
            ] {
                let vk: Vec<f64> =
                    if k == 3 { v.clone() } else { (0..n).map(|i| v[3 * i + 2]).collect() };
                let mut u = vec![0.0; n * k];
                m.to_differential(&vk, k, &mut u);
                let mut opt = UniformAdam::new(n * k, lr);
                for (t, want) in json[block][key].as_array().unwrap().iter().enumerate() {
                    let what = |field: &str| format!("{file} {block} {key} step {t} {field}");
                    let g = gradient(kind, n, k, t as u32);
                    opt.step(&mut u, &g);
                    assert_close(&what("u"), &u, &want["u"], tol);
                    let mut x = u.clone();
                    m.from_differential(&mut x, k).unwrap();
                    assert_close(&what("x"), &x, &want["x"], tol);
                    if k == 3 {
                        let (m1, m2) = opt.moments();
                        assert_close(&what("g1"), m1, &want["g1"], tol);
                        assert_close(&what("g2"), m2, &want["g2"], tol);
                        let mx = want["max_sqrt_m2"].as_f64().unwrap();
                        assert!((opt.last_max_sqrt_m2() - mx).abs() <= tol * mx, "{}", what("max"));
                    }
                }
            }
        }
    }
}
