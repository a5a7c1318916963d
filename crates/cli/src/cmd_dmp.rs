//! `planguard dmp`: fit Dynamic Movement Primitives to CSV demos, roll them out, plot them.
//!
//! Thin wrapper over `planguard-dmp`: CSV in (`t` then one column per DoF), JSON model files,
//! CSV and SVG out, all written atomically by the library.

use std::path::{Path, PathBuf};

use anyhow::Context as _;
use clap::{Args, Subcommand};
use planguard_dmp::{
    write_plot_svg, Dmp, DmpConfig, Formulation, PlotSeries, RolloutSpec, Trajectory,
};

/// Arguments of `planguard dmp`.
#[derive(Args, Debug)]
#[command(after_help = DMP_EXAMPLES)]
pub struct DmpArgs {
    #[command(subcommand)]
    command: DmpCommand,
}

const DMP_EXAMPLES: &str = "\
Examples:
  planguard dmp fit --demo demo1.csv --demo demo2.csv --out dmp.json --basis 30
  planguard dmp rollout --dmp dmp.json --goal 1.5,0.2 --duration 4 --dt 0.01 --out rollout.csv --plot rollout.svg
  planguard dmp plot --demo demo1.csv --rollout rollout.csv --out plot.svg
  planguard dmp info --dmp dmp.json

CSV files have a header: `t` first (seconds, strictly increasing), then one column per degree of
freedom, e.g. `t,x,y,yaw`.";

#[derive(Subcommand, Debug)]
enum DmpCommand {
    /// Fit a DMP to one or more demonstrations of the same motion (CSV) and save it (JSON).
    #[command(after_help = "\
Examples:
  planguard dmp fit --demo demo.csv --out dmp.json
  planguard dmp fit --demo a.csv --demo b.csv --out base.json --angles yaw --formulation ijspeert --basis 40
  planguard dmp fit --demo noisy.csv --out dmp.json --smooth 0.2
  planguard dmp fit --demo demo.csv --out lwr.json --basis 10 --regression locally-weighted

All demos must have the same columns. Each is time-normalised on its own and the regression
pools them, so the DMP follows their mean motion; its default start, goal and duration are the
demos' means. The report lists, per demo and DoF, the RMS error of reproducing that demo.")]
    Fit(FitArgs),
    /// Roll a fitted DMP out to CSV, with an optional new start, goal, duration and period.
    #[command(after_help = "\
Examples:
  planguard dmp rollout --dmp dmp.json --out rollout.csv
  planguard dmp rollout --dmp base.json --start 0,0,3.1 --goal 2,1,-3.0 --duration 6 --dt 0.05 --out r.csv --plot r.svg --demo a.csv

Angular DoFs (declared with --angles at fit time) come out unwrapped (continuous).")]
    Rollout(RolloutArgs),
    /// Plot demos (dashed) and rollouts (solid) to SVG, one panel per DoF.
    #[command(after_help = "\
Example:
  planguard dmp plot --demo demo.csv --rollout rollout.csv --out plot.svg")]
    Plot(PlotArgs),
    /// Print a model file's DoFs, parameters and defaults.
    #[command(after_help = "\
Example:
  planguard dmp info --dmp dmp.json")]
    Info(InfoArgs),
}

/// Arguments of `planguard dmp fit`.
#[derive(Args, Debug)]
struct FitArgs {
    /// A demonstration CSV (repeat for several demos of the same motion).
    #[arg(long = "demo", required = true, value_name = "CSV")]
    demos: Vec<PathBuf>,
    /// Output model file (JSON).
    #[arg(long, value_name = "JSON")]
    out: PathBuf,
    /// Number of Gaussian basis functions per DoF.
    #[arg(long, default_value_t = DmpConfig::default().n_basis)]
    basis: usize,
    /// Transformation system: park2008 (the paper's) or ijspeert (classic).
    #[arg(long, default_value = "park2008")]
    formulation: String,
    /// How the weights are fitted: least-squares (joint, the default) or locally-weighted (one
    /// regression per basis function).
    #[arg(long, default_value = "least-squares")]
    regression: String,
    /// Height of each Gaussian at the midpoint to its neighbour, in (0, 1); sets the widths.
    /// Default: 0.9 for least squares, 0.5 for locally weighted regression.
    #[arg(long, value_name = "H")]
    overlap: Option<f64>,
    /// Comma-separated names of angular DoFs (unwrapped, e.g. `yaw`).
    #[arg(long, value_name = "NAMES")]
    angles: Option<String>,
    /// Spring-damper gain alpha_y (beta_y defaults to alpha_y / 4).
    #[arg(long, default_value_t = DmpConfig::default().alpha_y)]
    alpha_y: f64,
    /// Spring gain beta_y (default alpha_y / 4: critically damped).
    #[arg(long)]
    beta_y: Option<f64>,
    /// Canonical-system decay alpha_x.
    #[arg(long, default_value_t = DmpConfig::default().alpha_x)]
    alpha_x: f64,
    /// Smoothing window in seconds for noisy demos (local quadratic fit; 0 = exact finite
    /// differences). Try 0.1-0.2 for sensor data.
    #[arg(long, default_value_t = 0.0, value_name = "S")]
    smooth: f64,
}

