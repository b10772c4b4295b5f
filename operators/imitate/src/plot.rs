//! The loss-curve PNG (plotters, with an embedded font: no system fontconfig needed).

use crate::ImitateError;
use std::path::Path;
use std::sync::Once;

use plotters::prelude::*;

use crate::train::EpochLoss;

static FONT: &[u8] = include_bytes!("../assets/DejaVuSans-ascii.ttf");

/// Make the embedded font plotters' `sans-serif`.
pub fn register_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // The font is compiled in and known to parse (tested below).
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT);
    });
}

/// Plot L_traj and L_grasp over the run's epochs (log scale), one colour per loss, stages
/// separated by a vertical line.
pub fn loss_curve(history: &[EpochLoss], path: &Path) -> Result<(), ImitateError> {
    register_font();
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| ImitateError::Plot {
            path: dir.to_path_buf(),
            reason: e.to_string(),
        })?;
    }
    let err = |e: &dyn std::fmt::Display| ImitateError::Plot {
        path: path.to_path_buf(),
        reason: e.to_string(),
    };
    let root = BitMapBackend::new(path, (800, 450)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let n = history.len().max(1);
    let values: Vec<f64> = history
        .iter()
        .flat_map(|l| [l.trajectory, l.grasp])
        .flatten()
        .filter(|v| *v > 0.0 && v.is_finite())
        .collect();
    let lo = values
        .iter()
        .copied()
        .fold(f64::INFINITY, f64::min)
        .min(1.0)
        * 0.8;
    let hi = values.iter().copied().fold(0.0, f64::max).max(lo * 10.0) * 1.25;
    let mut chart = ChartBuilder::on(&root)
        .caption("PSI policy training loss", ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(70)
        .build_cartesian_2d(0..n, (lo..hi).log_scale())
        .map_err(|e| err(&e))?;
    chart
        .configure_mesh()
        .x_desc("epoch")
        .y_desc("loss")
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(|e| err(&e))?;
    let series = |f: fn(&EpochLoss) -> Option<f64>| -> Vec<(usize, f64)> {
        history
            .iter()
            .enumerate()
            .filter_map(|(i, l)| f(l).filter(|v| *v > 0.0).map(|v| (i, v)))
            .collect()
    };
    let traj = series(|l| l.trajectory);
    let grasp = series(|l| l.grasp);
    if !traj.is_empty() {
        chart
            .draw_series(LineSeries::new(traj, BLUE.stroke_width(2)))
            .map_err(|e| err(&e))?
            .label("L_traj (MSE)")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLUE));
    }
    if !grasp.is_empty() {
        chart
            .draw_series(LineSeries::new(grasp, RED.stroke_width(2)))
            .map_err(|e| err(&e))?
            .label("L_grasp (BCE)")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], RED));
    }
    for (i, w) in history.windows(2).enumerate() {
        if w[0].stage != w[1].stage {
            chart
                .draw_series(LineSeries::new(
                    vec![(i + 1, lo), (i + 1, hi)],
                    BLACK.mix(0.4),
                ))
                .map_err(|e| err(&e))?;
        }
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .label_font(("sans-serif", 14))
        .draw()
        .map_err(|e| err(&e))?;
    root.present().map_err(|e| err(&e))
}

/// One line of an [`xy_plot`]: a label, an RGB colour, the points.
pub type Line = (String, (u8, u8, u8), Vec<(f64, f64)>);

/// Panels of lines side by side (e.g. a top view and a height-over-time view of predicted
/// and demonstrated trajectories), each `(title, x label, y label, lines)`, equal scales off.
pub fn xy_plot(
    title: &str,
    panels: &[(String, String, String, Vec<Line>)],
    path: &Path,
) -> Result<(), ImitateError> {
    register_font();
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| ImitateError::Plot {
            path: dir.to_path_buf(),
            reason: e.to_string(),
        })?;
    }
    let err = |e: &dyn std::fmt::Display| ImitateError::Plot {
        path: path.to_path_buf(),
        reason: e.to_string(),
    };
    let root =
        BitMapBackend::new(path, (420 * panels.len().max(1) as u32, 400)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let root = root
        .titled(title, ("sans-serif", 20))
        .map_err(|e| err(&e))?;
    let areas = root.split_evenly((1, panels.len().max(1)));
    for ((name, xd, yd, lines), area) in panels.iter().zip(areas.iter()) {
        let pts: Vec<(f64, f64)> = lines
            .iter()
            .flat_map(|l| l.2.iter().copied())
            .filter(|p| p.0.is_finite() && p.1.is_finite())
            .collect();
        let (mut x0, mut x1, mut y0, mut y1) = pts.iter().fold(
            (
                f64::INFINITY,
                f64::NEG_INFINITY,
                f64::INFINITY,
                f64::NEG_INFINITY,
            ),
            |a, p| (a.0.min(p.0), a.1.max(p.0), a.2.min(p.1), a.3.max(p.1)),
        );
        if !x0.is_finite() {
            (x0, x1, y0, y1) = (0.0, 1.0, 0.0, 1.0);
        }
        let (px, py) = (((x1 - x0) * 0.08).max(1e-3), ((y1 - y0) * 0.08).max(1e-3));
        let mut chart = ChartBuilder::on(area)
            .caption(name, ("sans-serif", 16))
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(55)
            .build_cartesian_2d(x0 - px..x1 + px, y0 - py..y1 + py)
            .map_err(|e| err(&e))?;
        chart
            .configure_mesh()
            .x_desc(xd.as_str())
            .y_desc(yd.as_str())
            .label_style(("sans-serif", 12))
            .draw()
            .map_err(|e| err(&e))?;
        for (label, (r, g, b), points) in lines {
            let c = RGBColor(*r, *g, *b);
            // Plotters does not clip: a non-finite point would be drawn anywhere.
            chart
                .draw_series(LineSeries::new(
                    points
                        .iter()
                        .copied()
                        .filter(|p| p.0.is_finite() && p.1.is_finite()),
                    c.stroke_width(2),
                ))
                .map_err(|e| err(&e))?
                .label(label.as_str())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2))
                });
            if let Some(&p) = points.first() {
                chart
                    .draw_series(std::iter::once(Circle::new(p, 4, c.filled())))
                    .map_err(|e| err(&e))?;
            }
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .label_font(("sans-serif", 12))
            .draw()
            .map_err(|e| err(&e))?;
    }
    root.present().map_err(|e| err(&e))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_curve_is_a_png() {
        let history: Vec<EpochLoss> = (0..30)
            .map(|i| EpochLoss {
                stage: (i >= 20) as usize,
                epoch: i,
                trajectory: (i < 20).then(|| 1.0 / (1.0 + i as f64)),
                grasp: (i >= 20).then_some(0.7 - i as f64 * 0.01),
            })
            .collect();
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("loss.png");
        loss_curve(&history, &p).unwrap();
        let img = image::open(&p).unwrap();
        assert_eq!((img.width(), img.height()), (800, 450));
        // Something other than the white background was drawn: axes, text, both curves.
        let rgb = img.to_rgb8();
        assert!(rgb.pixels().filter(|p| p.0 == [0, 0, 255]).count() > 100);
        assert!(rgb.pixels().filter(|p| p.0 == [255, 0, 0]).count() > 50);
    }
}
