//! A top-down SVG map of episodes (hand-written SVG text, no plotting crate): walls and the
//! doorway, tables, the robot's true path, the cube's true path and where each action ended
//! (green: success, red: failure, labelled with the reason), plus a side view of the arm.

use crate::error::Result;
use crate::robot::RobotModel;
use crate::runner::EpisodeRecord;
use std::fmt::Write as _;
use std::path::Path;

/// Renders the map of `records` (the first episode drawn bold, the others faint) as SVG text.
pub fn render_map(records: &[EpisodeRecord], model: &RobotModel) -> String {
    let Some(first) = records.first() else {
        return "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"10\" height=\"10\"/>".into();
    };
    let d = &first.draw;
    let r = &d.room;
    let (x0, x1) = (d.start.x.min(r.x_min) - 0.8, r.x_max + 0.5);
    let (y0, y1) = (r.y_min.min(d.start.y) - 0.5, r.y_max + 0.5);
    let s = 100.0;
    let w = (x1 - x0) * s;
    let h = (y1 - y0) * s;
    let f = Frame { x0, y1, s, w, h };
    let (px, py) = (|x: f64| f.px(x), |y: f64| f.py(y));
    let side_h = 260.0;
    let mut o = String::new();
    let _ = writeln!(
        o,
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w:.0}\" height=\"{:.0}\" font-family=\"sans-serif\" font-size=\"11\">",
        h + side_h
    );
    let _ = writeln!(o, "<rect width=\"100%\" height=\"100%\" fill=\"white\"/>");
    let _ = writeln!(
        o,
        "<text x=\"6\" y=\"14\">scenario {} · task {} · {} episode(s) · first seed {}</text>",
        d.scenario,
        first.task,
        records.len(),
        first.seed
    );
    draw_scene(&mut o, &f, records);
    draw_paths(&mut o, &f, records);
    let _ = writeln!(
        o,
        "<circle cx=\"{:.1}\" cy=\"{:.1}\" r=\"5\" fill=\"none\" stroke=\"black\"/><text x=\"{:.1}\" y=\"{:.1}\">start</text>",
        px(d.start.x),
        py(d.start.y),
        px(d.start.x) + 7.0,
        py(d.start.y) + 4.0
    );
    let _ = writeln!(
        o,
        "<text x=\"6\" y=\"{:.0}\">blue: robot path · orange dashed: cube path · dots: action ends (green success, red failure)</text>",
        h - 6.0
    );
    draw_arm_views(&mut o, &f, first, model, side_h);
    o.push_str("</svg>\n");
    o
}

/// The map's drawing frame: metres to pixels (`s` per metre, y up), and the top view's size.
struct Frame {
    x0: f64,
    y1: f64,
    s: f64,
    w: f64,
    h: f64,
}

impl Frame {
    fn px(&self, x: f64) -> f64 {
        (x - self.x0) * self.s
    }
    fn py(&self, y: f64) -> f64 {
        (self.y1 - y) * self.s
    }
}

/// The walls of the first episode, and the tables of every episode whose tables differ from
/// the first's (faint).
fn draw_scene(o: &mut String, f: &Frame, records: &[EpisodeRecord]) {
    let (first, d, s) = (&records[0], &records[0].draw, f.s);
    let (px, py) = (|x: f64| f.px(x), |y: f64| f.py(y));
    for (name, lo, hi) in crate::world::walls(d) {
        let _ = writeln!(
            o,
            "<rect x=\"{:.1}\" y=\"{:.1}\" width=\"{:.1}\" height=\"{:.1}\" fill=\"#555\"><title>{name}</title></rect>",
            px(lo[0]),
            py(hi[1]),
            (hi[0] - lo[0]) * s,
            (hi[1] - lo[1]) * s
        );
    }
    for (k, rec) in records.iter().enumerate() {
        let faint = k > 0;
        for t in &rec.draw.tables {
            if faint && rec.draw.tables == first.draw.tables {
                continue;
            }
            let _ = writeln!(
                o,
                "<rect x=\"{:.1}\" y=\"{:.1}\" width=\"{:.1}\" height=\"{:.1}\" fill=\"#c8a165\" fill-opacity=\"{}\" stroke=\"#7a5a2a\"/>",
                px(t.x - t.length / 2.0),
                py(t.y + t.width / 2.0),
                t.length * s,
                t.width * s,
                if faint { 0.15 } else { 0.8 }
            );
            if !faint {
                let _ = writeln!(
                    o,
                    "<text x=\"{:.1}\" y=\"{:.1}\">{}</text>",
                    px(t.x - t.length / 2.0),
                    py(t.y + t.width / 2.0) - 3.0,
                    t.name
                );
            }
        }
    }
}

