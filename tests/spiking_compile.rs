//! The compiler: continuous equivalent of the predictor, real logarithm, normalisation.

mod spiking_support;

use nalgebra::{DMatrix, DVector};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use spindle::network::compile::{continuous_innovation_predictor, continuous_predictor, real_logm};
use spindle::SpindleError;

#[test]
fn continuous_equivalent_reproduces_the_rate_predictor_at_the_samples() {
    let c = spiking_support::cip(1e-2, 1.0);
    let d = &c.design;
    let pred = continuous_predictor(d, 0.01).unwrap();
    let m = &d.a_dt - &d.l * &d.c;
    // exp(A_c dt) = A_dt − L C.
    let (phi, _) = spindle::network::latent::Propagator::phi_psi(&pred.a_c, 0.01);
    let e = (&phi - &m).amax() / m.amax();
    assert!(e < 1e-12, "exp(A_c dt) vs A_dt - L C: {e:e}");
    // 1000 periods with random held inputs: the ZOH ODE equals the discrete predictor.
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mut xd = DVector::from_column_slice(&[0.01, -0.02]);
    let mut xc = xd.clone();
    let mut worst: f64 = 0.0;
    for _ in 0..1000 {
        let u = DVector::from_element(1, rng.gen_range(-50.0..50.0));
        let y = DVector::from_element(1, rng.gen_range(-1.0..1.0));
        xd = &m * &xd + &d.b_dt * &u + &d.l * &y;
        xc = pred.step(&xc, &u, &y);
        worst = worst.max((&xd - &xc).amax() / xd.amax().max(1e-3));
    }
    assert!(worst < 1e-11, "largest relative deviation {worst:e}");
}

#[test]
fn logm_inverts_the_exponential_of_a_rotation_and_a_defective_matrix() {
    for a in [
        DMatrix::from_row_slice(2, 2, &[-0.3, 2.0, -2.0, -0.3]),
        DMatrix::from_row_slice(3, 3, &[-1.0, 1.0, 0.0, 0.0, -1.0, 1.0, 0.0, 0.0, -1.0]),
        DMatrix::from_row_slice(2, 2, &[0.5, 3.0, 0.0, -4.0]),
    ] {
        let l = real_logm(&a.clone().exp(), "test").unwrap();
        let e = (&l - &a).amax();
        assert!(e < 1e-12, "{e:e} for {a}");
    }
}

#[test]
fn logm_of_a_negative_real_eigenvalue_is_an_error_naming_the_matrix() {
    let m = DMatrix::from_row_slice(2, 2, &[-0.5, 0.1, 0.0, 0.9]);
    match real_logm(&m, "A_dt - L C") {
        Err(SpindleError::NoRealLogarithm { name, reason }) => {
            assert_eq!(name, "A_dt - L C");
            assert!(reason.contains("negative real"), "{reason}");
        }
        other => panic!("expected NoRealLogarithm, got {other:?}"),
    }
    // A zero eigenvalue has no logarithm either.
    let z = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, 0.0, 0.5]);
    assert!(matches!(
        real_logm(&z, "Z"),
        Err(SpindleError::NoRealLogarithm { .. })
    ));
}

#[test]
fn bicycle_predictors_have_a_real_logarithm_despite_their_conditioning() {
    // The bicycles' A_dt − L C have eigenvalues from 0.03 to 0.999 (condition ~1e7): the
    // plain Denman–Beavers iteration stagnated above its tolerance here.
    for (file, sigma) in [("fig4_bdp.toml", 1e-7), ("fig4_sdp.toml", 1e-6)] {
        let d = spiking_support::shipped_design(file, sigma);
        let pred = continuous_predictor(&d, 0.01).unwrap();
        let m = &d.a_dt - &d.l * &d.c;
        let (phi, _) = spindle::network::latent::Propagator::phi_psi(&pred.a_c, 0.01);
        let e = (&phi - &m).amax() / m.amax();
        // scipy.linalg.logm + expm reach 8e-11 on the BDP matrix; this build 3.5e-9.
        assert!(e < 1e-8, "{file}: exp(A_c dt) vs A_dt - L C: {e:e}");
    }
}

#[test]
fn innovation_form_equals_the_rate_predictor_at_the_samples() {
    // x̂̇ = A_c x̂ + B_c u + L_c e with e = y − C x̂_k held, A_c = logm(A_dt)/dt: the ZOH ODE
    // must reproduce x̂_{k+1} = (A_dt − L C) x̂_k + B_dt u_k + L y_k.
    let c = spiking_support::cip(1e-2, 1.0);
    let d = &c.design;
    let pred = continuous_innovation_predictor(d, 0.01).unwrap();
    let m = &d.a_dt - &d.l * &d.c;
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut xd = DVector::from_column_slice(&[0.01, -0.02]);
    let mut xc = xd.clone();
    let mut worst: f64 = 0.0;
    for _ in 0..1000 {
        let u = DVector::from_element(1, rng.gen_range(-50.0..50.0));
        let y = DVector::from_element(1, rng.gen_range(-1.0..1.0));
        let e = &y - &d.c * &xc;
        xd = &m * &xd + &d.b_dt * &u + &d.l * &y;
        xc = pred.step(&xc, &u, &e);
        worst = worst.max((&xd - &xc).amax() / xd.amax().max(1e-3));
    }
    assert!(worst < 1e-10, "largest relative deviation {worst:e}");
}
