//! Running any experiment: one harness for sweeps, comparisons and studies.
//!
//! An experiment kind implements [`Experiment`]: its identity, its independent points (each
//! with a key and an estimated cost), the function that computes one point, and the summary
//! and writers of the whole. The harness does the rest, the same way for every kind:
//! - prepares (validates, designs) before touching the disk, then opens the run folder
//!   ([`super::run_folder`]), so a bad config or a bad `--out` fails before anything runs;
//! - loads stored points, computes the missing ones this shard owns in parallel (largest
//!   cost first), stores each as it finishes;
//! - a point whose simulation fails (an engine runaway, the integrator's step size collapsing:
//!   [`SpindleError::simulation_failure`]) is that point's result: the kind records it as a
//!   failed point ([`Experiment::failed`]: NaN metrics, `failed = true` and the reason, the
//!   shared [`Failure`]), stores it like any other (a resume does not recompute it), its
//!   tables show it, and the run completes; [`Outcome::failed`] names every failed point.
//!   Any other error (config, usage, disk) in one point does not stop the others either, and
//!   is reported, in point order, after they finished; then the run fails;
//! - when every point is present, summarises and writes the results; otherwise says which
//!   points are missing.
//!
//! Results depend on the points only, and points on the config only, so a run gives the same
//! bytes at any thread count, sharded or not, interrupted or not.

use super::run_folder::{read_stamp, Identity, PointStore, RunFolder, Stamp};
use crate::config::{Kind, Replay};
use crate::error::{Result, SpindleError};
use crate::export::manifest::Manifest;
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Mutex;

/// Most worker threads a run may ask for.
pub const MAX_THREADS: usize = 1024;

/// One point of an experiment.
#[derive(Clone, Debug, Serialize)]
pub struct PointSpec {
    /// File-name-safe, unique within the experiment.
    pub key: String,
    /// Estimated cost in seconds of one core (see each kind's cost model).
    pub cost_s: f64,
}

/// Whether a point's simulation failed, and why (module docs): flattened into every kind's
/// point and table row as `failed` and `failure`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Failure {
    pub failed: bool,
    /// The simulation error, context included (None when the point ran).
    pub failure: Option<String>,
}

impl Failure {
    /// A failed point with its reason.
    pub fn of(reason: impl Into<String>) -> Self {
        Failure {
            failed: true,
            failure: Some(reason.into()),
        }
    }

    /// The reason, if the point failed.
    pub fn reason(&self) -> Option<&str> {
        self.failure.as_deref().filter(|_| self.failed)
    }

    /// The two CSV fields `failed,failure` (the reason quoted, on one line: it may hold
    /// commas and line breaks).
    pub fn csv(&self) -> String {
        match self.reason() {
            None => format!("{},", self.failed),
            Some(r) => format!(
                "{},\"{}\"",
                self.failed,
                r.replace('"', "\"\"").replace('\n', " ")
            ),
        }
    }
}

/// A point that failed in simulation, for the summary's warning.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FailedPoint {
    pub key: String,
    pub reason: String,
}

/// The warning lines a run's summary ends with when points failed (empty if none did).
pub fn failure_warning(failed: &[FailedPoint], total: usize) -> String {
    if failed.is_empty() {
        return String::new();
    }
    let mut s = format!(
        "warning: {} of {total} points failed in simulation (recorded as failed runs, NaN metrics and the reason in the tables):\n",
        failed.len()
    );
    for f in failed {
        let _ = writeln!(s, "  {}: {}", f.key, f.reason);
    }
    s
}

/// A kind of experiment (module docs).
pub trait Experiment: Sync {
    /// What one point leaves behind.
    type Point: Serialize + DeserializeOwned + Send + Sync;
    /// State built once before any point runs (plant, designs, networks).
    type Prepared: Sync;
    /// The summary of all points.
    type Output: Send;

    fn kind(&self) -> Kind;
    fn name(&self) -> &str;
    fn seed(&self) -> u64;
    /// The result-relevant, fully resolved content.
    fn identity(&self) -> Result<serde_json::Value>;
    /// What rebuilds this config in a merge.
    fn replay(&self) -> Result<Replay>;
    /// The config for `config.json` and the manifest.
    fn config_json(&self) -> serde_json::Value;
    fn prepare(&self) -> Result<Self::Prepared>;
    fn points(&self, prep: &Self::Prepared) -> Vec<PointSpec>;
    fn compute(&self, prep: &Self::Prepared, index: usize) -> Result<Self::Point>;
    /// Point `index` as a failed run: its identity (σ, seed, …), NaN metrics, and `failure`.
    fn failed(&self, prep: &Self::Prepared, index: usize, failure: Failure) -> Self::Point;
    /// What a point records of a failure (a stored point may be a failed one).
    fn failure_of<'p>(&self, point: &'p Self::Point) -> &'p Failure;
    /// A progress line for a freshly computed point (None: the counter only).
    fn describe(&self, _point: &Self::Point) -> Option<String> {
        None
    }
    /// Summarises the points (grid order). `computed` of them were computed now.
    fn summarise(
        &self,
        prep: &Self::Prepared,
        points: Vec<Self::Point>,
        computed: usize,
    ) -> Result<Self::Output>;
    /// Writes the results into the staging folder.
    fn write(
        &self,
        prep: &Self::Prepared,
        out: &Self::Output,
        stage: &mut super::run_folder::Stage,
    ) -> Result<()>;
}

