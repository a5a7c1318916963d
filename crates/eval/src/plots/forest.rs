//! The summary chart: a forest plot of each row's accuracy with its 95% interval beside the
//! paper's printed accuracy, one chart per table, so a reader sees at a glance which rows
//! match, beat or miss the paper before reading any table.

use plotters::prelude::*;

use crate::results::EvalError;

/// One row of a forest plot, as the report's data gives it.
#[derive(Clone, Debug, PartialEq)]
pub struct ForestRow {
    /// The row's label on the y axis (e.g. `Ours (5) · SeR`).
    pub label: String,
    /// Our accuracy, 0..1.
    pub accuracy: f64,
    /// Our 95% interval (low, high), 0..1.
    pub interval: (f64, f64),
    /// The paper's printed accuracy for the same row, 0..1, when the paper has one.
    pub paper: Option<f64>,
    /// True for rows measured on held-out scenes (drawn in their own colour and labelled).
    pub heldout: bool,
}

/// Where one row is drawn, in pixels of the SVG: the data a test can check without parsing
/// the SVG.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ForestMark {
    /// Vertical centre of the row.
    pub y: i32,
    /// Our point.
    pub point_x: i32,
    /// The whisker's left and right ends (the interval).
    pub whisker: (i32, i32),
    /// The paper's marker, when the paper has a value.
    pub paper_x: Option<i32>,
}

/// Pixel layout of a forest plot: the accuracy axis from `x_min` (at `left`) to 1.0 (at
/// `right`), one `ROW`-pixel band per row below the title.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ForestLayout {
    /// Lowest accuracy shown (a multiple of 0.1 at or below every value drawn).
    pub x_min: f64,
    /// Pixel column of `x_min`.
    pub left: i32,
    /// Pixel column of accuracy 1.0.
    pub right: i32,
    /// Pixel row of the first row's band top.
    pub top: i32,
}

const WIDTH: u32 = 1080;
const ROW: i32 = 21;
const TOP: i32 = 56;
const BOTTOM: i32 = 44;
const LEFT: i32 = 330;
const RIGHT: i32 = WIDTH as i32 - 30;
const OURS: RGBColor = RGBColor(0, 114, 178);
const HELDOUT: RGBColor = RGBColor(0, 158, 115);
const PAPER: RGBColor = RGBColor(213, 94, 0);

impl ForestLayout {
    /// The layout for `rows`: the axis starts at the largest multiple of 0.1 below every
    /// interval end and paper value (at most 0.9, so the axis always spans some width).
    pub fn for_rows(rows: &[ForestRow]) -> Self {
        let low = rows
            .iter()
            .flat_map(|r| [r.interval.0, r.accuracy].into_iter().chain(r.paper))
            .fold(1.0_f64, f64::min)
            .clamp(0.0, 1.0);
        let x_min = ((low * 10.0 - 1e-9).floor() / 10.0).clamp(0.0, 0.9);
        ForestLayout {
            x_min,
            left: LEFT,
            right: RIGHT,
            top: TOP,
        }
    }

    /// Pixel column of accuracy `a` (clamped to the axis).
    pub fn x(&self, a: f64) -> i32 {
        let f = ((a - self.x_min) / (1.0 - self.x_min)).clamp(0.0, 1.0);
        self.left + (f * f64::from(self.right - self.left)).round() as i32
    }

    /// Where row `i` is drawn.
    pub fn mark(&self, i: usize, row: &ForestRow) -> ForestMark {
        ForestMark {
            y: self.top + i as i32 * ROW + ROW / 2,
            point_x: self.x(row.accuracy),
            whisker: (self.x(row.interval.0), self.x(row.interval.1)),
            paper_x: row.paper.map(|p| self.x(p)),
        }
    }

    /// The SVG's height for `n` rows.
    pub fn height(&self, n: usize) -> u32 {
        (self.top + n.max(1) as i32 * ROW + BOTTOM) as u32
    }
}

type Area<'a> = DrawingArea<SVGBackend<'a>, plotters::coord::Shift>;
type Drawn = Result<(), Box<dyn std::error::Error>>;

