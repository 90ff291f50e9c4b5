use pss_cl::{ClError, Runtime};

/// What `--backend` asks for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BackendChoice {
    /// OpenCL when a platform exists, else the CPU reference (with a notice).
    Auto,
    OpenCl,
    Cpu,
}

/// Where the kernels run.
pub enum Backend {
    /// The CPU reference twins (`pss_core::cpu`), on rayon threads.
    Cpu,
    OpenCl(Box<Runtime>),
}

impl Backend {
    /// Opens the backend; the string is a one-line notice for the user when
    /// `auto` fell back to the CPU.
    pub fn open(
        choice: BackendChoice,
        device: Option<&str>,
    ) -> Result<(Backend, Option<String>), ClError> {
        match choice {
            BackendChoice::Cpu => Ok((Backend::Cpu, None)),
            BackendChoice::OpenCl => Ok((Backend::OpenCl(Box::new(Runtime::new(device)?)), None)),
            BackendChoice::Auto => {
                if pss_cl::probe() == 0 {
                    return Ok((
                        Backend::Cpu,
                        Some("no OpenCL platform found (or none would start): using the CPU reference (install pocl-opencl-icd for OpenCL)".into()),
                    ));
                }
                match Runtime::new(device) {
                    Ok(rt) => Ok((Backend::OpenCl(Box::new(rt)), None)),
                    // a device the user named and that is missing stays an error
                    Err(e @ ClError::NoDevice(_)) => Err(e),
                    Err(e) => Ok((
                        Backend::Cpu,
                        Some(format!(
                            "OpenCL did not start ({e}): using the CPU reference"
                        )),
                    )),
                }
            }
        }
    }

    /// `cpu` or `opencl`.
    pub fn kind(&self) -> &'static str {
        match self {
            Backend::Cpu => "cpu",
            Backend::OpenCl(_) => "opencl",
        }
    }

    /// The device name (`CPU reference` for the CPU twins).
    pub fn device(&self) -> String {
        match self {
            Backend::Cpu => "CPU reference (rayon)".into(),
            Backend::OpenCl(rt) => rt.info.label(),
        }
    }
}
