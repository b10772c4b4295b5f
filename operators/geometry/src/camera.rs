//! The pinhole camera every stage computes with.
//!
//! [`Pinhole`] is the math (f32, as the renderer and the point clouds use it);
//! `psi_msgs::CameraModel` is the same camera on the wire and on disk (f64, BOP's `cam_K`).
//! Converting one into the other is exact for every camera psi makes (f32 → f64 widens).
//!
//! Pixels: the world's convention (OpenCV, BOP, ROS `CameraInfo`, librealsense). Pixel
//! `(i, j)` is centred on the integer coordinates `(i, j)` and covers `[i − ½, i + ½)`, so the
//! principal point of a centred 640×480 camera is `(319.5, 239.5)`, and intrinsics read from a
//! real camera are used as they are:
//!
//! ```text
//! project(x, y, z)        = (fx·x/z + cx,  fy·y/z + cy)              pixel coordinates
//! pixel_point(i, j, z)    = ((i − cx)·z/fx,  (j − cy)·z/fy,  z)       its inverse at depth z
//! raster(x, y, z)         = project(x, y, z) + (½, ½)                 a rasteriser's: pixel i spans [i, i+1)
//! ```

use nalgebra::Point3;
use psi_msgs::CameraModel;

/// Pinhole intrinsics in pixels: image size, focal lengths, principal point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pinhole {
    pub width: u32,
    pub height: u32,
    pub fx: f32,
    pub fy: f32,
    pub cx: f32,
    pub cy: f32,
}

impl Pinhole {
    /// Intel RealSense D455-like intrinsics (fx = fy ≈ 390 at 640×480), scaled to the size.
    pub fn d455(width: u32, height: u32) -> Pinhole {
        let s = width as f32 / 640.0;
        Pinhole {
            width,
            height,
            fx: 390.0 * s,
            fy: 390.0 * s,
            // The image's centre: pixel centres are integers, so (W − 1)/2.
            cx: (width as f32 - 1.0) / 2.0,
            cy: (height as f32 - 1.0) / 2.0,
        }
    }

    /// The pixel coordinates a camera-frame point projects to (x right, y down, z forward);
    /// `(3.0, 4.0)` is the centre of pixel (3, 4).
    pub fn project(&self, p: &Point3<f32>) -> (f32, f32) {
        (self.fx * p.x / p.z + self.cx, self.fy * p.y / p.z + self.cy)
    }

    /// The camera-frame point at depth `z` seen at pixel coordinates (u, v): the inverse of
    /// [`Pinhole::project`].
    pub fn pixel_point(&self, u: f32, v: f32, z: f32) -> [f32; 3] {
        [(u - self.cx) * z / self.fx, (v - self.cy) * z / self.fy, z]
    }

    /// [`Pinhole::project`] shifted by half a pixel, so that pixel `i` spans `[i, i+1)` and
    /// its centre is `i + ½`: the coordinates a scan-line rasteriser walks (a pixel's first
    /// column is `floor`, its last `ceil`).
    pub fn raster(&self, p: &Point3<f32>) -> (f32, f32) {
        (
            self.fx * p.x / p.z + (self.cx + 0.5),
            self.fy * p.y / p.z + (self.cy + 0.5),
        )
    }

    /// The camera as a message (`EpisodeInfo::camera`, calibration streams).
    pub fn to_model(&self) -> CameraModel {
        CameraModel {
            width: self.width,
            height: self.height,
            fx: self.fx as f64,
            fy: self.fy as f64,
            cx: self.cx as f64,
            cy: self.cy as f64,
        }
    }
}

impl From<&CameraModel> for Pinhole {
    fn from(c: &CameraModel) -> Pinhole {
        Pinhole {
            width: c.width,
            height: c.height,
            fx: c.fx as f32,
            fy: c.fy as f32,
            cx: c.cx as f32,
            cy: c.cy as f32,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn projection_and_pixel_points_invert_with_integer_centres() {
        let k = Pinhole::d455(640, 480);
        assert_eq!((k.cx, k.cy), (319.5, 239.5));
        let p = k.pixel_point(10.0, 7.0, 1.3);
        let (u, v) = k.project(&Point3::new(p[0], p[1], p[2]));
        assert!((u - 10.0).abs() < 1e-3 && (v - 7.0).abs() < 1e-3, "{u} {v}");
        let (ru, rv) = k.raster(&Point3::new(p[0], p[1], p[2]));
        assert!(
            (ru - 10.5).abs() < 1e-3 && (rv - 7.5).abs() < 1e-3,
            "{ru} {rv}"
        );
        // The optical axis hits the image's centre, between pixels 319 and 320.
        assert_eq!(k.project(&Point3::new(0.0, 0.0, 1.0)), (319.5, 239.5));
    }

    #[test]
    fn scaling_keeps_pixel_edges() {
        let k = Pinhole::d455(640, 480);
        let s = Pinhole::from(&k.to_model().scaled(64, 48));
        // The image's centre stays the image's centre; pixel 0 of the small image covers
        // pixels 0..10 of the large one, centred on 4.5.
        assert!((s.cx - 31.5).abs() < 1e-5 && (s.cy - 23.5).abs() < 1e-5);
        let p = k.pixel_point(4.5, 4.5, 1.0);
        let (u, v) = s.project(&Point3::new(p[0], p[1], p[2]));
        assert!(u.abs() < 1e-5 && v.abs() < 1e-5, "{u} {v}");
    }

    #[test]
    fn the_message_round_trip_is_exact() {
        let k = Pinhole::d455(320, 240);
        assert_eq!(Pinhole::from(&k.to_model()), k);
    }
}
