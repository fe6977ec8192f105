//! The `spindle` command line: parse, load config, call the library, print.

use clap::{Parser, Subcommand, ValueEnum};
use spindle::config::DEFAULT_EXPERIMENT;
use spindle::error::{Result, SpindleError};
use spindle::experiments::dispatch::{self, AnyConfig, Source};
use spindle::experiments::runner::{self, Progress, RunOptions, Shard};
use spindle::experiments::study;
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
    /// summary. The config's top-level `kind` says what it is (sweep, comparison, scaling,
    /// silencing).
    Run {
        /// Experiment file (TOML). Without it the embedded default runs.
        experiment: Option<PathBuf>,
        /// Run folder (default: out/<experiment name>). Absent: created. A run folder of the
        /// same experiment: resumed. Of another experiment: refused (see --force). Any other
        /// non-empty folder: refused, untouched.
        #[arg(long)]
        out: Option<PathBuf>,
        /// Replace a run folder of another experiment, removing only what spindle wrote there.
        #[arg(long)]
        force: bool,
        /// Worker threads (default: all cores). Results do not depend on it.
        #[arg(long)]
        threads: Option<usize>,
        /// Run only the points that the cost-balanced plan assigns to shard i of n (0-based,
        /// e.g. 0/4; see `spindle plan`), storing them in the run folder; join the shards
        /// with `spindle merge`.
        #[arg(long)]
        shard: Option<String>,
    },
    /// Join the run folders of an experiment's shards into one run folder (default: the
    /// first folder). Nothing is recomputed; missing points are named.
    Merge {
        /// Shard run folders.
        #[arg(required = true)]
        dirs: Vec<PathBuf>,
        /// Folder to write the merged run to.
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Show an experiment's points with their estimated costs and the cost-balanced
    /// assignment to shards that `--shard i/n` follows.
    Plan {
        /// Experiment file (TOML).
        experiment: PathBuf,
        /// Number of shards.
        #[arg(long, default_value_t = 1)]
        shards: usize,
        /// Print one JSON object instead of a table.
        #[arg(long)]
        json: bool,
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
        /// Control period dt (s; default 0.01). Not for `whipple`.
        #[arg(long)]
        dt_s: Option<f64>,
        /// Noise scale σ ((rad/s²)², the variance of the pure sensory noise; default 1). Not
        /// for `whipple`.
        #[arg(long)]
        sigma: Option<f64>,
        /// Forward speed for `whipple` (m/s; default 5).
        #[arg(long)]
        speed_mps: Option<f64>,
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
        /// Spike-time tolerance of the event mode (s): spikes are located to within it.
        #[arg(long, default_value_t = 1e-12)]
        time_tol_s: f64,
    },
    /// The benchmark over several N: event-mode µs per spike, the wall-time slope in N, and
    /// the ratio to the clocked mode (forward Euler, one spike per step) at each N, from
    /// alternating runs.
    Sweep {
        /// Network sizes, comma-separated.
        #[arg(long, value_delimiter = ',', default_values_t = vec![100, 400, 1600])]
        neurons: Vec<usize>,
        /// Simulated time per run (s).
        #[arg(long, default_value_t = 2.0)]
        duration_s: f64,
        /// Runs per N and mode (medians are reported).
        #[arg(long, default_value_t = 3)]
        reps: usize,
        /// Step of the clocked runs (s); must divide the 1 ms sample period.
        #[arg(long, default_value_t = 1e-4)]
        dt_s: f64,
        /// Largest N also run clocked.
        #[arg(long, default_value_t = 1600)]
        clocked_max: usize,
        /// Event mode only.
        #[arg(long)]
        no_clocked: bool,
        /// Seed of the random decoder directions.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// One JSON line per N and one for the slope, instead of the table.
        #[arg(long)]
        json: bool,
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
        None => run_experiment(None, None, false, None, None),
        Some(Command::Run {
            experiment,
            out,
            force,
            threads,
            shard,
        }) => run_experiment(experiment, out, force, threads, shard),
        Some(Command::Merge { dirs, out }) => merge(dirs, out),
        Some(Command::Plan {
            experiment,
            shards,
            json,
        }) => plan(&experiment, shards, json),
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
            time_tol_s,
        })) => bench_scn(neurons, duration_s, mode, dt_s, seed, time_tol_s),
        Some(Command::Bench(BenchCommand::Sweep {
            neurons,
            duration_s,
            reps,
            dt_s,
            clocked_max,
            no_clocked,
            seed,
            json,
        })) => {
            let spec = spindle::network::bench::SweepSpec {
                neurons,
                duration_s,
                reps,
                seed,
                dt_s: (!no_clocked).then_some(dt_s),
                clocked_max,
            };
            bench_sweep(&spec, json)
        }
    };
    match outcome {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}

