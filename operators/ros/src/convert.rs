//! Pixels: ROS image encodings to psi's packed RGB8 and millimetre depth, and depth from
//! another camera registered into the color camera.

use nalgebra::Isometry3;

use crate::msg::{CompressedImage, Image};

/// A color image as packed RGB8.
pub fn color_rgb8<H>(img: &Image<H>) -> Result<Vec<u8>, String> {
    let (w, h) = (img.width as usize, img.height as usize);
    let bpp = match img.encoding.as_str() {
        "rgb8" | "bgr8" => 3,
        "rgba8" | "bgra8" => 4,
        "mono8" | "8UC1" => 1,
        other => {
            return Err(format!(
                "color encoding `{other}` (psi reads rgb8, bgr8, rgba8, bgra8, mono8)"
            ));
        }
    };
    let rows = rows(img, bpp)?; // checked against the data before anything is sized by it
    let mut out = vec![0u8; w * h * 3];
    // One loop per encoding, over whole rows, so that each compiles to a straight copy or
    // shuffle (a per-pixel match on the encoding string cost ~1.7 ms a 640×480 frame).
    let dst = out.chunks_exact_mut(w * 3);
    match img.encoding.as_str() {
        "rgb8" => dst
            .zip(rows)
            .for_each(|(d, r)| d.copy_from_slice(&r[..w * 3])),
        "bgr8" => dst.zip(rows).for_each(|(d, r)| {
            for (o, px) in d.chunks_exact_mut(3).zip(r[..w * 3].chunks_exact(3)) {
                o.copy_from_slice(&[px[2], px[1], px[0]]);
            }
        }),
        "rgba8" => dst.zip(rows).for_each(|(d, r)| {
            for (o, px) in d.chunks_exact_mut(3).zip(r[..w * 4].chunks_exact(4)) {
                o.copy_from_slice(&px[..3]);
            }
        }),
        "bgra8" => dst.zip(rows).for_each(|(d, r)| {
            for (o, px) in d.chunks_exact_mut(3).zip(r[..w * 4].chunks_exact(4)) {
                o.copy_from_slice(&[px[2], px[1], px[0]]);
            }
        }),
        _ => dst.zip(rows).for_each(|(d, r)| {
            for (o, &v) in d.chunks_exact_mut(3).zip(&r[..w]) {
                o.copy_from_slice(&[v; 3]);
            }
        }),
    }
    Ok(out)
}

/// An object mask (`mono8`/`8UC1`, non-zero = the object) as psi's masks are, one byte per
/// pixel, 255 on the object and 0 elsewhere; checked to be `width`×`height` (the color image
/// it segments).
pub fn mask_u8<H>(img: &Image<H>, width: u32, height: u32) -> Result<Vec<u8>, String> {
    if !matches!(img.encoding.as_str(), "mono8" | "8UC1") {
        return Err(format!(
            "mask encoding `{}` (psi reads mono8, 8UC1)",
            img.encoding
        ));
    }
    if (img.width, img.height) != (width, height) {
        return Err(format!(
            "a {}×{} mask for {width}×{height} color",
            img.width, img.height
        ));
    }
    let w = width as usize;
    Ok(rows(img, 1)?
        .flat_map(|row| row[..w].iter().map(|&v| if v != 0 { 255 } else { 0 }))
        .collect())
}

/// The image's rows, checked against its step and size.
fn rows<H>(img: &Image<H>, bpp: usize) -> Result<std::slice::Chunks<'_, u8>, String> {
    let (w, h, step) = (img.width as usize, img.height as usize, img.step as usize);
    if w == 0 || h == 0 {
        return Err(format!("a {w}×{h} image"));
    }
    if step < w * bpp {
        return Err(format!(
            "step {step} is less than a row of {w} px × {bpp} bytes"
        ));
    }
    if img.data.len() < step * h {
        return Err(format!(
            "{} bytes of data for {h} rows of {step}",
            img.data.len()
        ));
    }
    Ok(img.data[..step * h].chunks(step))
}

