//! Host wrappers of the kernels: `stages::predictor` runs `predictor.cl`'s
//! `predictor`, and so on. Each mirrors the CPU twin in `pss_core::cpu`.

use crate::{ClError, Runtime, LOCAL_SIZE};
use ocl::{flags, Buffer, Kernel};
use pss_core::candidates::Candidates;
use pss_core::{CloudParams, Params, RenderParams};

/// Items per kernel launch: bounds the device buffers for the points and
/// lets the caller report progress between launches.
pub const CHUNK: usize = 1 << 16;

/// Builds kernel `$name` of the runtime's program with `$global` work items
/// (work groups of [`LOCAL_SIZE`]) and its arguments named as in the
/// kernel's source, in order (`name = value`). The names are checked against
/// the device's ([`check_arg_names`]), so a host list out of step with the
/// source fails here, naming both, instead of running with arguments in the
/// wrong places; later calls set arguments by name (`set_arg("count", n)`).
macro_rules! kernel {
    ($rt:expr, $name:expr, $global:expr, [$($arg:ident = $val:expr),* $(,)?]) => {{
        let rt: &Runtime = $rt;
        let mut b = Kernel::builder();
        b.program(&rt.program)
            .name($name)
            .queue(rt.queue.clone())
            .global_work_size($global)
            .local_work_size(LOCAL_SIZE);
        $( b.arg_named(stringify!($arg), $val); )*
        match b.build() {
            Ok(k) => check_arg_names(rt, &k, $name, &[$(stringify!($arg)),*]).map(|()| k),
            Err(err) => Err((rt.err())(err)),
        }
    }};
}

/// Refuses a kernel whose source names its arguments other than `host`
/// does, in number or order (clGetKernelArgInfo: the program is built with
/// `-cl-kernel-arg-info`).
pub fn check_arg_names(
    rt: &Runtime,
    k: &Kernel,
    kernel: &str,
    host: &[&str],
) -> Result<(), ClError> {
    use ocl::enums::{KernelArgInfo, KernelArgInfoResult};
    let e = rt.err();
    let n = k.num_args().map_err(&e)?;
    let mut device = Vec::with_capacity(n as usize);
    for i in 0..n {
        match k.arg_info(i, KernelArgInfo::Name).map_err(&e)? {
            KernelArgInfoResult::Name(s) => device.push(s.trim_end_matches('\0').to_string()),
            other => {
                return Err(ClError::KernelArgs {
                    device: rt.info.label(),
                    kernel: kernel.to_string(),
                    problem: format!("argument {i} has no name ({other:?})"),
                })
            }
        }
    }
    if device.iter().map(String::as_str).ne(host.iter().copied()) {
        return Err(ClError::KernelArgs {
            device: rt.info.label(),
            kernel: kernel.to_string(),
            problem: format!(
                "the host passes ({}) but the source declares ({})",
                host.join(", "),
                device.join(", ")
            ),
        });
    }
    Ok(())
}

/// A read-only device copy of `data` (at least one element, so that empty
/// inputs still make a valid buffer).
fn upload<T: ocl::OclPrm + Default>(q: &ocl::Queue, data: &[T]) -> ocl::Result<Buffer<T>> {
    let one = [T::default()];
    let d = if data.is_empty() { &one[..] } else { data };
    Buffer::<T>::builder()
        .queue(q.clone())
        .flags(flags::MEM_READ_ONLY)
        .len(d.len())
        .copy_host_slice(d)
        .build()
}

/// Overwrites a parameter buffer made by [`upload_params`].
fn write_params<T: bytemuck::Pod>(rt: &Runtime, buf: &Buffer<u32>, p: &T) -> Result<(), ClError> {
    let e = rt.err();
    buf.write(bytemuck::cast_slice::<T, u32>(std::slice::from_ref(p)))
        .enq()
        .map_err(&e)?;
    Ok(())
}

/// A read-only device copy of a `#[repr(C)]` parameter struct, as words.
fn upload_params<T: bytemuck::Pod>(q: &ocl::Queue, p: &T) -> ocl::Result<Buffer<u32>> {
    upload(q, bytemuck::cast_slice::<T, u32>(std::slice::from_ref(p)))
}

/// The compacted candidates on one device: the `soa` and `cells` buffers and
/// the kernels' `int4 grid` argument.
struct CandBuffers {
    soa: Buffer<f32>,
    cells: Buffer<u32>,
    grid: ocl::prm::Int4,
}

fn upload_candidates(q: &ocl::Queue, c: &Candidates) -> ocl::Result<CandBuffers> {
    // the arrays the kernels index hold what `grid` and the cells say
    let cells = (c.dims[0] * c.dims[1] * c.dims[2]) as usize;
    assert_eq!(c.cells.len(), pss_core::candidates::CELL_WORDS * cells + 1);
    assert_eq!(c.soa.len(), 4 * c.stride);
    assert!(c.cells.last().copied().unwrap_or(0) as usize <= c.stride);
    let [a, b, z, w] = c.grid();
    Ok(CandBuffers {
        soa: upload(q, &c.soa)?,
        cells: upload(q, &c.cells)?,
        grid: ocl::prm::Int4::new(a, b, z, w),
    })
}

