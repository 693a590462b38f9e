//! The `.bary` container (NVIDIA's micro-map format, version 100;
//! docs/format.md): writing uncompressed `eR11_unorm_pack16` values with
//! Groups, Triangles and TriangleMinMaxs, and reading files written by other
//! tools — properties in any order and found by UUID, u-major or bird-curve
//! layouts, `eR11_unorm_pack16`, `eR11_unorm_packed_align32` (dense 11-bit
//! stream, least significant bit first, each triangle 32-bit aligned),
//! `eR8_unorm`, `eR16_unorm` and `eR32_sfloat` values, any group bias and
//! scale. Every structural rule of the format is checked and violations are
//! errors naming the byte offset.

use crate::{Error, Location, Result};
use std::path::Path;
use umesh_core::micro::{MAX_LEVEL, bird_index, umajor_index, vertices_per_face};

/// The 16-byte version identifier `«BARY 00100»\r\n\x1A\n`.
pub const BARY_MAGIC: [u8; 16] = [
    0xAB, 0x42, 0x41, 0x52, 0x59, 0x20, 0x30, 0x30, 0x31, 0x30, 0x30, 0xBB, 0x0D, 0x0A, 0x1A, 0x0A,
];

const UUID_VALUES: [u32; 4] = [0xb44daa04, 0xc9e044d5, 0x9a944de0, 0xcfd8fe35];
const UUID_GROUPS: [u32; 4] = [0x39ee40d0, 0x9dc44517, 0x8e5ab15d, 0xb09c74bc];
const UUID_TRIANGLES: [u32; 4] = [0x00458e68, 0xee59426c, 0xb3bf1b7f, 0x749deb8e];
const UUID_MINMAX: [u32; 4] = [0x23010706, 0x56744eb7, 0x8c0d6ced, 0x5138d2f9];

/// Value formats (VkFormat numbers).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ValueFormat {
    /// 11 bits in the low bits of a u16 (1000397001).
    R11UnormPack16,
    /// Dense 11-bit stream, triangles 32-bit aligned (1000397002).
    R11UnormPackedAlign32,
    /// 8-bit UNORM (9).
    R8Unorm,
    /// 16-bit UNORM (70).
    R16Unorm,
    /// 32-bit float (100).
    R32Sfloat,
}

impl ValueFormat {
    fn from_vk(v: u32) -> Option<Self> {
        Some(match v {
            1_000_397_001 => Self::R11UnormPack16,
            1_000_397_002 => Self::R11UnormPackedAlign32,
            9 => Self::R8Unorm,
            70 => Self::R16Unorm,
            100 => Self::R32Sfloat,
            _ => return None,
        })
    }

    fn vk(self) -> u32 {
        match self {
            Self::R11UnormPack16 => 1_000_397_001,
            Self::R11UnormPackedAlign32 => 1_000_397_002,
            Self::R8Unorm => 9,
            Self::R16Unorm => 70,
            Self::R32Sfloat => 100,
        }
    }
}

/// Order of the values inside a triangle.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Layout {
    /// `index = u(N+2) − u(u+1)/2 + v`.
    #[default]
    UMajor,
    /// NVIDIA's hierarchical bird curve.
    BirdCurve,
}

impl Layout {
    /// Slot of `(u, v)` at `level`.
    #[must_use]
    pub fn index(self, u: u32, v: u32, level: u8) -> usize {
        match self {
            Self::UMajor => umajor_index(u, v, level),
            Self::BirdCurve => bird_index(u, v, level),
        }
    }
}

/// A group of triangles sharing values and a bias/scale.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Group {
    /// First triangle.
    pub triangle_first: u32,
    /// Triangles.
    pub triangle_count: u32,
    /// First value (index or byte, by format).
    pub value_first: u32,
    /// Values (or bytes).
    pub value_count: u32,
    /// Lowest level.
    pub min_level: u32,
    /// Highest level.
    pub max_level: u32,
    /// Final value = stored · scale + bias.
    pub bias: f32,
    /// See `bias`.
    pub scale: f32,
}

/// One micro-map triangle.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Triangle {
    /// Offset of its first value from the group's first (values or bytes).
    pub values_offset: u32,
    /// Subdivision level.
    pub level: u16,
    /// Compressed block format (0: uncompressed).
    pub block_format: u16,
}

