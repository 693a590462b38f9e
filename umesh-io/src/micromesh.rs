//! Micro-meshes as glTF 2.0 + `.bary` (docs/format.md):
//! the base mesh with `NV_displacement_micromap` (directions VEC3 FLOAT,
//! directionBounds VEC2 FLOAT unless folded, primitiveFlags SCALAR
//! UNSIGNED_BYTE) and a root `NV_micromaps` entry naming the `.bary`; both
//! extensions in `extensionsUsed` only, so plain viewers show the base mesh.
//! Reading accepts what other tools write (bounds folded or not, any group,
//! u-major or bird curve, the value formats of [`crate::bary`]).

use crate::bary::{BaryValues, Layout, encode_bary, read_bary};
use crate::gltf_io::write_glb_container;
use crate::{Error, Location, Overwrite, Result, write_atomic};
use glam::Vec3;
use std::path::{Path, PathBuf};
use umesh_core::{MicroMesh, MicroTopology, TriMesh};

/// Options of [`write_micromesh`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct MicromeshOptions {
    /// One `.glb` instead of `.gltf` + `.bin`.
    pub glb: bool,
    /// Value layout in the `.bary`.
    pub layout: Layout,
    /// Value encoding in the `.bary`.
    pub values: BaryValues,
}

/// The files written and their sizes.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Written {
    /// Every file written, in order.
    pub files: Vec<PathBuf>,
    /// Bytes of the `.bary`.
    pub bary_bytes: u64,
    /// Bytes of the glTF part (`.gltf` + `.bin`, or `.glb`).
    pub base_bytes: u64,
}

/// The `.bary` values of face `f`, in `layout` order.
fn face_codes(micro: &MicroMesh, codes: &[u16], layout: Layout, f: usize) -> Vec<u16> {
    let l = micro.topology.levels()[f];
    let n = 1u32 << l;
    let mut out = vec![0u16; umesh_core::micro::vertices_per_face(l)];
    for u in 0..=n {
        for v in 0..=n - u {
            out[layout.index(u, v, l)] = codes[micro.topology.vertex_id(f, u, v) as usize];
        }
    }
    out
}

