//! Host wrappers of the kernels: `stages::predictor` runs `predictor.cl`'s
//! `predictor`, and so on. Each mirrors the CPU twin in `pss_core::cpu`.

use crate::{ClError, Runtime, LOCAL_SIZE};
use ocl::{flags, Buffer, Kernel};
use pss_core::{CloudParams, Params};

/// Items per kernel launch: bounds the device buffers for the points and
/// lets the caller report progress between launches.
pub const CHUNK: usize = 1 << 16;

/// A weight volume uploaded to one device, with the kernels that read it.
pub struct VolumeStages<'r> {
    rt: &'r Runtime,
    params: Buffer<u32>,
    weights: Buffer<f32>,
    pos: Buffer<f32>,
    nrm: Buffer<f32>,
    out_p: Buffer<f32>,
    out_n: Buffer<f32>,
    predictor: Kernel,
    corrector: Kernel,
}

impl<'r> VolumeStages<'r> {
    /// Uploads the weights and the parameters once for both stages.
    pub fn new(rt: &'r Runtime, params: &Params, weights: &[f32]) -> Result<Self, ClError> {
        let e = rt.err();
        let q = rt.queue.clone();
        let words: &[u32] = bytemuck::cast_slice(std::slice::from_ref(params));
        let params = Buffer::<u32>::builder()
            .queue(q.clone())
            .flags(flags::MEM_READ_ONLY)
            .len(words.len())
            .copy_host_slice(words)
            .build()
            .map_err(&e)?;
        let weights = Buffer::<f32>::builder()
            .queue(q.clone())
            .flags(flags::MEM_READ_ONLY)
            .len(weights.len().max(1))
            .copy_host_slice(if weights.is_empty() { &[0.0] } else { weights })
            .build()
            .map_err(&e)?;
        let points = |fl| Buffer::<f32>::builder().queue(q.clone()).flags(fl).len(4 * CHUNK).build();
        let pos = points(flags::MEM_READ_ONLY).map_err(&e)?;
        let nrm = points(flags::MEM_READ_ONLY).map_err(&e)?;
        let out_p = points(flags::MEM_WRITE_ONLY).map_err(&e)?;
        let out_n = points(flags::MEM_WRITE_ONLY).map_err(&e)?;
        let kernel = |name: &str| {
            Kernel::builder()
                .program(&rt.program)
                .name(name)
                .queue(q.clone())
                .global_work_size(CHUNK)
                .local_work_size(LOCAL_SIZE)
                .arg(&weights)
                .arg(&params)
                .arg(&pos)
                .arg(&nrm)
                .arg(&out_p)
                .arg(&out_n)
                .arg(0u32)
                .build()
        };
        let predictor = kernel("predictor").map_err(&e)?;
        let corrector = kernel("corrector").map_err(&e)?;
        Ok(VolumeStages { rt, params, weights, pos, nrm, out_p, out_n, predictor, corrector })
    }

    /// Runs the `predictor` kernel on at most [`CHUNK`] items.
    pub fn predictor(
        &self,
        pos: &[[f32; 4]],
        nrm: &[[f32; 4]],
        out_p: &mut [[f32; 4]],
        out_n: &mut [[f32; 4]],
    ) -> Result<(), ClError> {
        self.run(&self.predictor, pos, nrm, out_p, out_n)
    }

    /// Runs the `corrector` kernel on at most [`CHUNK`] items.
    pub fn corrector(
        &self,
        pos: &[[f32; 4]],
        nrm: &[[f32; 4]],
        out_p: &mut [[f32; 4]],
        out_n: &mut [[f32; 4]],
    ) -> Result<(), ClError> {
        self.run(&self.corrector, pos, nrm, out_p, out_n)
    }

    fn run(
        &self,
        kernel: &Kernel,
        pos: &[[f32; 4]],
        nrm: &[[f32; 4]],
        out_p: &mut [[f32; 4]],
        out_n: &mut [[f32; 4]],
    ) -> Result<(), ClError> {
        let _ = (&self.params, &self.weights);
        run_chunk(self.rt, kernel, 6, (&self.pos, &self.nrm, &self.out_p, &self.out_n), pos, nrm, out_p, out_n)
    }
}

/// A cloud's uniform grid uploaded to one device, with the kernels that read it.
pub struct CloudStages<'r> {
    rt: &'r Runtime,
    _params: Buffer<u32>,
    _pts: Buffer<f32>,
    _start: Buffer<u32>,
    pos: Buffer<f32>,
    hint: Buffer<f32>,
    out_p: Buffer<f32>,
    out_n: Buffer<f32>,
    project: Kernel,
}

