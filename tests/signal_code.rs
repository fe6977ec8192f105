//! Why the paper's signal code is hard on the bicycles, as a property of the continuous-time
//! estimator the network runs (no spikes involved).
//!
//! The discrete predictor x̂_{k+1} = (A − LC) x̂_k + B u_k + L y_k has two exact continuous
//! realisations with u and the coded signal held over the period:
//! - continuous prediction: x̂̇ = A_c x̂ + B_c u + L_c y, A_c = logm(A − LC)/dt;
//! - sampled prediction: x̂̇ = A_c x̂ + B_c u + L_c (y − C x̂_k), A_c = logm(A)/dt.
//!
//! Both agree at the samples; between them the first swings. On the bicycles A − LC has poles
//! at ≈ −340/s and −240/s, so within a period x̂(t) relaxes toward the held y's equilibrium and
//! back. The network's spikes must follow that swing and its motor pools read it.

mod spiking_support;

use nalgebra::DMatrix;
use spindle::control::lqg::LqgDesign;
use spindle::network::compile::{
    closed_loop_covariance, continuous_innovation_predictor, continuous_predictor,
    ContinuousPredictor,
};
use spindle::network::latent::Propagator;

/// sd of K(x̂(t) − x̂_k) at t = dt/2 per joint (N m) in the stationary linear closed loop;
/// `sampled` says whether the held input is y − C x̂_k (else y).
fn mid_period_swing(d: &LqgDesign, pred: &ContinuousPredictor, sampled: bool) -> Vec<f64> {
    let n = d.a_dt.nrows();
    let (phi, psi) = Propagator::phi_psi(&pred.a_c, 0.005);
    let psi_l = &psi * &pred.l_c;
    // x̂(t) − x̂_k = M_x x_k + M_xh x̂_k + ΨL_c v_k, with y_k = C x_k + v_k and u_k = −K x̂_k.
    let m_x = &psi_l * &d.c;
    let mut m_xh = &phi - DMatrix::identity(n, n) - &psi * &pred.b_c * &d.k;
    if sampled {
        m_xh -= &psi_l * &d.c;
    }
    let mut m = DMatrix::zeros(n, 2 * n);
    m.view_mut((0, 0), (n, n)).copy_from(&m_x);
    m.view_mut((0, n), (n, n)).copy_from(&m_xh);
    let cov = closed_loop_covariance(d).unwrap();
    let swing = &m * cov * m.transpose() + &psi_l * &d.noise.rn * psi_l.transpose();
    let du = &d.k * swing * d.k.transpose();
    (0..du.nrows()).map(|j| du[(j, j)].sqrt()).collect()
}

fn torque_sd(d: &LqgDesign) -> Vec<f64> {
    let n = d.a_dt.nrows();
    let cov = closed_loop_covariance(d).unwrap();
    let cov_xh = cov.view((n, n), (n, n)).into_owned();
    let u = &d.k * cov_xh * d.k.transpose();
    (0..u.nrows()).map(|j| u[(j, j)].sqrt()).collect()
}

#[test]
fn on_the_bdp_the_continuous_prediction_swings_far_beyond_the_command_within_a_period() {
    // Measured (also in numpy from the same matrices), swing / torque sd, steer and pelvis:
    // BDP σ = 1e-8: 44 and 17 under the continuous prediction, 0.12 and 0.05 sampled;
    // SDP σ = 1e-7: 0.82 and 0.10 continuous, 0.13 and 0.02 sampled.
    for (file, sigma, least) in [("fig4_bdp.toml", 1e-8, 20.0), ("fig4_sdp.toml", 1e-7, 0.5)] {
        let d = spiking_support::shipped_design(file, sigma);
        let u_sd = torque_sd(&d);
        let cont = mid_period_swing(&d, &continuous_predictor(&d, 0.01).unwrap(), false);
        let samp = mid_period_swing(
            &d,
            &continuous_innovation_predictor(&d, 0.01).unwrap(),
            true,
        );
        let ratio = |s: &[f64]| -> Vec<f64> { s.iter().zip(&u_sd).map(|(a, b)| a / b).collect() };
        let (rc, rs) = (ratio(&cont), ratio(&samp));
        eprintln!("{file}: torque sd {u_sd:.3?} N m; mid-period swing / torque sd: continuous {rc:.3?}, sampled {rs:.3?}");
        assert!(
            rc[0] > least,
            "{file}: steer swing only {rc:?} of the torque sd"
        );
        assert!(
            rc[0] > 4.0 * rs[0],
            "{file}: continuous {rc:?} vs sampled {rs:?}"
        );
        assert!(rs.iter().all(|r| *r < 0.3), "{file}: sampled swing {rs:?}");
    }
}

#[test]
fn on_the_cip_both_predictions_stay_close_to_the_command() {
    // The CIP's ankle signal is mostly innovation (sd(e)/sd(y) = 0.95): measured swing 0.14
    // of the torque sd under either prediction, so the default network's choice is harmless.
    let c = spiking_support::cip(1e-2, 1.0);
    let d = &c.design;
    let u_sd = torque_sd(d);
    let cont = mid_period_swing(d, &continuous_predictor(d, 0.01).unwrap(), false);
    let samp = mid_period_swing(d, &continuous_innovation_predictor(d, 0.01).unwrap(), true);
    eprintln!("CIP: torque sd {u_sd:.3?}; swing continuous {cont:.3?}, sampled {samp:.3?}");
    assert!(
        cont[0] / u_sd[0] < 0.3,
        "CIP continuous swing {cont:?} vs {u_sd:?}"
    );
    assert!(
        samp[0] / u_sd[0] < 0.3,
        "CIP sampled swing {samp:?} vs {u_sd:?}"
    );
}

#[test]
fn the_signal_code_network_stays_upright_on_the_sdp_for_seconds_with_every_layer_under_100_hz() {
    // The paper's sensory model on a bicycle: afferents code y itself. 3 s warm-up + 6 s at
    // σ = 1e-7, same noise as the rate run. Measured: RMSD ratio 1.27 (1.27 at 1e-6 too);
    // afferent 40 Hz, recurrent 39-40 Hz, motor 75-76 Hz. Not a balancing controller yet: it
    // falls 13-35 s into 60 s runs. This pins what it does reach, so a change that loses the
    // short-term balance or pushes a layer past 100 Hz shows.
    use spindle::network::spec::NetworkSpec;
    use spindle::Problem;
    let spec = NetworkSpec::shipped("bicycle_signal").unwrap();
    let problem = Problem::sdp()
        .unwrap()
        .sigma(1e-7)
        .seed(240300951)
        .warmup_s(3.0)
        .duration_s(6.0)
        .store_spikes(false)
        .build()
        .unwrap();
    let rate = problem.run_rate().unwrap();
    let spiking = problem.run_spiking(&spec).unwrap();
    assert!(!rate.outcome.fell && !spiking.outcome.fell);
    for l in &spiking.layers {
        eprintln!("{} n = {}: {:.1} Hz", l.layer, l.neurons, l.rate_hz);
        assert!(l.rate_hz <= 100.0, "{} at {:.1} Hz", l.layer, l.rate_hz);
    }
    // One short window scatters (log-sd ≈ 0.3-0.45 between exact realisations): a wide bound.
    let ratio = spiking.rmsd_deg() / rate.rmsd_deg();
    assert!((0.5..2.5).contains(&ratio), "spiking/rate RMSD {ratio:.3}");
}