/// The compacted candidates of a volume (or brick) uploaded to one device,
/// with the kernels that read them.
pub struct VolumeStages<'r> {
    rt: &'r Runtime,
    params: Buffer<u32>,
    cands: CandBuffers,
    io: ItemBuffers,
    predictor: Kernel,
    corrector: Kernel,
}

impl<'r> VolumeStages<'r> {
    /// Uploads the candidates and the parameters once for both stages.
    pub fn new(rt: &'r Runtime, params: &Params, cands: &Candidates) -> Result<Self, ClError> {
        let e = rt.err();
        let q = rt.queue.clone();
        let params = upload_params(&q, params).map_err(&e)?;
        let cands = upload_candidates(&q, cands).map_err(&e)?;
        let io = ItemBuffers::new(&q).map_err(&e)?;
        // predictor.cl and corrector.cl take the same arguments
        let kernel = |name: &'static str| {
            kernel!(
                rt,
                name,
                CHUNK,
                [
                    soa = &cands.soa,
                    cells = &cands.cells,
                    grid = cands.grid,
                    P = &params,
                    pos = &io.in0,
                    nrm = &io.in1,
                    out_p = &io.out0,
                    out_n = &io.out1,
                    count = 0u32,
                ]
            )
        };
        let predictor = kernel("predictor")?;
        let corrector = kernel("corrector")?;
        Ok(VolumeStages {
            rt,
            params,
            cands,
            io,
            predictor,
            corrector,
        })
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
        let _ = (&self.params, &self.cands.soa, &self.cands.cells);
        run_chunk(self.rt, kernel, &self.io, pos, nrm, out_p, out_n)
    }
}

/// A slab of volume values with [`pss_core::grid::LANES`] zeros after it:
/// the refinement reads a row's voxels 8 at a time and masks the lanes past
/// its end, which on the last row lie past the slab.
fn upload_padded(q: &ocl::Queue, v: &[f32]) -> ocl::Result<Buffer<f32>> {
    let pad = [0f32; pss_core::grid::LANES];
    let buf = Buffer::<f32>::builder()
        .queue(q.clone())
        .flags(flags::MEM_READ_ONLY)
        .len(v.len() + pad.len())
        .build()?;
    if !v.is_empty() {
        buf.write(v).enq()?;
    }
    buf.write(&pad[..]).offset(v.len()).enq()?;
    Ok(buf)
}

/// Refuses values that are not the slab `params.dims` describes (`nx ny
/// nz` voxels from slice `dims.w`): the kernels index them by those dims
/// and would read past the buffer.
fn check_values(stage: &str, params: &Params, values: &[f32]) {
    let voxels: usize = params.dims[..3]
        .iter()
        .map(|&d| d.max(0) as usize)
        .product();
    assert_eq!(
        values.len(),
        voxels,
        "{stage}: {} values for params.dims {:?} ({voxels} voxels)",
        values.len(),
        params.dims
    );
}

/// A volume's values uploaded to one device, with the `refine` kernel
/// (`refine.cl`) that fits them around each point.
pub struct RefineStage<'r> {
    rt: &'r Runtime,
    _params: Buffer<u32>,
    _values: Buffer<f32>,
    io: ItemBuffers,
    kernel: Kernel,
}

impl<'r> RefineStage<'r> {
    /// Uploads the values (the slab `params.dims` describes, padded like the
    /// weights) and the parameters once.
    pub fn new(
        rt: &'r Runtime,
        params: &Params,
        values: &[f32],
        iso: f32,
        inv_scale: f32,
        edge: pss_core::cpu::refine::Edge,
    ) -> Result<Self, ClError> {
        check_values("RefineStage", params, values);
        let e = rt.err();
        let q = rt.queue.clone();
        let params = upload_params(&q, params).map_err(&e)?;
        let values = upload_padded(&q, values).map_err(&e)?;
        let io = ItemBuffers::new(&q).map_err(&e)?;
        let kernel = kernel!(
            rt,
            "refine",
            CHUNK,
            [
                v = &values,
                P = &params,
                pos = &io.in0,
                nrm = &io.in1,
                out_p = &io.out0,
                out_n = &io.out1,
                count = 0u32,
                iso = iso,
                inv_scale = inv_scale,
                edge_ht = edge.ht,
                edge_wmax = edge.wmax,
            ]
        )?;
        Ok(RefineStage {
            rt,
            _params: params,
            _values: values,
            io,
            kernel,
        })
    }

    /// Runs the `refine` kernel on at most [`CHUNK`] items.
    pub fn refine(
        &self,
        pos: &[[f32; 4]],
        nrm: &[[f32; 4]],
        out_p: &mut [[f32; 4]],
        out_n: &mut [[f32; 4]],
    ) -> Result<(), ClError> {
        run_chunk(self.rt, &self.kernel, &self.io, pos, nrm, out_p, out_n)
    }
}

