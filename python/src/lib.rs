//! `fibernet._native`: the library behind the `fibernet` Python package. Each function takes
//! the command line's settings by name and hands back what the command line would print or
//! write (records, network files and scenes as their JSON text), made by the same library calls
//! (`fibernet::run::options::RunSettings`, `record_cpu`, `gpu::run_records`,
//! `ensemble::sweep::run_sweep`, `summary::summarize`); `fibernet/__init__.py` turns the text
//! into dicts and numpy arrays. Solves run on a worker thread with the GIL released; the caller
//! waits in short slices and checks for signals between them, so Ctrl-C interrupts the wait.
//!
//! The functions take keyword arguments only and are registered by hand (`PyCFunction`
//! closures, `PyInit__native` at the end) rather than with PyO3's macros: the macros'
//! proc-macro crates switch on a syn feature that the library's own build lacks, and every
//! crate that derives with syn would then be compiled a second time; without them this crate
//! shares the library's build folder (`CARGO_TARGET_DIR`) and compiles in seconds after it.

use fibernet::error::Error;
use fibernet::gpu::Backend;
use fibernet::model::netjson;
use fibernet::model::network::Network;
use fibernet::model::rules::Rules;
use fibernet::model::scene::{Model, Scene};
use fibernet::run::options::{named, RunSettings};
use fibernet::run::record::{Provenance, Record};
use fibernet::run::{check_against_newton, record_cpu, run_cpu_from, Precision};
use fibernet::solve::{Method, SolveOptions};
use pyo3::exceptions::{PyOSError, PyRuntimeError, PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyCFunction, PyDict};
use pyo3::FromPyObject;
use std::ffi::CStr;
use std::path::Path;
use std::sync::mpsc;
use std::time::Duration;

/// A library error as the Python exception of its kind: bad input is a `ValueError` (its
/// message names the field and what is allowed), a file an `OSError`.
fn py_err(e: Error) -> PyErr {
    match e {
        Error::Io { .. } => PyOSError::new_err(e.to_string()),
        e => PyValueError::new_err(e.to_string()),
    }
}

/// Runs `f` on its own thread and waits for it with the GIL released, checking for signals
/// every 100 ms: a KeyboardInterrupt returns at once (the thread finishes its one job and its
/// result is dropped).
fn wait<T: Send + 'static>(py: Python<'_>, f: impl FnOnce() -> T + Send + 'static) -> PyResult<T> {
    let (tx, rx) = mpsc::channel();
    std::thread::Builder::new()
        .name("fibernet".into())
        .spawn(move || {
            let _ = tx.send(f());
        })
        .map_err(|e| PyRuntimeError::new_err(format!("starting a worker thread: {e}")))?;
    let mut rx = rx;
    loop {
        // The receiver is Send but not Sync: it goes into the GIL-free closure and comes back.
        let (got, back) = py.detach(move || (rx.recv_timeout(Duration::from_millis(100)), rx));
        rx = back;
        match got {
            Ok(v) => return Ok(v),
            Err(mpsc::RecvTimeoutError::Timeout) => py.check_signals()?,
            Err(mpsc::RecvTimeoutError::Disconnected) => {
                return Err(PyRuntimeError::new_err(
                    "the fibernet worker thread panicked (its message is on stderr)",
                ))
            }
        }
    }
}

/// The scene of the keyword arguments, validated as `fibernet run` validates its flags.
#[allow(clippy::too_many_arguments)]
fn scene(
    r2: f64,
    r1: f64,
    dr: f64,
    p: f64,
    kappa: f64,
    model: u32,
    nd: usize,
    rest: f64,
    steps: u32,
    seed: u64,
    inner: u64,
    placement: u64,
    annulus: u64,
    rules: &str,
) -> PyResult<Scene> {
    let s = Scene {
        r2,
        r1,
        dr,
        p,
        kappa,
        model: Model::from_number(model).map_err(py_err)?,
        nd,
        rest,
        steps,
        seed,
        inner,
        placement,
        annulus,
        rules: Rules::parse(rules).map_err(PyValueError::new_err)?,
    };
    s.validate().map_err(py_err)?;
    Ok(s)
}

