//! Time-stamped multi-DoF trajectories, their CSV form, finite differences and angle helpers.

use std::fmt::Write as _;
use std::path::Path;

use crate::error::{DmpError, Result};

/// A sampled motion: strictly increasing times and one position vector per time.
///
/// Demos go in ([`crate::Dmp::fit`]) and rollouts come out ([`crate::Dmp::rollout`]) as
/// trajectories, so a rollout can be written, plotted or even refitted like a demo. The CSV form
/// is a header `t,<dof>,<dof>,...` followed by one row per sample.
///
/// ```
/// use planguard_dmp::Trajectory;
/// let tr = Trajectory::new(vec!["x".into()], vec![0.0, 0.5, 1.0], vec![vec![0.0], vec![0.4], vec![1.0]])?;
/// assert_eq!(tr.len(), 3);
/// assert_eq!(tr.duration(), 1.0);
/// assert_eq!(tr.column(0), vec![0.0, 0.4, 1.0]);
/// # Ok::<(), planguard_dmp::DmpError>(())
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct Trajectory {
    names: Vec<String>,
    times: Vec<f64>,
    samples: Vec<Vec<f64>>,
    source: String,
}

impl Trajectory {
    /// Builds a trajectory from DoF names, times and samples (one row of `names.len()` values per
    /// time), checking that it is well formed: at least one sample, unique non-empty names (none
    /// called `t`), rows of equal length, finite values and strictly increasing times.
    pub fn new(names: Vec<String>, times: Vec<f64>, samples: Vec<Vec<f64>>) -> Result<Self> {
        Self::with_source(names, times, samples, "<memory>")
    }

    /// Like [`Trajectory::new`], with a label (e.g. a file name) used in error messages.
    pub fn with_source(
        names: Vec<String>,
        times: Vec<f64>,
        samples: Vec<Vec<f64>>,
        source: impl Into<String>,
    ) -> Result<Self> {
        let source = source.into();
        let bad = |message: String| DmpError::InvalidTrajectory {
            source_name: source.clone(),
            message,
        };
        check_names(&names).map_err(bad)?;
        if times.is_empty() {
            return Err(DmpError::TooFewSamples {
                source_name: source,
                found: 0,
                needed: 1,
                why: "a trajectory needs samples",
            });
        }
        if times.len() != samples.len() {
            return Err(bad(format!(
                "{} times but {} samples",
                times.len(),
                samples.len()
            )));
        }
        for (k, (t, row)) in times.iter().zip(&samples).enumerate() {
            if !t.is_finite() {
                return Err(bad(format!("time of sample {k} is not finite ({t})")));
            }
            if row.len() != names.len() {
                return Err(bad(format!(
                    "sample {k} has {} values, expected {}",
                    row.len(),
                    names.len()
                )));
            }
            if let Some(d) = row.iter().position(|v| !v.is_finite()) {
                return Err(bad(format!(
                    "sample {k}, `{}` is not finite ({})",
                    names[d], row[d]
                )));
            }
            if k > 0 && *t <= times[k - 1] {
                return Err(bad(format!(
                    "time of sample {k} ({t}) is not greater than the previous ({})",
                    times[k - 1]
                )));
            }
        }
        Ok(Self {
            names,
            times,
            samples,
            source,
        })
    }

    /// The DoF names, in column order.
    pub fn names(&self) -> &[String] {
        &self.names
    }

    /// The time stamps in seconds (strictly increasing; need not start at 0).
    pub fn times(&self) -> &[f64] {
        &self.times
    }

    /// The samples: one row of positions per time stamp.
    pub fn samples(&self) -> &[Vec<f64>] {
        &self.samples
    }

    /// Where this trajectory came from (a file name, or a label), for messages.
    pub fn source(&self) -> &str {
        &self.source
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.times.len()
    }

    /// Always false: a trajectory has at least one sample (kept for API symmetry with `len`).
    pub fn is_empty(&self) -> bool {
        self.times.is_empty()
    }

