//! Images: equirectangular environment maps in (OpenEXR through the exr
//! crate, Radiance `.hdr` with its run-length encoding by our own decoder)
//! and sRGB PNG out (png crate).

use crate::{Error, Location, Overwrite, Result, write_atomic};
use glam::Vec3;
use std::path::Path;

/// An equirectangular radiance map, row 0 at the top, linear RGB.
#[derive(Clone, Debug, PartialEq)]
pub struct EnvironmentMap {
    /// Width in texels.
    pub width: u32,
    /// Height in texels.
    pub height: u32,
    /// Texels, row-major.
    pub texels: Vec<Vec3>,
}

/// Reads an environment map (`.exr` or `.hdr`, by content).
///
/// # Errors
/// When the file cannot be read or is not a valid EXR or Radiance HDR image.
pub fn read_environment(path: impl AsRef<Path>) -> Result<EnvironmentMap> {
    let path = path.as_ref();
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    if bytes.starts_with(&[0x76, 0x2f, 0x31, 0x01]) {
        return read_exr(path);
    }
    if bytes.starts_with(b"#?") {
        return read_hdr(&bytes, path);
    }
    Err(Error::Unsupported {
        path: path.to_path_buf(),
        message: "not an OpenEXR or Radiance HDR image".into(),
    })
}

fn read_exr(path: &Path) -> Result<EnvironmentMap> {
    use exr::prelude::*;
    let image = read_first_rgba_layer_from_file(
        path,
        |res, _| (res.width(), vec![Vec3::ZERO; res.width() * res.height()]),
        |(w, px): &mut (usize, Vec<Vec3>), pos, (r, g, b, _a): (f32, f32, f32, f32)| {
            px[pos.y() * *w + pos.x()] = Vec3::new(r, g, b);
        },
    )
    .map_err(|e| crate::Error::malformed(path, Location::File, format!("OpenEXR: {e}")))?;
    let size = image.layer_data.size;
    let (_, texels) = image.layer_data.channel_data.pixels;
    Ok(EnvironmentMap { width: size.width() as u32, height: size.height() as u32, texels })
}

/// Radiance RGBE: header lines, a blank line, the resolution `-Y H +X W`,
/// then scanlines, flat or with the "new" per-channel run-length encoding.
fn read_hdr(bytes: &[u8], path: &Path) -> Result<EnvironmentMap> {
    let bad =
        |at: usize, msg: &str| Error::malformed(path, Location::Byte(at as u64), msg.to_string());
    let mut pos = 0;
    let line = |pos: &mut usize| -> Option<String> {
        let end = bytes[*pos..].iter().position(|&b| b == b'\n')? + *pos;
        let s = String::from_utf8_lossy(&bytes[*pos..end]).trim_end_matches('\r').to_string();
        *pos = end + 1;
        Some(s)
    };
    loop {
        let l = line(&mut pos).ok_or_else(|| bad(pos, "header does not end"))?;
        if l.is_empty() {
            break;
        }
        if let Some(fmt) = l.strip_prefix("FORMAT=")
            && fmt != "32-bit_rle_rgbe"
        {
            return Err(bad(pos, &format!("unsupported pixel format {fmt}")));
        }
    }
    let res = line(&mut pos).ok_or_else(|| bad(pos, "no resolution line"))?;
    let words: Vec<&str> = res.split_whitespace().collect();
    let (height, width) = match words.as_slice() {
        ["-Y", h, "+X", w] => (
            h.parse::<u32>().map_err(|_| bad(pos, "bad height"))?,
            w.parse::<u32>().map_err(|_| bad(pos, "bad width"))?,
        ),
        _ => return Err(bad(pos, &format!("unsupported orientation '{res}' (only -Y H +X W)"))),
    };
    if width == 0 || height == 0 || u64::from(width) * u64::from(height) > 1 << 28 {
        return Err(bad(pos, "image size out of range"));
    }
    let w = width as usize;
    let mut texels = Vec::with_capacity(w * height as usize);
    let mut scan = vec![[0u8; 4]; w];
    for _ in 0..height {
        let rle = (8..0x8000).contains(&w) && bytes.get(pos..pos + 2) == Some(&[2, 2]);
        if rle {
            let header = bytes.get(pos..pos + 4).ok_or_else(|| bad(pos, "truncated scanline"))?;
            if (usize::from(header[2]) << 8 | usize::from(header[3])) != w {
                return Err(bad(pos, "scanline width does not match the image"));
            }
            pos += 4;
            for c in 0..4 {
                let mut x = 0;
                while x < w {
                    let n = *bytes.get(pos).ok_or_else(|| bad(pos, "truncated scanline"))? as usize;
                    pos += 1;
                    if n > 128 {
                        let run = n - 128;
                        let v = *bytes.get(pos).ok_or_else(|| bad(pos, "truncated run"))?;
                        pos += 1;
                        if x + run > w {
                            return Err(bad(pos, "run past the end of the scanline"));
                        }
                        for px in &mut scan[x..x + run] {
                            px[c] = v;
                        }
                        x += run;
                    } else {
                        if n == 0 || x + n > w {
                            return Err(bad(pos, "bad literal run"));
                        }
                        let data = bytes
                            .get(pos..pos + n)
                            .ok_or_else(|| bad(pos, "truncated literal run"))?;
                        for (px, &v) in scan[x..x + n].iter_mut().zip(data) {
                            px[c] = v;
                        }
                        pos += n;
                        x += n;
                    }
                }
            }
        } else {
            let data =
                bytes.get(pos..pos + 4 * w).ok_or_else(|| bad(pos, "truncated flat scanline"))?;
            for (px, q) in scan.iter_mut().zip(data.chunks_exact(4)) {
                px.copy_from_slice(q);
            }
            pos += 4 * w;
        }
        texels.extend(scan.iter().map(|&[r, g, b, e]| {
            if e == 0 {
                Vec3::ZERO
            } else {
                let f = 2f32.powi(i32::from(e) - 136);
                Vec3::new(f32::from(r), f32::from(g), f32::from(b)) * f
            }
        }));
    }
    Ok(EnvironmentMap { width, height, texels })
}

