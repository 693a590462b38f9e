//! Fuzz target: the obj reader must return a valid mesh or an error for any
//! bytes, never panic. Run with `cargo fuzz run obj` from `fuzz/`.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(m) = umesh_io::read_mesh_bytes(data, std::path::Path::new("fuzz.obj")) {
        let n = m.mesh.positions.len() as u32;
        assert!(m.mesh.triangles.iter().flatten().all(|&i| i < n));
    }
});
