//! Point set surface numerics shared by every backend.
//!
//! - [`Volume`]: a scalar grid in world coordinates (x fastest in memory).
//! - [`weights`]: Sobel gradient, the weights q1/q2 and candidate selection.
//! - [`candidates`]: the candidates compacted into cells, as the volume kernels read them.
//! - [`cpu`]: the CPU reference twins of the OpenCL kernels.
//! - [`synth`]: analytic volumes with exact surfaces.
//! - [`mc`]: marching-cubes edge vertices, the classic baseline.
//! - [`bvh`]: ray casting a triangle mesh, the ground truth for rendering tests.
//! - [`orient`]: nearest neighbours and consistent normal orientation over a cloud.

// The CPU twins mirror the kernels line by line: `!(x > 0.0)` is the
// kernels' NaN-rejecting test and index loops keep the kernels' shape.
#![allow(clippy::neg_cmp_op_on_partial_ord, clippy::needless_range_loop)]

pub mod alloc;
pub mod bvh;
pub mod candidates;
pub mod cpu;
pub mod grid;
pub mod kdtree;
pub mod mc;
pub mod mesh;
pub mod orient;
mod params;
mod points;
pub mod synth;
pub mod union_find;
mod volume;
pub mod weights;

pub use params::{
    cloud_params_layout, params_layout, render_params_layout, CloudParams, Float4Pair, Params,
    RenderParams, REFLECT, SHADOWS,
};
pub use points::{Cloud, PointSet, DEFAULT_COLOR};
pub use volume::{voxel_unit, DType, PackedVolume, Placed, Volume, VolumeSource};
