//! glTF 2.0 in (`.gltf` with external or data-URI buffers, `.glb`) and GLB
//! out.
//!
//! Reading takes every triangle primitive (`TRIANGLES`, `TRIANGLE_STRIP`,
//! `TRIANGLE_FAN`) of the default scene (the first scene when none is
//! marked; every mesh once when the file has no scene), with node transforms
//! applied; a transform that mirrors reverses the winding so faces stay
//! front-facing. Points and lines are skipped. Writing builds the JSON with
//! `serde_json` and the container with `gltf::binary::Glb`.

use crate::{Error, Location, Result};
use base64::Engine;
use glam::{Mat4, Vec3};
use gltf::mesh::Mode;
use std::borrow::Cow;
use std::io::Write;
use std::path::Path;
use umesh_core::TriMesh;

/// Reads a glTF or GLB from memory; `path` locates external buffers.
pub(crate) fn read(
    bytes: &[u8],
    path: &Path,
    options: &crate::ReadOptions,
) -> Result<(TriMesh, usize)> {
    let gltf = parse(bytes, path)?;
    let buffers = load_buffers(&gltf, path, options)?;
    check_accessors(&gltf.document, &buffers, path)?;

    let mut mesh = TriMesh::default();
    let mut file_vertices = 0usize;
    let mut skipped_modes = 0usize;
    let mut add = |m: &gltf::Mesh, xf: Mat4, mesh: &mut TriMesh| -> Result<()> {
        for prim in m.primitives() {
            let here =
                || Location::Element(format!("mesh {}, primitive {}", m.index(), prim.index()));
            let mode = prim.mode();
            if !matches!(mode, Mode::Triangles | Mode::TriangleStrip | Mode::TriangleFan) {
                skipped_modes += 1;
                continue;
            }
            let reader = prim.reader(|b| buffers.get(b.index()).map(|d| d.as_slice()));
            let Some(positions) = reader.read_positions() else {
                return Err(Error::malformed(path, here(), "triangle primitive without POSITION"));
            };
            let base = mesh.positions.len();
            mesh.positions.extend(positions.map(|p| xf.transform_point3(Vec3::from(p))));
            let count = mesh.positions.len() - base;
            file_vertices += count;
            let indices: Vec<u32> = match reader.read_indices() {
                Some(ix) => ix.into_u32().collect(),
                None => (0..count as u32).collect(),
            };
            if let Some(&bad) = indices.iter().find(|&&i| i as usize >= count) {
                return Err(Error::malformed(
                    path,
                    here(),
                    format!("index {bad} out of range (the primitive has {count} vertices)"),
                ));
            }
            let tris = assemble(mode, &indices);
            let mirrored = xf.determinant() < 0.0;
            mesh.triangles.extend(tris.into_iter().map(|[a, b, c]| {
                let [a, b, c] = [a, b, c].map(|i| i + base as u32);
                if mirrored { [a, c, b] } else { [a, b, c] }
            }));
        }
        Ok(())
    };

    let doc = &gltf.document;
    let scene = doc.default_scene().or_else(|| doc.scenes().next());
    match scene {
        Some(scene) => {
            // Iterative walk: a malicious file cannot overflow the stack (and
            // gltf's validation rejects node cycles).
            let mut stack: Vec<(gltf::Node, Mat4)> =
                scene.nodes().map(|n| (n, Mat4::IDENTITY)).collect();
            let mut visited = 0usize;
            while let Some((node, parent)) = stack.pop() {
                visited += 1;
                if visited > 10 * doc.nodes().len() + 10 {
                    return Err(Error::malformed(
                        path,
                        Location::File,
                        "the node hierarchy is cyclic",
                    ));
                }
                let xf = parent * Mat4::from_cols_array_2d(&node.transform().matrix());
                if let Some(m) = node.mesh() {
                    add(&m, xf, &mut mesh)?;
                }
                stack.extend(node.children().map(|c| (c, xf)));
            }
        }
        None => {
            for m in doc.meshes() {
                add(&m, Mat4::IDENTITY, &mut mesh)?;
            }
        }
    }
    if mesh.triangles.is_empty() {
        let why = if skipped_modes > 0 { " (only points or lines)" } else { "" };
        return Err(Error::malformed(
            path,
            Location::File,
            format!("no triangles in the scene{why}"),
        ));
    }
    Ok((mesh, file_vertices))
}

