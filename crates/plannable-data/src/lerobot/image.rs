//! PNG encoding and decoding of RGB frames (image features store one PNG per frame).

use std::io::Cursor;

use super::error::{DatasetError, Result};

/// An 8-bit RGB image, row-major, 3 bytes per pixel.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RgbImage {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// `height * width * 3` bytes: row by row, pixel by pixel, R then G then B.
    pub data: Vec<u8>,
}

/// The decoded size any PNG may claim, whatever its length.
const MAX_UNWARRANTED_PNG_BYTES: usize = 64 << 20;

/// Decodes PNG bytes to 8-bit RGB, whatever the PNG's colour type (grey, palette and alpha
/// are converted the way PIL's `convert("RGB")`, which LeRobot uses, does: alpha is dropped).
pub fn decode_png_rgb(png_bytes: &[u8]) -> Result<RgbImage> {
    let fail = |reason: String| DatasetError::Png {
        what: "the image".into(),
        reason,
    };
    let mut decoder = png::Decoder::new(Cursor::new(png_bytes));
    decoder.set_transformations(png::Transformations::normalize_to_color8());
    let mut reader = decoder.read_info().map_err(|e| fail(e.to_string()))?;
    let size = reader
        .output_buffer_size()
        .ok_or_else(|| fail("the image is too large".into()))?;
    // The header's width and height are claims: deflate expands at most
    // about 1032-fold, so more pixels than the compressed bytes can hold
    // (beyond a 64 MiB allowance) are refused before the buffer is taken.
    let warranted = png_bytes
        .len()
        .saturating_mul(1032)
        .max(MAX_UNWARRANTED_PNG_BYTES);
    if size > warranted {
        let info = reader.info();
        return Err(fail(format!(
            "its header claims {} x {} pixels ({size} bytes), more than its {} bytes can hold",
            info.width,
            info.height,
            png_bytes.len()
        )));
    }
    let mut buffer = vec![0; size];
    let frame = reader
        .next_frame(&mut buffer)
        .map_err(|e| fail(e.to_string()))?;
    buffer.truncate(frame.buffer_size());
    let data = to_rgb(buffer, frame.color_type);
    Ok(RgbImage {
        width: frame.width,
        height: frame.height,
        data,
    })
}

/// Decodes JPEG bytes to 8-bit RGB (grey and CMYK JPEGs are converted), with `zune-jpeg`.
pub fn decode_jpeg_rgb(jpeg_bytes: &[u8]) -> Result<RgbImage> {
    use zune_jpeg::zune_core::{colorspace::ColorSpace, options::DecoderOptions};
    let fail = |reason: String| DatasetError::ImageDecode {
        what: "the JPEG image".into(),
        reason,
    };
    let options = DecoderOptions::default().jpeg_set_out_colorspace(ColorSpace::RGB);
    let mut decoder = zune_jpeg::JpegDecoder::new_with_options(Cursor::new(jpeg_bytes), options);
    let data = decoder.decode().map_err(|e| fail(e.to_string()))?;
    let info = decoder
        .info()
        .ok_or_else(|| fail("its header could not be read".into()))?;
    let (width, height) = (u32::from(info.width), u32::from(info.height));
    if data.len() as u64 != u64::from(width) * u64::from(height) * 3 {
        return Err(fail(format!(
            "it decoded to {} bytes, not {width} x {height} x 3",
            data.len()
        )));
    }
    Ok(RgbImage {
        width,
        height,
        data,
    })
}

/// Decodes the bytes of an image feature's frame, PNG or JPEG (told apart by their signature),
/// to 8-bit RGB.
pub fn decode_image_rgb(bytes: &[u8]) -> Result<RgbImage> {
    if bytes.starts_with(b"\x89PNG") {
        decode_png_rgb(bytes)
    } else if bytes.starts_with(&[0xff, 0xd8]) {
        decode_jpeg_rgb(bytes)
    } else {
        Err(DatasetError::ImageDecode {
            what: "an image feature's frame".into(),
            reason: format!(
                "its bytes start with {:02x?}, which is neither PNG nor JPEG",
                &bytes[..bytes.len().min(4)]
            ),
        })
    }
}

