//! `planguard monitor`: a plan's checks as a service for a robot outside the simulator.
//!
//! The robot's control process streams its state rows with action start and end markers
//! (JSON lines or CSV, on stdin or over a Unix socket); the monitor answers with each
//! action's verdict and any online alarm, as JSON lines. The judging itself is
//! [`planguard_plan::StreamMonitor`], the same checks `planguard run` makes.

use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use clap::{Args, ValueEnum};
use planguard_plan::{FailureAwarePlan, Monitor, StreamMonitor, StreamSettings};
use serde_json::{json, Value};

/// Arguments of `planguard monitor`.
#[derive(Args, Debug)]
#[command(after_help = "\
Examples:
  # Judge a recorded log (JSON lines), end checks only:
  planguard monitor --plan runs/plan4 --input log.jsonl
  # A CSV log with an `action` column, online alarms as well (the robot runs at 50 Hz):
  planguard monitor --plan runs/plan4 --input log.csv --monitor online --rate 50
  # A random execution exported by `planguard data export`, judged action by action:
  planguard monitor --plan runs/plan4 --input ep3.csv --action-column action_label
  # Live, from the robot's control process:
  robot_states | planguard monitor --plan runs/plan4 --monitor online
  # As a service on a Unix socket (one session per connection):
  planguard monitor --plan runs/plan4 --socket /tmp/planguard.sock --monitor online