/// Arguments of `planguard dmp rollout`.
#[derive(Args, Debug)]
struct RolloutArgs {
    /// Model file written by `dmp fit`.
    #[arg(long, value_name = "JSON")]
    dmp: PathBuf,
    /// New start, one comma-separated value per DoF (default: the demos' mean start).
    #[arg(long, allow_hyphen_values = true, value_name = "A,B,..")]
    start: Option<String>,
    /// New goal, one comma-separated value per DoF (default: the demos' mean goal).
    #[arg(long, allow_hyphen_values = true, value_name = "A,B,..")]
    goal: Option<String>,
    /// Duration in seconds (default: the demos' mean duration).
    #[arg(long, value_name = "S")]
    duration: Option<f64>,
    /// Output sampling period in seconds.
    #[arg(long, default_value_t = 0.01, value_name = "S")]
    dt: f64,
    /// Output CSV.
    #[arg(long, value_name = "CSV")]
    out: PathBuf,
    /// Also draw the rollout (and any --demo) to this SVG file.
    #[arg(long, value_name = "SVG")]
    plot: Option<PathBuf>,
    /// Demo CSV(s) to draw under the rollout in --plot.
    #[arg(long = "demo", value_name = "CSV")]
    demos: Vec<PathBuf>,
}

/// Arguments of `planguard dmp plot`.
#[derive(Args, Debug)]
struct PlotArgs {
    /// Demo CSV(s), drawn dashed.
    #[arg(long = "demo", value_name = "CSV")]
    demos: Vec<PathBuf>,
    /// Rollout CSV(s), drawn solid.
    #[arg(long = "rollout", value_name = "CSV")]
    rollouts: Vec<PathBuf>,
    /// Output SVG.
    #[arg(long, value_name = "SVG")]
    out: PathBuf,
}

/// Arguments of `planguard dmp info`.
#[derive(Args, Debug)]
struct InfoArgs {
    /// Model file written by `dmp fit`.
    #[arg(long, value_name = "JSON")]
    dmp: PathBuf,
}

/// Runs `planguard dmp`.
pub fn run(args: DmpArgs) -> anyhow::Result<()> {
    match args.command {
        DmpCommand::Fit(a) => {
            let report = fit(&a)?;
            print!("{report}");
            Ok(())
        }
        DmpCommand::Rollout(a) => {
            let report = rollout(&a)?;
            print!("{report}");
            Ok(())
        }
        DmpCommand::Plot(a) => plot(&a),
        DmpCommand::Info(a) => {
            let dmp = Dmp::load_json(&a.dmp)?;
            print!("{}", describe(&dmp));
            Ok(())
        }
    }
}

/// Parses `a,b,c` into numbers, naming the option and the bad field.
fn parse_vector(option: &str, text: &str) -> anyhow::Result<Vec<f64>> {
    text.split(',')
        .enumerate()
        .map(|(i, s)| {
            let s = s.trim();
            let v: f64 = s
                .parse()
                .with_context(|| format!("--{option}: value {} (`{s}`) is not a number", i + 1))?;
            anyhow::ensure!(
                v.is_finite(),
                "--{option}: value {} (`{s}`) is not finite",
                i + 1
            );
            Ok(v)
        })
        .collect()
}

fn fit(a: &FitArgs) -> anyhow::Result<String> {
    let formulation: Formulation = a.formulation.parse()?;
    let mut cfg = DmpConfig::default()
        .with_formulation(formulation)
        .with_regression(a.regression.parse()?)
        .with_basis(a.basis)
        .with_alpha_y(a.alpha_y)
        .with_alpha_x(a.alpha_x)
        .with_smoothing_window(a.smooth);
    if let Some(b) = a.beta_y {
        cfg = cfg.with_beta_y(b);
    }
    if let Some(h) = a.overlap {
        cfg = cfg.with_overlap(h);
    }
    if let Some(names) = &a.angles {
        cfg = cfg.with_angular_dofs(names.split(',').map(|s| s.trim().to_string()));
    }
    let demos = a
        .demos
        .iter()
        .map(Trajectory::read_csv)
        .collect::<Result<Vec<_>, _>>()?;
    let dmp = Dmp::fit(&cfg, &demos)?;
    dmp.save_json(&a.out)?;
    let mut s = format!(
        "fitted {} DoF(s) {:?} from {} demo(s), {} basis functions, {} -> {}\n",
        dmp.dof(),
        dmp.names(),
        demos.len(),
        dmp.basis().len(),
        formulation.name(),
        a.out.display()
    );
    for (path, demo) in a.demos.iter().zip(&demos) {
        let errs = reproduction_errors(&dmp, demo)?;
        s.push_str(&format!("  {}: RMS error / range:", path.display()));
        for (name, e) in dmp.names().iter().zip(errs) {
            s.push_str(&format!(" {name} {:.3}%", 100.0 * e));
        }
        s.push('\n');
    }
    Ok(s)
}

