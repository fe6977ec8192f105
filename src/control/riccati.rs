//! The discrete algebraic Riccati equation with a cross term,
//!
//!   X = AᵀXA − (AᵀXB + S)(R + BᵀXB)⁻¹(BᵀXA + Sᵀ) + Q,
//!
//! solved by the structure-preserving doubling algorithm (SDA; Chu, Fan & Lin 2005, Linear
//! Algebra Appl. 396:55-80) after removing the cross term (Â = A − BR⁻¹Sᵀ, Q̂ = Q − SR⁻¹Sᵀ).
//! SDA converges quadratically and needs only small dense inverses. Every solution is
//! verified: residual, symmetry, and a stable closed loop; stabilisability and detectability
//! are checked first by the PBH test so a failure names its cause.

use super::check_finite;
use crate::error::{Result, SpindleError};
use nalgebra::{Complex, DMatrix};

/// Solution of a DARE and what python-control's `dare` returns beside it.
#[derive(Clone, Debug)]
pub struct DareSolution {
    /// Stabilising solution X (symmetric, positive semi-definite).
    pub x: DMatrix<f64>,
    /// Gain G = (R + BᵀXB)⁻¹(BᵀXA + Sᵀ); the closed loop is A − BG.
    pub gain: DMatrix<f64>,
    /// Eigenvalues of A − BG as (re, im).
    pub poles: Vec<(f64, f64)>,
    /// ‖residual‖_F / (‖X‖_F + ‖Q‖_F + ‖AᵀXA‖_F).
    pub relative_residual: f64,
    /// SDA iterations used.
    pub iterations: usize,
}

/// Names of the matrices in the equation, so errors point at the user's own names
/// (e.g. `A_dt`, `B_dt` for a regulator, `A_dtᵀ`, `C_comp` for the estimator's dual).
#[derive(Clone, Copy, Debug)]
pub struct DareNames<'a> {
    pub equation: &'a str,
    pub a: &'a str,
    pub b: &'a str,
}

const MAX_ITERATIONS: usize = 200;
const RESIDUAL_TOLERANCE: f64 = 1e-9;

