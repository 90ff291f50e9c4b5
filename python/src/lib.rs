//! The Python module `pss._pss` (PyO3, abi3): numpy arrays in, point set
//! surfaces out, through the same library calls as the command line.
//! `python/pss/__init__.py` re-exports it with the documented signatures.
//!
//! Errors: bad arguments or arrays raise `ValueError`, unreadable or
//! unwritable files `OSError`, a failure while running `RuntimeError`;
//! a panic is caught and raised as `RuntimeError`, never unwound into
//! Python. The GIL is released while the kernels run.

use numpy::ndarray::{Array1, Array2, Array3};
use numpy::{
    IntoPyArray, PyArray1, PyArray2, PyArray3, PyArrayDescrMethods, PyArrayMethods, PyUntypedArray,
    PyUntypedArrayMethods,
};
use pss::project::{ProjectError, ProjectOptions};
use pss::render::{RenderOptions, View};
use pss::{Backend, BackendChoice, ExtractError, ExtractOptions, Stage, SurfaceOpt};
use pss_core::{Cloud, DType, PointSet, Volume};
use pyo3::exceptions::{
    PyFileNotFoundError, PyIsADirectoryError, PyMemoryError, PyOSError, PyRuntimeError,
    PyUserWarning, PyValueError,
};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::ffi::CString;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::Instant;

fn value_error(msg: impl std::fmt::Display) -> PyErr {
    PyValueError::new_err(msg.to_string())
}

fn runtime_error(msg: impl std::fmt::Display) -> PyErr {
    PyRuntimeError::new_err(msg.to_string())
}

/// Runs `f` (the library's work, GIL released), turning a panic into
/// `RuntimeError` so that none unwinds across the FFI.
fn guarded<T>(f: impl FnOnce() -> PyResult<T>) -> PyResult<T> {
    catch_unwind(AssertUnwindSafe(f)).unwrap_or_else(|p| {
        let msg = p
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| p.downcast_ref::<String>().cloned())
            .unwrap_or_else(|| "unknown panic".into());
        Err(runtime_error(format!("pss panicked: {msg}")))
    })
}

/// `warnings.warn(msg)` (a `UserWarning`), as the command line's notes.
fn warn(py: Python<'_>, msg: &str) -> PyResult<()> {
    let text = CString::new(msg.replace('\0', " ")).unwrap_or_default();
    PyErr::warn(py, &py.get_type::<PyUserWarning>(), &text, 1)
}

/// Maps an extraction error: the input's or the options' fault is a
/// `ValueError`, the rest (OpenCL) a `RuntimeError`.
fn extract_error(e: ExtractError) -> PyErr {
    if e.is_user_error() {
        value_error(e)
    } else {
        runtime_error(e)
    }
}

fn project_error(e: ProjectError) -> PyErr {
    if e.is_user_error() {
        value_error(e)
    } else {
        runtime_error(e)
    }
}

/// One opened backend per `(backend, device)`, kept for the process: an
/// OpenCL runtime builds its program once, not on every call. The mutex
/// runs one call at a time on each.
type Shared = Arc<Mutex<Backend>>;
static BACKENDS: Mutex<Vec<(BackendChoice, Option<String>, Shared)>> = Mutex::new(Vec::new());

/// Opens (or reuses) the backend that `backend=` and `device=` name, as the
/// command line's `--backend` and `--device`; the string is the notice of
/// `auto` falling back to the CPU.
fn open_backend(backend: &str, device: Option<&str>) -> PyResult<(Shared, Option<String>)> {
    let choice = match backend {
        "auto" => BackendChoice::Auto,
        "opencl" => BackendChoice::OpenCl,
        "cpu" => BackendChoice::Cpu,
        b => {
            return Err(value_error(format!(
                "backend must be 'auto', 'opencl' or 'cpu', got {b:?}"
            )))
        }
    };
    if choice == BackendChoice::Cpu && device.is_some() {
        return Err(value_error(
            "device chooses an OpenCL device; it does not apply to backend='cpu'",
        ));
    }
    let key = device.map(str::to_string);
    let mut cache = BACKENDS.lock().unwrap_or_else(|e| e.into_inner());
    if let Some((_, _, b)) = cache.iter().find(|(c, d, _)| *c == choice && *d == key) {
        return Ok((b.clone(), None));
    }
    let (b, notice) = Backend::open(choice, device).map_err(|e| match e {
        pss::ClError::NoDevice(_) | pss::ClError::NoPlatform | pss::ClError::Disabled => {
            value_error(e)
        }
        e => runtime_error(e),
    })?;
    let b = Arc::new(Mutex::new(b));
    cache.push((choice, key, b.clone()));
    Ok((b, notice))
}

/// Runs `f` on an opened backend with the GIL released, a panic caught.
fn on_backend<T: Send>(
    py: Python<'_>,
    backend: &Shared,
    f: impl FnOnce(&Backend) -> PyResult<T> + Send,
) -> PyResult<T> {
    py.detach(|| {
        guarded(|| {
            let b = backend.lock().unwrap_or_else(|e| e.into_inner());
            f(&b)
        })
    })
}

/// The `progress=` callable, called as `progress(stage, done, total)`
/// between the kernels' chunks (the command line's progress bar); the
/// first exception it raises is raised once the call ends.
struct Progress {
    callback: Option<Py<PyAny>>,
    error: Mutex<Option<PyErr>>,
}

impl Progress {
    fn new(callback: Option<Py<PyAny>>) -> Progress {
        Progress {
            callback,
            error: Mutex::new(None),
        }
    }

    fn report(&self, stage: &str, done: usize, total: usize) {
        let Some(cb) = &self.callback else { return };
        let mut error = self.error.lock().unwrap_or_else(|e| e.into_inner());
        if error.is_none() {
            if let Err(e) = Python::attach(|py| cb.call1(py, (stage, done, total)).map(drop)) {
                *error = Some(e);
            }
        }
    }

    /// The callback's first exception, if any.
    fn finish(self) -> PyResult<()> {
        match self.error.into_inner().unwrap_or_else(|e| e.into_inner()) {
            Some(e) => Err(e),
            None => Ok(()),
        }
    }
}

