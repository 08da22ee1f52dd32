//! Image and depth files: RGB from PNG/JPEG (via `image`), float32 depth from TIFF (via `tiff`:
//! uncompressed and LZW, as Cornell's `d.tiff` and Jacquard's `_depth.tiff` are), and writing both.
//!
//! Every error names the file. A truncated or corrupt file is an error for that file only; the callers
//! (`dataset check`, training) report it and go on with the other samples.

use crate::{Error, Result};
use std::io::Cursor;
use std::path::Path;

/// An 8-bit RGB image, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct Rgb {
    pub width: usize,
    pub height: usize,
    pub data: Vec<u8>,
}

/// A single-channel float image (depth in metres, a mask, a map), row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct Gray {
    pub width: usize,
    pub height: usize,
    pub data: Vec<f32>,
}

impl Gray {
    pub fn new(width: usize, height: usize, fill: f32) -> Gray {
        Gray {
            width,
            height,
            data: vec![fill; width * height],
        }
    }

    pub fn at(&self, row: usize, col: usize) -> f32 {
        self.data[row * self.width + col]
    }
}

/// A PNG or JPEG file decoded (`what` names it in the error).
fn decoded(path: &Path, what: &str) -> Result<image::DynamicImage> {
    let bytes = crate::files::read_file(path)?;
    image::load_from_memory(&bytes)
        .map_err(|e| Error::format(path, format!("cannot decode the {what}: {e}")))
}

/// A grey image's samples divided by `unit` (255 for a mask, 1000 for millimetres).
fn gray_of<T: image::Primitive + Into<f32>>(
    img: image::ImageBuffer<image::Luma<T>, Vec<T>>,
    unit: f32,
) -> Gray {
    Gray {
        width: img.width() as usize,
        height: img.height() as usize,
        data: img
            .into_raw()
            .into_iter()
            .map(|v| v.into() / unit)
            .collect(),
    }
}

/// Reads an RGB image (PNG or JPEG; grey or RGBA converted to RGB).
pub fn read_rgb(path: &Path) -> Result<Rgb> {
    let img = decoded(path, "image")?.to_rgb8();
    Ok(Rgb {
        width: img.width() as usize,
        height: img.height() as usize,
        data: img.into_raw(),
    })
}

/// Reads a grey image (PNG mask) as floats in [0, 1].
pub fn read_gray_png(path: &Path) -> Result<Gray> {
    let img = decoded(path, "image")?.to_luma8();
    Ok(gray_of(img, 255.0))
}

/// Writes an RGB PNG atomically.
pub fn write_rgb_png(path: &Path, img: &Rgb) -> Result<()> {
    write_png(
        path,
        img.width,
        img.height,
        &img.data,
        image::ExtendedColorType::Rgb8,
    )
}

/// Writes an 8-bit grey PNG atomically.
pub fn write_gray_png(path: &Path, width: usize, height: usize, data: &[u8]) -> Result<()> {
    write_png(path, width, height, data, image::ExtendedColorType::L8)
}

fn write_png(
    path: &Path,
    width: usize,
    height: usize,
    data: &[u8],
    color: image::ExtendedColorType,
) -> Result<()> {
    use image::ImageEncoder;
    let mut bytes = Vec::new();
    image::codecs::png::PngEncoder::new(&mut bytes)
        .write_image(data, width as u32, height as u32, color)
        .map_err(|e| Error::format(path, format!("cannot encode PNG: {e}")))?;
    crate::files::write_atomic(path, &bytes)
}

/// Reads a depth image in metres: a `.png` as 16-bit millimetres (OCID-grasp's and GraspNet's depth,
/// 0 where the camera saw nothing), anything else as a float TIFF ([`read_depth_tiff`]).
pub fn read_depth(path: &Path) -> Result<Gray> {
    read_depth_divided(path, 1000.0)
}

/// A depth picture's values as the file holds them, in its own unit: a PNG's 16-bit integers, a
/// TIFF's numbers.
pub fn read_depth_values(path: &Path) -> Result<Gray> {
    read_depth_divided(path, 1.0)
}

/// A float TIFF as it is, or a 16-bit PNG's values divided by `png_unit`.
fn read_depth_divided(path: &Path, png_unit: f32) -> Result<Gray> {
    if !is_png(path) {
        return read_depth_tiff(path);
    }
    Ok(gray_of(decoded(path, "depth PNG")?.to_luma16(), png_unit))
}

/// Whether the file is named as a PNG (`.png`, any case).
pub fn is_png(path: &Path) -> bool {
    path.extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("png"))
}