/// Progress on stderr: a bar on a terminal, otherwise a plain line every tenth of the points
/// and one per computed point that has something to say.
fn progress_printer() -> (indicatif::ProgressBar, impl Fn(&Progress) + Sync) {
    let bar = if std::io::stderr().is_terminal() {
        let bar = indicatif::ProgressBar::new(0);
        bar.set_style(
            indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} points, ETA {eta}")
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        bar
    } else {
        indicatif::ProgressBar::hidden()
    };
    let plain = bar.is_hidden();
    let b = bar.clone();
    let tick = move |p: &Progress| {
        b.set_length(p.total as u64);
        b.set_position(p.done as u64);
        if let Some(line) = &p.line {
            b.suspend(|| eprintln!("  [{}/{}] {}", p.done, p.total, line.trim_start()));
        } else if plain {
            let tenth = |k: usize| k * 10 / p.total.max(1);
            if tenth(p.done) != tenth(p.done - 1) || p.done == p.total {
                eprintln!("  {}/{} points done", p.done, p.total);
            }
        }
    };
    (bar, tick)
}

fn run_experiment(
    experiment: Option<PathBuf>,
    out: Option<PathBuf>,
    force: bool,
    threads: Option<usize>,
    shard: Option<String>,
) -> Result<()> {
    let shard = shard.as_deref().map(Shard::parse).transpose()?;
    runner::thread_pool(threads)?;
    let cfg = match &experiment {
        Some(path) => AnyConfig::load(Source::Path(path))?,
        None => AnyConfig::load(Source::Embedded)?,
    };
    let dir = dispatch::default_out(&cfg, out.as_deref());
    let plan = dispatch::plan(&cfg, shard.map_or(1, |s| s.count))?;
    let mine = plan
        .points
        .iter()
        .filter(|p| shard.is_none_or(|s| p.shard == s.index))
        .count();
    match shard {
        Some(s) => eprintln!(
            "running {} ({}), shard {}/{}: {mine} of {} points ...",
            cfg.name(),
            cfg.kind().name(),
            s.index,
            s.count,
            plan.points.len()
        ),
        None => eprintln!(
            "running {} ({}, {mine} points) ...",
            cfg.name(),
            cfg.kind().name()
        ),
    }
    let (bar, tick) = progress_printer();
    let opts = RunOptions {
        threads,
        shard,
        force,
        cancel: None,
        progress: Some(&tick),
    };
    let done = dispatch::run_any(&cfg, Some(&dir), &opts)?;
    bar.finish_and_clear();
    if done.complete {
        print!("{}", done.summary_text);
    } else {
        println!(
            "{} of {} points stored in {}; {} missing (other shards); join the shards with `spindle merge`",
            done.points_total - done.missing.len(),
            done.points_total,
            dir.display(),
            done.missing.len()
        );
        // A shard's own failed points, so they are seen before the merge.
        print!(
            "{}",
            spindle::experiments::runner::failure_warning(&done.failed, done.points_total)
        );
    }
    Ok(())
}

fn merge(dirs: Vec<PathBuf>, out: Option<PathBuf>) -> Result<()> {
    let out = out.unwrap_or_else(|| dirs[0].clone());
    let done = dispatch::merge(&dirs, &out, &RunOptions::default())?;
    print!("{}", done.summary_text);
    Ok(())
}

fn plan(experiment: &std::path::Path, shards: usize, json: bool) -> Result<()> {
    let cfg = AnyConfig::load(Source::Path(experiment))?;
    let plan = dispatch::plan(&cfg, shards)?;
    if json {
        println!("{}", spindle::export::pretty_json(&plan)?);
        return Ok(());
    }
    println!(
        "{} ({}): {} points, estimated {:.1} core-s in all",
        plan.experiment,
        plan.kind,
        plan.points.len(),
        plan.total_cost_s
    );
    for (i, c) in plan.shard_cost_s.iter().enumerate() {
        let n = plan.points.iter().filter(|p| p.shard == i).count();
        println!("  shard {i}/{}: {n} points, {c:.1} core-s", plan.shards);
    }
    println!("{:<28} {:>12} {:>6}", "point", "cost (s)", "shard");
    for p in &plan.points {
        println!("{:<28} {:>12.3} {:>6}", p.key, p.cost_s, p.shard);
    }
    Ok(())
}

/// A benchmark parameter the library names by its field, renamed to the flag that set it.
fn as_flag(e: SpindleError) -> SpindleError {
    match e {
        SpindleError::InvalidParameter {
            field,
            value,
            reason,
        } if ["neurons", "duration_s", "dt_s", "time_tol_s", "reps"].contains(&field.as_str()) => {
            SpindleError::InvalidParameter {
                field: format!("--{}", field.replace('_', "-")),
                value,
                reason,
            }
        }
        other => other,
    }
}

