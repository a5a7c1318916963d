//! The report's figures, drawn with plotters' SVG backend into strings.
//!
//! Every function is a pure function of its input (no clock, no randomness, no map iteration),
//! so the same results give the same SVG bytes. Text uses the SVG backend's built-in layout
//! estimate (no font files), so the figures render the same on any machine.

mod forest;

use std::error::Error as StdError;

use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::prelude::*;

use crate::results::{ConvergenceCurve, EvalError, ProbabilityTrace, SegmentationTrace};
use planguard_metrics::ErrorCount;

pub use forest::{forest_svg, ForestLayout, ForestMark, ForestRow};

pub use planguard_metrics::DETECTOR_ORDER;

/// Colour-blind-friendly palette (Okabe-Ito), cycled.
const PALETTE: [RGBColor; 8] = [
    RGBColor(0, 114, 178),
    RGBColor(230, 159, 0),
    RGBColor(0, 158, 115),
    RGBColor(204, 121, 167),
    RGBColor(86, 180, 233),
    RGBColor(213, 94, 0),
    RGBColor(240, 228, 66),
    RGBColor(0, 0, 0),
];

fn colour(i: usize) -> RGBColor {
    PALETTE[i % PALETTE.len()]
}

type DrawResult = Result<(), Box<dyn StdError>>;

/// Runs `draw` on a fresh SVG canvas and returns the document, or a [`EvalError::Plot`]
/// naming `figure`.
fn render(
    figure: &str,
    size: (u32, u32),
    draw: impl FnOnce(&DrawingArea<SVGBackend, Shift>) -> DrawResult,
) -> Result<String, EvalError> {
    let mut buf = String::new();
    let result = {
        let root = SVGBackend::with_string(&mut buf, size).into_drawing_area();
        root.fill(&WHITE)
            .map_err(|e| -> Box<dyn StdError> { Box::new(e) })
            .and_then(|_| draw(&root))
            .and_then(|_| {
                root.present()
                    .map_err(|e| -> Box<dyn StdError> { Box::new(e) })
            })
    };
    result.map_err(|e| EvalError::Plot {
        figure: figure.to_string(),
        message: e.to_string(),
    })?;
    Ok(buf)
}

/// Sorts detector names: the paper's four in plan order first, the rest alphabetically.
pub fn ordered_detectors<'a>(names: impl IntoIterator<Item = &'a str>) -> Vec<String> {
    let mut v: Vec<String> = names.into_iter().map(str::to_string).collect();
    v.sort_by_key(|n| {
        (
            DETECTOR_ORDER
                .iter()
                .position(|d| d == n)
                .unwrap_or(DETECTOR_ORDER.len()),
            n.clone(),
        )
    });
    v.dedup();
    v
}

/// Mean, min and max across seeds at each step, for one (detector, demo count) group.
#[derive(Clone, Debug, PartialEq)]
pub struct ConvergenceBand {
    /// The detector.
    pub detector: String,
    /// Demonstrations used.
    pub demos: u32,
    /// Seeds in the group.
    pub seeds: usize,
    /// Mean accuracy per step (steps where at least one seed has a value).
    pub mean: Vec<f64>,
    /// Smallest accuracy per step.
    pub min: Vec<f64>,
    /// Largest accuracy per step.
    pub max: Vec<f64>,
}

/// Groups Figure 3 curves by detector and demo count (detectors in [`DETECTOR_ORDER`], demo
/// counts ascending) and summarises them over seeds.
pub fn convergence_bands(curves: &[ConvergenceCurve]) -> Vec<ConvergenceBand> {
    let detectors = ordered_detectors(curves.iter().map(|c| c.detector.as_str()));
    let mut out = Vec::new();
    for det in detectors {
        let mut demos: Vec<u32> = curves
            .iter()
            .filter(|c| c.detector == det)
            .map(|c| c.demos)
            .collect();
        demos.sort_unstable();
        demos.dedup();
        for d in demos {
            let group: Vec<&ConvergenceCurve> = curves
                .iter()
                .filter(|c| c.detector == det && c.demos == d)
                .collect();
            let steps = group.iter().map(|c| c.accuracy.len()).max().unwrap_or(0);
            let (mut mean, mut min, mut max) = (Vec::new(), Vec::new(), Vec::new());
            for k in 0..steps {
                let vals: Vec<f64> = group
                    .iter()
                    .filter_map(|c| c.accuracy.get(k))
                    .copied()
                    .collect();
                mean.push(vals.iter().sum::<f64>() / vals.len() as f64);
                min.push(vals.iter().copied().fold(f64::INFINITY, f64::min));
                max.push(vals.iter().copied().fold(f64::NEG_INFINITY, f64::max));
            }
            out.push(ConvergenceBand {
                detector: det.clone(),
                demos: d,
                seeds: group.len(),
                mean,
                min,
                max,
            });
        }
    }
    out
}