/// The solver settings of the keyword arguments, checked.
#[allow(clippy::too_many_arguments)]
fn settings(
    method: &str,
    precision: &str,
    stop: Option<String>,
    max_iter: usize,
    predictor: bool,
    step_control: bool,
    presolve: Option<String>,
    factorization: Option<String>,
    accuracy: f64,
) -> PyResult<(SolveOptions, Precision, f64)> {
    let s = RunSettings {
        method: named::<Method>("method", method).map_err(py_err)?,
        precision: named::<Precision>("precision", precision).map_err(py_err)?,
        stop,
        max_iter,
        predictor,
        step_control,
        presolve,
        factorization,
        accuracy,
    };
    let (opts, precision) = s.solve_options().map_err(py_err)?;
    Ok((opts, precision, s.accuracy))
}

fn check_flag(check_against: Option<&str>) -> PyResult<bool> {
    match check_against {
        None => Ok(false),
        Some("newton") => Ok(true),
        Some(v) => Err(PyValueError::new_err(format!(
            "invalid check_against = {v}: allowed are newton (or None)"
        ))),
    }
}

/// The records of `jobs` as `fibernet run` makes them: on the GPU `backend` selects (the CPU
/// when it selects none, and always under rule sign-error), checked against Newton when asked,
/// judged at `accuracy`. Err: the reason `backend` "gpu" cannot run.
fn records(
    jobs: &[(Network, Provenance)],
    opts: &SolveOptions,
    precision: Precision,
    backend: Backend,
    check: bool,
    accuracy: f64,
) -> Result<Vec<Record>, String> {
    use rayon::prelude::*;
    let sign_error = jobs.iter().any(|(n, _)| n.rules.sign_error);
    let gpu = match backend {
        Backend::Gpu if sign_error => {
            return Err("rule sign-error runs on the CPU only (use backend \"cpu\")".into())
        }
        Backend::Auto if sign_error => None,
        b => fibernet::gpu::select(b, opts, precision)?,
    };
    Ok(match gpu {
        Some(gpu) => {
            let mut recs = fibernet::gpu::run_records(
                &gpu,
                jobs,
                opts,
                precision,
                &fibernet::gpu::GpuOptions::default(),
            );
            if check {
                recs.par_iter_mut()
                    .zip(jobs.par_iter())
                    .for_each(|(r, (net, _))| check_against_newton(net, r));
            }
            recs.iter_mut().for_each(|r| r.judge(accuracy));
            recs
        }
        None => jobs
            .par_iter()
            .map(|(net, prov)| record_cpu(net, prov, opts, precision, check, accuracy))
            .collect(),
    })
}

/// The keyword argument `name`, converted; a missing one is a TypeError, a wrong type names it.
fn arg<'py, T>(kw: &Bound<'py, PyDict>, name: &str) -> PyResult<T>
where
    T: for<'a> FromPyObject<'a, 'py, Error = PyErr>,
{
    match kw.get_item(name)? {
        Some(v) => v
            .extract::<T>()
            .map_err(|e| PyTypeError::new_err(format!("{name}: {e}"))),
        None => Err(PyTypeError::new_err(format!(
            "missing keyword argument {name:?}"
        ))),
    }
}

/// The scene of keyword arguments `r2`, `r1`, ... `rules`.
fn scene_kw(kw: &Bound<'_, PyDict>) -> PyResult<Scene> {
    scene(
        arg(kw, "r2")?,
        arg(kw, "r1")?,
        arg(kw, "dr")?,
        arg(kw, "p")?,
        arg(kw, "kappa")?,
        arg(kw, "model")?,
        arg(kw, "nd")?,
        arg(kw, "rest")?,
        arg(kw, "steps")?,
        arg(kw, "seed")?,
        arg(kw, "inner")?,
        arg(kw, "placement")?,
        arg(kw, "annulus")?,
        &arg::<String>(kw, "rules")?,
    )
}

/// The solver settings of keyword arguments `method`, ... `accuracy`.
fn settings_kw(kw: &Bound<'_, PyDict>) -> PyResult<(SolveOptions, Precision, f64)> {
    settings(
        &arg::<String>(kw, "method")?,
        &arg::<String>(kw, "precision")?,
        arg(kw, "stop")?,
        arg(kw, "max_iter")?,
        arg(kw, "predictor")?,
        arg(kw, "step_control")?,
        arg(kw, "presolve")?,
        arg(kw, "factorization")?,
        arg(kw, "accuracy")?,
    )
}