/// An iteration count from Python, in the library's range.
fn iterations(what: &str, n: Option<i64>, default: u32) -> PyResult<u32> {
    let Some(n) = n else { return Ok(default) };
    let max = pss::extract::MAX_ITERATIONS as i64;
    if !(1..=max).contains(&n) {
        return Err(value_error(format!(
            "{what} must be 1 to {max} iterations, got {n}"
        )));
    }
    Ok(n as u32)
}

/// A volume indexed `[z, y, x]` (C order, x fastest: pss's own layout) as
/// a [`Volume`]: one copy, converted to float32 when it is another type.
fn volume_of(
    py: Python<'_>,
    array: &Bound<'_, PyUntypedArray>,
    spacing: [f64; 3],
    origin: [f64; 3],
) -> PyResult<Volume> {
    if array.ndim() != 3 {
        return Err(value_error(format!(
            "volume must be a 3-D array indexed [z, y, x], got a {}-D array of shape {:?}",
            array.ndim(),
            array.shape()
        )));
    }
    let shape = array.shape();
    if shape.contains(&0) {
        return Err(value_error(format!("volume of shape {shape:?} is empty")));
    }
    if spacing.iter().any(|s| !(s.is_finite() && *s > 0.0)) {
        return Err(value_error(format!(
            "spacing {spacing:?} must be finite and positive on every axis (x, y, z)"
        )));
    }
    if origin.iter().any(|o| !o.is_finite()) {
        return Err(value_error(format!("origin {origin:?} is not finite")));
    }
    let dims = [shape[2], shape[1], shape[0]];
    let dt = array.dtype();
    // the array's samples in C order (x fastest), as float32
    macro_rules! samples {
        ($($t:ty => $d:expr),*) => {
            $(if dt.is_equiv_to(&numpy::dtype::<$t>(py)) {
                let a = array.cast::<PyArray3<$t>>()?;
                let r = a.try_readonly().map_err(value_error)?;
                let v = r.as_array();
                let data: Vec<f32> = match v.as_slice() {
                    Some(s) => s.iter().map(|&x| x as f32).collect(),
                    None => v.iter().map(|&x| x as f32).collect(),
                };
                (data, $d)
            } else)* {
                return Err(value_error(format!(
                    "volume's dtype {} is not supported: give float32, float64, uint8, int8, uint16, int16, uint32 or int32 (native byte order)",
                    dt
                )));
            }
        };
    }
    let (data, dtype) = samples!(
        f32 => DType::F32, u8 => DType::U8, u16 => DType::U16, i16 => DType::I16,
        f64 => DType::F64, i8 => DType::I8, u32 => DType::U32, i32 => DType::I32
    );
    if dtype == DType::F64 {
        // float64 beyond the float32 range became infinite: refused, as the readers do
        let a = array
            .cast::<PyArray3<f64>>()?
            .try_readonly()
            .map_err(value_error)?;
        if let Some(v) = a
            .as_array()
            .iter()
            .find(|x| x.is_finite() && !(**x as f32).is_finite())
        {
            return Err(value_error(format!(
                "sample {v:e} is beyond the float32 range pss computes in; rescale the data"
            )));
        }
    }
    Ok(Volume {
        dims,
        spacing,
        origin,
        data,
        dtype,
    })
}

/// An `(N, 3)` float32 array (positions or normals) as rows.
fn rows3(py: Python<'_>, what: &str, array: &Bound<'_, PyUntypedArray>) -> PyResult<Vec<[f32; 3]>> {
    if array.ndim() != 2 || array.shape()[1] != 3 {
        return Err(value_error(format!(
            "{what} must be an (N, 3) array, got shape {:?}",
            array.shape()
        )));
    }
    let a = as_f32(py, what, array)?;
    Ok(a.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect())
}

/// An `(N, 3)` float64 array's rows in f64 (`None` for other dtypes): world
/// coordinates a float32 copy would round (UTM: 0.25 m at 4e6 m).
fn rows3_f64(py: Python<'_>, array: &Bound<'_, PyUntypedArray>) -> PyResult<Option<Vec<[f64; 3]>>> {
    if array.ndim() != 2
        || array.shape()[1] != 3
        || !array.dtype().is_equiv_to(&numpy::dtype::<f64>(py))
    {
        return Ok(None);
    }
    let a = array
        .cast::<numpy::PyArrayDyn<f64>>()?
        .try_readonly()
        .map_err(value_error)?;
    let v: Vec<f64> = a.as_array().iter().copied().collect();
    Ok(Some(
        v.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect(),
    ))
}

/// Any float32 or float64 array's values in C order as float32.
fn as_f32(py: Python<'_>, what: &str, array: &Bound<'_, PyUntypedArray>) -> PyResult<Vec<f32>> {
    let dt = array.dtype();
    if dt.is_equiv_to(&numpy::dtype::<f32>(py)) {
        let a = array
            .cast::<numpy::PyArrayDyn<f32>>()?
            .try_readonly()
            .map_err(value_error)?;
        Ok(a.as_array().iter().copied().collect())
    } else if dt.is_equiv_to(&numpy::dtype::<f64>(py)) {
        let a = array
            .cast::<numpy::PyArrayDyn<f64>>()?
            .try_readonly()
            .map_err(value_error)?;
        Ok(a.as_array().iter().map(|&x| x as f32).collect())
    } else {
        Err(value_error(format!(
            "{what} must be float32 or float64, got {dt}"
        )))
    }
}

/// A per-point array of `n` values (radius, quality).
fn per_point(
    py: Python<'_>,
    what: &str,
    array: Option<&Bound<'_, PyUntypedArray>>,
    n: usize,
) -> PyResult<Option<Vec<f32>>> {
    let Some(a) = array else { return Ok(None) };
    if a.ndim() != 1 || a.shape()[0] != n {
        return Err(value_error(format!(
            "{what} must be a 1-D array of {n} values (one per point), got shape {:?}",
            a.shape()
        )));
    }
    as_f32(py, what, a).map(Some)
}

