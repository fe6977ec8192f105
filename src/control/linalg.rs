//! Matrix functions of the compiler: the principal real logarithm (for the continuous
//! equivalent of a discrete predictor), the principal square root it is built on, and the
//! discrete Lyapunov equation (for the closed loop's stationary covariance).
//!
//! Contracts: `real_logm` returns L with e^L = M to rounding, or an error naming the
//! matrix when no real principal logarithm exists (an eigenvalue on the closed negative real
//! axis); the square root is accepted only if X² reproduces A to 1e-8 relative;
//! `discrete_lyapunov` returns the symmetric solution of X = A X Aᵀ + Q, or an error when A
//! is not stable (the doubling does not converge).

use nalgebra::DMatrix;

use crate::control::riccati::eigenvalues;
use crate::error::{Result, SpindleError};

/// Principal real logarithm of a real square matrix by inverse scaling and squaring:
/// Denman–Beavers square roots until ‖X − I‖ ≤ 1/4, then the Gregory series
/// log X = 2 Σ Z^{2k+1}/(2k+1), Z = (X − I)(X + I)⁻¹, times 2^s. It exists (and is real)
/// exactly when no eigenvalue lies on the closed negative real axis; otherwise the error
/// names `name` and the offending eigenvalue.
pub fn real_logm(m: &DMatrix<f64>, name: &str) -> Result<DMatrix<f64>> {
    let n = m.nrows();
    if n == 0 || m.ncols() != n {
        return Err(SpindleError::Shape {
            name: name.to_string(),
            rows: m.nrows(),
            cols: m.ncols(),
            expected: "square, non-empty".into(),
        });
    }
    crate::control::check_finite(name, m)?;
    let scale = m.amax().max(f64::MIN_POSITIVE);
    for (re, im) in eigenvalues(m) {
        if im.abs() <= 1e-12 * scale && re <= 1e-14 * scale {
            return Err(SpindleError::NoRealLogarithm {
                name: name.to_string(),
                reason: format!(
                    "eigenvalue {re:+.6e}{im:+.3e}i lies on the closed negative real axis, \
                     so the principal logarithm is not real"
                ),
            });
        }
    }
    let eye = DMatrix::<f64>::identity(n, n);
    // log(D⁻¹ M D) = D⁻¹ log(M) D: balancing first keeps the square roots accurate when the
    // states have very different units (the bicycles' entries span 1e-3 … 5e2).
    let mut x = m.clone();
    let d = nalgebra::linalg::balancing::balance_parlett_reinsch(&mut x);
    let mut s = 0u32;
    while (&x - &eye).norm() > 0.25 {
        if s > 60 {
            return Err(SpindleError::NoRealLogarithm {
                name: name.to_string(),
                reason: "square roots did not approach the identity".into(),
            });
        }
        x = sqrtm_denman_beavers(&x, name)?;
        s += 1;
    }
    let mut log = log_near_identity(&x, name)? * 2f64.powi(s as i32);
    nalgebra::linalg::balancing::unbalance(&mut log, &d);
    Ok(log)
}

/// log X for X near I: 2 atanh((X − I)(X + I)⁻¹) by its series.
fn log_near_identity(x: &DMatrix<f64>, name: &str) -> Result<DMatrix<f64>> {
    let eye = DMatrix::<f64>::identity(x.nrows(), x.nrows());
    let den = (x + &eye)
        .lu()
        .try_inverse()
        .ok_or_else(|| SpindleError::Singular {
            name: format!("{name} root + I"),
        })?;
    let z = (x - &eye) * den;
    let z2 = &z * &z;
    let mut term = z.clone();
    let mut sum = z.clone();
    for k in 1..200 {
        term = &term * &z2;
        let add = &term / (2 * k + 1) as f64;
        sum += &add;
        if add.norm() <= 1e-18 * sum.norm().max(1e-300) {
            break;
        }
    }
    Ok(sum * 2.0)
}

/// Principal square root by the product form of the Denman–Beavers iteration with
/// determinant scaling (Higham, *Functions of Matrices*, Alg. 6.19), which stays accurate for
/// ill-conditioned matrices such as the bicycles' predictors (condition ~1e7). The iteration
/// stops at quadratic convergence or, at rounding level, when the step stops shrinking; the
/// result is accepted only if X² reproduces `a`.
fn sqrtm_denman_beavers(a: &DMatrix<f64>, name: &str) -> Result<DMatrix<f64>> {
    let n = a.nrows();
    let eye = DMatrix::<f64>::identity(n, n);
    let singular = || SpindleError::Singular {
        name: format!("{name} (square-root iterate)"),
    };
    let mut m = a.clone();
    let mut x = a.clone();
    let mut last_change = f64::INFINITY;
    for k in 0..100 {
        let lu = m.clone().lu();
        let m_inv = lu.try_inverse().ok_or_else(singular)?;
        // Scaling only while far from convergence; it would spoil the quadratic tail.
        let g = if last_change > 1e-2 {
            let det = m.determinant().abs();
            if det > 0.0 && det.is_finite() {
                det.powf(-1.0 / (2.0 * n as f64))
            } else {
                1.0
            }
        } else {
            1.0
        };
        let x_next = &x * (&eye + &m_inv * (1.0 / (g * g))) * (0.5 * g);
        let m_next = (&eye + (&m * (g * g) + &m_inv * (1.0 / (g * g))) * 0.5) * 0.5;
        let change = (&x_next - &x).norm() / x_next.norm().max(f64::MIN_POSITIVE);
        x = x_next;
        m = m_next;
        let converged = change <= 1e-15;
        let stagnated = k > 2 && change < 1e-9 && change > 0.5 * last_change;
        if converged || stagnated {
            let residual = (&x * &x - a).norm() / a.norm().max(f64::MIN_POSITIVE);
            if residual <= 1e-8 {
                return Ok(x);
            }
            return Err(SpindleError::NoRealLogarithm {
                name: name.to_string(),
                reason: format!("square root residual ‖X² − A‖/‖A‖ = {residual:.2e}"),
            });
        }
        last_change = change;
    }
    Err(SpindleError::NoRealLogarithm {
        name: name.to_string(),
        reason: "Denman–Beavers square root did not converge".into(),
    })
}

/// Solves X = A X Aᵀ + Q for stable A by doubling (Smith's method).
pub fn discrete_lyapunov(a: &DMatrix<f64>, q: &DMatrix<f64>) -> Result<DMatrix<f64>> {
    let mut x = q.clone();
    let mut ak = a.clone();
    for _ in 0..80 {
        let next = &x + &ak * &x * ak.transpose();
        let change = (&next - &x).norm();
        x = next;
        ak = &ak * &ak;
        if change <= 1e-15 * x.norm() || ak.norm() < 1e-300 {
            return Ok((&x + x.transpose()) * 0.5);
        }
        if !x.iter().all(|v| v.is_finite()) {
            break;
        }
    }
    Err(SpindleError::Riccati {
        equation: "discrete Lyapunov (closed loop)".into(),
        reason: "doubling did not converge: the closed loop is not stable".into(),
    })
}
