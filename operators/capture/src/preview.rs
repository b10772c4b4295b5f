//! A look at a rendered frame: color beside a false-colour depth image, as one PNG.

use std::path::Path;

use crate::Frame;

/// Why a preview could not be drawn or written.
#[derive(Debug, thiserror::Error)]
pub enum PreviewError {
    #[error("cannot write {path}: {source}")]
    Write {
        path: std::path::PathBuf,
        source: image::ImageError,
    },
    #[error(transparent)]
    Folder(#[from] crate::folder::FolderError),
    #[error("frame {frame}: its color buffer does not hold {width}×{height} pixels")]
    Buffer {
        frame: usize,
        width: u32,
        height: u32,
    },
}

/// Write `frame`'s color next to its (noisy, millimetre) depth, near = bright, holes black.
pub fn save_rgbd(frame: &Frame, depth_mm: &[u16], path: &Path) -> Result<(), PreviewError> {
    let (w, h) = (frame.width, frame.height);
    let mut img = image::RgbImage::new(w * 2, h);
    let valid: Vec<u16> = depth_mm.iter().copied().filter(|&d| d > 0).collect();
    let (lo, hi) = (
        valid.iter().copied().min().unwrap_or(0) as f32,
        valid.iter().copied().max().unwrap_or(1) as f32,
    );
    for y in 0..h {
        for x in 0..w {
            let i = (y * w + x) as usize;
            img.put_pixel(
                x,
                y,
                image::Rgb([
                    frame.color[i * 3],
                    frame.color[i * 3 + 1],
                    frame.color[i * 3 + 2],
                ]),
            );
            let d = depth_mm.get(i).copied().unwrap_or(0);
            let px = if d == 0 {
                [0, 0, 0]
            } else {
                let t = 1.0 - (d as f32 - lo) / (hi - lo).max(1.0);
                [
                    (255.0 * t) as u8,
                    (255.0 * t * t) as u8,
                    (80.0 + 175.0 * (1.0 - t)) as u8,
                ]
            };
            img.put_pixel(w + x, y, image::Rgb(px));
        }
    }
    img.save(path).map_err(|source| PreviewError::Write {
        path: path.to_path_buf(),
        source,
    })
}

/// The colour of depth `d` mm in a false-colour image spanning `lo..hi` (near = bright).
fn depth_colour(d: u16, lo: f32, hi: f32) -> image::Rgb<u8> {
    if d == 0 {
        return image::Rgb([0, 0, 0]);
    }
    let t = (1.0 - (d as f32 - lo) / (hi - lo).max(1.0)).clamp(0.0, 1.0);
    image::Rgb([
        (255.0 * t) as u8,
        (255.0 * t * t) as u8,
        (80.0 + 175.0 * (1.0 - t)) as u8,
    ])
}

/// A contact sheet of an episode: `count` frames spread over the demonstration, each as its
/// color image with the ground-truth pose drawn on it (object axes: x red, y green, z blue,
/// `axis_m` long, at the object frame's origin), the mask's outline in yellow and the goal
/// point as a magenta cross, above its false-colour depth. Thumbnails are half size, four
/// per row.
pub fn contact_sheet(
    folder: &crate::EpisodeFolder,
    count: usize,
    axis_m: f64,
    out: &Path,
) -> Result<(), PreviewError> {
    use imageproc::drawing::{draw_cross_mut, draw_line_segment_mut};
    let info = &folder.info;
    let c = info.camera;
    let (tw, th) = ((c.width / 2).max(1), (c.height / 2).max(1));
    let n = count.clamp(1, info.frames as usize);
    let cols = n.min(4);
    let rows = n.div_ceil(cols);
    let mut sheet = image::RgbImage::from_pixel(
        tw * cols as u32,
        th * 2 * rows as u32,
        image::Rgb([255, 255, 255]),
    );
    // The thumbnails are half size.
    let half = c.scaled(tw, th);
    let project = |p: [f64; 3]| -> Option<(f32, f32)> {
        let [u, v] = half.project(p).filter(|_| p[2] > 0.01)?;
        Some((u as f32, v as f32))
    };
    for k in 0..n {
        let f = if n == 1 {
            0
        } else {
            k * (info.frames as usize - 1) / (n - 1)
        };
        let frame = folder.read_frame(f)?;
        let full = image::RgbImage::from_raw(c.width, c.height, frame.color).ok_or(
            PreviewError::Buffer {
                frame: f,
                width: c.width,
                height: c.height,
            },
        )?;
        let mut thumb =
            image::imageops::resize(&full, tw, th, image::imageops::FilterType::Triangle);
        if let Some(mask) = &frame.mask {
            // Outline: mask pixels with a 4-neighbour outside it.
            let at = |x: i64, y: i64| {
                x >= 0
                    && y >= 0
                    && x < c.width as i64
                    && y < c.height as i64
                    && mask[(y as u32 * c.width + x as u32) as usize] > 0
            };
            for y in 0..c.height as i64 {
                for x in 0..c.width as i64 {
                    if at(x, y) && !(at(x - 1, y) && at(x + 1, y) && at(x, y - 1) && at(x, y + 1)) {
                        thumb.put_pixel(
                            (x as u32 / 2).min(tw - 1),
                            (y as u32 / 2).min(th - 1),
                            image::Rgb([255, 230, 0]),
                        );
                    }
                }
            }
        }
        if let Some(Some(pose)) = folder.ground_truth.as_ref().map(|g| g.object_to_camera[f]) {
            let r = pose.rotation;
            let t = pose.translation;
            let origin = project(t);
            for (axis, colour) in [(0, [230, 30, 30]), (1, [30, 200, 30]), (2, [40, 80, 255])] {
                let tip = [
                    t[0] + axis_m * r[axis],
                    t[1] + axis_m * r[3 + axis],
                    t[2] + axis_m * r[6 + axis],
                ];
                if let (Some(a), Some(b)) = (origin, project(tip)) {
                    for d in [(0.0, 0.0), (0.5, 0.0), (0.0, 0.5)] {
                        draw_line_segment_mut(
                            &mut thumb,
                            (a.0 + d.0, a.1 + d.1),
                            (b.0 + d.0, b.1 + d.1),
                            image::Rgb(colour),
                        );
                    }
                }
            }
        }
        if let Some(g) = info.goal_point_px {
            draw_cross_mut(
                &mut thumb,
                image::Rgb([255, 0, 255]),
                ((g[0] + 0.5) / 2.0 - 0.5).round() as i32,
                ((g[1] + 0.5) / 2.0 - 0.5).round() as i32,
            );
        }
        let valid = frame.depth_mm.iter().copied().filter(|&d| d > 0);
        let (lo, hi) = valid.fold((u16::MAX, 0), |(lo, hi), d| (lo.min(d), hi.max(d)));
        let (x0, y0) = ((k % cols) as u32 * tw, (k / cols) as u32 * th * 2);
        image::imageops::replace(&mut sheet, &thumb, x0 as i64, y0 as i64);
        for y in 0..th {
            for x in 0..tw {
                let d = frame.depth_mm[((y * 2) * c.width + x * 2) as usize];
                sheet.put_pixel(x0 + x, y0 + th + y, depth_colour(d, lo as f32, hi as f32));
            }
        }
    }
    sheet.save(out).map_err(|source| PreviewError::Write {
        path: out.to_path_buf(),
        source,
    })
}