/// A decoded `.bary` file.
#[derive(Clone, Debug, PartialEq)]
pub struct Bary {
    /// Value format.
    pub format: ValueFormat,
    /// Value layout.
    pub layout: Layout,
    /// Groups.
    pub groups: Vec<Group>,
    /// Triangles.
    pub triangles: Vec<Triangle>,
    /// Raw value bytes.
    pub values: Vec<u8>,
}

fn le32(b: &[u8], at: usize) -> u32 {
    u32::from_le_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]])
}

fn le64(b: &[u8], at: usize) -> u64 {
    let mut x = [0u8; 8];
    x.copy_from_slice(&b[at..at + 8]);
    u64::from_le_bytes(x)
}

impl Bary {
    /// Values of triangle `t` (in the file's layout order), as
    /// `stored · scale + bias` of its group.
    ///
    /// # Errors
    /// When the triangle's range lies outside the value data.
    pub fn triangle_values(&self, group: usize, t: usize) -> std::result::Result<Vec<f32>, String> {
        let g = self.groups.get(group).ok_or("group index out of range")?;
        let tri = self
            .triangles
            .get(g.triangle_first as usize + t)
            .ok_or("triangle index out of range")?;
        let level = tri.level as u8;
        if level > MAX_LEVEL {
            return Err(format!("triangle {t} has level {level} > {MAX_LEVEL}"));
        }
        if tri.block_format != 0 {
            return Err(format!(
                "triangle {t} uses compressed block format {} (only uncompressed data is read)",
                tri.block_format
            ));
        }
        let n = vertices_per_face(level);
        let start = g.value_first as usize + tri.values_offset as usize;
        let get = |bytes: usize| -> std::result::Result<&[u8], String> {
            self.values
                .get(bytes..)
                .ok_or_else(|| format!("triangle {t}'s values start past the end of the data"))
        };
        let raw: Vec<f32> = match self.format {
            ValueFormat::R11UnormPack16 => {
                let b = get(2 * start)?;
                if b.len() < 2 * n {
                    return Err(format!("triangle {t}'s values run past the end of the data"));
                }
                (0..n)
                    .map(|i| {
                        f32::from(u16::from_le_bytes([b[2 * i], b[2 * i + 1]]) & 0x7ff) / 2047.0
                    })
                    .collect()
            }
            ValueFormat::R11UnormPackedAlign32 => {
                let b = get(start)?;
                if b.len() * 8 < 11 * n {
                    return Err(format!("triangle {t}'s values run past the end of the data"));
                }
                (0..n)
                    .map(|i| {
                        let bit = 11 * i;
                        let mut v = 0u32;
                        for k in 0..11 {
                            let at = bit + k;
                            v |= u32::from((b[at / 8] >> (at % 8)) & 1) << k;
                        }
                        v as f32 / 2047.0
                    })
                    .collect()
            }
            ValueFormat::R8Unorm => {
                let b = get(start)?;
                if b.len() < n {
                    return Err(format!("triangle {t}'s values run past the end of the data"));
                }
                b[..n].iter().map(|&v| f32::from(v) / 255.0).collect()
            }
            ValueFormat::R16Unorm => {
                let b = get(2 * start)?;
                if b.len() < 2 * n {
                    return Err(format!("triangle {t}'s values run past the end of the data"));
                }
                (0..n)
                    .map(|i| f32::from(u16::from_le_bytes([b[2 * i], b[2 * i + 1]])) / 65535.0)
                    .collect()
            }
            ValueFormat::R32Sfloat => {
                let b = get(4 * start)?;
                if b.len() < 4 * n {
                    return Err(format!("triangle {t}'s values run past the end of the data"));
                }
                (0..n)
                    .map(|i| {
                        f32::from_le_bytes([b[4 * i], b[4 * i + 1], b[4 * i + 2], b[4 * i + 3]])
                    })
                    .collect()
            }
        };
        Ok(raw.into_iter().map(|v| v * g.scale + g.bias).collect())
    }
}

