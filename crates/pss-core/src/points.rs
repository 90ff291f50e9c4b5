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
    /// sRGB colour per point.
    pub color: Vec<[u8; 3]>,
}

/// The colour of points that have none of their own (a warm light grey).
pub const DEFAULT_COLOR: [u8; 3] = [217, 209, 191];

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

    /// The colours as RGBA (alpha 255), as glTF's COLOR_0 stores them.
    pub fn rgba(&self) -> Vec<[u8; 4]> {
        self.color.iter().map(|c| [c[0], c[1], c[2], 255]).collect()
    }

    /// Appends all points of `other`.
    pub fn extend(&mut self, other: PointSet) {
        self.pos.extend(other.pos);
        self.nrm.extend(other.nrm);
        self.radius.extend(other.radius);
        self.quality.extend(other.quality);
        self.color.extend(other.color);
    }
}

/// A point cloud as read from a file: positions, and normals and colours
/// when the file has them. World units, f32 (12 bytes per point, 24 with
/// normals, 27 with colours), relative to `origin`.
#[derive(Clone, Debug, Default)]
pub struct Cloud {
    /// Positions relative to [`Self::origin`]: the world position of point
    /// i is `origin + pos[i]`, added in f64.
    pub pos: Vec<[f32; 3]>,
    /// Where the positions are measured from, in world units (f64): zero for
    /// the text and PLY readers, which give world positions as stored, unless
    /// the cloud lies far from the origin for its size (its box's centre,
    /// rounded: `pss_io::cloud::REBASE_FROM`); the
    /// LAS/LAZ reader's box centre rounded to the file's scale, so lidar
    /// coordinates (UTM, ~1e6 m) keep their millimetres in f32. Every
    /// library function that takes a cloud works, and answers, in the
    /// relative frame; a caller that writes points adds the origin back
    /// (`pss_io::sink::open_at`, `pss_io::meshio::write_mesh_at`).
    pub origin: [f64; 3],
    pub nrm: Option<Vec<[f32; 3]>>,
    pub color: Option<Vec<[u8; 3]>>,
    /// Splat radii, when the file has them (a surfel PLY's `radius`).
    pub radius: Option<Vec<f32>>,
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
        self.push_with_radius(p, n, c, None)
    }

    /// [`Self::push`] with a splat radius.
    pub fn push_with_radius(
        &mut self,
        p: [f32; 3],
        n: Option<[f32; 3]>,
        c: Option<[u8; 3]>,
        r: Option<f32>,
    ) {
        if !p.iter().all(|x| x.is_finite()) {
            self.dropped_nan += 1;
            return;
        }
        self.pos.push(p);
        if let (Some(v), Some(n)) = (self.nrm.as_mut(), n) {
            let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
            v.push(if len.is_finite() && len > 0.0 {
                n.map(|x| x / len)
            } else {
                [0.0; 3]
            });
        }
        if let (Some(v), Some(c)) = (self.color.as_mut(), c) {
            v.push(c);
        }
        if let (Some(v), Some(r)) = (self.radius.as_mut(), r) {
            v.push(if r.is_finite() && r > 0.0 { r } else { 0.0 });
        }
    }
}
