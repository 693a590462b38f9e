//! Hostile inputs found by trying to break the readers: each must be a
//! clear error naming the file (or, for harmless oddities such as a
//! byte-order mark, read correctly) — never a panic, hang or silent
//! garbage.

use std::path::Path;
use tempfile::TempDir;
use umesh_core::{MicroMesh, MicroTopology, sample, vertex_normals};
use umesh_io::{
    MicromeshOptions, Overwrite, ReadOptions, read_mesh, read_mesh_bytes, read_micromesh,
    read_micromesh_with, write_micromesh,
};

/// A fresh folder for one test, removed when dropped.
fn folder(name: &str) -> TempDir {
    tempfile::Builder::new().prefix(&format!("umesh-hostile-{name}-")).tempdir().unwrap()
}

fn written(name: &str) -> TempDir {
    let base = sample::icosphere(2);
    let topo = MicroTopology::uniform(&base, 1).unwrap();
    let d: Vec<f32> = (0..topo.vertex_count()).map(|i| 0.01 * (i % 7) as f32).collect();
    let m = MicroMesh::fit(base.clone(), vertex_normals(&base), topo, &d);
    let dir = folder(name);
    write_micromesh(dir.path(), "m", &m, MicromeshOptions::default(), Overwrite::Yes).unwrap();
    dir
}

fn le64(b: &[u8], at: usize) -> u64 {
    u64::from_le_bytes(b[at..at + 8].try_into().unwrap())
}

/// The byte offset of the info entry of the property whose first UUID word is `w0`.
fn property_info(bary: &[u8], w0: u32) -> usize {
    let count = le64(bary, 32) as usize / 64;
    (0..count)
        .map(|i| 40 + 64 * i)
        .find(|&at| u32::from_le_bytes(bary[at..at + 4].try_into().unwrap()) == w0)
        .unwrap()
}

const GROUPS: u32 = 0x39ee40d0;

#[test]
fn a_huge_group_scale_is_an_error_not_a_hang() {
    let dir = written("scale");
    let path = dir.path().join("m.bary");
    let mut bary = std::fs::read(&path).unwrap();
    let info = property_info(&bary, GROUPS);
    let groups = le64(&bary, info + 16) as usize;
    // Group bias and scale (offsets 24 and 40 in the 56-byte group) of 3e38:
    // finite, but the dequantized values overflow.
    bary[groups + 24..groups + 28].copy_from_slice(&3e38f32.to_le_bytes());
    bary[groups + 40..groups + 44].copy_from_slice(&3e38f32.to_le_bytes());
    std::fs::write(&path, &bary).unwrap();
    let e = read_micromesh(dir.path().join("m.gltf")).unwrap_err().to_string();
    assert!(e.contains("m.bary") && e.contains("not finite"), "{e}");
}

#[test]
fn wrapping_property_lengths_are_errors() {
    let dir = written("wrap");
    let path = dir.path().join("m.bary");
    let good = std::fs::read(&path).unwrap();
    let count = le64(&good, 32) as usize / 64;
    // Every property in turn, the last one included.
    for i in 0..count {
        let mut bary = good.clone();
        let at = 40 + 64 * i;
        let off = le64(&bary, at + 16);
        let wrapped = u64::MAX - off + 9;
        bary[at + 24..at + 32].copy_from_slice(&wrapped.to_le_bytes());
        let e = umesh_io::bary::read_bary(&bary, Path::new("w.bary")).unwrap_err().to_string();
        assert!(e.contains("w.bary") && e.contains(&format!("property {i}")), "{e}");
    }
    // The info range itself.
    let mut bary = good.clone();
    bary[32..40].copy_from_slice(&(u64::MAX - 63).to_le_bytes());
    assert!(umesh_io::bary::read_bary(&bary, Path::new("w.bary")).is_err());
}

