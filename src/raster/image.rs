//! An 8-bit RGB image in memory: clipped drawing (pixels, rectangles, tiles, text in the
//! built-in font) and PNG encoding.
//!
//! Pixels are row-major from the top-left. Every drawing call clips to the image, so callers
//! may draw past its edges. Encoding is 8-bit RGB PNG with the `png` crate's defaults; writing
//! the bytes to a file (atomically, with the caller's error naming the file) is left to the
//! caller.

use super::font::draw_text;

/// Largest image side, in pixels, that [`RgbImage::new`] accepts.
pub const MAX_SIDE: usize = 32768;

/// An RGB image, `width × height` pixels, row-major from the top-left.
#[derive(Clone, Debug, PartialEq)]
pub struct RgbImage {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// `width · height` pixels.
    pub pixels: Vec<[u8; 3]>,
}

impl RgbImage {
    /// A `width × height` image filled with `background`; `None` when a side is larger than
    /// [`MAX_SIDE`].
    pub fn new(width: usize, height: usize, background: [u8; 3]) -> Option<RgbImage> {
        if width > MAX_SIDE || height > MAX_SIDE {
            return None;
        }
        Some(RgbImage {
            width,
            height,
            pixels: vec![background; width * height],
        })
    }

    /// Sets pixel `(x, y)` to `c` (nothing outside the image).
    pub fn set(&mut self, x: usize, y: usize, c: [u8; 3]) {
        if x < self.width && y < self.height {
            self.pixels[y * self.width + x] = c;
        }
    }

    /// Fills `[x0, x1) × [y0, y1)` (clipped).
    pub fn fill(&mut self, x0: usize, y0: usize, x1: usize, y1: usize, c: [u8; 3]) {
        for y in y0..y1.min(self.height) {
            for x in x0..x1.min(self.width) {
                self.pixels[y * self.width + x] = c;
            }
        }
    }

    /// Copies the `size × size` tile (row-major) with its top-left corner at `(ox, oy)`.
    pub fn blit(&mut self, tile: &[[u8; 3]], size: usize, ox: usize, oy: usize) {
        for y in 0..size {
            for x in 0..size {
                self.set(ox + x, oy + y, tile[y * size + x]);
            }
        }
    }

    /// Text in the built-in font with its top-left corner at `(x, y)`.
    pub fn text(&mut self, s: &str, x: usize, y: usize, scale: usize, c: [u8; 3]) {
        draw_text(s, x, y, scale, |px, py| self.set(px, py, c));
    }

    /// Text turned 90° counter-clockwise (reading upwards), its start at the bottom-left `(x, y)`.
    pub fn text_up(&mut self, s: &str, x: usize, y: usize, c: [u8; 3]) {
        draw_text(s, 0, 0, 1, |px, py| {
            if let Some(yy) = y.checked_sub(px) {
                self.set(x + py, yy, c);
            }
        });
    }

    /// The image as an 8-bit RGB PNG file's bytes.
    pub fn encode_png(&self) -> Result<Vec<u8>, png::EncodingError> {
        let mut bytes = Vec::new();
        {
            let mut enc = png::Encoder::new(&mut bytes, self.width as u32, self.height as u32);
            enc.set_color(png::ColorType::Rgb);
            enc.set_depth(png::BitDepth::Eight);
            let mut w = enc.write_header()?;
            let flat: Vec<u8> = self.pixels.iter().flatten().copied().collect();
            w.write_image_data(&flat)?;
            w.finish()?;
        }
        Ok(bytes)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn drawing_clips_and_png_round_trips() {
        assert!(RgbImage::new(MAX_SIDE + 1, 1, [0; 3]).is_none());
        let mut img = RgbImage::new(20, 10, [255; 3]).unwrap();
        img.fill(15, 5, 40, 40, [1, 2, 3]);
        img.set(100, 100, [9; 3]);
        img.blit(&[[7, 7, 7]; 4], 2, 19, 0);
        img.text("hi", 0, 0, 1, [0; 3]);
        img.text_up("x", 0, 9, [0; 3]);
        assert_eq!(img.pixels[9 * 20 + 19], [1, 2, 3]);
        assert_eq!(img.pixels[19], [7, 7, 7]);
        let bytes = img.encode_png().unwrap();
        let mut r = png::Decoder::new(std::io::Cursor::new(bytes)).read_info().unwrap();
        let mut buf = vec![0; r.output_buffer_size().unwrap()];
        let info = r.next_frame(&mut buf).unwrap();
        assert_eq!((info.width, info.height, info.color_type), (20, 10, png::ColorType::Rgb));
        let flat: Vec<u8> = img.pixels.iter().flatten().copied().collect();
        assert_eq!(&buf[..info.buffer_size()], &flat[..]);
    }
}
