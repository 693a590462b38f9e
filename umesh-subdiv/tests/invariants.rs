//! Property tests of the tessellation over the closed zoo meshes and random
//! legal level assignments: watertight manifold output, counts, the level
//! prefix, affine reproduction, the adjoint identity, primitive flags, and
//! finite differences of the backward pass.

use glam::Vec3;
use proptest::prelude::*;
use umesh_core::{
    EdgeTopology, MicroTopology, NONE, TriMesh,
    micro::{decimated_triangles_per_face, vertices_per_face},
    sample, validate, vertex_normals, zoo,
};
use umesh_subdiv::{Saved, Tessellation, repair_levels};

fn bases() -> Vec<TriMesh> {
    let mut v: Vec<TriMesh> = zoo::closed_manifolds().into_iter().map(|(_, m)| m).collect();
    v.push(sample::icosphere(2));
    v
}

fn legal_levels(mesh: &TriMesh, raw: &[u8]) -> Vec<u8> {
    let mut levels: Vec<u8> = (0..mesh.face_count()).map(|f| raw[f % raw.len()] % 5).collect();
    repair_levels(mesh, &mut levels);
    levels
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn mixed_tessellations_are_closed_manifolds(which in 0usize..5, raw in prop::collection::vec(0u8..5, 1..40)) {
        let base = &bases()[which];
        let levels = legal_levels(base, &raw);
        let tess = Tessellation::new(base, levels.clone()).unwrap();
        let topo = tess.topology();
        // Positions: the flat tessellation (S V) is enough for topology checks.
        let mut pos = vec![Vec3::ZERO; tess.vertex_count()];
        tess.subdivision().apply(&base.positions, &mut pos);
        let micro = TriMesh::new(pos, tess.triangles().to_vec());
        let r = validate(&micro);
        prop_assert!(r.is_watertight(), "boundary {} nm {} inconsistent {}", r.boundary_edges.len(), r.non_manifold_edges.len(), r.inconsistent_edges.len());
        prop_assert!(r.non_manifold_vertices.is_empty());
        prop_assert!(r.degenerate_faces.is_empty());
        prop_assert_eq!(r.referenced_vertices, tess.vertex_count());
        prop_assert_eq!(r.euler_characteristic, validate(base).euler_characteristic);

        // Counts: V + Σ_edges (2^E − 1) + Σ_faces interior(L).
        let edges = EdgeTopology::new(base);
        let mut expect = base.vertex_count();
        for e in 0..edges.edge_count() {
            let lo = edges.half_edges(e).iter().map(|&h| levels[(h / 3) as usize]).min().unwrap();
            expect += (1usize << lo) - 1;
        }
        for &l in &levels {
            let n = 1usize << l;
            expect += vertices_per_face(l) - 3 * n;
        }
        prop_assert_eq!(tess.vertex_count(), expect);
        // Triangles: each face's count from its level and decimated edges.
        let tris: usize = (0..base.face_count())
            .map(|f| decimated_triangles_per_face(levels[f], topo.primitive_flags(f)))
            .sum();
        prop_assert_eq!(tris, tess.triangles().len());

        // Flags: bit k set exactly when the neighbour across edge k is one level lower.
        let nb = edges.face_neighbours();
        for f in 0..base.face_count() {
            for k in 0..3 {
                let g = nb[f][k];
                prop_assert!(g != NONE);
                let want = levels[g as usize] + 1 == levels[f];
                prop_assert_eq!(topo.primitive_flags(f) & (1 << k) != 0, want);
            }
        }
    }

    /// `S` and `MicroTopology::interpolate` are one definition of the
    /// micro-vertex interpolation: bit-identical.
    #[test]
    fn the_operator_is_the_topology_interpolation(which in 0usize..5, raw in prop::collection::vec(0u8..4, 1..40)) {
        let mesh = &bases()[which];
        let levels = legal_levels(mesh, &raw);
        let tess = Tessellation::new(mesh, levels).unwrap();
        let mut out = vec![Vec3::ZERO; tess.vertex_count()];
        tess.subdivision().apply(&mesh.positions, &mut out);
        let topo = tess.topology();
        for (id, p) in out.iter().enumerate() {
            prop_assert_eq!(*p, topo.interpolate(id as u32, &mesh.positions));
        }
    }

    #[test]
    fn raising_levels_keeps_the_prefix(which in 0usize..5, level in 0u8..3, raw in prop::collection::vec(0u8..2, 1..40)) {
        let base = &bases()[which];
        let coarse = MicroTopology::uniform(base, level).unwrap();
        let mut levels: Vec<u8> = (0..base.face_count()).map(|f| level + raw[f % raw.len()]).collect();
        repair_levels(base, &mut levels);
        let fine = MicroTopology::new(base, levels.clone()).unwrap();
        prop_assert_eq!(fine.vertex_count_at(level), coarse.vertex_count());
        let n = 1u32 << level;
        for f in 0..base.face_count() {
            let shift = levels[f] - level;
            for u in 0..=n {
                for v in 0..=n - u {
                    prop_assert_eq!(coarse.vertex_id(f, u, v), fine.vertex_id(f, u << shift, v << shift));
                }
            }
        }
    }

    /// Resampling between any two level assignments reproduces the flat
    /// tessellation (an affine field per face is interpolated exactly, on
    /// decimated edges too), and going to a finer assignment and back
    /// returns the values unchanged.
    #[test]
    fn resampling_is_exact_on_affine_fields_and_round_trips(which in 0usize..5, a in prop::collection::vec(0u8..5, 1..40), b in prop::collection::vec(0u8..5, 1..40), seed in any::<u32>()) {
        let base = &bases()[which];
        let (la, lb) = (legal_levels(base, &a), legal_levels(base, &b));
        let (ta, tb) = (Tessellation::new(base, la.clone()).unwrap(), Tessellation::new(base, lb).unwrap());
        let flat = |t: &Tessellation| {
            let mut p = vec![Vec3::ZERO; t.vertex_count()];
            t.subdivision().apply(&base.positions, &mut p);
            p
        };
        let (pa, pb) = (flat(&ta), flat(&tb));
        let got = umesh_subdiv::resample(ta.topology(), &pa, tb.topology());
        for (g, want) in got.iter().zip(&pb) {
            prop_assert!((*g - *want).length() < 1e-5, "{g} vs {want}");
        }
        // Up to the elementwise maximum and back: the same values.
        let mut hi: Vec<u8> = la.iter().map(|&l| (l + 1).min(5)).collect();
        repair_levels(base, &mut hi);
        let th = MicroTopology::new(base, hi).unwrap();
        let mut rng = umesh_core::SplitMix64::new(u64::from(seed));
        let values: Vec<f32> = (0..ta.vertex_count()).map(|_| rng.unit() as f32).collect();
        let up = umesh_subdiv::resample(ta.topology(), &values, &th);
        let back = umesh_subdiv::resample(&th, &up, ta.topology());
        prop_assert_eq!(back, values);
    }

    #[test]
    fn operator_is_affine_and_adjoint_and_backward_matches_differences(which in 0usize..5, raw in prop::collection::vec(0u8..4, 1..40), seed in any::<u32>()) {
        let base = &bases()[which];
        let tess = Tessellation::new(base, legal_levels(base, &raw)).unwrap();
        let s = tess.subdivision();
        let n = tess.vertex_count();
        let nb = base.vertex_count();
        let r = |i: usize, c: u32| ((i as f32 + 1.3) * (c as f32 + 0.7) + seed as f32 * 1e-3).sin();
        // Affine reproduction: S f(V) = f(S V).
        let affine = |p: Vec3| Vec3::new(2.0 * p.x - p.y + 0.5, p.z * 3.0 - 1.0, p.x + p.y + p.z);
        let mut sv = vec![Vec3::ZERO; n];
        s.apply(&base.positions, &mut sv);
        let fv: Vec<Vec3> = base.positions.iter().map(|&p| affine(p)).collect();
        let mut sfv = vec![Vec3::ZERO; n];
        s.apply(&fv, &mut sfv);
        for (a, b) in sfv.iter().zip(&sv) {
            prop_assert!(a.distance(affine(*b)) < 1e-5);
        }
        // Adjoint: ⟨S x, y⟩ = ⟨x, Sᵀ y⟩.
        let x: Vec<Vec3> = (0..nb).map(|i| Vec3::new(r(i, 0), r(i, 1), r(i, 2))).collect();
        let y: Vec<Vec3> = (0..n).map(|i| Vec3::new(r(i, 3), r(i, 4), r(i, 5))).collect();
        let mut sx = vec![Vec3::ZERO; n];
        s.apply(&x, &mut sx);
        let mut sty = vec![Vec3::ZERO; nb];
        s.apply_transpose(&y, &mut sty);
        let lhs: f64 = sx.iter().zip(&y).map(|(a, b)| f64::from(a.dot(*b))).sum();
        let rhs: f64 = x.iter().zip(&sty).map(|(a, b)| f64::from(a.dot(*b))).sum();
        prop_assert!((lhs - rhs).abs() <= 1e-4 * (1.0 + lhs.abs()), "{} vs {}", lhs, rhs);

        // Backward against central differences of Φ = Σ ⟨c_m, P_m⟩ + |P_m|²/2.
        let dirs = vertex_normals(base);
        let d: Vec<f32> = (0..n).map(|i| 0.1 * r(i, 6)).collect();
        let c: Vec<Vec3> = (0..n).map(|i| Vec3::new(r(i, 7), r(i, 8), r(i, 9))).collect();
        let phi = |p: &[Vec3], d: &[f32]| -> f64 {
            let mut out = vec![Vec3::ZERO; n];
            tess.forward(p, &dirs, d, &mut Saved::default(), &mut out);
            out.iter().zip(&c).map(|(o, c)| f64::from(c.dot(*o)) + 0.5 * f64::from(o.length_squared())).sum()
        };
        let mut saved = Saved::default();
        let mut out = vec![Vec3::ZERO; n];
        tess.forward(&base.positions, &dirs, &d, &mut saved, &mut out);
        let g: Vec<Vec3> = out.iter().zip(&c).map(|(o, c)| *c + *o).collect();
        let (mut go, mut gd) = (vec![Vec3::ZERO; nb], vec![0f32; n]);
        tess.backward(&saved, &g, &mut go, &mut gd);
        let h = 1e-2f32;
        for b in [0, nb / 2, nb - 1] {
            for axis in 0..3 {
                let (mut up, mut dn) = (base.positions.clone(), base.positions.clone());
                up[b][axis] += h;
                dn[b][axis] -= h;
                let fd = (phi(&up, &d) - phi(&dn, &d)) / (2.0 * f64::from(h));
                let an = f64::from(go[b][axis]);
                prop_assert!((fd - an).abs() <= 2e-2 * (1.0 + an.abs()), "∂O {} {}: fd {} vs {}", b, axis, fd, an);
            }
        }
        for m in [0, n / 3, n - 1] {
            let (mut up, mut dn) = (d.clone(), d.clone());
            up[m] += h;
            dn[m] -= h;
            let fd = (phi(&base.positions, &up) - phi(&base.positions, &dn)) / (2.0 * f64::from(h));
            let an = f64::from(gd[m]);
            prop_assert!((fd - an).abs() <= 2e-2 * (1.0 + an.abs()), "∂d {}: fd {} vs {}", m, fd, an);
        }
    }
}
