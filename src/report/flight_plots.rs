//! Plots of a flown plan (plotters, SVG): the fleet in the plane — grid,
//! terminal, planned splines dashed against flown tracks solid in the same
//! colour, sysid labels at the start points, a legend — and per vehicle
//! each axis against time (the paper's Figure 2 with the flight on it):
//! planned spline, the knot discs' bounds ±(1/2 − ε) around the waypoints,
//! the waypoints, the flown track.

use std::path::Path;

use plotters::prelude::*;

use crate::hierarchy::flight::Track;
use crate::hierarchy::spline::Spline;
use crate::plot::PlotError;

/// One planned and flown vehicle.
pub struct FlownVehicle<'a> {
    pub sysid: u32,
    /// Cell centres at steps 0..p.
    pub waypoints: &'a [[f64; 2]],
    pub spline: &'a Spline,
    pub track: Option<&'a Track>,
}

fn colour(sysid: u32) -> RGBColor {
    // The live page's hues (golden angle), so the pictures match it.
    let h = (f64::from(sysid) * 137.508) % 360.0;
    let (s, l) = (0.70, 0.42);
    let c = (1.0 - (2.0 * l - 1.0f64).abs()) * s;
    let x = c * (1.0 - ((h / 60.0) % 2.0 - 1.0).abs());
    let m = l - c / 2.0;
    let (r, g, b) = match (h / 60.0) as u32 {
        0 => (c, x, 0.0),
        1 => (x, c, 0.0),
        2 => (0.0, c, x),
        3 => (0.0, x, c),
        4 => (x, 0.0, c),
        _ => (c, 0.0, x),
    };
    let to = |v: f64| ((v + m) * 255.0).round().clamp(0.0, 255.0) as u8;
    RGBColor(to(r), to(g), to(b))
}

fn spline_points(s: &Spline, n: usize) -> Vec<(f64, f64, f64)> {
    let (t0, t1) = (s.start_time(), s.end_time());
    (0..=n)
        .map(|k| {
            let t = t0 + (t1 - t0) * k as f64 / n as f64;
            let p = s.position(t);
            (t, p[0], p[1])
        })
        .collect()
}

fn plot_err(path: &Path) -> impl Fn(&dyn std::fmt::Display) -> PlotError + '_ {
    move |e| PlotError {
        path: path.display().to_string(),
        reason: e.to_string(),
    }
}

/// The fleet in the plane, cells.
pub fn fleet_svg(path: &Path, vehicles: &[FlownVehicle<'_>]) -> Result<(), PlotError> {
    let e = plot_err(path);
    let reach = vehicles
        .iter()
        .flat_map(|v| v.waypoints.iter())
        .map(|c| c[0].abs().max(c[1].abs()))
        .fold(1.0, f64::max)
        + 1.0;
    let root = SVGBackend::new(path, (900, 900)).into_drawing_area();
    root.fill(&WHITE).map_err(|x| e(&x))?;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            "planned (dashed) and flown (solid), cells",
            ("sans-serif", 20),
        )
        .margin(10)
        .x_label_area_size(30)
        .y_label_area_size(40)
        .build_cartesian_2d(-reach..reach, -reach..reach)
        .map_err(|x| e(&x))?;
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc("east (cells)")
        .y_desc("north (cells)")
        .draw()
        .map_err(|x| e(&x))?;
    let n = reach.ceil() as i32;
    let grey = RGBColor(215, 215, 215);
    for i in -n..n {
        let b = f64::from(i) + 0.5;
        chart
            .draw_series([
                PathElement::new(vec![(b, -reach), (b, reach)], grey),
                PathElement::new(vec![(-reach, b), (reach, b)], grey),
            ])
            .map_err(|x| e(&x))?;
    }
    chart
        .draw_series([Rectangle::new(
            [(-0.5, -0.5), (0.5, 0.5)],
            RGBColor(200, 230, 201).filled(),
        )])
        .map_err(|x| e(&x))?
        .label("terminal cell")
        .legend(|(x, y)| {
            Rectangle::new(
                [(x, y - 5), (x + 16, y + 5)],
                RGBColor(200, 230, 201).filled(),
            )
        });
    let dark = RGBColor(80, 80, 80);
    chart
        .draw_series(std::iter::empty::<PathElement<(f64, f64)>>())
        .map_err(|x| e(&x))?
        .label("planned spline (dashed)")
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 6, y)], dark.stroke_width(2)));
    chart
        .draw_series(std::iter::empty::<PathElement<(f64, f64)>>())
        .map_err(|x| e(&x))?
        .label("flown track (solid)")
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], dark.stroke_width(3)));
    for v in vehicles {
        let c = colour(v.sysid);
        let planned: Vec<(f64, f64)> = spline_points(v.spline, 300)
            .into_iter()
            .map(|p| (p.1, p.2))
            .collect();
        // Flown first and translucent, the plan dashed on top: where they
        // coincide both stay visible.
        if let Some(t) = v.track {
            let flown: Vec<(f64, f64)> = t
                .points
                .iter()
                .map(|p| (p.pos_cells[0], p.pos_cells[1]))
                .collect();
            chart
                .draw_series([PathElement::new(flown, c.mix(0.5).stroke_width(4))])
                .map_err(|x| e(&x))?;
        }
        chart
            .draw_series(DashedLineSeries::new(planned, 6, 4, c.stroke_width(1)))
            .map_err(|x| e(&x))?;
        if let Some(s) = v.waypoints.first() {
            chart
                .draw_series([
                    Circle::new((s[0], s[1]), 4, c.filled()).into_dyn(),
                    Text::new(
                        v.sysid.to_string(),
                        (s[0] + 0.12, s[1] + 0.3),
                        ("sans-serif", 14).into_font().color(&c),
                    )
                    .into_dyn(),
                ])
                .map_err(|x| e(&x))?;
        }
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .position(SeriesLabelPosition::UpperLeft)
        .draw()
        .map_err(|x| e(&x))?;
    root.present().map_err(|x| e(&x))?;
    Ok(())
}

