//! `htssac._knnmi`: the thin pyo3 layer over the knnmi crate.
//!
//! It only converts arrays, releases the GIL around every estimate and maps
//! [`knnmi::KnnmiError`] to `ValueError`. Shapes, dtypes and memory order are normalised
//! by the Python wrapper `htssac.knnmi` before they arrive here (float64, 2-D).

use knnmi::permutation::{permutation_test as perm_test, PermutationOptions};
use knnmi::select::{SelectOptions, ThresholdMode, Thresholds};
use knnmi::{Algorithm, KnnmiError, Matrix, MiOptions};
use numpy::{PyArray1, PyArray2, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

// The extension's own allocations (every estimate's sorted columns and strips) go through
// mimalloc, which keeps freed pages: glibc returned them to the system and faulted them
// in again on every estimate.
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn to_py(e: KnnmiError) -> PyErr {
    PyValueError::new_err(e.to_string())
}

fn matrix(a: &PyReadonlyArray2<'_, f64>) -> PyResult<Matrix> {
    let v = a.as_array();
    let cols = (0..v.ncols()).map(|j| v.column(j).to_vec()).collect();
    Matrix::from_columns(cols).map_err(to_py)
}

fn options(
    k: usize,
    algorithm: u32,
    normalize: bool,
    threads: Option<usize>,
) -> PyResult<MiOptions> {
    Ok(MiOptions {
        k,
        algorithm: Algorithm::from_number(algorithm).map_err(to_py)?,
        normalize,
        threads,
    })
}

/// Thresholds from a (θ_a, θ_b, θ_c, θ_d) tuple.
fn manual((theta_a, theta_b, theta_c, theta_d): (f64, f64, f64, f64)) -> Thresholds {
    Thresholds {
        theta_a,
        theta_b,
        theta_c,
        theta_d,
    }
}

fn table<'py>(py: Python<'py>, rows: Vec<Vec<f64>>) -> PyResult<Bound<'py, PyArray2<f64>>> {
    PyArray2::from_vec2(py, &rows).map_err(|e| PyValueError::new_err(e.to_string()))
}

#[pyfunction]
#[pyo3(signature = (x, y, k=3, algorithm=1, normalize=true, threads=None))]
fn mutual_info(
    py: Python<'_>,
    x: PyReadonlyArray2<'_, f64>,
    y: PyReadonlyArray2<'_, f64>,
    k: usize,
    algorithm: u32,
    normalize: bool,
    threads: Option<usize>,
) -> PyResult<f64> {
    let (x, y, o) = (
        matrix(&x)?,
        matrix(&y)?,
        options(k, algorithm, normalize, threads)?,
    );
    py.detach(|| knnmi::mutual_info(&x, &y, &o)).map_err(to_py)
}

#[pyfunction]
#[pyo3(signature = (x, y, z, k=3, normalize=true, threads=None))]
fn conditional_mutual_info(
    py: Python<'_>,
    x: PyReadonlyArray2<'_, f64>,
    y: PyReadonlyArray2<'_, f64>,
    z: PyReadonlyArray2<'_, f64>,
    k: usize,
    normalize: bool,
    threads: Option<usize>,
) -> PyResult<f64> {
    let (x, y, z) = (matrix(&x)?, matrix(&y)?, matrix(&z)?);
    let o = options(k, 1, normalize, threads)?;
    py.detach(|| knnmi::conditional_mutual_info(&x, &y, &z, &o))
        .map_err(to_py)
}

#[pyfunction]
#[pyo3(signature = (x, r, k=3, algorithm=1, normalize=true, threads=None))]
fn relevance<'py>(
    py: Python<'py>,
    x: PyReadonlyArray2<'py, f64>,
    r: PyReadonlyArray1<'py, f64>,
    k: usize,
    algorithm: u32,
    normalize: bool,
    threads: Option<usize>,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let (x, r, o) = (
        matrix(&x)?,
        r.as_array().to_vec(),
        options(k, algorithm, normalize, threads)?,
    );
    let v = py.detach(|| knnmi::relevance(&x, &r, &o)).map_err(to_py)?;
    Ok(PyArray1::from_vec(py, v))
}

