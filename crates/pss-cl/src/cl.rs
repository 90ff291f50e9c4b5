//! The OpenCL side (feature `opencl`): the platform probe, the devices and
//! the [`Runtime`] (context, queue, program).

use crate::program_source;
use crate::{ClError, DeviceInfo};
use ocl::enums::{DeviceInfo as DI, DeviceInfoResult as DR};
use ocl::{Context, Device, Platform, Program, Queue};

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

fn ocl_err(device: &str) -> impl Fn(ocl::Error) -> ClError + '_ {
    move |e| ClError::ocl(device.to_string(), e)
}

impl ClError {
    /// [`ClError::Ocl`] of `e` on `device`, with its status code.
    pub(crate) fn ocl(device: String, e: ocl::Error) -> ClError {
        ClError::Ocl {
            device,
            status: e.api_status().map(|s| s as i32),
            source: Box::new(e),
        }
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
pub fn devices() -> Vec<DeviceInfo> {
    devices_all().into_iter().map(|(_, _, i)| i).collect()
}

/// [`devices`] with their platform and device handles.
fn devices_all() -> Vec<(Platform, Device, DeviceInfo)> {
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

/// The kernels' program on device `d`, with `extra` compiler options: from
/// the binary cache when it holds this program for this device and driver
/// ([`cached_program`]), else built from source (and cached).
fn build_program(
    context: &Context,
    d: Device,
    label: &str,
    extra: &str,
) -> Result<Program, ClError> {
    let options = format!("-cl-std=CL1.2 -cl-kernel-arg-info{extra}");
    let source = program_source();
    let cache = binary_cache_path(d, &source, &options);
    if let Some(p) = cache
        .as_deref()
        .and_then(|c| cached_program(context, d, c, &options))
    {
        return Ok(p);
    }
    let program = Program::builder()
        .src(source)
        .devices(d)
        .cmplr_opt(options)
        .build(context)
        .map_err(|e| ClError::Build {
            device: label.to_string(),
            log: e.to_string(),
        })?;
    if let Some(c) = cache {
        store_binary(&program, &c);
    }
    Ok(program)
}

/// Where the program built from `source` with `options` for device `d` is
/// cached: `$PSS_KERNEL_CACHE`, else `$XDG_CACHE_HOME/pss/kernels`, else
/// `~/.cache/pss/kernels`, one file per (source, options, device, driver,
/// platform) hash. `None` when `PSS_KERNEL_CACHE` is `off` or no folder
/// is known.
///
/// A driver compiles the source on every start otherwise: PoCL preprocesses
/// it (with its 800 KB `opencl-c.h`) to find its own cache entry, about 25
/// ms of the 110 ms a small `pss extract` takes (BENCHMARKS.md).
fn binary_cache_path(d: Device, source: &str, options: &str) -> Option<std::path::PathBuf> {
    let dir = match std::env::var_os("PSS_KERNEL_CACHE") {
        Some(v) if v == "off" => return None,
        Some(v) if !v.is_empty() => {
            // `~/...` as a shell would have it (a quoted value keeps it)
            let v = std::path::PathBuf::from(v);
            match (v.strip_prefix("~"), std::env::var_os("HOME")) {
                (Ok(rest), Some(home)) => std::path::Path::new(&home).join(rest),
                _ => v,
            }
        }
        _ => std::env::var_os("XDG_CACHE_HOME")
            .filter(|v| !v.is_empty())
            .map(std::path::PathBuf::from)
            .or_else(|| std::env::var_os("HOME").map(|h| std::path::Path::new(&h).join(".cache")))?
            .join("pss")
            .join("kernels"),
    };
    let text = |k: DI| d.info(k).map(|r| r.to_string()).unwrap_or_default();
    let platform = d
        .info(DI::Platform)
        .ok()
        .and_then(|r| match r {
            DR::Platform(p) => Some(Platform::new(p)),
            _ => None,
        })
        .map(|p| {
            format!(
                "{} {}",
                p.name().unwrap_or_default(),
                p.version().unwrap_or_default()
            )
        })
        .unwrap_or_default();
    // PoCL's work-group method shapes the kernels it compiles from the
    // binary: a binary is kept per method too
    let method = std::env::var("POCL_WORK_GROUP_METHOD").unwrap_or_default();
    let mut h = Fnv::new();
    for part in [
        env!("CARGO_PKG_VERSION"),
        source,
        options,
        &method,
        &text(DI::Name),
        &text(DI::Version),
        &text(DI::DriverVersion),
        &platform,
    ] {
        h.write(part.as_bytes());
        h.write(&[0]);
    }
    Some(dir.join(format!("{:016x}.bin", h.0)))
}

/// FNV-1a, 64 bits: a hash that stays the same across Rust releases (the
/// cache's file names).
struct Fnv(u64);

impl Fnv {
    fn new() -> Fnv {
        Fnv(0xcbf2_9ce4_8422_2325)
    }

    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.0 = (self.0 ^ b as u64).wrapping_mul(0x0000_0100_0000_01b3);
        }
    }
}

/// The program from the cached binary at `path`; `None` (and the entry
/// removed) when it is missing, unreadable or refused by the driver.
fn cached_program(
    context: &Context,
    d: Device,
    path: &std::path::Path,
    options: &str,
) -> Option<Program> {
    let Some(bin) = read_entry(path) else {
        // missing, or damaged (cut short, overwritten): a driver handed a
        // damaged binary may abort (PoCL asserts in its deserializer)
        if path.exists() {
            let _ = std::fs::remove_file(path);
        }
        return None;
    };
    let built = Program::builder()
        .binaries(&[&bin])
        .devices(d)
        .cmplr_opt(options)
        .build(context);
    match built {
        Ok(p) => Some(p),
        Err(_) => {
            let _ = std::fs::remove_file(path);
            None
        }
    }
}

/// An entry's first bytes; then the payload's length (u64) and FNV-1a hash
/// (u64), little-endian, then the payload (the driver's binary).
const ENTRY_MAGIC: &[u8; 8] = b"PSSKBIN1";

/// Largest entry read (a driver's binary of these kernels is about 1 MB).
const MAX_ENTRY: u64 = 256 << 20;

/// A cache entry of `bin`: [`ENTRY_MAGIC`], its length and hash, `bin`.
fn entry_bytes(bin: &[u8]) -> Vec<u8> {
    let mut h = Fnv::new();
    h.write(bin);
    let mut out = Vec::with_capacity(bin.len() + 24);
    out.extend_from_slice(ENTRY_MAGIC);
    out.extend_from_slice(&(bin.len() as u64).to_le_bytes());
    out.extend_from_slice(&h.0.to_le_bytes());
    out.extend_from_slice(bin);
    out
}

/// The payload of the entry at `path` when it is a regular file of at most
/// [`MAX_ENTRY`] bytes whose magic, length and hash hold; else `None`
/// (a FIFO or a device in its place is not opened).
fn read_entry(path: &std::path::Path) -> Option<Vec<u8>> {
    let meta = std::fs::metadata(path).ok()?;
    if !meta.is_file() || meta.len() > MAX_ENTRY || meta.len() < 24 {
        return None;
    }
    let bytes = std::fs::read(path).ok()?;
    let (head, bin) = bytes.split_at_checked(24)?;
    let len = u64::from_le_bytes(head[8..16].try_into().ok()?);
    let hash = u64::from_le_bytes(head[16..24].try_into().ok()?);
    let mut h = Fnv::new();
    h.write(bin);
    (&head[..8] == ENTRY_MAGIC && len == bin.len() as u64 && hash == h.0).then(|| bin.to_vec())
}

/// Writes the program's binary for its one device to `path` (a temporary
/// file renamed into place, so a reader never sees half of one); a cache
/// that cannot be written is skipped.
fn store_binary(program: &Program, path: &std::path::Path) {
    use ocl::enums::{ProgramInfo, ProgramInfoResult};
    let Ok(ProgramInfoResult::Binaries(bins)) = program.info(ProgramInfo::Binaries) else {
        return;
    };
    let Some(bin) = bins.into_iter().next().filter(|b| !b.is_empty()) else {
        return;
    };
    let Some(dir) = path.parent() else { return };
    if std::fs::create_dir_all(dir).is_err() {
        return;
    }
    // one name per process and call: runtimes built at once (tests build
    // one per thread) never write the same temporary file
    static CALL: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
    let tmp = dir.join(format!(
        ".{}.tmp-{}-{}",
        path.file_name()
            .map(|n| n.to_string_lossy())
            .unwrap_or_default(),
        std::process::id(),
        CALL.fetch_add(1, std::sync::atomic::Ordering::Relaxed)
    ));
    if std::fs::write(&tmp, entry_bytes(&bin)).is_ok() && std::fs::rename(&tmp, path).is_ok() {
        prune_cache(dir);
        return;
    }
    let _ = std::fs::remove_file(&tmp);
}

/// Entries the kernel cache keeps: each pss version or driver makes new
/// ones; the least recently written beyond these are removed.
const CACHE_ENTRIES: usize = 16;

/// Removes the oldest `.bin` entries of the cache beyond [`CACHE_ENTRIES`].
fn prune_cache(dir: &std::path::Path) {
    let Ok(read) = std::fs::read_dir(dir) else {
        return;
    };
    let mut bins: Vec<(std::time::SystemTime, std::path::PathBuf)> = read
        .filter_map(|e| e.ok())
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|x| x == "bin"))
        .filter_map(|p| Some((std::fs::metadata(&p).ok()?.modified().ok()?, p)))
        .collect();
    if bins.len() <= CACHE_ENTRIES {
        return;
    }
    bins.sort();
    for (_, p) in &bins[..bins.len() - CACHE_ENTRIES] {
        let _ = std::fs::remove_file(p);
    }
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
        let all = devices_all();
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
        let all = devices_all();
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
        let program = build_program(&context, d, &label, "")?;
        Ok(Runtime {
            info,
            queue,
            program,
        })
    }

    /// The same device with the kernels built portably (`-D PSS_PORTABLE`:
    /// no target-specific builtins, the code a GPU runs), for tests that
    /// check both builds give the same bits.
    pub fn portable(&self) -> Result<Runtime, ClError> {
        let label = self.info.label();
        let context = self.queue.context();
        let d = self.queue.device();
        let queue = Queue::new(&context, d, None).map_err(ocl_err(&label))?;
        let program = build_program(&context, d, &label, " -D PSS_PORTABLE")?;
        Ok(Runtime {
            info: self.info.clone(),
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
    move |e| ClError::ocl(device.clone(), e)
}
