//! Plain data types the networks consume: sequences, fixed-length windows, normalisation.
//!
//! The dataset crate is independent of this one; callers convert their episodes into these
//! row-major `f32` buffers, so the networks never depend on a file format.

use crate::error::{NnError, Result};
use serde::{Deserialize, Serialize};

/// A multivariate time series, row-major `[len, dim]`.
#[derive(Debug, Clone, PartialEq)]
pub struct Sequence {
    /// Row-major values, `len * dim` of them.
    pub data: Vec<f32>,
    /// Number of features per step.
    pub dim: usize,
}

impl Sequence {
    /// Checks that `data` holds whole rows of `dim` finite values.
    pub fn new(data: Vec<f32>, dim: usize) -> Result<Self> {
        if dim == 0 {
            return Err(NnError::Shape {
                what: "sequence".into(),
                expected: "feature dimension > 0".into(),
                found: "0".into(),
            });
        }
        if !data.len().is_multiple_of(dim) {
            return Err(NnError::Shape {
                what: "sequence".into(),
                expected: format!("a multiple of the feature dimension {dim}"),
                found: format!("{} values", data.len()),
            });
        }
        check_finite(&data, "sequence")?;
        Ok(Self { data, dim })
    }

    /// Number of time steps.
    pub fn len(&self) -> usize {
        self.data.len().checked_div(self.dim).unwrap_or(0)
    }

    /// True when the sequence has no steps.
    pub fn is_empty(&self) -> bool {
        self.data.is_empty()
    }

    /// The features of step `t`.
    pub fn row(&self, t: usize) -> &[f32] {
        &self.data[t * self.dim..(t + 1) * self.dim]
    }

    /// Steps `start..end` as a new sequence.
    pub fn slice(&self, start: usize, end: usize) -> Sequence {
        Sequence {
            data: self.data[start * self.dim..end * self.dim].to_vec(),
            dim: self.dim,
        }
    }
}

/// A fixed-length `[len, dim]` block of steps: the unit both networks classify.
#[derive(Debug, Clone, PartialEq)]
pub struct Window {
    /// Row-major values, `len * dim` of them.
    pub data: Vec<f32>,
    /// Number of steps.
    pub len: usize,
    /// Number of features per step.
    pub dim: usize,
}

impl Window {
    /// Checks the buffer size and finiteness.
    pub fn new(data: Vec<f32>, len: usize, dim: usize) -> Result<Self> {
        if data.len() != len * dim || len == 0 || dim == 0 {
            return Err(NnError::Shape {
                what: "window".into(),
                expected: format!("{len} x {dim} = {} values (both > 0)", len * dim),
                found: format!("{} values", data.len()),
            });
        }
        check_finite(&data, "window")?;
        Ok(Self { data, len, dim })
    }
}

/// Returns an error naming `what` if any value is NaN or infinite.
pub fn check_finite(data: &[f32], what: &str) -> Result<()> {
    match data.iter().position(|v| !v.is_finite()) {
        Some(index) => Err(NnError::NonFinite {
            what: what.to_string(),
            index,
        }),
        None => Ok(()),
    }
}

/// Resamples steps `start..end` of `seq` to exactly `len` steps by linear interpolation.
///
/// This is how a fragment (or one stage of it) of any duration becomes a Detect Model window: a
/// fragment of one step is repeated, a longer one is sampled at evenly spaced fractional steps
/// including both ends.
pub fn resample(seq: &Sequence, start: usize, end: usize, len: usize) -> Result<Window> {
    if start >= end || end > seq.len() {
        return Err(NnError::Shape {
            what: "resample range".into(),
            expected: format!("start < end <= {}", seq.len()),
            found: format!("{start}..{end}"),
        });
    }
    if len == 0 {
        return Err(NnError::Config {
            field: "window_len",
            reason: "must be > 0".into(),
        });
    }
    let n = end - start;
    let dim = seq.dim;
    let mut data = Vec::with_capacity(len * dim);
    for i in 0..len {
        let pos = if len == 1 || n == 1 {
            0.0
        } else {
            i as f64 * (n - 1) as f64 / (len - 1) as f64
        };
        let lo = pos.floor() as usize;
        let hi = (lo + 1).min(n - 1);
        let w = (pos - lo as f64) as f32;
        let a = seq.row(start + lo);
        let b = seq.row(start + hi);
        data.extend(a.iter().zip(b).map(|(x, y)| x + w * (y - x)));
    }
    Ok(Window { data, len, dim })
}

/// Start indices of the sliding windows of width `width` and stride `stride` over `len` steps.
///
/// The last window is aligned to the end so every step is covered; a sequence shorter than the
/// window gets one window at 0 (the caller pads it, see [`pad_to`]).
pub fn window_starts(len: usize, width: usize, stride: usize) -> Vec<usize> {
    if len <= width {
        return vec![0];
    }
    let stride = stride.max(1);
    let mut starts: Vec<usize> = (0..=len - width).step_by(stride).collect();
    if *starts.last().unwrap_or(&0) != len - width {
        starts.push(len - width);
    }
    starts
}

