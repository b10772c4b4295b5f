//! `psi-demo`: a small tracking pipeline that exercises the dataflow end to end until the PSI
//! stages exist, and stays as the quickest smoke test of a machine.
//!
//! * `demo.tracks` (source) — synthetic pick-and-place motions of an object's center
//!   (minimum-jerk lift, carry, place), observed with Gaussian noise and occasional gross
//!   outliers (as a tracker that briefly locks onto the hand would produce);
//! * `demo.smooth` — a constant-velocity Kalman filter with outlier gating and a
//!   Rauch–Tung–Striebel backward pass, per track (stateless across messages, so it can run as
//!   a work pool);
//! * `demo.report` (sink) — per-episode error of the observed and smoothed tracks against the
//!   ground truth, printed as a table and optionally written as JSON.

use psi_operator::Registry;

mod report;
mod smooth;
mod tracks;

pub use report::{Report, ReportConfig};
pub use smooth::{Smooth, SmoothConfig, smooth_track};
pub use tracks::{Tracks, TracksConfig, synthesize};

/// Register the demo operators.
pub fn register(r: &mut Registry) {
    r.register::<Tracks>()
        .register::<Smooth>()
        .register::<Report>();
}
