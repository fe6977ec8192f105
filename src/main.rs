//! The `spindle` command line: parse, load config, call the library, print.

use clap::{Parser, Subcommand, ValueEnum};
use spindle::config::{ExperimentConfig, DEFAULT_EXPERIMENT};
use spindle::error::{Result, SpindleError};
use spindle::experiments::{balance, compare, scaling, silencing, study};
use std::io::IsTerminal;
use std::path::PathBuf;
use std::process::ExitCode;

/// Counts heap bytes per thread, so the scaling study can report one run's memory while
/// runs share the process (see `spindle::experiments::study`).
#[global_allocator]
static ALLOC: study::CountingAllocator = study::CountingAllocator;

#[derive(Parser)]
#[command(
    name = "spindle",
    version,
    about = "LQG balance control from muscle-spindle feedback, as a rate network and as a spiking network"
)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Subcommand)]
enum Command {
    /// Run an experiment (default: the embedded short spiking-vs-rate comparison) and print a
    /// summary. Sigma sweeps (Fig. 2/4) and comparisons are told apart by their content.
    Run {
        /// Experiment file (TOML, version 1). Without it the embedded default runs.
        experiment: Option<PathBuf>,
        /// Output folder (default: out/<experiment name>). Written under a temporary name
        /// and renamed when complete.
        #[arg(long)]
        out: Option<PathBuf>,
        /// Worker threads for the sweep (default: all cores). Results do not depend on it.
        #[arg(long)]
        threads: Option<usize>,
        /// Run only slice i of n of the grid (0-based, e.g. 0/4), saving its points in the
        /// output folder; join the slices with `spindle merge`.
        #[arg(long)]
        shard: Option<String>,
    },
    /// Join shard folders of one experiment into a run folder (default: the first folder).
    Merge {
        /// Shard output folders.
        #[arg(required = true)]
        dirs: Vec<PathBuf>,
        /// Folder to write the merged run to.
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// List every shipped experiment with one line of description.
    List,
    /// Benchmarks (simulation wall time, spikes, error).
    #[command(subcommand)]
    Bench(BenchCommand),
    /// Print the synthesised controller of a plant.
    Synth {
        /// Plant to synthesise for.
        plant: SynthPlant,
        /// Control period dt (s).
        #[arg(long, default_value_t = 0.01)]
        dt_s: f64,
        /// Noise scale σ ((rad/s²)², the variance of the pure sensory noise).
        #[arg(long, default_value_t = 1.0)]
        sigma: f64,
        /// Forward speed for `whipple` (m/s).
        #[arg(long, default_value_t = 5.0)]
        speed_mps: f64,
        /// Plant parameter file for `bdp` / `sdp` / `whipple` (default: the shipped one). With a
        /// file, `bdp` and `sdp` print the plant's linearisation only.
        #[arg(long)]
        params: Option<PathBuf>,
        /// Print one JSON object (every matrix as a list of rows).
        #[arg(long)]
        json: bool,
    },
}

#[derive(Subcommand)]
enum BenchCommand {
    /// The standard SCN tracking benchmark (2-D linear system, Boerlin et al. 2013 setup):
    /// prints one JSON line with neurons, duration_s, spikes, rel_rmse, wall_s, peak_rss_mb.
    Scn {
        /// Recurrent neurons N (decoder norm 3/N).
        #[arg(long, default_value_t = 400)]
        neurons: usize,
        /// Simulated time T (s).
        #[arg(long, default_value_t = 10.0)]
        duration_s: f64,
        /// Event-driven (exact) or clocked (fixed step, one spike per step).
        #[arg(long, value_enum, default_value_t = BenchMode::Event)]
        mode: BenchMode,
        /// Step of the clocked mode (s); must divide the 1 ms sample period.
        #[arg(long, default_value_t = 1e-4)]
        dt_s: f64,
        /// Seed of the random decoder directions.
        #[arg(long, default_value_t = 1)]
        seed: u64,
    },
}

#[derive(Clone, Copy, ValueEnum)]
enum BenchMode {
    Event,
    Clocked,
}

#[derive(Clone, Copy, ValueEnum)]
enum SynthPlant {
    /// Compound inverted pendulum (standing balance), the paper's parameters.
    Cip,
    /// Whipple bicycle benchmark (Meijaard et al. 2007): M, C1, K0, K2 and eigenvalues.
    Whipple,
    /// Benchmark double pendulum bicycle (linear, 3 DoF): its linearisation.
    Bdp,
    /// Steered double pendulum bicycle (nonlinear, 3 DoF): its exact linearisation.
    Sdp,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let outcome = match cli.command {
        None => run_experiment(None, None, None, None),
        Some(Command::Run {
            experiment,
            out,
            threads,
            shard,
        }) => run_experiment(experiment, out, threads, shard),
        Some(Command::Merge { dirs, out }) => merge(dirs, out),
        Some(Command::Synth {
            plant,
            dt_s,
            sigma,
            speed_mps,
            params,
            json,
        }) => synth(plant, dt_s, sigma, speed_mps, params, json),
        Some(Command::List) => list(),
        Some(Command::Bench(BenchCommand::Scn {
            neurons,
            duration_s,
            mode,
            dt_s,
            seed,
        })) => bench_scn(neurons, duration_s, mode, dt_s, seed),
    };
    match outcome {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}

fn load(experiment: Option<PathBuf>) -> Result<ExperimentConfig> {
    match experiment {
        Some(path) => ExperimentConfig::load(&path),
        None => ExperimentConfig::parse(DEFAULT_EXPERIMENT, "embedded default"),
    }
}

fn run_experiment(
    experiment: Option<PathBuf>,
    out: Option<PathBuf>,
    threads: Option<usize>,
    shard: Option<String>,
) -> Result<()> {
    let shard = match shard {
        Some(text) => spindle::experiments::store::Shard::parse(&text)?,
        None => spindle::experiments::store::Shard::ALL,
    };
    let text = match &experiment {
        Some(path) => std::fs::read_to_string(path).map_err(|e| SpindleError::io(path, e))?,
        None => DEFAULT_EXPERIMENT.to_string(),
    };
    if let Some(kind) = study::study_kind(&text) {
        if shard.count != 1 {
            return Err(SpindleError::Usage(
                "--shard applies to sigma sweeps only".into(),
            ));
        }
        return run_study(&kind, experiment.as_deref(), out, threads);
    }
    if compare::is_comparison_text(&text) {
        if shard.count != 1 {
            return Err(SpindleError::Usage(
                "--shard applies to sigma sweeps only".into(),
            ));
        }
        let cfg = match &experiment {
            Some(path) => compare::load_comparison(path)?,
            None => compare::parse_comparison(&text, "embedded default", None)?,
        };
        let out = out.unwrap_or_else(|| PathBuf::from("out").join(&cfg.name));
        let pool = thread_pool(threads)?;
        eprintln!("running {} ...", cfg.name);
        let rows = pool.install(|| compare::run_comparison(&cfg, Some(&out)))?;
        print_comparison(&cfg.name, &cfg.plant.kind, &rows, &out);
        return Ok(());
    }
    let cfg = load(experiment)?;
    let out = out.unwrap_or_else(|| PathBuf::from("out").join(&cfg.name));
    let pool = thread_pool(threads)?;
    let rate_runs = cfg.sigma_grid().len() as u64 * cfg.sweep.seeds as u64;
    let spiking_runs = spindle::experiments::spiking_half::points(&cfg).len() as u64;
    let total = rate_runs + spiking_runs;
    let bar = progress_bar(total);
    if spiking_runs > 0 {
        eprintln!(
            "running {} ({rate_runs} rate runs, then {spiking_runs} spiking runs) ...",
            cfg.name
        );
    } else {
        eprintln!("running {} ({total} runs) ...", cfg.name);
    }
    let done = std::sync::atomic::AtomicU64::new(0);
    let plain = bar.is_hidden();
    let tick = || {
        bar.inc(1);
        let k = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
        // Not a terminal: a plain line every tenth of the sweep.
        if plain && (k * 10 / total.max(1) != (k - 1) * 10 / total.max(1) || k == total) {
            eprintln!("  {k}/{total} runs done");
        }
    };
    let report = pool.install(|| balance::run_sharded(&cfg, Some(&out), &tick, shard))?;
    bar.finish_and_clear();
    match report {
        Some(report) => print_report(&report, &out),
        None => println!(
            "shard {}/{} done; its points are in {}; join the shards with `spindle merge`",
            shard.index,
            shard.count,
            out.join("points").display()
        ),
    }
    Ok(())
}

/// The scaling and silencing studies (told apart by their `study` key).
fn run_study(
    kind: &str,
    path: Option<&std::path::Path>,
    out: Option<PathBuf>,
    threads: Option<usize>,
) -> Result<()> {
    let path = path.ok_or_else(|| SpindleError::Usage("a study needs its config file".into()))?;
    let pool = thread_pool(threads)?;
    let progress = |line: &str| eprintln!("{line}");
    match kind {
        "scaling" => {
            let cfg = scaling::load_scaling(path)?;
            let out = out.unwrap_or_else(|| PathBuf::from("out").join(&cfg.name));
            eprintln!("running {} ({} runs) ...", cfg.name, cfg.points().len());
            let result = pool.install(|| scaling::run_scaling(&cfg, Some(&out), &progress))?;
            print!("{}", scaling::summary_text(&cfg, &result));
            println!("outputs: {} (summary.csv/json, fits.json, runs.csv, .npy, scaling.png/svg, manifest.json)", out.display());
        }
        "silencing" => {
            let cfg = silencing::load_silencing(path)?;
            let out = out.unwrap_or_else(|| PathBuf::from("out").join(&cfg.name));
            eprintln!("running {} ...", cfg.name);
            let result = pool.install(|| silencing::run_silencing(&cfg, Some(&out), &progress))?;
            print!("{}", silencing::summary_text(&cfg, &result));
            println!(
                "outputs: {} (summary.csv/json, runs.json, .npy, silencing.png/svg, manifest.json)",
                out.display()
            );
        }
        other => {
            return Err(SpindleError::invalid(
                "study",
                other,
                "known studies: scaling, silencing",
            ))
        }
    }
    Ok(())
}

fn merge(dirs: Vec<PathBuf>, out: Option<PathBuf>) -> Result<()> {
    let out = out.unwrap_or_else(|| dirs[0].clone());
    let report = balance::merge(&dirs, &out)?;
    print_report(&report, &out);
    Ok(())
}

fn thread_pool(threads: Option<usize>) -> Result<rayon::ThreadPool> {
    let mut pool = rayon::ThreadPoolBuilder::new();
    if let Some(n) = threads {
        if n == 0 {
            return Err(SpindleError::invalid("--threads", 0, "must be >= 1"));
        }
        pool = pool.num_threads(n);
    }
    pool.build()
        .map_err(|e| SpindleError::Usage(format!("cannot start thread pool: {e}")))
}

fn print_comparison(name: &str, plant: &str, rows: &[compare::Comparison], out: &std::path::Path) {
    println!(
        "{name} — spiking (SCN) vs rate (LQG) controller, {}, same noise",
        plant.to_uppercase()
    );
    println!();
    println!(
        "{:>9}  {:>6}  {:>10}  {:>10}  {:>10}  {:>12}  {:>9}  {:>25}  {:>5}",
        "sigma",
        "N",
        "RMSD rate",
        "RMSD spike",
        "dtheta rms",
        "xhat err (θ)",
        "fell r/s",
        "rate Hz aff/rec/mot",
        "CV"
    );
    for r in rows {
        let hz = |layer: &str| r.rate_hz_per_layer.get(layer).copied().unwrap_or(f64::NAN);
        println!(
            "{:>9.2e}  {:>6}  {:>8.4}°  {:>8.4}°  {:>8.4}°  {:>9.2e} rad  {:>4}/{:<4}  {:>7.1}/{:>7.1}/{:>7.1}  {:>5.2}",
            r.sigma,
            r.neurons,
            r.rmsd_deg_rate,
            r.rmsd_deg_spiking,
            r.theta_rms_diff_deg,
            r.xhat_rms_error.first().copied().unwrap_or(f64::NAN),
            if r.fell_rate { "yes" } else { "no" },
            if r.fell_spiking { "yes" } else { "no" },
            hz("afferent"),
            hz("recurrent"),
            hz("motor"),
            r.cv_isi
        );
    }
    println!();
    println!(
        "outputs: {} (comparison.json, raster .npy, figures)",
        out.display()
    );
}

fn progress_bar(total: u64) -> indicatif::ProgressBar {
    if std::io::stderr().is_terminal() {
        let bar = indicatif::ProgressBar::new(total);
        bar.set_style(
            indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} runs, ETA {eta}")
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        bar
    } else {
        indicatif::ProgressBar::hidden()
    }
}

/// The interval statistics, each rounded to the digits its interval supports.
fn print_statistics(st: &spindle::experiments::fig_stats::Statistics, event: &str) {
    let q = |e: &Option<spindle::analysis::intervals::Estimate>| {
        e.as_ref()
            .map(|e| e.quote())
            .unwrap_or_else(|| "not reached on this grid".into())
    };
    println!("statistics over seeds (estimate [95 % interval]):");
    println!(
        "  fall probability of one run crosses 50 % at sigma = {}",
        q(&st.first_lost_sigma)
    );
    for f in &st.first_fall_sigma_for_runs {
        println!(
            "  first fall among {:>2} runs (median) at sigma = {}",
            f.runs,
            f.sigma.quote()
        );
    }
    println!(
        "  largest controlled RMSD (median over seeds) = {} deg",
        q(&st.largest_controlled_rmsd_deg)
    );
    println!(
        "  expected proportion of time outside reaches 1 % at sigma = {}",
        q(&st.outside_1pct_sigma)
    );
    for x in &st.first_exit.sigma_for_runs {
        println!(
            "  {event} (median over {:>2} runs x {} s) at sigma = {}{}",
            x.runs,
            st.first_exit.duration_s,
            q(&x.sigma),
            x.rmsd_deg
                .map(|d| format!(", RMSD {d:.2} deg"))
                .unwrap_or_default()
        );
    }
}

fn print_report(r: &balance::BalanceReport, out: &std::path::Path) {
    let (lo, hi) = r.limit_interval_rad;
    let bicycle = r.plant != "cip";
    println!(
        "{} — rate (LQG) controller, {}",
        r.experiment,
        r.plant.to_uppercase()
    );
    println!(
        "limit interval of {}: [{lo:.4}, {hi:.4}] rad  ([{:.2}, {:.2}] deg)",
        r.limit_joint,
        lo.to_degrees(),
        hi.to_degrees()
    );
    println!();
    let angle = if bicycle { "CoG lean" } else { "theta" };
    println!(
        "{:>10}  {:>16}  {:>11}  {:>9}  {:>6}  {:>11}  {:>10}  {:>7}",
        "sigma",
        format!("RMSD {angle} (deg)"),
        "RMSD-c (deg)",
        "outside",
        "fell",
        format!("max |{}|", r.limit_joint),
        "max |u|",
        "sat"
    );
    for row in &r.rows {
        println!(
            "{:>10.3e}  {:>16.4}  {:>11.4}  {:>8.2}%  {:>5.0}%  {:>7.2} deg  {:>7.1} Nm  {:>6.2}%",
            row.sigma,
            row.rmsd_deg_mean,
            row.rmsd_target_deg_mean,
            100.0 * row.proportion_outside_mean,
            100.0 * row.fell_fraction,
            row.max_limit_joint_deg_mean,
            row.max_torque_nm,
            100.0 * row.saturated_fraction_mean
        );
    }
    println!();
    let event = if bicycle {
        "steering first exceeds the critical angle"
    } else {
        "CoG first leaves the area of support"
    };
    match (r.critical_sigma, r.rmsd_deg_at_critical) {
        (Some(s), Some(d)) if bicycle => println!("{event} at sigma = {s:.3e} (RMSD {d:.3} deg)"),
        (Some(s), Some(d)) => {
            println!("{event} at sigma = {s:.3e} (RMSD {d:.3} deg; tolerance line 1.5 deg)")
        }
        _ => println!("never outside the limit interval on this grid"),
    }
    if let Some(s) = r.first_fall_sigma {
        println!("first fall at sigma = {s:.3e}");
    }
    let largest = r
        .rows
        .iter()
        .filter(|row| row.fell_fraction == 0.0 && row.rmsd_deg_mean.is_finite())
        .map(|row| row.rmsd_deg_mean)
        .fold(f64::NAN, f64::max);
    println!("largest RMSD with no fall: {largest:.3} deg");
    print_statistics(&r.statistics, event);
    println!(
        "example sigma (PSD, trace): {:.3e}, RMSD {:.3} deg, PSD peak {}, mean frequency {}",
        r.example_sigma,
        r.rmsd_deg_at_example,
        hz(r.psd_peak_hz),
        hz(r.psd_mean_frequency_hz)
    );
    if let Some(sp) = &r.spiking {
        println!();
        println!(
            "spiking controller ({}, N = {}) on the same noise:",
            sp.network, sp.recurrent_neurons
        );
        println!(
            "{:>10}  {:>5}  {:>16}  {:>16}  {:>6}  {:>11}",
            "sigma",
            "runs",
            format!("RMSD {angle} (deg)"),
            "rate, same σ",
            "fell",
            format!("max |{}|", r.limit_joint)
        );
        for row in &sp.rows {
            let rate = r
                .rows
                .iter()
                .find(|q| q.sigma == row.sigma)
                .map_or(f64::NAN, |q| q.rmsd_deg_mean);
            println!(
                "{:>10.3e}  {:>5}  {:>16.4}  {:>16.4}  {:>5.0}%  {:>7.2} deg",
                row.sigma,
                row.runs,
                row.rmsd_deg_mean,
                rate,
                100.0 * row.fell_fraction,
                row.max_limit_joint_deg_mean
            );
        }
        match sp.first_fall_sigma {
            Some(s) => println!("spiking: first fall at sigma = {s:.3e}"),
            None => println!("spiking: no fall on its grid"),
        }
        if let Some(d) = sp.largest_controlled_rmsd_deg {
            println!("spiking: largest RMSD with no fall: {d:.3} deg");
        }
    }
    println!("outputs: {}  (wall {:.1} s)", out.display(), r.wall_s);
}

fn bench_scn(neurons: usize, duration_s: f64, mode: BenchMode, dt_s: f64, seed: u64) -> Result<()> {
    use spindle::network::bench::{bench_json_line, Mode};
    let mode = match mode {
        BenchMode::Event => Mode::Event,
        BenchMode::Clocked => Mode::Clocked { dt_s },
    };
    println!("{}", bench_json_line(neurons, duration_s, mode, seed)?);
    Ok(())
}

fn list() -> Result<()> {
    println!("experiments (spindle run experiments/<file>):");
    for (file, text) in spindle::config::SHIPPED_EXPERIMENTS {
        let description = if let Some(kind) = study::study_kind(text) {
            match kind.as_str() {
                "scaling" => scaling::parse_scaling(text, file, None)?.description,
                _ => silencing::parse_silencing(text, file, None)?.description,
            }
        } else if compare::is_comparison_text(text) {
            compare::parse_comparison(text, file, None)?.description
        } else {
            ExperimentConfig::parse(text, file)?.description
        };
        let default = if *text == DEFAULT_EXPERIMENT {
            "  [default]"
        } else {
            ""
        };
        println!("  {file:<36} {description}{default}");
    }
    println!("networks (the `network` of a comparison):");
    for (name, text) in spindle::network::spec::SHIPPED_NETWORKS {
        let spec = spindle::network::spec::NetworkSpec::parse(text, name)?;
        let file = format!("networks/{name}.toml");
        let mode = match spec.mode {
            spindle::network::spec::SimMode::Event { .. } => "event-driven".to_string(),
            spindle::network::spec::SimMode::Clocked { dt_s } => format!("clocked dt {dt_s} s"),
        };
        println!(
            "  {file:<36} {} recurrent (resolution {}), {} afferent and {} motor neurons per sign, \
             afferents code {}, {mode}",
            spec.recurrent.neurons,
            spec.recurrent.resolution,
            spec.afferent.neurons_per_sign,
            spec.motor.neurons_per_sign,
            match spec.afferent_code {
                spindle::network::spec::AfferentCode::Signal => "y",
                spindle::network::spec::AfferentCode::Innovation => "y - C x_hat",
            }
        );
    }
    Ok(())
}

fn hz(f: Option<f64>) -> String {
    f.map(|f| format!("{f:.3} Hz"))
        .unwrap_or_else(|| "n/a".into())
}

fn synth(
    plant: SynthPlant,
    dt_s: f64,
    sigma: f64,
    speed_mps: f64,
    params: Option<PathBuf>,
    json: bool,
) -> Result<()> {
    use spindle::config::WHIPPLE_TOML;
    use spindle::plants::{bdp, sdp, whipple};
    let value = match plant {
        SynthPlant::Cip => spindle::experiments::synth_plant("cip", dt_s, sigma)?,
        SynthPlant::Whipple => {
            let w = match &params {
                Some(p) => whipple::load_whipple(p)?,
                None => {
                    whipple::parse_whipple(WHIPPLE_TOML, "plants/whipple_benchmark.toml (shipped)")?
                }
            };
            whipple::synth_json(w.params(), speed_mps)?
        }
        SynthPlant::Bdp | SynthPlant::Sdp if params.is_some() => {
            let p = params.as_deref().unwrap_or(std::path::Path::new(""));
            match plant {
                SynthPlant::Bdp => bdp::synth_json(&bdp::load_bdp(p)?)?,
                _ => sdp::synth_json(&sdp::load_sdp(p)?)?,
            }
        }
        SynthPlant::Bdp => spindle::experiments::synth_plant("bdp", dt_s, sigma)?,
        SynthPlant::Sdp => spindle::experiments::synth_plant("sdp", dt_s, sigma)?,
    };
    if json {
        println!(
            "{}",
            serde_json::to_string(&value).map_err(|e| SpindleError::Usage(e.to_string()))?
        );
    } else {
        println!("{}", spindle::export::pretty_json(&value)?);
    }
    Ok(())
}
