//! 8-bit RGB PNG files, read with file-naming errors and written atomically.

use crate::io::atomic::write_atomically;
use crate::{Error, Result};
use image::{DynamicImage, ImageEncoder};
use std::path::Path;

/// An 8-bit RGB raster, rows top to bottom, 3 bytes per pixel.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Rgb8 {
    pub width: usize,
    pub height: usize,
    pub data: Vec<u8>,
}

impl Rgb8 {
    pub fn new(width: usize, height: usize, fill: [u8; 3]) -> Self {
        Rgb8 { width, height, data: fill.repeat(width * height) }
    }

    #[inline]
    pub fn get(&self, x: usize, y: usize) -> [u8; 3] {
        let i = 3 * (y * self.width + x);
        [self.data[i], self.data[i + 1], self.data[i + 2]]
    }

    #[inline]
    pub fn set(&mut self, x: usize, y: usize, rgb: [u8; 3]) {
        let i = 3 * (y * self.width + x);
        self.data[i..i + 3].copy_from_slice(&rgb);
    }

    /// Sets a pixel given signed coordinates; pixels outside the raster are ignored.
    #[inline]
    pub fn put(&mut self, x: i64, y: i64, rgb: [u8; 3]) {
        if x >= 0 && y >= 0 && (x as usize) < self.width && (y as usize) < self.height {
            self.set(x as usize, y as usize, rgb);
        }
    }

    pub fn fill_rect(&mut self, x: i64, y: i64, w: i64, h: i64, rgb: [u8; 3]) {
        for yy in y..y + h {
            for xx in x..x + w {
                self.put(xx, yy, rgb);
            }
        }
    }

    /// Copies `other` with its top-left corner at (x, y).
    pub fn blit(&mut self, other: &Rgb8, x: i64, y: i64) {
        for yy in 0..other.height {
            for xx in 0..other.width {
                self.put(x + xx as i64, y + yy as i64, other.get(xx, yy));
            }
        }
    }
}

/// Reads an 8-bit PNG as RGB. Grey is expanded to RGB and an alpha channel is dropped (FLIP and
/// the colour metrics compare colours, not coverage); 16-bit PNGs are refused.
pub fn read_png(path: &Path) -> Result<Rgb8> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let image = image::load_from_memory_with_format(&bytes, image::ImageFormat::Png)
        .map_err(|e| Error::format(path, format!("not a readable PNG: {e}")))?;
    let rgb = match image {
        DynamicImage::ImageRgb8(_)
        | DynamicImage::ImageRgba8(_)
        | DynamicImage::ImageLuma8(_)
        | DynamicImage::ImageLumaA8(_) => image.into_rgb8(),
        other => {
            return Err(Error::format(path, format!("expected an 8-bit PNG, found {:?}", other.color())));
        }
    };
    let (width, height) = (rgb.width() as usize, rgb.height() as usize);
    Ok(Rgb8 { width, height, data: rgb.into_raw() })
}

/// Reads an 8-bit colour PNG (RGB, or RGBA with the alpha dropped) that holds at least one
/// pixel: a target image, where a grey or 16-bit image is more likely a mistake than meant.
pub fn read_rgb_png(path: &Path) -> Result<Rgb8> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let image = image::load_from_memory_with_format(&bytes, image::ImageFormat::Png)
        .map_err(|e| Error::format(path, format!("not a readable PNG: {e}")))?;
    if !matches!(image, DynamicImage::ImageRgb8(_) | DynamicImage::ImageRgba8(_)) {
        return Err(Error::format(path, format!("not an 8-bit RGB image: its pixels are {:?}", image.color())));
    }
    let rgb = image.into_rgb8();
    let (width, height) = (rgb.width() as usize, rgb.height() as usize);
    if width == 0 || height == 0 {
        return Err(Error::format(path, format!("empty image ({width} × {height} pixels)")));
    }
    Ok(Rgb8 { width, height, data: rgb.into_raw() })
}

/// Writes an RGB PNG atomically.
pub fn write_png(path: &Path, image: &Rgb8) -> Result<()> {
    if image.width == 0 || image.height == 0 || image.width > u32::MAX as usize || image.height > u32::MAX as usize {
        return Err(Error::invalid(format!(
            "{}: cannot write a {}×{} image",
            path.display(),
            image.width,
            image.height
        )));
    }
    write_atomically(path, |w| {
        image::codecs::png::PngEncoder::new(w)
            .write_image(&image.data, image.width as u32, image.height as u32, image::ExtendedColorType::Rgb8)
            .map_err(std::io::Error::other)
    })
}
