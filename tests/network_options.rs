//! The recurrent metric and the efference copy options of a network spec: where the
//! bicycles' closed loop is sensitive to the estimate, what the sensitivity metric compiles,
//! and the all-spiking efference copy.

use nalgebra::DVector;
use spindle::network::compile::{closed_loop_covariance, estimate_sensitivity};
use spindle::network::spec::{Efference, Metric, NetworkSpec};
use spindle::Problem;

fn stationary_sd(design: &spindle::control::lqg::LqgDesign) -> Vec<f64> {
    let n = design.a_dt.nrows();
    let cov = closed_loop_covariance(design).unwrap();
    (0..n).map(|i| cov[(n + i, n + i)].sqrt()).collect()
}

#[test]
fn on_both_bicycles_the_closed_loop_is_sensitive_to_the_estimate_almost_only_along_c_x_hat() {
    // Why a coding error of x̂ costs the bicycles ~6400x more than the CIP: it reads as a false
    // innovation. The most sensitive direction is S Cᵀ, thousands of times above the next.
    for plant in ["bdp", "sdp"] {
        let problem = Problem::new(plant).unwrap().sigma(1e-7).build().unwrap();
        let design = problem.design();
        let s = stationary_sd(design);
        let eig = estimate_sensitivity(design, &s).unwrap().symmetric_eigen();
        let mut order: Vec<usize> = (0..s.len()).collect();
        order.sort_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
        let (top, next) = (eig.eigenvalues[order[0]], eig.eigenvalues[order[1]]);
        assert!(
            top / next > 300.0,
            "{plant}: top/next sensitivity {:.0}",
            top / next
        );
        let cs = DVector::from_iterator(s.len(), (0..s.len()).map(|i| design.c[(0, i)] * s[i]));
        let cos = (eig.eigenvectors.column(order[0]).dot(&cs) / cs.norm()).abs();
        assert!(cos > 0.99, "{plant}: cos(top direction, S Cᵀ) = {cos}");
    }
}

#[test]
fn the_sensitivity_metric_codes_the_most_sensitive_direction_finest_and_caps_the_others() {
    let problem = Problem::bdp().unwrap().sigma(1e-7).build().unwrap();
    let design = problem.design();
    let mut spec = NetworkSpec::shipped("bicycle").unwrap();
    let stationary = problem.compile(&spec).unwrap();
    let s = stationary.norm.x_scale.clone();
    let n = s.len();
    // Stationary: T = S exactly.
    for (i, si) in s.iter().enumerate() {
        for j in 0..n {
            let want = if i == j { *si } else { 0.0 };
            assert_eq!(stationary.coords[(i, j)], want);
        }
    }
    spec.metric = Metric::Sensitivity;
    spec.recurrent.resolution = 2e-3;
    spec.recurrent.resolution_cap = 0.05;
    let net = problem.compile(&spec).unwrap();
    let t_inv = net.coords.clone().try_inverse().unwrap();
    let eig = estimate_sensitivity(design, &s).unwrap().symmetric_eigen();
    let top = eig.eigenvalues.imax();
    for i in 0..n {
        // Resolution along eigendirection i, in stationary sd: the decoder norm over the
        // length of that unit direction in the network's coordinates.
        let v = eig.eigenvectors.column(i);
        let sv = DVector::from_iterator(n, (0..n).map(|k| s[k] * v[k]));
        let r = 2e-3 / (&t_inv * sv).norm();
        if i == top {
            assert!((r / 2e-3 - 1.0).abs() < 1e-9, "finest direction at {r}");
        } else {
            assert!(
                (2e-3 * (1.0 - 1e-9)..=0.05 * (1.0 + 1e-9)).contains(&r),
                "{i}: {r}"
            );
        }
    }
    // Same estimate decoded from the same ξ̂ whatever the metric's internals: x̂ = x̄ + T ξ̂.
    let mut z = DVector::zeros(net.layout.dim);
    for i in 0..n {
        z[net.layout.rec_hat + i] = 0.1 * (i as f64 + 1.0);
    }
    let want = DVector::from_column_slice(&net.norm.x_bar) + &net.coords * net.xi_hat(&z);
    assert!((net.estimate(&z) - want).norm() < 1e-12);
}

