//! Format tests: round trips over the mesh zoo, the format variants each
//! reader must accept, malformed inputs that must fail with a located error,
//! and arbitrary bytes that must never panic.

use base64::Engine;
use glam::Vec3;
use proptest::prelude::*;
use std::io::Write;
use std::path::Path;
use tempfile::TempDir;
use umesh_core::{TriMesh, zoo};
use umesh_io::{Error, Format, Overwrite, read_mesh, read_mesh_bytes, write_mesh};

/// A fresh folder for one test, removed when dropped.
fn temp_dir(tag: &str) -> TempDir {
    tempfile::Builder::new().prefix(&format!("umesh-io-test-{tag}-")).tempdir().unwrap()
}

fn bytes_of(name: &str, text: &str) -> umesh_io::Result<umesh_io::LoadedMesh> {
    read_mesh_bytes(text.as_bytes(), Path::new(name))
}

/// The error message of reading `bytes` as `name`.
fn error_of(name: &str, bytes: &[u8]) -> String {
    match read_mesh_bytes(bytes, Path::new(name)) {
        Ok(m) => panic!("{name}: expected an error, read {} faces", m.mesh.face_count()),
        Err(e) => e.to_string(),
    }
}

#[test]
fn zoo_round_trips_through_every_writer() {
    let dir = temp_dir("roundtrip");
    for (name, mesh) in zoo::all() {
        for ext in ["obj", "ply", "glb"] {
            let path = dir.path().join(format!("{name}.{ext}"));
            write_mesh(&path, &mesh, Overwrite::Yes).unwrap();
            let back = read_mesh(&path).unwrap();
            assert_eq!(back.mesh, mesh, "{name}.{ext}");
            assert_eq!(back.file_vertices, mesh.vertex_count(), "{name}.{ext}");
            assert_eq!(back.format, Format::from_extension(ext).unwrap());
        }
    }
}

#[test]
fn gzip_is_read_transparently() {
    let dir = temp_dir("gz");
    let path = dir.path().join("cube.obj");
    write_mesh(&path, &zoo::cube(), Overwrite::Yes).unwrap();
    let raw = std::fs::read(&path).unwrap();
    let mut enc = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::fast());
    enc.write_all(&raw).unwrap();
    let gz = enc.finish().unwrap();
    let loaded = read_mesh_bytes(&gz, Path::new("cube.obj.gz")).unwrap();
    assert!(loaded.gzipped);
    assert_eq!(loaded.mesh, zoo::cube());
    let msg = error_of("cube.obj.gz", &gz[..gz.len() / 2]);
    assert!(msg.contains("cube.obj.gz") && msg.contains("gzip"), "{msg}");
}

#[test]
fn obj_variants() {
    let text = "# quad with uv and normals, a group and a negative index\n\
        mtllib missing.mtl\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0 1.0\nvt 0 0\nvt 1 0\nvt 1 1\nvn 0 0 1\n\
        g a\nusemtl m\nf 1/1/1 2/2/1 3/3/1 4/1/1\ng b\nf -4//1 -2//1 -1//1\nl 1 2\np 1\ns off\n";
    let m = bytes_of("q.obj", text).unwrap();
    assert_eq!(m.mesh.triangles, vec![[0, 1, 2], [0, 2, 3], [0, 2, 3]]);
    assert_eq!(m.file_vertices, 4);
    // Unreferenced vertices are kept, so ids match the file.
    let m = bytes_of("u.obj", "v 0 0 0\nv 9 9 9\nv 1 0 0\nv 0 1 0\nf 1 3 4\r\n").unwrap();
    assert_eq!(m.mesh.vertex_count(), 4);
    assert_eq!(m.mesh.triangles, vec![[0, 2, 3]]);
}

#[test]
fn obj_errors_name_the_line() {
    let cases: &[(&str, &str)] = &[
        ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n", ":4: face refers to vertex 9"),
        ("v 0 0 0\nv 1 0 x\n", ":2: vertex coordinate 'x'"),
        ("v 0 0\n", ":1: vertex has 2 coordinates"),
        ("v 0 0 0\nv 1 0 0\nf 1 2\n", ":3: face with 2 vertices"),
        ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1/5 2 3\n", ":4: face refers to texture coordinate 5"),
        ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n", ":4: face refers to vertex 0"),
        ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf a b c\n", ":4: face index 'a'"),
        ("v 0 0 0\n", "no faces"),
        ("", "no faces"),
    ];
    for (text, want) in cases {
        let msg = error_of("bad.obj", text.as_bytes());
        assert!(msg.starts_with("bad.obj") && msg.contains(want), "{text:?} → {msg}");
    }
    let msg = error_of("bad.obj", b"v 0 0 0\nv \xff 0 0\n");
    assert!(msg.contains(":2:") && msg.contains("UTF-8"), "{msg}");
}

