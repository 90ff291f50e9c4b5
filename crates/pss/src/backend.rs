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
                    // a device the user named needs OpenCL: not silently the CPU
                    if device.is_some() {
                        return Err(if pss_cl::ENABLED {
                            ClError::NoPlatform
                        } else {
                            ClError::Disabled
                        });
                    }
                    let why = if pss_cl::ENABLED {
                        "no OpenCL platform found (or none would start): using the CPU reference (install pocl-opencl-icd for OpenCL)"
                    } else {
                        "this pss was built without OpenCL: using the CPU reference"
                    };
                    return Ok((Backend::Cpu, Some(why.into())));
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

/// Float4 items as the per-item kernels take and give them.
pub type Items<'a> = &'a [[f32; 4]];
/// Float4 outputs of the per-item kernels.
pub type ItemsMut<'a> = &'a mut [[f32; 4]];

/// A per-item kernel made ready on one backend (its shared inputs uploaded
/// once): two float4 inputs per item, two float4 outputs; the predictor,
/// corrector, refinement and projection on OpenCL (`pss_cl::stages`) or
/// their CPU twins (`pss_core::cpu`). Any closure of that shape is one;
/// [`run_items`] drives it in chunks with progress.
pub trait ItemKernel {
    /// Runs items `in0.len()` (at most `pss_cl::stages::CHUNK`) items.
    fn run(&self, in0: Items, in1: Items, out0: ItemsMut, out1: ItemsMut) -> Result<(), ClError>;
}

impl<F> ItemKernel for F
where
    F: Fn(Items, Items, ItemsMut, ItemsMut) -> Result<(), ClError>,
{
    fn run(&self, in0: Items, in1: Items, out0: ItemsMut, out1: ItemsMut) -> Result<(), ClError> {
        self(in0, in1, out0, out1)
    }
}

/// Runs `kernel` over all items in chunks of `pss_cl::stages::CHUNK`,
/// reporting `label` after each; returns both outputs.
pub fn run_items(
    kernel: &dyn ItemKernel,
    label: &str,
    in0: Items,
    in1: Items,
    progress: &dyn Fn(&str, usize, usize),
) -> Result<pss_core::Float4Pair, ClError> {
    let n = in0.len();
    assert_eq!(in1.len(), n);
    let (mut out0, mut out1) = (vec![[0f32; 4]; n], vec![[0f32; 4]; n]);
    let mut done = 0;
    while done < n {
        let end = (done + pss_cl::stages::CHUNK).min(n);
        let r = done..end;
        kernel.run(
            &in0[r.clone()],
            &in1[r.clone()],
            &mut out0[r.clone()],
            &mut out1[r],
        )?;
        done = end;
        progress(label, done, n);
    }
    Ok((out0, out1))
}

/// A per-pixel kernel made ready on one backend for one view: pixels
/// `first..first + image.len()` of it (the cloud's `render`, the volume's
/// `raycast`, or their twins). Any closure of that shape is one;
/// [`run_pixels`] drives it.
pub trait PixelKernel {
    fn run(
        &self,
        first: u32,
        image: &mut [u32],
        hit_p: ItemsMut,
        hit_n: ItemsMut,
    ) -> Result<(), ClError>;
}

impl<F> PixelKernel for F
where
    F: Fn(u32, &mut [u32], ItemsMut, ItemsMut) -> Result<(), ClError>,
{
    fn run(
        &self,
        first: u32,
        image: &mut [u32],
        hit_p: ItemsMut,
        hit_n: ItemsMut,
    ) -> Result<(), ClError> {
        self(first, image, hit_p, hit_n)
    }
}

/// A frame's pixels (RGBA), hits and hit normals, as the per-pixel kernels write them.
pub type Pixels = (Vec<u32>, Vec<[f32; 4]>, Vec<[f32; 4]>);

/// Runs `kernel` over the `total` pixels of a frame in chunks of
/// `pss_cl::stages::CHUNK`, reporting `label` after each.
pub fn run_pixels(
    kernel: &dyn PixelKernel,
    label: &str,
    total: usize,
    progress: &dyn Fn(&str, usize, usize),
) -> Result<Pixels, ClError> {
    let mut rgba = vec![0u32; total];
    let mut hit_p = vec![[0f32; 4]; total];
    let mut hit_n = vec![[0f32; 4]; total];
    let mut done = 0;
    while done < total {
        let end = (done + pss_cl::stages::CHUNK).min(total);
        let r = done..end;
        kernel.run(
            done as u32,
            &mut rgba[r.clone()],
            &mut hit_p[r.clone()],
            &mut hit_n[r],
        )?;
        done = end;
        progress(label, done, total);
    }
    Ok((rgba, hit_p, hit_n))
}

/// Built without the `opencl` feature (`cargo test -p pss
/// --no-default-features`): `auto` runs on the CPU reference, `opencl` is
/// refused, and an extraction runs through.
#[cfg(all(test, not(feature = "opencl")))]
mod without_opencl {
    use super::*;
    use pss_core::synth::{Shape, Spec};

    #[test]
    fn auto_runs_on_the_cpu_and_opencl_is_refused() {
        let (b, notice) = Backend::open(BackendChoice::Auto, None).unwrap();
        assert_eq!(b.kind(), "cpu");
        assert!(notice.is_some_and(|n| n.contains("built without OpenCL")));
        assert!(matches!(
            Backend::open(BackendChoice::OpenCl, None),
            Err(ClError::Disabled)
        ));
        assert!(matches!(
            Backend::open(BackendChoice::Auto, Some("pthread")),
            Err(ClError::Disabled)
        ));
        let vol = Spec::cube(Shape::Sphere, 24).sample();
        let x =
            crate::extract(&vol, &crate::ExtractOptions::iso(127.5), &b, &|_, _, _| {}).unwrap();
        assert!(x.points.len() > 500, "{} points", x.points.len());
    }
}
