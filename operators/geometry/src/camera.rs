//! The pinhole camera every stage computes with.
//!
//! [`Pinhole`] is the math (f32, as the renderer and the point clouds use it);
//! `psi_msgs::CameraModel` is the same camera on the wire and on disk (f64, BOP's `cam_K`).
//! Converting one into the other is exact for every camera psi makes (f32 → f64 widens).
//!
//! Pixels: pixel `(i, j)` covers `[i, i+1) × [j, j+1)` in continuous image coordinates, so its
//! centre is at `(i + 0.5, j + 0.5)`. [`Pinhole::project`] and [`Pinhole::unproject`] work in
//! continuous coordinates (what a rasterizer samples); [`Pinhole::pixel_point`] and
//! [`Pinhole::pixel_of`] work in pixel indices (what a depth image is indexed by):
//!
//! ```text
//! project(x, y, z)        = (fx·x/z + cx,        fy·y/z + cy)
//! pixel_of(x, y, z)       = (fx·x/z + cx − ½,    fy·y/z + cy − ½)
//! pixel_point(i, j, z)    = ((i + ½ − cx)·z/fx,  (j + ½ − cy)·z/fy, z)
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
            cx: width as f32 / 2.0,
            cy: height as f32 / 2.0,
        }
    }

    /// The continuous image coordinates a camera-frame point projects to (x right, y down,
    /// z forward).
    pub fn project(&self, p: &Point3<f32>) -> (f32, f32) {
        (self.fx * p.x / p.z + self.cx, self.fy * p.y / p.z + self.cy)
    }

    /// The camera-frame point at depth `z` seen through continuous image coordinates (u, v).
    pub fn unproject(&self, u: f32, v: f32, z: f32) -> Point3<f32> {
        Point3::new((u - self.cx) / self.fx * z, (v - self.cy) / self.fy * z, z)
    }

    /// The camera-frame point at depth `z` seen at the centre of pixel (u, v) (indices).
    pub fn pixel_point(&self, u: f32, v: f32, z: f32) -> [f32; 3] {
        [
            (u + 0.5 - self.cx) * z / self.fx,
            (v + 0.5 - self.cy) * z / self.fy,
            z,
        ]
    }

    /// The pixel-index coordinates (continuous: 3.0 is pixel 3's centre) of a camera-frame
    /// point.
    pub fn pixel_of(&self, p: &[f32; 3]) -> (f32, f32) {
        (
            self.fx * p[0] / p[2] + self.cx - 0.5,
            self.fy * p[1] / p[2] + self.cy - 0.5,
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
    fn the_two_coordinate_conventions_are_half_a_pixel_apart_and_invert() {
        let k = Pinhole::d455(640, 480);
        let p = k.pixel_point(10.0, 7.0, 1.3);
        let (u, v) = k.pixel_of(&p);
        assert!((u - 10.0).abs() < 1e-3 && (v - 7.0).abs() < 1e-3, "{u} {v}");
        let (cu, cv) = k.project(&Point3::new(p[0], p[1], p[2]));
        assert!(
            (cu - 10.5).abs() < 1e-3 && (cv - 7.5).abs() < 1e-3,
            "{cu} {cv}"
        );
        let q = k.unproject(cu, cv, 1.3);
        assert!((q.x - p[0]).abs() < 1e-6 && (q.y - p[1]).abs() < 1e-6);
    }

    #[test]
    fn the_message_round_trip_is_exact() {
        let k = Pinhole::d455(320, 240);
        assert_eq!(Pinhole::from(&k.to_model()), k);
    }
}