#[test]
fn a_byte_order_mark_is_skipped_in_obj_and_ply() {
    let obj = "\u{feff}v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n";
    let m = read_mesh_bytes(obj.as_bytes(), Path::new("bom.obj")).unwrap().mesh;
    assert_eq!((m.vertex_count(), m.face_count()), (3, 1));
    assert_eq!(m.positions[1], umesh_core::Vec3::X);
    let ply = "\u{feff}ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n";
    let m = read_mesh_bytes(ply.as_bytes(), Path::new("bom.ply")).unwrap().mesh;
    assert_eq!((m.vertex_count(), m.face_count()), (3, 1));
    // glTF JSON reads the same with and without one.
    let gltf = "{\"asset\":{\"version\":\"2.0\"}}";
    let plain = read_mesh_bytes(gltf.as_bytes(), Path::new("bom.gltf")).map(|m| m.mesh);
    let bom = format!("\u{feff}{gltf}");
    let marked = read_mesh_bytes(bom.as_bytes(), Path::new("bom.gltf")).map(|m| m.mesh);
    assert_eq!(plain.map_err(|e| e.to_string()), marked.map_err(|e| e.to_string()));
}

#[test]
fn buffer_uris_outside_the_folder_are_refused_unless_allowed() {
    let dir = folder("uri");
    let outside = dir.path().join("outside.bin");
    std::fs::write(&outside, [0u8; 36]).unwrap();
    let inner = dir.path().join("inner");
    std::fs::create_dir_all(&inner).unwrap();
    let gltf = r#"{"asset":{"version":"2.0"},"buffers":[{"uri":"../outside.bin","byteLength":36}],
        "bufferViews":[{"buffer":0,"byteLength":36}],
        "accessors":[{"bufferView":0,"componentType":5126,"count":3,"type":"VEC3","min":[0,0,0],"max":[0,0,0]}],
        "meshes":[{"primitives":[{"attributes":{"POSITION":0}}]}],"nodes":[{"mesh":0}],"scenes":[{"nodes":[0]}]}"#;
    let path = inner.join("m.gltf");
    std::fs::write(&path, gltf).unwrap();
    let e = read_mesh(&path).unwrap_err().to_string();
    assert!(e.contains("m.gltf") && e.contains("outside the glTF's folder"), "{e}");
    let allowed = ReadOptions { allow_outside_uris: true };
    assert!(umesh_io::read_mesh_with(&path, &allowed).is_ok());
    for uri in ["/etc/passwd", "../../../../etc/passwd", "a/../../x.bin", "file:///etc/passwd"] {
        std::fs::write(&path, gltf.replace("../outside.bin", uri)).unwrap();
        let e = read_mesh(&path).unwrap_err().to_string();
        assert!(e.contains("outside the glTF's folder"), "{uri}: {e}");
    }
    // A micromap URI likewise.
    let mm = written("uri-mm");
    let text = std::fs::read_to_string(mm.path().join("m.gltf")).unwrap();
    std::fs::write(mm.path().join("m.gltf"), text.replace("\"m.bary\"", "\"../m.bary\"")).unwrap();
    let e = read_micromesh(mm.path().join("m.gltf")).unwrap_err().to_string();
    assert!(e.contains("outside the glTF's folder"), "{e}");
    let e = read_micromesh_with(mm.path().join("m.gltf"), &allowed).unwrap_err().to_string();
    assert!(!e.contains("outside the glTF's folder"), "{e}");
}

#[test]
fn gltf_errors_say_invalid_gltf_once() {
    let e = read_mesh_bytes(b"{\"asset\": 3}", Path::new("x.gltf")).unwrap_err().to_string();
    assert_eq!(e.matches("invalid glTF").count(), 1, "{e}");
}

#[test]
fn non_finite_micro_meshes_are_never_written() {
    let base = sample::icosphere(1);
    let topo = MicroTopology::uniform(&base, 0).unwrap();
    let mut m = MicroMesh::fit(base.clone(), vertex_normals(&base), topo, &[0.0; 12]);
    m.base.positions[3].x = f32::INFINITY;
    let dir = folder("nonfinite");
    let e = write_micromesh(dir.path(), "m", &m, MicromeshOptions::default(), Overwrite::Yes)
        .unwrap_err()
        .to_string();
    assert!(e.contains("non-finite base positions"), "{e}");
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
}