/// One vehicle: x(t) and y(t), planned and flown, with the waypoints and
/// the bounds ±(1/2 − ε) around them at each knot.
pub fn vehicle_svg(path: &Path, v: &FlownVehicle<'_>, epsilon: f64) -> Result<(), PlotError> {
    let e = plot_err(path);
    let root = SVGBackend::new(path, (900, 700)).into_drawing_area();
    root.fill(&WHITE).map_err(|x| e(&x))?;
    let areas = root.split_evenly((2, 1));
    let planned = spline_points(v.spline, 400);
    let r = 0.5 - epsilon;
    let t_lo = v.spline.start_time().min(0.0) - 0.1;
    let t_hi = v.spline.end_time().max(1.0) + 0.3;
    let c = colour(v.sysid);
    for (axis, area) in areas.iter().enumerate() {
        let name = ["x (east)", "y (north)"][axis];
        let pick = |p: &(f64, f64, f64)| if axis == 0 { p.1 } else { p.2 };
        let mut lo = v
            .waypoints
            .iter()
            .map(|w| w[axis])
            .fold(f64::INFINITY, f64::min)
            .min(0.0);
        let mut hi = v
            .waypoints
            .iter()
            .map(|w| w[axis])
            .fold(f64::NEG_INFINITY, f64::max)
            .max(0.0);
        for p in &planned {
            lo = lo.min(pick(p));
            hi = hi.max(pick(p));
        }
        let flown: Vec<(f64, f64)> = v
            .track
            .map(|t| {
                t.points
                    .iter()
                    .filter(|p| p.t_steps >= t_lo && p.t_steps <= t_hi)
                    .map(|p| (p.t_steps, p.pos_cells[axis]))
                    .collect()
            })
            .unwrap_or_default();
        for p in &flown {
            lo = lo.min(p.1);
            hi = hi.max(p.1);
        }
        let mut chart = ChartBuilder::on(area)
            .caption(
                format!("vehicle {}: {name}(t), cells", v.sysid),
                ("sans-serif", 18),
            )
            .margin(10)
            .x_label_area_size(30)
            .y_label_area_size(40)
            .build_cartesian_2d(t_lo..t_hi, (lo - 0.6)..(hi + 0.6))
            .map_err(|x| e(&x))?;
        chart
            .configure_mesh()
            .x_desc("t (steps)")
            .draw()
            .map_err(|x| e(&x))?;
        chart
            .draw_series(v.waypoints.iter().enumerate().map(|(k, w)| {
                PathElement::new(
                    vec![(k as f64, w[axis] - r), (k as f64, w[axis] + r)],
                    BLACK.stroke_width(2),
                )
            }))
            .map_err(|x| e(&x))?
            .label("knot bounds ±(1/2 − ε)")
            .legend(|(x, y)| PathElement::new(vec![(x + 8, y - 6), (x + 8, y + 6)], BLACK));
        chart
            .draw_series(
                v.waypoints
                    .iter()
                    .enumerate()
                    .map(|(k, w)| Circle::new((k as f64, w[axis]), 4, RED.filled())),
            )
            .map_err(|x| e(&x))?
            .label("waypoints (cell centres)")
            .legend(|(x, y)| Circle::new((x + 8, y), 4, RED.filled()));
        chart
            .draw_series(DashedLineSeries::new(
                planned.iter().map(|p| (p.0, pick(p))),
                6,
                4,
                c.stroke_width(2),
            ))
            .map_err(|x| e(&x))?
            .label("planned spline")
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 6, y)], c.stroke_width(2)));
        if !flown.is_empty() {
            chart
                .draw_series([PathElement::new(flown, c.stroke_width(3))])
                .map_err(|x| e(&x))?
                .label("flown")
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 16, y)], c.stroke_width(3))
                });
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .position(SeriesLabelPosition::UpperRight)
            .draw()
            .map_err(|x| e(&x))?;
    }
    root.present().map_err(|x| e(&x))?;
    Ok(())
}

