//! Wavefront OBJ in and out.
//!
//! Topology comes from the position indices alone, so UV and normal seams
//! never split a vertex, and vertices keep their file order and identity
//! across `g`/`o` groups. This reader is ours rather than tobj's: tobj
//! re-indexes vertices per object and drops unreferenced ones (motorBike's
//! 67 groups came out with 40,103 spurious vertex copies, and output vertex
//! ids no longer matched the input), and its errors carry no line number.
//! Every error here names the line.

use crate::{Error, Location, Result};
use glam::Vec3;
use std::io::Write;
use std::path::Path;
use umesh_core::TriMesh;

/// Reads an OBJ from memory; returns the mesh and the number of `v` lines.
///
/// Vertices keep their file order and identity (index `i` of the mesh is the
/// file's `v` line `i + 1`); polygons are split into fans; `vt`, `vn`,
/// groups, materials, points and lines are read past.
pub(crate) fn read(bytes: &[u8], path: &Path) -> Result<(TriMesh, usize)> {
    let mut mesh = TriMesh::default();
    let (mut textures, mut normals) = (0i64, 0i64);
    let mut polygon: Vec<u32> = Vec::new();
    for (n, raw) in bytes.split(|&b| b == b'\n').enumerate() {
        let line_no = n as u64 + 1;
        let bad = |msg: String| Error::malformed(path, Location::Line(line_no), msg);
        let raw = raw.strip_suffix(b"\r").unwrap_or(raw);
        let Ok(line) = std::str::from_utf8(raw) else {
            return Err(bad("line is not UTF-8 text".into()));
        };
        let line = line.split_once('#').map_or(line, |(l, _)| l);
        let mut words = line.split_ascii_whitespace();
        match words.next() {
            Some("v") => {
                let mut c = [0f32; 3];
                for (k, slot) in c.iter_mut().enumerate() {
                    let w = words
                        .next()
                        .ok_or_else(|| bad(format!("vertex has {k} coordinates, needs 3")))?;
                    *slot = w
                        .parse()
                        .map_err(|_| bad(format!("vertex coordinate '{w}' is not a number")))?;
                }
                mesh.positions.push(Vec3::from(c));
            }
            Some("vt") => textures += 1,
            Some("vn") => normals += 1,
            Some("f") => {
                polygon.clear();
                for w in words {
                    let mut parts = w.split('/');
                    let v = parts.next().unwrap_or("");
                    let nv = mesh.positions.len() as i64;
                    polygon.push(resolve(v, nv, "vertex").map_err(&bad)?);
                    if let Some(t) = parts.next().filter(|t| !t.is_empty()) {
                        resolve(t, textures, "texture coordinate").map_err(&bad)?;
                    }
                    if let Some(nn) = parts.next().filter(|t| !t.is_empty()) {
                        resolve(nn, normals, "normal").map_err(&bad)?;
                    }
                }
                if polygon.len() < 3 {
                    return Err(bad(format!(
                        "face with {} vertices, needs at least 3",
                        polygon.len()
                    )));
                }
                for k in 1..polygon.len() - 1 {
                    mesh.triangles.push([polygon[0], polygon[k], polygon[k + 1]]);
                }
            }
            _ => {}
        }
    }
    if mesh.triangles.is_empty() {
        return Err(Error::malformed(path, Location::File, "no faces: the file holds no 'f' line"));
    }
    let nv = mesh.positions.len();
    Ok((mesh, nv))
}

/// A 1-based (or negative, relative) OBJ index as a 0-based one, checked
/// against the `count` elements defined so far.
fn resolve(word: &str, count: i64, what: &str) -> std::result::Result<u32, String> {
    let i: i64 = word.parse().map_err(|_| format!("face index '{word}' is not an integer"))?;
    let zero_based = if i < 0 { count + i } else { i - 1 };
    if i == 0 || zero_based < 0 || zero_based >= count {
        let plural = match (what, count) {
            (_, 1) => what.to_string(),
            ("vertex", _) => "vertices".to_string(),
            _ => format!("{what}s"),
        };
        let verb = if count == 1 { "is" } else { "are" };
        return Err(format!(
            "face refers to {what} {i}, but only {count} {plural} {verb} defined before it"
        ));
    }
    Ok(zero_based as u32)
}

/// Writes `mesh` as OBJ text (`v` and 1-based `f` lines).
pub(crate) fn write(mesh: &TriMesh, w: &mut dyn Write) -> std::io::Result<()> {
    writeln!(
        w,
        "# written by umesh: {} vertices, {} triangles",
        mesh.positions.len(),
        mesh.triangles.len()
    )?;
    for p in &mesh.positions {
        writeln!(w, "v {} {} {}", p.x, p.y, p.z)?;
    }
    for t in &mesh.triangles {
        writeln!(w, "f {} {} {}", t[0] + 1, t[1] + 1, t[2] + 1)?;
    }
    Ok(())
}