/// `run(*, r2, r1, dr, p, kappa, model, nd, rest, steps, seed, inner, placement, annulus, rules,
/// method, precision, stop, max_iter, predictor, step_control, presolve, factorization,
/// accuracy, check_against, backend)`: one realization of the scene, relaxed; its record as the JSON line
/// `fibernet run` prints.
fn run(py: Python<'_>, kw: &Bound<'_, PyDict>) -> PyResult<Py<PyAny>> {
    let scene = scene_kw(kw)?;
    let (opts, precision, accuracy) = settings_kw(kw)?;
    let check = check_flag(arg::<Option<String>>(kw, "check_against")?.as_deref())?;
    let backend = named::<Backend>("backend", &arg::<String>(kw, "backend")?).map_err(py_err)?;
    let out = wait(py, move || -> Result<String, PyErrKind> {
        let net = Network::build(&scene).map_err(PyErrKind::Lib)?;
        let jobs = [(net, Provenance::cpu("lattice", Some(scene)))];
        let recs = records(&jobs, &opts, precision, backend, check, accuracy)
            .map_err(|e| PyErrKind::Value(format!("invalid backend = gpu: {e}")))?;
        Ok(recs[0].to_json())
    })?;
    let text = out.map_err(PyErrKind::into_py)?;
    Ok(text.into_pyobject(py)?.into_any().unbind())
}

/// An error made on the worker thread, turned into a Python exception on the caller's.
enum PyErrKind {
    Lib(Error),
    Value(String),
}

impl PyErrKind {
    fn into_py(self) -> PyErr {
        match self {
            PyErrKind::Lib(e) => py_err(e),
            PyErrKind::Value(m) => PyValueError::new_err(m),
        }
    }
}

/// `build(*, r2, ... rules)`: the network of the scene, as the network file `fibernet export`
/// writes.
fn build(py: Python<'_>, kw: &Bound<'_, PyDict>) -> PyResult<Py<PyAny>> {
    let scene = scene_kw(kw)?;
    let text = wait(py, move || {
        Network::build(&scene).map(|n| netjson::to_json(&n))
    })?
    .map_err(py_err)?;
    Ok(text.into_pyobject(py)?.into_any().unbind())
}

/// `relax(*, network, source, steps, method, ... accuracy, check_against)`: a network file's text
/// relaxed on the CPU as `fibernet run --network` relaxes it: the record's JSON line and the
/// final positions of every node (x0, y0, x1, y1, ... as native-endian f64 bytes). `steps`
/// replaces the file's protocol steps unless None.
fn relax(py: Python<'_>, kw: &Bound<'_, PyDict>) -> PyResult<Py<PyAny>> {
    let mut net = netjson::from_json(&arg::<String>(kw, "network")?).map_err(py_err)?;
    if let Some(s) = arg::<Option<u32>>(kw, "steps")? {
        if !(1..=10_000).contains(&s) {
            return Err(PyValueError::new_err(format!(
                "invalid steps = {s}: must lie in [1, 10000]"
            )));
        }
        net.steps = s;
    }
    let (opts, precision, accuracy) = settings_kw(kw)?;
    let check = check_flag(arg::<Option<String>>(kw, "check_against")?.as_deref())?;
    let prov = Provenance::cpu(&arg::<String>(kw, "source")?, None);
    let (json, xy) = wait(py, move || {
        let mut last: Vec<f64> = vec![0.0; 2 * net.nodes.len()];
        let mut r = run_cpu_from(&net, &prov, &opts, precision, None, &mut |_, u| {
            last.clear();
            last.extend_from_slice(u);
        });
        if check {
            check_against_newton(&net, &mut r);
        }
        r.judge(accuracy);
        let mut xy = Vec::with_capacity(16 * net.nodes.len());
        for (i, x) in net.nodes.iter().enumerate() {
            xy.extend_from_slice(&(x[0] + last[2 * i]).to_ne_bytes());
            xy.extend_from_slice(&(x[1] + last[2 * i + 1]).to_ne_bytes());
        }
        (r.to_json(), xy)
    })?;
    Ok((json, PyBytes::new(py, &xy))
        .into_pyobject(py)?
        .into_any()
        .unbind())
}

/// A sweep spec from its scene-file JSON, validated; Err: ValueError naming the field.
fn spec_of(scene: &str) -> PyResult<fibernet::ensemble::sweep::SweepSpec> {
    let spec: fibernet::ensemble::sweep::SweepSpec =
        serde_json::from_str(scene).map_err(|e| PyValueError::new_err(format!("scene: {e}")))?;
    spec.validate()
        .map_err(|e| PyValueError::new_err(format!("{e:#}")))?;
    Ok(spec)
}