fn ply_header(format: &str, vertices: usize, extra: &str) -> String {
    format!(
        "ply\nformat {format} 1.0\ncomment test\nelement vertex {vertices}\nproperty double x\n\
         property float y\nproperty float z\nproperty uchar red\n{extra}end_header\n"
    )
}

#[test]
fn ply_ascii_faces_polygons_and_unknown_elements() {
    let text = format!(
        "{}0 0 0 255\n1 0 0 0\n1 1 0 0\n0 1 0 0\n4 0 1 2 3\n3 0 2 3\n1 2.5\n",
        ply_header(
            "ascii",
            4,
            "element face 2\nproperty list uchar int vertex_indices\nelement weird 1\n\
             property list ushort float stuff\n"
        )
    );
    let m = bytes_of("a.ply", &text).unwrap();
    assert_eq!(m.mesh.triangles, vec![[0, 1, 2], [0, 2, 3], [0, 2, 3]]);
    assert_eq!(m.mesh.positions[2], Vec3::new(1.0, 1.0, 0.0));
}

fn binary_square(big_endian: bool) -> Vec<u8> {
    let fmt = if big_endian { "binary_big_endian" } else { "binary_little_endian" };
    let mut b = ply_header(
        fmt,
        4,
        "element face 1\nproperty uchar flags\nproperty list ushort uint vertex_index\n\
         element tristrips 1\nproperty list int int vertex_indices\n",
    )
    .into_bytes();
    let f64b =
        |v: f64| if big_endian { v.to_be_bytes().to_vec() } else { v.to_le_bytes().to_vec() };
    let f32b =
        |v: f32| if big_endian { v.to_be_bytes().to_vec() } else { v.to_le_bytes().to_vec() };
    for (x, y) in [(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0)] {
        b.extend(f64b(x));
        b.extend(f32b(y as f32));
        b.extend(f32b(0.0));
        b.push(7);
    }
    b.push(1);
    let u16b = |v: u16| if big_endian { v.to_be_bytes() } else { v.to_le_bytes() };
    let u32b = |v: u32| if big_endian { v.to_be_bytes() } else { v.to_le_bytes() };
    let i32b = |v: i32| if big_endian { v.to_be_bytes() } else { v.to_le_bytes() };
    b.extend(u16b(3));
    for i in [0, 1, 2] {
        b.extend(u32b(i));
    }
    let strip = [0, 1, 3, 2, -1, 2, 3, 0];
    b.extend(i32b(strip.len() as i32));
    for i in strip {
        b.extend(i32b(i));
    }
    b
}

#[test]
fn ply_binary_both_endians_with_strips() {
    for be in [false, true] {
        let m = read_mesh_bytes(&binary_square(be), Path::new("b.ply")).unwrap();
        assert_eq!(m.mesh.triangles, vec![[0, 1, 2], [0, 1, 3], [3, 1, 2], [2, 3, 0]], "be = {be}");
        assert_eq!(m.mesh.positions[2], Vec3::new(1.0, 1.0, 0.0));
    }
}

#[test]
fn ply_errors_name_the_place() {
    let good = binary_square(false);
    let msg = error_of("t.ply", &good[..good.len() - 3]);
    assert!(
        msg.contains("t.ply: at byte") && msg.contains("tristrips") && msg.contains("end of file"),
        "{msg}"
    );
    let mut bad_index = good.clone();
    let n = bad_index.len();
    bad_index[n - 4..].copy_from_slice(&9i32.to_le_bytes());
    let msg = error_of("t.ply", &bad_index);
    assert!(msg.contains("vertex index 9 out of range"), "{msg}");

    let cases: &[(&str, &str)] = &[
        (
            "ply\nformat ascii 1.0\nelement vertex x\nend_header\n",
            "t.ply:3: element 'vertex' has count 'x'",
        ),
        ("ply\nformat foo 1.0\nend_header\n", "t.ply:2: unknown format 'foo'"),
        (
            "ply\nformat ascii 1.0\nproperty float x\nend_header\n",
            "t.ply:3: property before any element",
        ),
        (
            "ply\nformat ascii 1.0\nelement vertex 1\nproperty quad x\nend_header\n",
            "t.ply:4: unknown type",
        ),
        ("ply\nformat ascii 1.0\nelement vertex 1\n", "no 'end_header'"),
        ("ply\nelement vertex 0\nend_header\n", "no 'format'"),
        (
            "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n\
             element face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 oops\n3 0 1 2\n",
            "t.ply:12: element 'vertex' #2: property 'z': 'oops' is not a number",
        ),
        (
            "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n\
             element face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n2 0 1\n",
            "a face with 2 vertices",
        ),
        (
            "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n\
             element face 0\nproperty list uchar int vertex_indices\nend_header\n",
            "lacks an x, y or z",
        ),
        (
            "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\n\
             end_header\n0 0 0\n",
            "no faces",
        ),
        (
            "ply\nformat ascii 1.0\nelement vertex 4000000000\nproperty float x\nproperty float y\n\
             property float z\nend_header\n0 0 0\n",
            "unexpected end of file",
        ),
    ];
    for (text, want) in cases {
        let msg = error_of("t.ply", text.as_bytes());
        assert!(msg.contains(want), "{text:?} → {msg}");
    }
}

