//! Generalisation check of the learned controllers (issue 4, item 4) on scripted-skill demos:
//! records `DEMOS` nominal scripted episodes in SeR as demonstrations, learns the controllers
//! from their fragments, then runs `EPISODES` episodes with the learned and with the scripted
//! controllers on the same seeds in SeR and VeR and prints per-action failures and completions.
//!
//! `cargo run --release -p planguard-tools --bin controllers_check -- [DEMOS] [EPISODES] [SEED]`

use planguard_controllers::{
    fragments_from_records, ControllersConfig, LearnedControllers, LearnedFactory,
};
use planguard_sim::{
    episode_seed, run_episode, EpisodeConfig, RobotModel, RunSummary, Scenario, ScriptedFactory,
    Task, DEFAULT_ROBOT,
};
use rayon::prelude::*;
use std::sync::Arc;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let demos: usize = args.get(1).map_or(Ok(5), |s| s.parse())?;
    let episodes: usize = args.get(2).map_or(Ok(20), |s| s.parse())?;
    let seed: u64 = args.get(3).map_or(Ok(0), |s| s.parse())?;
    let model = RobotModel::load(DEFAULT_ROBOT)?;
    let ser = Scenario::load("assets/scenarios/ser.toml")?;
    let ver = Scenario::load("assets/scenarios/ver.toml")?;
    let task = Task::load_for("assets/tasks/pick_place.toml", &ser)?;
    let cfg = EpisodeConfig::default();
    let dt = cfg.world.control_dt();
    // Demonstrations: successful scripted episodes from a separate seed range.
    let mut records = Vec::new();
    let mut s = 10_000u64;
    while records.len() < demos {
        let mut f = ScriptedFactory::new(model.clone(), cfg.skills.clone(), 0.0, s, dt);
        let r = run_episode(&model, &ser, &task, s, &cfg, &mut f, None)?;
        if !r.any_failure() {
            records.push(r);
        }
        s += 1;
    }
    let frags = fragments_from_records(&records, true);
    let t0 = std::time::Instant::now();
    // Optional overrides for experiments: PG_APPROACH (approach_distance, m).
    let mut ccfg = ControllersConfig::default();
    if let Some(v) = std::env::var("PG_APPROACH")
        .ok()
        .and_then(|v| v.parse().ok())
    {
        ccfg.approach_distance = v;
    }
    let learned = Arc::new(LearnedControllers::fit(&frags, &model, &ccfg)?);
    println!(
        "fitted from {demos} demos in {:.2} s",
        t0.elapsed().as_secs_f64()
    );
    let run_cfg = EpisodeConfig {
        record_steps: false,
        ..EpisodeConfig::default()
    };
    for (name, sc) in [("SeR", &ser), ("VeR", &ver)] {
        let kinds: &[&str] = if std::env::var_os("PG_ONLY_LEARNED").is_some() {
            &["learned"]
        } else {
            &["learned", "scripted"]
        };
        for &which in kinds {
            let recs: Vec<_> = (0..episodes)
                .into_par_iter()
                .map(|i| {
                    let es = episode_seed(seed, i);
                    if which == "learned" {
                        let mut f = LearnedFactory::new(learned.clone(), model.clone(), dt);
                        run_episode(&model, sc, &task, es, &run_cfg, &mut f, None)
                    } else {
                        let mut f = ScriptedFactory::new(
                            model.clone(),
                            run_cfg.skills.clone(),
                            0.0,
                            es,
                            dt,
                        );
                        run_episode(&model, sc, &task, es, &run_cfg, &mut f, None)
                    }
                })
                .collect::<Result<_, _>>()?;
            let sum = RunSummary::from_records(&task, &recs);
            let complete = recs.iter().filter(|r| !r.any_failure()).count();
            println!("{name} {which}: completed {complete}/{episodes}");
            for a in &sum.actions {
                println!(
                    "  {:<10} {:>3}/{:<3} failed  {:?}",
                    a.name, a.failures, a.attempts, a.reasons
                );
            }
        }
    }
    Ok(())
}