/// Figure 3: held-out accuracy against fine-tuning step, one panel per detector, one colour per
/// demo count: the mean over seeds as a line and the min-max range over seeds as a band.
pub fn figure3_svg(curves: &[ConvergenceCurve]) -> Result<String, EvalError> {
    let bands = convergence_bands(curves);
    let detectors = ordered_detectors(bands.iter().map(|b| b.detector.as_str()));
    let mut all_demos: Vec<u32> = bands.iter().map(|b| b.demos).collect();
    all_demos.sort_unstable();
    all_demos.dedup();
    let cols = 2usize;
    let rows = detectors.len().div_ceil(cols).max(1);
    let (pw, ph) = (520u32, 340u32);
    render(
        "figure3.svg",
        (pw * cols as u32, ph * rows as u32 + 40),
        |root| {
            let (title, body) = root.split_vertically(40);
            title.draw(&Text::new(
                "Figure 3: fine-tuning convergence (mean over seeds, band = min..max)",
                (20, 12),
                ("sans-serif", 18).into_font(),
            ))?;
            let panels = body.split_evenly((rows, cols));
            for (det, panel) in detectors.iter().zip(panels.iter()) {
                let mine: Vec<&ConvergenceBand> =
                    bands.iter().filter(|b| &b.detector == det).collect();
                let steps = mine.iter().map(|b| b.mean.len()).max().unwrap_or(1);
                let x_max = (steps.saturating_sub(1)).max(1) as f64;
                let mut chart = ChartBuilder::on(panel)
                    .caption(format!("Detector {det}"), ("sans-serif", 16))
                    .margin(10)
                    .x_label_area_size(36)
                    .y_label_area_size(48)
                    .build_cartesian_2d(0f64..x_max, 0f64..1.02f64)?;
                chart
                    .configure_mesh()
                    .x_desc("gradient step")
                    .y_desc("accuracy")
                    .x_label_formatter(&|x| format!("{x:.0}"))
                    .light_line_style(RGBColor(235, 235, 235))
                    .draw()?;
                for b in &mine {
                    let ci = all_demos.iter().position(|d| *d == b.demos).unwrap_or(0);
                    let c = colour(ci);
                    let mut poly: Vec<(f64, f64)> = b
                        .max
                        .iter()
                        .enumerate()
                        .map(|(k, v)| (k as f64, *v))
                        .collect();
                    poly.extend(b.min.iter().enumerate().rev().map(|(k, v)| (k as f64, *v)));
                    chart.draw_series(std::iter::once(Polygon::new(poly, c.mix(0.18))))?;
                    let label = format!(
                        "{} demo{} ({} seed{})",
                        b.demos,
                        if b.demos == 1 { "" } else { "s" },
                        b.seeds,
                        if b.seeds == 1 { "" } else { "s" }
                    );
                    chart
                        .draw_series(LineSeries::new(
                            b.mean.iter().enumerate().map(|(k, v)| (k as f64, *v)),
                            c.stroke_width(2),
                        ))?
                        .label(label)
                        .legend(move |(x, y)| {
                            PathElement::new(vec![(x, y), (x + 18, y)], c.stroke_width(2))
                        });
                }
                chart
                    .configure_series_labels()
                    .position(SeriesLabelPosition::LowerRight)
                    .background_style(WHITE.mix(0.85))
                    .border_style(RGBColor(180, 180, 180))
                    .label_font(("sans-serif", 12))
                    .draw()?;
            }
            Ok(())
        },
    )
}

/// Colour runs of equal labels as rectangles `[start, end)` in frames.
fn runs(labels: &[u32]) -> Vec<(usize, usize, u32)> {
    let mut out = Vec::new();
    let mut start = 0;
    for i in 1..=labels.len() {
        if i == labels.len() || labels[i] != labels[start] {
            out.push((start, i, labels[start]));
            start = i;
        }
    }
    out
}

