//! Network spec files: every shipped spec parses; bad specs name the offending field.

use spindle::network::spec::{
    AfferentCode, NetworkSpec, Readout, Scaling, SimMode, SHIPPED_NETWORKS,
};

#[test]
fn every_shipped_spec_parses_and_sizes_grow() {
    let mut sizes = Vec::new();
    for (name, text) in SHIPPED_NETWORKS {
        let s = NetworkSpec::parse(text, name).unwrap();
        assert_eq!(&s.name, name);
        assert_eq!(s.readout, Readout::MotorPools);
        assert_eq!(s.scaling, Scaling::Fixed);
        assert!(matches!(s.mode, SimMode::Event { .. }));
        // The CIP sizes grow; the bicycle specs are a separate line (innovation afferents,
        // but for the two that run the paper's signal code).
        let bicycle = name.starts_with("bicycle");
        assert_eq!(
            s.afferent_code,
            if bicycle && !name.starts_with("bicycle_signal") {
                AfferentCode::Innovation
            } else {
                AfferentCode::Signal
            },
            "{name}"
        );
        if !bicycle {
            sizes.push(s.recurrent.neurons);
        }
        let from_file =
            NetworkSpec::load(std::path::Path::new(&format!("networks/{name}.toml"))).unwrap();
        assert_eq!(from_file, s);
    }
    assert_eq!(sizes, vec![50, 200, 1000]);
}

fn err_of(text: &str) -> String {
    NetworkSpec::parse(text, "bad.toml")
        .unwrap_err()
        .to_string()
}

#[test]
fn bad_specs_give_errors_naming_the_field() {
    let good = SHIPPED_NETWORKS[1].1;
    let cases: Vec<(String, &str)> = vec![
        (
            good.replace("neurons = 200", "neurons = -5"),
            "recurrent.neurons",
        ),
        (
            good.replace("neurons = 200", "neurons = 0"),
            "recurrent.neurons",
        ),
        (
            good.replace("lambda_per_s = 5.0", "lambda_per_s = 0.0"),
            "recurrent.lambda_per_s",
        ),
        (
            good.replace("lambda_per_s = 5.0", "lambda_per_s = -1.0"),
            "recurrent.lambda_per_s",
        ),
        (
            good.replace("lambda_v_per_s = 1.0", "lambda_v_per_s = 0.0"),
            "recurrent.lambda_v_per_s",
        ),
        (
            good.replace("lambda_per_s = 300.0", "lambda_per_s = 0.0"),
            "afferent.lambda_per_s",
        ),
        (
            good.replacen("neurons_per_sign = 50", "neurons_per_sign = -1", 1),
            "afferent.neurons_per_sign",
        ),
        (
            good.replace("[recurrent]", "[recurrent]\nvoltage_noise = 0.1"),
            "recurrent.voltage_noise",
        ),
        (good.replace("[recurrent]", "[recurrent]\nsize = 3"), "size"),
        (
            good.replace("seed = 11", "seed = 11\ncolour = \"red\""),
            "colour",
        ),
        (
            good.replace("mode = \"event\"", "mode = \"clocked\"")
                .replace("time_tol_s = 1e-12", ""),
            "simulation.dt_s",
        ),
        (good.replace("mode = \"event\"", "mode = \"warp\""), "warp"),
        (
            good.replace("seed = 11", "seed = 11\nafferent_code = \"guess\""),
            "afferent_code",
        ),
        (good.replace("version = 1", "version = 9"), "version"),
        (good.replace("nu = 0.02", "nu = -0.02"), "recurrent.nu"),
    ];
    for (text, field) in cases {
        let e = err_of(&text);
        assert!(e.contains(field), "expected `{field}` in: {e}");
    }
}

#[test]
fn decoder_norms_follow_the_scaling_rule() {
    let mut s = NetworkSpec::shipped("default").unwrap();
    assert_eq!(s.recurrent_decoder_norm(), 0.1);
    s.scaling = Scaling::InverseN;
    s.recurrent.resolution = 20.0;
    assert!((s.recurrent_decoder_norm() - 0.1).abs() < 1e-15);
    let big = s.resized(400, 2.0);
    assert!((big.recurrent_decoder_norm() - 0.05).abs() < 1e-15);
    assert_eq!(big.afferent.neurons_per_sign, 100);
    assert!((big.afferent_decoder() * 2.0 - s.afferent_decoder()).abs() < 1e-15);
    s.recurrent.neurons = 0;
    assert!(s
        .validate()
        .unwrap_err()
        .to_string()
        .contains("recurrent.neurons"));
}

#[test]
fn an_unset_afferent_axis_is_left_out_of_the_serialised_spec() {
    // Run folders hash the resolved spec: specs written before the option existed must keep
    // their identity, so `--out` resumes them instead of calling them another experiment.
    let spec = NetworkSpec::shipped("bicycle_sparse").unwrap();
    let json = serde_json::to_value(&spec).unwrap();
    assert!(json["recurrent"].get("afferent_axis_resolution").is_none());
    let with = NetworkSpec::shipped("bicycle_signal").unwrap();
    let json = serde_json::to_value(&with).unwrap();
    assert_eq!(json["recurrent"]["afferent_axis_resolution"], 0.13);
}

#[test]
fn the_default_prediction_is_left_out_of_the_serialised_spec_and_sampled_needs_the_signal_code() {
    use spindle::network::spec::{AfferentCode, Prediction};
    let mut spec = NetworkSpec::shipped("bicycle_signal").unwrap();
    assert_eq!(spec.prediction, Prediction::Continuous);
    let json = serde_json::to_value(&spec).unwrap();
    assert!(json.get("prediction").is_none(), "{json}");
    spec.prediction = Prediction::Sampled;
    spec.validate().unwrap();
    assert_eq!(
        serde_json::to_value(&spec).unwrap()["prediction"],
        "sampled"
    );
    spec.afferent_code = AfferentCode::Innovation;
    let err = spec.validate().unwrap_err().to_string();
    assert!(err.contains("prediction"), "{err}");
    let text = std::fs::read_to_string("networks/bicycle_signal.toml").unwrap();
    let parsed = NetworkSpec::parse(
        &text.replace(
            "\nafferent_code = \"signal\"\n",
            "\nafferent_code = \"signal\"\nprediction = \"sampled\"\n",
        ),
        "t",
    )
    .unwrap();
    assert_eq!(parsed.prediction, Prediction::Sampled);
}
