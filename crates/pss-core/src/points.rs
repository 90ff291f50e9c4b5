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

/// A point cloud as read from a file: positions, and normals and colours
/// when the file has them. World units, f32 (12 bytes per point, 24 with
/// normals, 27 with colours).
#[derive(Clone, Debug, Default)]
pub struct Cloud {
    pub pos: Vec<[f32; 3]>,
    pub nrm: Option<Vec<[f32; 3]>>,
    pub color: Option<Vec<[u8; 3]>>,
    /// Points dropped while reading because a coordinate was NaN or infinite.
    pub dropped_nan: usize,
}

impl Cloud {
    pub fn len(&self) -> usize {
        self.pos.len()
    }

    pub fn is_empty(&self) -> bool {
        self.pos.is_empty()
    }

    /// Appends one point, dropping (and counting) it when not finite.
    /// Normals that are not finite or zero are kept as zero (no hint).
    pub fn push(&mut self, p: [f32; 3], n: Option<[f32; 3]>, c: Option<[u8; 3]>) {
        if !p.iter().all(|x| x.is_finite()) {
            self.dropped_nan += 1;
            return;
        }
        self.pos.push(p);
        if let (Some(v), Some(n)) = (self.nrm.as_mut(), n) {
            let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
            v.push(if len.is_finite() && len > 0.0 { n.map(|x| x / len) } else { [0.0; 3] });
        }
        if let (Some(v), Some(c)) = (self.color.as_mut(), c) {
            v.push(c);
        }
    }
}
