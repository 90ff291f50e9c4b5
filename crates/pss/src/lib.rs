//! Point set surfaces of volumes and clouds (Tejada et al., EuroVis 2006;
//! docs/ALGORITHM.md), on the chosen [`Backend`]: an OpenCL device or the CPU
//! reference twins, which give the same results (bit for bit on PoCL).
//!
//! - **Volumes -> points**: [`extract()`] ([`ExtractOptions`]): weights and
//!   candidates on the host, then the paper's `predictor` and `corrector`
//!   stages and the refinement on the values; [`extract::extract_each`]
//!   streams bricks of large volumes.
//! - **Clouds -> points on their PSS**: [`project::project`]
//!   ([`project::ProjectOptions`]); [`project::estimate_normals`] for clouds
//!   without normals.
//! - **Ray tracing**: [`render::prepare`] a cloud once, then
//!   [`render::Prepared::render`] views of it ([`render::RenderOptions`],
//!   [`render::frame_box`] for a default camera); volumes are ray cast on
//!   their refined surface ([`render::raycast_volume`], [`render::frame_volume`]).
//! - **Meshes**: [`meshing::implicit_mesh`] (a cloud's closed mesh),
//!   [`extract::refined_marching_cubes`] (a volume's), [`meshing::mesh_points`]
//!   (points joined as they are).
//! - **Colour**: [`color::apply`] (`--color`), [`color::mean_curvature`].
//!
//! Readers and writers are in `pss-io`, analytic volumes in
//! `pss_core::synth`. `crates/pss/examples/library.rs` runs the three main
//! paths end to end. In short:
//!
//! ```
//! use pss::{extract, Backend, ExtractOptions};
//! use pss_core::synth::{Shape, Spec};
//! // a 24^3 sphere's PSS on the CPU reference
//! let vol = Spec::cube(Shape::Sphere, 24).sample();
//! let opts = ExtractOptions::iso(Shape::Sphere.iso() as f64);
//! let surface = extract(&vol, &opts, &Backend::Cpu, &|_, _, _| {}).unwrap();
//! assert!(surface.points.len() > 100);
//! // every point about on the sphere: unit normals
//! assert!(surface.points.nrm.iter().all(|n| (n.iter().map(|x| x * x).sum::<f32>() - 1.0).abs() < 1e-3));
//! ```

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
