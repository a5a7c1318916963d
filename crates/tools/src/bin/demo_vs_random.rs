//! Plots one scripted-teleoperator demo against one random execution (commanded base speed and
//! two measured arm joints over time) to an SVG, to show that demos look like a person with a
//! remote (speed levels, pauses, one joint group at a time) and random executions like smooth
//! scripted skills.
//!
//! ```text
//! cargo run --release -p planguard-tools --bin demo_vs_random -- [OUT.svg] [SEED]
//! ```
//! (default `docs/img/demo_vs_random.svg`, seed 4; run from the repository root).

use planguard_collect::{demo_episode_config, TeleopFactory};
use planguard_collect::{Perturbation, RandomExecutionFactory};
use planguard_sim::{
    episode_seed, run_episode, EpisodeConfig, EpisodeRecord, RobotModel, Scenario, Task,
};

struct Series<'a> {
    name: &'a str,
    color: &'a str,
    points: Vec<(f64, f64)>,
}

fn panel(out: &mut String, y0: f64, h: f64, w: f64, title: &str, unit: &str, series: &[Series]) {
    let (l, r) = (70.0, 20.0);
    let pw = w - l - r;
    let tmax = series
        .iter()
        .flat_map(|s| s.points.iter().map(|p| p.0))
        .fold(1.0f64, f64::max);
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for s in series {
        for p in &s.points {
            lo = lo.min(p.1);
            hi = hi.max(p.1);
        }
    }
    if hi - lo < 1e-6 {
        hi = lo + 1.0;
    }
    let pad = 0.05 * (hi - lo);
    let (lo, hi) = (lo - pad, hi + pad);
    let x = |t: f64| l + pw * t / tmax;
    let y = |v: f64| y0 + h - h * (v - lo) / (hi - lo);
    out.push_str(&format!(
        "<rect x=\"{l}\" y=\"{y0}\" width=\"{pw}\" height=\"{h}\" fill=\"none\" stroke=\"#888\"/>\n"
    ));
    out.push_str(&format!(
        "<text x=\"{}\" y=\"{}\" font-size=\"13\">{title}</text>\n",
        l + 5.0,
        y0 - 5.0
    ));
    for k in 0..=4 {
        let v = lo + (hi - lo) * k as f64 / 4.0;
        out.push_str(&format!(
            "<text x=\"{}\" y=\"{:.1}\" font-size=\"10\" text-anchor=\"end\">{v:.2}</text>\n",
            l - 4.0,
            y(v) + 3.0
        ));
    }
    out.push_str(&format!(
        "<text x=\"12\" y=\"{:.1}\" font-size=\"11\" transform=\"rotate(-90 12 {:.1})\" text-anchor=\"middle\">{unit}</text>\n",
        y0 + h / 2.0,
        y0 + h / 2.0
    ));
    let step = (tmax / 10.0).ceil().max(1.0);
    let mut t = 0.0;
    while t <= tmax {
        out.push_str(&format!(
            "<text x=\"{:.1}\" y=\"{}\" font-size=\"10\" text-anchor=\"middle\">{t:.0}</text>\n",
            x(t),
            y0 + h + 12.0
        ));
        t += step * 2.0;
    }
    for s in series {
        let pts: Vec<String> = s
            .points
            .iter()
            .map(|p| format!("{:.1},{:.1}", x(p.0), y(p.1)))
            .collect();
        out.push_str(&format!(
            "<polyline fill=\"none\" stroke=\"{}\" stroke-width=\"1.2\" points=\"{}\"><title>{}</title></polyline>\n",
            s.color,
            pts.join(" "),
            s.name
        ));
    }
}

fn column(rec: &EpisodeRecord, state: bool, i: usize) -> Vec<(f64, f64)> {
    let rows = if state { &rec.states } else { &rec.commands };
    rec.time.iter().zip(rows).map(|(t, r)| (*t, r[i])).collect()
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let out = args
        .get(1)
        .cloned()
        .unwrap_or_else(|| "docs/img/demo_vs_random.svg".into());
    let seed: u64 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(4);
    let model = RobotModel::load("assets/robots/fetch.urdf").expect("robot");
    let scenario = Scenario::load("assets/scenarios/ser.toml").expect("scenario");
    let task = Task::load_for("assets/tasks/pick_place.toml", &scenario).expect("task");
    let s = episode_seed(seed, 0);
    let dcfg = demo_episode_config(&EpisodeConfig::default());
    let mut tf = TeleopFactory::new(model.clone(), s, dcfg.world.control_dt());
    let demo = run_episode(&model, &scenario, &task, s, &dcfg, &mut tf, None).expect("demo");
    let rcfg = EpisodeConfig::default();
    let mut rf = RandomExecutionFactory::new(
        model.clone(),
        rcfg.skills.clone(),
        Perturbation::default(),
        s,
        rcfg.world.control_dt(),
    );
    let random = run_episode(&model, &scenario, &task, s, &rcfg, &mut rf, None).expect("random");
    let names = &demo.feature_names;
    let idx = |n: &str| names.iter().position(|f| f == n).expect("feature");
    let (w, h) = (900.0, 180.0);
    let mut svg = format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w}\" height=\"{}\" font-family=\"sans-serif\">\n<rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n",
        3.0 * (h + 50.0) + 40.0
    );
    svg.push_str(&format!(
        "<text x=\"70\" y=\"20\" font-size=\"14\">Scripted teleoperator demo (blue, verdict {}) vs random execution (orange), SeR seed {s}; time in s</text>\n",
        if demo.any_failure() { "failure" } else { "success" }
    ));
    let both = |f: &dyn Fn(&EpisodeRecord) -> Vec<(f64, f64)>| {
        vec![
            Series {
                name: "demo",
                color: "#1f77b4",
                points: f(&demo),
            },
            Series {
                name: "random",
                color: "#ff7f0e",
                points: f(&random),
            },
        ]
    };
    panel(
        &mut svg,
        50.0,
        h,
        w,
        "commanded base speed (cmd_base_v)",
        "m/s",
        &both(&|r| column(r, false, 0)),
    );
    let sl = idx("shoulder_lift_pos");
    let ef = idx("elbow_flex_pos");
    panel(
        &mut svg,
        50.0 + h + 50.0,
        h,
        w,
        "shoulder_lift_pos (measured)",
        "rad",
        &both(&|r| column(r, true, sl)),
    );
    panel(
        &mut svg,
        50.0 + 2.0 * (h + 50.0),
        h,
        w,
        "elbow_flex_pos (measured)",
        "rad",
        &both(&|r| column(r, true, ef)),
    );
    svg.push_str("</svg>\n");
    if let Some(dir) = std::path::Path::new(&out).parent() {
        std::fs::create_dir_all(dir).expect("output folder");
    }
    planguard_util::write_atomic(std::path::Path::new(&out), svg.as_bytes()).expect("write");
    println!(
        "wrote {out}: demo {:.0} s ({} steps, {}), random {:.0} s ({} steps, {})",
        demo.sim_seconds,
        demo.steps,
        if demo.any_failure() {
            "failed"
        } else {
            "succeeded"
        },
        random.sim_seconds,
        random.steps,
        if random.any_failure() {
            "failed"
        } else {
            "succeeded"
        }
    );
}