/// Writes `DIR/NAME.bary` and `DIR/NAME.gltf` + `.bin` (or `.glb`).
///
/// # Errors
/// When a file exists and may not be replaced, or a write fails.
pub fn write_micromesh(
    dir: &Path,
    name: &str,
    micro: &MicroMesh,
    options: MicromeshOptions,
    overwrite: Overwrite,
) -> Result<Written> {
    let bary_name = format!("{name}.bary");
    let target = dir.join(format!("{name}.{}", if options.glb { "glb" } else { "gltf" }));
    let finite = |what: &str, ok: bool| {
        if ok {
            Ok(())
        } else {
            Err(Error::Unwritable { path: target.clone(), what: format!("non-finite {what}") })
        }
    };
    finite("base positions", micro.base.positions.iter().all(|p| p.is_finite()))?;
    finite("directions", micro.directions.iter().all(|p| p.is_finite()))?;
    finite(
        "direction bounds",
        micro.bias.iter().chain(&micro.scale).all(|b| b.is_finite())
            && micro
                .directions
                .iter()
                .zip(&micro.bias)
                .zip(&micro.scale)
                .all(|((n, b), s)| (*n * b.abs().max(s.abs()) * 2.0).is_finite()),
    )?;
    let codes = micro.unorm11();
    let bary = encode_bary(micro.topology.levels(), options.layout, options.values, |f| {
        face_codes(micro, &codes, options.layout, f)
    });
    let base = &micro.base;
    // Binary chunk: views 4-byte aligned.
    let mut bin: Vec<u8> = Vec::new();
    let mut views = Vec::new();
    let mut push = |bin: &mut Vec<u8>, data: Vec<u8>, target: Option<u32>| {
        while !bin.len().is_multiple_of(4) {
            bin.push(0);
        }
        let mut v =
            serde_json::json!({ "buffer": 0, "byteOffset": bin.len(), "byteLength": data.len() });
        if let Some(t) = target {
            v["target"] = t.into();
        }
        views.push(v);
        bin.extend(data);
    };
    let f32s =
        |it: &mut dyn Iterator<Item = f32>| it.flat_map(f32::to_le_bytes).collect::<Vec<u8>>();
    push(
        &mut bin,
        base.triangles.iter().flatten().flat_map(|i| i.to_le_bytes()).collect(),
        Some(34963),
    );
    push(&mut bin, f32s(&mut base.positions.iter().flat_map(|p| p.to_array())), Some(34962));
    push(
        &mut bin,
        f32s(&mut micro.directions.iter().flat_map(|d| d.normalize_or_zero().to_array())),
        Some(34962),
    );
    push(&mut bin, f32s(&mut micro.directions.iter().flat_map(|d| d.to_array())), None);
    let folded = micro.is_folded();
    if !folded {
        push(
            &mut bin,
            f32s(&mut micro.bias.iter().zip(&micro.scale).flat_map(|(b, s)| [*b, *s])),
            None,
        );
    }
    let flags: Vec<u8> =
        (0..base.face_count()).map(|f| micro.topology.primitive_flags(f)).collect();
    push(&mut bin, flags, None);
    let (lo, hi) = base
        .positions
        .iter()
        .fold((Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY)), |(a, b), p| {
            (a.min(*p), b.max(*p))
        });
    let nv = base.vertex_count();
    let mut accessors = vec![
        serde_json::json!({ "bufferView": 0, "componentType": 5125, "count": 3 * base.face_count(), "type": "SCALAR" }),
        serde_json::json!({ "bufferView": 1, "componentType": 5126, "count": nv, "type": "VEC3", "min": lo.to_array(), "max": hi.to_array() }),
        serde_json::json!({ "bufferView": 2, "componentType": 5126, "count": nv, "type": "VEC3" }),
        serde_json::json!({ "bufferView": 3, "componentType": 5126, "count": nv, "type": "VEC3" }),
    ];
    let mut ext = serde_json::json!({ "micromap": 0, "groupIndex": 0, "directions": 3 });
    if !folded {
        accessors.push(serde_json::json!({ "bufferView": 4, "componentType": 5126, "count": nv, "type": "VEC2" }));
        ext["directionBounds"] = 4.into();
    }
    let flag_view = views.len() - 1;
    accessors.push(serde_json::json!({ "bufferView": flag_view, "componentType": 5121, "count": base.face_count(), "type": "SCALAR" }));
    ext["primitiveFlags"] = (accessors.len() - 1).into();
    let mut json = serde_json::json!({
        "asset": { "version": "2.0", "generator": "umesh" },
        "extensionsUsed": ["NV_micromaps", "NV_displacement_micromap"],
        "extensions": { "NV_micromaps": { "micromaps": [{ "uri": bary_name }] } },
        "scene": 0,
        "scenes": [{ "nodes": [0] }],
        "nodes": [{ "mesh": 0, "name": name }],
        "meshes": [{ "name": name, "primitives": [{
            "attributes": { "POSITION": 1, "NORMAL": 2 }, "indices": 0, "mode": 4,
            "extensions": { "NV_displacement_micromap": ext }
        }] }],
        "buffers": [{ "byteLength": bin.len() }],
        "bufferViews": views,
        "accessors": accessors,
    });
    let mut files = Vec::new();
    let bary_path = dir.join(&bary_name);
    write_atomic(&bary_path, overwrite, |w| w.write_all(&bary))?;
    files.push(bary_path);
    let base_bytes;
    if options.glb {
        let path = dir.join(format!("{name}.glb"));
        write_atomic(&path, overwrite, |w| write_glb_container(&json, &bin, w))?;
        base_bytes = std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0);
        files.push(path);
    } else {
        let bin_name = format!("{name}.bin");
        json["buffers"][0]["uri"] = bin_name.clone().into();
        let bin_path = dir.join(&bin_name);
        write_atomic(&bin_path, overwrite, |w| w.write_all(&bin))?;
        let path = dir.join(format!("{name}.gltf"));
        let text = serde_json::to_vec_pretty(&json)
            .map_err(|e| Error::io(&path, std::io::Error::other(e)))?;
        write_atomic(&path, overwrite, |w| w.write_all(&text))?;
        base_bytes = bin.len() as u64 + text.len() as u64;
        files.push(bin_path);
        files.push(path);
    }
    Ok(Written { files, bary_bytes: bary.len() as u64, base_bytes })
}

/// Reads a micro-mesh from a glTF/GLB with `NV_displacement_micromap` and
/// its `.bary`: the first displaced triangle primitive of the file, in mesh
/// coordinates.
///
/// # Errors
/// When the files are missing or malformed, or use features umesh does not
/// read (map indices, compressed blocks).
pub fn read_micromesh(path: impl AsRef<Path>) -> Result<MicroMesh> {
    read_micromesh_with(path, &crate::ReadOptions::default())
}

