use pss_cl::stages::{CloudStages, RefineStage, VolumeStages};
use pss_cl::{ClError, Runtime};
use pss_core::candidates::Candidates;
use pss_core::cpu::{self, refine::Edge};
use pss_core::{CloudParams, Params};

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

    /// The most a brick's buffers may take on the device: half its global
    /// memory, within its largest allocation (`None` on the CPU).
    pub fn brick_memory(&self) -> Option<u64> {
        match self {
            Backend::Cpu => None,
            Backend::OpenCl(rt) => Some((rt.info.global_mem / 2).min(rt.info.max_alloc)),
        }
    }

    /// The backend's per-item kernels.
    pub fn items(&self) -> &dyn ItemKernels {
        match self {
            Backend::Cpu => &CpuTwins,
            Backend::OpenCl(rt) => rt.as_ref(),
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

/// A boxed [`ItemKernel`] borrowing its inputs.
pub type BoxedItems<'a> = Box<dyn ItemKernel + 'a>;

/// The per-item kernels of a backend, each made ready on its shared inputs
/// (on OpenCL uploaded once, for every chunk [`run_items`] gives it): the
/// CPU twins (`pss_core::cpu`) and the OpenCL stages (`pss_cl::stages`)
/// implement it, and [`Backend::items`] is the one place that picks. Item
/// positions and outputs as each kernel's twin documents them.
pub trait ItemKernels {
    /// The predictor and corrector on a volume's (or brick's) candidates;
    /// both share one upload.
    fn volume<'a>(
        &'a self,
        params: &'a Params,
        cands: &'a Candidates,
    ) -> Result<(BoxedItems<'a>, BoxedItems<'a>), ClError>;

    /// The refinement (section 4b, with the step fit of `edge`) on a slab's
    /// values.
    fn refine<'a>(
        &'a self,
        params: &'a Params,
        values: &'a [f32],
        iso: f32,
        inv_scale: f32,
        edge: Edge,
    ) -> Result<BoxedItems<'a>, ClError>;

    /// The projection onto a cloud's PSS (its grid's lanes and cell starts).
    fn project<'a>(
        &'a self,
        params: &'a CloudParams,
        lanes: &'a [f32],
        start: &'a [u32],
    ) -> Result<BoxedItems<'a>, ClError>;
}

/// The CPU twins as [`ItemKernels`].
pub struct CpuTwins;

impl ItemKernels for CpuTwins {
    fn volume<'a>(
        &'a self,
        params: &'a Params,
        cands: &'a Candidates,
    ) -> Result<(BoxedItems<'a>, BoxedItems<'a>), ClError> {
        let predictor = move |a: Items, b: Items, c: ItemsMut, d: ItemsMut| {
            cpu::predictor(cands, params, a, b, c, d);
            Ok(())
        };
        let corrector = move |a: Items, b: Items, c: ItemsMut, d: ItemsMut| {
            cpu::corrector(cands, params, a, b, c, d);
            Ok(())
        };
        Ok((Box::new(predictor), Box::new(corrector)))
    }

    fn refine<'a>(
        &'a self,
        params: &'a Params,
        values: &'a [f32],
        iso: f32,
        inv_scale: f32,
        edge: Edge,
    ) -> Result<BoxedItems<'a>, ClError> {
        Ok(Box::new(
            move |a: Items, b: Items, c: ItemsMut, d: ItemsMut| {
                cpu::refine(values, params, iso, inv_scale, edge, a, b, c, d);
                Ok(())
            },
        ))
    }

    fn project<'a>(
        &'a self,
        params: &'a CloudParams,
        lanes: &'a [f32],
        start: &'a [u32],
    ) -> Result<BoxedItems<'a>, ClError> {
        Ok(Box::new(
            move |a: Items, b: Items, c: ItemsMut, d: ItemsMut| {
                cpu::project(lanes, start, params, a, b, c, d);
                Ok(())
            },
        ))
    }
}

/// The OpenCL stages as [`ItemKernels`].
impl ItemKernels for Runtime {
    fn volume<'a>(
        &'a self,
        params: &'a Params,
        cands: &'a Candidates,
    ) -> Result<(BoxedItems<'a>, BoxedItems<'a>), ClError> {
        let s = std::rc::Rc::new(VolumeStages::new(self, params, cands)?);
        let t = s.clone();
        let predictor = move |a: Items, b: Items, c: ItemsMut, d: ItemsMut| s.predictor(a, b, c, d);
        let corrector = move |a: Items, b: Items, c: ItemsMut, d: ItemsMut| t.corrector(a, b, c, d);
        Ok((Box::new(predictor), Box::new(corrector)))
    }

    fn refine<'a>(
        &'a self,
        params: &'a Params,
        values: &'a [f32],
        iso: f32,
        inv_scale: f32,
        edge: Edge,
    ) -> Result<BoxedItems<'a>, ClError> {
        let s = RefineStage::new(self, params, values, iso, inv_scale, edge)?;
        Ok(Box::new(
            move |a: Items, b: Items, c: ItemsMut, d: ItemsMut| s.refine(a, b, c, d),
        ))
    }

    fn project<'a>(
        &'a self,
        params: &'a CloudParams,
        lanes: &'a [f32],
        start: &'a [u32],
    ) -> Result<BoxedItems<'a>, ClError> {
        let s = CloudStages::new(self, params, lanes, start)?;
        Ok(Box::new(
            move |a: Items, b: Items, c: ItemsMut, d: ItemsMut| s.project(a, b, c, d),
        ))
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