/// `sweep_plan(*, scene, shard)`: checks a sweep's scene-file JSON and shard (`I/N` or None) and
/// returns the scene completed with every default, with the number of base realizations (sweep
/// points x inner x placements x annuli, all shards together).
fn sweep_plan(py: Python<'_>, kw: &Bound<'_, PyDict>) -> PyResult<Py<PyAny>> {
    if let Some(s) = arg::<Option<String>>(kw, "shard")? {
        fibernet::ensemble::Shard::parse(&s).map_err(PyValueError::new_err)?;
    }
    let spec = spec_of(&arg::<String>(kw, "scene")?)?;
    let mut pinned = spec.clone();
    pinned
        .normalize()
        .map_err(|e| PyValueError::new_err(format!("{e:#}")))?;
    let n = pinned.points().len() * pinned.base_ids().len();
    let text = serde_json::to_string(&spec).map_err(|e| PyValueError::new_err(e.to_string()))?;
    Ok((text, n).into_pyobject(py)?.into_any().unbind())
}

/// `sweep(*, scene, out, threads, shard, summary)`: `fibernet sweep` of a scene-file JSON into
/// `out`: resumes what is there, appends one record line per realization to
/// `out/records.jsonl`, writes the summary unless `summary` is false, and reports on stderr as
/// the command does. `shard` is `I/N` or None; `threads` 0: all cores.
fn sweep(py: Python<'_>, kw: &Bound<'_, PyDict>) -> PyResult<Py<PyAny>> {
    use fibernet::ensemble::{summary as sm, sweep as sw, Shard};
    let spec = spec_of(&arg::<String>(kw, "scene")?)?;
    let shard = match arg::<Option<String>>(kw, "shard")? {
        None => Shard::ALL,
        Some(s) => Shard::parse(&s).map_err(PyValueError::new_err)?,
    };
    let summary: bool = arg(kw, "summary")?;
    let cfg = sw::RunConfig {
        out: arg::<String>(kw, "out")?.into(),
        shard,
        threads: arg(kw, "threads")?,
        quiet: true,
    };
    let run = move || -> anyhow::Result<()> {
        let records = sw::run_sweep(&spec, &cfg)?;
        let o = summary_options(spec.accuracy());
        eprintln!(
            "{}: {} records ({})",
            cfg.out.display(),
            records.len(),
            sm::verdict_counts(&records, &o)
        );
        if summary {
            sm::summarize(&records, &o).write(&cfg.out)?;
            eprintln!(
                "wrote {}/summary.json, summary.csv, fits.csv",
                cfg.out.display()
            );
        }
        Ok(())
    };
    py.detach(run)
        .map_err(|e| PyRuntimeError::new_err(format!("{e:#}")))?;
    Ok(py.None())
}

/// The summary options of `fibernet sweep` and `fibernet summarize` without flags, judging at
/// `accuracy`.
fn summary_options(accuracy: f64) -> fibernet::ensemble::summary::SummaryOptions {
    fibernet::ensemble::summary::SummaryOptions {
        accuracy,
        ..Default::default()
    }
}

/// `read(*, folder, accuracy)`: a sweep folder read back: its scene (JSON), shard (`I/N`),
/// records (JSON lines) and the summary `fibernet summarize` would write (JSON), judged at
/// `accuracy` or, when None, the folder's target.
fn read(py: Python<'_>, kw: &Bound<'_, PyDict>) -> PyResult<Py<PyAny>> {
    let folder: String = arg(kw, "folder")?;
    let accuracy: Option<f64> = arg(kw, "accuracy")?;
    let dir = Path::new(&folder).to_path_buf();
    if let Some(a) = accuracy {
        fibernet::run::record::check_accuracy("accuracy", a).map_err(PyValueError::new_err)?;
    }
    let out = wait(py, move || -> anyhow::Result<_> {
        let (spec, shard, records) = fibernet::ensemble::sweep::read_dir(&dir)?;
        let o = summary_options(accuracy.unwrap_or(spec.accuracy()));
        let s = fibernet::ensemble::summary::summarize(&records, &o);
        Ok((
            serde_json::to_string(&spec)?,
            shard.to_string(),
            records.iter().map(Record::to_json).collect(),
            serde_json::to_string(&s)?,
        ))
    })?;
    let out: (String, String, Vec<String>, String) =
        out.map_err(|e| PyValueError::new_err(format!("{e:#}")))?;
    Ok(out.into_pyobject(py)?.into_any().unbind())
}

