//! Everything of pss that touches OpenCL lives in this crate.
//!
//! - [`probe`] asks the ICD loader how many platforms exist before `ocl` is
//!   used at all (`ocl::Platform::list` panics when there are none).
//! - [`Runtime`] is one device with its context, queue and the one program
//!   built from the embedded sources of `kernels-cl/` (built once per run).
//! - [`stages`] are the host wrappers of the kernels, named after them.

pub mod source;

#[cfg(feature = "opencl")]
mod cl;
#[cfg(feature = "opencl")]
pub use cl::{devices, probe, Runtime};
#[cfg(feature = "opencl")]
pub mod stages;

// without the `opencl` feature: the same names, no platform ever found
#[cfg(not(feature = "opencl"))]
mod stub;
#[cfg(not(feature = "opencl"))]
pub use stub::{devices, probe, stages, Runtime};

pub use source::program_source;

/// Whether this build has the OpenCL backend (cargo's `opencl` feature).
pub const ENABLED: bool = cfg!(feature = "opencl");

/// Work-group size of every kernel: PoCL compiles one kernel per size, so it is fixed.
pub const LOCAL_SIZE: usize = 64;

#[derive(Debug, thiserror::Error)]
pub enum ClError {
    #[error("no OpenCL platform found (install an OpenCL driver, e.g. `apt-get install pocl-opencl-icd`)")]
    NoPlatform,
    #[error("this pss was built without OpenCL (cargo's `opencl` feature, on by default, was off): rebuild with it to use a device")]
    Disabled,
    #[error("no OpenCL device matches {0:?} (see `pss devices`)")]
    NoDevice(String),
    #[error("OpenCL program failed to build on {device}:\n{log}")]
    Build { device: String, log: String },
    /// An OpenCL call failed on `device`: `source` is `ocl`'s error (behind
    /// `dyn Error`, so that `ocl` stays inside this crate), `status` the
    /// OpenCL status code the call returned (`CL_INVALID_KERNEL_NAME` is
    /// -46), where it returned one.
    #[error("OpenCL error on {device}: {source}")]
    Ocl {
        device: String,
        status: Option<i32>,
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    /// The arguments of `kernel` as the device names them are not those
    /// the host sets (`stages::check_arg_names`).
    #[error("OpenCL error on {device}: kernel {kernel}: {problem}")]
    KernelArgs {
        device: String,
        kernel: String,
        problem: String,
    },
}

/// Picks PoCL's work-group method for these kernels unless the user chose
/// one: `loops` (work items run as plain loops) instead of the default
/// `loopvec`, whose vectorisation across work items loses on their
/// data-dependent loops (measured with PoCL 3.1 on 2 Skylake cores:
/// `project` 3.4x faster, ray tracing and extraction the same within noise). Call it before any other thread
/// starts (it sets an environment variable) and before the first OpenCL call.
pub fn tune_pocl() {
    if std::env::var_os("POCL_WORK_GROUP_METHOD").is_none() {
        std::env::set_var("POCL_WORK_GROUP_METHOD", "loops");
    }
    // PoCL caches compiled kernels under $HOME/.cache/pocl (or
    // $XDG_CACHE_HOME) and fails to start where it cannot write there (a
    // service user, a read-only home): give it a cache it can write
    if std::env::var_os("POCL_CACHE_DIR").is_none() {
        let base = std::env::var_os("XDG_CACHE_HOME")
            .map(std::path::PathBuf::from)
            .or_else(|| std::env::var_os("HOME").map(|h| std::path::Path::new(&h).join(".cache")));
        let writable = base.as_ref().is_some_and(|b| {
            std::fs::create_dir_all(b.join("pocl")).is_ok() && tempfile_in(&b.join("pocl"))
        });
        if !writable {
            let dir = std::env::temp_dir().join(format!("pss-pocl-cache-{}", uid()));
            if std::fs::create_dir_all(&dir).is_ok() {
                std::env::set_var("POCL_CACHE_DIR", dir);
            }
        }
    }
}

/// Whether a file can be made (and is removed again) in `dir`.
fn tempfile_in(dir: &std::path::Path) -> bool {
    let p = dir.join(format!(".pss-probe-{}", std::process::id()));
    let ok = std::fs::File::create(&p).is_ok();
    let _ = std::fs::remove_file(&p);
    ok
}

/// The real user id, from /proc (no libc call needed).
fn uid() -> String {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("Uid:"))
                .and_then(|l| l.split_whitespace().nth(1).map(str::to_string))
        })
        .unwrap_or_else(|| "0".into())
}

/// What `pss devices` prints about one device.
#[derive(Clone, Debug)]
pub struct DeviceInfo {
    pub platform: String,
    pub name: String,
    pub vendor: String,
    pub version: String,
    pub compute_units: u32,
    pub global_mem: u64,
    pub max_alloc: u64,
}

impl DeviceInfo {
    /// `platform / name`, as matched by `--device`.
    pub fn label(&self) -> String {
        format!("{} / {}", self.platform, self.name)
    }

    /// PoCL (CPU OpenCL): the kernels and their CPU twins run the same
    /// float operations in the same order there, so parity is bit for bit.
    pub fn is_pocl(&self) -> bool {
        self.platform.contains("Portable Computing Language")
    }
}
