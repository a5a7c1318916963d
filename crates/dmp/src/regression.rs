//! The two ways of fitting a DMP's forcing weights to the demos' target forcing values.
//!
//! Both minimise a weighted squared error over the pooled samples of one DoF; they differ in
//! which error. Locally weighted regression (the paper's `J_i`, Schaal's LWR) fits each basis
//! function on its own, as if it alone produced the forcing under its Gaussian; the rollout,
//! however, blends neighbouring weights (`sum psi_i w_i / sum psi_i`), so with few, wide basis
//! functions the blend is smoother than the demo (3% of the range with 10 basis functions on a
//! minimum-jerk curve). The joint least-squares fit minimises the error of that very blend, the
//! form the rollout uses, and reproduces the demo about twenty times more closely.

use crate::config::Basis;

/// One target forcing value of a demo sample, with what the regression needs beside it.
#[derive(Debug, Clone, Copy)]
pub(crate) struct ForcingSample {
    /// Phase `x` of the sample.
    pub phase: f64,
    /// The factor the weights are multiplied by in the forcing (`x`, or `x (g - y0)`).
    pub xi: f64,
    /// The forcing value the demo needs at this sample.
    pub target: f64,
    /// The sample's share of its demo's duration (each demo's shares sum to 1).
    pub weight: f64,
}

/// Locally weighted regression per basis function:
/// `w_i = sum psi_i xi f / (sum psi_i xi^2 + ridge)`. A basis function without data (only
/// possible with `ridge` 0) gets weight 0.
pub(crate) fn locally_weighted(basis: &Basis, samples: &[ForcingSample], ridge: f64) -> Vec<f64> {
    let nb = basis.len();
    let mut num = vec![0.0; nb];
    let mut den = vec![0.0; nb];
    let mut psi = vec![0.0; nb];
    for s in samples {
        basis.activations(s.phase, &mut psi);
        for i in 0..nb {
            let p = s.weight * psi[i];
            num[i] += p * s.xi * s.target;
            den[i] += p * s.xi * s.xi;
        }
    }
    (0..nb)
        .map(|i| {
            let denom = den[i] + ridge;
            if denom > 0.0 {
                num[i] / denom
            } else {
                0.0
            }
        })
        .collect()
}

/// Joint weighted least squares over all basis functions, with a ridge penalty:
/// minimises `sum_t s_t (sum_i a_ti w_i - f_t)^2 + ridge |w|^2` with
/// `a_ti = psi_i(x_t) xi_t / sum_j psi_j(x_t)`, the rollout's own forcing blend. Solved by the
/// normal equations, Jacobi-scaled (the late basis functions' columns are about `1e-4` of the
/// early ones') and Cholesky-factorised. A basis function without data (only possible with
/// `ridge` 0) gets weight 0.
///
/// Errors (as a message) when the equations are singular, i.e. two basis functions cannot be
/// told apart by the data and `ridge` is 0.
pub(crate) fn least_squares(
    basis: &Basis,
    samples: &[ForcingSample],
    ridge: f64,
) -> Result<Vec<f64>, String> {
    let nb = basis.len();
    let mut normal = vec![0.0; nb * nb];
    let mut rhs = vec![0.0; nb];
    let mut psi = vec![0.0; nb];
    let mut row = vec![0.0; nb];
    for s in samples {
        basis.activations(s.phase, &mut psi);
        let total: f64 = psi.iter().sum();
        if total <= 1e-300 {
            continue; // far past every centre: the rollout's forcing is 0 there anyway
        }
        for i in 0..nb {
            row[i] = psi[i] * s.xi / total;
        }
        for i in 0..nb {
            let wi = s.weight * row[i];
            if wi == 0.0 {
                continue;
            }
            rhs[i] += wi * s.target;
            for j in 0..=i {
                normal[i * nb + j] += wi * row[j];
            }
        }
    }
    for i in 0..nb {
        normal[i * nb + i] += ridge;
        for j in 0..i {
            normal[j * nb + i] = normal[i * nb + j];
        }
    }
    // Jacobi scaling: solve (D M D) z = D r, w = D z with D = diag(M)^(-1/2); columns without data
    // are left out.
    let scale: Vec<f64> = (0..nb)
        .map(|i| {
            let d = normal[i * nb + i];
            if d > 0.0 {
                1.0 / d.sqrt()
            } else {
                0.0
            }
        })
        .collect();
    for i in 0..nb {
        for j in 0..nb {
            normal[i * nb + j] *= scale[i] * scale[j];
        }
        if scale[i] == 0.0 {
            normal[i * nb + i] = 1.0;
        }
        rhs[i] *= scale[i];
    }
    let z = cholesky_solve(&mut normal, &rhs, nb).ok_or_else(|| {
        "the joint least-squares equations are singular (basis functions the data cannot tell \
         apart); set a ridge > 0 or use locally weighted regression"
            .to_string()
    })?;
    Ok(z.iter().zip(&scale).map(|(z, s)| z * s).collect())
}

