//! The criteria on a sphere approximated by a coarse base: with the
//! displacements that put micro-vertices on the sphere, finer levels gain;
//! with none, they do not; lowering faces by one is the coarser prefix.

use glam::Vec3;
use umesh_core::{MicroTopology, TriMesh, sample::icosphere, vertex_normals};
use umesh_lod::{
    Chamfer, Criterion, Gain, GainTable, Uniform, Visual, lowering_gains, uniform_level_errors,
};
use umesh_subdiv::Tessellation;

/// A base of the unit sphere and, on its uniform `level` topology,
/// displacements along the vertex normals onto the sphere.
fn sphere_case(level: u8) -> (TriMesh, Vec<Vec3>, Vec<f32>) {
    let mut base = icosphere(1);
    // Scaled into the unit-diagonal frame the views expect.
    for p in &mut base.positions {
        *p *= 0.3;
    }
    let normals = vertex_normals(&base);
    let tess = Tessellation::uniform(&base, level).unwrap();
    let mut flat = vec![Vec3::ZERO; tess.vertex_count()];
    tess.subdivision().apply(&base.positions, &mut flat);
    let mut dirs = vec![Vec3::ZERO; tess.vertex_count()];
    tess.subdivision().apply(&normals, &mut dirs);
    // |p + n d| = r: the positive root.
    let d = flat
        .iter()
        .zip(&dirs)
        .map(|(p, n)| {
            let (a, b, c) = (n.dot(*n), 2.0 * p.dot(*n), p.dot(*p) - 0.09);
            (-b + (b * b - 4.0 * a * c).sqrt()) / (2.0 * a)
        })
        .collect();
    (base, normals, d)
}

fn original() -> TriMesh {
    let mut m = icosphere(5);
    for p in &mut m.positions {
        *p *= 0.3;
    }
    m
}

/// `flat_gain`: the largest gain a level may show without displacement
/// (the renderer's normals change with the level even on a flat face, so the
/// visual criterion sees a small difference).
/// `gaining`: the gain every face must show at levels 1 and 2 on the
/// sphere.
fn check(criterion: &dyn Criterion, gain: Gain, gaining: f32, flat_gain: f32) {
    let (base, normals, d) = sphere_case(3);
    let errors = uniform_level_errors(criterion, &base, &normals, &d, 3).unwrap();
    let table = GainTable::from_level_errors(&errors, gain, criterion.scale());
    let nf = base.face_count();
    // Approaching the sphere: every face gains from levels 1 and 2.
    for level in 1..=2 {
        let n = (0..nf).filter(|&f| table.gain(f, level) > gaining).count();
        assert!(n * 10 >= nf * 9, "{} level {level}: {n} of {nf}", criterion.name());
    }
    assert!(table.levels(&base, gaining).iter().all(|&l| l >= 2));
    // Without displacement, no level brings the faces closer.
    let zero = vec![0.0f32; d.len()];
    let flat = GainTable::from_level_errors(
        &uniform_level_errors(criterion, &base, &normals, &zero, 3).unwrap(),
        gain,
        criterion.scale(),
    );
    for f in 0..nf {
        for level in 1..=3 {
            let g = flat.gain(f, level);
            assert!(g < flat_gain, "{} face {f} L{level}: {g}", criterion.name());
        }
    }
    assert!(flat.levels(&base, flat_gain).iter().all(|&l| l == 0));

    // Lowering every face of the level-3 topology is the level-2 prefix.
    let topo = MicroTopology::uniform(&base, 3).unwrap();
    let g = lowering_gains(criterion, gain, &base, &normals, &topo, &d, &vec![true; nf]).unwrap();
    for (f, x) in g.iter().enumerate() {
        assert!((x - table.gain(f, 3)).abs() < 1e-4, "face {f}: {x} vs {}", table.gain(f, 3));
    }
    // One face lowered: only it is measured (the others are infinite).
    let mut one = vec![false; nf];
    one[0] = true;
    let g = lowering_gains(criterion, gain, &base, &normals, &topo, &d, &one).unwrap();
    assert!(g[0].is_finite() && g[1..].iter().all(|x| x.is_infinite()));
    // Lowering a face next to a lowered one's neighbour at level 3 and
    // another two below is refused: lower a level-2 field's face twice.
    let mixed = {
        let mut l = vec![3u8; nf];
        l[0] = 2;
        MicroTopology::new(&base, l).unwrap()
    };
    let dm = umesh_subdiv::resample(&topo, &d, &mixed);
    assert!(lowering_gains(criterion, gain, &base, &normals, &mixed, &dm, &one).is_err());
}

#[test]
fn visual_gains_follow_the_image_error() {
    let visual = Visual::new(&original(), 12, 128);
    check(&visual, Gain::Relative, 0.3, 0.3);
    check(&visual, Gain::PerTriangle, 1e-3, 1e-3);
}

#[test]
fn chamfer_gains_follow_the_distance() {
    let chamfer = Chamfer::new(&original());
    check(&chamfer, Gain::Relative, 0.3, 0.02);
    check(&chamfer, Gain::PerTriangle, 1e-3, 1e-4);
}

#[test]
fn uniform_gains_are_the_same_everywhere() {
    let (base, normals, d) = sphere_case(3);
    let errors = uniform_level_errors(&Uniform, &base, &normals, &d, 3).unwrap();
    let table = GainTable::from_level_errors(&errors, Gain::Relative, Uniform.scale());
    for f in 0..base.face_count() {
        for level in 1..=3 {
            assert_eq!(table.gain(f, level), 0.75);
        }
    }
}
