//! Host wrappers of the kernels: `stages::predictor` runs `predictor.cl`'s
//! `predictor`, and so on. Each mirrors the CPU twin in `pss_core::cpu`.

use crate::{ClError, Runtime, LOCAL_SIZE};
use ocl::{flags, Buffer, Kernel};
use pss_core::Params;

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
        let n = pos.len();
        assert!(n <= CHUNK && nrm.len() == n && out_p.len() == n && out_n.len() == n);
        if n == 0 {
            return Ok(());
        }
        let e = self.rt.err();
        self.pos.write(bytemuck::cast_slice(pos)).len(4 * n).enq().map_err(&e)?;
        self.nrm.write(bytemuck::cast_slice(nrm)).len(4 * n).enq().map_err(&e)?;
        kernel.set_arg(6, n as u32).map_err(&e)?;
        let global = n.div_ceil(LOCAL_SIZE) * LOCAL_SIZE;
        // SAFETY: the kernel reads `n` items of pos/nrm and writes `n` of out_p/out_n,
        // all of which hold CHUNK >= n items; items past n return at once.
        unsafe { kernel.cmd().global_work_size(global).local_work_size(LOCAL_SIZE).enq().map_err(&e)? };
        self.out_p.read(bytemuck::cast_slice_mut(out_p)).len(4 * n).enq().map_err(&e)?;
        self.out_n.read(bytemuck::cast_slice_mut(out_n)).len(4 * n).enq().map_err(&e)?;
        let _ = (&self.params, &self.weights);
        Ok(())
    }
}

/// Runs the `layout` kernel: sizeof(Params) and its field offsets as the device sees them.
pub fn layout(rt: &Runtime) -> Result<[i32; 11], ClError> {
    let e = rt.err();
    let out = Buffer::<i32>::builder().queue(rt.queue.clone()).len(11).build().map_err(&e)?;
    let k = Kernel::builder()
        .program(&rt.program)
        .name("layout")
        .queue(rt.queue.clone())
        .global_work_size(1)
        .arg(&out)
        .build()
        .map_err(&e)?;
    // SAFETY: one work item writes 11 ints into an 11-int buffer.
    unsafe { k.enq().map_err(&e)? };
    let mut v = [0i32; 11];
    out.read(&mut v[..]).enq().map_err(&e)?;
    Ok(v)
}