/// Points as the dict the Python functions return: `points`, `normals`
/// (`(N, 3)` float32), `radius`, `quality` (`(N,)` float32).
fn points_dict<'py>(py: Python<'py>, pts: PointSet) -> PyResult<Bound<'py, PyDict>> {
    let n = pts.len();
    let d = PyDict::new(py);
    let flat = |v: Vec<[f32; 3]>| Array2::from_shape_vec((n, 3), v.into_flattened());
    d.set_item(
        "points",
        flat(pts.pos).map_err(runtime_error)?.into_pyarray(py),
    )?;
    d.set_item(
        "normals",
        flat(pts.nrm).map_err(runtime_error)?.into_pyarray(py),
    )?;
    d.set_item("radius", Array1::from_vec(pts.radius).into_pyarray(py))?;
    d.set_item("quality", Array1::from_vec(pts.quality).into_pyarray(py))?;
    Ok(d)
}

fn stats_of<'py, T: serde::Serialize>(py: Python<'py>, stats: &T) -> PyResult<Bound<'py, PyAny>> {
    pythonize::pythonize(py, stats).map_err(runtime_error)
}

/// `max_memory`: an int, or a string such as `'64M'` or `'1.5G'`
/// ([`pss::parse_bytes`], as the command line's `--max-memory`).
fn byte_count(v: &Bound<'_, PyAny>) -> PyResult<u64> {
    use pyo3::types::{PyBool, PyInt, PyString};
    if v.is_instance_of::<PyString>() {
        return pss::parse_bytes(&v.extract::<String>()?)
            .map_err(|e| value_error(format!("max_memory: {e}")));
    }
    if !v.is_instance_of::<PyBool>() && (v.is_instance_of::<PyInt>() || v.hasattr("__index__")?) {
        return v.extract::<u64>().map_err(|_| {
            value_error(format!(
                "max_memory must be a number of bytes from 0 to 2^64 - 1, got {v}"
            ))
        });
    }
    Err(pyo3::exceptions::PyTypeError::new_err(format!(
        "max_memory must be an int or a string such as '64M' or '1.5G', not {}",
        v.get_type().name()?
    )))
}

/// The point set surface of a volume indexed `[z, y, x]`; see `pss.extract`.
#[pyfunction]
#[pyo3(signature = (volume, spacing=(1.0, 1.0, 1.0), origin=(0.0, 0.0, 0.0), iso=None,
    gradient=false, threshold=None, stage=None, h=None, radius=None, band="distance", k=None,
    tau=None, a1=0.5, iters=None, corr_iters=None, refine_h=None, refine_iters=None,
    world=false, max_memory=None, progress=None, backend="auto", device=None, first_slice=0,
    edge_fit=true, edge_h=None, gradient_max=None))]
#[allow(clippy::too_many_arguments)]
fn extract<'py>(
    py: Python<'py>,
    volume: &Bound<'py, PyUntypedArray>,
    spacing: (f64, f64, f64),
    origin: (f64, f64, f64),
    iso: Option<f64>,
    gradient: bool,
    threshold: Option<f64>,
    stage: Option<&str>,
    h: Option<f64>,
    radius: Option<f64>,
    band: &str,
    k: Option<f64>,
    tau: Option<f64>,
    a1: f64,
    iters: Option<i64>,
    corr_iters: Option<i64>,
    refine_h: Option<f64>,
    refine_iters: Option<i64>,
    world: bool,
    max_memory: Option<Bound<'py, PyAny>>,
    progress: Option<Py<PyAny>>,
    backend: &str,
    device: Option<&str>,
    first_slice: usize,
    edge_fit: bool,
    edge_h: Option<f64>,
    gradient_max: Option<f32>,
) -> PyResult<Bound<'py, PyDict>> {
    let surface = match (iso, gradient) {
        (Some(v), false) => SurfaceOpt::Iso(v),
        (None, true) => SurfaceOpt::Gradient(Some(threshold.unwrap_or(0.5))),
        (Some(_), true) => return Err(value_error("give iso or gradient=True, not both")),
        (None, false) => return Err(value_error("give iso=V or gradient=True")),
    };
    if threshold.is_some() && !gradient {
        return Err(value_error("threshold applies to gradient=True"));
    }
    // the command line's defaults: refine for iso, corrector for gradient
    let stage = stage.unwrap_or(if gradient { "corrector" } else { "refine" });
    let (stage, refine) = match stage {
        "predictor" => (Stage::Predictor, false),
        "corrector" => (Stage::Corrector, false),
        "refine" => (Stage::Corrector, true),
        s => {
            return Err(value_error(format!(
                "stage must be 'predictor', 'corrector' or 'refine', got {s:?}"
            )))
        }
    };
    if refine && gradient {
        return Err(value_error(
            "stage='refine' fits values around an iso-value; gradient surfaces stop at 'corrector'",
        ));
    }
    let band = band_of(band)?;
    let opts = ExtractOptions {
        surface,
        stage,
        refine: refine.then_some(pss::RefineOptions {
            h: refine_h,
            iters: iterations("refine_iters", refine_iters, pss::extract::REFINE_ITERS)?,
            edge: edge_fit,
            edge_h,
        }),
        h,
        radius,
        band,
        k,
        tau,
        a1,
        pred_iters: iterations("iters", iters, pss::extract::PRED_ITERS)?,
        corr_iters: iterations("corr_iters", corr_iters, pss::extract::CORR_ITERS)?,
        world_units: world,
        max_memory: max_memory.as_ref().map(byte_count).transpose()?,
        gradient_max,
    };
    let t = Instant::now();
    // `first_slice`: the array is the slices from there on of a volume
    // whose origin is `origin` (a distributed task's slab): the whole's
    // frame, the slices below absent
    let vol = placed_volume(py, volume, spacing, origin, first_slice)?;
    // what the command line checks before extracting (cli/src/cmd/mod.rs)
    pss_io::check_memory(
        &format!("extracting from {} voxels", vol.vol.len()),
        vol.vol.len() as u128 * 16 + (256 << 20),
    )
    .map_err(PyMemoryError::new_err)?;
    let convert_s = t.elapsed().as_secs_f64();
    let (shared, notice) = open_backend(backend, device)?;
    if let Some(n) = notice {
        warn(py, &n)?;
    }
    let progress = Progress::new(progress);
    let mut result = on_backend(py, &shared, |b| {
        pss::extract(&vol, &opts, b, &|s: &str, d, t| progress.report(s, d, t))
            .map_err(extract_error)
    })?;
    progress.finish()?;
    drop(vol);
    let st = &mut result.stats;
    st.input = "<array>".into();
    st.seconds.read = convert_s;
    if st.unrefined * 100 > st.output_points {
        warn(
            py,
            &format!(
                "{} of {} points ({:.1}%) were not refined (the fit failed there; they lie on the values' own crossing nearest them, or where the paper's stages left them); a larger refine_h may refine them",
                st.unrefined,
                st.output_points,
                100.0 * st.unrefined as f64 / st.output_points.max(1) as f64
            ),
        )?;
    }
    let stats = stats_of(py, &result.stats)?;
    let d = points_dict(py, result.points)?;
    d.set_item("stats", stats)?;
    Ok(d)
}

