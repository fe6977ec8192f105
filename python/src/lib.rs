//! The native half of the `spindle` Python package (`spindle._native`): thin wrappers that
//! call the Rust library and hand back numpy arrays. The Python half (`spindle/__init__.py`)
//! adds the `Run` class, `load`, and the NIR export.

use numpy::{PyArray1, PyArrayMethods};
use pyo3::create_exception;
use pyo3::exceptions::{PyException, PyRuntimeError};
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyFloat, PyList, PyString};
use spindle::network::spec::NetworkSpec;
use spindle::{CompiledController, Problem, LAYER_NAMES};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc};
use std::time::Duration;

create_exception!(
    spindle,
    SpindleError,
    PyException,
    "A spindle error: the message is the one the command line prints after `error: `."
);

fn err(e: spindle::SpindleError) -> PyErr {
    SpindleError::new_err(e.to_string())
}

/// A row-major numpy array of `shape` from `data`.
fn array<'py, T: numpy::Element>(
    py: Python<'py>,
    data: Vec<T>,
    shape: &[usize],
) -> PyResult<Bound<'py, PyAny>> {
    let flat = PyArray1::from_vec(py, data);
    Ok(match shape {
        [_] => flat.into_any(),
        _ => flat.reshape(shape.to_vec())?.into_any(),
    })
}

fn matrix<'py>(py: Python<'py>, m: &nalgebra::DMatrix<f64>) -> PyResult<Bound<'py, PyAny>> {
    // nalgebra stores columns; numpy code expects rows.
    let rows: Vec<f64> = (0..m.nrows())
        .flat_map(|i| (0..m.ncols()).map(move |j| m[(i, j)]))
        .collect();
    array(py, rows, &[m.nrows(), m.ncols()])
}

fn vector<'py>(py: Python<'py>, v: &[f64]) -> PyResult<Bound<'py, PyAny>> {
    array(py, v.to_vec(), &[v.len()])
}

/// JSON to Python: numeric lists become float64 arrays, lists of equal-length numeric lists
/// 2-D arrays (every matrix of `spindle synth --json` is a list of rows), the rest dicts, lists
/// and scalars. f64 values are carried bit for bit.
fn json_to_py<'py>(py: Python<'py>, v: &serde_json::Value) -> PyResult<Bound<'py, PyAny>> {
    use serde_json::Value;
    let numbers = |a: &[Value]| -> Option<Vec<f64>> { a.iter().map(Value::as_f64).collect() };
    Ok(match v {
        Value::Null => py.None().into_bound(py),
        Value::Bool(b) => PyBool::new(py, *b).to_owned().into_any(),
        Value::Number(n) => match (n.as_i64(), n.as_u64()) {
            (Some(i), _) => i.into_pyobject(py)?.into_any(),
            (None, Some(u)) => u.into_pyobject(py)?.into_any(),
            _ => PyFloat::new(py, n.as_f64().unwrap_or(f64::NAN)).into_any(),
        },
        Value::String(s) => PyString::new(py, s).into_any(),
        Value::Array(a) if !a.is_empty() => {
            if let Some(flat) = numbers(a) {
                return vector(py, &flat);
            }
            let rows: Option<Vec<Vec<f64>>> = a
                .iter()
                .map(|r| r.as_array().and_then(|r| numbers(r)))
                .collect();
            match rows {
                Some(rows) if rows.iter().all(|r| r.len() == rows[0].len()) => {
                    let (r, c) = (rows.len(), rows[0].len());
                    array(py, rows.concat(), &[r, c])?
                }
                _ => {
                    let items = a
                        .iter()
                        .map(|x| json_to_py(py, x))
                        .collect::<PyResult<Vec<_>>>()?;
                    PyList::new(py, items)?.into_any()
                }
            }
        }
        Value::Array(_) => PyList::empty(py).into_any(),
        Value::Object(o) => {
            let d = PyDict::new(py);
            for (k, x) in o {
                d.set_item(k, json_to_py(py, x)?)?;
            }
            d.into_any()
        }
    })
}

/// The controller of `spindle synth PLANT --json` as a dict (see `spindle.synth`).
#[pyfunction]
#[pyo3(signature = (plant, dt_s=0.01, sigma=1.0, speed_mps=5.0, params=None))]
fn synth<'py>(
    py: Python<'py>,
    plant: &str,
    dt_s: f64,
    sigma: f64,
    speed_mps: f64,
    params: Option<PathBuf>,
) -> PyResult<Bound<'py, PyAny>> {
    let value = py
        .detach(|| spindle::problem::synth_json(plant, dt_s, sigma, speed_mps, params.as_deref()))
        .map_err(err)?;
    json_to_py(py, &value)
}