/// Every episode's robot and cube paths and its action ends (the first bold, drawn last).
fn draw_paths(o: &mut String, f: &Frame, records: &[EpisodeRecord]) {
    let (px, py) = (|x: f64| f.px(x), |y: f64| f.py(y));
    for (k, rec) in records.iter().enumerate().rev() {
        let (op, wd) = if k == 0 { (0.9, 2.0) } else { (0.25, 1.0) };
        let mut path = String::new();
        for (i, b) in rec.truth_base.iter().enumerate().step_by(5) {
            let _ = write!(
                path,
                "{}{:.1},{:.1} ",
                if i == 0 { "M" } else { "L" },
                px(b[0]),
                py(b[1])
            );
        }
        let _ = writeln!(o, "<path d=\"{path}\" fill=\"none\" stroke=\"#1f5fbf\" stroke-opacity=\"{op}\" stroke-width=\"{wd}\"/>");
        let nc = rec.draw.cubes.len();
        for c in 0..nc {
            let mut path = String::new();
            for (i, cs) in rec.truth_cubes.iter().enumerate().step_by(5) {
                let _ = write!(
                    path,
                    "{}{:.1},{:.1} ",
                    if i == 0 { "M" } else { "L" },
                    px(cs[c][0]),
                    py(cs[c][1])
                );
            }
            let _ = writeln!(o, "<path d=\"{path}\" fill=\"none\" stroke=\"#e07b00\" stroke-opacity=\"{op}\" stroke-width=\"{wd}\" stroke-dasharray=\"4 2\"/>");
        }
        for a in &rec.actions {
            let Some(b) = rec.truth_base.get(a.end_step.saturating_sub(1)) else {
                continue;
            };
            let col = if a.success { "#1a9641" } else { "#d7191c" };
            let _ = write!(
                o,
                "<circle cx=\"{:.1}\" cy=\"{:.1}\" r=\"{}\" fill=\"{col}\" fill-opacity=\"{op}\">",
                px(b[0]),
                py(b[1]),
                if k == 0 { 4 } else { 3 }
            );
            let _ = writeln!(
                o,
                "<title>episode {} {}: {}</title></circle>",
                rec.seed,
                a.name,
                a.reason.map_or("success".into(), |r| r.to_string())
            );
            if !a.success && k == 0 {
                let _ = writeln!(
                    o,
                    "<text x=\"{:.1}\" y=\"{:.1}\" fill=\"{col}\">{} {}</text>",
                    px(b[0]) + 5.0,
                    py(b[1]) - 5.0,
                    a.name,
                    a.reason.map_or(String::new(), |r| r.to_string())
                );
            }
        }
    }
}

/// Side views of the arm (base frame x-z) at the end of each action of the first episode.
fn draw_arm_views(
    o: &mut String,
    f: &Frame,
    first: &EpisodeRecord,
    model: &RobotModel,
    side_h: f64,
) {
    let (w, h) = (f.w, f.h);
    let arm_idx = first
        .feature_names
        .iter()
        .position(|n| n == "shoulder_pan_pos");
    let torso_idx = first.feature_names.iter().position(|n| n == "torso_lift");
    if let (Some(ai), Some(ti)) = (arm_idx, torso_idx) {
        let panel_w = (w / first.actions.len().max(1) as f64).min(220.0);
        for (k, a) in first.actions.iter().enumerate() {
            let Some(st) = first.states.get(a.end_step.saturating_sub(1)) else {
                continue;
            };
            let mut q = [0.0; 7];
            q.copy_from_slice(&st[ai..ai + 7]);
            let poses = model.link_poses(st[ti], &q);
            let ox = k as f64 * panel_w + 20.0;
            let oy = h + side_h - 20.0;
            let sc = 150.0;
            let mut path = format!("M{:.1},{:.1} ", ox, oy);
            for p in &poses {
                let _ = write!(
                    path,
                    "L{:.1},{:.1} ",
                    ox + p.trans[0] * sc,
                    oy - p.trans[2] * sc
                );
            }
            let _ = writeln!(
                o,
                "<line x1=\"{:.1}\" y1=\"{oy:.1}\" x2=\"{:.1}\" y2=\"{oy:.1}\" stroke=\"#999\"/>",
                ox - 10.0,
                ox + panel_w - 30.0
            );
            let _ = writeln!(
                o,
                "<path d=\"{path}\" fill=\"none\" stroke=\"#333\" stroke-width=\"3\"/>"
            );
            let col = if a.success { "#1a9641" } else { "#d7191c" };
            let _ = writeln!(
                o,
                "<text x=\"{:.1}\" y=\"{:.1}\" fill=\"{col}\">{} (side view)</text>",
                ox,
                h + 16.0,
                a.name
            );
        }
    }
}

/// Writes the map to `path` (atomically).
pub fn write_map(records: &[EpisodeRecord], model: &RobotModel, path: &Path) -> Result<()> {
    Ok(planguard_util::write_atomic(
        path,
        render_map(records, model).as_bytes(),
    )?)
}