/// Triangles of a primitive from its index list.
fn assemble(mode: Mode, ix: &[u32]) -> Vec<[u32; 3]> {
    match mode {
        Mode::TriangleStrip => (0..ix.len().saturating_sub(2))
            .map(|i| {
                if i % 2 == 0 {
                    [ix[i], ix[i + 1], ix[i + 2]]
                } else {
                    [ix[i + 1], ix[i], ix[i + 2]]
                }
            })
            .collect(),
        Mode::TriangleFan => {
            (1..ix.len().saturating_sub(1)).map(|i| [ix[0], ix[i], ix[i + 1]]).collect()
        }
        _ => ix.chunks_exact(3).map(|t| [t[0], t[1], t[2]]).collect(),
    }
}

/// Parses a glTF or GLB; errors say "invalid glTF" once.
pub(crate) fn parse(bytes: &[u8], path: &Path) -> Result<gltf::Gltf> {
    gltf::Gltf::from_slice(bytes).map_err(|e| {
        let text = e.to_string();
        let text = text.strip_prefix("invalid glTF: ").unwrap_or(&text);
        Error::malformed(path, Location::File, format!("invalid glTF: {text}"))
    })
}

/// The file an external URI of the glTF at `path` names. Unless `options`
/// allow it, a URI must stay inside the glTF's folder: no scheme, no
/// absolute path, no `..` above the folder.
pub(crate) fn resolve_uri(
    path: &Path,
    uri: &str,
    here: &Location,
    options: &crate::ReadOptions,
) -> Result<std::path::PathBuf> {
    let decoded = percent_decode(uri);
    let rel = Path::new(&decoded);
    if !options.allow_outside_uris {
        use std::path::Component;
        let mut depth = 0i64;
        let mut outside = uri.contains("://");
        for c in rel.components() {
            match c {
                Component::Normal(_) => depth += 1,
                Component::CurDir => {}
                Component::ParentDir => {
                    depth -= 1;
                    outside |= depth < 0;
                }
                Component::RootDir | Component::Prefix(_) => outside = true,
            }
        }
        if outside {
            return Err(Error::malformed(
                path,
                here.clone(),
                format!(
                    "URI {uri:?} points outside the glTF's folder (refused; allow it explicitly to read it)"
                ),
            ));
        }
    }
    Ok(path.parent().unwrap_or(Path::new(".")).join(rel))
}

pub(crate) fn load_buffers(
    gltf: &gltf::Gltf,
    path: &Path,
    options: &crate::ReadOptions,
) -> Result<Vec<Vec<u8>>> {
    let mut out = Vec::new();
    for buffer in gltf.document.buffers() {
        let here = || Location::Element(format!("buffer {}", buffer.index()));
        let data = match buffer.source() {
            gltf::buffer::Source::Bin => gltf.blob.clone().ok_or_else(|| {
                Error::malformed(path, here(), "refers to a GLB binary chunk that is missing")
            })?,
            gltf::buffer::Source::Uri(uri) => {
                if let Some(rest) = uri.strip_prefix("data:") {
                    let (_, payload) = rest
                        .split_once(";base64,")
                        .ok_or_else(|| Error::malformed(path, here(), "data URI is not base64"))?;
                    base64::engine::general_purpose::STANDARD.decode(payload).map_err(|e| {
                        Error::malformed(path, here(), format!("bad base64 data URI: {e}"))
                    })?
                } else {
                    let file = resolve_uri(path, uri, &here(), options)?;
                    std::fs::read(&file).map_err(|e| Error::io(file, e))?
                }
            }
        };
        if data.len() < buffer.length() {
            return Err(Error::malformed(
                path,
                here(),
                format!("holds {} bytes but declares byteLength {}", data.len(), buffer.length()),
            ));
        }
        out.push(data);
    }
    Ok(out)
}