#[test]
fn the_afferent_axis_puts_every_afferent_spike_on_one_axis_of_the_metric() {
    // Under the signal code an afferent spike moves the estimate by several stationary sd
    // along L̃. Near (not on) the least sensitive eigendirection, a part of that kick lands on
    // the finely resolved directions, and the recurrent layer must spike to follow it there.
    let problem = Problem::bdp().unwrap().sigma(1e-7).build().unwrap();
    let mut spec = NetworkSpec::shipped("bicycle_sparse").unwrap();
    let off_axis = |spec: &NetworkSpec| -> f64 {
        let net = problem.compile(spec).unwrap();
        let l = net.l_norm.column(0);
        let along = l.amax();
        (l.norm_squared() - along * along).max(0.0).sqrt() / along
    };
    let leak = off_axis(&spec);
    spec.recurrent.afferent_axis_resolution = Some(0.5);
    let exact = off_axis(&spec);
    eprintln!("afferent kick off its largest axis: {leak:.3e} without, {exact:.3e} with the axis");
    assert!(
        leak > 1e-3,
        "without the axis the kick was already on one axis: {leak}"
    );
    assert!(exact < 1e-12, "with the axis the kick leaves it by {exact}");
    // That axis is resolved at 0.5 stationary sd: the decoder norm over the length of the unit
    // kick direction in the network's coordinates.
    let net = problem.compile(&spec).unwrap();
    let s = &net.norm.x_scale;
    let n = s.len();
    let kick = DVector::from_iterator(n, (0..n).map(|i| net.predictor.l_c[(i, 0)] / s[i]));
    let unit = DVector::from_iterator(n, (0..n).map(|i| s[i] * kick[i] / kick.norm()));
    let t_inv = net.coords.clone().try_inverse().unwrap();
    let r = spec.recurrent.resolution / (&t_inv * unit).norm();
    assert!((r / 0.5 - 1.0).abs() < 1e-9, "axis resolution {r}");
}

#[test]
fn the_efference_copy_from_motor_spikes_balances_the_cip_like_the_sampled_one() {
    let problem = Problem::cip()
        .unwrap()
        .sigma(1e-2)
        .warmup_s(1.0)
        .duration_s(8.0)
        .store_spikes(false)
        .build()
        .unwrap();
    let mut spec = NetworkSpec::shipped("default").unwrap();
    let sampled = problem.run_spiking(&spec).unwrap();
    spec.efference = Efference::MotorSpikes;
    let spikes = problem.run_spiking(&spec).unwrap();
    assert!(!sampled.outcome.fell && !spikes.outcome.fell);
    let ratio = spikes.rmsd_deg() / sampled.rmsd_deg();
    assert!(
        (0.8..1.25).contains(&ratio),
        "RMSD motor-spike / sampled efference {ratio}"
    );
}

#[test]
fn options_that_do_not_apply_are_errors_naming_the_field() {
    let base = NetworkSpec::shipped("default").unwrap();
    let text = std::fs::read_to_string("networks/default.toml").unwrap();
    let capped = text.replace(
        "resolution = 0.1 ",
        "resolution = 0.1\nresolution_cap = 0.2 ",
    );
    let err = NetworkSpec::parse(&capped, "t").unwrap_err().to_string();
    assert!(err.contains("recurrent.resolution_cap"), "{err}");
    let mut spec = base.clone();
    spec.metric = Metric::Sensitivity;
    spec.recurrent.resolution_cap = 0.01;
    let err = spec.validate().unwrap_err().to_string();
    assert!(err.contains("recurrent.resolution_cap"), "{err}");
    let mut spec = base.clone();
    spec.recurrent.afferent_axis_resolution = Some(1.0);
    let err = spec.validate().unwrap_err().to_string();
    assert!(err.contains("recurrent.afferent_axis_resolution"), "{err}");
    spec.metric = Metric::Sensitivity;
    spec.recurrent.resolution_cap = 0.2;
    spec.validate().unwrap();
    spec.recurrent.afferent_axis_resolution = Some(-1.0);
    let err = spec.validate().unwrap_err().to_string();
    assert!(err.contains("recurrent.afferent_axis_resolution"), "{err}");
    let mut spec = base;
    spec.efference = Efference::MotorSpikes;
    spec.readout = spindle::network::spec::Readout::Linear;
    let err = spec.validate().unwrap_err().to_string();
    assert!(err.contains("efference"), "{err}");
}

