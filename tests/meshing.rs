//! The PSS mesher: local Delaunay umbrellas that agree. On analytic sphere
//! and torus volumes the mesh is closed or nearly so, consistently oriented,
//! free of degenerate triangles, and its vertices lie within the
//! extraction's error of the surface.

use pss::meshing::mesh_points;
use pss::{extract, Backend, ExtractOptions};
use pss_core::synth::{Shape, Spec};

#[test]
fn sphere_and_torus_meshes_are_nearly_closed_and_oriented() {
    for shape in [Shape::Sphere, Shape::Torus] {
        let spec = Spec::cube(shape, 40);
        let vol = spec.sample();
        let pts = extract(
            &vol,
            &ExtractOptions::iso(127.5),
            &Backend::Cpu,
            &|_, _, _| {},
        )
        .unwrap()
        .points;
        let m = mesh_points(&pts).unwrap();
        let r = m.edge_report();
        let boundary = r.boundary as f64 / r.edges as f64;
        eprintln!(
            "{shape:?}: {} vertices, {} triangles, {r:?}, boundary fraction {:.4}",
            m.pos.len(),
            m.tri.len(),
            boundary
        );
        assert!(
            boundary < 0.01,
            "{shape:?}: boundary edge fraction {boundary}"
        );
        assert!(
            r.inconsistent * 1000 <= r.edges,
            "{shape:?}: {} inconsistently oriented edges",
            r.inconsistent
        );
        let mut worst: f64 = 0.0;
        for t in &m.tri {
            let [a, b, c] = t.map(|i| m.pos[i as usize]);
            let e1 = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
            let e2 = [c[0] - a[0], c[1] - a[1], c[2] - a[2]];
            let n = [
                e1[1] * e2[2] - e1[2] * e2[1],
                e1[2] * e2[0] - e1[0] * e2[2],
                e1[0] * e2[1] - e1[1] * e2[0],
            ];
            let area = 0.5 * (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
            assert!(
                area > 1e-4,
                "{shape:?}: degenerate triangle {t:?} (area {area})"
            );
            let v = m.nrm[t[0] as usize];
            assert!(
                n[0] * v[0] + n[1] * v[1] + n[2] * v[2] > 0.0,
                "{shape:?}: triangle {t:?} faces against its normals"
            );
        }
        for p in &m.pos {
            worst = worst.max(
                spec.signed_distance([p[0] as f64, p[1] as f64, p[2] as f64])
                    .unwrap()
                    .abs(),
            );
        }
        assert!(
            worst < 0.3,
            "{shape:?}: a vertex is {worst} voxels off the surface"
        );
    }
}