#[pyfunction]
#[pyo3(signature = (x, r, reference=None, k=3, algorithm=1, normalize=true, threads=None))]
#[allow(clippy::too_many_arguments)]
fn change_rate<'py>(
    py: Python<'py>,
    x: PyReadonlyArray2<'py, f64>,
    r: PyReadonlyArray1<'py, f64>,
    reference: Option<usize>,
    k: usize,
    algorithm: u32,
    normalize: bool,
    threads: Option<usize>,
) -> PyResult<(usize, Bound<'py, PyArray1<f64>>)> {
    let (x, r, o) = (
        matrix(&x)?,
        r.as_array().to_vec(),
        options(k, algorithm, normalize, threads)?,
    );
    let c = py
        .detach(|| knnmi::change_rate(&x, &r, reference, &o))
        .map_err(to_py)?;
    Ok((c.reference, PyArray1::from_vec(py, c.values)))
}

#[pyfunction]
#[pyo3(signature = (x, r, max_delay, episode=None, k=3, algorithm=1, normalize=true, threads=None))]
#[allow(clippy::too_many_arguments)]
fn delay_mi<'py>(
    py: Python<'py>,
    x: PyReadonlyArray2<'py, f64>,
    r: PyReadonlyArray1<'py, f64>,
    max_delay: usize,
    episode: Option<PyReadonlyArray1<'py, i64>>,
    k: usize,
    algorithm: u32,
    normalize: bool,
    threads: Option<usize>,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let (x, r, o) = (
        matrix(&x)?,
        r.as_array().to_vec(),
        options(k, algorithm, normalize, threads)?,
    );
    let ep = episode.map(|e| e.as_array().to_vec());
    let rows = py
        .detach(|| knnmi::delay_mi(&x, &r, max_delay, ep.as_deref(), &o))
        .map_err(to_py)?;
    table(py, rows)
}

#[pyfunction]
#[pyo3(signature = (x, k=3, algorithm=1, normalize=true, threads=None))]
fn redundancy<'py>(
    py: Python<'py>,
    x: PyReadonlyArray2<'py, f64>,
    k: usize,
    algorithm: u32,
    normalize: bool,
    threads: Option<usize>,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let (x, o) = (matrix(&x)?, options(k, algorithm, normalize, threads)?);
    let rows = py.detach(|| knnmi::redundancy(&x, &o)).map_err(to_py)?;
    table(py, rows)
}

/// Runs `select` and returns the Selection JSON (the Python wrapper parses it).
#[pyfunction]
#[pyo3(signature = (x, r, names=None, episode=None, max_delay=10, thresholds=None, auto=false,
                    alpha=0.05, permutations=100, seed=0, theta_d=None, block_length=None,
                    tiers=None, k=3, algorithm=1, normalize=true, threads=None))]
#[allow(clippy::too_many_arguments)]
fn select_json<'py>(
    py: Python<'py>,
    x: PyReadonlyArray2<'py, f64>,
    r: PyReadonlyArray1<'py, f64>,
    names: Option<Vec<String>>,
    episode: Option<PyReadonlyArray1<'py, i64>>,
    max_delay: usize,
    thresholds: Option<(f64, f64, f64, f64)>,
    auto: bool,
    alpha: f64,
    permutations: usize,
    seed: u64,
    theta_d: Option<f64>,
    block_length: Option<usize>,
    tiers: Option<Vec<usize>>,
    k: usize,
    algorithm: u32,
    normalize: bool,
    threads: Option<usize>,
) -> PyResult<String> {
    let (x, r) = (matrix(&x)?, r.as_array().to_vec());
    let ep = episode.map(|e| e.as_array().to_vec());
    let defaults = Thresholds::default();
    let mode = if auto {
        ThresholdMode::Auto {
            alpha,
            permutations,
            seed,
            theta_d: theta_d.unwrap_or(defaults.theta_d),
        }
    } else {
        ThresholdMode::Manual(thresholds.map_or(defaults, manual))
    };
    let opts = SelectOptions {
        max_delay,
        mode,
        mi: options(k, algorithm, normalize, threads)?,
        block_length,
        tiers,
    };
    let sel = py
        .detach(|| knnmi::select(&x, &r, names, ep.as_deref(), &opts))
        .map_err(to_py)?;
    Ok(sel.to_json())
}

