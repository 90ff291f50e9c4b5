//! The extraction pipeline (ALGORITHM.md sections 2-4): weights and
//! candidates on the host, then the `predictor` and `corrector` stages on the
//! chosen [`Backend`] (an OpenCL device or the CPU reference twins).

mod backend;
pub mod bytes;
pub mod color;
pub mod extract;
pub mod meshing;
pub mod normalise;
pub mod project;
pub mod render;
pub mod truth;
pub use bytes::parse_bytes;
pub use extract::{plan_bricks, resolve, Brick};
pub use normalise::Normalise;

pub use backend::{
    run_items, run_pixels, Backend, BackendChoice, ItemKernel, Items, ItemsMut, PixelKernel, Pixels,
};
pub use extract::{
    extract, Band, ExtractError, ExtractOptions, Extraction, IsoUse, RefineOptions, Stage, Stats,
    SurfaceOpt,
};
pub use pss_cl::ClError;