/// A cloud's uniform grid uploaded to one device, with the kernels that read it.
pub struct CloudStages<'r> {
    rt: &'r Runtime,
    _params: Buffer<u32>,
    _soa: Buffer<f32>,
    _start: Buffer<u32>,
    io: ItemBuffers,
    project: Kernel,
}

impl<'r> CloudStages<'r> {
    /// Uploads the sorted points (as [`pss_core::grid::Grid::lanes`]) and the cell offsets once.
    pub fn new(
        rt: &'r Runtime,
        params: &CloudParams,
        soa: &[f32],
        start: &[u32],
    ) -> Result<Self, ClError> {
        // the arrays the kernel indexes hold what the params say
        let cells = (params.dims[0] * params.dims[1] * params.dims[2]) as usize;
        let stride = params.dims[3] as usize;
        assert_eq!(start.len(), cells + 1);
        assert!(soa.len() >= 3 * stride && start[cells] as usize <= stride);
        let e = rt.err();
        let q = rt.queue.clone();
        let params = upload_params(&q, params).map_err(&e)?;
        let soa_buf = upload(&q, soa).map_err(&e)?;
        let start_buf = upload(&q, start).map_err(&e)?;
        let io = ItemBuffers::new(&q).map_err(&e)?;
        let project = kernel!(
            rt,
            "project",
            CHUNK,
            [
                soa = &soa_buf,
                start = &start_buf,
                G = &params,
                pos = &io.in0,
                hint = &io.in1,
                out_p = &io.out0,
                out_n = &io.out1,
                count = 0u32,
            ]
        )?;
        Ok(CloudStages {
            rt,
            _params: params,
            _soa: soa_buf,
            _start: start_buf,
            io,
            project,
        })
    }

    /// Runs the `project` kernel on at most [`CHUNK`] items.
    pub fn project(
        &self,
        pos: &[[f32; 4]],
        hint: &[[f32; 4]],
        out_p: &mut [[f32; 4]],
        out_n: &mut [[f32; 4]],
    ) -> Result<(), ClError> {
        run_chunk(self.rt, &self.project, &self.io, pos, hint, out_p, out_n)
    }
}

/// A cloud prepared for ray tracing on one device: grid, ball grid, colours,
/// and the per-sample frames (computed by `point_frame` or uploaded). The
/// grids are an array (`g`, the cloud's first; `soa` and `start` their
/// concatenated arrays at the offsets of `CloudParams::levels`).
pub struct RenderStages<'r> {
    rt: &'r Runtime,
    n: usize,
    cloud: Buffer<u32>,
    render_params: Buffer<u32>,
    soa: Buffer<f32>,
    start: Buffer<u32>,
    balls: Buffer<u32>,
    ball_start: Buffer<u32>,
    colors: Buffer<u32>,
    frame_n: Buffer<f32>,
    frame_c: Buffer<f32>,
    ball_ratio: Buffer<f32>,
    image: Buffer<u32>,
    hit_p: Buffer<f32>,
    hit_n: Buffer<f32>,
    render: Kernel,
}

