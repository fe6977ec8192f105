//! Bounded property test of config parsing: random mutations of every shipped experiment
//! (values swapped for extreme ones, lines dropped, duplicated or cut, bytes inserted) never
//! panic or abort; each gives an error that names what is wrong, or a config whose points can
//! be planned.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use spindle::config::SHIPPED_EXPERIMENTS;
use spindle::experiments::dispatch::{plan, AnyConfig, Source};
use std::path::Path;

const EXTREMES: &[&str] = &[
    "0",
    "-1",
    "1e308",
    "-1e308",
    "nan",
    "inf",
    "4294967295",
    "18446744073709551615",
    "1e-300",
    "\"\"",
    "\"../../x\"",
    "[]",
    "true",
    "0.5",
    "3",
    "{}",
    "\"bicycle\"",
];

fn mutate(text: &str, rng: &mut ChaCha8Rng) -> String {
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    for _ in 0..rng.gen_range(1..=3) {
        if lines.is_empty() {
            break;
        }
        let i = rng.gen_range(0..lines.len());
        match rng.gen_range(0..6) {
            0 | 1 => {
                if let Some((key, _)) = lines[i].split_once(" = ") {
                    let v = EXTREMES[rng.gen_range(0..EXTREMES.len())];
                    lines[i] = format!("{key} = {v}");
                }
            }
            2 => {
                lines.remove(i);
            }
            3 => {
                let l = lines[i].clone();
                lines.insert(i, l);
            }
            4 => {
                let l = &lines[i];
                let cut = rng.gen_range(0..=l.len());
                let cut = (0..=cut)
                    .rev()
                    .find(|&c| l.is_char_boundary(c))
                    .unwrap_or(0);
                lines[i] = l[..cut].to_string();
            }
            _ => {
                let junk = ["\u{0}", "]]", "[[", "=", "\"", "é", "kind = \"sweep\""];
                lines.insert(i, junk[rng.gen_range(0..junk.len())].to_string());
            }
        }
    }
    lines.join("\n")
}

/// Prepares (designs) only what is cheap: a grid of at most 40 σ or any single-σ config.
fn cheap(cfg: &AnyConfig) -> bool {
    match cfg {
        AnyConfig::Sweep(c) => c.sigma_grid().len() <= 40,
        AnyConfig::Comparison(c) => c.sigmas.len() <= 40,
        _ => true,
    }
}

#[test]
fn mutated_shipped_configs_give_named_errors_or_valid_plans() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("experiments");
    let mut rng = ChaCha8Rng::seed_from_u64(20261217);
    let (mut errors, mut planned) = (0, 0);
    for (name, text) in SHIPPED_EXPERIMENTS {
        for k in 0..30 {
            let mutated = mutate(text, &mut rng);
            let outcome = std::panic::catch_unwind(|| {
                let cfg = AnyConfig::load(Source::Text {
                    text: &mutated,
                    origin: name,
                    base_dir: Some(&dir),
                })?;
                if cheap(&cfg) {
                    plan(&cfg, 3).map(|p| Some(p.points.len()))
                } else {
                    Ok(None)
                }
            });
            match outcome {
                Err(_) => panic!("{name} mutation {k} panicked:\n{mutated}"),
                Ok(Err(e)) => {
                    let msg = e.to_string();
                    assert!(
                        msg.contains('`') || msg.contains("cannot parse config"),
                        "{name} mutation {k}: error names nothing: {msg}\n{mutated}"
                    );
                    assert!(
                        msg.len() < 4000,
                        "{name} mutation {k}: {} bytes of error",
                        msg.len()
                    );
                    errors += 1;
                }
                Ok(Ok(points)) => {
                    assert!(
                        points != Some(0),
                        "{name} mutation {k}: a plan with no points"
                    );
                    planned += 1;
                }
            }
        }
    }
    eprintln!("{errors} errors, {planned} valid configs");
    assert!(
        errors > 50 && planned > 20,
        "{errors} errors, {planned} valid"
    );
}