/// The raw-volume options of `pss.read_volume` (the command line's `--dims`
/// and friends).
fn raw_options(
    dims: Option<(usize, usize, usize)>,
    dtype: Option<&str>,
    spacing: Option<(f64, f64, f64)>,
    origin: Option<(f64, f64, f64)>,
    endian: &str,
) -> PyResult<pss_io::raw::RawOptions> {
    let dtype = dtype
        .map(|s| {
            DType::parse(s).ok_or_else(|| {
                value_error(format!(
                    "unknown dtype {s:?} (u8, i8, u16, i16, u32, i32, f32, f64)"
                ))
            })
        })
        .transpose()?;
    let big_endian = match endian {
        "little" => false,
        "big" => true,
        e => {
            return Err(value_error(format!(
                "endian must be 'little' or 'big', got {e:?}"
            )))
        }
    };
    let t = |v: (f64, f64, f64)| [v.0, v.1, v.2];
    Ok(pss_io::raw::RawOptions {
        dims: dims.map(|d| [d.0, d.1, d.2]),
        dtype,
        spacing: spacing.map(t),
        origin: origin.map(t),
        big_endian,
    })
}

/// A file's error as `OSError` (`FileNotFoundError` for a missing path).
fn file_error(path: &Path, e: impl std::fmt::Display) -> PyErr {
    if std::fs::symlink_metadata(path).is_err() {
        PyFileNotFoundError::new_err(format!("{}: no such file or directory", path.display()))
    } else {
        PyOSError::new_err(e.to_string())
    }
}

/// Reads a volume (every format of the command line); see `pss.read_volume`.
#[pyfunction]
#[pyo3(signature = (path, dims=None, dtype=None, spacing=None, origin=None, endian="little",
    series=None))]
#[allow(clippy::type_complexity, clippy::too_many_arguments)]
fn read_volume<'py>(
    py: Python<'py>,
    path: PathBuf,
    dims: Option<(usize, usize, usize)>,
    dtype: Option<&str>,
    spacing: Option<(f64, f64, f64)>,
    origin: Option<(f64, f64, f64)>,
    endian: &str,
    series: Option<&str>,
) -> PyResult<(Bound<'py, PyArray3<f32>>, (f64, f64, f64), (f64, f64, f64))> {
    let raw = raw_options(dims, dtype, spacing, origin, endian)?;
    let vol = py.detach(|| {
        guarded(|| {
            pss_io::read_volume_series(&path, &raw, series)
                .map(|v| v.decode())
                .map_err(|e| file_error(&path, e))
        })
    })?;
    let [nx, ny, nz] = vol.dims;
    let array = Array3::from_shape_vec((nz, ny, nx), vol.data).map_err(runtime_error)?;
    let [sx, sy, sz] = vol.spacing;
    let [ox, oy, oz] = vol.origin;
    Ok((array.into_pyarray(py), (sx, sy, sz), (ox, oy, oz)))
}

/// `band=` as a [`pss::Band`].
fn band_of(band: &str) -> PyResult<pss::Band> {
    match band {
        "distance" => Ok(pss::Band::Distance),
        "value" => Ok(pss::Band::Value),
        b => Err(value_error(format!(
            "band must be 'distance' or 'value', got {b:?}"
        ))),
    }
}

/// A slab of a volume at its place in the whole (`first_slice`: its first
/// slice's index there, `origin` the whole's): the frame a distributed
/// task extracts in (`pss_core::Placed`).
fn placed_volume(
    py: Python<'_>,
    volume: &Bound<'_, PyUntypedArray>,
    spacing: (f64, f64, f64),
    origin: (f64, f64, f64),
    first_slice: usize,
) -> PyResult<pss_core::Placed> {
    let whole_origin = [origin.0, origin.1, origin.2];
    let mut slab_origin = whole_origin;
    slab_origin[2] += first_slice as f64 * spacing.2;
    let vol = volume_of(py, volume, [spacing.0, spacing.1, spacing.2], slab_origin)?;
    Ok(pss_core::Placed {
        vol,
        first: first_slice,
        origin: whole_origin,
    })
}

/// The refinement's noise samples at the candidates of a slab's core
/// slices `[z0, z1)` (the whole volume's frame, as `extract` with
/// `first_slice`); `pss.dask` measures the whole's widths from them.
#[pyfunction]
#[pyo3(signature = (volume, spacing, origin, iso, first_slice, z0, z1, h=None, radius=None,
    band="distance", k=None, tau=None, world=false))]
#[allow(clippy::too_many_arguments)]
fn noise_samples<'py>(
    py: Python<'py>,
    volume: &Bound<'py, PyUntypedArray>,
    spacing: (f64, f64, f64),
    origin: (f64, f64, f64),
    iso: f64,
    first_slice: usize,
    z0: usize,
    z1: usize,
    h: Option<f64>,
    radius: Option<f64>,
    band: &str,
    k: Option<f64>,
    tau: Option<f64>,
    world: bool,
) -> PyResult<Bound<'py, PyArray2<f32>>> {
    let mut opts = ExtractOptions::iso(iso);
    opts.h = h;
    opts.radius = radius;
    opts.k = k;
    opts.tau = tau;
    opts.world_units = world;
    opts.band = band_of(band)?;
    let vol = placed_volume(py, volume, spacing, origin, first_slice)?;
    let samples = py.detach(|| {
        guarded(|| pss::extract::noise_samples(&vol, &opts, Some((z0, z1))).map_err(extract_error))
    })?;
    let n = samples.len();
    let a = Array2::from_shape_vec((n, 3), samples.into_iter().flatten().collect())
        .map_err(runtime_error)?;
    Ok(a.into_pyarray(py))
}