/// A slice of the points: the points a cost-balanced plan assigns to shard `index` of
/// `count` ([`assign`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shard {
    pub index: usize,
    pub count: usize,
}

impl Shard {
    /// Every point.
    pub const ALL: Shard = Shard { index: 0, count: 1 };
    /// No point: only stored points are used (merging).
    pub const NONE: Shard = Shard { index: 1, count: 1 };

    /// Parses `i/n` (0 ≤ i < n ≤ 100 000).
    pub fn parse(text: &str) -> Result<Self> {
        let bad =
            || SpindleError::invalid("--shard", text, "expected i/n with 0 <= i < n <= 100000");
        let (i, n) = text.split_once('/').ok_or_else(bad)?;
        let (index, count): (usize, usize) = (
            i.trim().parse().map_err(|_| bad())?,
            n.trim().parse().map_err(|_| bad())?,
        );
        if count == 0 || index >= count || count > 100_000 {
            return Err(bad());
        }
        Ok(Shard { index, count })
    }
}

/// Assigns each point to one of `shards` shards, balancing estimated cost: points in
/// decreasing cost (ties by index) go to the least loaded shard (ties to the lowest).
/// Deterministic, so every shard of a job array computes the same plan.
pub fn assign(points: &[PointSpec], shards: usize) -> Vec<usize> {
    let shards = shards.max(1);
    let mut order: Vec<usize> = (0..points.len()).collect();
    order.sort_by(|&a, &b| {
        points[b]
            .cost_s
            .total_cmp(&points[a].cost_s)
            .then(a.cmp(&b))
    });
    let mut load = vec![0.0f64; shards];
    let mut owner = vec![0usize; points.len()];
    for k in order {
        let s = (0..shards)
            .min_by(|&x, &y| load[x].total_cmp(&load[y]).then(x.cmp(&y)))
            .unwrap_or(0);
        load[s] += points[k].cost_s.max(0.0);
        owner[k] = s;
    }
    owner
}

/// What a caller can ask of a run besides its config.
#[derive(Clone, Copy, Default)]
pub struct RunOptions<'a> {
    /// Worker threads (default: all cores).
    pub threads: Option<usize>,
    /// Only these points are computed (default: all).
    pub shard: Option<Shard>,
    /// Replace a run folder of another experiment (only what spindle wrote there).
    pub force: bool,
    /// Set to stop after the points under way (they are stored; a rerun resumes).
    pub cancel: Option<&'a AtomicBool>,
    /// Called after every point (stored or computed).
    pub progress: Option<&'a (dyn Fn(&Progress) + Sync)>,
}

/// One progress event.
#[derive(Clone, Debug)]
pub struct Progress {
    pub done: usize,
    pub total: usize,
    /// Computed now (false: found stored).
    pub computed: bool,
    pub line: Option<String>,
}

/// A finished invocation.
pub struct Outcome<O> {
    /// The summary, when every point is present.
    pub output: Option<O>,
    /// Keys of the points still missing (another shard's, or a failed merge's).
    pub missing: Vec<String>,
    /// The points present (stored or computed now) that failed in simulation, point order.
    pub failed: Vec<FailedPoint>,
    pub points_total: usize,
    pub points_computed: usize,
    /// The run folder, if one was written.
    pub folder: Option<PathBuf>,
}

/// Builds the worker pool a run asks for.
pub fn thread_pool(threads: Option<usize>) -> Result<rayon::ThreadPool> {
    let mut pool = rayon::ThreadPoolBuilder::new();
    if let Some(n) = threads {
        if n == 0 || n > MAX_THREADS {
            return Err(SpindleError::invalid(
                "--threads",
                n,
                format!("must lie in 1..={MAX_THREADS}"),
            ));
        }
        pool = pool.num_threads(n);
    }
    pool.build()
        .map_err(|e| SpindleError::Usage(format!("cannot start thread pool: {e}")))
}

fn stamp_of<E: Experiment>(exp: &E) -> Result<Stamp> {
    let identity = Identity::new(exp.kind().name(), exp.identity()?);
    Ok(Stamp {
        tool: "spindle".into(),
        schema: super::run_folder::POINT_SCHEMA,
        hash: identity.hash(),
        identity,
        config: exp.replay()?,
    })
}

