//! PLY in (ASCII, binary little- and big-endian) and binary PLY out.
//!
//! Reads `vertex` positions (`x`, `y`, `z` of any scalar type), `face` lists
//! (`vertex_indices` or `vertex_index`, any integer count and index types;
//! polygons are split into fans) and `tristrips` lists (strips separated by
//! −1, alternating winding, degenerate stitching triangles dropped). Every
//! other element and property is parsed and skipped. Errors give the line
//! (header and ASCII body) or byte offset (binary body).

use crate::{Error, Location, Result};
use glam::Vec3;
use std::io::Write;
use std::path::Path;
use umesh_core::TriMesh;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Scalar {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    F32,
    F64,
}

impl Scalar {
    fn parse(s: &str) -> Option<Self> {
        Some(match s {
            "char" | "int8" => Scalar::I8,
            "uchar" | "uint8" => Scalar::U8,
            "short" | "int16" => Scalar::I16,
            "ushort" | "uint16" => Scalar::U16,
            "int" | "int32" => Scalar::I32,
            "uint" | "uint32" => Scalar::U32,
            "float" | "float32" => Scalar::F32,
            "double" | "float64" => Scalar::F64,
            _ => return None,
        })
    }

    fn is_integer(self) -> bool {
        !matches!(self, Scalar::F32 | Scalar::F64)
    }
}

#[derive(Clone, Debug)]
enum Kind {
    Scalar(Scalar),
    List { count: Scalar, item: Scalar },
}

#[derive(Clone, Debug)]
struct Property {
    name: String,
    kind: Kind,
}

#[derive(Clone, Debug)]
struct Element {
    name: String,
    count: u64,
    properties: Vec<Property>,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Encoding {
    Ascii,
    BinaryLe,
    BinaryBe,
}

/// A value source for the body: binary bytes or ASCII tokens.
trait Body {
    fn scalar(&mut self, ty: Scalar) -> std::result::Result<f64, String>;
    fn integer(&mut self, ty: Scalar) -> std::result::Result<i64, String>;
    fn location(&self) -> Location;
}

struct Binary<'a> {
    data: &'a [u8],
    pos: usize,
    big_endian: bool,
}

impl Binary<'_> {
    fn take<const N: usize>(&mut self) -> std::result::Result<[u8; N], String> {
        let end = self.pos + N;
        let bytes =
            self.data.get(self.pos..end).ok_or_else(|| "unexpected end of file".to_string())?;
        self.pos = end;
        let mut out = [0u8; N];
        out.copy_from_slice(bytes);
        if self.big_endian {
            out.reverse();
        }
        Ok(out)
    }
}

impl Body for Binary<'_> {
    fn scalar(&mut self, ty: Scalar) -> std::result::Result<f64, String> {
        Ok(match ty {
            Scalar::F32 => f32::from_le_bytes(self.take()?) as f64,
            Scalar::F64 => f64::from_le_bytes(self.take()?),
            _ => self.integer(ty)? as f64,
        })
    }

    fn integer(&mut self, ty: Scalar) -> std::result::Result<i64, String> {
        Ok(match ty {
            Scalar::I8 => i8::from_le_bytes(self.take()?) as i64,
            Scalar::U8 => u8::from_le_bytes(self.take()?) as i64,
            Scalar::I16 => i16::from_le_bytes(self.take()?) as i64,
            Scalar::U16 => u16::from_le_bytes(self.take()?) as i64,
            Scalar::I32 => i32::from_le_bytes(self.take()?) as i64,
            Scalar::U32 => u32::from_le_bytes(self.take()?) as i64,
            Scalar::F32 | Scalar::F64 => {
                return Err(format!(
                    "a list count or index stored as {ty:?} (must be an integer type)"
                ));
            }
        })
    }

    fn location(&self) -> Location {
        Location::Byte(self.pos as u64)
    }
}

struct Ascii<'a> {
    data: &'a [u8],
    pos: usize,
    line: u64,
}

impl<'a> Ascii<'a> {
    fn token(&mut self) -> std::result::Result<&'a str, String> {
        while let Some(&b) = self.data.get(self.pos) {
            if b == b'\n' {
                self.line += 1;
            } else if !b.is_ascii_whitespace() {
                break;
            }
            self.pos += 1;
        }
        let start = self.pos;
        while self.data.get(self.pos).is_some_and(|b| !b.is_ascii_whitespace()) {
            self.pos += 1;
        }
        if start == self.pos {
            return Err("unexpected end of file".into());
        }
        std::str::from_utf8(&self.data[start..self.pos])
            .map_err(|_| "a value that is not text".to_string())
    }
}

