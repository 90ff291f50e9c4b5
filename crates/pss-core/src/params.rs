//! Parameters shared with the kernels.

/// Per-run parameters of the predictor and corrector kernels.
///
/// Keep in sync with `kernels-cl/common/types.h`; the test `layout_params`
/// compares sizeof and every field offset on each OpenCL device.
#[repr(C, align(16))]
#[derive(Clone, Copy, Debug, Default, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct Params {
    /// nx, ny, nz of the volume or slab (voxels); w = the global index of its
    /// first slice. A brick holds slices `w..w + nz` of the volume, and
    /// positions stay global, so a brick computes with the same floats as the
    /// whole volume. The predictor and corrector read the compacted
    /// candidates ([`crate::candidates`]) and use nx, ny and the spacing;
    /// the ray caster reads values with `voxel_index` and needs `w = 0`.
    pub dims: [i32; 4],
    /// sx, sy, sz, 0 (voxel units: world / [`crate::Volume::voxel_unit`], near 1).
    pub spacing: [f32; 4],
    /// Smoothing length `h` (voxel units).
    pub h: f32,
    /// Neighbourhood radius `rho` (voxel units).
    pub rho: f32,
    /// Corrector weight mix `a1` (`a2 = 1 - a1`).
    pub a1: f32,
    /// Corrector search half-interval `b` (voxel units).
    pub b: f32,
    /// Convergence bound on `t` (voxel units).
    pub eps_t: f32,
    /// Predictor iterations.
    pub pred_iters: i32,
    /// Corrector iterations.
    pub corr_iters: i32,
    /// Fewer neighbours than this make a neighbourhood degenerate.
    pub min_neighbours: i32,
}

/// Field offsets in the order `kernels-cl/layout.cl` writes them, after sizeof.
pub fn params_layout() -> [i32; 11] {
    use std::mem::{offset_of, size_of};
    [
        size_of::<Params>() as i32,
        offset_of!(Params, dims) as i32,
        offset_of!(Params, spacing) as i32,
        offset_of!(Params, h) as i32,
        offset_of!(Params, rho) as i32,
        offset_of!(Params, a1) as i32,
        offset_of!(Params, b) as i32,
        offset_of!(Params, eps_t) as i32,
        offset_of!(Params, pred_iters) as i32,
        offset_of!(Params, corr_iters) as i32,
        offset_of!(Params, min_neighbours) as i32,
    ]
}

/// Two float4 arrays as a kernel writes them: positions (`.w` the distance
/// moved) and normals (`.w` the validity flag), or a sample's frame (normal
/// and polynomial).
pub type Float4Pair = (Vec<[f32; 4]>, Vec<[f32; 4]>);

/// Parameters of the point-cloud kernels: the uniform grid and the PSS.
///
/// Keep in sync with `kernels-cl/common/types.h`; checked by `layout_cloud_params`.
#[repr(C, align(16))]
#[derive(Clone, Copy, Debug, Default, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct CloudParams {
    /// Grid origin xyz (kernel units: mean spacings from the cloud's centre), w = cell size.
    pub origin: [f32; 4],
    /// Cells per axis; w = the stride of the cloud's coordinate arrays
    /// ([`crate::grid::lane_stride`] of the point count).
    pub dims: [i32; 4],
    /// Smoothing length `h` (kernel units).
    pub h: f32,
    /// Range query radius `rho` (kernel units).
    pub rho: f32,
    /// Projection iterations.
    pub iterations: i32,
    /// Fewer neighbours than this make a neighbourhood degenerate.
    pub min_neighbours: i32,
    /// Adaptive h (the ray tracer's grids of several levels, one
    /// `CloudParams` each in an array): x, y = this grid's offsets into the
    /// concatenated coordinate arrays and cell starts; z = the grids in the
    /// array (0 means 1); w unused.
    pub levels: [u32; 4],
}

/// `sizeof(CloudParams)` and its field offsets, as `layout_cloud` writes them.
pub fn cloud_params_layout() -> [i32; 8] {
    use std::mem::{offset_of, size_of};
    [
        size_of::<CloudParams>() as i32,
        offset_of!(CloudParams, origin) as i32,
        offset_of!(CloudParams, dims) as i32,
        offset_of!(CloudParams, h) as i32,
        offset_of!(CloudParams, rho) as i32,
        offset_of!(CloudParams, iterations) as i32,
        offset_of!(CloudParams, min_neighbours) as i32,
        offset_of!(CloudParams, levels) as i32,
    ]
}

/// Camera, light and ray-surface parameters of the ray tracer, in the
/// kernels' units (`pss::render::View::to_kernel`).
///
/// Keep in sync with `kernels-cl/common/types.h`; checked by `layout_render_params`.
#[repr(C, align(16))]
#[derive(Clone, Copy, Debug, Default, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct RenderParams {
    /// Eye xyz, w = tan(fov / 2).
    pub eye: [f32; 4],
    /// Camera right, w = W / H.
    pub u: [f32; 4],
    /// Camera up.
    pub v: [f32; 4],
    /// Camera forward.
    pub w: [f32; 4],
    /// Point light xyz.
    pub light: [f32; 4],
    /// W, H, flags (1 reflect, 2 shadows), most restarts of step 1 per ray.
    pub size: [i32; 4],
    /// Ball radius `b` of the samples' polynomials.
    pub b: f32,
    /// `|D|` below this: the ray point lies on the PSS.
    pub eps_hit: f32,
    /// Share of the reflected colour.
    pub reflectivity: f32,
    pub pad: i32,
}

pub const REFLECT: i32 = 1;
pub const SHADOWS: i32 = 2;

/// `sizeof(RenderParams)` and its field offsets, as `layout_render` writes them.
pub fn render_params_layout() -> [i32; 11] {
    use std::mem::{offset_of, size_of};
    [
        size_of::<RenderParams>() as i32,
        offset_of!(RenderParams, eye) as i32,
        offset_of!(RenderParams, u) as i32,
        offset_of!(RenderParams, v) as i32,
        offset_of!(RenderParams, w) as i32,
        offset_of!(RenderParams, light) as i32,
        offset_of!(RenderParams, size) as i32,
        offset_of!(RenderParams, b) as i32,
        offset_of!(RenderParams, eps_hit) as i32,
        offset_of!(RenderParams, reflectivity) as i32,
        offset_of!(RenderParams, pad) as i32,
    ]
}