/// Draws a row of coloured legend squares with labels at pixel `(x, y)` of `area`.
fn legend_row(
    area: &DrawingArea<SVGBackend, Shift>,
    items: &[(String, RGBColor)],
    (mut x, y): (i32, i32),
) -> DrawResult {
    for (name, c) in items {
        area.draw(&Rectangle::new([(x, y), (x + 14, y + 14)], c.filled()))?;
        area.draw(&Text::new(
            name.clone(),
            (x + 20, y + 1),
            ("sans-serif", 13).into_font(),
        ))?;
        x += 40 + 8 * name.len() as i32;
    }
    Ok(())
}

/// A segmented demonstration against its truth: the true labels, the predicted labels and the
/// frames where they differ, as three colour bands over time.
pub fn segmentation_svg(trace: &SegmentationTrace) -> Result<String, EvalError> {
    let n = trace.truth.len();
    let t_end = (n as f64 * trace.frame_dt).max(trace.frame_dt);
    let acc = trace.frame_accuracy().unwrap_or(0.0);
    render("segmentation.svg", (1000, 260), |root| {
        let mut chart = ChartBuilder::on(root)
            .caption(
                format!(
                    "Segmentation of {} ({:.1}% of frames correct)",
                    trace.episode,
                    acc * 100.0
                ),
                ("sans-serif", 16),
            )
            .margin(12)
            .margin_left(90)
            .x_label_area_size(34)
            .y_label_area_size(0)
            .build_cartesian_2d(0f64..t_end, 0f64..3f64)?;
        chart
            .configure_mesh()
            .disable_y_mesh()
            .disable_x_mesh()
            .y_labels(0)
            .x_desc("time (s)")
            .draw()?;
        let dt = trace.frame_dt;
        let band =
            |chart: &mut ChartContext<SVGBackend, Cartesian2d<RangedCoordf64, RangedCoordf64>>,
             labels: &[u32],
             y0: f64|
             -> DrawResult {
                chart.draw_series(runs(labels).into_iter().map(|(a, b, l)| {
                    Rectangle::new(
                        [(a as f64 * dt, y0 + 0.1), (b as f64 * dt, y0 + 0.9)],
                        colour(l as usize).filled(),
                    )
                }))?;
                Ok(())
            };
        band(&mut chart, &trace.truth, 2.0)?;
        band(&mut chart, &trace.predicted, 1.0)?;
        let wrong: Vec<u32> = trace
            .truth
            .iter()
            .zip(&trace.predicted)
            .map(|(a, b)| u32::from(a != b))
            .collect();
        chart.draw_series(
            runs(&wrong)
                .into_iter()
                .filter(|r| r.2 == 1)
                .map(|(a, b, _)| {
                    Rectangle::new(
                        [(a as f64 * dt, 0.1), (b as f64 * dt, 0.9)],
                        RGBColor(200, 30, 30).filled(),
                    )
                }),
        )?;
        for (y, name) in [(2.5, "truth"), (1.5, "predicted"), (0.5, "mismatch")] {
            let (px, py) = chart.backend_coord(&(0.0, y));
            root.draw(&Text::new(
                name,
                (px - 80, py - 7),
                ("sans-serif", 13).into_font(),
            ))?;
        }
        let items: Vec<(String, RGBColor)> = trace
            .labels
            .iter()
            .enumerate()
            .map(|(i, l)| (l.clone(), colour(i)))
            .chain(std::iter::once((
                "mismatch".to_string(),
                RGBColor(200, 30, 30),
            )))
            .collect();
        legend_row(root, &items, (100, 236))
    })
}