/// Solves `M z = r` for a symmetric positive definite `M` (row-major, `n x n`, overwritten by its
/// Cholesky factor). `None` when a pivot is not positive (to rounding), i.e. `M` is singular.
fn cholesky_solve(m: &mut [f64], r: &[f64], n: usize) -> Option<Vec<f64>> {
    for j in 0..n {
        let mut d = m[j * n + j];
        for k in 0..j {
            d -= m[j * n + k] * m[j * n + k];
        }
        if d <= 1e-13 {
            return None;
        }
        let d = d.sqrt();
        m[j * n + j] = d;
        for i in j + 1..n {
            let mut v = m[i * n + j];
            for k in 0..j {
                v -= m[i * n + k] * m[j * n + k];
            }
            m[i * n + j] = v / d;
        }
    }
    let mut z = r.to_vec();
    for i in 0..n {
        for k in 0..i {
            z[i] -= m[i * n + k] * z[k];
        }
        z[i] /= m[i * n + i];
    }
    for i in (0..n).rev() {
        for k in i + 1..n {
            z[i] -= m[k * n + i] * z[k];
        }
        z[i] /= m[i * n + i];
    }
    Some(z)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cholesky_solves_a_small_system() {
        // M = [[4, 2], [2, 3]], r = [2, 1] -> z = [0.5, 0].
        let mut m = vec![4.0, 2.0, 2.0, 3.0];
        let z = cholesky_solve(&mut m, &[2.0, 1.0], 2).unwrap();
        assert!((z[0] - 0.5).abs() < 1e-12 && z[1].abs() < 1e-12, "{z:?}");
    }

    #[test]
    fn cholesky_refuses_a_singular_matrix() {
        let mut m = vec![1.0, 1.0, 1.0, 1.0];
        assert!(cholesky_solve(&mut m, &[1.0, 1.0], 2).is_none());
    }

    #[test]
    fn least_squares_recovers_weights_that_generated_the_targets() {
        let basis = Basis {
            centres: vec![1.0, 0.5, 0.2],
            widths: vec![10.0, 20.0, 40.0],
        };
        let truth = [0.3, -1.2, 2.0];
        let mut psi = vec![0.0; 3];
        let samples: Vec<ForcingSample> = (0..200)
            .map(|k| {
                let x = (-3.0 * k as f64 / 199.0).exp();
                let xi = x;
                basis.activations(x, &mut psi);
                let target = Basis::forcing(&psi, &truth, xi);
                ForcingSample {
                    phase: x,
                    xi,
                    target,
                    weight: 1.0 / 200.0,
                }
            })
            .collect();
        let w = least_squares(&basis, &samples, 0.0).unwrap();
        for (a, b) in w.iter().zip(truth) {
            assert!((a - b).abs() < 1e-8, "{w:?}");
        }
        // Locally weighted regression cannot: each weight absorbs its neighbours' share.
        let lwr = locally_weighted(&basis, &samples, 0.0);
        assert!(
            lwr.iter().zip(truth).any(|(a, b)| (a - b).abs() > 0.05),
            "{lwr:?}"
        );
    }
}