/// Parses and validates a `.bary` file.
///
/// # Errors
/// When the data violates the container's rules or uses an unsupported feature.
pub fn read_bary(bytes: &[u8], path: &Path) -> Result<Bary> {
    let bad = |at: usize, msg: String| Error::malformed(path, Location::Byte(at as u64), msg);
    if bytes.len() < 40 || bytes[..16] != BARY_MAGIC {
        return Err(bad(0, "not a .bary file of version 100 (bad identifier)".into()));
    }
    let total = le64(bytes, 16);
    if total > bytes.len() as u64 {
        return Err(bad(
            16,
            format!("totalByteSize {total} exceeds the file's {} bytes", bytes.len()),
        ));
    }
    let (info_off, info_len) = (le64(bytes, 24), le64(bytes, 32));
    if info_off != 40 || info_len % 64 != 0 || info_len.checked_add(40).is_none_or(|e| e > total) {
        return Err(bad(
            24,
            "property info range must start at 40 and hold whole 64-byte entries".into(),
        ));
    }
    let count = (info_len / 64) as usize;
    let mut expected = 40 + info_len;
    let mut find: std::collections::HashMap<[u32; 4], (usize, usize)> =
        std::collections::HashMap::new();
    for i in 0..count {
        let at = 40 + 64 * i;
        let uuid =
            [le32(bytes, at), le32(bytes, at + 4), le32(bytes, at + 8), le32(bytes, at + 12)];
        let (off, len) = (le64(bytes, at + 16), le64(bytes, at + 24));
        if le32(bytes, at + 32) != 0 {
            return Err(bad(at + 32, "supercompressed properties are not supported".into()));
        }
        if off != expected.div_ceil(4) * 4 || off.checked_add(len).is_none_or(|e| e > total) {
            return Err(bad(
                at + 16,
                format!("property {i} range {off}+{len} is not contiguous and 4-byte aligned"),
            ));
        }
        expected = off + len;
        find.insert(uuid, (off as usize, len as usize));
    }
    let prop = |uuid: [u32; 4], name: &str| {
        find.get(&uuid)
            .copied()
            .ok_or_else(|| bad(40, format!("the mandatory {name} property is missing")))
    };
    let (voff, vlen) = prop(UUID_VALUES, "Values")?;
    if vlen < 24 {
        return Err(bad(voff, "Values property shorter than its info".into()));
    }
    let fmt = le32(bytes, voff);
    let format = ValueFormat::from_vk(fmt).ok_or_else(|| {
        bad(voff, format!("value format {fmt} is not a displacement format umesh reads"))
    })?;
    let layout = match le32(bytes, voff + 4) {
        1 => Layout::UMajor,
        2 => Layout::BirdCurve,
        l => {
            return Err(bad(
                voff + 4,
                format!("value layout {l} (expected 1 u-major or 2 bird curve)"),
            ));
        }
    };
    if le32(bytes, voff + 8) != 1 {
        return Err(bad(voff + 8, "displacement values must be per vertex (frequency 1)".into()));
    }
    let (vcount, vsize, valign) = (
        le32(bytes, voff + 12) as usize,
        le32(bytes, voff + 16) as usize,
        le32(bytes, voff + 20) as usize,
    );
    if valign < 4 || !valign.is_power_of_two() {
        return Err(bad(voff + 20, format!("value alignment {valign} must be a power of two ≥ 4")));
    }
    let data_at = 24usize.div_ceil(valign) * valign;
    if vcount.checked_mul(vsize).is_none_or(|n| data_at + n != vlen) {
        return Err(bad(
            voff + 12,
            format!(
                "{vcount} values of {vsize} bytes do not fill the Values property ({vlen} bytes)"
            ),
        ));
    }
    let values = bytes[voff + data_at..voff + vlen].to_vec();

    let (goff, glen) = prop(UUID_GROUPS, "Groups")?;
    if glen % 56 != 0 || glen == 0 {
        return Err(bad(goff, "Groups must hold whole 56-byte groups".into()));
    }
    let f32at = |at: usize| f32::from_bits(le32(bytes, at));
    let groups: Vec<Group> = (0..glen / 56)
        .map(|i| {
            let at = goff + 56 * i;
            Group {
                triangle_first: le32(bytes, at),
                triangle_count: le32(bytes, at + 4),
                value_first: le32(bytes, at + 8),
                value_count: le32(bytes, at + 12),
                min_level: le32(bytes, at + 16),
                max_level: le32(bytes, at + 20),
                bias: f32at(at + 24),
                scale: f32at(at + 40),
            }
        })
        .collect();
    let (toff, tlen) = prop(UUID_TRIANGLES, "Triangles")?;
    if tlen % 8 != 0 {
        return Err(bad(toff, "Triangles must hold whole 8-byte entries".into()));
    }
    let triangles: Vec<Triangle> = (0..tlen / 8)
        .map(|i| {
            let at = toff + 8 * i;
            Triangle {
                values_offset: le32(bytes, at),
                level: u16::from_le_bytes([bytes[at + 4], bytes[at + 5]]),
                block_format: u16::from_le_bytes([bytes[at + 6], bytes[at + 7]]),
            }
        })
        .collect();
    for (i, g) in groups.iter().enumerate() {
        if u64::from(g.triangle_first) + u64::from(g.triangle_count) > triangles.len() as u64 {
            return Err(bad(
                goff + 56 * i,
                format!("group {i} covers triangles past the {} in the file", triangles.len()),
            ));
        }
        if !g.bias.is_finite() || !g.scale.is_finite() {
            return Err(bad(
                goff + 56 * i + 24,
                format!("group {i} has a non-finite bias or scale"),
            ));
        }
    }
    let bary = Bary { format, layout, groups, triangles, values };
    // Every triangle's values must lie inside the data.
    for (gi, g) in bary.groups.iter().enumerate() {
        for t in 0..g.triangle_count as usize {
            bary.triangle_values(gi, t)
                .map_err(|m| bad(toff + 8 * (g.triangle_first as usize + t), m))?;
        }
    }
    Ok(bary)
}