/// RMS difference between the demo and a rollout from its own start, goal and duration,
/// relative to the demo's range, per DoF (angular DoFs compared unwrapped).
fn reproduction_errors(dmp: &Dmp, demo: &Trajectory) -> anyhow::Result<Vec<f64>> {
    let demo = demo.unwrapped(&dmp.config().angular_dofs)?;
    let first = demo.samples()[0].clone();
    let last = demo.samples()[demo.len() - 1].clone();
    let spec = RolloutSpec::new()
        .with_start(first)
        .with_goal(last)
        .with_duration(demo.duration());
    let out = dmp.rollout(&spec)?;
    let t0 = demo.times()[0];
    Ok((0..dmp.dof())
        .map(|d| {
            let col = demo.column(d);
            let lo = col.iter().cloned().fold(f64::INFINITY, f64::min);
            let hi = col.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
            let sq: f64 = demo
                .times()
                .iter()
                .zip(&col)
                .map(|(t, y)| (out.sample_at(t - t0)[d] - y).powi(2))
                .sum();
            let rms = (sq / col.len() as f64).sqrt();
            if hi > lo {
                rms / (hi - lo)
            } else {
                rms
            }
        })
        .collect())
}

fn rollout(a: &RolloutArgs) -> anyhow::Result<String> {
    let dmp = Dmp::load_json(&a.dmp)?;
    let mut spec = RolloutSpec::new().with_dt(a.dt);
    if let Some(s) = &a.start {
        spec = spec.with_start(parse_vector("start", s)?);
    }
    if let Some(g) = &a.goal {
        spec = spec.with_goal(parse_vector("goal", g)?);
    }
    if let Some(d) = a.duration {
        spec = spec.with_duration(d);
    }
    let out = dmp.rollout(&spec)?;
    out.write_csv(&a.out)?;
    let mut report = format!(
        "rolled out {} samples over {} s -> {}\n",
        out.len(),
        out.duration(),
        a.out.display()
    );
    if let Some(svg) = &a.plot {
        // Demos are drawn unwrapped like the rollout, so a yaw crossing pi does not jump.
        let demos = read_all(&a.demos)?
            .iter()
            .map(|d| d.unwrapped(&dmp.config().angular_dofs))
            .collect::<Result<Vec<_>, _>>()?;
        let labels: Vec<String> = a.demos.iter().map(|p| label(p)).collect();
        let rollout_label = label(&a.out);
        let mut series: Vec<PlotSeries> = vec![PlotSeries {
            label: &rollout_label,
            trajectory: &out,
            dashed: false,
        }];
        for (d, l) in demos.iter().zip(&labels) {
            series.push(PlotSeries {
                label: l,
                trajectory: d,
                dashed: true,
            });
        }
        write_plot_svg(svg, &series)?;
        report.push_str(&format!("plot -> {}\n", svg.display()));
    }
    Ok(report)
}

fn label(p: &Path) -> String {
    p.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| p.display().to_string())
}

fn read_all(paths: &[PathBuf]) -> anyhow::Result<Vec<Trajectory>> {
    Ok(paths
        .iter()
        .map(Trajectory::read_csv)
        .collect::<Result<Vec<_>, _>>()?)
}

fn plot(a: &PlotArgs) -> anyhow::Result<()> {
    anyhow::ensure!(
        !(a.demos.is_empty() && a.rollouts.is_empty()),
        "nothing to plot: give at least one --demo or --rollout CSV"
    );
    let rollouts = read_all(&a.rollouts)?;
    let demos = read_all(&a.demos)?;
    let labels: Vec<String> = a
        .rollouts
        .iter()
        .chain(&a.demos)
        .map(|p| label(p))
        .collect();
    let series: Vec<PlotSeries> = rollouts
        .iter()
        .map(|t| (t, false))
        .chain(demos.iter().map(|t| (t, true)))
        .zip(&labels)
        .map(|((trajectory, dashed), label)| PlotSeries {
            label,
            trajectory,
            dashed,
        })
        .collect();
    write_plot_svg(&a.out, &series)?;
    println!("plot -> {}", a.out.display());
    Ok(())
}