/// Runs `exp` (module docs); `out` is its run folder, if one is to be written.
pub fn run_experiment<E: Experiment>(
    exp: &E,
    out: Option<&Path>,
    opts: &RunOptions<'_>,
) -> Result<Outcome<E::Output>> {
    run_with(exp, out, opts, None)
}

/// As [`run_experiment`]; with `merge_from`, the points of those run folders are copied in
/// first (after checking they hold the same experiment).
pub fn run_with<E: Experiment>(
    exp: &E,
    out: Option<&Path>,
    opts: &RunOptions<'_>,
    merge_from: Option<&[PathBuf]>,
) -> Result<Outcome<E::Output>> {
    let pool = thread_pool(opts.threads)?;
    pool.install(|| {
        let started = std::time::Instant::now();
        let prep = exp.prepare()?;
        let points = exp.points(&prep);
        let shard = opts.shard.unwrap_or(Shard::ALL);
        if shard != Shard::ALL && out.is_none() {
            return Err(SpindleError::Usage(
                "a shard needs an output folder for its points".into(),
            ));
        }
        let stamp = stamp_of(exp)?;
        let folder = match out {
            Some(dir) => Some(RunFolder::open(dir, stamp.clone(), opts.force)?.0),
            None => None,
        };
        let store = folder.as_ref().map(|f| f.points());
        if let (Some(store), Some(dirs)) = (&store, merge_from) {
            copy_points(&stamp, store, dirs, &points)?;
        }
        let owner = assign(&points, shard.count);
        let owns = |k: usize| shard != Shard::NONE && owner[k] == shard.index;
        let (found, computed) = gather(exp, &prep, &points, store.as_ref(), &owns, opts)?;
        let total = points.len();
        let failed: Vec<FailedPoint> = found
            .iter()
            .zip(&points)
            .filter_map(|(f, p)| {
                let reason = exp.failure_of(f.as_ref()?).reason()?;
                Some(FailedPoint {
                    key: p.key.clone(),
                    reason: reason.to_string(),
                })
            })
            .collect();
        let missing: Vec<String> = found
            .iter()
            .zip(&points)
            .filter(|(f, _)| f.is_none())
            .map(|(_, p)| p.key.clone())
            .collect();
        if !missing.is_empty() {
            return Ok(Outcome {
                output: None,
                missing,
                failed,
                points_total: total,
                points_computed: computed,
                folder: out.map(Path::to_path_buf),
            });
        }
        let all: Vec<E::Point> = found.into_iter().flatten().collect();
        let output = exp.summarise(&prep, all, computed)?;
        if let Some(folder) = &folder {
            let mut manifest =
                Manifest::new(exp.name(), exp.kind().name(), exp.seed(), exp.config_json());
            manifest.identity_hash = stamp.hash.clone();
            manifest.points_total = total;
            manifest.points_computed = computed;
            manifest.wall_s = started.elapsed().as_secs_f64();
            folder.complete(manifest, |stage| {
                stage.json("config.json", &exp.config_json())?;
                exp.write(&prep, &output, stage)
            })?;
        }
        Ok(Outcome {
            output: Some(output),
            missing,
            failed,
            points_total: total,
            points_computed: computed,
            folder: out.map(Path::to_path_buf),
        })
    })
}