    /// Number of degrees of freedom (columns besides `t`).
    pub fn dof(&self) -> usize {
        self.names.len()
    }

    /// Last time minus first time, in seconds.
    pub fn duration(&self) -> f64 {
        self.times[self.times.len() - 1] - self.times[0]
    }

    /// The values of DoF `d` over time (panics if `d >= dof()`; use [`Trajectory::index_of`] to
    /// look a name up safely).
    pub fn column(&self, d: usize) -> Vec<f64> {
        self.samples.iter().map(|r| r[d]).collect()
    }

    /// The column index of DoF `name`, or an error listing the known names.
    pub fn index_of(&self, name: &str) -> Result<usize> {
        self.names
            .iter()
            .position(|n| n == name)
            .ok_or_else(|| DmpError::UnknownDof {
                name: name.to_string(),
                known: self.names.clone(),
            })
    }

    /// Linear interpolation of the positions at time `t` (clamped to the first/last sample).
    /// Useful to compare trajectories sampled on different time grids.
    pub fn sample_at(&self, t: f64) -> Vec<f64> {
        let n = self.times.len();
        if t <= self.times[0] {
            return self.samples[0].clone();
        }
        if t >= self.times[n - 1] {
            return self.samples[n - 1].clone();
        }
        // First index with times[i] > t; t lies in [times[i-1], times[i]).
        let i = self.times.partition_point(|&s| s <= t);
        let (t0, t1) = (self.times[i - 1], self.times[i]);
        let u = (t - t0) / (t1 - t0);
        self.samples[i - 1]
            .iter()
            .zip(&self.samples[i])
            .map(|(a, b)| a + u * (b - a))
            .collect()
    }

    /// The samples `range` (by index) as a new trajectory, e.g. one action's fragment of an
    /// episode. Times are kept (the fit shifts them to start at 0).
    pub fn slice(&self, range: std::ops::Range<usize>) -> Result<Self> {
        if range.start >= range.end || range.end > self.len() {
            return Err(DmpError::InvalidArgument {
                what: "slice range",
                message: format!(
                    "{}..{} is empty or outside the {} samples of `{}`",
                    range.start,
                    range.end,
                    self.len(),
                    self.source
                ),
            });
        }
        Self::with_source(
            self.names.clone(),
            self.times[range.clone()].to_vec(),
            self.samples[range.clone()].to_vec(),
            format!("{}[{}..{}]", self.source, range.start, range.end),
        )
    }

    /// The columns `names`, in that order, as a new trajectory (e.g. the base pose or the arm
    /// joints out of a full observation).
    pub fn select<S: AsRef<str>>(&self, names: &[S]) -> Result<Self> {
        let idx = names
            .iter()
            .map(|n| self.index_of(n.as_ref()))
            .collect::<Result<Vec<_>>>()?;
        Self::with_source(
            names.iter().map(|n| n.as_ref().to_string()).collect(),
            self.times.clone(),
            self.samples
                .iter()
                .map(|r| idx.iter().map(|&d| r[d]).collect())
                .collect(),
            self.source.clone(),
        )
    }

    /// Returns a copy whose columns named in `angular` are unwrapped: multiples of 2 pi are added
    /// so that no step between consecutive samples exceeds pi (see [`unwrap_angles`]).
    pub fn unwrapped(&self, angular: &[String]) -> Result<Self> {
        let mut out = self.clone();
        for name in angular {
            let d = self.index_of(name)?;
            let mut col = self.column(d);
            unwrap_angles(&mut col);
            for (row, v) in out.samples.iter_mut().zip(col) {
                row[d] = v;
            }
        }
        Ok(out)
    }

