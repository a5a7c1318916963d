//! Dependency-free SVG line plots of trajectories (demo against rollout), one panel per DoF.

use std::fmt::Write as _;
use std::path::Path;

use crate::error::Result;
use crate::trajectory::{write_atomic, Trajectory};

/// One line set in a plot: a trajectory, its legend label and whether it is drawn dashed.
#[derive(Debug, Clone, Copy)]
pub struct PlotSeries<'a> {
    /// Legend label (e.g. the file name).
    pub label: &'a str,
    /// The data.
    pub trajectory: &'a Trajectory,
    /// Dashed lines (e.g. for demos, so rollouts drawn on top stay visible).
    pub dashed: bool,
}

const PALETTE: [&str; 6] = [
    "#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#17becf",
];

fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// Draws the series as an SVG document: one panel per DoF name of the first series (other
/// series contribute to the panels whose names they share), position against time since each
/// series' first sample (so demo fragments cut from later in an episode line up with rollouts).
/// Returns an empty-panel document if `series` is empty.
pub fn plot_svg(series: &[PlotSeries<'_>]) -> String {
    let names: Vec<String> = series
        .first()
        .map(|s| s.trajectory.names().to_vec())
        .unwrap_or_default();
    let (w, ph, left, right, top, gap) = (820.0, 180.0, 70.0, 20.0, 40.0, 40.0);
    let height = top + names.len().max(1) as f64 * (ph + gap);
    let mut s = String::new();
    let _ = writeln!(
        s,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{height}" viewBox="0 0 {w} {height}" font-family="sans-serif" font-size="12">"#
    );
    let _ = writeln!(s, r#"<rect width="100%" height="100%" fill="white"/>"#);
    // Legend.
    let mut lx = left;
    for (k, ser) in series.iter().enumerate() {
        let col = PALETTE[k % PALETTE.len()];
        let dash = if ser.dashed {
            r#" stroke-dasharray="6,4""#
        } else {
            ""
        };
        let _ = writeln!(
            s,
            r#"<line x1="{lx}" y1="20" x2="{}" y2="20" stroke="{col}" stroke-width="2"{dash}/><text x="{}" y="24">{}</text>"#,
            lx + 24.0,
            lx + 30.0,
            escape(ser.label)
        );
        lx += 40.0 + 7.0 * ser.label.chars().count() as f64;
    }
    let t_min = 0.0;
    let t_max = series
        .iter()
        .map(|x| x.trajectory.duration())
        .fold(0.0, f64::max);
    let t_span = if t_max > t_min { t_max - t_min } else { 1.0 };
    let pw = w - left - right;
    for (p, name) in names.iter().enumerate() {
        let y_top = top + p as f64 * (ph + gap);
        let cols: Vec<(usize, &PlotSeries)> = series
            .iter()
            .filter_map(|ser| ser.trajectory.index_of(name).ok().map(|d| (d, ser)))
            .collect();
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for (d, ser) in &cols {
            for row in ser.trajectory.samples() {
                lo = lo.min(row[*d]);
                hi = hi.max(row[*d]);
            }
        }
        if hi - lo < 1e-12 {
            lo -= 0.5;
            hi += 0.5;
        }
        let pad = 0.05 * (hi - lo);
        let (lo, hi) = (lo - pad, hi + pad);
        let _ = writeln!(
            s,
            r##"<rect x="{left}" y="{y_top}" width="{pw}" height="{ph}" fill="none" stroke="#888"/><text x="{}" y="{}" font-weight="bold">{}</text>"##,
            left + 6.0,
            y_top + 14.0,
            escape(name)
        );
        for (v, yy) in [(hi, y_top), (lo, y_top + ph)] {
            let _ = writeln!(
                s,
                r#"<text x="{}" y="{}" text-anchor="end">{:.3}</text>"#,
                left - 4.0,
                yy + 4.0,
                v
            );
        }
        let _ = writeln!(
            s,
            r#"<text x="{left}" y="{}" >t = {t_min:.2} s</text><text x="{}" y="{}" text-anchor="end">t = {t_max:.2} s</text>"#,
            y_top + ph + 14.0,
            left + pw,
            y_top + ph + 14.0
        );
        for (k, ser) in series.iter().enumerate() {
            let Ok(d) = ser.trajectory.index_of(name) else {
                continue;
            };
            let col = PALETTE[k % PALETTE.len()];
            let dash = if ser.dashed {
                r#" stroke-dasharray="6,4""#
            } else {
                ""
            };
            let mut pts = String::new();
            let t0 = ser.trajectory.times()[0];
            for (t, row) in ser.trajectory.times().iter().zip(ser.trajectory.samples()) {
                let px = left + (t - t0 - t_min) / t_span * pw;
                let py = y_top + (hi - row[d]) / (hi - lo) * ph;
                let _ = write!(pts, "{px:.2},{py:.2} ");
            }
            let _ = writeln!(
                s,
                r#"<polyline fill="none" stroke="{col}" stroke-width="1.5"{dash} points="{}"/>"#,
                pts.trim_end()
            );
        }
    }
    s.push_str("</svg>\n");
    s
}

/// Writes [`plot_svg`]'s document to `path` atomically.
pub fn write_plot_svg(path: impl AsRef<Path>, series: &[PlotSeries<'_>]) -> Result<()> {
    write_atomic(path.as_ref(), plot_svg(series).as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plot_has_one_panel_and_line_per_series_and_dof() {
        let a = Trajectory::new(
            vec!["x".into(), "y".into()],
            vec![0.0, 1.0],
            vec![vec![0.0, 1.0], vec![1.0, 0.0]],
        )
        .unwrap();
        let b =
            Trajectory::new(vec!["x".into()], vec![0.0, 2.0], vec![vec![0.5], vec![2.0]]).unwrap();
        let svg = plot_svg(&[
            PlotSeries {
                label: "demo <1>",
                trajectory: &a,
                dashed: true,
            },
            PlotSeries {
                label: "rollout",
                trajectory: &b,
                dashed: false,
            },
        ]);
        assert_eq!(svg.matches("<polyline").count(), 3);
        assert!(svg.contains("demo &lt;1&gt;"));
        assert!(svg.starts_with("<svg") && svg.ends_with("</svg>\n"));
    }
}