JSON lines in, one object per line, each with one key:
  {\"start\": \"pick\"}           an action starts (a name of the plan's task, or a kind)
  {\"state\": [0.1, 0.2, ...]}   one state row of the running action
  {\"end\": \"pick\"}             the action ends (or {\"end\": true})
A row holds the plan's detector inputs in order: `planguard plan show` lists them (the state
features, then any goal features the detectors read).
CSV in: a header naming every input column (any order; other columns are ignored) and an
`action` column (--action-column). Consecutive rows with the same action value are one action; a change of
value, an empty value or the end of the input ends it.
JSON lines out, flushed at once:
  {\"event\": \"alarm\", \"action\": \"pick\", \"row\": 57, \"probability\": 0.12}
  {\"event\": \"verdict\", \"action\": \"pick\", \"kind\": \"pick\", \"success\": true, \"probability\": 0.97, ...}
An action raises at most one alarm (then no more online checks run until the next action).
On stdin or a file, bad input stops with an error naming the line. Over a socket a bad
message is answered with {\"event\": \"error\", \"line\": N, \"message\": ...} and the session
goes on. A summary (rows, checks, the time per row and per check) goes to stderr.")]
pub struct MonitorArgs {
    /// Plan bundle folder.
    #[arg(long)]
    plan: PathBuf,
    /// Input file; `-` is stdin.
    #[arg(long, default_value = "-")]
    input: PathBuf,
    /// Input format (default: csv for a .csv file, otherwise jsonl).
    #[arg(long, value_enum)]
    format: Option<Format>,
    /// Monitoring: end, online or online:SECONDS (the period between online checks).
    #[arg(long, default_value = "end")]
    monitor: String,
    /// Online monitoring: seconds of states per window (default: what the plan's online
    /// monitors were trained on, else 1).
    #[arg(long, value_name = "SECONDS")]
    window: Option<f64>,
    /// Rows per second the robot sends (its control rate).
    #[arg(long, default_value_t = 50.0)]
    rate: f64,
    /// Online monitoring: consecutive failing checks that raise an alarm.
    #[arg(long, default_value_t = 3)]
    confirm: u32,
    /// Online monitoring: only these action kinds (comma-separated; default: all).
    #[arg(long, value_delimiter = ',')]
    online_kinds: Vec<String>,
    /// CSV: the column naming each row's action (`action_label` in `planguard data export`'s
    /// CSV).
    #[arg(long, default_value = "action")]
    action_column: String,
    /// Serve on this Unix socket instead of reading --input (one session per connection).
    #[arg(long, conflicts_with_all = ["input", "format"])]
    socket: Option<PathBuf>,
}

/// How the state rows come in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Format {
    /// One JSON object per line.
    Jsonl,
    /// A header line, then one row per step.
    Csv,
}

/// Runs `planguard monitor`.
pub fn run(a: MonitorArgs) -> anyhow::Result<()> {
    planguard_nn::runtime::set_single_threaded();
    let plan = Arc::new(FailureAwarePlan::load(&a.plan)?);
    let settings = settings(&a, &plan)?;
    // Refuse bad settings before any input is read.
    StreamMonitor::new(plan.clone(), settings.clone())?;
    if let Some(path) = &a.socket {
        return serve(path, plan, settings);
    }
    let format = a.format.unwrap_or(
        if a.input
            .extension()
            .is_some_and(|e| e.eq_ignore_ascii_case("csv"))
        {
            Format::Csv
        } else {
            Format::Jsonl
        },
    );
    let name = if a.input == Path::new("-") {
        "stdin".to_string()
    } else {
        a.input.display().to_string()
    };
    let reader: Box<dyn BufRead> = if a.input == Path::new("-") {
        Box::new(BufReader::new(std::io::stdin()))
    } else {
        let f = std::fs::File::open(&a.input)
            .with_context(|| format!("cannot open {}", a.input.display()))?;
        Box::new(BufReader::new(f))
    };
    let mut session = Session::new(StreamMonitor::new(plan, settings)?, std::io::stdout());
    let result = match format {
        Format::Jsonl => session.jsonl(reader, false),
        Format::Csv => session.csv(reader, &a.action_column),
    };
    eprintln!("{}", session.stats.summary());
    result.with_context(|| name)
}

fn settings(a: &MonitorArgs, plan: &FailureAwarePlan) -> anyhow::Result<StreamSettings> {
    let mut monitor: Monitor = a.monitor.parse()?;
    if let Monitor::Online { window_s, .. } = &mut monitor {
        *window_s = a
            .window
            .or(plan.manifest().monitor_window_s)
            .unwrap_or(*window_s);
    } else if a.window.is_some() {
        bail!("--window needs --monitor online");
    }
    let online_kinds = crate::cmd_plan::parse_kinds(&a.online_kinds)?;
    if online_kinds.is_some() && monitor == Monitor::End {
        bail!("--online-kinds needs --monitor online");
    }
    Ok(StreamSettings {
        monitor,
        rate_hz: a.rate,
        confirm: a.confirm,
        online_kinds,
    })
}

/// One message of the JSON-lines protocol.
#[derive(Debug, PartialEq)]
enum Message {
    Start(String),
    State(Vec<f64>),
    End(Option<String>),
}

/// Parses one line; `None` for a blank line.
fn parse_message(line: &str) -> anyhow::Result<Option<Message>> {
    if line.trim().is_empty() {
        return Ok(None);
    }
    let v: Value = serde_json::from_str(line).context("not a JSON object")?;
    let Value::Object(map) = v else {
        bail!("not a JSON object");
    };
    let mut it = map.into_iter();
    let (Some((key, value)), None) = (it.next(), it.next()) else {
        bail!("expected one key (start, state or end)");
    };
    Ok(Some(match (key.as_str(), value) {
        ("start", Value::String(s)) => Message::Start(s),
        ("state", Value::Array(xs)) => Message::State(
            xs.iter()
                .enumerate()
                .map(|(i, x)| {
                    x.as_f64()
                        .with_context(|| format!("state value {i} is {x}, not a number"))
                })
                .collect::<anyhow::Result<_>>()?,
        ),
        ("end", Value::String(s)) => Message::End(Some(s)),
        ("end", Value::Bool(true)) => Message::End(None),
        (k @ ("start" | "state" | "end"), v) => bail!("`{k}` cannot be {v}"),
        (k, _) => bail!("unknown key `{k}` (expected start, state or end)"),
    }))
}

/// Counts and times, for the summary on stderr.
#[derive(Debug, Default)]
struct Stats {
    rows: u64,
    actions: u64,
    alarms: u64,
    failures: u64,
    row_time: Duration,
    end_time: Duration,
}

impl Stats {
    fn summary(&self) -> String {
        let per = |t: Duration, n: u64| {
            if n == 0 {
                "-".to_string()
            } else {
                format!("{:.1} us", t.as_secs_f64() * 1e6 / n as f64)
            }
        };
        format!(
            "monitor: {} actions ({} judged failed), {} alarms, {} rows; per row {}, per end check {}",
            self.actions,
            self.failures,
            self.alarms,
            self.rows,
            per(self.row_time, self.rows),
            per(self.end_time, self.actions)
        )
    }
}

/// A monitor and where its events go.
struct Session<W: Write> {
    monitor: StreamMonitor,
    out: W,
    stats: Stats,
}

impl<W: Write> Session<W> {
    fn new(monitor: StreamMonitor, out: W) -> Self {
        Self {
            monitor,
            out,
            stats: Stats::default(),
        }
    }

    fn emit(&mut self, v: &Value) -> anyhow::Result<()> {
        serde_json::to_writer(&mut self.out, v)?;
        self.out.write_all(b"\n")?;
        self.out.flush()?;
        Ok(())
    }

    /// Writes `{"event": EVENT, ...the fields of value}`, the event first for a reader's eye.
    fn emit_event(&mut self, event: &str, value: Value) -> anyhow::Result<()> {
        let fields = serde_json::to_string(&value)?;
        let rest = fields.strip_prefix('{').unwrap_or(&fields);
        writeln!(self.out, "{{\"event\":\"{event}\",{rest}")?;
        self.out.flush()?;
        Ok(())
    }

    fn handle(&mut self, msg: Message) -> anyhow::Result<()> {
        match msg {
            Message::Start(name) => self.monitor.start(&name)?,
            Message::State(row) => self.row(&row)?,
            Message::End(name) => {
                if let (Some(n), Some(r)) = (&name, self.monitor.running()) {
                    if n != r {
                        bail!("`end` names `{n}`, but `{r}` is running");
                    }
                }
                self.end()?;
            }
        }
        Ok(())
    }

    fn row(&mut self, row: &[f64]) -> anyhow::Result<()> {
        let t = Instant::now();
        let alarm = self.monitor.push(row)?;
        self.stats.row_time += t.elapsed();
        self.stats.rows += 1;
        if let Some(a) = alarm {
            self.stats.alarms += 1;
            self.emit_event("alarm", serde_json::to_value(&a)?)?;
        }
        Ok(())
    }

    fn end(&mut self) -> anyhow::Result<()> {
        let t = Instant::now();
        let check = self.monitor.end()?;
        self.stats.end_time += t.elapsed();
        self.stats.actions += 1;
        self.stats.failures += u64::from(!check.success);
        self.emit_event("verdict", serde_json::to_value(&check)?)
    }

    /// Reads JSON lines; with `answer_errors` (a socket session) a bad line is answered with an
    /// error event and skipped, otherwise it ends the session with an error naming the line.
    fn jsonl(&mut self, reader: impl BufRead, answer_errors: bool) -> anyhow::Result<()> {
        for (k, line) in reader.lines().enumerate() {
            let line = line.with_context(|| format!("line {}", k + 1))?;
            let r = parse_message(&line).and_then(|m| m.map_or(Ok(()), |m| self.handle(m)));
            match r {
                Ok(()) => {}
                Err(e) if answer_errors => self.emit(&json!({
                    "event": "error", "line": k + 1, "message": crate::error_chain(&e),
                }))?,
                Err(e) => return Err(e.context(format!("line {}", k + 1))),
            }
        }
        match self.monitor.running() {
            Some(r) if !answer_errors => {
                bail!("the input ended while `{r}` was running (no `end`)")
            }
            _ => Ok(()),
        }
    }

    /// Reads CSV with an `action` column (see the command's help).
    fn csv(&mut self, reader: impl BufRead, action_column: &str) -> anyhow::Result<()> {
        let mut lines = reader.lines();
        let header = lines
            .next()
            .context("the input is empty (no CSV header)")??;
        let layout = CsvLayout::new(&header, action_column, &self.monitor.input_names())
            .context("line 1 (the header)")?;
        for (k, line) in lines.enumerate() {
            let n = k + 2;
            let line = line.with_context(|| format!("line {n}"))?;
            if line.trim().is_empty() {
                continue;
            }
            let (action, row) = layout.parse(&line).with_context(|| format!("line {n}"))?;
            self.csv_row(action, &row)
                .with_context(|| format!("line {n}"))?;
        }
        if self.monitor.running().is_some() {
            self.end()?;
        }
        Ok(())
    }

    fn csv_row(&mut self, action: &str, row: &[f64]) -> anyhow::Result<()> {
        if self.monitor.running() != Some(action).filter(|a| !a.is_empty()) {
            if self.monitor.running().is_some() {
                self.end()?;
            }
            if !action.is_empty() {
                self.monitor.start(action)?;
            }
        }
        if !action.is_empty() {
            self.row(row)?;
        }
        Ok(())
    }
}

/// Where each input column is in a CSV line.
#[derive(Debug)]
struct CsvLayout {
    action: usize,
    inputs: Vec<usize>,
    width: usize,
}

impl CsvLayout {
    fn new(header: &str, action_column: &str, names: &[String]) -> anyhow::Result<Self> {
        let cols: Vec<&str> = header.split(',').map(str::trim).collect();
        let find = |name: &str| cols.iter().position(|c| *c == name);
        let action = find(action_column)
            .with_context(|| format!("no `{action_column}` column (see --action-column)"))?;
        let missing: Vec<&str> = names
            .iter()
            .filter(|n| find(n).is_none())
            .map(String::as_str)
            .collect();
        if !missing.is_empty() {
            bail!(
                "missing input columns: {} (the plan reads {})",
                missing.join(", "),
                names.join(", ")
            );
        }
        Ok(Self {
            action,
            inputs: names.iter().filter_map(|n| find(n)).collect(),
            width: cols.len(),
        })
    }

    fn parse<'l>(&self, line: &'l str) -> anyhow::Result<(&'l str, Vec<f64>)> {
        let fields: Vec<&str> = line.split(',').map(str::trim).collect();
        if fields.len() != self.width {
            bail!("{} fields, the header has {}", fields.len(), self.width);
        }
        let action = fields[self.action];
        if action.is_empty() {
            return Ok((action, Vec::new()));
        }
        let row = self
            .inputs
            .iter()
            .map(|&i| {
                fields[i]
                    .parse::<f64>()
                    .with_context(|| format!("field {} is `{}`, not a number", i + 1, fields[i]))
            })
            .collect::<anyhow::Result<_>>()?;
        Ok((action, row))
    }
}

/// Serves sessions on a Unix socket, one thread per connection, until killed.
#[cfg(unix)]
fn serve(path: &Path, plan: Arc<FailureAwarePlan>, settings: StreamSettings) -> anyhow::Result<()> {
    use std::os::unix::net::{UnixListener, UnixStream};
    if path.exists() {
        // A socket left by a monitor that was killed is replaced; a live one, or any other
        // file, is not.
        let stale = std::fs::metadata(path).is_ok_and(|m| {
            use std::os::unix::fs::FileTypeExt;
            m.file_type().is_socket()
        }) && UnixStream::connect(path).is_err();
        if !stale {
            bail!(
                "{} exists (a running monitor, or another file)",
                path.display()
            );
        }
        std::fs::remove_file(path).with_context(|| format!("removing {}", path.display()))?;
    }
    let listener =
        UnixListener::bind(path).with_context(|| format!("cannot listen on {}", path.display()))?;
    eprintln!("monitor: listening on {}", path.display());
    for conn in listener.incoming() {
        let conn = conn.context("accepting a connection")?;
        let monitor = StreamMonitor::new(plan.clone(), settings.clone())?;
        std::thread::spawn(move || {
            let reader = match conn.try_clone() {
                Ok(c) => BufReader::new(c),
                Err(e) => return eprintln!("monitor: connection: {e}"),
            };
            let mut session = Session::new(monitor, conn);
            if let Err(e) = session.jsonl(reader, true) {
                eprintln!("monitor: session ended: {}", crate::error_chain(&e));
            }
            eprintln!("{}", session.stats.summary());
        });
    }
    Ok(())
}

#[cfg(not(unix))]
fn serve(_: &Path, _: Arc<FailureAwarePlan>, _: StreamSettings) -> anyhow::Result<()> {
    bail!("--socket needs a Unix system");
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn messages_parse_and_bad_ones_say_why() {
        assert_eq!(
            parse_message(r#"{"start": "pick"}"#).unwrap(),
            Some(Message::Start("pick".into()))
        );
        assert_eq!(
            parse_message(r#"{"state": [1, 2.5]}"#).unwrap(),
            Some(Message::State(vec![1.0, 2.5]))
        );
        assert_eq!(
            parse_message(r#"{"end": true}"#).unwrap(),
            Some(Message::End(None))
        );
        assert_eq!(parse_message("  ").unwrap(), None);
        for (line, why) in [
            (r#"{"stat": [1]}"#, "unknown key `stat`"),
            (r#"{"state": [1, "x"]}"#, "state value 1 is \"x\""),
            (r#"{"start": "a", "end": true}"#, "expected one key"),
            (r#"{"end": false}"#, "`end` cannot be false"),
            ("[1, 2]", "not a JSON object"),
            ("{", "not a JSON object"),
        ] {
            let e = format!("{:#}", parse_message(line).unwrap_err());
            assert!(e.contains(why), "{line}: {e}");
        }
    }

    #[test]
    fn csv_columns_are_found_by_name_in_any_order() {
        let names = vec!["a".to_string(), "b".to_string()];
        let l = CsvLayout::new("t,b,action,a", "action", &names).unwrap();
        assert_eq!(l.parse("0.1,2,pick,1").unwrap(), ("pick", vec![1.0, 2.0]));
        assert_eq!(l.parse("0.1,2,,1").unwrap().0, "");
        let e = format!("{:#}", l.parse("0.1,x,pick,1").unwrap_err());
        assert!(e.contains("field 2 is `x`"), "{e}");
        assert!(l.parse("0.1,2,pick").is_err());
        let e = format!(
            "{:#}",
            CsvLayout::new("t,b,action", "action", &names).unwrap_err()
        );
        assert!(e.contains("missing input columns: a"), "{e}");
        assert!(CsvLayout::new("a,b", "action", &names).is_err());
    }
}