/// `fleet.svg` and `vehicle-<sysid>.svg` for every vehicle into `dir`;
/// returns the files written.
pub fn write_plots(
    dir: &Path,
    vehicles: &[FlownVehicle<'_>],
    epsilon: f64,
) -> Result<Vec<std::path::PathBuf>, PlotError> {
    std::fs::create_dir_all(dir).map_err(|x| plot_err(dir)(&x))?;
    let mut out = vec![dir.join("fleet.svg")];
    fleet_svg(&out[0], vehicles)?;
    for v in vehicles {
        let p = dir.join(format!("vehicle-{}.svg", v.sysid));
        vehicle_svg(&p, v, epsilon)?;
        out.push(p);
    }
    Ok(out)
}

/// The vehicles of a run: plan order, with the monitor's tracks.
pub fn of_run<'a>(
    plan: &crate::hierarchy::discrete::DiscretePlan,
    problems: &'a [crate::hierarchy::spline::Problem],
    fleet: &'a crate::hierarchy::spline::FleetPlan,
    flight: Option<&'a crate::bridge::monitor::FlightResult>,
) -> Vec<FlownVehicle<'a>> {
    plan.paths
        .iter()
        .zip(problems)
        .zip(&fleet.solutions)
        .map(|((path, pr), sol)| FlownVehicle {
            sysid: path.sysid,
            waypoints: &pr.waypoints,
            spline: &sol.spline,
            track: flight.and_then(|f| {
                f.vehicles
                    .iter()
                    .find(|v| u32::from(v.sysid) == path.sysid)
                    .map(|v| &v.track)
            }),
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::hierarchy::flight::TrackPoint;
    use crate::hierarchy::spline::Piece;

    #[test]
    fn plots_hold_the_plan_the_flight_and_the_legend() {
        // Two cells west of the terminal along x: (2, 0) -> (1, 0) -> (0, 0).
        let spline = Spline {
            pieces: vec![
                Piece {
                    t0: 0.0,
                    t1: 1.0,
                    p0: [2.0, 0.0],
                    v0: [0.0, 0.0],
                    p1: [1.0, 0.0],
                    v1: [-1.0, 0.0],
                },
                Piece {
                    t0: 1.0,
                    t1: 2.0,
                    p0: [1.0, 0.0],
                    v0: [-1.0, 0.0],
                    p1: [0.0, 0.0],
                    v1: [0.0, 0.0],
                },
            ],
        };
        let track = Track {
            sysid: 7,
            points: (0..=20)
                .map(|k| TrackPoint {
                    t_steps: f64::from(k) * 0.1,
                    pos_cells: [2.0 - f64::from(k) * 0.1, 0.05],
                })
                .collect(),
        };
        let waypoints = [[2.0, 0.0], [1.0, 0.0], [0.0, 0.0]];
        let v = FlownVehicle {
            sysid: 7,
            waypoints: &waypoints,
            spline: &spline,
            track: Some(&track),
        };
        let dir = std::env::temp_dir().join(format!("mavdock-plots-{}", std::process::id()));
        let files = write_plots(&dir, &[v], 0.1).unwrap();
        let names: Vec<String> = files
            .iter()
            .map(|f| f.file_name().unwrap().to_string_lossy().into_owned())
            .collect();
        assert_eq!(names, ["fleet.svg", "vehicle-7.svg"]);
        let fleet = std::fs::read_to_string(&files[0]).unwrap();
        let one = std::fs::read_to_string(&files[1]).unwrap();
        let _ = std::fs::remove_dir_all(&dir);
        let RGBColor(r, g, b) = colour(7);
        let c = format!("#{r:02X}{g:02X}{b:02X}");
        let texts = |svg: &str| -> Vec<String> {
            svg.split("<text")
                .skip(1)
                .filter_map(|t| {
                    let body = &t[t.find('>')? + 1..];
                    Some(body[..body.find("</text>")?].trim().to_string())
                })
                .collect()
        };
        let labels = texts(&fleet);
        for text in [
            "planned spline (dashed)",
            "flown track (solid)",
            "terminal cell",
            "7",
        ] {
            assert!(
                labels.iter().any(|l| l == text),
                "fleet plot lacks {text}: {labels:?}"
            );
        }
        assert!(fleet.contains(&c), "the vehicle's colour {c}");
        for text in [
            "vehicle 7: x (east)(t), cells",
            "vehicle 7: y (north)(t), cells",
            "knot bounds",
            "waypoints (cell centres)",
            "flown",
        ] {
            assert!(one.contains(text), "time plot lacks {text}");
        }
    }

    #[test]
    fn colours_match_the_page_hues() {
        // hsl(137.5, 70%, 42%) for sysid 1, as the page draws it.
        assert_eq!(colour(1), RGBColor(32, 182, 76));
        assert_ne!(colour(1), colour(2));
    }
}
