//! The terminal front end of `planguard teleop`: crossterm raw-mode key input, paced in real
//! time, feeding the same [`run_keyboard`] loop the tests drive with scripted keys.

use std::io::Write;
use std::time::{Duration, Instant};

use anyhow::Context;
use crossterm::event::{self, Event, KeyCode, KeyEvent, KeyEventKind, KeyModifiers};
use crossterm::{execute, terminal};
use planguard_collect::dataset_info;
use planguard_collect::{run_keyboard, Key, KeySource, KeyboardSession, SessionPhase};
use planguard_data::DatasetWriter;
use planguard_sim::{EpisodeConfig, FeatureLayout};

use super::TeleopArgs;
use crate::world_args::World;

/// Converts a crossterm key event into the library's [`Key`] (Ctrl-C becomes Esc).
pub(crate) fn convert(ev: &KeyEvent) -> Option<Key> {
    if ev.kind == KeyEventKind::Release {
        return None;
    }
    if ev.modifiers.contains(KeyModifiers::CONTROL) && ev.code == KeyCode::Char('c') {
        return Some(Key::Esc);
    }
    Some(match ev.code {
        KeyCode::Char(c) => Key::Char(c),
        KeyCode::Up => Key::Up,
        KeyCode::Down => Key::Down,
        KeyCode::Left => Key::Left,
        KeyCode::Right => Key::Right,
        KeyCode::Enter => Key::Enter,
        KeyCode::Esc => Key::Esc,
        KeyCode::Tab => Key::Tab,
        _ => return None,
    })
}

/// Keys from the terminal: control step `tick` is due at `start + tick * dt / speed`; events are
/// collected until then.
struct TerminalKeys {
    start: Instant,
    step: Duration,
}

impl KeySource for TerminalKeys {
    fn keys(&mut self, tick: u64) -> std::io::Result<Option<Vec<Key>>> {
        let due = self.start + self.step.mul_f64(tick as f64);
        let mut out = Vec::new();
        loop {
            let now = Instant::now();
            let wait = due.saturating_duration_since(now);
            if !event::poll(wait)? {
                break;
            }
            if let Event::Key(k) = event::read()? {
                if let Some(key) = convert(&k) {
                    out.push(key);
                }
            }
            if Instant::now() >= due {
                break;
            }
        }
        Ok(Some(out))
    }
}

/// Restores the terminal however the session ends.
struct RawGuard;

impl Drop for RawGuard {
    fn drop(&mut self) {
        let _ = terminal::disable_raw_mode();
        let _ = execute!(std::io::stdout(), terminal::LeaveAlternateScreen);
    }
}

pub(crate) fn run(a: TeleopArgs) -> anyhow::Result<()> {
    if !(a.speed.is_finite() && a.speed > 0.0) {
        anyhow::bail!("--speed must be a positive number, got {}", a.speed);
    }
    use std::io::IsTerminal;
    if !(std::io::stdin().is_terminal() && std::io::stdout().is_terminal()) {
        anyhow::bail!(
            "planguard teleop needs an interactive terminal (stdin and stdout); \
             for scripted demonstrations use planguard demo"
        );
    }
    let World {
        scenario,
        task,
        robot: model,
    } = a.world.load()?;
    let cfg = EpisodeConfig::default();
    let existed = a.out.exists();
    // Open the dataset first: a wrong --out is reported before the person starts driving.
    let info = dataset_info(
        &FeatureLayout::new(cfg.world.object_perception),
        cfg.world.control_hz,
        true,
    );
    let writer = DatasetWriter::open_or_create(&a.out, info)
        .with_context(|| format!("opening {}", a.out.display()))?;
    let mut session = KeyboardSession::new(&model, &scenario, &task, a.seed, &cfg)?;
    let phase = {
        terminal::enable_raw_mode().context("cannot switch the terminal to raw mode")?;
        let _guard = RawGuard;
        let mut out = std::io::stdout();
        execute!(out, terminal::EnterAlternateScreen)?;
        let mut keys = TerminalKeys {
            start: Instant::now(),
            step: Duration::from_secs_f64(cfg.world.control_dt() / a.speed),
        };
        let phase = run_keyboard(&mut session, &mut keys, &mut out, 5)?;
        out.flush()?;
        phase
    };
    match phase {
        SessionPhase::Saved(verdict) => {
            let index = writer.next_index();
            let ep = session.to_episode(index, verdict)?;
            writer.write_episode(&ep)?;
            writer.finish()?;
            println!(
                "saved demo {index} ({} steps, {:.1} s, verdict {}) to {}",
                ep.len(),
                session.time(),
                verdict.name(),
                a.out.display()
            );
        }
        _ => {
            let empty = writer.existing_indices().is_empty();
            drop(writer);
            if !existed && empty {
                // The folder was made for this session only: leave no empty dataset behind.
                let _ = std::fs::remove_dir_all(&a.out);
            }
            println!("discarded: nothing saved");
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use planguard_collect::{map_key, Input};

    #[test]
    fn crossterm_keys_map_to_remote_buttons() {
        let k = |code| KeyEvent::new(code, KeyModifiers::NONE);
        assert_eq!(
            convert(&k(KeyCode::Up)).and_then(map_key),
            Some(Input::Faster)
        );
        assert_eq!(
            convert(&k(KeyCode::Char('3'))).and_then(map_key),
            Some(Input::SelectJoint(2))
        );
        assert_eq!(
            convert(&k(KeyCode::Esc)).and_then(map_key),
            Some(Input::Quit)
        );
        let ctrl_c = KeyEvent::new(KeyCode::Char('c'), KeyModifiers::CONTROL);
        assert_eq!(convert(&ctrl_c).and_then(map_key), Some(Input::Quit));
        let mut release = k(KeyCode::Char('w'));
        release.kind = KeyEventKind::Release;
        assert_eq!(convert(&release), None);
        assert_eq!(convert(&k(KeyCode::F(1))), None);
    }
}