impl<'r> CloudStages<'r> {
    /// Uploads the sorted points (float4) and the cell offsets once.
    pub fn new(rt: &'r Runtime, params: &CloudParams, pts: &[[f32; 4]], start: &[u32]) -> Result<Self, ClError> {
        let e = rt.err();
        let q = rt.queue.clone();
        let words: &[u32] = bytemuck::cast_slice(std::slice::from_ref(params));
        let ro = flags::MEM_READ_ONLY;
        let params = Buffer::<u32>::builder().queue(q.clone()).flags(ro).len(words.len()).copy_host_slice(words).build().map_err(&e)?;
        let flat: &[f32] = bytemuck::cast_slice(pts);
        let pts_buf = Buffer::<f32>::builder()
            .queue(q.clone())
            .flags(ro)
            .len(flat.len().max(4))
            .copy_host_slice(if flat.is_empty() { &[0.0; 4] } else { flat })
            .build()
            .map_err(&e)?;
        let start_buf = Buffer::<u32>::builder().queue(q.clone()).flags(ro).len(start.len()).copy_host_slice(start).build().map_err(&e)?;
        let points = |fl| Buffer::<f32>::builder().queue(q.clone()).flags(fl).len(4 * CHUNK).build();
        let pos = points(ro).map_err(&e)?;
        let hint = points(ro).map_err(&e)?;
        let out_p = points(flags::MEM_WRITE_ONLY).map_err(&e)?;
        let out_n = points(flags::MEM_WRITE_ONLY).map_err(&e)?;
        let project = Kernel::builder()
            .program(&rt.program)
            .name("project")
            .queue(q.clone())
            .global_work_size(CHUNK)
            .local_work_size(LOCAL_SIZE)
            .arg(&pts_buf)
            .arg(&start_buf)
            .arg(&params)
            .arg(&pos)
            .arg(&hint)
            .arg(&out_p)
            .arg(&out_n)
            .arg(0u32)
            .build()
            .map_err(&e)?;
        Ok(CloudStages { rt, _params: params, _pts: pts_buf, _start: start_buf, pos, hint, out_p, out_n, project })
    }

    /// Runs the `project` kernel on at most [`CHUNK`] items.
    pub fn project(&self, pos: &[[f32; 4]], hint: &[[f32; 4]], out_p: &mut [[f32; 4]], out_n: &mut [[f32; 4]]) -> Result<(), ClError> {
        run_chunk(self.rt, &self.project, 7, (&self.pos, &self.hint, &self.out_p, &self.out_n), pos, hint, out_p, out_n)
    }
}

/// Writes two float4 inputs, runs `kernel` on `n` items (its count argument
/// at `count_arg`), reads two float4 outputs.
#[allow(clippy::too_many_arguments)]
fn run_chunk(
    rt: &Runtime,
    kernel: &Kernel,
    count_arg: u32,
    (b_in0, b_in1, b_out0, b_out1): (&Buffer<f32>, &Buffer<f32>, &Buffer<f32>, &Buffer<f32>),
    in0: &[[f32; 4]],
    in1: &[[f32; 4]],
    out0: &mut [[f32; 4]],
    out1: &mut [[f32; 4]],
) -> Result<(), ClError> {
    let n = in0.len();
    assert!(n <= CHUNK && in1.len() == n && out0.len() == n && out1.len() == n);
    if n == 0 {
        return Ok(());
    }
    let e = rt.err();
    b_in0.write(bytemuck::cast_slice(in0)).len(4 * n).enq().map_err(&e)?;
    b_in1.write(bytemuck::cast_slice(in1)).len(4 * n).enq().map_err(&e)?;
    kernel.set_arg(count_arg, n as u32).map_err(&e)?;
    let global = n.div_ceil(LOCAL_SIZE) * LOCAL_SIZE;
    // SAFETY: the kernel reads `n` items of the inputs and writes `n` of the
    // outputs, all of which hold CHUNK >= n items; items past n return at once.
    unsafe { kernel.cmd().global_work_size(global).local_work_size(LOCAL_SIZE).enq().map_err(&e)? };
    b_out0.read(bytemuck::cast_slice_mut(out0)).len(4 * n).enq().map_err(&e)?;
    b_out1.read(bytemuck::cast_slice_mut(out1)).len(4 * n).enq().map_err(&e)?;
    Ok(())
}

/// Runs a layout kernel (`layout` or `layout_cloud`): sizeof and field
/// offsets of a shared struct as the device sees them.
pub fn layout<const N: usize>(rt: &Runtime, kernel: &str) -> Result<[i32; N], ClError> {
    let e = rt.err();
    let out = Buffer::<i32>::builder().queue(rt.queue.clone()).len(N).build().map_err(&e)?;
    let k = Kernel::builder().program(&rt.program).name(kernel).queue(rt.queue.clone()).global_work_size(1).arg(&out).build().map_err(&e)?;
    // SAFETY: one work item writes N ints into an N-int buffer.
    unsafe { k.enq().map_err(&e)? };
    let mut v = [0i32; N];
    out.read(&mut v[..]).enq().map_err(&e)?;
    Ok(v)
}