/// TOML text of a JSON document (Python dicts reach Rust as `json.dumps` text), so a dict
/// config goes through exactly the parser and checks a file does.
#[pyfunction]
fn json_to_toml(json: &str) -> PyResult<String> {
    let value: serde_json::Value = serde_json::from_str(json)
        .map_err(|e| SpindleError::new_err(format!("config is not JSON-like: {e}")))?;
    let value: toml::Value = serde_json::from_value(value)
        .map_err(|e| SpindleError::new_err(format!("config cannot be TOML: {e}")))?;
    toml::to_string(&value)
        .map_err(|e| SpindleError::new_err(format!("config cannot be TOML: {e}")))
}

fn resolve_spec(network: Option<&str>, text: bool) -> spindle::Result<Option<NetworkSpec>> {
    Ok(match network {
        None => None,
        Some(t) if text => Some(NetworkSpec::parse(t, "network (dict)")?),
        Some(p) if p.ends_with(".toml") || Path::new(p).is_file() => {
            Some(NetworkSpec::load(Path::new(p))?)
        }
        Some(name) => Some(NetworkSpec::shipped(name)?),
    })
}

fn layer_dict<'py, T>(
    py: Python<'py>,
    f: impl Fn(usize) -> PyResult<T>,
) -> PyResult<Bound<'py, PyDict>>
where
    T: IntoPyObject<'py>,
{
    let d = PyDict::new(py);
    for (l, name) in LAYER_NAMES.iter().enumerate() {
        d.set_item(*name, f(l)?)?;
    }
    Ok(d)
}

fn compiled_to_py<'py>(
    py: Python<'py>,
    net: &CompiledController,
    design: &spindle::LqgDesign,
) -> PyResult<Bound<'py, PyDict>> {
    let lay = net.layout;
    let sizes = lay.layer_sizes();
    let offsets = lay.layer_offsets();
    let latent = &net.network;
    let d = PyDict::new(py);
    d.set_item("layer_names", PyList::new(py, LAYER_NAMES)?)?;
    d.set_item(
        "layer_sizes",
        array(py, sizes.iter().map(|&s| s as u32).collect(), &[3])?,
    )?;
    d.set_item(
        "layer_offsets",
        array(py, offsets.iter().map(|&s| s as u32).collect(), &[3])?,
    )?;
    d.set_item(
        "population",
        array(py, latent.population_of().to_vec(), &[lay.neurons()])?,
    )?;
    d.set_item("thresholds", vector(py, latent.thresholds())?)?;
    // Decoders in each layer's own coded space: afferent units onto their (channel, sign)
    // rows, recurrent Γ onto ξ, motor units onto their (joint, sign) readouts.
    let block = |rows: std::ops::Range<usize>, m: &nalgebra::DMatrix<f64>, l: usize| {
        m.view((rows.start, offsets[l]), (rows.len(), sizes[l]))
            .into_owned()
    };
    let decoders = PyDict::new(py);
    decoders.set_item(
        "afferent",
        matrix(py, &block(lay.aff_p..lay.rec_p, latent.readout(), 0))?,
    )?;
    decoders.set_item("recurrent", matrix(py, &net.gamma)?)?;
    decoders.set_item(
        "motor",
        matrix(
            py,
            &block(lay.mot_hat..lay.mot_hat + 2 * lay.m, latent.jumps(), 2),
        )?,
    )?;
    d.set_item("decoders", decoders)?;
    let spec = &net.spec;
    let lambdas = [
        spec.afferent.lambda_per_s,
        spec.recurrent.lambda_per_s,
        spec.motor.lambda_per_s,
    ];
    let pops = latent.populations();
    d.set_item("lambda_per_s", layer_dict(py, |l| Ok(lambdas[l]))?)?;
    d.set_item(
        "lambda_v_per_s",
        layer_dict(py, |l| Ok(pops[l].lambda_rho_per_s))?,
    )?;
    d.set_item("kappa", layer_dict(py, |l| Ok(pops[l].kappa))?)?;
    d.set_item(
        "refractory_s",
        layer_dict(py, |l| Ok(pops[l].refractory_s))?,
    )?;
    let cont = PyDict::new(py);
    cont.set_item("A_c", matrix(py, &net.predictor.a_c)?)?;
    cont.set_item("B_c", matrix(py, &net.predictor.b_c)?)?;
    cont.set_item("L_c", matrix(py, &net.predictor.l_c)?)?;
    cont.set_item("dt_s", net.predictor.dt_s)?;
    cont.set_item("A_norm", matrix(py, &net.a_norm)?)?;
    cont.set_item("B_norm", matrix(py, &net.b_norm)?)?;
    cont.set_item("L_norm", matrix(py, &net.l_norm)?)?;
    cont.set_item("W_norm", matrix(py, &net.w_norm)?)?;
    d.set_item("continuous", cont)?;
    let norm = PyDict::new(py);
    norm.set_item("x_bar", vector(py, &net.norm.x_bar)?)?;
    norm.set_item("u_bar", vector(py, &net.norm.u_bar)?)?;
    norm.set_item("y0", vector(py, &net.norm.y0)?)?;
    norm.set_item("x_scale", vector(py, &net.norm.x_scale)?)?;
    norm.set_item("y_scale", vector(py, &net.norm.y_scale)?)?;
    norm.set_item("u_scale", vector(py, &net.norm.u_scale)?)?;
    d.set_item("normalisation", norm)?;
    let lt = PyDict::new(py);
    lt.set_item("F", matrix(py, latent.f())?)?;
    lt.set_item("readout", matrix(py, latent.readout())?)?;
    lt.set_item("jumps", matrix(py, latent.jumps())?)?;
    lt.set_item("z0", vector(py, net.z0.as_slice())?)?;
    for (k, v) in [
        ("n", lay.n),
        ("p", lay.p),
        ("m", lay.m),
        ("aff_p", lay.aff_p),
        ("rec_p", lay.rec_p),
        ("rec_hat", lay.rec_hat),
        ("mot_p", lay.mot_p),
        ("mot_hat", lay.mot_hat),
        ("dim", lay.dim),
    ] {
        lt.set_item(k, v)?;
    }
    d.set_item("latent", lt)?;
    d.set_item("K", matrix(py, &design.k)?)?;
    d.set_item("L", matrix(py, &design.l)?)?;
    let spec_json = serde_json::to_value(spec)
        .map_err(|e| SpindleError::new_err(format!("network spec: {e}")))?;
    d.set_item("spec", json_to_py(py, &spec_json)?)?;
    Ok(d)
}