/// The UNORM11 encodings a `.bary` can be written in.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum BaryValues {
    /// `eR11_unorm_packed_align32`: a dense 11-bit stream, every triangle
    /// starting on a 32-bit boundary (what micromesh-tools writes; 11/16 of
    /// the size of pack16 for the same values).
    #[default]
    PackedAlign32,
    /// `eR11_unorm_pack16`: 11 bits in the low bits of a u16.
    Pack16,
}

/// Writes a `.bary` with one group of uncompressed UNORM11 values in
/// `values`' encoding (bias 0, scale 1), one triangle per face with
/// `levels[f]` and the UNORM11 codes `face_values(f)` (already in `layout`
/// order), and TriangleMinMaxs (`eR11_unorm_pack16`, as the format asks
/// for packed values too).
pub fn encode_bary(
    levels: &[u8],
    layout: Layout,
    values: BaryValues,
    face_values: impl Fn(usize) -> Vec<u16>,
) -> Vec<u8> {
    let mut bytes: Vec<u8> = Vec::new();
    let mut triangles = Vec::with_capacity(levels.len());
    let mut minmax: Vec<u16> = Vec::with_capacity(2 * levels.len());
    for (f, &l) in levels.iter().enumerate() {
        let v = face_values(f);
        debug_assert_eq!(v.len(), vertices_per_face(l));
        minmax.push(v.iter().copied().min().unwrap_or(0));
        minmax.push(v.iter().copied().max().unwrap_or(0));
        match values {
            BaryValues::Pack16 => {
                triangles.push(((bytes.len() / 2) as u32, u16::from(l)));
                bytes.extend(v.iter().flat_map(|x| (x & 0x7ff).to_le_bytes()));
            }
            BaryValues::PackedAlign32 => {
                // Offsets of packed formats count bytes.
                triangles.push((bytes.len() as u32, u16::from(l)));
                let mut words = vec![0u32; (11 * v.len()).div_ceil(32)];
                for (i, &x) in v.iter().enumerate() {
                    let (bit, x) = (11 * i, u32::from(x & 0x7ff));
                    words[bit / 32] |= x << (bit % 32);
                    if bit % 32 > 21 {
                        words[bit / 32 + 1] |= x >> (32 - bit % 32);
                    }
                }
                bytes.extend(words.iter().flat_map(|w| w.to_le_bytes()));
            }
        }
    }
    let (format, value_size) = match values {
        BaryValues::Pack16 => (ValueFormat::R11UnormPack16, 2),
        BaryValues::PackedAlign32 => (ValueFormat::R11UnormPackedAlign32, 1),
    };
    RawBary {
        format,
        layout,
        value_bytes: &bytes,
        value_size,
        triangles: &triangles,
        bias: 0.0,
        scale: 1.0,
        min_max: Some(&minmax),
    }
    .encode()
}

/// The pieces of a one-group `.bary`, for [`RawBary::encode`].
pub(crate) struct RawBary<'a> {
    pub format: ValueFormat,
    pub layout: Layout,
    /// Value data (`value_size` bytes per value; 1 for packed formats).
    pub value_bytes: &'a [u8],
    pub value_size: u32,
    /// `(values_offset, level)` per triangle.
    pub triangles: &'a [(u32, u16)],
    pub bias: f32,
    pub scale: f32,
    /// Per triangle min and max, as `eR11_unorm_pack16`.
    pub min_max: Option<&'a [u16]>,
}