/// The gradient modes' normaliser over a slab's core slices `[z0, z1)` (the
/// whole volume's frame, as `extract` with `first_slice`); `pss.dask` takes
/// the largest over the slabs as the whole's (`gradient_max=` of
/// `extract`).
#[pyfunction]
fn gradient_max(
    py: Python<'_>,
    volume: &Bound<'_, PyUntypedArray>,
    spacing: (f64, f64, f64),
    origin: (f64, f64, f64),
    first_slice: usize,
    z0: usize,
    z1: usize,
) -> PyResult<f32> {
    let vol = placed_volume(py, volume, spacing, origin, first_slice)?;
    if z0 < first_slice || z1 > first_slice + vol.vol.dims[2] || z0 >= z1 {
        return Err(value_error(format!(
            "core [{z0}, {z1}) must lie within the slab's slices [{first_slice}, {})",
            first_slice + vol.vol.dims[2]
        )));
    }
    Ok(py.detach(|| pss::extract::gradient_max(&vol, (z0, z1))))
}

/// The refinement's widths `(refine_h, edge_h, nu, voxel_unit)` (the widths
/// in voxels, the voxel unit in world units) from the noise samples of a
/// whole volume (any order); see `noise_samples`.
#[pyfunction]
fn refine_widths(
    samples: &Bound<'_, PyArray2<f32>>,
    spacing: (f64, f64, f64),
) -> PyResult<(f64, f64, f64, f64)> {
    let ro = samples.readonly();
    let a = ro.as_array();
    if a.ncols() != 3 {
        return Err(value_error("samples must be (N, 3)"));
    }
    let v: Vec<pss::extract::NoiseSample> =
        a.rows().into_iter().map(|r| [r[0], r[1], r[2]]).collect();
    let sp = [spacing.0, spacing.1, spacing.2];
    let (h, eh, nu) = pss::extract::refine_widths(&v, sp);
    Ok((h, eh, nu, pss_core::voxel_unit(sp)))
}

/// Reads a point cloud (every format of the command line); see
/// `pss.read_cloud`.
#[pyfunction]
#[pyo3(signature = (path, classes=None))]
fn read_cloud<'py>(
    py: Python<'py>,
    path: PathBuf,
    classes: Option<Vec<u8>>,
) -> PyResult<Bound<'py, PyDict>> {
    let opts = pss_io::lidar::LasOptions { classes };
    let cloud = py.detach(|| {
        guarded(|| pss_io::cloud::read_with(&path, &opts).map_err(|e| file_error(&path, e)))
    })?;
    let n = cloud.len();
    let d = PyDict::new(py);
    let rows = |v: Vec<[f32; 3]>| Array2::from_shape_vec((n, 3), v.into_iter().flatten().collect());
    d.set_item(
        "points",
        rows(cloud.pos).map_err(runtime_error)?.into_pyarray(py),
    )?;
    match cloud.nrm {
        Some(m) => d.set_item("normals", rows(m).map_err(runtime_error)?.into_pyarray(py))?,
        None => d.set_item("normals", py.None())?,
    }
    match cloud.color {
        Some(c) => {
            let a = Array2::from_shape_vec((n, 3), c.into_iter().flatten().collect())
                .map_err(runtime_error)?;
            d.set_item("colors", a.into_pyarray(py))?
        }
        None => d.set_item("colors", py.None())?,
    }
    match cloud.radius {
        Some(r) => d.set_item("radius", Array1::from_vec(r).into_pyarray(py))?,
        None => d.set_item("radius", py.None())?,
    }
    let [ox, oy, oz] = cloud.origin;
    d.set_item("origin", (ox, oy, oz))?;
    d.set_item("dropped_nan", cloud.dropped_nan)?;
    Ok(d)
}

/// Writes points as the command line does (by extension, atomically); see
/// `pss.write`.
#[pyfunction]
#[pyo3(signature = (path, points, normals=None, radius=None, quality=None, colors=None,
    format="surfel", ascii=false, splats="points", sh_degree=None, backend="auto", device=None,
    compress=false, up="z"))]