/// Every point: stored, computed now (if owned), or missing; and how many were computed.
fn gather<E: Experiment>(
    exp: &E,
    prep: &E::Prepared,
    points: &[PointSpec],
    store: Option<&PointStore>,
    owns: &(dyn Fn(usize) -> bool + Sync),
    opts: &RunOptions<'_>,
) -> Result<(Vec<Option<E::Point>>, usize)> {
    let total = points.len();
    let mut order: Vec<usize> = (0..total).collect();
    // The longest points first, so they do not start last.
    order.sort_by(|&a, &b| {
        points[b]
            .cost_s
            .total_cmp(&points[a].cost_s)
            .then(a.cmp(&b))
    });
    let slots: Mutex<Vec<Option<Result<E::Point>>>> =
        Mutex::new((0..total).map(|_| None).collect());
    let next = AtomicUsize::new(0);
    let done = AtomicUsize::new(0);
    let computed = AtomicUsize::new(0);
    let cancelled = || {
        opts.cancel
            .as_ref()
            .is_some_and(|c| c.load(Ordering::Relaxed))
    };
    let report = |line: Option<String>, fresh: bool| {
        let d = done.fetch_add(1, Ordering::Relaxed) + 1;
        if let Some(p) = &opts.progress {
            p(&Progress {
                done: d,
                total,
                computed: fresh,
                line,
            });
        }
    };
    let work = || loop {
        if cancelled() {
            break;
        }
        let n = next.fetch_add(1, Ordering::Relaxed);
        let Some(&k) = order.get(n) else { break };
        let key = &points[k].key;
        let result = match store.map(|s| s.load::<E::Point>(key)).transpose() {
            Err(e) => Some(Err(e)),
            Ok(Some(Some(p))) => {
                report(None, false);
                Some(Ok(p))
            }
            Ok(_) if !owns(k) => None,
            Ok(_) => {
                // A simulation failure is this point's result; anything else is an error.
                let r = match exp.compute(prep, k) {
                    Err(e) => match e.simulation_failure() {
                        Some(reason) => Ok(exp.failed(prep, k, Failure::of(reason))),
                        None => Err(e),
                    },
                    ok => ok,
                }
                .and_then(|p| {
                    if let Some(s) = store {
                        s.save(key, &p)?;
                    }
                    Ok(p)
                });
                if let Ok(p) = &r {
                    computed.fetch_add(1, Ordering::Relaxed);
                    let line = match exp.failure_of(p).reason() {
                        Some(why) => Some(format!("  {key} FAILED: {why}")),
                        None => exp.describe(p),
                    };
                    report(line, true);
                }
                Some(r.map_err(|e| point_error(key, e)))
            }
        };
        if let (Some(r), Ok(mut slots)) = (result, slots.lock()) {
            slots[k] = Some(r);
        }
    };
    let workers = rayon::current_num_threads().clamp(1, total.max(1));
    rayon::scope(|s| {
        for _ in 0..workers {
            s.spawn(|_| work());
        }
    });
    if cancelled() {
        return Err(SpindleError::Usage(
            "run cancelled; the points finished so far are stored, and a rerun resumes".into(),
        ));
    }
    let slots = slots
        .into_inner()
        .map_err(|_| SpindleError::Usage("a worker panicked".into()))?;
    let mut found = Vec::with_capacity(total);
    let mut errors = Vec::new();
    for slot in slots {
        match slot {
            Some(Ok(p)) => found.push(Some(p)),
            Some(Err(e)) => {
                errors.push(e);
                found.push(None);
            }
            None => found.push(None),
        }
    }
    if let Some(first) = errors.into_iter().next() {
        // The first failure in point order: the same message at any thread count.
        return Err(first);
    }
    Ok((found, computed.into_inner()))
}

fn point_error(key: &str, e: SpindleError) -> SpindleError {
    match e {
        SpindleError::Usage(m) => SpindleError::Usage(format!("point {key}: {m}")),
        other => SpindleError::Usage(format!("point {key}: {other}")),
    }
}

/// Copies into `store` every point of `dirs` it lacks, after checking they hold the same
/// experiment.
fn copy_points(
    stamp: &Stamp,
    store: &PointStore,
    dirs: &[PathBuf],
    points: &[PointSpec],
) -> Result<()> {
    for d in dirs {
        let theirs = read_stamp(d)?;
        if theirs.hash != stamp.hash {
            let diff = super::run_folder::differences(
                &theirs.identity.content,
                &stamp.identity.content,
                8,
            );
            return Err(SpindleError::Usage(format!(
                "{} holds a different experiment than the first folder; fields that differ:\n  {}",
                d.display(),
                diff.join("\n  ")
            )));
        }
    }
    for p in points {
        if store.has(&p.key) {
            continue;
        }
        for d in dirs {
            if store.copy_from(&PointStore::of(d), &p.key)? {
                break;
            }
        }
    }
    Ok(())
}

/// The points of a config with their estimated costs and a cost-balanced assignment.
#[derive(Clone, Debug, Serialize)]
pub struct Plan {
    pub experiment: String,
    pub kind: String,
    pub shards: usize,
    pub points: Vec<PlannedPoint>,
    /// Estimated core-seconds per shard.
    pub shard_cost_s: Vec<f64>,
    pub total_cost_s: f64,
}

#[derive(Clone, Debug, Serialize)]
pub struct PlannedPoint {
    pub key: String,
    pub cost_s: f64,
    pub shard: usize,
}

/// The plan of `exp` over `shards` shards.
pub fn plan_of<E: Experiment>(exp: &E, shards: usize) -> Result<Plan> {
    let prep = exp.prepare()?;
    let points = exp.points(&prep);
    let owner = assign(&points, shards);
    let mut shard_cost_s = vec![0.0; shards.max(1)];
    for (p, &s) in points.iter().zip(&owner) {
        shard_cost_s[s] += p.cost_s;
    }
    Ok(Plan {
        experiment: exp.name().to_string(),
        kind: exp.kind().name().to_string(),
        shards: shards.max(1),
        total_cost_s: shard_cost_s.iter().sum(),
        shard_cost_s,
        points: points
            .into_iter()
            .zip(owner)
            .map(|(p, shard)| PlannedPoint {
                key: p.key,
                cost_s: p.cost_s,
                shard,
            })
            .collect(),
    })
}
