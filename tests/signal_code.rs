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

/// The rate and the spiking controller on the same noise of `plant` at `sigma`, seed 240300951.
fn paired_runs(
    plant: &str,
    network: &str,
    sigma: f64,
    warmup_s: f64,
    duration_s: f64,
) -> (spindle::problem::LoopResult, spindle::problem::LoopResult) {
    let spec = spindle::network::spec::NetworkSpec::shipped(network).unwrap();
    let problem = spindle::Problem::new(plant)
        .unwrap()
        .sigma(sigma)
        .seed(240300951)
        .warmup_s(warmup_s)
        .duration_s(duration_s)
        .store_spikes(false)
        .build()
        .unwrap();
    let rate = problem.run_rate().unwrap();
    let spiking = problem.run_spiking(&spec).unwrap();
    assert!(
        !rate.outcome.fell && !spiking.outcome.fell,
        "{plant} σ {sigma:e}"
    );
    (rate, spiking)
}

#[test]
fn the_signal_code_network_balances_the_sdp_like_the_rate_controller_at_two_sigmas_a_decade_apart()
{
    // The paper's sensory model on a bicycle: afferents code y itself. 3 s warm-up + 6 s, same
    // noise as the rate run, the split network the experiments use (`bicycle_signal_axis`).
    // Measured: RMSD ratio 1.029 and 1.001 at σ 1e-7 and 1e-6, lean difference 0.012° and
    // 0.005° against rate RMSDs of 0.22° and 0.69°; every layer under 30 Hz (recurrent ≈ 8,
    // motor ≈ 8). The unsplit `bicycle_signal`: 0.997 and 1.016, recurrent 56 Hz, motor 38 Hz.
    // An earlier spec beyond its afferent budget (100 afferents per sign at 0.03 s_y) gave
    // ratio 1.27 and a lean difference of 118 % of the rate RMSD in the same window.
    use spindle::analysis::stats::rms_difference;
    for (network, bound_hz) in [("bicycle_signal_axis", 30.0)] {
        for sigma in [1e-7, 1e-6] {
            let (rate, spiking) = paired_runs("sdp", network, sigma, 3.0, 6.0);
            for l in &spiking.layers {
                eprintln!(
                    "{network} σ {sigma:e}: {} n = {}: {:.1} Hz",
                    l.layer, l.neurons, l.rate_hz
                );
                assert!(
                    l.rate_hz <= bound_hz,
                    "{network} σ {sigma:e}: {} at {:.1} Hz",
                    l.layer,
                    l.rate_hz
                );
            }
            let ratio = spiking.rmsd_deg() / rate.rmsd_deg();
            let (a, b) = (rate.traces.state_column(1), spiking.traces.state_column(1));
            assert_eq!(a.len(), b.len());
            let diff = rms_difference(&a, &b).to_degrees();
            eprintln!(
                "{network} σ {sigma:e}: ratio {ratio:.3}, lean difference {diff:.4}° (rate RMSD {:.4}°)",
                rate.rmsd_deg()
            );
            assert!(
                ratio <= 1.25,
                "{network} σ {sigma:e}: spiking/rate RMSD {ratio:.3}"
            );
            assert!(
                diff <= 0.1 * rate.rmsd_deg(),
                "{network} σ {sigma:e}: lean difference {diff:.4}°"
            );
        }
    }
}

#[test]
fn the_afferent_budget_covers_5_sd_of_y_and_keeps_the_steer_quantum_under_the_motor_resolution() {
    // n·γ_a/(λ_a·t_ref) = 3750·0.002/(300·0.005) = 5 s_y. One afferent spike moves the steer
    // target by |W L̃|·γ_a/λ_a: 7.7e3·0.002/300 = 0.052 s_u on the SDP, about 7× that on the BDP,
    // whose estimator leans 7× harder on y.
    use spindle::network::spec::NetworkSpec;
    use spindle::Problem;
    let spec = NetworkSpec::shipped("bicycle_signal").unwrap();
    let budget = |plant: &str| {
        let p = Problem::new(plant).unwrap().sigma(1e-7).build().unwrap();
        p.compile(&spec).unwrap().afferent_budget()
    };
    let (sdp, bdp) = (budget("sdp"), budget("bdp"));
    assert!((sdp.range_sd - 5.0).abs() < 1e-12, "{sdp:?}");
    let q = sdp.torque_quantum_su[0];
    assert!((0.045..0.06).contains(&q), "SDP steer quantum {q}");
    assert!(q <= spec.motor.resolution / 3.0);
    let r = bdp.torque_quantum_su[0] / q;
    assert!((6.0..8.0).contains(&r), "BDP/SDP steer quantum {r}");
}

