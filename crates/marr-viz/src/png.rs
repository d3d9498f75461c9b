//! PNG bytes of a picture (the facade writes them whole through `marr-io`'s atomic writer).

use crate::error::VizError;
use image::RgbImage;

/// Encodes a picture as an 8-bit RGB PNG.
///
/// # Errors
/// [`VizError::Encode`] when the encoder fails (an empty picture, for one).
///
/// # Example
/// ```
/// let png = marr_viz::encode_png(&image::RgbImage::new(3, 2)).unwrap();
/// assert_eq!(&png[1..4], b"PNG");
/// ```
pub fn encode_png(img: &RgbImage) -> Result<Vec<u8>, VizError> {
    let mut buf = std::io::Cursor::new(Vec::new());
    img.write_to(&mut buf, image::ImageFormat::Png)
        .map_err(|e| VizError::Encode {
            width: img.width(),
            height: img.height(),
            reason: e.to_string(),
        })?;
    Ok(buf.into_inner())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn encoded_pictures_decode_to_the_same_pixels() {
        let mut img = RgbImage::new(5, 4);
        img.put_pixel(2, 3, image::Rgb([10, 200, 30]));
        let back = image::load_from_memory(&encode_png(&img).unwrap())
            .unwrap()
            .into_rgb8();
        assert_eq!(back, img);
    }
}
