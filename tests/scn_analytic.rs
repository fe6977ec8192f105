//! Closed-form cases, silencing and input validation for the SCN engine.

use nalgebra::{DMatrix, DVector};
use spindle::network::bench::{bench_json_line, standard_network, BenchSpec, Mode};
use spindle::network::clocked::ClockedSim;
use spindle::network::event::{EventOptions, EventSim};
use spindle::network::latent::{LatentNetwork, Population, Scn, ScnInput};
use spindle::record::spikes::SpikeRecorder;

const LAMBDA: f64 = 5.0;
const DRIVE: f64 = 2.0;
const THRESH: f64 = 0.3;

/// One leaky integrator ż = −λz + I, V = z, reset by z −= T at each spike.
fn lif(refractory_s: f64) -> (LatentNetwork, DVector<f64>) {
    let pop = Population {
        refractory_s,
        ..Population::new("lif", 1.0, 0.0)
    };
    let net = LatentNetwork::new(
        DMatrix::from_element(1, 1, -LAMBDA),
        DMatrix::from_element(1, 1, 1.0),
        DMatrix::from_element(1, 1, -THRESH),
        vec![THRESH],
        vec![0],
        vec![pop],
    )
    .unwrap();
    (net, DVector::from_element(1, DRIVE))
}

/// Spike times of the LIF from the closed-form solution, iterated spike to spike:
/// from z_r after a reset, z reaches T after −ln((I/λ − T)/(I/λ − z_r))/λ; with a refractory
/// period the spike waits until the period ends, when z is given by the same solution.
fn lif_closed_form(refractory_s: f64, count: usize) -> Vec<f64> {
    let zinf = DRIVE / LAMBDA;
    let (mut t, mut zr, mut out) = (0.0, 0.0, Vec::new());
    for _ in 0..count {
        let tc = -((zinf - THRESH) / (zinf - zr)).ln() / LAMBDA;
        let dt = if out.is_empty() {
            tc
        } else {
            tc.max(refractory_s)
        };
        let z = zinf + (zr - zinf) * (-LAMBDA * dt).exp();
        t += dt;
        zr = z - THRESH;
        out.push(t);
    }
    out
}

#[test]
fn one_neuron_spike_times_match_closed_form() {
    let (net, b) = lif(0.0);
    let expected = lif_closed_form(0.0, 20);
    // Period −ln(1 − λT/I)/λ: the same for every spike, as the reset lands on 0.
    let period = -(1.0 - LAMBDA * THRESH / DRIVE).ln() / LAMBDA;
    assert!((expected[19] - 20.0 * period).abs() < 1e-12);

    let mut sim = EventSim::new(net.clone(), DVector::zeros(1), EventOptions::default()).unwrap();
    sim.set_input(b.clone()).unwrap();
    let mut rec = SpikeRecorder::new();
    sim.advance(expected[19] + 0.5 * period, Some(&mut rec))
        .unwrap();
    assert_eq!(rec.times_s().len(), 20);
    for (k, (&t, &e)) in rec.times_s().iter().zip(&expected).enumerate() {
        // Each spike is at most 1e-12 s late; the lateness carries over through the reset.
        assert!(
            (t - e).abs() < 1e-12 * (k as f64 + 2.0),
            "spike {k}: {t} vs {e}"
        );
        assert!(t >= e - 1e-13, "spike {k} early: {t} vs {e}");
    }

    // Clocked: each spike is seen at the end of its step, so it is late by less than dt.
    let dt = 1e-4;
    let mut clk = ClockedSim::new(net, DVector::zeros(1), dt).unwrap();
    clk.set_input(b).unwrap();
    let mut rec = SpikeRecorder::new();
    clk.advance(expected[0] + 0.5 * period, Some(&mut rec))
        .unwrap();
    assert_eq!(rec.times_s().len(), 1);
    let t1 = rec.times_s()[0];
    assert!(t1 >= expected[0] && t1 < expected[0] + dt + 1e-12, "{t1}");
}

#[test]
fn refractory_period_delays_spikes_as_in_closed_form() {
    let period = -(1.0 - LAMBDA * THRESH / DRIVE).ln() / LAMBDA;
    let refr = 1.5 * period;
    let (net, b) = lif(refr);
    let expected = lif_closed_form(refr, 12);
    let mut sim = EventSim::new(net, DVector::zeros(1), EventOptions::default()).unwrap();
    sim.set_input(b).unwrap();
    let mut rec = SpikeRecorder::new();
    sim.advance(expected[11] + 0.1 * period, Some(&mut rec))
        .unwrap();
    assert_eq!(rec.times_s().len(), 12);
    for (k, (&t, &e)) in rec.times_s().iter().zip(&expected).enumerate() {
        assert!((t - e).abs() < 1e-11, "spike {k}: {t} vs {e}");
    }
    // After the first spike the refractory end sets the rhythm.
    let isi = rec.times_s()[5] - rec.times_s()[4];
    assert!((isi - refr).abs() < 1e-11, "{isi} vs {refr}");
}