#[allow(clippy::too_many_arguments)]
fn write(
    py: Python<'_>,
    path: PathBuf,
    points: &Bound<'_, PyUntypedArray>,
    normals: Option<&Bound<'_, PyUntypedArray>>,
    radius: Option<&Bound<'_, PyUntypedArray>>,
    quality: Option<&Bound<'_, PyUntypedArray>>,
    colors: Option<&Bound<'_, PyUntypedArray>>,
    format: &str,
    ascii: bool,
    splats: &str,
    sh_degree: Option<u8>,
    backend: &str,
    device: Option<&str>,
    compress: bool,
    up: &str,
) -> PyResult<()> {
    let y_up = match up {
        "z" => false,
        "y" => true,
        u => return Err(value_error(format!("up must be 'y' or 'z', got {u:?}"))),
    };
    let mut pos = rows3(py, "points", points)?;
    let n = pos.len();
    // float64 world coordinates far from 0: written relative to their
    // centre, the origin added back in float64 (PLY double, text f64)
    let mut origin = [0.0; 3];
    if let Some(xyz) = rows3_f64(py, points)? {
        if xyz.iter().all(|p| p.iter().all(|x| x.is_finite())) {
            let mut c = Cloud {
                pos: pos.clone(),
                ..Default::default()
            };
            pss_io::cloud::rebase(&mut c, &xyz);
            origin = c.origin;
            pos = c.pos;
        }
    }
    let nrm = normals.map(|a| rows3(py, "normals", a)).transpose()?;
    if let Some(m) = &nrm {
        if m.len() != n {
            return Err(value_error(format!(
                "normals has {} rows for {n} points",
                m.len()
            )));
        }
    }
    let radius = per_point(py, "radius", radius, n)?;
    let quality = per_point(py, "quality", quality, n)?;
    let color = match colors {
        None => None,
        Some(c) => {
            if c.ndim() != 2
                || c.shape() != [n, 3]
                || !c.dtype().is_equiv_to(&numpy::dtype::<u8>(py))
            {
                return Err(value_error(format!(
                    "colors must be an ({n}, 3) uint8 array (sRGB), got shape {:?} of {}",
                    c.shape(),
                    c.dtype()
                )));
            }
            let a = c
                .cast::<PyArray2<u8>>()?
                .try_readonly()
                .map_err(value_error)?;
            let v: Vec<u8> = a.as_array().iter().copied().collect();
            Some(
                v.chunks_exact(3)
                    .map(|c| [c[0], c[1], c[2]])
                    .collect::<Vec<[u8; 3]>>(),
            )
        }
    };
    let format = pss_io::sink::OutputFormat {
        ply: match format {
            "surfel" => pss_io::ply::PlyKind::Surfel,
            "3dgs" => pss_io::ply::PlyKind::Gaussian,
            "cloudcompare" => pss_io::ply::PlyKind::CloudCompare,
            f => {
                return Err(value_error(format!(
                    "format must be 'surfel', '3dgs' or 'cloudcompare', got {f:?}"
                )))
            }
        },
        ascii,
        gltf: match splats {
            "points" => pss_io::gltf::GltfKind::Points,
            "discs" => pss_io::gltf::GltfKind::Discs,
            "instanced" => pss_io::gltf::GltfKind::Instanced,
            s => {
                return Err(value_error(format!(
                    "splats must be 'points', 'discs' or 'instanced', got {s:?}"
                )))
            }
        },
        gltf_compress: compress,
        sh_degree: match sh_degree {
            None => pss_io::ply::DEFAULT_SH_DEGREE,
            Some(d @ 0..=3) => d,
            Some(d) => return Err(value_error(format!("sh_degree must be 0 to 3, got {d}"))),
        },
        y_up,
        colors: color.is_some(),
    };
    if pos.iter().any(|p| !p.iter().all(|x| x.is_finite())) {
        return Err(value_error("points must be finite"));
    }
    let name = path.to_string_lossy().to_lowercase();
    if compress && !(name.ends_with(".glb") || name.ends_with(".gltf")) {
        return Err(value_error(format!(
            "{}: compress=True compresses glTF (.glb, .gltf); this output is not one",
            path.display()
        )));
    }
    if path.is_dir() {
        return Err(PyIsADirectoryError::new_err(format!(
            "{}: is a directory",
            path.display()
        )));
    }
    // missing normals estimated and missing radii from the mean spacing, as `pss convert` does
    let shared = match &nrm {
        None => Some(open_backend(backend, device)?.0),
        Some(_) => None,
    };
    py.detach(|| {
        guarded(|| {
            let nrm = match (nrm, &shared) {
                (Some(m), _) => m,
                (None, Some(b)) => {
                    let cloud = Cloud {
                        pos: pos.clone(),
                        ..Default::default()
                    };
                    let b = b.lock().unwrap_or_else(|e| e.into_inner());
                    pss::project::estimate_normals(&cloud, &b).map_err(project_error)?
                }
                (None, None) => unreachable!("a backend is opened when normals are missing"),
            };
            let radius = radius.unwrap_or_else(|| {
                let s = pss::project::mean_spacing(&pos).unwrap_or(0.0) as f32;
                vec![s; n]
            });
            let pts = PointSet {
                nrm,
                radius,
                quality: quality.unwrap_or_else(|| vec![0.0; n]),
                color: color.unwrap_or_else(|| vec![pss_core::DEFAULT_COLOR; n]),
                pos,
            };
            let mut sink = pss_io::sink::open_at(&path, format, origin)
                .map_err(|e| PyOSError::new_err(e.to_string()))?;
            sink.push(&pts)
                .map_err(|e| PyOSError::new_err(e.to_string()))?;
            sink.finish().map_err(|e| PyOSError::new_err(e.to_string()))
        })
    })
}

/// A cloud from Python arrays (non-finite points dropped and counted).
fn cloud_of(
    py: Python<'_>,
    points: &Bound<'_, PyUntypedArray>,
    normals: Option<&Bound<'_, PyUntypedArray>>,
) -> PyResult<Cloud> {
    let pos = rows3(py, "points", points)?;
    let nrm = normals.map(|a| rows3(py, "normals", a)).transpose()?;
    if let Some(m) = &nrm {
        if m.len() != pos.len() {
            return Err(value_error(format!(
                "normals has {} rows for {} points",
                m.len(),
                pos.len()
            )));
        }
    }
    let mut cloud = Cloud {
        nrm: nrm.as_ref().map(|_| Vec::with_capacity(pos.len())),
        ..Default::default()
    };
    for (i, p) in pos.iter().enumerate() {
        cloud.push(*p, nrm.as_ref().map(|m| m[i]), None);
    }
    // float64 world coordinates far from 0 for their size (lidar in UTM):
    // measured from their centre, as the file readers do, so float32 keeps
    // their detail; the results add the origin back
    if let Some(xyz) = rows3_f64(py, points)? {
        let kept: Vec<[f64; 3]> = xyz
            .into_iter()
            .filter(|p| p.iter().all(|x| x.is_finite()))
            .collect();
        pss_io::cloud::rebase(&mut cloud, &kept);
    }
    Ok(cloud)
}

/// World positions (float64) of points relative to `origin`.
fn world_rows<'py>(
    py: Python<'py>,
    pos: &[[f32; 3]],
    origin: [f64; 3],
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let v: Vec<f64> = pos
        .iter()
        .flat_map(|p| [0, 1, 2].map(|a| origin[a] + p[a] as f64))
        .collect();
    Ok(Array2::from_shape_vec((pos.len(), 3), v)
        .map_err(runtime_error)?
        .into_pyarray(py))
}