impl<'r> RenderStages<'r> {
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        rt: &'r Runtime,
        g: &[CloudParams],
        soa: &[f32],
        start: &[u32],
        balls: &[u32],
        ball_start: &[u32],
        ball_ratio: &[f32],
        colors: &[u32],
    ) -> Result<Self, ClError> {
        let e = rt.err();
        let q = rt.queue.clone();
        // every grid's arrays lie inside the concatenations the kernels read
        assert!(!g.is_empty() && g.len() == (g[0].levels[2] as usize).max(1));
        let cells = |l: &CloudParams| (l.dims[0] * l.dims[1] * l.dims[2]) as usize;
        for l in g {
            assert!(l.levels[0] as usize + 3 * l.dims[3] as usize <= soa.len().max(4));
            assert!(l.levels[1] as usize + cells(l) < start.len());
        }
        // the cloud's grid (level 0) holds every sample
        let n = start[cells(&g[0])] as usize;
        assert!(ball_ratio.len() == n, "a ball ratio per sample");
        assert_eq!(colors.len(), n, "RenderStages: a colour per sample");
        // the ball grid lies on the cloud's grid: a run of `balls` per cell,
        // each a sample
        assert_eq!(
            ball_start.len(),
            cells(&g[0]) + 1,
            "RenderStages: ball_start holds an offset per cell of the cloud's grid, and the end"
        );
        assert!(
            ball_start.windows(2).all(|w| w[0] <= w[1])
                && ball_start.last().copied() == Some(balls.len() as u32),
            "RenderStages: ball_start is not the runs of balls ({} of them)",
            balls.len()
        );
        assert!(
            balls.iter().all(|&i| (i as usize) < n),
            "RenderStages: a ball names no sample (of {n})"
        );
        let cloud = upload(&q, bytemuck::cast_slice::<CloudParams, u32>(g)).map_err(&e)?;
        let render_params = upload_params(&q, &RenderParams::default()).map_err(&e)?;
        let soa_b = upload(&q, soa).map_err(&e)?;
        let start_b = upload(&q, start).map_err(&e)?;
        let balls_b = upload(&q, balls).map_err(&e)?;
        let ball_start_b = upload(&q, ball_start).map_err(&e)?;
        let colors_b = upload(&q, colors).map_err(&e)?;
        let ball_ratio_b = upload(&q, ball_ratio).map_err(&e)?;
        let frames = || {
            Buffer::<f32>::builder()
                .queue(q.clone())
                .flags(flags::MEM_READ_WRITE)
                .len(4 * n.max(1))
                .build()
        };
        let frame_n = frames().map_err(&e)?;
        let frame_c = frames().map_err(&e)?;
        let (image, hit_p, hit_n) = pixel_buffers(&q).map_err(&e)?;
        let render = kernel!(
            rt,
            "render",
            CHUNK,
            [
                soa = &soa_b,
                start = &start_b,
                balls = &balls_b,
                ball_start = &ball_start_b,
                frame_n = &frame_n,
                frame_c = &frame_c,
                ball_ratio = &ball_ratio_b,
                colors = &colors_b,
                G = &cloud,
                R = &render_params,
                image = &image,
                hit_p = &hit_p,
                hit_n = &hit_n,
                first = 0u32,
                count = 0u32,
            ]
        )?;
        Ok(RenderStages {
            rt,
            n,
            cloud,
            render_params,
            soa: soa_b,
            start: start_b,
            balls: balls_b,
            ball_start: ball_start_b,
            colors: colors_b,
            frame_n,
            frame_c,
            ball_ratio: ball_ratio_b,
            image,
            hit_p,
            hit_n,
            render,
        })
    }

    /// Runs `point_frame` over every sample (the frames stay on the device)
    /// and returns copies of them.
    pub fn point_frame(&self, hint: &[[f32; 4]]) -> Result<pss_core::Float4Pair, ClError> {
        let e = self.rt.err();
        let n = self.n;
        assert_eq!(hint.len(), n);
        let mut fnv = vec![[0f32; 4]; n];
        let mut fc = vec![[0f32; 4]; n];
        if n == 0 {
            return Ok((fnv, fc));
        }
        let q = self.rt.queue.clone();
        let hint_b = upload::<f32>(&q, bytemuck::cast_slice(hint)).map_err(&e)?;
        let k = kernel!(
            self.rt,
            "point_frame",
            n.div_ceil(LOCAL_SIZE) * LOCAL_SIZE,
            [
                soa = &self.soa,
                start = &self.start,
                G = &self.cloud,
                hint = &hint_b,
                frame_n = &self.frame_n,
                frame_c = &self.frame_c,
                count = n as u32,
            ]
        )?;
        // SAFETY: n items read n hints and points and write n frames; the rest return at once.
        unsafe { k.enq().map_err(&e)? };
        self.frame_n
            .read(bytemuck::cast_slice_mut(&mut fnv[..]))
            .enq()
            .map_err(&e)?;
        self.frame_c
            .read(bytemuck::cast_slice_mut(&mut fc[..]))
            .enq()
            .map_err(&e)?;
        Ok((fnv, fc))
    }

    /// Uploads frames computed elsewhere (the CPU twin, in parity tests).
    pub fn set_frames(&self, frame_n: &[[f32; 4]], frame_c: &[[f32; 4]]) -> Result<(), ClError> {
        let e = self.rt.err();
        assert!(frame_n.len() == self.n && frame_c.len() == self.n);
        if self.n > 0 {
            self.frame_n
                .write(bytemuck::cast_slice(frame_n))
                .enq()
                .map_err(&e)?;
            self.frame_c
                .write(bytemuck::cast_slice(frame_c))
                .enq()
                .map_err(&e)?;
        }
        Ok(())
    }

    /// Sets the camera and light for the following [`Self::render`] calls.
    pub fn set_view(&self, r: &RenderParams) -> Result<(), ClError> {
        write_params(self.rt, &self.render_params, r)
    }

    /// Runs `render` on pixels `first..first + image.len()` (at most [`CHUNK`]).
    pub fn render(
        &self,
        first: u32,
        image: &mut [u32],
        hit_p: &mut [[f32; 4]],
        hit_n: &mut [[f32; 4]],
    ) -> Result<(), ClError> {
        let _ = (
            &self.balls,
            &self.ball_start,
            &self.ball_ratio,
            &self.colors,
        );
        run_pixels(
            self.rt,
            &self.render,
            (&self.image, &self.hit_p, &self.hit_n),
            first,
            image,
            hit_p,
            hit_n,
        )
    }
}

/// A volume's samples and compacted candidates on one device, for the `raycast` kernel.
pub struct VolumeCast<'r> {
    rt: &'r Runtime,
    _params: Buffer<u32>,
    _refine: Buffer<u32>,
    _values: Buffer<f32>,
    _cands: CandBuffers,
    render_params: Buffer<u32>,
    image: Buffer<u32>,
    hit_p: Buffer<f32>,
    hit_n: Buffer<f32>,
    raycast: Kernel,
}