/// A detector probability trace: the running action's success probability over time, the
/// decision threshold (dashed), action boundaries (background green where the action truly
/// succeeded, red where it failed) and the supervisor's physical failure time.
pub fn probability_svg(trace: &ProbabilityTrace, figure: &str) -> Result<String, EvalError> {
    let t_end = trace
        .times
        .iter()
        .copied()
        .chain(trace.segments.iter().map(|s| s.end))
        .fold(0.0f64, f64::max)
        .max(1e-3);
    render(figure, (1000, 340), |root| {
        let mut chart = ChartBuilder::on(root)
            .caption(trace.title.clone(), ("sans-serif", 16))
            .margin(12)
            .x_label_area_size(34)
            .y_label_area_size(48)
            .build_cartesian_2d(0f64..t_end, 0f64..1.12f64)?;
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_desc("time (s)")
            .y_desc("P(success)")
            .light_line_style(RGBColor(235, 235, 235))
            .draw()?;
        chart.draw_series(trace.segments.iter().map(|s| {
            let c = if s.truly_succeeded {
                RGBColor(225, 245, 225)
            } else {
                RGBColor(250, 215, 215)
            };
            Rectangle::new([(s.start, 0.0), (s.end, 1.12)], c.filled())
        }))?;
        for s in &trace.segments {
            chart.draw_series(std::iter::once(PathElement::new(
                vec![(s.start, 0.0), (s.start, 1.12)],
                RGBColor(150, 150, 150),
            )))?;
            let verdict = match s.judged_success {
                Some(true) => " - judged ok",
                Some(false) => " - judged FAIL",
                None => "",
            };
            let (px, py) = chart.backend_coord(&(s.start, 1.1));
            root.draw(&Text::new(
                format!("{}{}", s.action, verdict),
                (px + 4, py),
                ("sans-serif", 12).into_font(),
            ))?;
        }
        chart
            .draw_series(DashedLineSeries::new(
                [(0.0, trace.threshold), (t_end, trace.threshold)],
                8,
                5,
                RGBColor(200, 30, 30).stroke_width(1),
            ))?
            .label(format!("threshold {:.2}", trace.threshold))
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], RGBColor(200, 30, 30)));
        let pts: Vec<(f64, f64)> = trace
            .times
            .iter()
            .copied()
            .zip(trace.probability.iter().copied())
            .collect();
        chart
            .draw_series(LineSeries::new(pts.clone(), colour(0).stroke_width(2)))?
            .label("detector P(success)")
            .legend(|(x, y)| {
                PathElement::new(vec![(x, y), (x + 18, y)], colour(0).stroke_width(2))
            });
        if pts.len() <= 200 {
            chart.draw_series(pts.iter().map(|p| Circle::new(*p, 2, colour(0).filled())))?;
        }
        if let Some(tf) = trace.failure_time {
            chart
                .draw_series(std::iter::once(PathElement::new(
                    vec![(tf, 0.0), (tf, 1.12)],
                    RGBColor(120, 0, 0).stroke_width(2),
                )))?
                .label("physical failure (supervisor)")
                .legend(|(x, y)| {
                    PathElement::new(
                        vec![(x, y), (x + 18, y)],
                        RGBColor(120, 0, 0).stroke_width(2),
                    )
                });
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::LowerLeft)
            .background_style(WHITE.mix(0.9))
            .border_style(RGBColor(180, 180, 180))
            .label_font(("sans-serif", 12))
            .draw()?;
        Ok(())
    })
}

/// The label of an [`ErrorCount`] category in the error charts.
pub fn error_category(e: &ErrorCount) -> String {
    match &e.reason {
        Some(r) => format!("missed: {r}"),
        None => "false alarm".to_string(),
    }
}