/// Every point of a cloud moved onto its point set surface; see `pss.project`.
#[pyfunction]
#[pyo3(signature = (points, normals=None, h=None, radius=None, iterations=None,
    adaptive_h=None, progress=None, backend="auto", device=None))]
#[allow(clippy::too_many_arguments)]
fn project<'py>(
    py: Python<'py>,
    points: &Bound<'py, PyUntypedArray>,
    normals: Option<&Bound<'py, PyUntypedArray>>,
    h: Option<f64>,
    radius: Option<f64>,
    iterations: Option<i64>,
    adaptive_h: Option<bool>,
    progress: Option<Py<PyAny>>,
    backend: &str,
    device: Option<&str>,
) -> PyResult<Bound<'py, PyDict>> {
    let opts = ProjectOptions {
        h,
        radius,
        iterations: self::iterations(
            "iterations",
            iterations,
            ProjectOptions::default().iterations,
        )?,
        // as the command line: adaptive unless h fixes one
        adaptive: adaptive_h.unwrap_or(h.is_none()),
    };
    let cloud = cloud_of(py, points, normals)?;
    // the input row of each point of the cloud (non-finite rows dropped)
    let rows: Vec<usize> = rows3(py, "points", points)?
        .iter()
        .enumerate()
        .filter(|(_, p)| p.iter().all(|x| x.is_finite()))
        .map(|(i, _)| i)
        .collect();
    let (shared, notice) = open_backend(backend, device)?;
    if let Some(n) = notice {
        warn(py, &n)?;
    }
    let progress = Progress::new(progress);
    let result = on_backend(py, &shared, |b| {
        pss::project::project(&cloud, &opts, b, &|s: &str, d, t| progress.report(s, d, t))
            .map_err(project_error)
    })?;
    progress.finish()?;
    let mut stats = result.stats;
    stats.input = "<array>".into();
    let stats = stats_of(py, &stats)?;
    let origin = cloud.origin;
    let world = (origin != [0.0; 3]).then(|| result.points.pos.clone());
    let d = points_dict(py, result.points)?;
    if let Some(pos) = world {
        // float64 world coordinates given far from 0: float64 back
        d.set_item("points", world_rows(py, &pos, origin)?)?;
    }
    let index: Vec<i64> = result.index.iter().map(|&i| rows[i] as i64).collect();
    d.set_item("index", PyArray1::from_vec(py, index))?;
    d.set_item("stats", stats)?;
    Ok(d)
}

/// The command line's camera flags on `view` (cli/src/cmd/render.rs): the
/// user's up, else +Z (+Y when the view runs along Z), the light following
/// the camera the user chose.
fn apply_camera(
    view: &mut View,
    eye: Option<[f32; 3]>,
    target: Option<[f32; 3]>,
    up: Option<[f32; 3]>,
    light: Option<[f32; 3]>,
) {
    let chosen = eye.is_some() || target.is_some();
    if let Some(e) = eye {
        view.eye = e;
    }
    if let Some(t) = target {
        view.target = t;
    }
    match up {
        Some(u) => view.up = u,
        None if chosen => {
            let d = [0, 1, 2].map(|k| view.target[k] as f64 - view.eye[k] as f64);
            let len = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
            view.up = if len > 0.0 && (d[2] / len).abs() > 0.9 {
                [0.0, 1.0, 0.0]
            } else {
                [0.0, 0.0, 1.0]
            };
        }
        None => {}
    }
    match light {
        Some(l) => view.light = l,
        None if chosen || up.is_some() => {
            view.light = pss::render::light_for(view.eye, view.target, view.up)
        }
        None => {}
    }
}

/// A cloud's PSS ray traced to an `(H, W, 3)` uint8 image; see `pss.render`.
#[pyfunction]
#[pyo3(signature = (points, normals=None, eye=None, target=None, up=None, size=(512, 512),
    fov=40.0, iterations=None, reflect=false, shadows=false, light=None, h=None, radius=None,
    adaptive_h=None, progress=None, backend="auto", device=None))]
#[allow(clippy::too_many_arguments)]
fn render<'py>(
    py: Python<'py>,
    points: &Bound<'py, PyUntypedArray>,
    normals: Option<&Bound<'py, PyUntypedArray>>,
    eye: Option<[f32; 3]>,
    target: Option<[f32; 3]>,
    up: Option<[f32; 3]>,
    size: (u32, u32),
    fov: f32,
    iterations: Option<i64>,
    reflect: bool,
    shadows: bool,
    light: Option<[f32; 3]>,
    h: Option<f64>,
    radius: Option<f64>,
    adaptive_h: Option<bool>,
    progress: Option<Py<PyAny>>,
    backend: &str,
    device: Option<&str>,
) -> PyResult<Bound<'py, PyArray3<u8>>> {
    let (w, ht) = size;
    check_size(w, ht)?;
    let opts = RenderOptions {
        h,
        radius,
        iterations: self::iterations(
            "iterations",
            iterations,
            RenderOptions::default().iterations,
        )?,
        // as the command line: adaptive unless h fixes one
        adaptive: adaptive_h.unwrap_or(h.is_none()),
    };
    let cloud = cloud_of(py, points, normals)?;
    if cloud.pos.is_empty() {
        return Err(value_error("points holds no finite point"));
    }
    // strays left out first, so that the default camera frames the rest
    let cloud = pss::project::drop_strays(&cloud).map_or(cloud, |(rest, _)| rest);
    // a cloud measured from its centre (float64 world coordinates): the
    // camera's points too
    let o = cloud.origin;
    let rel = |v: Option<[f32; 3]>| v.map(|v| [0, 1, 2].map(|a| (v[a] as f64 - o[a]) as f32));
    let camera = |mut view: View| {
        apply_camera(&mut view, rel(eye), rel(target), up, rel(light));
        view.reflect = reflect;
        view.shadows = shadows;
        view.validate().map_err(value_error)?;
        Ok::<View, PyErr>(view)
    };
    // the view's own checks first (finite, eye != target, up not along the
    // view), on the points' box, before any preparation
    camera(pss::render::frame_box(&cloud.pos, w, ht, fov))?;
    let (shared, notice) = open_backend(backend, device)?;
    if let Some(n) = notice {
        warn(py, &n)?;
    }
    let progress = Progress::new(progress);
    let frame = on_backend(py, &shared, |b| {
        // the strays were left out above
        let mut prep = pss::render::prepare_kept(&cloud, &opts, b).map_err(project_error)?;
        let view = camera(prep.frame(&cloud.pos, w, ht, fov))?;
        prep.render(&view, &|s: &str, d, t| progress.report(s, d, t))
            .map_err(project_error)
    })?;
    progress.finish()?;
    image_of(py, &frame, w, ht)
}

