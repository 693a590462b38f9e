//! Loads a micro-mesh glTF and prints its counts (a quick interop check):
//! `cargo run -p umesh-io --example peer -- FILE.gltf`.
fn main() {
    for path in std::env::args().skip(1) {
        match umesh_io::read_micromesh(&path) {
            Ok(m) => {
                let t = m.tessellate();
                let mut w = t.clone();
                umesh_core::weld(&mut w, None);
                let r = umesh_core::validate(&w);
                println!(
                    "{path}: base {} faces, {} micro-faces, {} micro-vertices, watertight {}, shell {:?}",
                    m.base.face_count(),
                    t.face_count(),
                    t.vertex_count(),
                    r.is_watertight(),
                    m.shell_volume()
                );
            }
            Err(e) => println!("{path}: error: {e}"),
        }
    }
}