impl<'r> VolumeCast<'r> {
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        rt: &'r Runtime,
        params: &Params,
        refine: &Params,
        values: &[f32],
        cands: &Candidates,
        iso: f32,
        tau: f32,
        inv_scale: f32,
    ) -> Result<Self, ClError> {
        // the kernel indexes the values by the dims of both
        check_values("VolumeCast", params, values);
        assert_eq!(
            refine.dims, params.dims,
            "VolumeCast: the refinement's dims are not the volume's"
        );
        let e = rt.err();
        let q = rt.queue.clone();
        let params = upload_params(&q, params).map_err(&e)?;
        let refine = upload_params(&q, refine).map_err(&e)?;
        // padded: the refinement's fits read LANES voxels at a time
        let values = upload_padded(&q, values).map_err(&e)?;
        let cands = upload_candidates(&q, cands).map_err(&e)?;
        let render_params = upload_params(&q, &RenderParams::default()).map_err(&e)?;
        let (image, hit_p, hit_n) = pixel_buffers(&q).map_err(&e)?;
        let raycast = kernel!(
            rt,
            "raycast",
            CHUNK,
            [
                f = &values,
                soa = &cands.soa,
                cells = &cands.cells,
                grid = cands.grid,
                P = &params,
                Q = &refine,
                R = &render_params,
                iso = iso,
                tau = tau,
                inv_scale = inv_scale,
                image = &image,
                hit_p = &hit_p,
                hit_n = &hit_n,
                first = 0u32,
                count = 0u32,
            ]
        )?;
        Ok(VolumeCast {
            rt,
            _params: params,
            _refine: refine,
            _values: values,
            _cands: cands,
            render_params,
            image,
            hit_p,
            hit_n,
            raycast,
        })
    }

    /// Sets the camera (volume-origin coordinates) for the following casts.
    pub fn set_view(&self, r: &RenderParams) -> Result<(), ClError> {
        write_params(self.rt, &self.render_params, r)
    }

    /// Runs `raycast` on pixels `first..first + image.len()` (at most [`CHUNK`]).
    pub fn raycast(
        &self,
        first: u32,
        image: &mut [u32],
        hit_p: &mut [[f32; 4]],
        hit_n: &mut [[f32; 4]],
    ) -> Result<(), ClError> {
        run_pixels(
            self.rt,
            &self.raycast,
            (&self.image, &self.hit_p, &self.hit_n),
            first,
            image,
            hit_p,
            hit_n,
        )
    }
}

/// Builds a cloud's grid on the device: `grid_count`, an exclusive prefix
/// sum on the host (one word per cell), `grid_scatter`. Returns the cell
/// offsets and the sorted points (`.w` = input index bits).
pub fn build_grid(
    rt: &Runtime,
    g: &CloudParams,
    pos: &[[f32; 4]],
) -> Result<(Vec<u32>, Vec<[f32; 4]>), ClError> {
    let e = rt.err();
    let q = rt.queue.clone();
    let n = pos.len();
    let cells = (g.dims[0] * g.dims[1] * g.dims[2]) as usize;
    let params = upload_params(&q, g).map_err(&e)?;
    let flat: &[f32] = bytemuck::cast_slice(pos);
    let pos_b = upload(&q, flat).map_err(&e)?;
    let cell_of = Buffer::<u32>::builder()
        .queue(q.clone())
        .len(n.max(1))
        .build()
        .map_err(&e)?;
    let counts = Buffer::<u32>::builder()
        .queue(q.clone())
        .len(cells.max(1))
        .fill_val(0u32)
        .build()
        .map_err(&e)?;
    let global = n.max(1).div_ceil(LOCAL_SIZE) * LOCAL_SIZE;
    let count = kernel!(
        rt,
        "grid_count",
        global,
        [
            pos = &pos_b,
            G = &params,
            cell_of = &cell_of,
            counts = &counts,
            n = n as u32,
        ]
    )?;
    // SAFETY: n items read n points and write n cells and counts[< cells].
    unsafe { count.enq().map_err(&e)? };
    let mut c = vec![0u32; cells.max(1)];
    counts.read(&mut c[..]).enq().map_err(&e)?;
    let start = pss_core::cpu::grid::offsets(&c[..cells]);
    let fill = Buffer::<u32>::builder()
        .queue(q.clone())
        .len(cells.max(1))
        .copy_host_slice(&start[..cells.max(1)])
        .build()
        .map_err(&e)?;
    let sorted = Buffer::<f32>::builder()
        .queue(q.clone())
        .len(4 * n.max(1))
        .build()
        .map_err(&e)?;
    let scatter = kernel!(
        rt,
        "grid_scatter",
        global,
        [
            pos = &pos_b,
            cell_of = &cell_of,
            fill = &fill,
            sorted = &sorted,
            n = n as u32,
        ]
    )?;
    // SAFETY: n items each take a distinct slot below n in `sorted`.
    unsafe { scatter.enq().map_err(&e)? };
    let mut out = vec![[0f32; 4]; n];
    if n > 0 {
        sorted
            .read(bytemuck::cast_slice_mut(&mut out[..]))
            .enq()
            .map_err(&e)?;
    }
    Ok((start, out))
}

