//! Micro-mesh files: `.bary` + glTF round trips over random levels, layouts,
//! value encodings, value patterns and folded/unfolded bounds; the tessellation of a written
//! file equals the in-memory micro-mesh within half a quantization step.

use proptest::prelude::*;
use umesh_core::{MicroMesh, MicroTopology, sample, vertex_normals};
use umesh_io::bary::Layout;
use umesh_io::{BaryValues, MicromeshOptions, Overwrite, read_micromesh, write_micromesh};
use umesh_subdiv::repair_levels;

fn micro(raw: &[u8], seed: u32) -> MicroMesh {
    let base = sample::noisy_sphere(2, u64::from(seed));
    let mut levels: Vec<u8> = (0..base.face_count()).map(|f| raw[f % raw.len()] % 4).collect();
    repair_levels(&base, &mut levels);
    let topo = MicroTopology::new(&base, levels).unwrap();
    let d: Vec<f32> =
        (0..topo.vertex_count()).map(|i| 0.05 * ((i as f32 * 0.37 + seed as f32).sin())).collect();
    let dirs = vertex_normals(&base);
    MicroMesh::fit(base, dirs, topo, &d)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]

    #[test]
    fn write_read_is_the_identity(raw in prop::collection::vec(0u8..4, 1..30), seed in 0u32..1000, bird in any::<bool>(), glb in any::<bool>(), fold in any::<bool>(), pack16 in any::<bool>()) {
        let mut m = micro(&raw, seed);
        if fold {
            m.fold_bounds();
        }
        let scratch = tempfile::Builder::new().prefix("umesh-mm-").tempdir().unwrap();
        let dir = scratch.path();
        let layout = if bird { Layout::BirdCurve } else { Layout::UMajor };
        let values = if pack16 { BaryValues::Pack16 } else { BaryValues::PackedAlign32 };
        let w = write_micromesh(dir, "m", &m, MicromeshOptions { glb, layout, values }, Overwrite::Yes).unwrap();
        let back = read_micromesh(dir.join(if glb { "m.glb" } else { "m.gltf" })).unwrap();
        prop_assert_eq!(back.topology.levels(), m.topology.levels());
        prop_assert_eq!(&back.base, &m.base);
        prop_assert_eq!(back.unorm11(), m.unorm11());
        let (a, b) = (m.positions(), back.positions());
        for (p, q) in a.iter().zip(&b) {
            prop_assert!(p.distance(*q) < 1e-5);
        }
        let files = if glb { 2 } else { 3 };
        prop_assert!(w.bary_bytes > 0 && w.files.len() == files);
    }
}

#[test]
fn refuses_to_overwrite_and_reports_missing_bary() {
    let m = micro(&[1, 2], 3);
    let scratch = tempfile::Builder::new().prefix("umesh-mm-over-").tempdir().unwrap();
    let dir = scratch.path();
    write_micromesh(dir, "x", &m, MicromeshOptions::default(), Overwrite::Yes).unwrap();
    assert!(write_micromesh(dir, "x", &m, MicromeshOptions::default(), Overwrite::No).is_err());
    std::fs::remove_file(dir.join("x.bary")).unwrap();
    let e = read_micromesh(dir.join("x.gltf")).unwrap_err().to_string();
    assert!(e.contains("x.bary"), "{e}");
}