fn describe(dmp: &Dmp) -> String {
    let c = dmp.config();
    let mut s = format!(
        "formulation {}, {} basis functions (overlap {}), alpha_y {}, beta_y {}, alpha_x {}\n\
         fitted by {} from {} demo(s), default duration {} s\n",
        c.formulation.name(),
        dmp.basis().len(),
        c.effective_overlap(),
        c.alpha_y,
        c.beta_y,
        c.alpha_x,
        c.regression.name().replace('_', " "),
        dmp.demo_count(),
        dmp.default_duration()
    );
    for (d, name) in dmp.names().iter().enumerate() {
        s.push_str(&format!(
            "  {name}{}: start {} goal {}\n",
            if dmp.is_angular(d) { " (angle)" } else { "" },
            dmp.default_start()[d],
            dmp.default_goal()[d]
        ));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp_dir(name: &str) -> PathBuf {
        let d =
            std::env::temp_dir().join(format!("planguard-cli-dmp-{name}-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn fit_then_rollout_on_csv_files() {
        let dir = tmp_dir("fit");
        let demo = dir.join("demo.csv");
        let mut text = String::from("t,x,yaw\n");
        for k in 0..=100 {
            let s = k as f64 / 100.0;
            let mj = s * s * s * (10.0 - 15.0 * s + 6.0 * s * s);
            let yaw = planguard_dmp::wrap_angle(3.0 + 0.5 * mj);
            text.push_str(&format!("{},{},{}\n", 2.0 * s, 1.5 * mj, yaw));
        }
        std::fs::write(&demo, text).unwrap();
        let model = dir.join("dmp.json");
        let report = fit(&FitArgs {
            demos: vec![demo.clone()],
            out: model.clone(),
            basis: 25,
            formulation: "park2008".into(),
            angles: Some("yaw".into()),
            alpha_y: 25.0,
            beta_y: None,
            alpha_x: DmpConfig::default().alpha_x,
            smooth: 0.0,
            regression: "least-squares".into(),
            overlap: None,
        })
        .unwrap();
        assert!(report.contains("fitted 2 DoF(s)"), "{report}");
        let dmp = Dmp::load_json(&model).unwrap();
        for e in reproduction_errors(&dmp, &Trajectory::read_csv(&demo).unwrap()).unwrap() {
            assert!(e < 0.01, "{e}");
        }
        let out = dir.join("rollout.csv");
        let svg = dir.join("rollout.svg");
        rollout(&RolloutArgs {
            dmp: model.clone(),
            start: Some("-1,3.0".into()),
            goal: Some("1,-2.9".into()),
            duration: Some(4.0),
            dt: 0.05,
            out: out.clone(),
            plot: Some(svg.clone()),
            demos: vec![demo],
        })
        .unwrap();
        let r = Trajectory::read_csv(&out).unwrap();
        assert_eq!(r.len(), 81);
        assert_eq!(r.samples()[0], vec![-1.0, 3.0]);
        let end = r.samples().last().unwrap();
        assert!((end[0] - 1.0).abs() < 0.01, "{end:?}");
        // -2.9 is reached through pi (unwrapped: 2 pi - 2.9 = 3.383), not by turning back.
        assert!(
            (end[1] - (2.0 * std::f64::consts::PI - 2.9)).abs() < 0.01,
            "{end:?}"
        );
        assert!(std::fs::read_to_string(&svg).unwrap().contains("<polyline"));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn bad_inputs_give_clear_errors() {
        let dir = tmp_dir("bad");
        let demo = dir.join("ragged.csv");
        std::fs::write(&demo, "t,x\n0,0\n1\n").unwrap();
        let e = fit(&FitArgs {
            demos: vec![demo],
            out: dir.join("m.json"),
            basis: 10,
            formulation: "park2008".into(),
            angles: None,
            alpha_y: 25.0,
            beta_y: None,
            alpha_x: 8.0,
            smooth: 0.0,
            regression: "lwr".into(),
            overlap: None,
        })
        .unwrap_err();
        assert!(format!("{e:#}").contains("ragged.csv: line 3"), "{e:#}");
        assert!(!dir.join("m.json").exists());
        let e = parse_vector("goal", "1,x").unwrap_err();
        assert!(e.to_string().contains("--goal: value 2 (`x`)"), "{e}");
        assert_eq!(parse_vector("start", "-1, 2.5").unwrap(), vec![-1.0, 2.5]);
        let e = rollout(&RolloutArgs {
            dmp: dir.join("missing.json"),
            start: None,
            goal: None,
            duration: None,
            dt: 0.01,
            out: dir.join("r.csv"),
            plot: None,
            demos: vec![],
        })
        .unwrap_err();
        assert!(format!("{e:#}").contains("missing.json"), "{e:#}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