/// Lower-body lean sd of the linear discrete closed loop on the BDP when the estimator reads
/// y through `code` (identity: the rate reference). Noise as the design's: motor m, fusimotor
/// f (correlated per joint) and sensory s, y = C x + B_lo(m − f) + s.
fn lean_sd_with_afferent_code(
    d: &spindle::control::lqg::LqgDesign,
    code: &mut dyn FnMut(f64) -> f64,
    steps: usize,
) -> f64 {
    use rand::SeedableRng;
    use rand_distr::{Distribution, StandardNormal};
    let (n, m) = (d.a_dt.nrows(), d.b_dt.ncols());
    let nz = &d.noise;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let mut g = || -> f64 { StandardNormal.sample(&mut rng) };
    let (mut x, mut xh) = (DVector::zeros(n), DVector::<f64>::zeros(n));
    let (mut sum2, mut count) = (0.0, 0);
    for k in 0..steps {
        let mut mot = DVector::zeros(m);
        let mut fus = DVector::zeros(m);
        for j in 0..m {
            // (m, f) with variances var_m, var_f and covariance cov_mf.
            let (a, b) = (g(), g());
            mot[j] = nz.var_m.sqrt() * a;
            let rho = nz.cov_mf / (nz.var_m * nz.var_f).sqrt();
            fus[j] = nz.var_f.sqrt() * (rho * a + (1.0 - rho * rho).max(0.0).sqrt() * b);
        }
        let y = (&d.c * &x)[0] + (&d.b_lo * (&mot - &fus))[0] + nz.var_s.sqrt() * g();
        let u = -(&d.k * &xh);
        let innovation = code(y) - (&d.c * &xh)[0];
        xh = &d.a_dt * &xh + &d.b_dt * &u + d.l.column(0) * innovation;
        x = &d.a_dt * &x + &d.b_dt * (&u + &mot);
        if k >= 2000 {
            sum2 += x[1] * x[1];
            count += 1;
        }
    }
    (sum2 / count as f64).sqrt()
}

#[test]
fn the_afferent_count_code_is_noise_shaped_so_a_coarse_quantum_costs_the_bicycle_little() {
    // The afferents' spikes reach the estimator as quanta q of ∫y dt with the residual carried
    // over (compile docs): the error is a bounded integral, not white. On the BDP's linear
    // loop a quantum of 3 % of s_y·dt (≈ 14 k afferent spikes/s in all) costs ~1 % of lean sd,
    // where a white error of the same per-period size would multiply it by tens.
    let steps = 30_000;
    let dt = 0.01;
    let problem = Problem::bdp().unwrap().sigma(1.0).build().unwrap();
    let d = problem.design();
    let base = lean_sd_with_afferent_code(d, &mut |y| y, steps);
    let s_y = problem
        .compile(&NetworkSpec::shipped("default").unwrap())
        .unwrap()
        .norm
        .y_scale[0];
    let q = 0.03 * s_y * dt;
    let mut acc = 0.0;
    let shaped = lean_sd_with_afferent_code(
        d,
        &mut |y| {
            acc += y * dt;
            let quanta = (acc / q).round();
            acc -= quanta * q;
            quanta * q / dt
        },
        steps,
    );
    // White error with the sd of the shaped per-period error, (q/dt)·√(2/12).
    use rand::SeedableRng;
    use rand_distr::{Distribution, StandardNormal};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
    let sd = q / dt * (2.0f64 / 12.0).sqrt();
    let white = lean_sd_with_afferent_code(
        d,
        &mut |y| {
            let e: f64 = StandardNormal.sample(&mut rng);
            y + sd * e
        },
        steps,
    );
    assert!(
        shaped / base < 1.05,
        "noise-shaped quantum: lean sd × {}",
        shaped / base
    );
    assert!(
        white / base > 10.0,
        "white error of the same size: lean sd × {}",
        white / base
    );
}
