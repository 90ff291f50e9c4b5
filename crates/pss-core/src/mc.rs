//! Marching-cubes vertices: the crossings of the iso-value on the grid edges,
//! linearly interpolated. These are exactly the vertices a marching-cubes mesh
//! has, so their distance to the true surface is the classic baseline.

use crate::Volume;

/// Edge-crossing vertices (world units relative to the volume origin).
pub fn edge_vertices(vol: &Volume, iso: f32) -> Vec<[f64; 3]> {
    let [nx, ny, nz] = vol.dims;
    let sp = vol.spacing;
    let mut out = Vec::new();
    for k in 0..nz {
        for j in 0..ny {
            for i in 0..nx {
                let a = vol.data[vol.index(i, j, k)] - iso;
                let neighbours = [
                    (i + 1 < nx, (i + 1, j, k)),
                    (j + 1 < ny, (i, j + 1, k)),
                    (k + 1 < nz, (i, j, k + 1)),
                ];
                for (axis, (ok, (i2, j2, k2))) in neighbours.into_iter().enumerate() {
                    if !ok {
                        continue;
                    }
                    let b = vol.data[vol.index(i2, j2, k2)] - iso;
                    if !(a.is_finite() && b.is_finite()) || (a < 0.0) == (b < 0.0) {
                        continue;
                    }
                    let t = (a / (a - b)) as f64;
                    let mut p = [i as f64 * sp[0], j as f64 * sp[1], k as f64 * sp[2]];
                    p[axis] += t * sp[axis];
                    out.push(p);
                }
            }
        }
    }
    out
}
