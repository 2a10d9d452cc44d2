//! SVG pictures of Level 1 (plotters): one axis over time like the paper's
//! Figure 2, and a fleet in the plane like its Figure 3. Writes files; the
//! hierarchy never calls this. Depends on plotters and [`crate::hierarchy`].

use std::path::Path;

use plotters::coord::Shift;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;

use crate::exit::{self, Coded};
use crate::hierarchy::spline::Spline;

#[derive(Debug, thiserror::Error)]
#[error("cannot draw {path}: {reason}")]
pub struct PlotError {
    pub path: String,
    pub reason: String,
}

impl Coded for PlotError {
    fn exit_code(&self) -> u8 {
        exit::FAILURE
    }
}

fn err<E: std::fmt::Display>(path: &Path) -> impl Fn(E) -> PlotError + '_ {
    move |e| PlotError {
        path: path.display().to_string(),
        reason: e.to_string(),
    }
}

const PALETTE: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(23, 190, 207),
];

fn dense(spline: &Spline, per_step: usize) -> Vec<f64> {
    let (t0, t1) = (spline.start_time(), spline.end_time());
    let n = (((t1 - t0) * per_step as f64).ceil() as usize).max(1);
    (0..=n)
        .map(|i| t0 + (t1 - t0) * i as f64 / n as f64)
        .collect()
}

type Chart<'a, 'b> = ChartContext<'a, SVGBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// A chart over time (steps, 0..`t_end` with a margin) with its mesh drawn.
fn time_chart<'a, 'b>(
    area: &'a DrawingArea<SVGBackend<'b>, Shift>,
    caption: &str,
    t_end: f64,
    y: std::ops::Range<f64>,
    path: &Path,
) -> Result<Chart<'a, 'b>, PlotError> {
    let e = err(path);
    let mut chart = ChartBuilder::on(area)
        .caption(caption, ("sans-serif", 18))
        .margin(10)
        .x_label_area_size(30)
        .y_label_area_size(40)
        .build_cartesian_2d(-0.1..t_end + 0.1, y)
        .map_err(&e)?;
    chart
        .configure_mesh()
        .x_desc("t (steps)")
        .draw()
        .map_err(&e)?;
    Ok(chart)
}

/// x(t) with the waypoints and their cell bounds ±(1/2 − ε), and ẋ(t).
pub fn spline_1d_svg(
    path: &Path,
    spline: &Spline,
    waypoints: &[f64],
    epsilon: f64,
) -> Result<(), PlotError> {
    let e = err(path);
    let root = SVGBackend::new(path, (900, 700)).into_drawing_area();
    root.fill(&WHITE).map_err(&e)?;
    let (top, bottom) = root.split_vertically(400);
    let ts = dense(spline, 100);
    let xs: Vec<(f64, f64)> = ts.iter().map(|&t| (t, spline.position(t)[0])).collect();
    let vs: Vec<(f64, f64)> = ts.iter().map(|&t| (t, spline.velocity(t)[0])).collect();
    let r = 0.5 - epsilon;
    let t_end = spline.end_time().max(1.0);
    let lo = waypoints.iter().copied().fold(f64::INFINITY, f64::min) - 0.6;
    let hi = waypoints.iter().copied().fold(f64::NEG_INFINITY, f64::max) + 0.6;
    let mut chart = time_chart(&top, "position x(t), cells", t_end, lo..hi, path)?;
    chart
        .draw_series(
            waypoints
                .iter()
                .enumerate()
                .map(|(k, &w)| PathElement::new(vec![(k as f64, w - r), (k as f64, w + r)], BLACK)),
        )
        .map_err(&e)?;
    chart
        .draw_series(
            waypoints
                .iter()
                .enumerate()
                .map(|(k, &w)| Circle::new((k as f64, w), 4, RED.filled())),
        )
        .map_err(&e)?;
    chart
        .draw_series(LineSeries::new(xs, PALETTE[0].stroke_width(2)))
        .map_err(&e)?;
    let vmax = vs.iter().map(|p| p.1).fold(0.0, f64::max) + 0.2;
    let vmin = vs.iter().map(|p| p.1).fold(0.0, f64::min) - 0.2;
    let mut chart = time_chart(
        &bottom,
        "velocity dx/dt, cells/step",
        t_end,
        vmin..vmax,
        path,
    )?;
    chart
        .draw_series(LineSeries::new(vs, PALETTE[1].stroke_width(2)))
        .map_err(&e)?;
    root.present().map_err(&e)?;
    Ok(())
}

/// The grid, the terminal cell, each vehicle's cells, spline and knot points.
pub fn fleet_svg(
    path: &Path,
    waypoints: &[Vec<[f64; 2]>],
    splines: &[&Spline],
) -> Result<(), PlotError> {
    let e = err(path);
    let reach = waypoints
        .iter()
        .flatten()
        .map(|c| c[0].abs().max(c[1].abs()))
        .fold(1.0, f64::max)
        + 1.0;
    let root = SVGBackend::new(path, (800, 800)).into_drawing_area();
    root.fill(&WHITE).map_err(&e)?;
    let mut chart = ChartBuilder::on(&root)
        .caption("Level 1 plan (cells)", ("sans-serif", 20))
        .margin(10)
        .x_label_area_size(30)
        .y_label_area_size(40)
        .build_cartesian_2d(-reach..reach, -reach..reach)
        .map_err(&e)?;
    chart
        .configure_mesh()
        .x_labels(((2.0 * reach) as usize).max(2))
        .y_labels(((2.0 * reach) as usize).max(2))
        .disable_mesh()
        .draw()
        .map_err(&e)?;
    let n = reach.ceil() as i32;
    let grey = RGBColor(210, 210, 210);
    for i in -n..=n {
        let b = f64::from(i) + 0.5;
        chart
            .draw_series([
                PathElement::new(vec![(b, -reach), (b, reach)], grey),
                PathElement::new(vec![(-reach, b), (reach, b)], grey),
            ])
            .map_err(&e)?;
    }
    chart
        .draw_series([Rectangle::new(
            [(-0.5, -0.5), (0.5, 0.5)],
            RGBColor(120, 120, 120).mix(0.4).filled(),
        )])
        .map_err(&e)?;
    for (v, (w, s)) in waypoints.iter().zip(splines).enumerate() {
        let colour = PALETTE[v % PALETTE.len()];
        chart
            .draw_series(w.iter().map(|c| {
                Rectangle::new(
                    [(c[0] - 0.45, c[1] - 0.45), (c[0] + 0.45, c[1] + 0.45)],
                    colour.mix(0.12).filled(),
                )
            }))
            .map_err(&e)?;
        let line: Vec<(f64, f64)> = dense(s, 50)
            .into_iter()
            .map(|t| {
                let p = s.position(t);
                (p[0], p[1])
            })
            .collect();
        chart
            .draw_series(LineSeries::new(line, colour.stroke_width(2)))
            .map_err(&e)?;
        chart
            .draw_series((0..w.len()).map(|k| {
                let p = s.position(k as f64);
                Circle::new((p[0], p[1]), 3, colour.filled())
            }))
            .map_err(&e)?;
    }
    root.present().map_err(&e)?;
    Ok(())
}