impl Body for Ascii<'_> {
    fn scalar(&mut self, ty: Scalar) -> std::result::Result<f64, String> {
        if ty.is_integer() {
            return self.integer(ty).map(|v| v as f64);
        }
        let t = self.token()?;
        t.parse::<f64>().map_err(|_| format!("'{t}' is not a number"))
    }

    fn integer(&mut self, ty: Scalar) -> std::result::Result<i64, String> {
        let t = self.token()?;
        if !ty.is_integer() {
            return Err(format!(
                "a list count or index stored as {ty:?} (must be an integer type)"
            ));
        }
        t.parse::<i64>().map_err(|_| format!("'{t}' is not an integer"))
    }

    fn location(&self) -> Location {
        Location::Line(self.line)
    }
}

struct Header {
    encoding: Encoding,
    elements: Vec<Element>,
    body_start: usize,
    /// The line the body starts on (for ASCII locations).
    body_line: u64,
}

fn parse_header(bytes: &[u8], path: &Path) -> Result<Header> {
    let bad = |line: u64, msg: String| Error::malformed(path, Location::Line(line), msg);
    if !bytes.starts_with(b"ply\n") && !bytes.starts_with(b"ply\r\n") {
        return Err(bad(1, "not a PLY file: it must start with the line 'ply'".into()));
    }
    let mut pos = 0usize;
    let mut line_no = 0u64;
    let mut encoding = None;
    let mut elements: Vec<Element> = Vec::new();
    loop {
        let Some(len) = bytes[pos..].iter().position(|&b| b == b'\n') else {
            return Err(bad(line_no + 1, "header has no 'end_header' line".into()));
        };
        let raw = &bytes[pos..pos + len];
        pos += len + 1;
        line_no += 1;
        let line =
            std::str::from_utf8(raw).map_err(|_| bad(line_no, "header line is not text".into()))?;
        let words: Vec<&str> = line.split_whitespace().collect();
        match words.as_slice() {
            ["ply"] if line_no == 1 => {}
            ["end_header"] => break,
            ["comment", ..] | ["obj_info", ..] | [] => {}
            ["format", f, version] => {
                if *version != "1.0" {
                    return Err(bad(line_no, format!("PLY version {version} (only 1.0 exists)")));
                }
                encoding = Some(match *f {
                    "ascii" => Encoding::Ascii,
                    "binary_little_endian" => Encoding::BinaryLe,
                    "binary_big_endian" => Encoding::BinaryBe,
                    other => return Err(bad(line_no, format!("unknown format '{other}'"))),
                });
            }
            ["element", name, count] => {
                let count = count.parse::<u64>().map_err(|_| {
                    bad(line_no, format!("element '{name}' has count '{count}', not a number"))
                })?;
                elements.push(Element { name: name.to_string(), count, properties: Vec::new() });
            }
            ["property", "list", count, item, name] => {
                let el = elements
                    .last_mut()
                    .ok_or_else(|| bad(line_no, "property before any element".into()))?;
                let count = Scalar::parse(count)
                    .ok_or_else(|| bad(line_no, format!("unknown type '{count}'")))?;
                let item = Scalar::parse(item)
                    .ok_or_else(|| bad(line_no, format!("unknown type '{item}'")))?;
                if !count.is_integer() {
                    return Err(bad(
                        line_no,
                        format!("list '{name}' has a non-integer count type"),
                    ));
                }
                el.properties
                    .push(Property { name: name.to_string(), kind: Kind::List { count, item } });
            }
            ["property", ty, name] => {
                let el = elements
                    .last_mut()
                    .ok_or_else(|| bad(line_no, "property before any element".into()))?;
                let ty = Scalar::parse(ty)
                    .ok_or_else(|| bad(line_no, format!("unknown type '{ty}'")))?;
                el.properties.push(Property { name: name.to_string(), kind: Kind::Scalar(ty) });
            }
            _ => return Err(bad(line_no, format!("unrecognized header line '{line}'"))),
        }
    }
    let encoding = encoding.ok_or_else(|| bad(line_no, "header has no 'format' line".into()))?;
    Ok(Header { encoding, elements, body_start: pos, body_line: line_no + 1 })
}

