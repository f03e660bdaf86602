//! Image files: PNG, TIFF (8 and 16 bit) and JPEG in, luminance `f32` out; binning, turning to
//! the canonical orientation, 16-bit PNG out.

use std::path::Path;

use ndarray::Array2;

use crate::error::{Error, Result};
use crate::geometry::ZAxis;

/// The most pixels an image may hold (a 200-megapixel sensor; 800 MB as `f32`): a header
/// claiming more is refused before anything is decoded.
pub const MAX_IMAGE_PIXELS: u64 = 200_000_000;

/// Checks a header's size `w × h` against [`MAX_IMAGE_PIXELS`] and, where given, the size
/// `expect = (H, W)` the image must have.
fn check_dimensions(path: &Path, w: u32, h: u32, expect: Option<(usize, usize)>) -> Result<()> {
    if w == 0 || h == 0 {
        return Err(Error::Image { path: path.into(), reason: "image has no pixels".into() });
    }
    if let Some((eh, ew)) = expect {
        if (h as usize, w as usize) != (eh, ew) {
            return Err(Error::Image {
                path: path.into(),
                reason: format!(
                    "its header says {w}×{h} pixels but {ew}×{eh} are expected (the size of the camera's reference); not decoded"
                ),
            });
        }
    }
    if u64::from(w) * u64::from(h) > MAX_IMAGE_PIXELS {
        return Err(Error::Image {
            path: path.into(),
            reason: format!(
                "its header says {w}×{h} pixels, more than the {MAX_IMAGE_PIXELS} gsis reads; not decoded"
            ),
        });
    }
    Ok(())
}

fn opened(path: &Path) -> Result<image::ImageReader<std::io::BufReader<std::fs::File>>> {
    image::ImageReader::open(path)
        .map_err(|e| Error::io(path, e))?
        .with_guessed_format()
        .map_err(|e| Error::io(path, e))
}

/// The `(width, height)` of an image from its header alone (nothing decoded).
pub fn image_dimensions(path: &Path) -> Result<(usize, usize)> {
    let (w, h) = opened(path)?
        .into_dimensions()
        .map_err(|e| Error::Image { path: path.into(), reason: e.to_string() })?;
    check_dimensions(path, w, h, None)?;
    Ok((w as usize, h as usize))
}

/// Reads an image as luminance, `(H, W)`, in the file's own counts (0..255 or 0..65535).
/// RGB is weighted by Rec. 709 luma coefficients (0.2126, 0.7152, 0.0722); alpha is ignored.
pub fn read_luminance(path: &Path) -> Result<Array2<f32>> {
    read_luminance_sized(path, None)
}

/// [`read_luminance`] of an image that must be `expect = (H, W)`: the header's size is
/// checked (against `expect` and [`MAX_IMAGE_PIXELS`]) before anything is decoded.
pub fn read_luminance_sized(path: &Path, expect: Option<(usize, usize)>) -> Result<Array2<f32>> {
    luminance_of(opened(path)?, path, expect)
}

/// [`read_luminance_sized`] of an image file's bytes; `path` only names it in messages.
pub fn decode_luminance(bytes: &[u8], path: &Path, expect: Option<(usize, usize)>) -> Result<Array2<f32>> {
    let reader = image::ImageReader::new(std::io::Cursor::new(bytes))
        .with_guessed_format()
        .map_err(|e| Error::io(path, e))?;
    luminance_of(reader, path, expect)
}

fn luminance_of<R: std::io::BufRead + std::io::Seek>(
    reader: image::ImageReader<R>,
    path: &Path,
    expect: Option<(usize, usize)>,
) -> Result<Array2<f32>> {
    let bad = |e: image::ImageError| Error::Image { path: path.into(), reason: e.to_string() };
    let decoder = reader.into_decoder().map_err(bad)?;
    let (w, h) = image::ImageDecoder::dimensions(&decoder);
    check_dimensions(path, w, h, expect)?;
    let img = image::DynamicImage::from_decoder(decoder).map_err(bad)?;
    let (w, h) = (img.width() as usize, img.height() as usize);
    if w == 0 || h == 0 {
        return Err(Error::Image { path: path.into(), reason: "image has no pixels".into() });
    }
    let sixteen = matches!(
        img.color(),
        image::ColorType::L16 | image::ColorType::La16 | image::ColorType::Rgb16 | image::ColorType::Rgba16
    );
    let data: Vec<f32> = if img.color().has_color() {
        let full_scale = if sixteen { 65535.0 } else { 255.0 };
        img.to_rgb32f()
            .pixels()
            .map(|p| full_scale * (0.2126 * p[0] + 0.7152 * p[1] + 0.0722 * p[2]))
            .collect()
    } else if sixteen {
        img.to_luma16().into_raw().into_iter().map(f32::from).collect()
    } else {
        img.to_luma8().into_raw().into_iter().map(f32::from).collect()
    };
    Array2::from_shape_vec((h, w), data)
        .map_err(|e| Error::Image { path: path.into(), reason: e.to_string() })
}