/// A depth image in millimetres (0 = no return). `unit_mm` scales 16-bit images.
pub fn depth_mm<H>(img: &Image<H>, unit_mm: f64) -> Result<Vec<u16>, String> {
    let w = img.width as usize;
    let bpp = match img.encoding.as_str() {
        "16UC1" | "mono16" => 2,
        "32FC1" => 4,
        other => {
            return Err(format!(
                "depth encoding `{other}` (psi reads 16UC1, mono16 and 32FC1)"
            ));
        }
    };
    // Sized only once the data is known to back the stated size.
    let rows = rows(img, bpp)?;
    let mut out = vec![0u16; w * img.height as usize];
    let to_mm = |mm: f64| -> u16 {
        if mm.is_finite() && mm > 0.0 {
            mm.round().min(u16::MAX as f64) as u16
        } else {
            0
        }
    };
    let big = img.is_bigendian != 0;
    let dst = out.chunks_exact_mut(w);
    if bpp == 2 {
        let raw = |px: &[u8]| {
            if big {
                u16::from_be_bytes([px[0], px[1]])
            } else {
                u16::from_le_bytes([px[0], px[1]])
            }
        };
        if unit_mm == 1.0 {
            dst.zip(rows).for_each(|(d, r)| {
                for (o, px) in d.iter_mut().zip(r[..w * 2].chunks_exact(2)) {
                    *o = raw(px);
                }
            });
        } else {
            // Every 16-bit value's millimetres, once (128 KiB): a table lookup a pixel.
            let table: Vec<u16> = (0..=u16::MAX).map(|v| to_mm(v as f64 * unit_mm)).collect();
            dst.zip(rows).for_each(|(d, r)| {
                for (o, px) in d.iter_mut().zip(r[..w * 2].chunks_exact(2)) {
                    *o = table[raw(px) as usize];
                }
            });
        }
    } else {
        dst.zip(rows).for_each(|(d, r)| {
            for (o, px) in d.iter_mut().zip(r[..w * 4].chunks_exact(4)) {
                let b = [px[0], px[1], px[2], px[3]];
                let m = if big {
                    f32::from_be_bytes(b)
                } else {
                    f32::from_le_bytes(b)
                };
                *o = to_mm(m as f64 * 1000.0);
            }
        });
    }
    Ok(out)
}

/// A compressed color image (JPEG or PNG) as packed RGB8, with its size.
pub fn compressed_rgb8<H>(img: &CompressedImage<H>) -> Result<(u32, u32, Vec<u8>), String> {
    let decoded = image::load_from_memory(&img.data)
        .map_err(|e| format!("cannot decode its `{}` image: {e}", img.format))?;
    let rgb = decoded.to_rgb8();
    Ok((rgb.width(), rgb.height(), rgb.into_raw()))
}

/// A compressed depth image (image_transport's `compressedDepth` PNG, or a plain 16-bit
/// PNG) in millimetres × `unit_mm`, with its size.
pub fn compressed_depth_mm<H>(
    img: &CompressedImage<H>,
    unit_mm: f64,
) -> Result<(u32, u32, Vec<u16>), String> {
    let data = if img.format.contains("compressedDepth") {
        // compressed_depth_image_transport's ConfigHeader: format (i32) and two f32
        // quantization parameters, then the PNG.
        if !img.format.starts_with("16UC1") && !img.format.starts_with("mono16") {
            return Err(format!(
                "compressedDepth `{}`: psi reads 16-bit depth (16UC1) only",
                img.format
            ));
        }
        img.data
            .get(12..)
            .ok_or("a compressedDepth message shorter than its header")?
    } else {
        &img.data[..]
    };
    let decoded = image::load_from_memory_with_format(data, image::ImageFormat::Png)
        .map_err(|e| format!("cannot decode its `{}` depth image: {e}", img.format))?;
    let image::DynamicImage::ImageLuma16(l) = decoded else {
        return Err(format!(
            "its `{}` depth image is not 16-bit grey",
            img.format
        ));
    };
    let (w, h) = (l.width(), l.height());
    let v: Vec<u16> = l
        .into_raw()
        .into_iter()
        .map(|d| {
            if unit_mm == 1.0 {
                d
            } else {
                (d as f64 * unit_mm).round().min(u16::MAX as f64) as u16
            }
        })
        .collect();
    Ok((w, h, v))
}