    /// Parses CSV text (`t` first, then one column per DoF, header required). `source` names the
    /// text in error messages (e.g. the file name).
    pub fn parse_csv(text: &str, source: &Path) -> Result<Self> {
        let path = source.to_path_buf();
        let mut lines = text
            .lines()
            .enumerate()
            .map(|(i, l)| (i + 1, l.trim()))
            .filter(|(_, l)| !l.is_empty());
        let (header_line, header) = lines.next().ok_or(DmpError::CsvNoHeader {
            path: path.clone(),
            line: None,
        })?;
        let names: Vec<String> = header.split(',').map(|s| s.trim().to_string()).collect();
        if names.iter().all(|n| n.parse::<f64>().is_ok()) {
            return Err(DmpError::CsvNoHeader {
                path,
                line: Some(header_line),
            });
        }
        let bad_header = |message: String| DmpError::CsvBadHeader {
            path: path.clone(),
            line: header_line,
            message,
        };
        if names[0] != "t" {
            return Err(bad_header(format!(
                "the first column must be `t` (time in seconds), found `{}`",
                names[0]
            )));
        }
        let dof_names = names[1..].to_vec();
        check_names(&dof_names).map_err(bad_header)?;

        let mut times = Vec::new();
        let mut samples = Vec::new();
        for (line, l) in lines {
            let fields: Vec<&str> = l.split(',').map(str::trim).collect();
            if fields.len() != names.len() {
                return Err(DmpError::CsvRagged {
                    path,
                    line,
                    found: fields.len(),
                    expected: names.len(),
                });
            }
            let mut row = Vec::with_capacity(fields.len());
            for (field, column) in fields.iter().zip(&names) {
                let v: f64 = field.parse().map_err(|_| DmpError::CsvNotANumber {
                    path: path.clone(),
                    line,
                    column: column.clone(),
                    value: field.to_string(),
                })?;
                if !v.is_finite() {
                    return Err(DmpError::CsvNonFinite {
                        path,
                        line,
                        column: column.clone(),
                        value: field.to_string(),
                    });
                }
                row.push(v);
            }
            let t = row.remove(0);
            if let Some(&prev) = times.last() {
                if t <= prev {
                    return Err(DmpError::CsvTimeNotIncreasing {
                        path,
                        line,
                        previous: prev,
                        found: t,
                    });
                }
            }
            times.push(t);
            samples.push(row);
        }
        if times.len() < 2 {
            return Err(DmpError::TooFewSamples {
                source_name: path.display().to_string(),
                found: times.len(),
                needed: 2,
                why: "a motion needs a start and an end",
            });
        }
        Self::with_source(dof_names, times, samples, path.display().to_string())
    }

    /// Reads a CSV file (see [`Trajectory::parse_csv`]).
    pub fn read_csv(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| DmpError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::parse_csv(&text, path)
    }

    /// The CSV text: header `t,<names>` then one row per sample. Numbers are printed in Rust's
    /// shortest round-trip form, so reading the file back gives the same bits.
    pub fn to_csv_string(&self) -> String {
        let mut s = String::from("t");
        for n in &self.names {
            s.push(',');
            s.push_str(n);
        }
        s.push('\n');
        for (t, row) in self.times.iter().zip(&self.samples) {
            let _ = write!(s, "{t}");
            for v in row {
                let _ = write!(s, ",{v}");
            }
            s.push('\n');
        }
        s
    }

    /// Writes the CSV file atomically (temporary file in the same directory, then rename), so
    /// readers never see a half-written file.
    pub fn write_csv(&self, path: impl AsRef<Path>) -> Result<()> {
        write_atomic(path.as_ref(), self.to_csv_string().as_bytes())
    }
}

fn check_names(names: &[String]) -> std::result::Result<(), String> {
    if names.is_empty() {
        return Err("no degree-of-freedom column".into());
    }
    for (i, n) in names.iter().enumerate() {
        if n.is_empty() {
            return Err(format!("column {} has an empty name", i + 1));
        }
        if n == "t" {
            return Err("`t` is reserved for time and may appear only once, first".into());
        }
        if n.contains(',') || n.contains('\n') {
            return Err(format!("name `{n}` contains a comma or newline"));
        }
        if names[..i].contains(n) {
            return Err(format!("duplicate column `{n}`"));
        }
    }
    Ok(())
}