/// The output buffers of a per-pixel kernel: colours and hits for a chunk.
fn pixel_buffers(q: &ocl::Queue) -> ocl::Result<(Buffer<u32>, Buffer<f32>, Buffer<f32>)> {
    let w = flags::MEM_WRITE_ONLY;
    let image = Buffer::<u32>::builder()
        .queue(q.clone())
        .flags(w)
        .len(CHUNK)
        .build()?;
    let hit_p = Buffer::<f32>::builder()
        .queue(q.clone())
        .flags(w)
        .len(4 * CHUNK)
        .build()?;
    let hit_n = Buffer::<f32>::builder()
        .queue(q.clone())
        .flags(w)
        .len(4 * CHUNK)
        .build()?;
    Ok((image, hit_p, hit_n))
}

/// Runs a per-pixel kernel (its arguments `first` and `count` set here) and
/// reads back the colours and hits.
fn run_pixels(
    rt: &Runtime,
    kernel: &Kernel,
    (b_image, b_hit_p, b_hit_n): (&Buffer<u32>, &Buffer<f32>, &Buffer<f32>),
    first: u32,
    image: &mut [u32],
    hit_p: &mut [[f32; 4]],
    hit_n: &mut [[f32; 4]],
) -> Result<(), ClError> {
    let n = image.len();
    assert!(n <= CHUNK && hit_p.len() == n && hit_n.len() == n);
    if n == 0 {
        return Ok(());
    }
    let e = rt.err();
    kernel.set_arg("first", first).map_err(&e)?;
    kernel.set_arg("count", n as u32).map_err(&e)?;
    let global = n.div_ceil(LOCAL_SIZE) * LOCAL_SIZE;
    // SAFETY: n items write n pixels and hits into buffers of CHUNK >= n.
    unsafe {
        kernel
            .cmd()
            .global_work_size(global)
            .local_work_size(LOCAL_SIZE)
            .enq()
            .map_err(&e)?
    };
    b_image.read(&mut image[..]).len(n).enq().map_err(&e)?;
    b_hit_p
        .read(bytemuck::cast_slice_mut(hit_p))
        .len(4 * n)
        .enq()
        .map_err(&e)?;
    b_hit_n
        .read(bytemuck::cast_slice_mut(hit_n))
        .len(4 * n)
        .enq()
        .map_err(&e)?;
    Ok(())
}

/// The device side of a chunk of per-item stages: two float4 inputs and two
/// float4 outputs of [`CHUNK`] items each.
struct ItemBuffers {
    in0: Buffer<f32>,
    in1: Buffer<f32>,
    out0: Buffer<f32>,
    out1: Buffer<f32>,
}

impl ItemBuffers {
    fn new(q: &ocl::Queue) -> ocl::Result<ItemBuffers> {
        let points = |fl| {
            Buffer::<f32>::builder()
                .queue(q.clone())
                .flags(fl)
                .len(4 * CHUNK)
                .build()
        };
        Ok(ItemBuffers {
            in0: points(flags::MEM_READ_ONLY)?,
            in1: points(flags::MEM_READ_ONLY)?,
            out0: points(flags::MEM_WRITE_ONLY)?,
            out1: points(flags::MEM_WRITE_ONLY)?,
        })
    }
}

/// Writes two float4 inputs, runs `kernel` on `n` items (its argument
/// `count`), reads two float4 outputs.
fn run_chunk(
    rt: &Runtime,
    kernel: &Kernel,
    io: &ItemBuffers,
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
    io.in0
        .write(bytemuck::cast_slice(in0))
        .len(4 * n)
        .enq()
        .map_err(&e)?;
    io.in1
        .write(bytemuck::cast_slice(in1))
        .len(4 * n)
        .enq()
        .map_err(&e)?;
    kernel.set_arg("count", n as u32).map_err(&e)?;
    let global = n.div_ceil(LOCAL_SIZE) * LOCAL_SIZE;
    // SAFETY: the kernel reads `n` items of the inputs and writes `n` of the
    // outputs, all of which hold CHUNK >= n items; items past n return at once.
    unsafe {
        kernel
            .cmd()
            .global_work_size(global)
            .local_work_size(LOCAL_SIZE)
            .enq()
            .map_err(&e)?
    };
    io.out0
        .read(bytemuck::cast_slice_mut(out0))
        .len(4 * n)
        .enq()
        .map_err(&e)?;
    io.out1
        .read(bytemuck::cast_slice_mut(out1))
        .len(4 * n)
        .enq()
        .map_err(&e)?;
    Ok(())
}