/// Writes depth in metres as a 16-bit PNG of millimetres (rounded, clamped to 0..65535), atomically.
pub fn write_depth_png_mm(path: &Path, img: &Gray) -> Result<()> {
    let data: Vec<u8> = img
        .data
        .iter()
        .flat_map(|&m| ((m * 1000.0).round().clamp(0.0, 65535.0) as u16).to_ne_bytes())
        .collect();
    write_png(
        path,
        img.width,
        img.height,
        &data,
        image::ExtendedColorType::L16,
    )
}

/// Writes an RGB JPEG (quality 90) atomically.
pub fn write_rgb_jpeg(path: &Path, img: &Rgb) -> Result<()> {
    let mut bytes = Vec::new();
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut bytes, 90)
        .encode(
            &img.data,
            img.width as u32,
            img.height as u32,
            image::ExtendedColorType::Rgb8,
        )
        .map_err(|e| Error::format(path, format!("cannot encode JPEG: {e}")))?;
    crate::files::write_atomic(path, &bytes)
}

/// Reads a single-channel TIFF (float32, float64 or integer samples) as f32.
pub fn read_depth_tiff(path: &Path) -> Result<Gray> {
    use tiff::decoder::{Decoder, DecodingResult};
    let bytes = crate::files::read_file(path)?;
    let bad = |e: tiff::TiffError| Error::format(path, format!("cannot decode the TIFF: {e}"));
    let mut decoder = Decoder::new(Cursor::new(bytes)).map_err(bad)?;
    let (w, h) = decoder.dimensions().map_err(bad)?;
    let (w, h) = (w as usize, h as usize);
    let data: Vec<f32> = match decoder.read_image().map_err(bad)? {
        DecodingResult::F32(v) => v,
        DecodingResult::F64(v) => v.into_iter().map(|x| x as f32).collect(),
        DecodingResult::U8(v) => v.into_iter().map(f32::from).collect(),
        DecodingResult::U16(v) => v.into_iter().map(f32::from).collect(),
        DecodingResult::U32(v) => v.into_iter().map(|x| x as f32).collect(),
        DecodingResult::I16(v) => v.into_iter().map(f32::from).collect(),
        DecodingResult::I32(v) => v.into_iter().map(|x| x as f32).collect(),
        _ => return Err(Error::format(path, "unsupported TIFF sample type")),
    };
    if data.len() != w * h {
        return Err(Error::format(
            path,
            format!(
                "{} samples for a {w}x{h} image: not one channel",
                data.len()
            ),
        ));
    }
    Ok(Gray {
        width: w,
        height: h,
        data,
    })
}

/// Writes a float32 single-channel TIFF atomically.
pub fn write_depth_tiff(path: &Path, img: &Gray) -> Result<()> {
    use tiff::encoder::{colortype, TiffEncoder};
    let mut buffer = Cursor::new(Vec::new());
    TiffEncoder::new(&mut buffer)
        .and_then(|mut enc| {
            enc.write_image::<colortype::Gray32Float>(
                img.width as u32,
                img.height as u32,
                &img.data,
            )
        })
        .map_err(|e| Error::format(path, format!("cannot encode the TIFF: {e}")))?;
    crate::files::write_atomic(path, &buffer.into_inner())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tiff_and_png_round_trip_and_truncation_is_an_error() {
        let dir = tempfile::tempdir().unwrap();
        let depth = Gray {
            width: 3,
            height: 2,
            data: vec![0.5, 0.6, 0.7, 1.0, f32::NAN, -1.0],
        };
        let p = dir.path().join("d.tiff");
        write_depth_tiff(&p, &depth).unwrap();
        let back = read_depth_tiff(&p).unwrap();
        assert_eq!((back.width, back.height), (3, 2));
        assert_eq!(back.data[..4], depth.data[..4]);
        let rgb = Rgb {
            width: 2,
            height: 2,
            data: vec![1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12],
        };
        let q = dir.path().join("r.png");
        write_rgb_png(&q, &rgb).unwrap();
        assert_eq!(read_rgb(&q).unwrap(), rgb);
        for path in [&p, &q] {
            let bytes = std::fs::read(path).unwrap();
            std::fs::write(path, &bytes[..bytes.len() / 2]).unwrap();
        }
        let err = read_depth_tiff(&p).unwrap_err().to_string();
        assert!(err.contains("d.tiff"), "{err}");
        let err = read_rgb(&q).unwrap_err().to_string();
        assert!(err.contains("r.png"), "{err}");
    }
}