fn bench_sweep(spec: &spindle::network::bench::SweepSpec, json: bool) -> Result<()> {
    let sweep = spindle::network::bench::run_sweep(spec).map_err(as_flag)?;
    if json {
        for row in &sweep.rows {
            let line = serde_json::to_string(row)
                .map_err(|e| SpindleError::Usage(format!("cannot serialise: {e}")))?;
            println!("{line}");
        }
        if let Some(f) = &sweep.slope {
            let line = serde_json::to_string(f)
                .map_err(|e| SpindleError::Usage(format!("cannot serialise: {e}")))?;
            println!("{line}");
        }
        return Ok(());
    }
    let clocked = match spec.dt_s {
        Some(dt) => format!("clocked = forward Euler, one spike per step, dt {dt:e} s"),
        None => "event mode only".into(),
    };
    println!(
        "bench sweep: SCN benchmark, T = {} s, {} alternating runs per N and mode (medians); {clocked}",
        spec.duration_s, spec.reps
    );
    println!(
        "{:>9} {:>10} {:>14} {:>10} {:>10} {:>15} {:>10} {:>14}",
        "N",
        "spikes",
        "event wall s",
        "µs/spike",
        "rel_rmse",
        "clocked wall s",
        "rel_rmse",
        "clocked/event"
    );
    for r in &sweep.rows {
        let opt = |v: Option<f64>, f: &dyn Fn(f64) -> String| v.map_or("—".into(), f);
        println!(
            "{:>9} {:>10} {:>14.4} {:>10.2} {:>10.2e} {:>15} {:>10} {:>14}",
            r.neurons,
            r.spikes,
            r.event_wall_s,
            r.us_per_spike,
            r.event_rel_rmse,
            opt(r.clocked_wall_s, &|v| format!("{v:.4}")),
            opt(r.clocked_rel_rmse, &|v| format!("{v:.2e}")),
            opt(r.clocked_over_event, &|v| format!("{v:.1}×")),
        );
    }
    match &sweep.slope {
        Some(f) => println!(
            "event wall-time slope in N over {} sizes: {:.2} ± {:.2} (95 %)",
            f.points, f.wall_slope, f.wall_slope_ci95
        ),
        None => println!("event wall-time slope: needs three sizes or more"),
    }
    Ok(())
}

fn bench_scn(
    neurons: usize,
    duration_s: f64,
    mode: BenchMode,
    dt_s: f64,
    seed: u64,
    time_tol_s: f64,
) -> Result<()> {
    use spindle::network::bench::{bench_json_line, BenchSpec, Mode};
    let mode = match mode {
        BenchMode::Event => Mode::Event,
        BenchMode::Clocked => Mode::Clocked { dt_s },
    };
    let spec = BenchSpec {
        time_tol_s,
        ..BenchSpec::new(neurons, duration_s, mode, seed)
    };
    println!("{}", bench_json_line(&spec).map_err(as_flag)?);
    Ok(())
}

fn list() -> Result<()> {
    println!("experiments (spindle run experiments/<file>):");
    for (file, text) in spindle::config::SHIPPED_EXPERIMENTS {
        let cfg = AnyConfig::load(Source::Text {
            text,
            origin: file,
            base_dir: None,
        })?;
        let default = if *text == DEFAULT_EXPERIMENT {
            "  [default]"
        } else {
            ""
        };
        println!(
            "  {file:<36} {:<11} {}{default}",
            cfg.kind().name(),
            cfg.description()
        );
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

fn synth(
    plant: SynthPlant,
    dt_s: Option<f64>,
    sigma: Option<f64>,
    speed_mps: Option<f64>,
    params: Option<PathBuf>,
    json: bool,
) -> Result<()> {
    use spindle::config::WHIPPLE_TOML;
    use spindle::plants::{bdp, sdp, whipple};
    let refuse = |flag: &str, why: &str| Err(SpindleError::invalid(flag, "given", why));
    let linearisation_only = matches!(plant, SynthPlant::Bdp | SynthPlant::Sdp) && params.is_some();
    if speed_mps.is_some() && !matches!(plant, SynthPlant::Whipple) {
        return refuse("--speed-mps", "only `synth whipple` takes a speed (the BDP and SDP speeds are in their parameter files)");
    }
    if params.is_some() && matches!(plant, SynthPlant::Cip) {
        return refuse("--params", "`synth cip` uses the paper's CIP parameters (plants/cip.toml); give a CIP file through an experiment's [plant] file");
    }
    if (dt_s.is_some() || sigma.is_some())
        && (matches!(plant, SynthPlant::Whipple) || linearisation_only)
    {
        return refuse(
            "--dt-s/--sigma",
            "this prints the plant's matrices only: no LQG design, so no control period or noise",
        );
    }
    let (dt_s, sigma) = (dt_s.unwrap_or(0.01), sigma.unwrap_or(1.0));
    let value = match plant {
        SynthPlant::Cip => spindle::experiments::synth_plant("cip", dt_s, sigma)?,
        SynthPlant::Whipple => {
            let w = match &params {
                Some(p) => whipple::load_whipple(p)?,
                None => {
                    whipple::parse_whipple(WHIPPLE_TOML, "plants/whipple_benchmark.toml (shipped)")?
                }
            };
            whipple::synth_json(w.params(), speed_mps.unwrap_or(5.0))?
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
