//! umesh-laplace against the public Large Steps implementation: the matrix
//! `M`, `M x`, solves with one and three columns, the round trip and the
//! gradient pull-back, on the meshes and values in `tests/reference/`.
//! `f64` blocks must agree to 1e-9 and `f32` blocks to 1e-5, relative to
//! each array's largest entry.

mod common;

use common::{assert_close, load_obj, reference_dir};
use serde_json::Value;
use umesh_core::TriMesh;
use umesh_laplace::{Form, Reparam, ReparamParams, Weights};

struct Case {
    file: &'static str,
    mesh: &'static str,
    params: ReparamParams,
}

fn cases() -> Vec<Case> {
    let p = |weights, form| ReparamParams { weights, form, ..Default::default() };
    vec![
        Case {
            file: "icosphere1_lambda19.json",
            mesh: "icosphere1.obj",
            params: p(Weights::Uniform, Form::Lambda(19.0)),
        },
        Case {
            file: "grid7_lambda19.json",
            mesh: "grid7.obj",
            params: p(Weights::Uniform, Form::Lambda(19.0)),
        },
        Case {
            file: "icosphere1_alpha0.9.json",
            mesh: "icosphere1.obj",
            params: p(Weights::Uniform, Form::Alpha(0.9)),
        },
        Case {
            file: "icosphere1_lambda19_cotan.json",
            mesh: "icosphere1.obj",
            params: p(Weights::Cotangent, Form::Lambda(19.0)),
        },
    ]
}

fn load(case: &Case) -> (TriMesh, Value) {
    let json: Value =
        serde_json::from_str(&std::fs::read_to_string(reference_dir().join(case.file)).unwrap())
            .unwrap();
    (load_obj(case.mesh), json)
}

#[test]
fn matrices_products_and_solves_match_large_steps() {
    for case in cases() {
        let (mesh, json) = load(&case);
        let n = mesh.vertex_count();
        let r = Reparam::new(&mesh, &case.params).unwrap();
        for (block, tol) in [("f64", 1e-9), ("f32", 1e-5)] {
            let b = &json[block];
            let what = |k: &str| format!("{} {block} {k}", case.file);
            // M as COO sorted by (row, col): the CSC of a symmetric matrix,
            // read column by column, lists (col, row) in that order.
            let m = r.matrix();
            let mut coo = Vec::new();
            for j in 0..n {
                for (i, v) in m.row_idx_of_col(j).zip(m.val_of_col(j)) {
                    coo.push((j, i, *v));
                }
            }
            assert_eq!(coo.len() as u64, b["nnz"].as_u64().unwrap(), "{}", what("nnz"));
            let rows: Vec<f64> = coo.iter().map(|e| e.0 as f64).collect();
            let cols: Vec<f64> = coo.iter().map(|e| e.1 as f64).collect();
            assert_close(&what("rows"), &rows, &b["rows"], 0.0);
            assert_close(&what("cols"), &cols, &b["cols"], 0.0);
            assert_close(
                &what("vals"),
                &coo.iter().map(|e| e.2).collect::<Vec<_>>(),
                &b["vals"],
                tol,
            );
            let dense = m.to_dense();
            let diag: Vec<f64> = (0..n).map(|i| dense[(i, i)]).collect();
            let rowsum: Vec<f64> = (0..n).map(|i| (0..n).map(|j| dense[(i, j)]).sum()).collect();
            assert_close(&what("diag"), &diag, &b["diag"], tol);
            assert_close(&what("rowsum"), &rowsum, &b["rowsum"], tol);

            let v: Vec<f64> =
                mesh.positions.iter().flat_map(|p| p.to_array().map(f64::from)).collect();
            let mut u0 = vec![0.0; 3 * n];
            r.to_differential(&v, 3, &mut u0);
            assert_close(&what("u0"), &u0, &b["u0"], tol);

            let rhs: Vec<f64> = (0..n)
                .flat_map(|i| (0..3).map(move |c| (0.13 * i as f64 + 0.71 * c as f64).cos()))
                .collect();
            let mut x = rhs.clone();
            r.from_differential(&mut x, 3).unwrap();
            assert_close(&what("solve_b_x"), &x, &b["solve_b_x"], tol);
            let mut ax = vec![0.0; 3 * n];
            r.to_differential(&x, 3, &mut ax);
            let residual = ax.iter().zip(&rhs).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
            assert!(residual < 1e-12, "{}: {residual}", what("residual"));

            let mut x1: Vec<f64> = (0..n).map(|i| rhs[3 * i]).collect();
            r.from_differential(&mut x1, 1).unwrap();
            assert_close(&what("solve_b1_x"), &x1, &b["solve_b1_x"], tol);

            let mut round = u0.clone();
            r.from_differential(&mut round, 3).unwrap();
            assert_close(&what("roundtrip_x"), &round, &b["roundtrip_x"], tol);

            let mut g: Vec<f64> = (0..n)
                .flat_map(|i| (0..3).map(move |c| (0.05 * i as f64 + c as f64).sin()))
                .collect();
            r.pull_back(&mut g, 3).unwrap();
            assert_close(&what("grad_u_of_sumWx"), &g, &b["grad_u_of_sumWx"], tol);
        }
    }
}