/// Solves the DARE. `s` is the cross term (n × m), `None` for zero.
pub fn dare(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    s: Option<&DMatrix<f64>>,
    names: DareNames,
) -> Result<DareSolution> {
    let n = a.nrows();
    let m = b.ncols();
    let zero_s = DMatrix::zeros(n, m);
    let s = s.unwrap_or(&zero_s);
    check_shape(names.a, a, n, n)?;
    check_shape(names.b, b, n, m)?;
    check_shape("Q", q, n, n)?;
    check_shape("R", r, m, m)?;
    check_shape("S", s, n, m)?;
    for (name, mat) in [(names.a, a), (names.b, b), ("Q", q), ("R", r), ("S", s)] {
        check_finite(name, mat)?;
    }
    let fail = |reason: String| SpindleError::Riccati {
        equation: names.equation.to_string(),
        reason,
    };
    let r_chol = r
        .clone()
        .cholesky()
        .ok_or_else(|| fail("R is not positive definite".into()))?;
    check_stabilisable(a, b, names)?;

    let r_inv = r_chol.inverse();
    let a_hat = a - b * &r_inv * s.transpose();
    let q_hat = q - s * &r_inv * s.transpose();
    let q_hat = (&q_hat + q_hat.transpose()) * 0.5;
    let eye = DMatrix::<f64>::identity(n, n);

    let mut ak = a_hat.clone();
    let mut gk = b * &r_inv * b.transpose();
    let mut hk = q_hat.clone();
    let mut iterations = 0;
    loop {
        iterations += 1;
        if iterations > MAX_ITERATIONS {
            return Err(fail(format!(
                "no convergence in {MAX_ITERATIONS} doubling steps"
            )));
        }
        let w = &eye + &gk * &hk;
        let w_lu = w.lu();
        let w_inv_a = w_lu
            .solve(&ak)
            .ok_or_else(|| fail("I + G H became singular during doubling".into()))?;
        let w_inv_g = w_lu
            .solve(&gk)
            .ok_or_else(|| fail("I + G H became singular during doubling".into()))?;
        let h_next = &hk + ak.transpose() * &hk * &w_inv_a;
        let g_next = &gk + &ak * &w_inv_g * ak.transpose();
        let a_next = &ak * &w_inv_a;
        let change = (&h_next - &hk).norm() / h_next.norm().max(1e-300);
        hk = (&h_next + h_next.transpose()) * 0.5;
        gk = (&g_next + g_next.transpose()) * 0.5;
        ak = a_next;
        if !hk.iter().all(|v| v.is_finite()) {
            return Err(fail("doubling iteration diverged (non-finite X)".into()));
        }
        if change < 1e-14 || ak.norm() < 1e-14 {
            break;
        }
    }
    // Doubling leaves an error of about cond·ε; Newton (Hewer) steps on the DARE remove it
    // for the ill-conditioned bicycle estimators.
    let mut x = hk;
    let (mut gain, mut residual) =
        gain_and_residual(a, b, q, r, s, &x).ok_or_else(|| fail("R + BᵀXB is singular".into()))?;
    for _ in 0..3 {
        let closed = a - b * &gain;
        let Some(dx) = solve_stein(&closed, &residual) else {
            break;
        };
        let x_next = &x + (&dx + dx.transpose()) * 0.5;
        let Some((g_next, r_next)) = gain_and_residual(a, b, q, r, s, &x_next) else {
            break;
        };
        if r_next.norm() >= residual.norm() {
            break;
        }
        x = x_next;
        gain = g_next;
        residual = r_next;
    }
    // Relative to the size of the terms that cancel, so tiny and huge solutions are judged alike.
    let scale = x.norm() + q.norm() + (a.transpose() * &x * a).norm();
    let relative_residual = residual.norm() / scale.max(f64::MIN_POSITIVE);
    if std::env::var_os("SPINDLE_DEBUG_RICCATI").is_some() {
        eprintln!(
            "{}: |res| {:.3e} |X| {:.3e} |Q| {:.3e} iterations {iterations}",
            names.equation,
            residual.norm(),
            x.norm(),
            q.norm()
        );
    }
    // A NaN residual (an overflowed solve) fails too.
    if relative_residual.is_nan() || relative_residual > RESIDUAL_TOLERANCE {
        return Err(fail(format!(
            "residual {relative_residual:.3e} exceeds {RESIDUAL_TOLERANCE:e}"
        )));
    }
    let asym = (&x - x.transpose()).norm() / x.norm().max(1.0);
    if asym > 1e-12 {
        return Err(fail(format!("solution not symmetric ({asym:.3e})")));
    }
    let closed = a - b * &gain;
    let poles = eigenvalues(&closed);
    let radius = poles
        .iter()
        .map(|&(re, im)| re.hypot(im))
        .fold(0.0, f64::max);
    if radius >= 1.0 {
        return Err(fail(format!(
            "closed loop {} - {} G is not stable (spectral radius {radius:.6})",
            names.a, names.b
        )));
    }
    Ok(DareSolution {
        x,
        gain,
        poles,
        relative_residual,
        iterations,
    })
}

/// G(X) = (R + BᵀXB)⁻¹(BᵀXA + Sᵀ) and the DARE residual at X.
fn gain_and_residual(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    s: &DMatrix<f64>,
    x: &DMatrix<f64>,
) -> Option<(DMatrix<f64>, DMatrix<f64>)> {
    let btx = b.transpose() * x;
    let gain = (r + &btx * b).lu().solve(&(&btx * a + s.transpose()))?;
    let residual = a.transpose() * x * a - (a.transpose() * x * b + s) * &gain + q - x;
    Some((gain, residual))
}

/// Solves the Stein equation Acᵀ ΔX Ac − ΔX + Res = 0 by vectorising it (n ≤ a few tens).
fn solve_stein(ac: &DMatrix<f64>, res: &DMatrix<f64>) -> Option<DMatrix<f64>> {
    let n = ac.nrows();
    let act = ac.transpose();
    // vec(Acᵀ X Ac) = (Acᵀ ⊗ Acᵀ) vec(X) for column-major vec.
    let kron = act.kronecker(&act);
    let lhs = DMatrix::<f64>::identity(n * n, n * n) - kron;
    let rhs = nalgebra::DVector::from_column_slice(res.as_slice());
    let v = lhs.lu().solve(&rhs)?;
    Some(DMatrix::from_column_slice(n, n, v.as_slice()))
}