/// A frame's RGBA pixels (little-endian u32 each, top row first) as an
/// `(H, W, 3)` uint8 array.
fn image_of<'py>(
    py: Python<'py>,
    frame: &pss::render::Frame,
    w: u32,
    ht: u32,
) -> PyResult<Bound<'py, PyArray3<u8>>> {
    let rgb: Vec<u8> = frame
        .rgba
        .iter()
        .flat_map(|p| {
            let b = p.to_le_bytes();
            [b[0], b[1], b[2]]
        })
        .collect();
    let image = Array3::from_shape_vec((ht as usize, w as usize, 3), rgb).map_err(runtime_error)?;
    Ok(image.into_pyarray(py))
}

fn check_size(w: u32, ht: u32) -> PyResult<()> {
    if !(1..=16384).contains(&w) || !(1..=16384).contains(&ht) {
        return Err(value_error(format!(
            "size ({w}, {ht}) must be between (1, 1) and (16384, 16384) (width, height)"
        )));
    }
    Ok(())
}

/// A volume's PSS ray cast to an `(H, W, 3)` uint8 image; see
/// `pss.render_volume`.
#[pyfunction]
#[pyo3(signature = (volume, spacing=(1.0, 1.0, 1.0), origin=(0.0, 0.0, 0.0), iso=None,
    eye=None, target=None, up=None, size=(512, 512), fov=40.0, light=None, h=None, radius=None,
    k=None, tau=None, stage=None, refine_h=None, shadows=false, progress=None, backend="auto",
    device=None))]
#[allow(clippy::too_many_arguments)]
fn render_volume<'py>(
    py: Python<'py>,
    volume: &Bound<'py, PyUntypedArray>,
    spacing: (f64, f64, f64),
    origin: (f64, f64, f64),
    iso: Option<f64>,
    eye: Option<[f32; 3]>,
    target: Option<[f32; 3]>,
    up: Option<[f32; 3]>,
    size: (u32, u32),
    fov: f32,
    light: Option<[f32; 3]>,
    h: Option<f64>,
    radius: Option<f64>,
    k: Option<f64>,
    tau: Option<f64>,
    stage: Option<&str>,
    refine_h: Option<f64>,
    shadows: bool,
    progress: Option<Py<PyAny>>,
    backend: &str,
    device: Option<&str>,
) -> PyResult<Bound<'py, PyArray3<u8>>> {
    let iso = iso.ok_or_else(|| value_error("ray casting a volume needs iso=V"))?;
    let refine = match stage.unwrap_or("refine") {
        "refine" => Some(pss::RefineOptions {
            h: refine_h,
            ..Default::default()
        }),
        "predictor" if refine_h.is_some() => {
            return Err(value_error(
                "refine_h is the width of stage='refine''s fit; stage='predictor' has none",
            ))
        }
        "predictor" => None,
        s => {
            return Err(value_error(format!(
                "stage must be 'predictor' or 'refine' for a ray cast, got {s:?}"
            )))
        }
    };
    let (w, ht) = size;
    check_size(w, ht)?;
    let vol = volume_of(
        py,
        volume,
        [spacing.0, spacing.1, spacing.2],
        [origin.0, origin.1, origin.2],
    )?;
    let mut opts = ExtractOptions::iso(iso);
    opts.h = h;
    opts.radius = radius;
    opts.k = k;
    opts.tau = tau;
    opts.refine = refine;
    // the default camera frames the iso-surface's box, as `pss render vol` does
    let mut view = pss::render::frame_volume(&vol, iso as f32, w, ht, fov);
    apply_camera(&mut view, eye, target, up, light);
    view.shadows = shadows;
    view.validate().map_err(value_error)?;
    let (shared, notice) = open_backend(backend, device)?;
    if let Some(n) = notice {
        warn(py, &n)?;
    }
    let progress = Progress::new(progress);
    let (frame, _) = on_backend(py, &shared, |b| {
        let report = |s: &str, d, t| progress.report(s, d, t);
        pss::render::raycast_volume(&vol, &opts, &view, b, &report).map_err(extract_error)
    })?;
    progress.finish()?;
    image_of(py, &frame, w, ht)
}

/// The OpenCL devices as `"platform / name"` (what `device=` matches);
/// empty without a platform.
#[pyfunction]
fn devices(py: Python<'_>) -> PyResult<Vec<String>> {
    py.detach(|| guarded(|| Ok(pss_cl::devices().into_iter().map(|d| d.label()).collect())))
}

#[pymodule]
fn _pss(m: &Bound<'_, PyModule>) -> PyResult<()> {
    // PoCL as the command line runs it (before the first OpenCL call)
    pss_cl::tune_pocl();
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_function(wrap_pyfunction!(extract, m)?)?;
    m.add_function(wrap_pyfunction!(read_volume, m)?)?;
    m.add_function(wrap_pyfunction!(read_cloud, m)?)?;
    m.add_function(wrap_pyfunction!(noise_samples, m)?)?;
    m.add_function(wrap_pyfunction!(refine_widths, m)?)?;
    m.add_function(wrap_pyfunction!(gradient_max, m)?)?;
    m.add_function(wrap_pyfunction!(write, m)?)?;
    m.add_function(wrap_pyfunction!(project, m)?)?;
    m.add_function(wrap_pyfunction!(render, m)?)?;
    m.add_function(wrap_pyfunction!(render_volume, m)?)?;
    m.add_function(wrap_pyfunction!(devices, m)?)?;
    Ok(())
}