impl RawBary<'_> {
    pub(crate) fn encode(&self) -> Vec<u8> {
        let levels = self.triangles.iter().map(|t| t.1);
        let (min_level, max_level) = (levels.clone().min().unwrap_or(0), levels.max().unwrap_or(0));
        let value_count = self.value_bytes.len() as u32 / self.value_size;
        let layout: u32 = match self.layout {
            Layout::UMajor => 1,
            Layout::BirdCurve => 2,
        };
        let mut p_values = Vec::with_capacity(24 + self.value_bytes.len());
        for x in [self.format.vk(), layout, 1, value_count, self.value_size, 4] {
            p_values.extend(x.to_le_bytes());
        }
        p_values.extend(self.value_bytes);
        let mut p_groups = Vec::with_capacity(56);
        for x in [
            0u32,
            self.triangles.len() as u32,
            0,
            value_count,
            u32::from(min_level),
            u32::from(max_level),
        ] {
            p_groups.extend(x.to_le_bytes());
        }
        for x in [self.bias, 0.0, 0.0, 0.0, self.scale, 1.0, 1.0, 1.0] {
            p_groups.extend(x.to_le_bytes());
        }
        let mut p_tris = Vec::with_capacity(8 * self.triangles.len());
        for (off, l) in self.triangles {
            p_tris.extend(off.to_le_bytes());
            p_tris.extend(l.to_le_bytes());
            p_tris.extend(0u16.to_le_bytes());
        }
        let mut props: Vec<([u32; 4], Vec<u8>)> =
            vec![(UUID_VALUES, p_values), (UUID_GROUPS, p_groups), (UUID_TRIANGLES, p_tris)];
        if let Some(mm) = self.min_max {
            let mut p = Vec::with_capacity(16 + 2 * mm.len());
            for x in [ValueFormat::R11UnormPack16.vk(), mm.len() as u32, 2, 4] {
                p.extend(x.to_le_bytes());
            }
            for v in mm {
                p.extend(v.to_le_bytes());
            }
            props.push((UUID_MINMAX, p));
        }
        let mut out = Vec::new();
        out.extend(BARY_MAGIC);
        out.extend(0u64.to_le_bytes()); // total size, patched below
        out.extend(40u64.to_le_bytes());
        out.extend((64 * props.len() as u64).to_le_bytes());
        let mut offset = 40 + 64 * props.len() as u64;
        for (uuid, data) in &props {
            offset = offset.div_ceil(4) * 4;
            for u in uuid {
                out.extend(u.to_le_bytes());
            }
            out.extend(offset.to_le_bytes());
            out.extend((data.len() as u64).to_le_bytes());
            out.extend([0u8; 8]); // no supercompression, padding
            out.extend((data.len() as u64).to_le_bytes()); // uncompressedByteLength
            out.extend([0u8; 16]); // supercompressionGlobalData
            offset += data.len() as u64;
        }
        for (_, data) in &props {
            while !out.len().is_multiple_of(4) {
                out.push(0);
            }
            out.extend(data);
        }
        let total = out.len() as u64;
        out[16..24].copy_from_slice(&total.to_le_bytes());
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_bytes_are_golden() {
        let b = encode_bary(&[1, 0], Layout::UMajor, BaryValues::Pack16, |f| {
            if f == 0 { vec![1, 2, 3, 4, 5, 6] } else { vec![7, 8, 9] }
        });
        assert_eq!(&b[..16], &BARY_MAGIC);
        assert_eq!(le64(&b, 16), b.len() as u64);
        assert_eq!((le64(&b, 24), le64(&b, 32)), (40, 256));
        assert_eq!(le32(&b, 40), 0xb44daa04);
        assert_eq!(le64(&b, 56), 296); // Values data right after the 4 infos
        let r = read_bary(&b, Path::new("t.bary")).unwrap();
        assert_eq!(r.triangles[1], Triangle { values_offset: 6, level: 0, block_format: 0 });
        let v = r.triangle_values(0, 1).unwrap();
        assert!((v[2] - 9.0 / 2047.0).abs() < 1e-7);
    }

    /// Every value format other tools write, with a group bias and scale.
    #[test]
    fn every_value_format_decodes() {
        // One level-1 triangle: six values 0, 1/5, …, 1 in u-major order.
        let want: Vec<f32> = (0..6).map(|i| i as f32 / 5.0).collect();
        let (bias, scale) = (-0.5f32, 2.0f32);
        let r8: Vec<u8> = want.iter().map(|&v| (v * 255.0).round() as u8).collect();
        let r16: Vec<u8> =
            want.iter().flat_map(|&v| ((v * 65535.0).round() as u16).to_le_bytes()).collect();
        let r32: Vec<u8> = want.iter().flat_map(|&v| v.to_le_bytes()).collect();
        let codes: Vec<u32> = want.iter().map(|&v| (v * 2047.0).round() as u32).collect();
        let mut packed = vec![0u8; 12]; // 66 bits, padded to 32-bit words
        for (i, c) in codes.iter().enumerate() {
            for k in 0..11 {
                if c >> k & 1 == 1 {
                    let bit = 11 * i + k;
                    packed[bit / 8] |= 1 << (bit % 8);
                }
            }
        }
        let cases: [(ValueFormat, &[u8], u32, f32); 4] = [
            (ValueFormat::R8Unorm, &r8, 1, 1.0 / 255.0),
            (ValueFormat::R16Unorm, &r16, 2, 1.0 / 65535.0),
            (ValueFormat::R32Sfloat, &r32, 4, 1e-7),
            (ValueFormat::R11UnormPackedAlign32, &packed, 1, 1.0 / 2047.0),
        ];
        for (format, bytes, size, step) in cases {
            let raw = RawBary {
                format,
                layout: Layout::UMajor,
                value_bytes: bytes,
                value_size: size,
                triangles: &[(0, 1)],
                bias,
                scale,
                min_max: None,
            };
            let r = read_bary(&raw.encode(), Path::new("f.bary")).unwrap();
            let got = r.triangle_values(0, 0).unwrap();
            for (g, w) in got.iter().zip(&want) {
                assert!(
                    (g - (w * scale + bias)).abs() <= scale * step,
                    "{format:?}: {g} vs {}",
                    w * scale + bias
                );
            }
        }
    }

    /// Both encodings round-trip every code at every level, and packed
    /// triangles start on 32-bit boundaries with 11 bits per value.
    #[test]
    fn both_encodings_round_trip() {
        let levels = [0u8, 1, 2, 3, 4, 5, 3];
        let codes = |f: usize| -> Vec<u16> {
            let n = vertices_per_face(levels[f]);
            (0..n).map(|i| ((i * 977 + f * 131) % 2048) as u16).collect()
        };
        let mut sizes = Vec::new();
        for values in [BaryValues::Pack16, BaryValues::PackedAlign32] {
            let b = encode_bary(&levels, Layout::UMajor, values, codes);
            let r = read_bary(&b, Path::new("t.bary")).unwrap();
            for (f, t) in r.triangles.iter().enumerate() {
                if values == BaryValues::PackedAlign32 {
                    assert_eq!(t.values_offset % 4, 0);
                }
                let got = r.triangle_values(0, f).unwrap();
                let want: Vec<f32> = codes(f).iter().map(|&c| f32::from(c) / 2047.0).collect();
                assert_eq!(got, want, "{values:?} face {f}");
            }
            sizes.push(r.values.len());
        }
        let packed: usize =
            levels.iter().map(|&l| (11 * vertices_per_face(l)).div_ceil(32) * 4).sum();
        assert_eq!(
            sizes,
            [2 * levels.iter().map(|&l| vertices_per_face(l)).sum::<usize>(), packed]
        );
    }

    #[test]
    fn corrupt_files_are_errors() {
        let good = encode_bary(&[2], Layout::BirdCurve, BaryValues::Pack16, |_| (0..15).collect());
        assert!(read_bary(&good, Path::new("x")).is_ok());
        for cut in [10, 40, 100, good.len() - 1] {
            let mut b = good[..cut].to_vec();
            if b.len() >= 24 {
                let n = b.len() as u64;
                b[16..24].copy_from_slice(&n.to_le_bytes());
            }
            assert!(read_bary(&b, Path::new("x")).is_err(), "cut at {cut}");
        }
        let mut b = good.clone();
        b[296] = 7; // unknown value format
        let e = read_bary(&b, Path::new("x.bary")).unwrap_err().to_string();
        assert!(e.contains("x.bary: at byte 296"), "{e}");
    }
}
