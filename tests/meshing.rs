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

fn backends() -> Vec<Backend> {
    let mut b = vec![Backend::Cpu];
    b.extend(
        pss_tests::runtimes()
            .into_iter()
            .map(|r| Backend::OpenCl(Box::new(r))),
    );
    b
}

/// The implicit mesher (issue 15) on real scans and an analytic torus cloud:
/// closed, manifold, oriented, one piece, nothing degenerate, the Euler
/// characteristic of the object's genus (horse 0, kitten 1, torus 1), on the
/// CPU twin and every OpenCL device; the torus's vertices within 0.1 mean
/// spacings (RMS) of the true surface and its normals pointing out. The
/// local mesher left 1,434 boundary edges and 21 pieces on the horse.
#[test]
fn implicit_meshes_of_clouds_are_watertight_with_the_right_genus() {
    use pss::meshing::{implicit_mesh, ImplicitOptions};
    let cache = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/cache");
    // a torus cloud (R = 3, r = 1) sampled about every 0.05
    let mut torus = pss_core::Cloud::default();
    let (big, small) = (3.0f32, 1.0f32);
    for a in 0..380 {
        for b in 0..126 {
            let (u, v) = (
                (a as f32 + 0.5 * (b % 2) as f32) / 380.0 * std::f32::consts::TAU,
                b as f32 / 126.0 * std::f32::consts::TAU,
            );
            let rr = big + small * v.cos();
            torus.push([rr * u.cos(), rr * u.sin(), small * v.sin()], None, None);
        }
    }
    let mut cases = vec![("torus".to_string(), torus, 2i64 - 2 * 1)];
    for (name, genus) in [("horse_48485v.ply", 0i64), ("kitten_5210p_normals.xyz", 1)] {
        let p = cache.join(name);
        assert!(p.exists(), "{} missing: run data/fetch.sh", p.display());
        let mut c = pss_io::cloud::read(&p).unwrap();
        c.nrm = None;
        cases.push((name.to_string(), c, 2 - 2 * genus));
    }
    for backend in backends() {
        let dev = backend.device();
        for (name, cloud, euler) in &cases {
            let (m, st) =
                implicit_mesh(cloud, &ImplicitOptions::default(), &backend, &|_, _, _| {}).unwrap();
            let q = m.quality();
            let at = format!("{name} on {dev}: {q:?} {st:?}");
            assert!(q.is_watertight(), "{at}");
            assert_eq!(q.components, 1, "{at}");
            assert_eq!(q.euler, *euler, "{at}");
            assert!(
                m.pos
                    .iter()
                    .chain(&m.nrm)
                    .all(|v| v.iter().all(|x| x.is_finite())),
                "{at}: NaN"
            );
            assert!(
                st.unprojected * 100 <= 3 * m.pos.len(),
                "{at}: most vertices lie on the PSS"
            );
            if name == "torus" {
                let spacing = 0.05;
                let (mut d2, mut outward) = (0.0f64, 0usize);
                for (p, n) in m.pos.iter().zip(&m.nrm) {
                    let r = (p[0] * p[0] + p[1] * p[1]).sqrt();
                    let out = [p[0] - big * p[0] / r, p[1] - big * p[1] / r, p[2]];
                    let d = (out[0] * out[0] + out[1] * out[1] + out[2] * out[2]).sqrt() - small;
                    d2 += (d as f64 / spacing).powi(2);
                    outward += (out[0] * n[0] + out[1] * n[1] + out[2] * n[2] > 0.0) as usize;
                }
                let rms = (d2 / m.pos.len() as f64).sqrt();
                assert!(rms < 0.1, "{at}: RMS {rms} spacings off the torus");
                assert_eq!(outward, m.pos.len(), "{at}: normals point out");
            }
        }
    }
}