/// The compiled network's arrays as a dict (see `spindle.compile_network`).
#[pyfunction]
#[pyo3(signature = (plant, network=None, network_is_text=false, sigma=None, dt_s=0.01, neurons=None))]
fn compile_network<'py>(
    py: Python<'py>,
    plant: &str,
    network: Option<&str>,
    network_is_text: bool,
    sigma: Option<f64>,
    dt_s: f64,
    neurons: Option<usize>,
) -> PyResult<Bound<'py, PyDict>> {
    let (net, design) = py
        .detach(|| -> spindle::Result<_> {
            let mut problem = Problem::new(plant)?.dt_s(dt_s);
            if let Some(s) = sigma {
                problem = problem.sigma(s);
            }
            let built = problem.build()?;
            let mut spec = match resolve_spec(network, network_is_text)? {
                Some(s) => s,
                None => built.default_network()?,
            };
            if let Some(n) = neurons {
                spec.set_recurrent_neurons(n);
            }
            Ok((built.compile(&spec)?, built.design().clone()))
        })
        .map_err(err)?;
    compiled_to_py(py, &net, &design)
}

/// Runs `job` on its own thread with the GIL released, polling for signals every 100 ms; a
/// Ctrl-C sets `cancel`, waits for the job to stop and raises KeyboardInterrupt.
fn interruptible<T: Send + 'static>(
    py: Python<'_>,
    cancel: Arc<AtomicBool>,
    job: impl FnOnce() -> spindle::Result<T> + Send + 'static,
) -> PyResult<T> {
    let (tx, rx) = mpsc::channel();
    let handle = std::thread::Builder::new()
        .name("spindle-run".into())
        .spawn(move || {
            let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(job));
            let _ = tx.send(r);
        })
        .map_err(|e| PyRuntimeError::new_err(format!("cannot start the run thread: {e}")))?;
    let mut rx = rx;
    loop {
        let (got, back) = py.detach(move || (rx.recv_timeout(Duration::from_millis(100)), rx));
        rx = back;
        match got {
            Ok(result) => {
                let _ = handle.join();
                return match result {
                    Ok(Ok(v)) => Ok(v),
                    Ok(Err(e)) => Err(err(e)),
                    Err(_) => Err(PyRuntimeError::new_err("spindle panicked during the run")),
                };
            }
            Err(mpsc::RecvTimeoutError::Timeout) => {
                if let Err(interrupt) = py.check_signals() {
                    cancel.store(true, Ordering::SeqCst);
                    // The run stops at its next check and leaves no half-written folder.
                    py.detach(move || {
                        let _ = rx.recv();
                        let _ = handle.join();
                    });
                    return Err(interrupt);
                }
            }
            Err(mpsc::RecvTimeoutError::Disconnected) => {
                return Err(PyRuntimeError::new_err(
                    "the run thread ended without a result",
                ))
            }
        }
    }
}

