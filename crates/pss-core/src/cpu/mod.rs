//! CPU reference twins of the kernels in `kernels-cl/`.
//!
//! Each file mirrors one kernel file: same function names, same loop shape,
//! float32 arithmetic, so the two read side by side and the parity tests can
//! compare them item by item.

pub mod common;
pub mod corrector;
pub mod flops;
pub mod grid;
pub mod math_probe;
pub mod peak;
pub mod predictor;
pub mod project;
pub mod raycast;
pub mod refine;
pub mod render;

pub use corrector::{correct_one, corrector};
pub use math_probe::math_probe;
pub use predictor::{predict_one, predictor};
pub use project::{project, project_one};
pub use refine::{refine, refine_one};