/// [`planguard_util::write_atomic`] with this crate's error.
pub(crate) fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    planguard_util::write_atomic(path, bytes).map_err(|e| DmpError::Io {
        path: e.path().to_path_buf(),
        source: e.into_io(),
    })
}

/// Wraps an angle to (-pi, pi] (the one definition, [`planguard_util::wrap_angle`]).
///
/// ```
/// use planguard_dmp::wrap_angle;
/// assert!((wrap_angle(3.5) - (3.5 - 2.0 * std::f64::consts::PI)).abs() < 1e-12);
/// assert_eq!(wrap_angle(std::f64::consts::PI), std::f64::consts::PI);
/// ```
pub use planguard_util::wrap_angle;

/// Unwraps a sequence of angles in place: adds multiples of 2 pi so that consecutive values never
/// differ by more than pi. A yaw recorded as 3.1, -3.1 becomes 3.1, 3.183..., so a DMP fitted to
/// it turns a little instead of spinning almost a full turn the other way.
///
/// ```
/// use planguard_dmp::unwrap_angles;
/// let mut yaw = vec![3.0, -3.0, -2.9];
/// unwrap_angles(&mut yaw);
/// assert!((yaw[1] - (2.0 * std::f64::consts::PI - 3.0)).abs() < 1e-12);
/// ```
pub fn unwrap_angles(angles: &mut [f64]) {
    for k in 1..angles.len() {
        let prev = angles[k - 1];
        angles[k] = prev + wrap_angle(angles[k] - prev);
    }
}

/// The 2 pi representative of angle `a` closest to `reference`.
pub fn nearest_equivalent_angle(a: f64, reference: f64) -> f64 {
    reference + wrap_angle(a - reference)
}

/// Velocities and accelerations of a sampled signal by finite differences on a possibly
/// non-uniform time grid: second-order central differences inside, and explicit second-order
/// one-sided differences at the first and last sample (no zero padding, no assumption that the
/// motion starts or ends at rest). With two samples the velocity is the secant and the
/// acceleration zero. Returns `(velocity, acceleration)`.
pub fn finite_differences(times: &[f64], y: &[f64]) -> (Vec<f64>, Vec<f64>) {
    let n = y.len();
    let mut v = vec![0.0; n];
    let mut a = vec![0.0; n];
    if n < 2 {
        return (v, a);
    }
    if n == 2 {
        let s = (y[1] - y[0]) / (times[1] - times[0]);
        return (vec![s, s], a);
    }
    // Three-point stencil around centre sample c using samples c-1, c, c+1.
    let stencil = |c: usize| {
        let h1 = times[c] - times[c - 1];
        let h2 = times[c + 1] - times[c];
        let (ym, y0, yp) = (y[c - 1], y[c], y[c + 1]);
        let acc = 2.0 * (ym / (h1 * (h1 + h2)) - y0 / (h1 * h2) + yp / (h2 * (h1 + h2)));
        (h1, h2, acc)
    };
    for c in 1..n - 1 {
        let (h1, h2, acc) = stencil(c);
        v[c] = -h2 / (h1 * (h1 + h2)) * y[c - 1]
            + (h2 - h1) / (h1 * h2) * y[c]
            + h1 / (h2 * (h1 + h2)) * y[c + 1];
        a[c] = acc;
    }
    // First sample: one-sided second-order derivative of the parabola through samples 0, 1, 2.
    let (h1, h2, acc0) = stencil(1);
    v[0] = -(2.0 * h1 + h2) / (h1 * (h1 + h2)) * y[0] + (h1 + h2) / (h1 * h2) * y[1]
        - h1 / (h2 * (h1 + h2)) * y[2];
    // The parabola's second derivative is constant; extrapolate linearly with the next stencil
    // when there is one, for a second-order accurate end acceleration.
    a[0] = if n >= 4 {
        let (_, _, acc1) = stencil(2);
        let (t0, t1, t2) = (times[0], times[1], times[2]);
        acc0 + (acc0 - acc1) * (t1 - t0) / (t2 - t1)
    } else {
        acc0
    };
    // Last sample: mirror of the above with samples n-3, n-2, n-1.
    let (h1, h2, accl) = stencil(n - 2);
    v[n - 1] = h2 / (h1 * (h1 + h2)) * y[n - 3] - (h1 + h2) / (h1 * h2) * y[n - 2]
        + (2.0 * h2 + h1) / (h2 * (h1 + h2)) * y[n - 1];
    a[n - 1] = if n >= 4 {
        let (_, _, accp) = stencil(n - 3);
        let (tm, tl, tn) = (times[n - 3], times[n - 2], times[n - 1]);
        accl + (accl - accp) * (tn - tl) / (tl - tm)
    } else {
        accl
    };
    (v, a)
}