#[test]
fn scn_one_neuron_matches_voltage_equation() {
    // K = 1, N = 1, constant c: check V = Γᵀp − κρ against a direct integration of
    // V̇ = −λ_V V + Γ(A + λ_d)Γ r + Γ c with r decaying at λ_d, between two spikes.
    let (g, a, ld, lv, mu, c) = (0.5, -0.3, 4.0, 7.0, 0.02, 10.0);
    let scn = Scn {
        gamma: DMatrix::from_element(1, 1, g),
        a: DMatrix::from_element(1, 1, a),
        lambda_d_per_s: ld,
        lambda_v_per_s: lv,
        mu,
        nu: 0.0,
        refractory_s: 0.0,
    };
    let net = scn
        .compile(&ScnInput::constant(DVector::from_element(1, c)))
        .unwrap();
    let mut sim = EventSim::new(net.network, net.z0, EventOptions::default()).unwrap();
    sim.set_input(net.b).unwrap();
    let mut rec = SpikeRecorder::new();
    sim.advance(2.0, Some(&mut rec)).unwrap();
    let ts = rec.times_s().to_vec();
    assert!(ts.len() >= 3, "{}", ts.len());
    // Just after spike k the voltage is V(t_k) − (Γ² + μλ_d²) = T − Γ² − μλ_d², and r = r_k.
    // Integrate V and r in closed form to t_{k+1}: the voltage must reach T exactly there.
    let thr = 0.5 * (g * g + mu * ld * ld);
    let omega = g * g + mu * ld * ld;
    let mut r = 0.0;
    let mut t_prev = 0.0;
    let mut v0 = 0.0;
    for (k, &tk) in ts.iter().enumerate() {
        let h = tk - t_prev;
        // V̇ = −λ_V V + β r with r = r0 e^{−λ_d s}, β = Γ(A+λ_d)Γ, plus Γc.
        let beta = g * (a + ld) * g;
        let vk = v0 * (-lv * h).exp()
            + g * c * (1.0 - (-lv * h).exp()) / lv
            + beta * r * ((-ld * h).exp() - (-lv * h).exp()) / (lv - ld);
        assert!(
            (vk - thr).abs() < 1e-9 * thr.max(1.0),
            "spike {k}: V = {vk}, T = {thr}"
        );
        r = r * (-ld * h).exp() + 1.0;
        v0 = vk - omega;
        t_prev = tk;
    }
}

#[test]
fn silenced_neurons_never_fire_and_resume_when_released() {
    let n = 50;
    let silenced: Vec<usize> = (0..n / 2).collect();
    for clocked in [false, true] {
        let net = standard_network(n, 3).unwrap();
        let mut rec = SpikeRecorder::new();
        let mut mask = vec![false; n];
        silenced.iter().for_each(|&i| mask[i] = true);
        if clocked {
            let mut sim = ClockedSim::new(net.network, net.z0, 1e-4).unwrap();
            sim.set_input(net.b).unwrap();
            sim.advance(0.5, Some(&mut rec)).unwrap();
            sim.set_silenced_mask(&mask).unwrap();
            sim.advance(1.5, Some(&mut rec)).unwrap();
            sim.set_silenced_mask(&vec![false; n]).unwrap();
            sim.advance(2.5, Some(&mut rec)).unwrap();
        } else {
            let mut sim = EventSim::new(net.network, net.z0, EventOptions::default()).unwrap();
            sim.set_input(net.b).unwrap();
            sim.advance(0.5, Some(&mut rec)).unwrap();
            for &i in &silenced {
                sim.set_silenced(i, true).unwrap();
            }
            sim.advance(1.5, Some(&mut rec)).unwrap();
            sim.set_silenced_mask(&vec![false; n]).unwrap();
            sim.advance(2.5, Some(&mut rec)).unwrap();
        }
        let count = |lo: f64, hi: f64, sil: bool| {
            rec.times_s()
                .iter()
                .zip(rec.neurons())
                .filter(|(&t, &i)| t > lo && t <= hi && ((i as usize) < n / 2) == sil)
                .count()
        };
        assert!(count(0.0, 0.5, true) > 0, "clocked={clocked}");
        assert_eq!(count(0.5, 1.5, true), 0, "clocked={clocked}");
        assert!(count(0.5, 1.5, false) > 0, "clocked={clocked}");
        assert!(count(1.5, 2.5, true) > 0, "clocked={clocked}");
    }
}