/// [`read_micromesh`] with options.
///
/// # Errors
/// As [`read_micromesh`]; also when a dequantized micro-vertex is not
/// finite.
pub fn read_micromesh_with(
    path: impl AsRef<Path>,
    options: &crate::ReadOptions,
) -> Result<MicroMesh> {
    let path = path.as_ref();
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let gltf = crate::gltf_io::parse(&bytes, path)?;
    let buffers = crate::gltf_io::load_buffers(&gltf, path, options)?;
    crate::gltf_io::check_accessors(&gltf.document, &buffers, path)?;
    let doc = &gltf.document;
    let here = |s: String| Location::Element(s);
    let (mesh_i, prim) = doc
        .meshes()
        .flat_map(|m| m.primitives().map(move |p| (m.index(), p)))
        .find(|(_, p)| p.extension_value("NV_displacement_micromap").is_some())
        .ok_or_else(|| {
            Error::malformed(path, Location::File, "no primitive with NV_displacement_micromap")
        })?;
    let loc = || here(format!("mesh {mesh_i}, primitive {}", prim.index()));
    let ext = prim.extension_value("NV_displacement_micromap").cloned().unwrap_or_default();
    if ext.get("mapIndices").is_some() || ext.get("mapIndicesOffset").is_some() {
        return Err(Error::Unsupported {
            path: path.to_path_buf(),
            message: "NV_displacement_micromap mapIndices are not supported".into(),
        });
    }
    let reader = prim.reader(|b| buffers.get(b.index()).map(|d| d.as_slice()));
    let positions: Vec<Vec3> = reader
        .read_positions()
        .ok_or_else(|| Error::malformed(path, loc(), "no POSITION"))?
        .map(Vec3::from)
        .collect();
    let nv = positions.len();
    let indices: Vec<u32> = match reader.read_indices() {
        Some(ix) => ix.into_u32().collect(),
        None => (0..nv as u32).collect(),
    };
    if !indices.len().is_multiple_of(3) || indices.iter().any(|&i| i as usize >= nv) {
        return Err(Error::malformed(path, loc(), "indices are not triangles over the positions"));
    }
    let triangles: Vec<[u32; 3]> = indices.chunks_exact(3).map(|t| [t[0], t[1], t[2]]).collect();
    let accessor = |key: &str| -> Result<Option<gltf::Accessor<'_>>> {
        match ext.get(key) {
            None => Ok(None),
            Some(v) => {
                let i = v.as_u64().ok_or_else(|| {
                    Error::malformed(path, loc(), format!("{key} is not an accessor index"))
                })?;
                doc.accessors().nth(i as usize).map(Some).ok_or_else(|| {
                    Error::malformed(path, loc(), format!("{key} accessor {i} does not exist"))
                })
            }
        }
    };
    let get = |b: gltf::Buffer<'_>| buffers.get(b.index()).map(|d| d.as_slice());
    let directions: Vec<Vec3> = match accessor("directions")? {
        Some(a) => gltf::accessor::Iter::<[f32; 3]>::new(a, get)
            .ok_or_else(|| Error::malformed(path, loc(), "directions must be VEC3 FLOAT"))?
            .map(Vec3::from)
            .collect(),
        None => reader
            .read_normals()
            .ok_or_else(|| Error::malformed(path, loc(), "neither directions nor NORMAL"))?
            .map(Vec3::from)
            .collect(),
    };
    let (bias, scale): (Vec<f32>, Vec<f32>) = match accessor("directionBounds")? {
        Some(a) => gltf::accessor::Iter::<[f32; 2]>::new(a, get)
            .ok_or_else(|| Error::malformed(path, loc(), "directionBounds must be VEC2 FLOAT"))?
            .map(|[b, s]| (b, s))
            .unzip(),
        None => (vec![0.0; nv], vec![1.0; nv]),
    };
    let flags: Option<Vec<u8>> = match accessor("primitiveFlags")? {
        Some(a) => Some(
            gltf::accessor::Iter::<u8>::new(a, get)
                .ok_or_else(|| {
                    Error::malformed(path, loc(), "primitiveFlags must be UNSIGNED_BYTE")
                })?
                .collect(),
        ),
        None => None,
    };
    if directions.len() != nv
        || bias.len() != nv
        || flags.as_ref().is_some_and(|f| f.len() != triangles.len())
    {
        return Err(Error::malformed(
            path,
            loc(),
            "directions, bounds or flags do not match the vertex or triangle count",
        ));
    }
    // The .bary.
    let mm = ext.get("micromap").and_then(serde_json::Value::as_u64).unwrap_or(0) as usize;
    let uri = doc
        .extension_value("NV_micromaps")
        .and_then(|v| v.get("micromaps"))
        .and_then(|m| m.get(mm))
        .and_then(|m| m.get("uri"))
        .and_then(serde_json::Value::as_str)
        .ok_or_else(|| {
            Error::malformed(
                path,
                Location::File,
                format!(
                    "NV_micromaps.micromaps[{mm}] has no uri (embedded micromaps are not supported)"
                ),
            )
        })?;
    let bary_path = crate::gltf_io::resolve_uri(
        path,
        uri,
        &Location::Element(format!("NV_micromaps.micromaps[{mm}]")),
        options,
    )?;
    let bary_bytes = std::fs::read(&bary_path).map_err(|e| Error::io(&bary_path, e))?;
    let bary = read_bary(&bary_bytes, &bary_path)?;
    let group = ext.get("groupIndex").and_then(serde_json::Value::as_u64).unwrap_or(0) as usize;
    let map_offset = ext.get("mapOffset").and_then(serde_json::Value::as_u64).unwrap_or(0) as usize;
    let g = *bary
        .groups
        .get(group)
        .ok_or_else(|| Error::malformed(&bary_path, Location::File, format!("no group {group}")))?;
    if (g.triangle_count as usize) < map_offset + triangles.len() {
        return Err(Error::malformed(
            &bary_path,
            Location::Element(format!("group {group}")),
            format!("{} triangles for a primitive of {}", g.triangle_count, triangles.len()),
        ));
    }
    let levels: Vec<u8> = (0..triangles.len())
        .map(|t| bary.triangles[g.triangle_first as usize + map_offset + t].level as u8)
        .collect();
    let base = TriMesh::new(positions, triangles);
    let topology = MicroTopology::new(&base, levels)
        .map_err(|e| Error::malformed(path, loc(), format!("micro-map levels: {e}")))?;
    if let Some(flags) = &flags
        && let Some(f) =
            (0..base.face_count()).find(|&f| flags[f] & 7 != topology.primitive_flags(f))
    {
        return Err(Error::malformed(
            path,
            loc(),
            format!(
                "primitiveFlags of triangle {f} are {}, but the levels imply {}",
                flags[f] & 7,
                topology.primitive_flags(f)
            ),
        ));
    }
    let mut values = vec![f32::NAN; topology.vertex_count()];
    for f in 0..base.face_count() {
        let v = bary.triangle_values(group, map_offset + f).map_err(|m| {
            Error::malformed(&bary_path, Location::Element(format!("triangle {f}")), m)
        })?;
        let l = topology.levels()[f];
        let n = 1u32 << l;
        let dec = topology.primitive_flags(f);
        for u in 0..=n {
            for w in 0..=n - u {
                // Odd slots of a decimated edge are not vertices of the mesh
                // (edge 0: v = 0, edge 1: u + v = n, edge 2: u = 0).
                let (uu, vv) = (u, w);
                let on_decimated = umesh_core::micro::edge_position(uu, vv, n)
                    .is_some_and(|(k, i)| dec & (1 << k) != 0 && i % 2 == 1);
                if on_decimated {
                    continue;
                }
                let id = topology.vertex_id(f, uu, vv) as usize;
                if values[id].is_nan() {
                    values[id] = v[bary.layout.index(uu, vv, l)];
                }
            }
        }
    }
    let values = values.into_iter().map(|v| if v.is_nan() { 0.0 } else { v }).collect();
    let micro = MicroMesh { base, directions, bias, scale, topology, values };
    // Finite bias, scale and values can still overflow once combined (a
    // group scale of 1e38): such a micro-mesh cannot be measured or drawn.
    if let Some(id) = micro.positions().iter().position(|p| !p.is_finite()) {
        let o = micro.topology.origin(id as u32);
        return Err(Error::malformed(
            &bary_path,
            Location::Element(format!("micro-vertex {id} (base face {})", o.face)),
            "the dequantized position is not finite (bounds, group bias/scale and values overflow)",
        ));
    }
    Ok(micro)
}

/// The files a micro-mesh glTF consists of: the glTF itself, its external
/// buffers, and the `.bary` its first `NV_micromaps` entry names.
///
/// # Errors
/// When the glTF cannot be read or parsed.
pub fn micromesh_files(path: impl AsRef<Path>) -> Result<(Vec<PathBuf>, Option<PathBuf>)> {
    let path = path.as_ref();
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let gltf = crate::gltf_io::parse(&bytes, path)?;
    let dir = path.parent().unwrap_or(Path::new("."));
    let mut base = vec![path.to_path_buf()];
    for b in gltf.document.buffers() {
        if let gltf::buffer::Source::Uri(uri) = b.source()
            && !uri.starts_with("data:")
        {
            base.push(dir.join(uri));
        }
    }
    let bary = gltf
        .document
        .extension_value("NV_micromaps")
        .and_then(|v| v.get("micromaps"))
        .and_then(|m| m.get(0))
        .and_then(|m| m.get("uri"))
        .and_then(serde_json::Value::as_str)
        .map(|u| dir.join(u));
    Ok((base, bary))
}