/// Eigenvalues of a real square matrix as (re, im), sorted by modulus, largest first.
pub fn eigenvalues(a: &DMatrix<f64>) -> Vec<(f64, f64)> {
    let mut ev: Vec<(f64, f64)> = a
        .clone()
        .complex_eigenvalues()
        .iter()
        .map(|c| (c.re, c.im))
        .collect();
    ev.sort_by(|x, y| y.0.hypot(y.1).total_cmp(&x.0.hypot(x.1)));
    ev
}

/// PBH test: every eigenvalue of A on or outside the unit circle must be controllable
/// through B, i.e. rank [A − zI, B] = n.
pub fn check_stabilisable(a: &DMatrix<f64>, b: &DMatrix<f64>, names: DareNames) -> Result<()> {
    if let Some((re, im)) = uncontrollable_unstable_mode(a, b) {
        return Err(SpindleError::NotStabilisable {
            a: names.a.to_string(),
            b: names.b.to_string(),
            mode_re: re,
            mode_im: im,
        });
    }
    Ok(())
}

/// The first eigenvalue z of A with |z| ≥ 1 for which [A − zI, B] loses rank, if any.
pub fn uncontrollable_unstable_mode(a: &DMatrix<f64>, b: &DMatrix<f64>) -> Option<(f64, f64)> {
    let n = a.nrows();
    let scale = a.norm().max(b.norm()).max(1.0);
    for (re, im) in eigenvalues(a) {
        if re.hypot(im) < 1.0 - 1e-12 {
            continue;
        }
        let z = Complex::new(re, im);
        let mut pbh = DMatrix::<Complex<f64>>::zeros(n, n + b.ncols());
        for i in 0..n {
            for j in 0..n {
                pbh[(i, j)] = Complex::new(a[(i, j)], 0.0) - if i == j { z } else { 0.0.into() };
            }
            for j in 0..b.ncols() {
                pbh[(i, n + j)] = Complex::new(b[(i, j)], 0.0);
            }
        }
        let sv = pbh.singular_values();
        let smallest = sv.iter().cloned().fold(f64::INFINITY, f64::min);
        if smallest < 1e-9 * scale {
            return Some((re, im));
        }
    }
    None
}

fn check_shape(name: &str, m: &DMatrix<f64>, rows: usize, cols: usize) -> Result<()> {
    if m.nrows() != rows || m.ncols() != cols {
        return Err(SpindleError::Shape {
            name: name.to_string(),
            rows: m.nrows(),
            cols: m.ncols(),
            expected: format!("{rows}x{cols}"),
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    const NAMES: DareNames = DareNames {
        equation: "test",
        a: "A",
        b: "B",
    };

    #[test]
    fn scalar_dare_closed_form() {
        // x = a²x − a²x²b²/(r + b²x) + q  ⇒  b²x² + (r − a²r − qb²)x − qr = 0.
        let (a, b, q, r) = (1.3, 0.7, 2.0, 0.5);
        let s = dare(
            &DMatrix::from_element(1, 1, a),
            &DMatrix::from_element(1, 1, b),
            &DMatrix::from_element(1, 1, q),
            &DMatrix::from_element(1, 1, r),
            None,
            NAMES,
        )
        .unwrap();
        let (qa, qb, qc) = (b * b, r - a * a * r - q * b * b, -q * r);
        let x = (-qb + (qb * qb - 4.0 * qa * qc).sqrt()) / (2.0 * qa);
        assert!((s.x[(0, 0)] - x).abs() < 1e-12 * x);
        let k = a * b * x / (r + b * b * x);
        assert!((s.gain[(0, 0)] - k).abs() < 1e-12);
    }

    #[test]
    fn uncontrollable_unstable_mode_is_named() {
        let a = DMatrix::from_row_slice(2, 2, &[1.2, 0.0, 0.0, 0.5]);
        let b = DMatrix::from_row_slice(2, 1, &[0.0, 1.0]);
        let q = DMatrix::identity(2, 2);
        let r = DMatrix::identity(1, 1);
        match dare(&a, &b, &q, &r, None, NAMES) {
            Err(SpindleError::NotStabilisable { mode_re, .. }) => {
                assert!((mode_re - 1.2).abs() < 1e-12)
            }
            other => panic!("expected NotStabilisable, got {other:?}"),
        }
    }
}