fn err_text<T: std::fmt::Debug>(r: spindle::Result<T>) -> String {
    r.expect_err("must be rejected").to_string()
}

fn good_scn() -> Scn {
    Scn {
        gamma: DMatrix::from_element(2, 4, 0.1),
        a: DMatrix::zeros(2, 2),
        lambda_d_per_s: 10.0,
        lambda_v_per_s: 20.0,
        mu: 0.0,
        nu: 0.0,
        refractory_s: 0.0,
    }
}

#[test]
fn bad_input_is_rejected_with_the_field_named() {
    let input = ScnInput::constant(DVector::zeros(2));
    assert!(good_scn().compile(&input).is_ok());

    let mut s = good_scn();
    s.gamma[(1, 2)] = f64::NAN;
    assert!(err_text(s.compile(&input)).contains("gamma"));

    let mut s = good_scn();
    s.a = DMatrix::zeros(3, 3);
    assert!(err_text(s.compile(&input)).contains("`a`"));

    for (field, ld, lv) in [
        ("lambda_d_per_s", 0.0, 20.0),
        ("lambda_d_per_s", f64::INFINITY, 20.0),
        ("lambda_v_per_s", 10.0, -1.0),
    ] {
        let mut s = good_scn();
        s.lambda_d_per_s = ld;
        s.lambda_v_per_s = lv;
        assert!(err_text(s.compile(&input)).contains(field), "{field}");
    }
    let mut s = good_scn();
    s.mu = -1e-3;
    assert!(err_text(s.compile(&input)).contains("mu"));

    let bad_input = ScnInput::constant(DVector::zeros(3));
    assert!(err_text(good_scn().compile(&bad_input)).contains("input.output"));

    // The general constructor.
    let f = DMatrix::zeros(3, 3);
    let r = DMatrix::from_element(3, 2, 1.0);
    let pops = vec![Population::new("p", 1.0, 0.0)];
    let ok = || {
        LatentNetwork::new(
            f.clone(),
            r.clone(),
            r.clone(),
            vec![1.0, 1.0],
            vec![0, 0],
            pops.clone(),
        )
    };
    assert!(ok().is_ok());
    let e = LatentNetwork::new(
        f.clone(),
        DMatrix::zeros(2, 2),
        r.clone(),
        vec![1.0; 2],
        vec![0; 2],
        pops.clone(),
    );
    assert!(err_text(e).contains("readout"));
    let e = LatentNetwork::new(
        f.clone(),
        r.clone(),
        DMatrix::zeros(3, 5),
        vec![1.0; 2],
        vec![0; 2],
        pops.clone(),
    );
    assert!(err_text(e).contains("jumps"));
    let mut fnan = f.clone();
    fnan[(0, 1)] = f64::NAN;
    let e = LatentNetwork::new(
        fnan,
        r.clone(),
        r.clone(),
        vec![1.0; 2],
        vec![0; 2],
        pops.clone(),
    );
    assert!(err_text(e).contains("`f`"));
    let e = LatentNetwork::new(
        f.clone(),
        r.clone(),
        r.clone(),
        vec![1.0, 0.0],
        vec![0; 2],
        pops.clone(),
    );
    assert!(err_text(e).contains("thresholds[1]"));
    let e = LatentNetwork::new(
        f.clone(),
        r.clone(),
        r.clone(),
        vec![1.0; 2],
        vec![0, 1],
        pops.clone(),
    );
    assert!(err_text(e).contains("population_of[1]"));
    let e = LatentNetwork::new(
        f.clone(),
        r.clone(),
        r.clone(),
        vec![1.0; 2],
        vec![0; 2],
        vec![Population::new("p", 0.0, 0.0)],
    );
    assert!(err_text(e).contains("lambda_rho_per_s"));
    let e = LatentNetwork::new(
        f.clone(),
        r.clone(),
        r.clone(),
        vec![1.0; 2],
        vec![0; 2],
        vec![Population::new("p", 1.0, -1.0)],
    );
    assert!(err_text(e).contains("kappa"));

    // Simulator options and inputs.
    let net = ok().unwrap();
    let opts = EventOptions {
        time_tol_s: 0.0,
        ..EventOptions::default()
    };
    assert!(err_text(EventSim::new(net.clone(), DVector::zeros(3), opts)).contains("time_tol_s"));
    assert!(err_text(EventSim::new(
        net.clone(),
        DVector::zeros(2),
        EventOptions::default()
    ))
    .contains("z0"));
    assert!(err_text(ClockedSim::new(net.clone(), DVector::zeros(3), 0.0)).contains("dt_s"));
    let mut sim = EventSim::new(net, DVector::zeros(3), EventOptions::default()).unwrap();
    assert!(err_text(sim.set_input(DVector::from_element(3, f64::NAN))).contains("`b`"));
    assert!(err_text(sim.advance(f64::NAN, None)).contains("t_end_s"));
    assert!(err_text(sim.set_silenced(7, true)).contains("neuron"));

    let line = |n, t, mode| bench_json_line(&BenchSpec::new(n, t, mode, 1));
    assert!(err_text(line(10, 0.1, Mode::Clocked { dt_s: 3e-4 })).contains("dt_s"));
    assert!(err_text(line(0, 0.1, Mode::Event)).contains("neurons"));
    assert!(err_text(line(10, -1.0, Mode::Event)).contains("duration_s"));
    // The limits the CLI, `bench sweep` and Python share (checked before any allocation).
    assert!(err_text(line(10_000_001, 0.1, Mode::Event)).contains("neurons"));
    assert!(err_text(line(10, 2e5, Mode::Event)).contains("duration_s"));
    let loose = BenchSpec {
        time_tol_s: -1e-9,
        ..BenchSpec::new(10, 0.1, Mode::Event, 1)
    };
    assert!(err_text(bench_json_line(&loose)).contains("time_tol_s"));
}