/// Positions, velocities and accelerations of a noisy sampled signal by local quadratic least
/// squares (a Savitzky-Golay filter that works on non-uniform grids): at each sample, a parabola
/// is fitted to the samples within `window / 2` seconds on either side (at least the 5 nearest
/// samples), and its value, slope and curvature there are returned. Near the ends the window
/// is one-sided, so the end state is estimated from the data, not assumed at rest. Exact for
/// quadratics. Returns `(position, velocity, acceleration)`.
pub fn smoothed_derivatives(
    times: &[f64],
    y: &[f64],
    window: f64,
) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let n = y.len();
    let half = 0.5 * window;
    let min_pts = 5.min(n);
    let mut pos = vec![0.0; n];
    let mut vel = vec![0.0; n];
    let mut acc = vec![0.0; n];
    let (mut lo, mut hi) = (0usize, 0usize); // window [lo, hi)
    for k in 0..n {
        let tk = times[k];
        while lo < k && tk - times[lo] > half {
            lo += 1;
        }
        if hi < k + 1 {
            hi = k + 1;
        }
        while hi < n && times[hi] - tk <= half {
            hi += 1;
        }
        let (mut a, mut b) = (lo, hi);
        while b - a < min_pts {
            // Grow towards the nearer side that still has samples.
            let left = if a > 0 {
                tk - times[a - 1]
            } else {
                f64::INFINITY
            };
            let right = if b < n { times[b] - tk } else { f64::INFINITY };
            if left <= right {
                a -= 1;
            } else {
                b += 1;
            }
        }
        // Normal equations of y ~ c0 + c1 u + c2 u^2, u = t - tk (scaled for conditioning).
        let scale = (times[b - 1] - times[a]).max(1e-12);
        let mut m = [[0.0f64; 3]; 3];
        let mut r = [0.0f64; 3];
        for j in a..b {
            let u = (times[j] - tk) / scale;
            let p = [1.0, u, u * u];
            for i in 0..3 {
                r[i] += p[i] * y[j];
                for l in 0..3 {
                    m[i][l] += p[i] * p[l];
                }
            }
        }
        let c = solve3(m, r);
        pos[k] = c[0];
        vel[k] = c[1] / scale;
        acc[k] = 2.0 * c[2] / (scale * scale);
    }
    (pos, vel, acc)
}

