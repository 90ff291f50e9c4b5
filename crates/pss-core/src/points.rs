/// Oriented points with splat radii: what extraction and projection produce
/// and every writer takes. World units.
#[derive(Clone, Debug, Default)]
pub struct PointSet {
    pub pos: Vec<[f32; 3]>,
    /// Unit normals.
    pub nrm: Vec<[f32; 3]>,
    /// Splat radius per point.
    pub radius: Vec<f32>,
    /// Distance the last stage moved the point.
    pub quality: Vec<f32>,
}

impl PointSet {
    pub fn len(&self) -> usize {
        self.pos.len()
    }

    pub fn is_empty(&self) -> bool {
        self.pos.is_empty()
    }

    /// Axis-aligned bounds of the positions; `None` when empty.
    pub fn bounds(&self) -> Option<([f32; 3], [f32; 3])> {
        let mut lo = [f32::INFINITY; 3];
        let mut hi = [f32::NEG_INFINITY; 3];
        for p in &self.pos {
            for a in 0..3 {
                lo[a] = lo[a].min(p[a]);
                hi[a] = hi[a].max(p[a]);
            }
        }
        (!self.pos.is_empty()).then_some((lo, hi))
    }

    /// A display colour per point: the normal mapped to RGB.
    pub fn normal_colors(&self) -> Vec<[u8; 4]> {
        self.nrm
            .iter()
            .map(|n| {
                let c = |x: f32| ((x * 0.5 + 0.5).clamp(0.0, 1.0) * 255.0).round() as u8;
                [c(n[0]), c(n[1]), c(n[2]), 255]
            })
            .collect()
    }
}