#[test]
fn propagator_taylor_path_matches_the_augmented_exponential() {
    use spindle::network::latent::Propagator;
    // A non-normal F with a singular block, so that both Φ and Ψ matter.
    let f = DMatrix::from_row_slice(
        4,
        4,
        &[
            -20.0, 10.1, 0.0, 2.0, 0.0, -10.0, 0.0, 0.0, 0.0, 0.0, 0.0, 6.0, 0.0, 0.0, -6.0, 0.0,
        ],
    );
    let net = LatentNetwork::new(
        f.clone(),
        DMatrix::from_element(4, 1, 1.0),
        DMatrix::zeros(4, 1),
        vec![1.0],
        vec![0],
        vec![Population::new("p", 1.0, 0.0)],
    )
    .unwrap();
    let z0 = DVector::from_vec(vec![0.3, -1.2, 0.0, 1.0]);
    let b = DVector::from_vec(vec![0.5, 0.0, 0.1, -0.2]);
    let mut prop = Propagator::new(&net);
    for h in [1e-9, 3.7e-6, 1.3e-3, 0.021] {
        let (phi, psi) = Propagator::phi_psi(&f, h);
        let exact = &phi * &z0 + &psi * &b;
        let mut z = z0.clone();
        prop.advance(&mut z, &b, h);
        let err = (&z - &exact).norm() / exact.norm();
        assert!(err < 1e-14, "h = {h}: relative error {err}");
    }
    // Composition: ten steps of h equal one of 10h.
    let mut z = z0.clone();
    for _ in 0..10 {
        prop.advance(&mut z, &b, 1.3e-3);
    }
    let (phi, psi) = Propagator::phi_psi(&f, 1.3e-2);
    let exact = &phi * &z0 + &psi * &b;
    assert!((&z - &exact).norm() / exact.norm() < 1e-13);
}

#[test]
fn a_jump_that_does_not_reset_is_reported_as_runaway() {
    // ż = 1, V = z, threshold 0.5, no jump and no trace: once over, the neuron stays over.
    let net = LatentNetwork::new(
        DMatrix::zeros(1, 1),
        DMatrix::from_element(1, 1, 1.0),
        DMatrix::zeros(1, 1),
        vec![0.5],
        vec![0],
        vec![Population::new("p", 1.0, 0.0)],
    )
    .unwrap();
    let mut sim = EventSim::new(net, DVector::zeros(1), EventOptions::default()).unwrap();
    sim.set_input(DVector::from_element(1, 1.0)).unwrap();
    let err = sim.advance(1.0, None).expect_err("runaway");
    // A failure of this run, which an experiment records as the run's result.
    assert!(err.simulation_failure().is_some(), "{err}");
    let e = err.to_string();
    assert!(
        e.starts_with("engine runaway at t = 0.5 s: 1040 spikes"),
        "{e}"
    );
    // It got there at t = 0.5 s (to the tolerance) and fired the allowed number of spikes.
    assert!((sim.t_s() - 0.5).abs() < 1e-12);
    assert_eq!(sim.stats().spikes, 16 + 1024);
}