/// The sequence extended to at least `len` steps by repeating its last step.
pub fn pad_to(seq: &Sequence, len: usize) -> Sequence {
    let mut out = seq.clone();
    if let Some(last) = (!seq.is_empty()).then(|| seq.row(seq.len() - 1).to_vec()) {
        while out.len() < len {
            out.data.extend_from_slice(&last);
        }
    }
    out
}

/// Per-feature standardisation, stored inside every model so inputs need no preprocessing.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Normalizer {
    /// Per-feature mean.
    pub mean: Vec<f32>,
    /// Per-feature standard deviation (never below 1e-6; constant features get 1).
    pub std: Vec<f32>,
}

impl Normalizer {
    /// Statistics over all rows of the given row-major buffers of width `dim`.
    pub fn fit<'a>(rows: impl IntoIterator<Item = &'a [f32]>, dim: usize) -> Result<Self> {
        let mut sum = vec![0f64; dim];
        let mut sq = vec![0f64; dim];
        let mut n = 0usize;
        for buf in rows {
            if !buf.len().is_multiple_of(dim) {
                return Err(NnError::Shape {
                    what: "normaliser input".into(),
                    expected: format!("rows of {dim} features"),
                    found: format!("{} values", buf.len()),
                });
            }
            for row in buf.chunks_exact(dim) {
                for (j, &v) in row.iter().enumerate() {
                    sum[j] += v as f64;
                    sq[j] += v as f64 * v as f64;
                }
                n += 1;
            }
        }
        if n == 0 {
            return Err(NnError::Empty {
                what: "normaliser input (no rows)".into(),
            });
        }
        let mean: Vec<f32> = sum.iter().map(|s| (s / n as f64) as f32).collect();
        let std = sum
            .iter()
            .zip(&sq)
            .map(|(s, q)| {
                let m = s / n as f64;
                let var = (q / n as f64 - m * m).max(0.0);
                let sd = var.sqrt();
                if sd < 1e-6 {
                    1.0
                } else {
                    sd as f32
                }
            })
            .collect();
        Ok(Self { mean, std })
    }

    /// The identity normalisation of width `dim`.
    pub fn identity(dim: usize) -> Self {
        Self {
            mean: vec![0.0; dim],
            std: vec![1.0; dim],
        }
    }

    /// Feature dimension.
    pub fn dim(&self) -> usize {
        self.mean.len()
    }

    /// Standardises a row-major buffer of width `dim()` into a new buffer.
    pub fn apply(&self, data: &[f32]) -> Vec<f32> {
        let d = self.dim();
        let inv: Vec<f32> = self.std.iter().map(|s| 1.0 / s).collect();
        let mut out = vec![0f32; data.len() - data.len() % d.max(1)];
        for (o, row) in out.chunks_exact_mut(d).zip(data.chunks_exact(d)) {
            for j in 0..d {
                o[j] = (row[j] - self.mean[j]) * inv[j];
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn resample_keeps_endpoints_and_interpolates() {
        let seq = Sequence::new(vec![0.0, 10.0, 1.0, 20.0, 2.0, 30.0], 2).unwrap();
        let w = resample(&seq, 0, 3, 5).unwrap();
        assert_eq!(w.len, 5);
        assert_eq!(&w.data[0..2], &[0.0, 10.0]);
        assert_eq!(&w.data[2..4], &[0.5, 15.0]);
        assert_eq!(&w.data[8..10], &[2.0, 30.0]);
        let one = resample(&seq, 1, 2, 3).unwrap();
        assert_eq!(one.data, vec![1.0, 20.0, 1.0, 20.0, 1.0, 20.0]);
        assert!(resample(&seq, 2, 2, 3).is_err());
        assert!(resample(&seq, 0, 4, 3).is_err());
    }

    #[test]
    fn window_starts_cover_every_step() {
        assert_eq!(window_starts(10, 4, 3), vec![0, 3, 6]);
        assert_eq!(window_starts(11, 4, 3), vec![0, 3, 6, 7]);
        assert_eq!(window_starts(3, 4, 2), vec![0]);
    }

    #[test]
    fn sequence_rejects_ragged_and_nan() {
        assert!(Sequence::new(vec![1.0, 2.0, 3.0], 2).is_err());
        assert!(matches!(
            Sequence::new(vec![1.0, f32::NAN], 2),
            Err(NnError::NonFinite { index: 1, .. })
        ));
    }

    #[test]
    fn normalizer_standardises_and_handles_constant_features() {
        let data = [1.0f32, 5.0, 3.0, 5.0];
        let n = Normalizer::fit([&data[..]], 2).unwrap();
        assert_eq!(n.mean, vec![2.0, 5.0]);
        assert_eq!(n.std, vec![1.0, 1.0]);
        assert_eq!(n.apply(&data), vec![-1.0, 0.0, 1.0, 0.0]);
        assert!(Normalizer::fit(std::iter::empty::<&[f32]>(), 2).is_err());
    }
}