/// A glTF JSON document with the given nodes over one two-triangle primitive
/// in a data URI.
fn gltf_doc(nodes: serde_json::Value, mode: u32, index_count: usize) -> String {
    let mut bin = Vec::new();
    for p in [[0f32, 0., 0.], [1., 0., 0.], [1., 1., 0.], [0., 1., 0.]] {
        for c in p {
            bin.extend(c.to_le_bytes());
        }
    }
    for i in [0u16, 1, 2, 0, 2, 3] {
        bin.extend(i.to_le_bytes());
    }
    let uri = format!(
        "data:application/octet-stream;base64,{}",
        base64::engine::general_purpose::STANDARD.encode(&bin)
    );
    serde_json::json!({
        "asset": {"version": "2.0"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": nodes,
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "indices": 1, "mode": mode}]}],
        "buffers": [{"byteLength": bin.len(), "uri": uri}],
        "bufferViews": [
            {"buffer": 0, "byteOffset": 0, "byteLength": 48},
            {"buffer": 0, "byteOffset": 48, "byteLength": 12}
        ],
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": 4, "type": "VEC3",
             "min": [0, 0, 0], "max": [1, 1, 0]},
            {"bufferView": 1, "componentType": 5123, "count": index_count, "type": "SCALAR"}
        ]
    })
    .to_string()
}

#[test]
fn gltf_applies_node_transforms_and_mirrors_winding() {
    let nodes = serde_json::json!([
        {"children": [1], "translation": [10, 0, 0]},
        {"mesh": 0, "scale": [-1, 1, 1]}
    ]);
    let m = bytes_of("t.gltf", &gltf_doc(nodes, 4, 6)).unwrap();
    assert_eq!(m.mesh.positions[1], Vec3::new(9.0, 0.0, 0.0));
    assert_eq!(m.mesh.triangles, vec![[0, 2, 1], [0, 3, 2]]);
    assert_eq!(m.format, Format::Gltf);
    // Strips and fans.
    let strip = bytes_of("s.gltf", &gltf_doc(serde_json::json!([{"mesh": 0}]), 5, 6)).unwrap();
    assert_eq!(strip.mesh.face_count(), 4);
    let fan = bytes_of("f.gltf", &gltf_doc(serde_json::json!([{"mesh": 0}]), 6, 6)).unwrap();
    assert_eq!(fan.mesh.triangles[0], [0, 1, 2]);
}

#[test]
fn gltf_external_buffer_and_errors() {
    let dir = temp_dir("gltf");
    let glb = dir.path().join("cube.glb");
    write_mesh(&glb, &zoo::cube(), Overwrite::Yes).unwrap();
    // Re-express the GLB as .gltf + .bin with a percent-encoded name.
    let g = gltf::Gltf::open(&glb).unwrap();
    std::fs::write(dir.path().join("my cube.bin"), g.blob.as_ref().unwrap()).unwrap();
    let mut json: serde_json::Value =
        serde_json::from_slice(&g.as_json().to_vec().unwrap()).unwrap();
    json["buffers"][0]["uri"] = "my%20cube.bin".into();
    let gltf_path = dir.path().join("cube.gltf");
    std::fs::write(&gltf_path, json.to_string()).unwrap();
    assert_eq!(read_mesh(&gltf_path).unwrap().mesh, zoo::cube());

    json["buffers"][0]["uri"] = "absent.bin".into();
    std::fs::write(&gltf_path, json.to_string()).unwrap();
    let err = read_mesh(&gltf_path).unwrap_err();
    assert!(matches!(err, Error::Io { .. }) && err.to_string().contains("absent.bin"), "{err}");

    let too_many = gltf_doc(serde_json::json!([{"mesh": 0}]), 4, 60);
    let msg = error_of("x.gltf", too_many.as_bytes());
    assert!(msg.contains("accessor 1") && msg.contains("needs"), "{msg}");
    let msg = error_of("x.gltf", b"{\"asset\": 3}");
    assert!(msg.contains("x.gltf") && msg.contains("invalid glTF"), "{msg}");
    let msg = error_of("x.glb", b"glTF\x02\x00\x00\x00\x10\x00\x00\x00junkjunk");
    assert!(msg.contains("x.glb"), "{msg}");
}

