//! A look at a rendered frame: color beside a false-colour depth image, as one PNG.

use std::path::Path;

use crate::Frame;

/// Write `frame`'s color next to its (noisy, millimetre) depth, near = bright, holes black.
pub fn save_rgbd(frame: &Frame, depth_mm: &[u16], path: &Path) -> Result<(), String> {
    let (w, h) = (frame.width, frame.height);
    let mut img = image::RgbImage::new(w * 2, h);
    let valid: Vec<u16> = depth_mm.iter().copied().filter(|&d| d > 0).collect();
    let (lo, hi) = (valid.iter().copied().min().unwrap_or(0) as f32, valid.iter().copied().max().unwrap_or(1) as f32);
    for y in 0..h {
        for x in 0..w {
            let i = (y * w + x) as usize;
            img.put_pixel(x, y, image::Rgb([frame.color[i * 3], frame.color[i * 3 + 1], frame.color[i * 3 + 2]]));
            let d = depth_mm.get(i).copied().unwrap_or(0);
            let px = if d == 0 {
                [0, 0, 0]
            } else {
                let t = 1.0 - (d as f32 - lo) / (hi - lo).max(1.0);
                [(255.0 * t) as u8, (255.0 * t * t) as u8, (80.0 + 175.0 * (1.0 - t)) as u8]
            };
            img.put_pixel(w + x, y, image::Rgb(px));
        }
    }
    img.save(path).map_err(|e| format!("cannot write {}: {e}", path.display()))
}