/// Draws the forest plot of `rows` under `title`; `figure` names it in errors.
pub fn forest_svg(rows: &[ForestRow], title: &str, figure: &str) -> Result<String, EvalError> {
    let layout = ForestLayout::for_rows(rows);
    let height = layout.height(rows.len());
    super::render(figure, (WIDTH, height), |root| {
        root.draw(&Text::new(
            title.to_string(),
            (16, 12),
            ("sans-serif", 20).into_font(),
        ))?;
        legend(root, rows.iter().any(|r| r.heldout))?;
        axis(root, &layout, rows.len())?;
        for (i, row) in rows.iter().enumerate() {
            draw_row(root, &layout, i, row)?;
        }
        Ok(())
    })
}

/// The accuracy grid (every 0.1, labelled in percent) and its caption.
fn axis(root: &Area, l: &ForestLayout, n: usize) -> Drawn {
    let bottom = l.top + n.max(1) as i32 * ROW;
    let grid = RGBColor(225, 225, 225);
    let steps = ((1.0 - l.x_min) * 10.0).round() as i32;
    for k in 0..=steps {
        let a = l.x_min + f64::from(k) / 10.0;
        let x = l.x(a);
        root.draw(&PathElement::new(vec![(x, l.top), (x, bottom)], grid))?;
        root.draw(&Text::new(
            format!("{:.0}%", a * 100.0),
            (x - 12, bottom + 6),
            ("sans-serif", 15).into_font(),
        ))?;
    }
    root.draw(&PathElement::new(
        vec![(l.left, bottom), (l.right, bottom)],
        BLACK,
    ))?;
    root.draw(&Text::new(
        "accuracy",
        ((l.left + l.right) / 2 - 26, bottom + 24),
        ("sans-serif", 15).into_font(),
    ))?;
    Ok(())
}

/// Ours, the paper, and (when any row is one) the held-out scenes.
fn legend(root: &Area, heldout: bool) -> Drawn {
    let y = 38;
    let font = ("sans-serif", 15).into_font();
    let mut x = LEFT;
    root.draw(&PathElement::new(
        vec![(x, y), (x + 24, y)],
        OURS.stroke_width(2),
    ))?;
    root.draw(&Circle::new((x + 12, y), 4, OURS.filled()))?;
    root.draw(&Text::new(
        "ours, 95% interval",
        (x + 30, y - 6),
        font.clone(),
    ))?;
    x += 170;
    root.draw(&diamond((x + 6, y), PAPER))?;
    root.draw(&Text::new("the paper", (x + 18, y - 6), font.clone()))?;
    if heldout {
        x += 100;
        root.draw(&Circle::new((x + 6, y), 4, HELDOUT.filled()))?;
        root.draw(&Text::new("held-out scene (ours)", (x + 16, y - 6), font))?;
    }
    Ok(())
}

fn diamond(c: (i32, i32), colour: RGBColor) -> Polygon<(i32, i32)> {
    let (x, y) = c;
    Polygon::new(
        vec![(x, y - 6), (x + 6, y), (x, y + 6), (x - 6, y)],
        colour.filled(),
    )
}

