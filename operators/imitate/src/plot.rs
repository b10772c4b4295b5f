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

/// Ready to draw into `path`: the font registered, the folder there.
fn prepare(path: &Path) -> Result<(), ImitateError> {
    register_font();
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| ImitateError::Plot {
            path: dir.to_path_buf(),
            reason: e.to_string(),
        })?;
    }
    Ok(())
}

/// Plotters' errors as [`ImitateError::Plot`] naming `path`.
fn plot_error(path: &Path) -> impl Fn(&dyn std::fmt::Display) -> ImitateError + '_ {
    move |e| ImitateError::Plot {
        path: path.to_path_buf(),
        reason: e.to_string(),
    }
}

/// Plot L_traj and L_grasp over the run's epochs (log scale), one colour per loss, stages
/// separated by a vertical line.
pub fn loss_curve(history: &[EpochLoss], path: &Path) -> Result<(), ImitateError> {
    prepare(path)?;
    let err = plot_error(path);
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
    prepare(path)?;
    let err = plot_error(path);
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

/// One series of a [`bar_chart`]: its name, colour, and per group a rate with its interval
/// (`None`: no bar).
pub type Bars = (String, (u8, u8, u8), Vec<Option<(f64, f64, f64)>>);

/// Grouped bars of rates in [0, 1] (one group per x label, one bar per series) with their
/// intervals as error bars.
pub fn bar_chart(
    title: &str,
    y_label: &str,
    groups: &[String],
    series: &[Bars],
    path: &Path,
) -> Result<(), ImitateError> {
    prepare(path)?;
    let err = plot_error(path);
    let width = (160 * groups.len().max(1) as u32 + 40 * series.len() as u32).max(640);
    // Room above 100 % for the legend, a row per series.
    let height = 480 + 20 * series.len() as u32;
    let top = 1.08 + 0.05 * series.len() as f64;
    let root = BitMapBackend::new(path, (width, height)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let n = groups.len().max(1) as f64;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 18))
        .margin(12)
        .x_label_area_size(10)
        .y_label_area_size(50)
        .build_cartesian_2d(0.0..n, -0.1..top)
        .map_err(|e| err(&e))?;
    chart
        .configure_mesh()
        .disable_x_mesh()
        .disable_x_axis()
        .y_desc(y_label)
        .y_labels(6)
        .y_label_formatter(&|y| {
            if *y < -1e-9 || *y > 1.0 + 1e-9 {
                String::new()
            } else {
                format!("{:.0} %", y * 100.0)
            }
        })
        .label_style(("sans-serif", 12))
        .draw()
        .map_err(|e| err(&e))?;
    for (g, name) in groups.iter().enumerate() {
        chart
            .draw_series(std::iter::once(Text::new(
                name.clone(),
                (g as f64 + 0.4, -0.04),
                ("sans-serif", 14),
            )))
            .map_err(|e| err(&e))?;
    }
    let k = series.len().max(1) as f64;
    let w = 0.8 / k;
    for (i, (label, (r, g, b), values)) in series.iter().enumerate() {
        let c = RGBColor(*r, *g, *b);
        let bars: Vec<(f64, (f64, f64, f64))> = values
            .iter()
            .enumerate()
            .filter_map(|(group, v)| v.map(|v| (group as f64 + 0.1 + i as f64 * w, v)))
            .filter(|(_, (v, lo, hi))| v.is_finite() && lo.is_finite() && hi.is_finite())
            .collect();
        chart
            .draw_series(bars.iter().map(|&(x, (v, _, _))| {
                Rectangle::new([(x, 0.0), (x + 0.9 * w, v.clamp(0.0, 1.0))], c.filled())
            }))
            .map_err(|e| err(&e))?
            .label(label.as_str())
            .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 14, y + 5)], c.filled()));
        for &(x, (_, lo, hi)) in &bars {
            let m = x + 0.45 * w;
            let cap = 0.2 * w;
            let (lo, hi) = (lo.clamp(0.0, 1.0), hi.clamp(0.0, 1.0));
            for line in [
                vec![(m, lo), (m, hi)],
                vec![(m - cap, lo), (m + cap, lo)],
                vec![(m - cap, hi), (m + cap, hi)],
            ] {
                chart
                    .draw_series(std::iter::once(PathElement::new(
                        line,
                        BLACK.stroke_width(1),
                    )))
                    .map_err(|e| err(&e))?;
            }
        }
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 12))
        .draw()
        .map_err(|e| err(&e))?;
    root.present().map_err(|e| err(&e))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_bar_chart_is_a_png_of_its_size() {
        let d = tempfile::tempdir().unwrap();
        let path = d.path().join("bars.png");
        let groups: Vec<String> = ["pick-place", "pour"].map(String::from).to_vec();
        let series = vec![
            (
                "full PSI".to_string(),
                (40, 90, 255),
                vec![Some((0.8, 0.58, 0.92)), Some((0.65, 0.43, 0.82))],
            ),
            (
                "naive grasp".to_string(),
                (255, 140, 0),
                vec![None, Some((f64::NAN, 0.0, 1.0))],
            ),
        ];
        bar_chart("rates", "success", &groups, &series, &path).unwrap();
        let img = image::open(&path).unwrap();
        assert_eq!((img.width(), img.height()), (640, 520));
    }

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
