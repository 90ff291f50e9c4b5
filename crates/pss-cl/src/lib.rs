//! Everything of pss that touches OpenCL lives in this crate.
//!
//! - [`probe`] asks the ICD loader how many platforms exist before `ocl` is
//!   used at all (`ocl::Platform::list` panics when there are none).
//! - [`Runtime`] is one device with its context, queue and the one program
//!   built from the embedded sources of `kernels-cl/` (built once per run).
//! - [`stages`] are the host wrappers of the kernels, named after them.

pub mod source;
pub mod stages;

use ocl::enums::{DeviceInfo as DI, DeviceInfoResult as DR};
use ocl::{Context, Device, Platform, Program, Queue};

pub use source::program_source;

/// Work-group size of every kernel: PoCL compiles one kernel per size, so it is fixed.
pub const LOCAL_SIZE: usize = 64;

#[derive(Debug, thiserror::Error)]
pub enum ClError {
    #[error("no OpenCL platform found (install an OpenCL driver, e.g. `apt-get install pocl-opencl-icd`)")]
    NoPlatform,
    #[error("no OpenCL device matches {0:?} (see `pss devices`)")]
    NoDevice(String),
    #[error("OpenCL program failed to build on {device}:\n{log}")]
    Build { device: String, log: String },
    #[error("OpenCL error on {device}: {msg}")]
    Ocl { device: String, msg: String },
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

/// Serialises platform and device enumeration: the ICD loader's first
/// initialisation is not safe to race (seen with ocl-icd and PoCL).
static ENUMERATE: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// Number of OpenCL platforms the ICD loader reports (0 when none or on
/// error), asked once per process.
pub fn probe() -> u32 {
    static COUNT: std::sync::OnceLock<u32> = std::sync::OnceLock::new();
    *COUNT.get_or_init(|| {
        let _guard = ENUMERATE.lock().unwrap_or_else(|e| e.into_inner());
        let mut n: cl_sys::cl_uint = 0;
        // SAFETY: querying only the count, with a valid out pointer.
        let rc = unsafe { cl_sys::clGetPlatformIDs(0, std::ptr::null_mut(), &mut n) };
        if rc == cl_sys::CL_SUCCESS {
            n
        } else {
            0
        }
    })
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

fn ocl_err(device: &str) -> impl Fn(ocl::Error) -> ClError + '_ {
    move |e| ClError::Ocl {
        device: device.to_string(),
        msg: e.to_string(),
    }
}

fn info(platform: &Platform, device: &Device) -> DeviceInfo {
    let text = |k: DI| device.info(k).map(|r| r.to_string()).unwrap_or_default();
    let compute_units = match device.info(DI::MaxComputeUnits) {
        Ok(DR::MaxComputeUnits(n)) => n,
        _ => 0,
    };
    let global_mem = match device.info(DI::GlobalMemSize) {
        Ok(DR::GlobalMemSize(n)) => n,
        _ => 0,
    };
    let max_alloc = match device.info(DI::MaxMemAllocSize) {
        Ok(DR::MaxMemAllocSize(n)) => n,
        _ => 0,
    };
    DeviceInfo {
        platform: platform.name().unwrap_or_default(),
        name: text(DI::Name),
        vendor: text(DI::Vendor),
        version: text(DI::Version),
        compute_units,
        global_mem,
        max_alloc,
    }
}

/// Every device on every platform; empty when there is no platform.
pub fn devices() -> Vec<(Platform, Device, DeviceInfo)> {
    if probe() == 0 {
        return Vec::new();
    }
    let _guard = ENUMERATE.lock().unwrap_or_else(|e| e.into_inner());
    let platforms = match ocl::core::get_platform_ids() {
        Ok(p) => p.into_iter().map(Platform::new).collect::<Vec<_>>(),
        Err(_) => return Vec::new(),
    };
    let mut out = Vec::new();
    for p in platforms {
        for d in Device::list_all(p).unwrap_or_default() {
            let i = info(&p, &d);
            out.push((p, d, i));
        }
    }
    out
}

/// One device, ready to run the kernels of `kernels-cl/`.
pub struct Runtime {
    pub info: DeviceInfo,
    pub(crate) queue: Queue,
    pub(crate) program: Program,
}

impl Runtime {
    /// The first device whose `platform / name` contains `filter`
    /// (case-insensitive); the first device when `filter` is `None`.
    pub fn new(filter: Option<&str>) -> Result<Runtime, ClError> {
        let all = devices();
        if all.is_empty() {
            return Err(ClError::NoPlatform);
        }
        let want = filter.map(|f| f.to_lowercase());
        let (p, d, i) = all
            .into_iter()
            .find(|(_, _, i)| {
                want.as_ref()
                    .is_none_or(|f| i.label().to_lowercase().contains(f))
            })
            .ok_or_else(|| ClError::NoDevice(filter.unwrap_or("").to_string()))?;
        Runtime::on(p, d, i)
    }

    /// One runtime per device found (for tests that run on every device).
    pub fn all() -> Result<Vec<Runtime>, ClError> {
        let all = devices();
        if all.is_empty() {
            return Err(ClError::NoPlatform);
        }
        all.into_iter()
            .map(|(p, d, i)| Runtime::on(p, d, i))
            .collect()
    }

    fn on(p: Platform, d: Device, info: DeviceInfo) -> Result<Runtime, ClError> {
        let label = info.label();
        let context = Context::builder()
            .platform(p)
            .devices(d)
            .build()
            .map_err(ocl_err(&label))?;
        let queue = Queue::new(&context, d, None).map_err(ocl_err(&label))?;
        let program = Program::builder()
            .src(program_source())
            .devices(d)
            .cmplr_opt("-cl-std=CL1.2 -cl-kernel-arg-info")
            .build(&context)
            .map_err(|e| ClError::Build {
                device: label.clone(),
                log: e.to_string(),
            })?;
        Ok(Runtime {
            info,
            queue,
            program,
        })
    }

    /// Builds `src` on this device, as the kernels are built: errors carry
    /// the compiler's log and the device's name.
    pub fn compile(&self, src: &str) -> Result<(), ClError> {
        let label = self.info.label();
        let context = self.queue.context();
        Program::builder()
            .src(src)
            .devices(self.queue.device())
            .cmplr_opt("-cl-std=CL1.2 -cl-kernel-arg-info")
            .build(&context)
            .map(|_| ())
            .map_err(|e| ClError::Build {
                device: label,
                log: e.to_string(),
            })
    }

    pub(crate) fn err(&self) -> impl Fn(ocl::Error) -> ClError + '_ {
        ocl_err_owned(self.info.label())
    }
}

fn ocl_err_owned(device: String) -> impl Fn(ocl::Error) -> ClError {
    move |e| ClError::Ocl {
        device: device.clone(),
        msg: e.to_string(),
    }
}
