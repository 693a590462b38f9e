//! `umesh info`: per file, the counts and defects that decide whether a mesh
//! can be turned into a micro-mesh, and what cleanup would change.
//!
//! Topology is reported on the welded mesh (bit-identical positions, or
//! within `--weld-eps`), the way `shared/data/MANIFEST.md` counts it. With
//! `--json`, one JSON object per file per line (JSON Lines); the keys are a
//! stable schema (see the README).

use anyhow::Result;
use clap::Args;
use serde_json::{Value, json};
use std::path::PathBuf;
use std::process::ExitCode;
use umesh_core::{
    CleanupParams, CleanupReport, TriMesh, ValidationReport, cleanup, sample, validate, weld,
};
use umesh_io::LoadedMesh;

/// Arguments of `umesh info`.
#[derive(Args, Debug)]
pub struct InfoArgs {
    /// Mesh files (.obj, .ply, .gltf, .glb, each optionally .gz); the
    /// built-in sample when none is given.
    files: Vec<PathBuf>,
    /// Print one JSON object per file and line instead of a table.
    #[arg(long)]
    json: bool,
    /// Weld vertices closer than this distance (in file units) instead of
    /// only bit-identical positions.
    #[arg(long, value_name = "DISTANCE")]
    weld_eps: Option<f32>,
}

/// Everything `info` reports about one mesh.
pub struct Info {
    name: String,
    loaded: LoadedMesh,
    report: ValidationReport,
    cleanup: CleanupReport,
}

pub fn run(args: &InfoArgs) -> Result<ExitCode> {
    if let Some(eps) = args.weld_eps {
        anyhow::ensure!(
            eps.is_finite() && eps >= 0.0,
            "--weld-eps must be a non-negative number, got {eps}"
        );
    }
    let inputs: Vec<Option<&PathBuf>> =
        if args.files.is_empty() { vec![None] } else { args.files.iter().map(Some).collect() };
    let mut failed = false;
    for (i, input) in inputs.iter().enumerate() {
        let result = match input {
            None => Ok(sample_loaded()),
            Some(path) => {
                let spinner = crate::progress::Spinner::new(format!("reading {}", path.display()));
                let r = umesh_io::read_mesh_with(path, &crate::read_options());
                spinner.finish();
                r
            }
        };
        let name = input.map_or(sample::SAMPLE_NAME.to_string(), |p| p.display().to_string());
        match result {
            Ok(loaded) => {
                let info = inspect(name, loaded, args.weld_eps);
                if args.json {
                    println!("{}", to_json(&info));
                } else {
                    if i > 0 {
                        println!();
                    }
                    print_table(&info);
                }
            }
            Err(e) => {
                failed = true;
                if args.json {
                    println!("{}", json!({ "file": name, "error": e.to_string() }));
                }
                eprintln!("umesh: error: {e}");
            }
        }
    }
    Ok(if failed { ExitCode::FAILURE } else { ExitCode::SUCCESS })
}

fn sample_loaded() -> LoadedMesh {
    let mesh = sample::default_mesh();
    LoadedMesh {
        file_vertices: mesh.vertex_count(),
        mesh,
        format: umesh_io::Format::Obj,
        gzipped: false,
    }
}

/// Validates the welded mesh and dry-runs cleanup.
pub fn inspect(name: String, loaded: LoadedMesh, weld_eps: Option<f32>) -> Info {
    let mut welded: TriMesh = loaded.mesh.clone();
    weld(&mut welded, weld_eps);
    let report = validate(&welded);
    let mut cleaned = loaded.mesh.clone();
    let params = CleanupParams { weld_epsilon: weld_eps, ..CleanupParams::default() };
    let cleanup = cleanup(&mut cleaned, &params);
    Info { name, loaded, report, cleanup }
}

fn format_name(l: &LoadedMesh, name: &str) -> String {
    if name == sample::SAMPLE_NAME {
        return "built-in sample".into();
    }
    format!("{}{}", l.format.name(), if l.gzipped { ", gzip" } else { "" })
}