fn draw_row(root: &Area, l: &ForestLayout, i: usize, row: &ForestRow) -> Drawn {
    let m = l.mark(i, row);
    if i % 2 == 1 {
        root.draw(&Rectangle::new(
            [(8, m.y - ROW / 2), (l.right, m.y + ROW / 2)],
            RGBColor(246, 246, 246).filled(),
        ))?;
    }
    let colour = if row.heldout { HELDOUT } else { OURS };
    root.draw(&Text::new(
        row.label.clone(),
        (12, m.y - 7),
        ("sans-serif", 15).into_font().color(&BLACK),
    ))?;
    root.draw(&PathElement::new(
        vec![(m.whisker.0, m.y), (m.whisker.1, m.y)],
        colour.stroke_width(2),
    ))?;
    for x in [m.whisker.0, m.whisker.1] {
        root.draw(&PathElement::new(
            vec![(x, m.y - 4), (x, m.y + 4)],
            colour.stroke_width(2),
        ))?;
    }
    if let Some(px) = m.paper_x {
        root.draw(&diamond((px, m.y), PAPER))?;
    }
    root.draw(&Circle::new((m.point_x, m.y), 4, colour.filled()))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(acc: f64, lo: f64, hi: f64, paper: Option<f64>) -> ForestRow {
        ForestRow {
            label: format!("row {acc}"),
            accuracy: acc,
            interval: (lo, hi),
            paper,
            heldout: false,
        }
    }

    #[test]
    fn axis_starts_at_the_tenth_below_every_value() {
        let rows = [row(0.9, 0.85, 0.95, Some(0.62)), row(0.8, 0.7, 0.88, None)];
        let l = ForestLayout::for_rows(&rows);
        assert!((l.x_min - 0.6).abs() < 1e-12, "{}", l.x_min);
        assert_eq!(l.x(0.6), l.left);
        assert_eq!(l.x(1.0), l.right);
        assert_eq!(l.x(0.8), (l.left + l.right) / 2);
        // All at 100%: the axis still spans 90..100%.
        let l = ForestLayout::for_rows(&[row(1.0, 1.0, 1.0, Some(1.0))]);
        assert!((l.x_min - 0.9).abs() < 1e-12);
        assert_eq!(
            ForestLayout::for_rows(&[row(0.0, 0.0, 0.1, None)]).x_min,
            0.0
        );
    }

    #[test]
    fn each_row_is_drawn_at_its_values() {
        let rows = [
            row(0.9, 0.85, 0.95, Some(0.75)),
            row(0.8, 0.7, 0.88, None),
            row(0.5, 0.4, 0.6, Some(0.9)),
        ];
        let l = ForestLayout::for_rows(&rows);
        let marks: Vec<ForestMark> = rows.iter().enumerate().map(|(i, r)| l.mark(i, r)).collect();
        for (m, r) in marks.iter().zip(&rows) {
            assert_eq!(m.point_x, l.x(r.accuracy));
            assert_eq!(m.whisker, (l.x(r.interval.0), l.x(r.interval.1)));
            assert!(m.whisker.0 <= m.point_x && m.point_x <= m.whisker.1);
            assert_eq!(m.paper_x, r.paper.map(|p| l.x(p)));
        }
        // Rows go down the page in order, one band each.
        assert!(marks.windows(2).all(|w| w[1].y - w[0].y == ROW));
        // A higher accuracy is further right.
        assert!(marks[0].point_x > marks[1].point_x && marks[1].point_x > marks[2].point_x);
        assert!(marks[2].paper_x.unwrap() > marks[0].paper_x.unwrap());
    }

    #[test]
    fn the_svg_has_one_point_per_row_and_one_diamond_per_paper_value() {
        let mut rows = vec![
            row(0.9, 0.85, 0.95, Some(0.75)),
            row(0.8, 0.7, 0.88, None),
            row(0.5, 0.4, 0.6, Some(0.9)),
        ];
        rows[1].heldout = true;
        let svg = forest_svg(&rows, "Table 1", "t.svg").unwrap();
        // Legend: one circle for ours, one for held-out, one diamond for the paper.
        assert_eq!(svg.matches("<circle").count(), rows.len() + 2);
        assert_eq!(svg.matches("<polygon").count(), 2 + 1);
        // Without held-out rows the legend has no held-out entry.
        rows[1].heldout = false;
        let plain = forest_svg(&rows, "Table 1", "t.svg").unwrap();
        assert_eq!(plain.matches("<circle").count(), rows.len() + 1);
        assert!(!plain.contains("held-out"));
        rows[1].heldout = true;
        for r in &rows {
            assert!(svg.contains(&r.label), "{}", r.label);
        }
        assert_eq!(svg, forest_svg(&rows, "Table 1", "t.svg").unwrap());
        assert!(forest_svg(&[], "empty", "e.svg")
            .unwrap()
            .starts_with("<svg"));
    }
}