/// Reads a PLY from memory; returns the mesh and the vertex element's count.
pub(crate) fn read(bytes: &[u8], path: &Path) -> Result<(TriMesh, usize)> {
    let header = parse_header(bytes, path)?;
    let body = &bytes[header.body_start..];
    match header.encoding {
        Encoding::Ascii => {
            let mut src = Ascii { data: body, pos: 0, line: header.body_line };
            read_body(&header, &mut src, body.len(), path)
        }
        Encoding::BinaryLe | Encoding::BinaryBe => {
            let mut src =
                Binary { data: body, pos: 0, big_endian: header.encoding == Encoding::BinaryBe };
            let r = read_body(&header, &mut src, body.len(), path);
            // Report byte offsets from the start of the file, not of the body.
            r.map_err(|e| match e {
                Error::Malformed { path, location: Location::Byte(b), message } => {
                    Error::Malformed {
                        path,
                        location: Location::Byte(b + header.body_start as u64),
                        message,
                    }
                }
                other => other,
            })
        }
    }
}

fn read_body(
    header: &Header,
    src: &mut dyn Body,
    body_len: usize,
    path: &Path,
) -> Result<(TriMesh, usize)> {
    let mut mesh = TriMesh::default();
    let mut vertex_count = None;
    let mut saw_faces = false;
    for el in &header.elements {
        if el.properties.is_empty() {
            // Instances of an element without properties occupy no bytes.
            continue;
        }
        // Never trust a count for allocation: each element takes at least a byte.
        let reserve = el.count.min(body_len as u64) as usize;
        let fail = |src: &dyn Body, i: u64, msg: String| {
            Error::malformed(path, src.location(), format!("element '{}' #{i}: {msg}", el.name))
        };
        match el.name.as_str() {
            "vertex" => {
                let find = |n: &str| el.properties.iter().position(|p| p.name == n);
                let (Some(x), Some(y), Some(z)) = (find("x"), find("y"), find("z")) else {
                    return Err(Error::malformed(
                        path,
                        Location::File,
                        "element 'vertex' lacks an x, y or z property",
                    ));
                };
                mesh.positions.reserve(reserve);
                let mut values = vec![0f64; el.properties.len()];
                for i in 0..el.count {
                    read_instance(el, src, &mut values, |_, _| Ok(()))
                        .map_err(|m| fail(src, i, m))?;
                    mesh.positions.push(Vec3::new(
                        values[x] as f32,
                        values[y] as f32,
                        values[z] as f32,
                    ));
                }
                vertex_count = Some(mesh.positions.len());
            }
            "face" | "tristrips" => {
                let strips = el.name == "tristrips";
                let list = el
                    .properties
                    .iter()
                    .position(|p| {
                        matches!(p.kind, Kind::List { .. })
                            && (p.name == "vertex_indices" || p.name == "vertex_index")
                    })
                    .ok_or_else(|| {
                        Error::malformed(
                            path,
                            Location::File,
                            format!("element '{}' has no vertex_indices list", el.name),
                        )
                    })?;
                let Some(nv) = vertex_count else {
                    return Err(Error::malformed(
                        path,
                        Location::File,
                        format!("element '{}' comes before element 'vertex'", el.name),
                    ));
                };
                saw_faces = true;
                mesh.triangles.reserve(reserve);
                let mut values = vec![0f64; el.properties.len()];
                let mut indices: Vec<i64> = Vec::new();
                for i in 0..el.count {
                    indices.clear();
                    read_instance(el, src, &mut values, |p, v| {
                        if p == list {
                            indices.push(v);
                        }
                        Ok(())
                    })
                    .map_err(|m| fail(src, i, m))?;
                    let check = |v: i64| -> std::result::Result<u32, String> {
                        if v >= 0 && (v as u64) < nv as u64 {
                            Ok(v as u32)
                        } else {
                            Err(format!(
                                "vertex index {v} out of range (the file has {nv} vertices)"
                            ))
                        }
                    };
                    if strips {
                        decode_strip(&indices, &mut mesh.triangles, check)
                            .map_err(|m| fail(src, i, m))?;
                    } else {
                        if indices.len() < 3 {
                            return Err(fail(
                                src,
                                i,
                                format!("a face with {} vertices", indices.len()),
                            ));
                        }
                        let first = check(indices[0]).map_err(|m| fail(src, i, m))?;
                        for k in 1..indices.len() - 1 {
                            let b = check(indices[k]).map_err(|m| fail(src, i, m))?;
                            let c = check(indices[k + 1]).map_err(|m| fail(src, i, m))?;
                            mesh.triangles.push([first, b, c]);
                        }
                    }
                }
            }
            _ => {
                let mut values = vec![0f64; el.properties.len()];
                for i in 0..el.count {
                    read_instance(el, src, &mut values, |_, _| Ok(()))
                        .map_err(|m| fail(src, i, m))?;
                }
            }
        }
    }
    let Some(nv) = vertex_count else {
        return Err(Error::malformed(path, Location::File, "no 'vertex' element"));
    };
    if !saw_faces || mesh.triangles.is_empty() {
        return Err(Error::malformed(
            path,
            Location::File,
            "no faces: the file holds no 'face' or 'tristrips' element with triangles",
        ));
    }
    Ok((mesh, nv))
}