fn to_json(info: &Info) -> Value {
    let r = &info.report;
    let bbox = info.loaded.mesh.bounding_box();
    let c = &info.cleanup;
    json!({
        "file": info.name,
        "format": format_name(&info.loaded, &info.name),
        "faces": r.faces,
        "vertices": info.loaded.file_vertices,
        "vertices_welded": r.referenced_vertices,
        "edges": r.edges,
        "boundary_edges": r.boundary_edges.len(),
        "boundary_loops": r.boundary_loops,
        "non_manifold_edges": r.non_manifold_edges.len(),
        "non_manifold_vertices": r.non_manifold_vertices.len(),
        "inconsistent_edges": r.inconsistent_edges.len(),
        "degenerate_faces": r.degenerate_faces.len(),
        "duplicate_faces": r.duplicate_faces.len(),
        "non_finite_vertices": r.non_finite_vertices.len(),
        "components": r.components,
        "orientable": r.orientable,
        "watertight": r.is_watertight(),
        "euler_characteristic": r.euler_characteristic,
        "genus": r.genus,
        "bbox_min": bbox.map(|b| b.min.to_array()),
        "bbox_max": bbox.map(|b| b.max.to_array()),
        "cleanup": {
            "vertices_welded": c.vertices_welded,
            "unreferenced_vertices": c.unreferenced_vertices,
            "degenerate_faces": c.degenerate_faces,
            "duplicate_faces": c.duplicate_faces,
            "non_finite_faces": c.non_finite_faces,
            "faces_flipped": c.faces_flipped,
            "non_orientable_patches": c.non_orientable_patches,
        },
    })
}

/// `1234567` → `1,234,567`.
fn grouped(n: usize) -> String {
    let s = n.to_string();
    let mut out = String::new();
    for (i, ch) in s.chars().enumerate() {
        if i > 0 && (s.len() - i).is_multiple_of(3) {
            out.push(',');
        }
        out.push(ch);
    }
    out
}

/// A coordinate for people: four decimals in the everyday range, five
/// significant digits in scientific notation outside it.
pub(crate) fn number(x: f64) -> String {
    if x == 0.0 || (1e-3..1e6).contains(&x.abs()) { format!("{x:.4}") } else { format!("{x:.4e}") }
}

/// `count` and the noun, plural unless the count is one.
fn counted(count: usize, one: &str, many: &str) -> String {
    format!("{} {}", grouped(count), if count == 1 { one } else { many })
}

fn print_table(info: &Info) {
    let r = &info.report;
    let yes = |b: bool| if b { "yes" } else { "no" };
    println!("{} ({})", info.name, format_name(&info.loaded, &info.name));
    println!("  faces               {}", grouped(r.faces));
    println!(
        "  vertices            {} in file, {} after welding",
        grouped(info.loaded.file_vertices),
        grouped(r.referenced_vertices)
    );
    println!("  edges               {}", grouped(r.edges));
    println!(
        "  boundary            {} in {}",
        counted(r.boundary_edges.len(), "edge", "edges"),
        counted(r.boundary_loops, "loop", "loops")
    );
    println!(
        "  non-manifold        {}, {}",
        counted(r.non_manifold_edges.len(), "edge", "edges"),
        counted(r.non_manifold_vertices.len(), "vertex", "vertices")
    );
    println!("  inconsistent edges  {}", grouped(r.inconsistent_edges.len()));
    println!(
        "  degenerate faces    {}   duplicate faces {}",
        grouped(r.degenerate_faces.len()),
        grouped(r.duplicate_faces.len())
    );
    if !r.non_finite_vertices.is_empty() {
        println!("  non-finite vertices {}", grouped(r.non_finite_vertices.len()));
    }
    println!("  components          {}", r.components);
    println!("  watertight          {}", yes(r.is_watertight()));
    match r.genus {
        Some(g) => println!(
            "  genus               {g}   (Euler characteristic {})",
            r.euler_characteristic
        ),
        None => println!(
            "  genus               undefined{}   (Euler characteristic {})",
            if r.orientable { "" } else { ", not orientable" },
            r.euler_characteristic
        ),
    }
    if let Some(b) = info.loaded.mesh.bounding_box() {
        let n = |x: f32| number(f64::from(x));
        println!(
            "  bounding box        ({}, {}, {}) → ({}, {}, {}), diagonal {}",
            n(b.min.x),
            n(b.min.y),
            n(b.min.z),
            n(b.max.x),
            n(b.max.y),
            n(b.max.z),
            number(b.diagonal())
        );
    }
    let c = &info.cleanup;
    let mut changes = Vec::new();
    let mut add = |n: usize, what: &str| {
        if n > 0 {
            changes.push(format!("{} {what}", grouped(n)));
        }
    };
    add(c.vertices_welded, "vertices welded");
    add(c.unreferenced_vertices, "unreferenced vertices dropped");
    add(c.out_of_range_faces, "faces with bad indices dropped");
    add(c.non_finite_faces, "faces with non-finite corners dropped");
    add(c.degenerate_faces, "degenerate faces dropped");
    add(c.duplicate_faces, "duplicate faces dropped");
    add(c.faces_flipped, "faces flipped");
    if changes.is_empty() {
        println!("  cleanup would       change nothing");
    } else {
        println!("  cleanup would       {}", changes.join(", "));
    }
    if c.non_orientable_patches > 0 {
        println!("  note                {} patch(es) cannot be oriented", c.non_orientable_patches);
    }
}