/// `defaults()`: the library's defaults of the scene and the run settings, as JSON (the
/// package's tests check its keyword defaults against them).
fn defaults(py: Python<'_>, _: &Bound<'_, PyDict>) -> PyResult<Py<PyAny>> {
    let s = Scene::default();
    let r = RunSettings::default();
    let text = serde_json::json!({
        "r2": s.r2, "r1": s.r1, "dr": s.dr, "p": s.p, "kappa": s.kappa,
        "model": s.model.number(), "nd": s.nd, "rest": s.rest, "steps": s.steps,
        "seed": s.seed, "inner": s.inner, "placement": s.placement, "annulus": s.annulus,
        "rules": s.rules.to_string(),
        "method": r.method.name(), "precision": r.precision.name(), "stop": r.stop,
        "max_iter": r.max_iter, "predictor": r.predictor, "step_control": r.step_control,
        "presolve": r.presolve, "factorization": r.factorization, "accuracy": r.accuracy,
    })
    .to_string();
    Ok(text.into_pyobject(py)?.into_any().unbind())
}

/// A function of this module: keyword arguments only.
type Native = for<'py> fn(Python<'py>, &Bound<'py, PyDict>) -> PyResult<Py<PyAny>>;

/// The module's functions: name, docstring, code.
const FUNCTIONS: [(&CStr, &CStr, Native); 7] = [
    (c"run", c"run(**kw): a realization's record (JSON)", run),
    (
        c"build",
        c"build(**kw): a scene's network file (JSON)",
        build,
    ),
    (
        c"relax",
        c"relax(**kw): (record JSON, positions as f64 bytes)",
        relax,
    ),
    (
        c"sweep_plan",
        c"sweep_plan(**kw): (scene JSON, realizations)",
        sweep_plan,
    ),
    (c"sweep", c"sweep(**kw): runs a sweep into a folder", sweep),
    (
        c"read",
        c"read(**kw): (scene, shard, records, summary) of a folder",
        read,
    ),
    (
        c"defaults",
        c"defaults(): the library's defaults (JSON)",
        defaults,
    ),
];

/// The module object with its functions.
fn module(py: Python<'_>) -> PyResult<Bound<'_, PyModule>> {
    // SAFETY: MODULE lives as long as the process and is handed to Python only here, once per
    // import, with the GIL held; PyModule_Create returns a new module (or NULL with an error).
    let m = unsafe {
        Bound::from_owned_ptr_or_err(py, pyo3::ffi::PyModule_Create(&raw mut MODULE))?
            .cast_into_unchecked::<PyModule>()
    };
    for (name, doc, f) in FUNCTIONS {
        let func = PyCFunction::new_closure(py, Some(name), Some(doc), move |args, kw| {
            if !args.is_empty() {
                return Err(PyTypeError::new_err("takes keyword arguments only"));
            }
            let py = args.py();
            match kw {
                Some(kw) => f(py, kw),
                None => f(py, &PyDict::new(py)),
            }
        })?;
        m.add(name.to_str().expect("ASCII names"), func)?;
    }
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(m)
}

/// The module definition Python's import machinery asks for (single-phase initialisation).
static mut MODULE: pyo3::ffi::PyModuleDef = pyo3::ffi::PyModuleDef {
    m_base: pyo3::ffi::PyModuleDef_HEAD_INIT,
    m_name: c"fibernet._native".as_ptr(),
    m_doc: c"The Rust library behind the fibernet package.".as_ptr(),
    m_size: -1,
    m_methods: std::ptr::null_mut(),
    m_slots: std::ptr::null_mut(),
    m_traverse: None,
    m_clear: None,
    m_free: None,
};

/// The module's entry point, called by Python's import with the GIL held.
///
/// # Safety
/// Called by the interpreter only, on a thread attached to it.
#[no_mangle]
pub unsafe extern "C" fn PyInit__native() -> *mut pyo3::ffi::PyObject {
    // SAFETY: the interpreter calls this with the GIL held.
    let py = unsafe { Python::assume_attached() };
    match module(py) {
        Ok(m) => m.into_ptr(),
        Err(e) => {
            e.restore(py);
            std::ptr::null_mut()
        }
    }
}