/// Runs a layout kernel (`layout` or `layout_cloud`): sizeof and field
/// offsets of a shared struct as the device sees them.
pub fn layout<const N: usize>(rt: &Runtime, kernel: &str) -> Result<[i32; N], ClError> {
    let e = rt.err();
    let out = Buffer::<i32>::builder()
        .queue(rt.queue.clone())
        .len(N)
        .build()
        .map_err(&e)?;
    let k = Kernel::builder()
        .program(&rt.program)
        .name(kernel)
        .queue(rt.queue.clone())
        .global_work_size(1)
        .arg_named("out", &out)
        .build()
        .map_err(&e)?;
    check_arg_names(rt, &k, kernel, &["out"])?;
    // SAFETY: one work item writes N ints into an N-int buffer.
    unsafe { k.enq().map_err(&e)? };
    let mut v = [0i32; N];
    out.read(&mut v[..]).enq().map_err(&e)?;
    Ok(v)
}

/// Runs the `fma_peak` probe on `items` work items of `rounds` steps once
/// (after a warm-up launch, which compiles it) and returns the outputs and
/// the seconds of the timed launch.
pub fn fma_peak(rt: &Runtime, items: usize, rounds: u32) -> Result<(Vec<[f32; 4]>, f64), ClError> {
    let e = rt.err();
    let q = rt.queue.clone();
    let items = items.div_ceil(LOCAL_SIZE) * LOCAL_SIZE;
    let out = Buffer::<f32>::builder()
        .queue(q.clone())
        .flags(flags::MEM_WRITE_ONLY)
        .len(4 * items)
        .build()
        .map_err(&e)?;
    let k = kernel!(rt, "fma_peak", items, [out = &out, rounds = rounds])?;
    // SAFETY: every work item writes its own element of `out`, which holds `items`.
    unsafe { k.cmd().global_work_size(LOCAL_SIZE).enq().map_err(&e)? };
    q.finish().map_err(&e)?;
    let t = std::time::Instant::now();
    // SAFETY: as above.
    unsafe { k.enq().map_err(&e)? };
    q.finish().map_err(&e)?;
    let secs = t.elapsed().as_secs_f64();
    let mut host = vec![[0f32; 4]; items];
    out.read(bytemuck::cast_slice_mut(&mut host[..]))
        .enq()
        .map_err(&e)?;
    Ok((host, secs))
}