/// Rejects accessors that would read past their buffer view or buffer, so
/// that a truncated file is an error and not a silently shorter mesh.
pub(crate) fn check_accessors(
    doc: &gltf::Document,
    buffers: &[Vec<u8>],
    path: &Path,
) -> Result<()> {
    for view in doc.views() {
        let end = view.offset() as u64 + view.length() as u64;
        if end > buffers[view.buffer().index()].len() as u64 {
            return Err(Error::malformed(
                path,
                Location::Element(format!("bufferView {}", view.index())),
                format!("ends at byte {end}, past the end of buffer {}", view.buffer().index()),
            ));
        }
    }
    for acc in doc.accessors() {
        let Some(view) = acc.view() else { continue };
        let elem = acc.size();
        let stride = view.stride().unwrap_or(elem);
        if acc.count() == 0 {
            continue;
        }
        let need = acc.offset() as u64 + stride as u64 * (acc.count() as u64 - 1) + elem as u64;
        if need > view.length() as u64 {
            return Err(Error::malformed(
                path,
                Location::Element(format!("accessor {}", acc.index())),
                format!("needs {need} bytes but bufferView {} has {}", view.index(), view.length()),
            ));
        }
    }
    Ok(())
}

fn percent_decode(uri: &str) -> String {
    let hex = |b: u8| (b as char).to_digit(16).map(|d| d as u8);
    let bytes = uri.as_bytes();
    let mut out = Vec::with_capacity(bytes.len());
    let mut i = 0;
    while i < bytes.len() {
        if bytes[i] == b'%'
            && i + 2 < bytes.len()
            && let (Some(h), Some(l)) = (hex(bytes[i + 1]), hex(bytes[i + 2]))
        {
            out.push(h << 4 | l);
            i += 3;
            continue;
        }
        out.push(bytes[i]);
        i += 1;
    }
    String::from_utf8_lossy(&out).into_owned()
}

/// Writes `mesh` as a GLB: one buffer, one mesh with one indexed primitive.
pub(crate) fn write_glb(mesh: &TriMesh, w: &mut dyn Write) -> std::io::Result<()> {
    let mut bin = Vec::with_capacity(12 * mesh.positions.len() + 12 * mesh.triangles.len());
    for p in &mesh.positions {
        for c in p.to_array() {
            bin.extend_from_slice(&c.to_le_bytes());
        }
    }
    let pos_len = bin.len();
    for t in &mesh.triangles {
        for &i in t {
            bin.extend_from_slice(&i.to_le_bytes());
        }
    }
    let idx_len = bin.len() - pos_len;
    let (min, max) = mesh
        .positions
        .iter()
        .fold((Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY)), |(lo, hi), p| {
            (lo.min(*p), hi.max(*p))
        });
    let (min, max) = if mesh.positions.is_empty() { (Vec3::ZERO, Vec3::ZERO) } else { (min, max) };
    let json = serde_json::json!({
        "asset": { "version": "2.0", "generator": "umesh" },
        "scene": 0,
        "scenes": [{ "nodes": [0] }],
        "nodes": [{ "mesh": 0 }],
        "meshes": [{ "primitives": [{ "attributes": { "POSITION": 0 }, "indices": 1, "mode": 4 }] }],
        "buffers": [{ "byteLength": bin.len() }],
        "bufferViews": [
            { "buffer": 0, "byteOffset": 0, "byteLength": pos_len, "target": 34962 },
            { "buffer": 0, "byteOffset": pos_len, "byteLength": idx_len, "target": 34963 }
        ],
        "accessors": [
            { "bufferView": 0, "componentType": 5126, "count": mesh.positions.len(), "type": "VEC3",
              "min": min.to_array(), "max": max.to_array() },
            { "bufferView": 1, "componentType": 5125, "count": 3 * mesh.triangles.len(), "type": "SCALAR" }
        ]
    });
    write_glb_container(&json, &bin, w)
}

/// Writes a GLB container from its JSON and binary chunks (padded as the
/// spec requires).
pub(crate) fn write_glb_container(
    json: &serde_json::Value,
    bin: &[u8],
    w: &mut dyn Write,
) -> std::io::Result<()> {
    let json = serde_json::to_vec(json).map_err(std::io::Error::other)?;
    let glb = gltf::binary::Glb {
        header: gltf::binary::Header { magic: *b"glTF", version: 2, length: 0 },
        json: Cow::Owned(json),
        bin: Some(Cow::Borrowed(bin)),
    };
    let bytes = glb.to_vec().map_err(std::io::Error::other)?;
    w.write_all(&bytes)
}
