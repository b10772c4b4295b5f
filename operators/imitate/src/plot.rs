//! The loss-curve PNG (plotters, with an embedded font: no system fontconfig needed).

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
pub fn loss_curve(history: &[EpochLoss], path: &Path) -> Result<(), String> {
    register_font();
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    }
    let err = |e: &dyn std::fmt::Display| format!("{}: {e}", path.display());
    let root = BitMapBackend::new(path, (800, 450)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let n = history.len().max(1);
    let values: Vec<f64> = history.iter().flat_map(|l| [l.trajectory, l.grasp]).flatten().filter(|v| *v > 0.0 && v.is_finite()).collect();
    let lo = values.iter().copied().fold(f64::INFINITY, f64::min).min(1.0) * 0.8;
    let hi = values.iter().copied().fold(0.0, f64::max).max(lo * 10.0) * 1.25;
    let mut chart = ChartBuilder::on(&root)
        .caption("PSI policy training loss", ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(70)
        .build_cartesian_2d(0..n, (lo..hi).log_scale())
        .map_err(|e| err(&e))?;
    chart.configure_mesh().x_desc("epoch").y_desc("loss").label_style(("sans-serif", 14)).draw().map_err(|e| err(&e))?;
    let series = |f: fn(&EpochLoss) -> Option<f64>| -> Vec<(usize, f64)> { history.iter().enumerate().filter_map(|(i, l)| f(l).filter(|v| *v > 0.0).map(|v| (i, v))).collect() };
    let traj = series(|l| l.trajectory);
    let grasp = series(|l| l.grasp);
    if !traj.is_empty() {
        chart.draw_series(LineSeries::new(traj, BLUE.stroke_width(2))).map_err(|e| err(&e))?.label("L_traj (MSE)").legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLUE));
    }
    if !grasp.is_empty() {
        chart.draw_series(LineSeries::new(grasp, RED.stroke_width(2))).map_err(|e| err(&e))?.label("L_grasp (BCE)").legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], RED));
    }
    for (i, w) in history.windows(2).enumerate() {
        if w[0].stage != w[1].stage {
            chart.draw_series(LineSeries::new(vec![(i + 1, lo), (i + 1, hi)], BLACK.mix(0.4))).map_err(|e| err(&e))?;
        }
    }
    chart.configure_series_labels().background_style(WHITE.mix(0.8)).border_style(BLACK).label_font(("sans-serif", 14)).draw().map_err(|e| err(&e))?;
    root.present().map_err(|e| err(&e))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_curve_is_a_png() {
        let history: Vec<EpochLoss> = (0..30).map(|i| EpochLoss { stage: (i >= 20) as usize, epoch: i, trajectory: (i < 20).then(|| 1.0 / (1.0 + i as f64)), grasp: (i >= 20).then(|| 0.7 - i as f64 * 0.01) }).collect();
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
