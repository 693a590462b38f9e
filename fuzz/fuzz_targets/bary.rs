//! Fuzz target: the `.bary` reader must return a file whose every triangle
//! decodes, or an error, for any bytes — never panic, hang or allocate
//! without bound. Run with `cargo fuzz run bary` from `fuzz/` (seed the
//! corpus with any `.bary` that `umesh build` writes).
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(b) = umesh_io::bary::read_bary(data, std::path::Path::new("fuzz.bary")) {
        for (gi, g) in b.groups.iter().enumerate() {
            for t in 0..g.triangle_count as usize {
                let v = b.triangle_values(gi, t).expect("read_bary checked every triangle");
                assert!(!v.is_empty());
            }
        }
    }
});