/// Runs the `math_probe` kernel (`math_probe.cl`) on the items of `x`
/// ([`pss_core::cpu::math_probe::MATH_PROBE_IN`] floats each) with the
/// parameters `params` (h, a1, b, eps_t) and returns its outputs
/// ([`pss_core::cpu::math_probe::MATH_PROBE_OUT`] floats per item), as the
/// twin [`pss_core::cpu::math_probe()`] computes them.
pub fn math_probe(rt: &Runtime, params: &Params, x: &[f32]) -> Result<Vec<f32>, ClError> {
    use pss_core::cpu::math_probe::{MATH_PROBE_IN, MATH_PROBE_OUT};
    assert_eq!(x.len() % MATH_PROBE_IN, 0, "math_probe: whole items");
    let n = x.len() / MATH_PROBE_IN;
    let mut host = vec![0f32; n * MATH_PROBE_OUT];
    if n == 0 {
        return Ok(host);
    }
    let e = rt.err();
    let q = rt.queue.clone();
    let x_b = upload(&q, x).map_err(&e)?;
    let params_b = upload_params(&q, params).map_err(&e)?;
    let out = Buffer::<f32>::builder()
        .queue(q.clone())
        .flags(flags::MEM_WRITE_ONLY)
        .len(n * MATH_PROBE_OUT)
        .build()
        .map_err(&e)?;
    let k = kernel!(
        rt,
        "math_probe",
        n.div_ceil(LOCAL_SIZE) * LOCAL_SIZE,
        [x = &x_b, P = &params_b, out = &out, count = n as u32]
    )?;
    // SAFETY: items below n read their MATH_PROBE_IN floats of x and write
    // their MATH_PROBE_OUT of out (n items each); the rest return at once.
    unsafe { k.enq().map_err(&e)? };
    out.read(&mut host[..]).enq().map_err(&e)?;
    Ok(host)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every kernel's host argument list matches its source by name: a list
    /// out of order is refused, naming both (the stages build through the
    /// same check, so their lists are checked whenever they run).
    #[test]
    fn kernel_arguments_are_checked_against_the_source_by_name() {
        let rts = Runtime::all().expect("an OpenCL platform (install pocl-opencl-icd)");
        assert!(!rts.is_empty(), "no OpenCL device");
        for rt in &rts {
            let out = Buffer::<f32>::builder()
                .queue(rt.queue.clone())
                .len(4 * LOCAL_SIZE)
                .build()
                .unwrap();
            let ok = kernel!(rt, "fma_peak", LOCAL_SIZE, [out = &out, rounds = 1u32]);
            assert!(ok.is_ok(), "{:?}", ok.err());
            let swapped = kernel!(rt, "fma_peak", LOCAL_SIZE, [rounds = &out, out = 1u32]);
            let e = swapped.expect_err("swapped arguments are refused");
            assert!(
                matches!(&e, ClError::KernelArgs { kernel, .. } if kernel == "fma_peak"),
                "{e:?}"
            );
            let msg = e.to_string();
            assert!(
                msg.contains("the host passes (rounds, out) but the source declares (out, rounds)"),
                "{msg}"
            );
            let short = kernel!(rt, "fma_peak", LOCAL_SIZE, [out = &out]);
            assert!(short.is_err(), "a missing argument is refused");
        }
    }

    /// The message of the panic `f` raises (`None` when it returns).
    fn panics<R>(f: impl FnOnce() -> R) -> Option<String> {
        let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(f));
        r.err().map(|p| {
            p.downcast_ref::<String>()
                .cloned()
                .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_default()
        })
    }

    /// The stages refuse inputs out of step with the params (which the
    /// kernels would read past), before any upload or launch.
    #[test]
    fn stages_refuse_inputs_the_params_do_not_describe() {
        let rt = Runtime::new(None).expect("an OpenCL platform (install pocl-opencl-icd)");
        let params = Params {
            dims: [4, 5, 6, 0],
            spacing: [1.0, 1.0, 1.0, 0.0],
            h: 2.0,
            rho: 4.0,
            ..Default::default()
        };
        let cands = Candidates::build(&[0.0; 120], &params);
        let edge = pss_core::cpu::refine::Edge::default();
        let refine =
            |v: &[f32]| panics(|| RefineStage::new(&rt, &params, v, 0.5, 1.0, edge).is_ok());
        assert_eq!(refine(&[0.0; 120]), None);
        let e = refine(&[0.0; 119]).expect("one value short");
        assert!(
            e.contains("RefineStage: 119 values for params.dims [4, 5, 6, 0] (120 voxels)"),
            "{e}"
        );
        assert!(refine(&[0.0; 121]).is_some(), "one value too many");
        let cast = |q: &Params, v: &[f32]| {
            panics(|| VolumeCast::new(&rt, &params, q, v, &cands, 0.5, 0.1, 1.0).is_ok())
        };
        assert_eq!(cast(&params, &[0.0; 120]), None);
        let e = cast(&params, &[0.0; 60]).expect("half the values");
        assert!(e.contains("VolumeCast: 60 values"), "{e}");
        let other = Params {
            dims: [4, 5, 3, 0],
            ..params
        };
        let e = cast(&other, &[0.0; 120]).expect("the refinement's dims differ");
        assert!(e.contains("the refinement's dims"), "{e}");

        // a cloud of 2 samples in one cell, with a ball each
        let g = [CloudParams {
            dims: [1, 1, 1, 8],
            h: 1.0,
            rho: 2.0,
            ..Default::default()
        }];
        let soa = [0f32; 24];
        let start = [0u32, 2];
        let render = |balls: &[u32], ball_start: &[u32], colors: &[u32]| {
            panics(|| {
                RenderStages::new(&rt, &g, &soa, &start, balls, ball_start, &[1.0; 2], colors)
                    .is_ok()
            })
        };
        assert_eq!(render(&[0, 1], &[0, 2], &[0, 0]), None);
        let e = render(&[0, 1], &[0, 2], &[0]).expect("a colour short");
        assert!(e.contains("a colour per sample"), "{e}");
        let e = render(&[0, 2], &[0, 2], &[0, 0]).expect("a ball of no sample");
        assert!(e.contains("a ball names no sample"), "{e}");
        let e = render(&[0, 1], &[0, 1, 2], &[0, 0]).expect("an offset too many");
        assert!(e.contains("an offset per cell"), "{e}");
        let e = render(&[0, 1], &[0, 3], &[0, 0]).expect("a run past the balls");
        assert!(e.contains("not the runs of balls"), "{e}");
        let e = render(&[0, 1], &[2, 1], &[0, 0]);
        assert!(e.is_some(), "runs out of order");
    }

    /// A failed OpenCL call keeps `ocl`'s error as the source and the status
    /// code the call returned; the message names the device.
    #[test]
    fn opencl_failures_keep_their_source_and_status() {
        let rt = Runtime::new(None).expect("an OpenCL platform (install pocl-opencl-icd)");
        let e = kernel!(&rt, "no_such_kernel", LOCAL_SIZE, []).expect_err("no such kernel");
        match &e {
            ClError::Ocl { device, status, .. } => {
                assert_eq!(*device, rt.info.label());
                // CL_INVALID_KERNEL_NAME
                assert_eq!(*status, Some(-46), "{e}");
            }
            other => panic!("{other:?}"),
        }
        let source = std::error::Error::source(&e).expect("ocl's error kept");
        assert!(source.downcast_ref::<ocl::Error>().is_some(), "{source:?}");
        assert_eq!(
            e.to_string(),
            format!("OpenCL error on {}: {source}", rt.info.label())
        );
    }
}
