//! Load + validate benchmarks: read a mesh file, weld bit-identical
//! positions and validate, as `umesh info` does. Uses the shared dataset
//! (`../shared/data/meshes`) when present and the built-in sample (written
//! to a temporary PLY) always.

use criterion::{Criterion, criterion_group, criterion_main};
use std::path::PathBuf;
use umesh_core::{validate, weld};

fn load_and_validate(path: &std::path::Path) -> usize {
    let loaded = umesh_io::read_mesh(path).expect("benchmark input loads");
    let mut mesh = loaded.mesh;
    weld(&mut mesh, None);
    validate(&mesh).edges
}

fn bench(c: &mut Criterion) {
    let mut group = c.benchmark_group("load_validate");
    group.sample_size(10);
    let data = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/meshes");
    for name in ["igea.ply", "motorBike.obj.gz"] {
        let path = data.join(name);
        if path.exists() {
            group.bench_function(name, |b| b.iter(|| load_and_validate(&path)));
        } else {
            eprintln!("skipping {name}: {} not found", path.display());
        }
    }
    let tmp = std::env::temp_dir().join(format!("umesh-bench-sample-{}.ply", std::process::id()));
    umesh_io::write_mesh(&tmp, &umesh_core::sample::default_mesh(), umesh_io::Overwrite::Yes)
        .expect("temporary sample is written");
    group.bench_function("sample.ply", |b| b.iter(|| load_and_validate(&tmp)));
    group.finish();
    let _ = std::fs::remove_file(&tmp);
}

criterion_group!(benches, bench);
criterion_main!(benches);