#[test]
fn with_the_sampled_prediction_the_signal_code_holds_the_bdp_torques_near_the_rate_controllers() {
    // Open work, pinned: the BDP under the paper's sensory model (`bicycle_signal_bdp`, sampled
    // prediction, 2 × 13 000 afferents, voltage leak 0.02/s). 1 s warm-up + 2 s at σ = 1e-8,
    // same noise. Measured: torque RMS 1.22× (steer) and 1.09× (pelvis) the rate controller's
    // (1.09× and 1.13× with the leak at 1/s). The same afferents with the continuous
    // prediction: torque RMS 12× and 25×, so the bound below fails if the sampled path breaks.
    use spindle::analysis::stats::rmsd_about;
    let (rate, spiking) = paired_runs("bdp", "bicycle_signal_bdp", 1e-8, 1.0, 2.0);
    let rms = |v: &[f64]| rmsd_about(v, 0.0);
    for j in 0..2 {
        let r = rms(&spiking.traces.command_column(j)) / rms(&rate.traces.command_column(j));
        eprintln!("joint {j}: torque RMS {r:.3}× the rate controller's");
        assert!((0.6..1.6).contains(&r), "joint {j}: torque RMS {r:.3}×");
    }
    let afferent = spiking
        .layers
        .iter()
        .find(|l| l.layer == "afferent")
        .unwrap();
    assert!(
        afferent.rate_hz <= 30.0,
        "afferent {:.1} Hz",
        afferent.rate_hz
    );
}

/// The shipped BDP network (`bicycle_signal_bdp_axis`) on the rate run's noise over 2 s + 40 s:
/// upright, RMSD within 1.25× the rate controller's, every layer under 100 Hz.
fn bdp_split_network_within_a_quarter_of_the_rate_rmsd(sigma: f64) {
    // Windows of the BDP's lean scatter: the spiking and rate trajectories part within
    // seconds (RMS lean difference 0.3–0.6 of the rate RMSD), so a window's ratio moves by
    // up to that much about its mean. Measured with this network (2 s + 40 s, seeds
    // 240300951 / 7 / 3): 1.19 / 1.05 / 0.97 at σ 1e-8 and 1.11 / 1.05 / 1.12 at 1e-7; 8 s
    // windows gave 0.61–1.93. Without the axis neurons' kick gap the recurrent layer fires
    // at ≈ 160 Hz in ± pairs, so the rate bound fails if the gap is lost.
    let (rate, spiking) = paired_runs("bdp", "bicycle_signal_bdp_axis", sigma, 2.0, 40.0);
    for l in &spiking.layers {
        eprintln!(
            "σ {sigma:e}: {} n = {}: {:.1} Hz",
            l.layer, l.neurons, l.rate_hz
        );
        assert!(
            l.rate_hz <= 100.0,
            "σ {sigma:e}: {} at {:.1} Hz",
            l.layer,
            l.rate_hz
        );
    }
    let ratio = spiking.rmsd_deg() / rate.rmsd_deg();
    eprintln!(
        "σ {sigma:e}: lean RMSD spiking {:.4}°, rate {:.4}°, ratio {ratio:.3}",
        spiking.rmsd_deg(),
        rate.rmsd_deg()
    );
    assert!(ratio <= 1.25, "σ {sigma:e}: ratio {ratio:.3}");
}

#[test]
fn the_split_bdp_network_balances_within_a_quarter_of_the_rate_rmsd_at_sigma_1e_8() {
    bdp_split_network_within_a_quarter_of_the_rate_rmsd(1e-8);
}

#[test]
fn the_split_bdp_network_balances_within_a_quarter_of_the_rate_rmsd_at_sigma_1e_7() {
    bdp_split_network_within_a_quarter_of_the_rate_rmsd(1e-7);
}
