//! Prints the base DMP reference of a learned `move` controller past its duration, from a
//! controllers file (`PG_CTL`), to check that it settles on the goal.
//!
//! `PG_CTL=controllers.json cargo run --release -p planguard-tools --bin controllers_probe`

use planguard_controllers::{LearnedController, LearnedControllers};
use planguard_dmp::RolloutSpec;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let path = std::env::var("PG_CTL").unwrap_or_else(|_| "controllers.json".into());
    let c = LearnedControllers::load_json(&path)?;
    let Some(LearnedController::Base(b)) = c.actions.get("move") else {
        return Err("no base `move` controller".into());
    };
    let seg = b.segments.last().ok_or("no segment")?;
    let dmp = &seg.dmp;
    println!(
        "start {:?} goal {:?} tau {:.2}",
        dmp.default_start(),
        dmp.default_goal(),
        dmp.default_duration()
    );
    let mut r = dmp.runner(&RolloutSpec::new().with_dt(0.02))?;
    let tau = dmp.default_duration();
    let mut k = 0;
    while r.state().t < tau + 6.0 {
        let s = r.step(0.02)?;
        if k % 25 == 0 && s.t > tau - 3.0 {
            println!(
                "t {:.2} pos {:.4} {:.4} {:.4} vel {:.3} {:.3} {:.3}",
                s.t,
                s.position[0],
                s.position[1],
                s.position[2],
                s.velocity[0],
                s.velocity[1],
                s.velocity[2]
            );
        }
        k += 1;
    }
    Ok(())
}