/// Reads an image as RGB `f32` planes `(3, H, W)` in 0..1 (used to find coloured markers).
pub fn read_rgb(path: &Path) -> Result<ndarray::Array3<f32>> {
    let bad = |e: image::ImageError| Error::Image { path: path.into(), reason: e.to_string() };
    let decoder = opened(path)?.into_decoder().map_err(bad)?;
    let (w, h) = image::ImageDecoder::dimensions(&decoder);
    check_dimensions(path, w, h, None)?;
    let img = image::DynamicImage::from_decoder(decoder).map_err(bad)?.to_rgb32f();
    let (w, h) = (img.width() as usize, img.height() as usize);
    let mut out = ndarray::Array3::<f32>::zeros((3, h, w));
    for (x, y, p) in img.enumerate_pixels() {
        for c in 0..3 {
            out[[c, y as usize, x as usize]] = p[c];
        }
    }
    Ok(out)
}

/// Averages `factor × factor` blocks (the paper bins 2560×1920 to 640×480 with factor 4);
/// trailing rows and columns that do not fill a block are dropped.
pub fn bin(image: &Array2<f32>, factor: usize) -> Array2<f32> {
    if factor <= 1 {
        return image.clone();
    }
    let (h, w) = image.dim();
    let (hb, wb) = (h / factor, w / factor);
    let norm = 1.0 / (factor * factor) as f32;
    Array2::from_shape_fn((hb, wb), |(i, j)| {
        let mut acc = 0.0f32;
        for di in 0..factor {
            for dj in 0..factor {
                acc += image[[i * factor + di, j * factor + dj]];
            }
        }
        acc * norm
    })
}

/// Turns a stored image so that +Z runs to the right (section 4, `z_axis_in_image`).
pub(crate) fn to_canonical(image: Array2<f32>, z_axis: ZAxis) -> Array2<f32> {
    // Canonical u = +Z; the turn is a rotation (never a mirror), so v follows as e_t.
    match z_axis {
        ZAxis::Right => image,
        // +Z down: turning the picture 90° counter-clockwise brings "down" to "right" and
        // "left" to "down".
        ZAxis::Down => image.t().slice(ndarray::s![..;-1, ..]).to_owned(),
        ZAxis::Left => image.slice(ndarray::s![..;-1, ..;-1]).to_owned(),
        ZAxis::Up => image.t().slice(ndarray::s![.., ..;-1]).to_owned(),
    }
}

/// Writes `image` as a 16-bit grey PNG, values clamped to 0..65535 and rounded, atomically.
pub fn write_png16(path: &Path, image: &Array2<f32>) -> Result<()> {
    let (h, w) = image.dim();
    let raw: Vec<u16> = image.iter().map(|&x| x.round().clamp(0.0, 65535.0) as u16).collect();
    let buf = image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_raw(w as u32, h as u32, raw)
        .expect("buffer has w*h pixels");
    crate::io::atomic_write_with(path, |tmp| {
        buf.save_with_format(tmp, image::ImageFormat::Png)
            .map_err(|e| Error::Image { path: path.into(), reason: e.to_string() })
    })
}

/// Writes an 8-bit RGB picture `(H, W, 3)` as PNG, atomically.
pub fn write_png_rgb8(path: &Path, width: usize, height: usize, rgb: Vec<u8>) -> Result<()> {
    let buf = image::RgbImage::from_raw(width as u32, height as u32, rgb).ok_or_else(|| Error::Image {
        path: path.into(),
        reason: "RGB buffer does not hold width*height*3 bytes".into(),
    })?;
    crate::io::atomic_write_with(path, |tmp| {
        buf.save_with_format(tmp, image::ImageFormat::Png)
            .map_err(|e| Error::Image { path: path.into(), reason: e.to_string() })
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::array;

    #[test]
    fn png16_round_trip_is_exact() {
        let dir = std::env::temp_dir().join(format!("gsis-img-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("a.png");
        let img = Array2::from_shape_fn((7, 9), |(i, j)| (i * 9000 + j * 17) as f32);
        write_png16(&p, &img).unwrap();
        assert_eq!(read_luminance(&p).unwrap(), img);
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn truncated_file_names_itself() {
        let dir = std::env::temp_dir().join(format!("gsis-img-t-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("b.png");
        write_png16(&p, &Array2::from_elem((40, 40), 1000.0)).unwrap();
        let bytes = std::fs::read(&p).unwrap();
        std::fs::write(&p, &bytes[..bytes.len() / 2]).unwrap();
        let e = read_luminance(&p).unwrap_err().to_string();
        assert!(e.contains("b.png"), "{e}");
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn binning_averages_blocks() {
        let img = array![[1.0f32, 3.0, 5.0], [5.0, 7.0, 9.0], [0.0, 0.0, 0.0]];
        assert_eq!(bin(&img, 2), array![[4.0f32]]);
    }

    #[test]
    fn canonical_turns_bring_z_right() {
        // A picture whose values grow along +Z, stored with +Z pointing each way.
        let right = array![[0.0f32, 1.0, 2.0], [0.0, 1.0, 2.0]];
        let down = array![[0.0f32, 0.0], [1.0, 1.0], [2.0, 2.0]];
        let left = array![[2.0f32, 1.0, 0.0], [2.0, 1.0, 0.0]];
        let up = array![[2.0f32, 2.0], [1.0, 1.0], [0.0, 0.0]];
        for (img, z) in
            [(right.clone(), ZAxis::Right), (down, ZAxis::Down), (left, ZAxis::Left), (up, ZAxis::Up)]
        {
            let c = to_canonical(img, z);
            for row in c.rows() {
                assert!(row[0] < row[row.len() - 1], "{z:?}: {c:?}");
            }
        }
    }
}