/// Linear → sRGB transfer, clamped to [0, 1], as 8 bits.
#[must_use]
pub fn srgb8(c: f32) -> u8 {
    let c = if c.is_nan() { 0.0 } else { c.clamp(0.0, 1.0) };
    let s = if c <= 0.003_130_8 { 12.92 * c } else { 1.055 * c.powf(1.0 / 2.4) - 0.055 };
    (s * 255.0 + 0.5) as u8
}

/// Writes a linear-RGB image as an sRGB 8-bit PNG.
///
/// # Errors
/// When the file exists and may not be replaced, or the write fails.
///
/// # Panics
/// When `pixels.len() != width · height`.
pub fn write_png(
    path: impl AsRef<Path>,
    width: u32,
    height: u32,
    pixels: &[Vec3],
    overwrite: Overwrite,
) -> Result<()> {
    assert_eq!(pixels.len(), (width * height) as usize, "pixel count");
    let data: Vec<u8> = pixels.iter().flat_map(|p| [srgb8(p.x), srgb8(p.y), srgb8(p.z)]).collect();
    write_atomic(path.as_ref(), overwrite, |w| {
        let mut enc = png::Encoder::new(w, width, height);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        enc.set_source_srgb(png::SrgbRenderingIntent::Perceptual);
        let mut writer = enc.write_header().map_err(std::io::Error::other)?;
        writer.write_image_data(&data).map_err(std::io::Error::other)?;
        writer.finish().map_err(std::io::Error::other)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn srgb_endpoints() {
        assert_eq!(srgb8(0.0), 0);
        assert_eq!(srgb8(1.0), 255);
        assert_eq!(srgb8(2.0), 255);
        assert_eq!(srgb8(0.5), 188);
    }

    #[test]
    fn hdr_rle_and_flat_decode() {
        // 8 × 2 image: row 0 run-length encoded, row 1 flat.
        let mut b = b"#?RADIANCE\nFORMAT=32-bit_rle_rgbe\n\n-Y 2 +X 8\n".to_vec();
        b.extend([2, 2, 0, 8]);
        for c in 0..4u8 {
            // Each channel: a run of 8 equal values.
            b.extend([128 + 8, if c == 3 { 129 } else { 64 + c }]);
        }
        for _ in 0..8 {
            b.extend([128, 0, 0, 128]);
        }
        let m = read_hdr(&b, Path::new("t.hdr")).unwrap();
        assert_eq!((m.width, m.height), (8, 2));
        assert!((m.texels[0].x - 64.0 / 128.0).abs() < 1e-6);
        assert!((m.texels[8].x - 0.5).abs() < 1e-6);
        let err = read_hdr(&b[..b.len() - 5], Path::new("t.hdr")).unwrap_err().to_string();
        assert!(err.contains("t.hdr") && err.contains("truncated"), "{err}");
    }
}