/// Errors per detector for one experiment: stacked bars, false alarms (FP) and missed failures
/// (FN) by the supervisor's failure reason.
pub fn errors_svg(errors: &[ErrorCount], title: &str, figure: &str) -> Result<String, EvalError> {
    let detectors = ordered_detectors(errors.iter().map(|e| e.detector.as_str()));
    // Categories: false alarms first, then reasons alphabetically.
    let mut cats: Vec<String> = errors.iter().map(error_category).collect();
    cats.sort_by_key(|c| (c != "false alarm", c.clone()));
    cats.dedup();
    let count = |det: &str, cat: &str| -> u64 {
        errors
            .iter()
            .filter(|e| e.detector == det && error_category(e) == cat)
            .map(|e| e.fp + e.fn_)
            .sum()
    };
    let totals: Vec<u64> = detectors
        .iter()
        .map(|d| cats.iter().map(|c| count(d, c)).sum())
        .collect();
    let y_max = totals.iter().copied().max().unwrap_or(0).max(1) as i32;
    let y_top = y_max + (y_max / 4).max(1);
    let n = detectors.len().max(1) as i32;
    render(figure, (900, 360), |root| {
        let mut chart = ChartBuilder::on(root)
            .caption(title, ("sans-serif", 16))
            .margin(12)
            .x_label_area_size(34)
            .y_label_area_size(48)
            // plotters' integer ranges include their end: 0..n-1 gives n segments.
            .build_cartesian_2d((0..n - 1).into_segmented(), 0..y_top)?;
        let det_names = detectors.clone();
        let fmt = move |v: &SegmentValue<i32>| match v {
            SegmentValue::CenterOf(i) => det_names.get(*i as usize).cloned().unwrap_or_default(),
            _ => String::new(),
        };
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_label_formatter(&fmt)
            .x_desc("detector")
            .y_desc("errors")
            .light_line_style(RGBColor(235, 235, 235))
            .draw()?;
        let mut base = vec![0i32; detectors.len()];
        for (ci, cat) in cats.iter().enumerate() {
            let c = if cat == "false alarm" {
                RGBColor(120, 120, 120)
            } else {
                colour(ci)
            };
            let mut bars = Vec::new();
            for (di, det) in detectors.iter().enumerate() {
                let v = count(det, cat) as i32;
                if v == 0 {
                    continue;
                }
                let mut r = Rectangle::new(
                    [
                        (SegmentValue::Exact(di as i32), base[di]),
                        (SegmentValue::Exact(di as i32 + 1), base[di] + v),
                    ],
                    c.filled(),
                );
                r.set_margin(0, 0, 30, 30);
                base[di] += v;
                bars.push(r);
            }
            chart
                .draw_series(bars)?
                .label(cat.clone())
                .legend(move |(x, y)| Rectangle::new([(x, y - 6), (x + 12, y + 6)], c.filled()));
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.9))
            .border_style(RGBColor(180, 180, 180))
            .label_font(("sans-serif", 12))
            .draw()?;
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn curve(det: &str, demos: u32, seed: u64, acc: &[f64]) -> ConvergenceCurve {
        ConvergenceCurve {
            detector: det.into(),
            demos,
            seed,
            accuracy: acc.to_vec(),
        }
    }

    #[test]
    fn bands_summarise_over_seeds_in_paper_order() {
        let curves = vec![
            curve("place", 5, 0, &[0.5, 0.9]),
            curve("move", 5, 0, &[0.4, 0.8]),
            curve("move", 5, 1, &[0.6, 1.0]),
            curve("move", 1, 0, &[0.5]),
        ];
        let b = convergence_bands(&curves);
        let keys: Vec<(String, u32)> = b.iter().map(|b| (b.detector.clone(), b.demos)).collect();
        assert_eq!(
            keys,
            vec![("move".into(), 1), ("move".into(), 5), ("place".into(), 5)]
        );
        assert_eq!(b[1].seeds, 2);
        assert!((b[1].mean[1] - 0.9).abs() < 1e-12);
        assert_eq!(b[1].min, vec![0.4, 0.8]);
        assert_eq!(b[1].max, vec![0.6, 1.0]);
    }

    #[test]
    fn runs_split_at_label_changes() {
        assert_eq!(
            runs(&[0, 0, 1, 1, 1, 0]),
            vec![(0, 2, 0), (2, 5, 1), (5, 6, 0)]
        );
        assert_eq!(runs(&[]), vec![]);
    }

    #[test]
    fn ordered_detectors_put_the_papers_first() {
        assert_eq!(
            ordered_detectors(["zeta", "place", "move", "alpha", "move"]),
            vec!["move", "place", "alpha", "zeta"]
        );
    }

    #[test]
    fn figure3_is_an_svg_with_every_panel() {
        let curves: Vec<ConvergenceCurve> = DETECTOR_ORDER
            .iter()
            .map(|d| curve(d, 5, 0, &[0.5, 0.7, 0.9]))
            .collect();
        let svg = figure3_svg(&curves).unwrap();
        assert!(svg.starts_with("<svg"));
        for d in DETECTOR_ORDER {
            assert!(svg.contains(&format!("Detector {d}")), "{d}");
        }
        assert_eq!(svg, figure3_svg(&curves).unwrap());
    }

    #[test]
    fn error_chart_with_one_detector_and_empty_inputs() {
        let one = vec![ErrorCount {
            experiment: "x".into(),
            detector: "pick".into(),
            reason: Some("missed".into()),
            fp: 0,
            fn_: 2,
        }];
        let svg = errors_svg(&one, "t", "e.svg").unwrap();
        assert!(svg.contains("missed: missed") && svg.contains("pick"));
        assert!(errors_svg(&[], "t", "e.svg").unwrap().starts_with("<svg"));
        assert!(figure3_svg(&[]).unwrap().starts_with("<svg"));
    }

    #[test]
    fn one_frame_segmentation_and_one_sample_trace_draw() {
        let s = SegmentationTrace {
            episode: "e".into(),
            labels: vec!["move".into()],
            truth: vec![0],
            predicted: vec![0],
            frame_dt: 0.1,
        };
        assert!(segmentation_svg(&s).unwrap().contains("100.0% of frames"));
        let p = ProbabilityTrace {
            title: "t".into(),
            failed: false,
            times: vec![0.0],
            probability: vec![0.9],
            threshold: 0.5,
            segments: vec![],
            failure_time: None,
        };
        assert!(probability_svg(&p, "p.svg").unwrap().starts_with("<svg"));
    }
}