/// Reads one element instance: scalars into `values`, list items through `item`.
fn read_instance(
    el: &Element,
    src: &mut dyn Body,
    values: &mut [f64],
    mut item: impl FnMut(usize, i64) -> std::result::Result<(), String>,
) -> std::result::Result<(), String> {
    for (p, prop) in el.properties.iter().enumerate() {
        match prop.kind {
            Kind::Scalar(ty) => {
                values[p] = src.scalar(ty).map_err(|m| format!("property '{}': {m}", prop.name))?
            }
            Kind::List { count, item: ty } => {
                let n = src.integer(count).map_err(|m| format!("list '{}': {m}", prop.name))?;
                if n < 0 {
                    return Err(format!("list '{}' has negative length {n}", prop.name));
                }
                for _ in 0..n {
                    let v = if ty.is_integer() {
                        src.integer(ty)
                    } else {
                        src.scalar(ty).map(|v| v as i64)
                    }
                    .map_err(|m| format!("list '{}': {m}", prop.name))?;
                    item(p, v)?;
                }
            }
        }
    }
    Ok(())
}

/// Decodes one `tristrips` list: strips separated by −1, even triangles
/// `(s[i], s[i+1], s[i+2])`, odd ones `(s[i+1], s[i], s[i+2])`, triangles with
/// a repeated index (strip stitching) dropped.
fn decode_strip(
    indices: &[i64],
    out: &mut Vec<[u32; 3]>,
    check: impl Fn(i64) -> std::result::Result<u32, String>,
) -> std::result::Result<(), String> {
    for strip in indices.split(|&v| v == -1) {
        let strip: Vec<u32> =
            strip.iter().map(|&v| check(v)).collect::<std::result::Result<_, _>>()?;
        for i in 0..strip.len().saturating_sub(2) {
            let (a, b, c) = (strip[i], strip[i + 1], strip[i + 2]);
            if a == b || b == c || a == c {
                continue;
            }
            out.push(if i % 2 == 0 { [a, b, c] } else { [b, a, c] });
        }
    }
    Ok(())
}

/// Writes `mesh` as binary little-endian PLY: float x, y, z and
/// `uchar`-counted `int` vertex indices.
pub(crate) fn write(mesh: &TriMesh, w: &mut dyn Write) -> std::io::Result<()> {
    write!(
        w,
        "ply\nformat binary_little_endian 1.0\ncomment written by umesh\nelement vertex {}\n\
         property float x\nproperty float y\nproperty float z\nelement face {}\n\
         property list uchar int vertex_indices\nend_header\n",
        mesh.positions.len(),
        mesh.triangles.len()
    )?;
    let mut buf = Vec::with_capacity(12 * mesh.positions.len() + 13 * mesh.triangles.len());
    for p in &mesh.positions {
        for c in p.to_array() {
            buf.extend_from_slice(&c.to_le_bytes());
        }
    }
    for t in &mesh.triangles {
        buf.push(3);
        for &i in t {
            buf.extend_from_slice(&(i as i32).to_le_bytes());
        }
    }
    w.write_all(&buf)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn strips_alternate_winding_and_drop_stitches() {
        let mut out = Vec::new();
        decode_strip(&[0, 1, 2, 3, -1, 4, 4, 5, 6], &mut out, |v| Ok(v as u32)).unwrap();
        assert_eq!(out, vec![[0, 1, 2], [2, 1, 3], [5, 4, 6]]);
    }
}