/// Solves a 3x3 linear system by Gaussian elimination with partial pivoting (singular systems,
/// which need fewer than 3 distinct times, give the zero-curvature solution).
fn solve3(mut m: [[f64; 3]; 3], mut r: [f64; 3]) -> [f64; 3] {
    for col in 0..3 {
        let piv = (col..3)
            .max_by(|&i, &j| m[i][col].abs().total_cmp(&m[j][col].abs()))
            .unwrap_or(col);
        m.swap(col, piv);
        r.swap(col, piv);
        if m[col][col].abs() < 1e-300 {
            continue;
        }
        for row in col + 1..3 {
            let f = m[row][col] / m[col][col];
            let pivot_row = m[col];
            for (dst, src) in m[row].iter_mut().zip(pivot_row).skip(col) {
                *dst -= f * src;
            }
            r[row] -= f * r[col];
        }
    }
    let mut x = [0.0; 3];
    for i in (0..3).rev() {
        let mut s = r[i];
        for l in i + 1..3 {
            s -= m[i][l] * x[l];
        }
        x[i] = if m[i][i].abs() < 1e-300 {
            0.0
        } else {
            s / m[i][i]
        };
    }
    x
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<Trajectory> {
        Trajectory::parse_csv(text, Path::new("demo.csv"))
    }

    #[test]
    fn finite_differences_exact_for_quadratics_on_nonuniform_grid() {
        let times = [0.0, 0.1, 0.25, 0.3, 0.5, 0.8];
        let y: Vec<f64> = times.iter().map(|t| 1.0 + 2.0 * t + 3.0 * t * t).collect();
        let (v, a) = finite_differences(&times, &y);
        for (k, t) in times.iter().enumerate() {
            assert!((v[k] - (2.0 + 6.0 * t)).abs() < 1e-9, "v[{k}] = {}", v[k]);
            assert!((a[k] - 6.0).abs() < 1e-8, "a[{k}] = {}", a[k]);
        }
    }

    #[test]
    fn finite_differences_end_state_is_not_assumed_at_rest() {
        // A fragment cut mid-motion: constant velocity 2 everywhere, including the ends.
        let times: Vec<f64> = (0..10).map(|k| k as f64 * 0.1).collect();
        let y: Vec<f64> = times.iter().map(|t| 2.0 * t).collect();
        let (v, a) = finite_differences(&times, &y);
        assert!((v[0] - 2.0).abs() < 1e-12 && (v[9] - 2.0).abs() < 1e-12);
        assert!(a.iter().all(|x| x.abs() < 1e-9));
    }

    #[test]
    fn smoothed_derivatives_exact_for_quadratics_and_reduce_noise() {
        let times: Vec<f64> = (0..200)
            .map(|k| k as f64 * 0.01 + if k % 3 == 0 { 0.002 } else { 0.0 })
            .collect();
        let y: Vec<f64> = times.iter().map(|t| 1.0 - t + 0.5 * t * t).collect();
        let (p, v, a) = smoothed_derivatives(&times, &y, 0.1);
        for (k, t) in times.iter().enumerate() {
            assert!((p[k] - y[k]).abs() < 1e-9);
            assert!((v[k] - (t - 1.0)).abs() < 1e-7, "v[{k}] {}", v[k]);
            assert!((a[k] - 1.0).abs() < 1e-5, "a[{k}] {}", a[k]);
        }
        // Deterministic +-1 mm alternating noise: exact differences see +-40 m/s^2.
        let noisy: Vec<f64> = y
            .iter()
            .enumerate()
            .map(|(k, v)| v + if k % 2 == 0 { 1e-3 } else { -1e-3 })
            .collect();
        let (_, a_fd) = finite_differences(&times, &noisy);
        let (_, _, a_sm) = smoothed_derivatives(&times, &noisy, 0.2);
        let worst = |a: &[f64]| {
            a[20..180]
                .iter()
                .map(|x| (x - 1.0).abs())
                .fold(0.0, f64::max)
        };
        assert!(
            worst(&a_fd) > 20.0 && worst(&a_sm) < 1.0,
            "{} {}",
            worst(&a_fd),
            worst(&a_sm)
        );
    }

    #[test]
    fn csv_roundtrip_is_bit_exact() {
        let tr = Trajectory::new(
            vec!["x".into(), "yaw".into()],
            vec![0.0, 0.1, 0.30000000000000004],
            vec![
                vec![1.0 / 3.0, -0.0],
                vec![2.5e-300, 1e300],
                vec![-7.1, 0.1],
            ],
        )
        .unwrap();
        let back = parse(&tr.to_csv_string()).unwrap();
        assert_eq!(back.times(), tr.times());
        assert_eq!(back.samples(), tr.samples());
    }

    #[test]
    fn csv_errors_name_the_line() {
        let e = parse("").unwrap_err();
        assert!(matches!(e, DmpError::CsvNoHeader { line: None, .. }), "{e}");
        let e = parse("0,1\n0.1,2\n").unwrap_err();
        assert!(
            matches!(e, DmpError::CsvNoHeader { line: Some(1), .. }),
            "{e}"
        );
        let e = parse("t,x\n0,1\n0.1,2,3\n").unwrap_err();
        assert!(
            matches!(
                e,
                DmpError::CsvRagged {
                    line: 3,
                    found: 3,
                    expected: 2,
                    ..
                }
            ),
            "{e}"
        );
        let e = parse("t,x\n0,1\n0.1,NaN\n").unwrap_err();
        assert!(matches!(e, DmpError::CsvNonFinite { line: 3, .. }), "{e}");
        assert!(
            e.to_string().contains("demo.csv: line 3, column `x`"),
            "{e}"
        );
        let e = parse("t,x\n0,1\n0.1,abc\n").unwrap_err();
        assert!(matches!(e, DmpError::CsvNotANumber { line: 3, .. }), "{e}");
        let e = parse("t,x\n0,1\n").unwrap_err();
        assert!(
            matches!(
                e,
                DmpError::TooFewSamples {
                    found: 1,
                    needed: 2,
                    ..
                }
            ),
            "{e}"
        );
        let e = parse("t,x\n0,1\n0.2,2\n0.2,3\n").unwrap_err();
        assert!(
            matches!(e, DmpError::CsvTimeNotIncreasing { line: 4, .. }),
            "{e}"
        );
        let e = parse("x,t\n0,1\n0.2,2\n").unwrap_err();
        assert!(matches!(e, DmpError::CsvBadHeader { line: 1, .. }), "{e}");
        let e = parse("t,x,x\n0,1,1\n0.2,2,2\n").unwrap_err();
        assert!(e.to_string().contains("duplicate column `x`"), "{e}");
    }

    #[test]
    fn csv_tolerates_crlf_spaces_and_blank_lines() {
        let tr = parse("t, x ,y\r\n0, 1, 2\r\n\r\n0.5,3,4\r\n").unwrap();
        assert_eq!(tr.names(), ["x", "y"]);
        assert_eq!(tr.samples()[1], vec![3.0, 4.0]);
    }

    #[test]
    fn unwrap_across_pi_removes_the_jump() {
        let mut yaw: Vec<f64> = (0..20).map(|k| wrap_angle(2.8 + 0.05 * k as f64)).collect();
        assert!(yaw.windows(2).any(|w| (w[1] - w[0]).abs() > 6.0));
        unwrap_angles(&mut yaw);
        for (k, v) in yaw.iter().enumerate() {
            assert!((v - (2.8 + 0.05 * k as f64)).abs() < 1e-12);
        }
    }

    #[test]
    fn slice_and_select_cut_fragments() {
        let tr = Trajectory::new(
            vec!["a".into(), "b".into(), "c".into()],
            vec![0.0, 1.0, 2.0, 3.0],
            (0..4)
                .map(|k| vec![k as f64, 10.0 * k as f64, -(k as f64)])
                .collect(),
        )
        .unwrap();
        let s = tr.slice(1..3).unwrap().select(&["c", "a"]).unwrap();
        assert_eq!(s.times(), [1.0, 2.0]);
        assert_eq!(s.names(), ["c", "a"]);
        assert_eq!(s.samples(), [vec![-1.0, 1.0], vec![-2.0, 2.0]]);
        assert!(tr.slice(2..2).is_err() && tr.slice(0..5).is_err());
        assert!(matches!(
            tr.select(&["zz"]),
            Err(DmpError::UnknownDof { .. })
        ));
    }

    #[test]
    fn sample_at_interpolates_and_clamps() {
        let tr = Trajectory::new(
            vec!["x".into()],
            vec![1.0, 2.0, 4.0],
            vec![vec![0.0], vec![1.0], vec![3.0]],
        )
        .unwrap();
        assert_eq!(tr.sample_at(0.0), vec![0.0]);
        assert_eq!(tr.sample_at(1.5), vec![0.5]);
        assert_eq!(tr.sample_at(3.0), vec![2.0]);
        assert_eq!(tr.sample_at(9.0), vec![3.0]);
    }
}