/// Encodes an 8-bit RGB image (`height * width * 3` bytes) as PNG.
pub fn encode_png_rgb(width: u32, height: u32, rgb: &[u8]) -> Result<Vec<u8>> {
    let fail = |reason: String| DatasetError::Png {
        what: format!("a {width}x{height} RGB frame"),
        reason,
    };
    if rgb.len() as u64 != u64::from(width) * u64::from(height) * 3 {
        return Err(fail(format!(
            "it has {} bytes instead of width * height * 3",
            rgb.len()
        )));
    }
    let mut out = Vec::new();
    let mut encoder = png::Encoder::new(&mut out, width, height);
    encoder.set_color(png::ColorType::Rgb);
    encoder.set_depth(png::BitDepth::Eight);
    // fdeflate's fast mode: several times faster than the default level at
    // a slightly larger file, which matters for 80 frames/s of collection.
    encoder.set_compression(png::Compression::Fast);
    let mut writer = encoder.write_header().map_err(|e| fail(e.to_string()))?;
    writer
        .write_image_data(rgb)
        .map_err(|e| fail(e.to_string()))?;
    writer.finish().map_err(|e| fail(e.to_string()))?;
    Ok(out)
}

/// Converts decoded 8-bit samples of the given colour type to RGB.
fn to_rgb(samples: Vec<u8>, color: png::ColorType) -> Vec<u8> {
    match color {
        png::ColorType::Rgb => samples,
        png::ColorType::Rgba => samples
            .chunks_exact(4)
            .flat_map(|p| [p[0], p[1], p[2]])
            .collect(),
        png::ColorType::Grayscale => samples.iter().flat_map(|&g| [g, g, g]).collect(),
        png::ColorType::GrayscaleAlpha => samples
            .chunks_exact(2)
            .flat_map(|p| [p[0], p[0], p[0]])
            .collect(),
        // normalize_to_color8 expands palettes, so this arm only guards against a decoder change.
        png::ColorType::Indexed => samples,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rgb_round_trips_through_png() {
        let rgb: Vec<u8> = (0..4 * 3 * 3).map(|i| (i * 7) as u8).collect();
        let png = encode_png_rgb(4, 3, &rgb).unwrap();
        assert_eq!(&png[1..4], b"PNG");
        let image = decode_png_rgb(&png).unwrap();
        assert_eq!((image.width, image.height), (4, 3));
        assert_eq!(image.data, rgb);
    }

    #[test]
    fn grey_and_alpha_pngs_decode_to_rgb() {
        let mut out = Vec::new();
        let mut encoder = png::Encoder::new(&mut out, 2, 1);
        encoder.set_color(png::ColorType::GrayscaleAlpha);
        let mut writer = encoder.write_header().unwrap();
        writer.write_image_data(&[10, 255, 20, 0]).unwrap();
        writer.finish().unwrap();
        assert_eq!(
            decode_png_rgb(&out).unwrap().data,
            vec![10, 10, 10, 20, 20, 20]
        );
    }

    #[test]
    fn garbage_and_wrong_sizes_are_errors() {
        assert!(decode_png_rgb(b"not a png").is_err());
        assert!(encode_png_rgb(2, 2, &[0; 5]).is_err());
    }

    /// A PNG whose chunk has its CRC.
    fn chunk(kind: &[u8; 4], data: &[u8]) -> Vec<u8> {
        let mut crc = 0xffff_ffffu32;
        for &b in kind.iter().chain(data) {
            crc ^= u32::from(b);
            for _ in 0..8 {
                crc = if crc & 1 == 1 {
                    (crc >> 1) ^ 0xedb8_8320
                } else {
                    crc >> 1
                };
            }
        }
        let mut out = (data.len() as u32).to_be_bytes().to_vec();
        out.extend_from_slice(kind);
        out.extend_from_slice(data);
        out.extend_from_slice(&(!crc).to_be_bytes());
        out
    }

    #[test]
    fn a_header_claiming_more_pixels_than_the_bytes_hold_is_refused_before_allocating() {
        // Found reading the decoder: a 70-byte PNG claiming 100000 x 100000
        // RGB pixels had it reserve 30 GB (an abort where memory is short).
        let mut ihdr = 100_000u32.to_be_bytes().to_vec();
        ihdr.extend_from_slice(&100_000u32.to_be_bytes());
        ihdr.extend_from_slice(&[8, 2, 0, 0, 0]);
        let png = [
            b"\x89PNG\r\n\x1a\n".to_vec(),
            chunk(b"IHDR", &ihdr),
            chunk(
                b"IDAT",
                &[0x78, 0x01, 0x01, 0x00, 0x00, 0xff, 0xff, 0, 0, 0, 1],
            ),
            chunk(b"IEND", &[]),
        ]
        .concat();
        let err = decode_png_rgb(&png).unwrap_err().to_string();
        assert!(err.contains("100000 x 100000"), "{err}");
        assert!(err.contains(&format!("its {} bytes", png.len())), "{err}");
    }
}
