//! The kernels' coordinates (ARCHITECTURE.md, Decisions: scale invariance):
//! `kernel = (world - centre) / scale`, computed in f64 on the host, so that
//! the kernels see lengths near 1 (voxel units for volumes, mean sample
//! spacings for clouds) whatever the data's units and position.

/// World <-> kernel coordinates.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Normalise {
    /// World point that maps to the kernels' 0 (a volume's origin, a cloud's box centre).
    pub centre: [f64; 3],
    /// World length of one kernel unit (a volume's voxel unit, a cloud's mean spacing).
    pub scale: f64,
}

impl Normalise {
    /// The identity.
    pub const IDENTITY: Normalise = Normalise {
        centre: [0.0; 3],
        scale: 1.0,
    };

    /// World point -> kernel point.
    pub fn to_kernel(&self, p: [f32; 3]) -> [f32; 3] {
        [0, 1, 2].map(|a| ((p[a] as f64 - self.centre[a]) / self.scale) as f32)
    }

    /// Kernel point -> world point.
    pub fn to_world(&self, q: [f32; 3]) -> [f32; 3] {
        [0, 1, 2].map(|a| (self.centre[a] + q[a] as f64 * self.scale) as f32)
    }

    /// World length -> kernel length.
    pub fn length_to_kernel(&self, l: f64) -> f64 {
        l / self.scale
    }

    /// Kernel length -> world length.
    pub fn length_to_world(&self, l: f32) -> f32 {
        (l as f64 * self.scale) as f32
    }
}