/// Depth from another camera, registered into the color camera. Each depth pixel's footprint
/// — its corners (u ± ½, v ± ½) at its depth, OpenCV convention — is moved by
/// `color_from_depth` and projected with `ck`; the color pixels whose centres it covers take
/// its depth (the nearest surface where footprints overlap), as librealsense's `align` does, so
/// a depth camera of lower resolution leaves no holes. A footprint smaller than a color pixel
/// lands on the pixel under its centre. Color pixels no depth pixel reaches are 0; intrinsics
/// with a zero or non-finite focal length register nothing.
pub fn register_depth(
    depth_mm: &[u16],
    (dw, dh): (u32, u32),
    dk: &[f64; 9],
    (cw, ch): (u32, u32),
    ck: &[f64; 9],
    color_from_depth: &Isometry3<f64>,
) -> Vec<u16> {
    let mut out = vec![0u16; cw as usize * ch as usize];
    let (dfx, dfy, dcx, dcy) = (dk[0], dk[4], dk[2], dk[5]);
    let (cfx, cfy, ccx, ccy) = (ck[0], ck[4], ck[2], ck[5]);
    if ![dfx, dfy, cfx, cfy]
        .iter()
        .all(|f| f.is_finite() && *f != 0.0)
        || ![dcx, dcy, ccx, ccy].iter().all(|c| c.is_finite())
        || depth_mm.len() < dw as usize * dh as usize
    {
        return out;
    }
    // A depth pixel (u, v) at depth z is z·r(u, v) with r = ((u − cx)/fx, (v − cy)/fy, 1),
    // so in the color camera it is t + z·R·r, and R·r = R·r(0, v) + u·R·x̂/fx is linear in u:
    // a row costs one product a pixel, not three full transforms.
    let rot = color_from_depth.rotation.to_rotation_matrix();
    let (rm, t) = (rot.matrix(), color_from_depth.translation.vector);
    let col = |k: usize, s: f64| [rm[(0, k)] * s, rm[(1, k)] * s, rm[(2, k)] * s];
    let (ex, ey, ez) = (col(0, 1.0 / dfx), col(1, 1.0 / dfy), col(2, 1.0));
    // From a pixel's centre to its footprint's corners (u ± ½, v ± ½), per metre of depth.
    let half = [
        0.5 * (ex[0] + ey[0]),
        0.5 * (ex[1] + ey[1]),
        0.5 * (ex[2] + ey[2]),
    ];
    let project = |q: [f64; 3]| -> Option<(f64, f64)> {
        (q[2] > 0.0).then(|| (cfx * q[0] / q[2] + ccx, cfy * q[1] / q[2] + ccy))
    };
    // The integer pixel centres within [a, b) along an axis of `n` pixels (or the one under
    // the centre when there is none).
    let span = |a: f64, b: f64, n: u32| -> Option<(usize, usize)> {
        let (lo, hi) = (a.min(b), a.max(b));
        if !(lo.is_finite() && hi.is_finite()) {
            return None;
        }
        let (mut first, mut last) = (ceil(lo), ceil(hi) - 1.0);
        if last < first {
            first = round(0.5 * (lo + hi));
            last = first;
        }
        let (first, last) = (first.max(0.0), last.min(n as f64 - 1.0));
        (last >= first).then_some((first as usize, last as usize))
    };
    for v in 0..dh as usize {
        let (bx, by) = (-dcx, v as f64 - dcy);
        let row = [
            ex[0] * bx + ey[0] * by + ez[0],
            ex[1] * bx + ey[1] * by + ez[1],
            ex[2] * bx + ey[2] * by + ez[2],
        ];
        for u in 0..dw as usize {
            let z = depth_mm[v * dw as usize + u];
            if z == 0 {
                continue;
            }
            let zm = z as f64 / 1000.0;
            let uf = u as f64;
            let a = [
                row[0] + uf * ex[0],
                row[1] + uf * ex[1],
                row[2] + uf * ex[2],
            ];
            let c = [t.x + zm * a[0], t.y + zm * a[1], t.z + zm * a[2]];
            let d = [zm * half[0], zm * half[1], zm * half[2]];
            let zc = c[2];
            let (Some((x0, y0)), Some((x1, y1)), true) = (
                project([c[0] - d[0], c[1] - d[1], c[2] - d[2]]),
                project([c[0] + d[0], c[1] + d[1], c[2] + d[2]]),
                zc > 0.0,
            ) else {
                continue;
            };
            let (Some((xa, xb)), Some((ya, yb))) = (span(x0, x1, cw), span(y0, y1, ch)) else {
                continue;
            };
            let mm = round(zc * 1000.0).min(u16::MAX as f64) as u16;
            if mm == 0 {
                continue;
            }
            for y in ya..=yb {
                for slot in &mut out[y * cw as usize + xa..=y * cw as usize + xb] {
                    if *slot == 0 || mm < *slot {
                        *slot = mm;
                    }
                }
            }
        }
    }
    out
}