/// The decision rule (`knnmi::decide`) on the four tables: a dict of per-channel lists
/// `history_lengths`, `key`, `relevant`, `related`, `delayed` and `redundant_with` (the
/// index of the kept channel, or None).
#[pyfunction]
#[pyo3(signature = (relevance, change_rate, delay_mi, redundancy, reference, thresholds, tiers=None))]
#[allow(clippy::too_many_arguments)]
fn decide<'py>(
    py: Python<'py>,
    relevance: PyReadonlyArray1<'py, f64>,
    change_rate: PyReadonlyArray1<'py, f64>,
    delay_mi: PyReadonlyArray2<'py, f64>,
    redundancy: PyReadonlyArray2<'py, f64>,
    reference: usize,
    thresholds: (f64, f64, f64, f64),
    tiers: Option<Vec<usize>>,
) -> PyResult<Bound<'py, PyDict>> {
    let rows = |a: &PyReadonlyArray2<'py, f64>| -> Vec<Vec<f64>> {
        a.as_array().outer_iter().map(|row| row.to_vec()).collect()
    };
    let tables = knnmi::Tables {
        reference,
        relevance: relevance.as_array().to_vec(),
        change_rate: change_rate.as_array().to_vec(),
        delay_mi: rows(&delay_mi),
        redundancy: rows(&redundancy),
    };
    let d = knnmi::decide(&tables, &manual(thresholds), tiers.as_deref()).map_err(to_py)?;
    let out = PyDict::new(py);
    out.set_item("history_lengths", d.history_lengths)?;
    out.set_item("key", d.key)?;
    out.set_item("relevant", d.relevant)?;
    out.set_item("related", d.related)?;
    out.set_item("delayed", d.delayed)?;
    out.set_item("redundant_with", d.redundant_with)?;
    Ok(out)
}

/// The text table of a Selection JSON (the one renderer, also `knnmi select`'s output).
#[pyfunction]
fn render_selection(selection_json: &str) -> PyResult<String> {
    Ok(knnmi::Selection::from_json(selection_json)
        .map_err(to_py)?
        .render())
}

/// Permutation test of I(X; Y): (estimate, p_value, [(q, value)], null array).
#[pyfunction]
#[pyo3(signature = (x, y, episode=None, permutations=100, seed=0, block_length=1, k=3, algorithm=1,
                    normalize=true, threads=None))]
#[allow(clippy::too_many_arguments, clippy::type_complexity)]
fn permutation_test<'py>(
    py: Python<'py>,
    x: PyReadonlyArray2<'py, f64>,
    y: PyReadonlyArray2<'py, f64>,
    episode: Option<PyReadonlyArray1<'py, i64>>,
    permutations: usize,
    seed: u64,
    block_length: usize,
    k: usize,
    algorithm: u32,
    normalize: bool,
    threads: Option<usize>,
) -> PyResult<(f64, f64, Vec<(f64, f64)>, Bound<'py, PyArray1<f64>>)> {
    let (x, y, o) = (
        matrix(&x)?,
        matrix(&y)?,
        options(k, algorithm, normalize, threads)?,
    );
    let ep = episode.map(|e| e.as_array().to_vec());
    let p = PermutationOptions {
        permutations,
        seed,
        block_length,
    };
    let res = py
        .detach(|| perm_test(&x, &y, ep.as_deref(), &o, &p))
        .map_err(to_py)?;
    Ok((
        res.estimate,
        res.p_value,
        res.null_quantiles,
        PyArray1::from_vec(py, res.null),
    ))
}

/// The `knnmi` command line (the same code as the Rust binary); returns the exit code.
#[pyfunction]
fn cli_main(py: Python<'_>, argv: Vec<String>) -> i32 {
    py.detach(|| knnmi::cli::run(argv))
}

/// The compiled core of htssac.knnmi.
#[pymodule]
fn _knnmi(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(mutual_info, m)?)?;
    m.add_function(wrap_pyfunction!(conditional_mutual_info, m)?)?;
    m.add_function(wrap_pyfunction!(relevance, m)?)?;
    m.add_function(wrap_pyfunction!(change_rate, m)?)?;
    m.add_function(wrap_pyfunction!(delay_mi, m)?)?;
    m.add_function(wrap_pyfunction!(redundancy, m)?)?;
    m.add_function(wrap_pyfunction!(select_json, m)?)?;
    m.add_function(wrap_pyfunction!(decide, m)?)?;
    m.add_function(wrap_pyfunction!(render_selection, m)?)?;
    m.add_function(wrap_pyfunction!(permutation_test, m)?)?;
    m.add_function(wrap_pyfunction!(cli_main, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