/// Runs an experiment config like `spindle run`; returns (folder, summary_text, complete).
#[pyfunction]
#[pyo3(signature = (path=None, text=None, origin="config (dict)".to_string(), base_dir=None, out=None, threads=None))]
fn run_config(
    py: Python<'_>,
    path: Option<PathBuf>,
    text: Option<String>,
    origin: String,
    base_dir: Option<PathBuf>,
    out: Option<PathBuf>,
    threads: Option<usize>,
) -> PyResult<(String, String, bool)> {
    let cancel = Arc::new(AtomicBool::new(false));
    let flag = cancel.clone();
    let finished = interruptible(py, cancel, move || {
        use spindle::experiments::dispatch::{run, Source};
        use spindle::experiments::runner::RunOptions;
        let source = match (&path, &text) {
            (Some(p), _) => Source::Path(p),
            (None, Some(t)) => Source::Text {
                text: t,
                origin: &origin,
                base_dir: base_dir.as_deref(),
            },
            (None, None) => Source::Embedded,
        };
        let opts = RunOptions {
            threads,
            cancel: Some(flag.as_ref()),
            ..RunOptions::default()
        };
        run(source, out.as_deref(), &opts)
    })?;
    let folder = finished
        .folder
        .map(|f| f.display().to_string())
        .unwrap_or_default();
    Ok((folder, finished.summary_text, finished.complete))
}

/// One run of the SCN tracking benchmark as `spindle bench scn` prints it, as a dict.
#[pyfunction]
#[pyo3(signature = (neurons=400, duration_s=10.0, mode="event", dt_s=1e-4, seed=1, time_tol_s=1e-12))]
fn bench_scn<'py>(
    py: Python<'py>,
    neurons: usize,
    duration_s: f64,
    mode: &str,
    dt_s: f64,
    seed: u64,
    time_tol_s: f64,
) -> PyResult<Bound<'py, PyAny>> {
    use spindle::network::bench::{run_scn_bench, BenchSpec, Mode};
    let mode = match mode {
        "event" => Mode::Event,
        "clocked" => Mode::Clocked { dt_s },
        other => {
            return Err(SpindleError::new_err(format!(
                "invalid parameter `mode` = {other:?}: must be \"event\" or \"clocked\""
            )))
        }
    };
    let spec = BenchSpec {
        time_tol_s,
        ..BenchSpec::new(neurons, duration_s, mode, seed)
    };
    let result = py.detach(|| run_scn_bench(&spec)).map_err(err)?;
    json_to_py(py, &serde_json::to_value(&result).map_err(ser_err)?)
}

/// `spindle bench sweep --json` as a dict: its rows and the event wall-time slope.
#[pyfunction]
#[pyo3(signature = (neurons, duration_s=2.0, reps=3, dt_s=Some(1e-4), clocked_max=1600, seed=1))]
fn bench_sweep<'py>(
    py: Python<'py>,
    neurons: Vec<usize>,
    duration_s: f64,
    reps: usize,
    dt_s: Option<f64>,
    clocked_max: usize,
    seed: u64,
) -> PyResult<Bound<'py, PyAny>> {
    use spindle::network::bench::{run_sweep, SweepSpec};
    let spec = SweepSpec {
        neurons,
        duration_s,
        reps,
        seed,
        dt_s,
        clocked_max,
    };
    let sweep = py.detach(|| run_sweep(&spec)).map_err(err)?;
    json_to_py(py, &serde_json::to_value(&sweep).map_err(ser_err)?)
}

fn ser_err(e: serde_json::Error) -> PyErr {
    SpindleError::new_err(format!("cannot serialise: {e}"))
}

/// The native module; `spindle/__init__.py` re-exports it with docstrings.
#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("SpindleError", m.py().get_type::<SpindleError>())?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_function(wrap_pyfunction!(synth, m)?)?;
    m.add_function(wrap_pyfunction!(compile_network, m)?)?;
    m.add_function(wrap_pyfunction!(json_to_toml, m)?)?;
    m.add_function(wrap_pyfunction!(run_config, m)?)?;
    m.add_function(wrap_pyfunction!(bench_scn, m)?)?;
    m.add_function(wrap_pyfunction!(bench_sweep, m)?)?;
    Ok(())
}