#[test]
fn writes_are_atomic_and_do_not_overwrite() {
    let dir = temp_dir("atomic");
    let path = dir.path().join("t.obj");
    write_mesh(&path, &zoo::tetrahedron(), Overwrite::No).unwrap();
    let err = write_mesh(&path, &zoo::cube(), Overwrite::No).unwrap_err();
    assert!(matches!(err, Error::Exists { .. }));
    assert_eq!(read_mesh(&path).unwrap().mesh, zoo::tetrahedron());
    let failed = umesh_io::write_atomic(&dir.path().join("x.obj"), Overwrite::Yes, |w| {
        w.write_all(b"partial")?;
        Err(std::io::Error::other("disk on fire"))
    });
    assert!(failed.unwrap_err().to_string().contains("disk on fire"));
    let left: Vec<_> =
        std::fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().file_name()).collect();
    assert_eq!(left, vec![std::ffi::OsString::from("t.obj")]);
    assert!(write_mesh(dir.path().join("x.stl"), &zoo::cube(), Overwrite::Yes).is_err());
    assert!(write_mesh(dir.path().join("no/such/dir.obj"), &zoo::cube(), Overwrite::Yes).is_err());
}

#[test]
fn unknown_format_is_an_error() {
    let msg = error_of("x.stl", b"solid x\n");
    assert!(msg.contains("x.stl") && msg.contains("unknown mesh format"), "{msg}");
}

fn valid_samples() -> Vec<(&'static str, Vec<u8>)> {
    let mut glb = Vec::new();
    let dir = temp_dir("samples");
    let p = dir.path().join("c.glb");
    write_mesh(&p, &zoo::cube(), Overwrite::Yes).unwrap();
    glb.extend(std::fs::read(&p).unwrap());
    vec![
        ("s.ply", binary_square(false)),
        ("s.ply", binary_square(true)),
        ("s.glb", glb),
        ("s.gltf", gltf_doc(serde_json::json!([{"mesh": 0}]), 4, 6).into_bytes()),
        ("s.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nf 1/1 2/1 3/1\nf -1 -2 -3\n".to_vec()),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(400))]

    /// Readers never panic on corrupted files: every outcome is a mesh whose
    /// indices are in range, or an error.
    #[test]
    fn corrupted_files_never_panic(which in 0usize..5, edits in prop::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 1..8), cut in any::<prop::sample::Index>()) {
        let (name, mut bytes) = valid_samples().swap_remove(which);
        for (at, byte) in edits {
            let i = at.index(bytes.len());
            bytes[i] = byte;
        }
        let keep = cut.index(bytes.len() + 1).max(bytes.len() / 2);
        bytes.truncate(keep);
        if let Ok(m) = read_mesh_bytes(&bytes, Path::new(name)) {
            let n = m.mesh.vertex_count() as u32;
            prop_assert!(m.mesh.triangles.iter().flatten().all(|&i| i < n));
        }
    }

    #[test]
    fn arbitrary_bytes_never_panic(prefix in 0usize..5, tail in prop::collection::vec(any::<u8>(), 0..512)) {
        let heads: [&[u8]; 5] = [b"ply\n", b"glTF", b"{", b"v ", &[0x1f, 0x8b]];
        let mut bytes = heads[prefix].to_vec();
        bytes.extend(tail);
        for name in ["x.obj", "x.ply", "x.gltf"] {
            let _ = read_mesh_bytes(&bytes, Path::new(name));
        }
    }

    /// Random meshes survive every writer bit for bit.
    #[test]
    fn random_meshes_round_trip(points in prop::collection::vec(prop::array::uniform3(-1e6f32..1e6), 3..40), faces in prop::collection::vec(prop::array::uniform3(any::<prop::sample::Index>()), 1..60)) {
        let n = points.len();
        let mesh = TriMesh::new(
            points.into_iter().map(Vec3::from).collect(),
            faces.into_iter().map(|f| f.map(|i| i.index(n) as u32)).collect(),
        );
        let dir = temp_dir("prop");
        for ext in ["obj", "ply", "glb"] {
            let path = dir.path().join(format!("m.{ext}"));
            write_mesh(&path, &mesh, Overwrite::Yes).unwrap();
            prop_assert_eq!(&read_mesh(&path).unwrap().mesh, &mesh);
        }
    }
}