/// `x.ceil()` for finite `x`, without the libm call that baseline x86-64 (no SSE4.1) makes
/// of it (an eighth of a registration); values past ±2⁶³ saturate.
fn ceil(x: f64) -> f64 {
    let t = x as i64 as f64;
    if t < x { t + 1.0 } else { t }
}

/// `x.round()` (half away from zero) for finite `x`, as [`ceil`].
fn round(x: f64) -> f64 {
    let t = x as i64 as f64;
    if x >= 0.0 {
        if x - t >= 0.5 { t + 1.0 } else { t }
    } else if t - x >= 0.5 {
        t - 1.0
    } else {
        t
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msg::Header2;

    #[test]
    fn a_coarser_depth_camera_registers_without_holes() {
        // Depth at half the color camera's resolution, same view: every color pixel is filled.
        let dk = [50.0, 0.0, 19.5, 0.0, 50.0, 14.5, 0.0, 0.0, 1.0];
        let ck = [100.0, 0.0, 39.5, 0.0, 100.0, 29.5, 0.0, 0.0, 1.0];
        let depth = vec![800u16; 40 * 30];
        let out = register_depth(&depth, (40, 30), &dk, (80, 60), &ck, &Isometry3::identity());
        assert!(
            out.iter().all(|&d| d == 800),
            "{} holes",
            out.iter().filter(|&&d| d == 0).count()
        );
        // A focal length of 0 registers nothing (and does not panic).
        let mut bad = dk;
        bad[0] = 0.0;
        let out = register_depth(
            &depth,
            (40, 30),
            &bad,
            (80, 60),
            &ck,
            &Isometry3::identity(),
        );
        assert!(out.iter().all(|&d| d == 0));
    }

    #[test]
    fn registration_moves_a_plane_seen_by_a_shifted_depth_camera_into_the_color_view() {
        // A wall 1 m away; the depth camera sits 5 cm left of the color camera, same axes.
        let k = [100.0, 0.0, 40.0, 0.0, 100.0, 30.0, 0.0, 0.0, 1.0];
        let depth = vec![1000u16; 80 * 60];
        let color_from_depth = Isometry3::translation(-0.05, 0.0, 0.0);
        let out = register_depth(&depth, (80, 60), &k, (80, 60), &k, &color_from_depth);
        // A point at depth pixel u lands at u − fx·0.05/1 = u − 5: the 5 right-most columns
        // of the color image see nothing the depth camera saw.
        for v in 0..60 {
            for u in 0..80 {
                let want = if u < 75 { 1000 } else { 0 };
                assert_eq!(out[v * 80 + u], want, "({u}, {v})");
            }
        }
    }

    #[test]
    fn depth_encodings_become_millimetres_and_bad_images_are_refused() {
        let img = |encoding: &str, step: u32, data: Vec<u8>| Image::<Header2> {
            width: 2,
            height: 1,
            encoding: encoding.into(),
            step,
            data,
            ..Default::default()
        };
        let mm = [1234u16, 0].iter().flat_map(|v| v.to_le_bytes()).collect();
        assert_eq!(depth_mm(&img("16UC1", 4, mm), 1.0).unwrap(), vec![1234, 0]);
        let raw = [1000u16, 7].iter().flat_map(|v| v.to_le_bytes()).collect();
        assert_eq!(depth_mm(&img("mono16", 4, raw), 0.1).unwrap(), vec![100, 1]);
        let m: Vec<u8> = [1.5f32, f32::NAN]
            .iter()
            .flat_map(|v| v.to_le_bytes())
            .collect();
        assert_eq!(depth_mm(&img("32FC1", 8, m), 1.0).unwrap(), vec![1500, 0]);
        let e = depth_mm(&img("yuv422", 4, vec![0; 4]), 1.0).unwrap_err();
        assert!(e.contains("yuv422"), "{e}");
        let e = depth_mm(&img("16UC1", 4, vec![0; 3]), 1.0).unwrap_err();
        assert!(e.contains("3 bytes"), "{e}");
        let bgr = img("bgr8", 6, vec![1, 2, 3, 4, 5, 6]);
        assert_eq!(color_rgb8(&bgr).unwrap(), vec![3, 2, 1, 6, 5, 4]);
        // Padded rows (step past the pixels), alpha dropped, grey spread over three channels.
        let rgb = img("rgb8", 8, vec![1, 2, 3, 4, 5, 6, 99, 99]);
        assert_eq!(color_rgb8(&rgb).unwrap(), vec![1, 2, 3, 4, 5, 6]);
        let bgra = img("bgra8", 8, vec![1, 2, 3, 9, 4, 5, 6, 9]);
        assert_eq!(color_rgb8(&bgra).unwrap(), vec![3, 2, 1, 6, 5, 4]);
        let rgba = img("rgba8", 8, vec![1, 2, 3, 9, 4, 5, 6, 9]);
        assert_eq!(color_rgb8(&rgba).unwrap(), vec![1, 2, 3, 4, 5, 6]);
        let grey = img("mono8", 2, vec![7, 8]);
        assert_eq!(color_rgb8(&grey).unwrap(), vec![7, 7, 7, 8, 8, 8]);
        let mut be = img("16UC1", 4, vec![0x04, 0xd2, 0, 0]);
        be.is_bigendian = 1;
        assert_eq!(depth_mm(&be, 1.0).unwrap(), vec![1234, 0]);
        let e = color_rgb8(&img("bayer_rggb8", 2, vec![0; 2])).unwrap_err();
        assert!(e.contains("bayer_rggb8"), "{e}");
    }

    #[test]
    fn masks_become_0_or_255_and_the_wrong_size_or_encoding_is_refused() {
        // Rows padded to a step of 4 bytes: the padding is not part of the mask.
        let img = |encoding: &str, width: u32| Image::<Header2> {
            width,
            height: 2,
            encoding: encoding.into(),
            step: 4,
            data: vec![0, 255, 7, 9, 1, 0, 0, 9],
            ..Default::default()
        };
        assert_eq!(
            mask_u8(&img("mono8", 3), 3, 2).unwrap(),
            vec![0, 255, 255, 255, 0, 0]
        );
        assert_eq!(
            mask_u8(&img("8UC1", 3), 3, 2).unwrap(),
            vec![0, 255, 255, 255, 0, 0]
        );
        let e = mask_u8(&img("rgb8", 3), 3, 2).unwrap_err();
        assert!(e.contains("rgb8"), "{e}");
        let e = mask_u8(&img("mono8", 3), 4, 2).unwrap_err();
        assert!(e.contains("3×2 mask for 4×2"), "{e}");
    }

    /// [`register_depth`] written out: three full transforms a depth pixel.
    fn register_reference(
        depth_mm: &[u16],
        (dw, dh): (u32, u32),
        dk: &[f64; 9],
        (cw, ch): (u32, u32),
        ck: &[f64; 9],
        color_from_depth: &Isometry3<f64>,
    ) -> Vec<u16> {
        let mut out = vec![0u16; cw as usize * ch as usize];
        let project = |u: f64, v: f64, zm: f64| -> Option<(f64, f64, f64)> {
            let p = nalgebra::Point3::new((u - dk[2]) / dk[0] * zm, (v - dk[5]) / dk[4] * zm, zm);
            let q = color_from_depth * p;
            (q.z > 0.0).then(|| (ck[0] * q.x / q.z + ck[2], ck[4] * q.y / q.z + ck[5], q.z))
        };
        for v in 0..dh as usize {
            for u in 0..dw as usize {
                let z = depth_mm[v * dw as usize + u];
                let zm = z as f64 / 1000.0;
                let (Some((x0, y0, _)), Some((x1, y1, _)), Some((_, _, zc))) = (
                    project(u as f64 - 0.5, v as f64 - 0.5, zm),
                    project(u as f64 + 0.5, v as f64 + 0.5, zm),
                    project(u as f64, v as f64, zm),
                ) else {
                    continue;
                };
                let span = |a: f64, b: f64, n: u32| {
                    let (lo, hi) = (a.min(b), a.max(b));
                    let (mut first, mut last) = (lo.ceil(), hi.ceil() - 1.0);
                    if last < first {
                        first = ((lo + hi) / 2.0).round();
                        last = first;
                    }
                    let (first, last) = (first.max(0.0), last.min(n as f64 - 1.0));
                    (last >= first).then_some((first as usize, last as usize))
                };
                let (Some((xa, xb)), Some((ya, yb))) = (span(x0, x1, cw), span(y0, y1, ch)) else {
                    continue;
                };
                let mm = (zc * 1000.0).round().min(u16::MAX as f64) as u16;
                for y in ya..=yb {
                    for slot in &mut out[y * cw as usize + xa..=y * cw as usize + xb] {
                        if mm != 0 && (*slot == 0 || mm < *slot) {
                            *slot = mm;
                        }
                    }
                }
            }
        }
        out
    }

    #[test]
    fn registration_row_by_row_equals_the_direct_transform() {
        // A RealSense-like pair: depth 848×480-ish scaled down, color offset 15 mm and turned
        // a little; a sloped, stepped surface so footprints overlap and occlude.
        let (dw, dh, cw, ch) = (106u32, 60u32, 128u32, 72u32);
        let dk = [53.0, 0.0, 52.7, 0.0, 53.2, 29.9, 0.0, 0.0, 1.0];
        let ck = [80.1, 0.0, 63.2, 0.0, 79.8, 36.1, 0.0, 0.0, 1.0];
        let iso = Isometry3::new(
            nalgebra::Vector3::new(0.015, -0.0004, 0.0011),
            nalgebra::Vector3::new(0.004, -0.012, 0.007),
        );
        let depth: Vec<u16> = (0..dw * dh)
            .map(|i| {
                let (u, v) = (i % dw, i / dw);
                if (u * 7 + v * 3) % 23 == 0 {
                    0
                } else {
                    (600 + u * 3 + v * 2 + if u > 50 { 150 } else { 0 }) as u16
                }
            })
            .collect();
        let fast = register_depth(&depth, (dw, dh), &dk, (cw, ch), &ck, &iso);
        let slow = register_reference(&depth, (dw, dh), &dk, (cw, ch), &ck, &iso);
        let filled = slow.iter().filter(|&&d| d != 0).count();
        assert!(filled * 2 > slow.len(), "{filled} of {} filled", slow.len());
        // Reassociated arithmetic may move a footprint's edge that sits on a pixel centre to
        // within 1e-12 px: a pixel or so in a scene may differ, by one depth pixel's value.
        let differ = fast.iter().zip(&slow).filter(|(a, b)| a != b).count();
        assert!(differ <= 2, "{differ} pixels differ");
    }

    #[test]
    fn ceil_and_round_agree_with_the_standard_library() {
        let xs = [
            0.0,
            -0.0,
            0.5,
            -0.5,
            1.5,
            -1.5,
            2.5,
            0.49999999999999994,
            -0.49999999999999994,
            1e-300,
            -1e-300,
            319.5,
            319.50000000000006,
            -3.2,
            7.0,
            -7.0,
            4.5e15,
            -4.5e15,
        ];
        for x in xs {
            assert_eq!(ceil(x), x.ceil(), "ceil({x})");
            assert_eq!(round(x), x.round(), "round({x})");
        }
    }
}
