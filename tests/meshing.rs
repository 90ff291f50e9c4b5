//! The PSS mesher: local Delaunay umbrellas that agree. On analytic sphere
//! and torus volumes the mesh is closed or nearly so, consistently oriented,
//! free of degenerate triangles, and its vertices lie within the
//! extraction's error of the surface.

use pss::meshing::mesh_points;
use pss::{extract, Backend, ExtractOptions};
use pss_core::synth::{Shape, Spec};
use pss_tests::backends;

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

/// The implicit mesher (issue 15) on real scans and an analytic torus cloud:
/// closed, manifold, oriented, one piece, nothing degenerate, the Euler
/// characteristic of the object's genus (horse 0, kitten 1, torus 1), on the
/// CPU twin and every OpenCL device; the torus's vertices within 0.1 mean
/// spacings (RMS) of the true surface and its normals pointing out. The
/// local mesher left 1,434 boundary edges and 21 pieces on the horse.
/// The horse at a tenth of its vertices (4,851 samples): its legs are
/// thinner than the balls, whose fits then had arbitrary normals: 690
/// boundary edges, the vertices 1.26 mean spacings (RMS) from the horse's
/// mesh. Thin parts shrink their fits' h and supports under adaptive h
/// (`pss::project::bend_ratios`): 151 edges, 0.83 spacings; 346 since
/// three borders whose every fill crosses the surface stay open (session 16;
/// they were filled through it).
#[test]
fn a_sparse_scan_of_thin_legs_meshes_closer_to_its_surface() {
    use pss::meshing::{implicit_mesh, ImplicitOptions};
    let (_, _, bvh, cloud) = pss_tests::thinned_horse(10, 3);
    let opts = ImplicitOptions {
        adaptive: true,
        ..Default::default()
    };
    for backend in backends() {
        let dev = backend.device();
        let (m, st) = implicit_mesh(&cloud, &opts, &backend, &|_, _, _| {}).unwrap();
        let q = m.quality();
        let at = format!("{dev}: {q:?} {st:?}");
        assert!(st.bent * 10 >= cloud.len(), "{at}: thin parts found");
        assert_eq!(q.components, 1, "{at}");
        assert!(q.edges.boundary <= 400, "{at}: boundary edges");
        assert_eq!(q.self_intersecting, 0, "{at}: faces cross");
        let spacing = st.h / pss::project::H_PER_SPACING;
        let far = (8.0 * spacing) as f32;
        let d2: f64 = m
            .pos
            .iter()
            .map(|&v| bvh.distance(v, far).unwrap_or(far) as f64 / spacing)
            .map(|d| d * d)
            .sum();
        let rms = (d2 / m.pos.len() as f64).sqrt();
        assert!(
            rms <= 1.0,
            "{at}: vertices {rms} mean spacings from the mesh (RMS)"
        );
    }
}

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
    // Euler characteristic 2 - 2 g, genus 1
    let mut cases = vec![("torus".to_string(), torus, 0i64)];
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
            // closed, and no faces crossing (Open3D's watertightness): the
            // horse's hoof soles are filled around the walls beside them
            // (ear clipping crossed them: 36 pairs of 158,274 faces)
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
            // --adaptive-h on a scan sampled alike everywhere: the same
            // topology (each sample's own ratio made the horse Euler -2)
            if name.starts_with("horse") && dev.contains("Portable") {
                let opts = ImplicitOptions {
                    adaptive: true,
                    ..Default::default()
                };
                let (ma, _) = implicit_mesh(cloud, &opts, &backend, &|_, _, _| {}).unwrap();
                let qa = ma.quality();
                assert!(
                    qa.is_watertight() && qa.euler == *euler,
                    "{name} adaptive on {dev}: {qa:?}"
                );
            }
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

/// What scans bring (the first user's report): three stray points far out,
/// every point given three times, and an open flat sheet. The sphere stays
/// one closed piece (the strays made the grid 40 units wide: 530 vertices
/// and 317 boundary edges; the copies cut the neighbour graph apart: 366
/// boundary edges), and the sheet stays an open disc (Euler 1) with its
/// points inside it (a start of the normal's power iteration in the plane
/// never turned to the plane's normal: walls instead of a sheet).
#[test]
fn implicit_mesher_ignores_strays_and_repeats_and_keeps_sheets_open() {
    use pss::meshing::{implicit_mesh, ImplicitOptions};
    let fib = |n: usize| -> Vec<[f32; 3]> {
        (0..n)
            .map(|i| {
                let z = 1.0 - 2.0 * (i as f32 + 0.5) / n as f32;
                let r = (1.0 - z * z).sqrt();
                let a = i as f32 * 2.399_963;
                [r * a.cos(), r * a.sin(), z]
            })
            .collect()
    };
    let cloud_of = |pos: &[[f32; 3]]| {
        let mut c = pss_core::Cloud::default();
        for p in pos {
            c.push(*p, None, None);
        }
        c
    };
    let sphere = fib(4000);
    let mut stray = sphere.clone();
    stray.extend([[40.0, 0.0, 0.0], [0.0, -40.0, 3.0], [20.0, 30.0, -40.0]]);
    let tripled: Vec<[f32; 3]> = sphere.iter().flat_map(|p| [*p, *p, *p]).collect();
    let opts = ImplicitOptions::default();
    let (base, _) = implicit_mesh(&cloud_of(&sphere), &opts, &Backend::Cpu, &|_, _, _| {}).unwrap();
    for (name, pos) in [("strays", &stray), ("tripled", &tripled)] {
        let (m, st) = implicit_mesh(&cloud_of(pos), &opts, &Backend::Cpu, &|_, _, _| {}).unwrap();
        let q = m.quality();
        assert!(
            q.is_watertight() && q.components == 1 && q.euler == 2,
            "{name}: {q:?} {st:?}"
        );
        let ratio = m.pos.len() as f64 / base.pos.len() as f64;
        assert!(
            (0.9..1.1).contains(&ratio),
            "{name}: {} vertices against {}",
            m.pos.len(),
            base.pos.len()
        );
        if name == "strays" {
            assert_eq!(st.strays, 3, "{st:?}");
        }
        // a closed surface has no border to peel from
        assert_eq!(st.peeled, 0, "{name}: {st:?}");
    }
    // a flat 60 x 60 lattice: an open disc, its vertices on the plane
    let plane: Vec<[f32; 3]> = (0..3600)
        .map(|i| [(i % 60) as f32 * 0.1, (i / 60) as f32 * 0.1, 0.0])
        .collect();
    let (m, st) = implicit_mesh(&cloud_of(&plane), &opts, &Backend::Cpu, &|_, _, _| {}).unwrap();
    let q = m.quality();
    assert_eq!(
        (q.components, q.euler, q.edges.non_manifold),
        (1, 1, 0),
        "{q:?} {st:?}"
    );
    assert!(q.edges.boundary > 0, "an open sheet keeps its border");
    // on the plane, reaching at most 2 spacings (0.1) past the lattice's
    // border (the band reached 4: its faces past the data are peeled)
    assert!(st.peeled > 0, "{st:?}");
    // peeling leaves no corner joined by a vertex alone
    assert_eq!(q.non_manifold_vertices, 0, "{q:?}");
    for p in &m.pos {
        assert!(
            p[2].abs() < 0.01 && p[0] > -0.2 && p[0] < 6.1 && p[1] > -0.2 && p[1] < 6.1,
            "vertex {p:?} off the sheet"
        );
    }
    // and covering it: vertices inside every 0.5 x 0.5 square of the lattice
    for cy in 0..11 {
        for cx in 0..11 {
            let (x0, y0) = (cx as f32 * 0.5 + 0.2, cy as f32 * 0.5 + 0.2);
            assert!(
                m.pos
                    .iter()
                    .any(|p| p[0] >= x0 && p[0] < x0 + 0.5 && p[1] >= y0 && p[1] < y0 + 0.5),
                "no vertex near ({x0}, {y0}): the sheet has a hole"
            );
        }
    }
}

/// Objects far apart in one cloud (three copies of the kitten scan, 100
/// of its sizes apart along each axis) mesh each at the cell asked for:
/// one box over all of them would need 10^11 grid vertices, so it was
/// coarsened until the kitten vanished ("all points dropped", exit 2).
#[test]
fn implicit_mesher_meshes_far_apart_objects_at_full_resolution() {
    use pss::meshing::{implicit_mesh, ImplicitOptions};
    let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../data/cache/kitten_5210p_normals.xyz");
    let mut one = pss_io::cloud::read(&p).unwrap();
    one.nrm = None;
    let (lo, hi) = pss::render::bounds(&one.pos);
    let size = (0..3).map(|a| hi[a] - lo[a]).fold(0.0f32, f32::max);
    let mut three = pss_core::Cloud::default();
    for shift in [[0.0, 0.0, 0.0], [100.0, 0.0, 0.0], [0.0, 100.0, 100.0]] {
        for q in &one.pos {
            three.push([0, 1, 2].map(|a| q[a] + shift[a] * size), None, None);
        }
    }
    let opts = ImplicitOptions::default();
    let (m1, _) = implicit_mesh(&one, &opts, &Backend::Cpu, &|_, _, _| {}).unwrap();
    let (m3, st) = implicit_mesh(&three, &opts, &Backend::Cpu, &|_, _, _| {}).unwrap();
    let q = m3.quality();
    let at = format!("{q:?} {st:?}");
    assert_eq!(st.cell_spacings, opts.cell, "{at}: the grid was coarsened");
    assert_eq!(q.components, 3, "{at}");
    assert_eq!(q.edges.boundary, 0, "{at}");
    assert_eq!(q.edges.non_manifold, 0, "{at}");
    // genus 1 each: Euler characteristic 0 + 0 + 0
    assert_eq!(q.euler, 0, "{at}");
    // each copy about as many vertices as the kitten alone (the lattice
    // falls differently on each: 2-3% more or fewer)
    let (n1, n3) = (m1.pos.len() as f64, m3.pos.len() as f64);
    assert!(
        (n3 / (3.0 * n1) - 1.0).abs() < 0.05,
        "{n3} vertices against 3 x {n1}"
    );
}

/// Issue 15: one cloud of two scans sampled at different densities side by
/// side: the horse's vertices and the kitten scan scaled so that its mean
/// spacing is sqrt(10) (10x sparser in density), 10 (100x) and 1/sqrt(10)
/// times the horse's. Each object meshes at its own spacing: closed,
/// manifold, consistently oriented, one component each, the Euler
/// characteristic each has alone (horse 2, kitten 0). With one global cell
/// and h (the horse's): at sqrt(10) the horse's genus changed (Euler 0), at
/// 10 the kitten came out in 5,360 components (5,255 bubbles around its
/// samples, 5,020 boundary edges), at 1/sqrt(10) and below the kitten was
/// meshed coarser than its sampling (at 1/10: 338 faces, its handle lost).
#[test]
fn implicit_mesher_meshes_objects_of_different_densities_each_at_its_own_scale() {
    use pss::meshing::{implicit_mesh, ImplicitOptions};
    let cache = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/cache");
    let read = |name: &str| {
        let p = cache.join(name);
        assert!(p.exists(), "{} missing: run data/fetch.sh", p.display());
        let mut c = pss_io::cloud::read(&p).unwrap();
        c.nrm = None;
        c
    };
    let (horse, kitten) = (read("horse_48485v.ply"), read("kitten_5210p_normals.xyz"));
    let sh = pss::project::mean_spacing(&horse.pos).unwrap() as f32;
    let sk = pss::project::mean_spacing(&kitten.pos).unwrap() as f32;
    let (hlo, hhi) = pss::render::bounds(&horse.pos);
    let (klo, khi) = pss::render::bounds(&kitten.pos);
    for spacing in [10f32.sqrt(), 10.0, 10f32.sqrt().recip()] {
        // the kitten scaled to `spacing` x the horse's mean spacing, its box
        // to the right of the horse's with a gap of a quarter of the wider one
        let s = spacing * sh / sk;
        let width = (hhi[0] - hlo[0]).max(s * (khi[0] - klo[0]));
        let split = hhi[0] + 0.125 * width;
        let shift = [
            hhi[0] + 0.25 * width - s * klo[0],
            0.5 * (hlo[1] + hhi[1]) - s * 0.5 * (klo[1] + khi[1]),
            0.5 * (hlo[2] + hhi[2]) - s * 0.5 * (klo[2] + khi[2]),
        ];
        let mut both = horse.clone();
        for q in &kitten.pos {
            both.push([0, 1, 2].map(|a| s * q[a] + shift[a]), None, None);
        }
        let t = std::time::Instant::now();
        let (m, st) = implicit_mesh(
            &both,
            &ImplicitOptions::default(),
            &Backend::Cpu,
            &|_, _, _| {},
        )
        .unwrap();
        let q = m.quality();
        let at = format!(
            "kitten at {spacing} x the horse's spacing ({:.1} s): {q:?} {st:?}",
            t.elapsed().as_secs_f64()
        );
        eprintln!("{at}");
        // each object's faces (by side of the gap) on their own
        for (name, left, euler) in [("horse", true, 2i64), ("kitten", false, 0)] {
            let part = pss_core::mesh::Mesh {
                pos: m.pos.clone(),
                nrm: m.nrm.clone(),
                tri: m
                    .tri
                    .iter()
                    .filter(|t| (m.pos[t[0] as usize][0] < split) == left)
                    .copied()
                    .collect(),
            };
            let qp = part.quality();
            let at = format!("{name}: {qp:?}; {at}");
            assert_eq!(qp.edges.boundary, 0, "{at}");
            assert_eq!(qp.edges.non_manifold, 0, "{at}");
            assert_eq!(qp.edges.inconsistent, 0, "{at}");
            assert_eq!(qp.components, 1, "{at}");
            assert_eq!(qp.euler, euler, "{at}");
        }
    }
}

/// Open scans and the decimated dragon came out inside out (every face
/// turned in: signed volumes of -1.73 for an open cylinder, -0.35 for a
/// bowl, -0.00049 for the dragon): a piece whose mesh encloses a negative
/// volume is turned, and its normals point out.
#[test]
fn implicit_meshes_face_out() {
    use pss::meshing::{implicit_mesh, ImplicitOptions};
    // an open cylinder, r = 0.5, 2 long, and a bowl (a hemisphere, r = 0.5)
    let mut cyl = pss_core::Cloud::default();
    let (nt, nz) = (89, 57);
    for a in 0..nt {
        for b in 0..nz {
            let t = a as f32 / nt as f32 * std::f32::consts::TAU;
            cyl.push(
                [
                    0.5 * t.cos(),
                    0.5 * t.sin(),
                    -1.0 + 2.0 * b as f32 / (nz - 1) as f32,
                ],
                None,
                None,
            );
        }
    }
    let mut bowl = pss_core::Cloud::default();
    let n = 2500;
    for i in 0..n {
        let phi = (1.0 - 2.0 * (i as f64 + 0.5) / n as f64).acos();
        let th = std::f64::consts::PI * (1.0 + 5f64.sqrt()) * (i as f64 + 0.5);
        let p = [th.cos() * phi.sin(), th.sin() * phi.sin(), phi.cos()].map(|x| 0.5 * x as f32);
        if p[2] < 0.0 {
            bowl.push(p, None, None);
        }
    }
    let cache = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/cache");
    let dragon = pss_io::cloud::read(&cache.join("dragon_vrip_res4_5205v.ply.gz")).unwrap();
    let backend = backends().into_iter().next().unwrap();
    for (name, cloud) in [("cylinder", &cyl), ("bowl", &bowl), ("dragon", &dragon)] {
        let (m, st) =
            implicit_mesh(cloud, &ImplicitOptions::default(), &backend, &|_, _, _| {}).unwrap();
        let v = pss_core::mesh::signed_volume(&m);
        assert!(v > 0.0, "{name}: signed volume {v} ({st:?})");
        if name != "dragon" {
            // away from the axis (the cylinder's side, the bowl's wall)
            let out = m
                .pos
                .iter()
                .zip(&m.nrm)
                .filter(|(p, _)| p[2].abs() < 0.8 && (name == "cylinder" || p[2] < -0.1))
                .map(|(p, n)| {
                    let c = if name == "cylinder" {
                        [0.0, 0.0, p[2]]
                    } else {
                        [0.0; 3]
                    };
                    (0..3).map(|a| (p[a] - c[a]) * n[a]).sum::<f32>() > 0.0
                })
                .fold((0, 0), |(o, t), x| (o + x as usize, t + 1));
            assert!(
                out.0 * 100 >= 99 * out.1,
                "{name}: {} of {} normals point out",
                out.0,
                out.1
            );
        }
    }
}

/// `--max-hole` is the border's length in mean spacings (it was its edge
/// count times the cell, about 1.6x the length: a sphere's 30-degree cap,
/// a border of about 90 spacings, stayed open at the default 128), and a
/// border whose fill would cross the surface stays open (a torus without
/// its outer band: a flat fill of either border cuts through the inner
/// wall; it was filled with 601 crossing pairs), each counted.
#[test]
fn hole_fills_follow_the_border_length_and_cross_nothing() {
    use pss::meshing::{implicit_mesh, ImplicitOptions};
    let fib = |n: usize, keep: &dyn Fn([f32; 3]) -> bool| {
        let mut c = pss_core::Cloud::default();
        for i in 0..n {
            let phi = (1.0 - 2.0 * (i as f64 + 0.5) / n as f64).acos();
            let th = std::f64::consts::PI * (1.0 + 5f64.sqrt()) * (i as f64 + 0.5);
            let p = [th.cos() * phi.sin(), th.sin() * phi.sin(), phi.cos()].map(|x| x as f32);
            if keep(p) {
                c.push(p, None, None);
            }
        }
        c
    };
    let cap = fib(10000, &|p| p[2] < 30f32.to_radians().cos());
    // a torus R = 1, r = 0.35 without the band |v| < 25 degrees outside
    let mut band = pss_core::Cloud::default();
    let (nu, nv) = (179, 62);
    for a in 0..nu {
        for b in 0..nv {
            let (u, v) = (
                a as f32 / nu as f32 * std::f32::consts::TAU,
                b as f32 / nv as f32 * std::f32::consts::TAU,
            );
            if v.cos() > 25f32.to_radians().cos() {
                continue;
            }
            let rr = 1.0 + 0.35 * v.cos();
            band.push([rr * u.cos(), rr * u.sin(), 0.35 * v.sin()], None, None);
        }
    }
    let backend = backends().into_iter().next().unwrap();
    let run = |c: &pss_core::Cloud, max_hole: f64| {
        let opts = ImplicitOptions {
            max_hole,
            ..Default::default()
        };
        let (m, st) = implicit_mesh(c, &opts, &backend, &|_, _, _| {}).unwrap();
        (m.quality(), st)
    };
    let (q, st) = run(&cap, 128.0);
    assert!(
        q.is_watertight() && st.holes == 1 && st.open_long == 0,
        "{q:?} {st:?}"
    );
    let (q, st) = run(&cap, 45.0);
    assert!(
        q.edges.boundary > 0 && st.holes == 0 && st.open_long == 1,
        "{q:?} {st:?}"
    );
    let (q, st) = run(&band, 100_000.0);
    assert_eq!(q.self_intersecting, 0, "{q:?} {st:?}");
    assert!(
        st.open_crossing >= 1 && q.edges.boundary > 0,
        "{q:?} {st:?}"
    );
}

/// A hollow ball's two walls (spheres of radii 1 and 0.75, about 5 spacings
/// apart, no normals given): two components, the inner one facing its
/// cavity (negative volume) and every vertex on one of the walls. With both
/// walls facing out, the signed field changed sign half way between them
/// and a third surface came out between them.
#[test]
fn nested_walls_face_their_cavity_and_add_no_surface() {
    use pss::meshing::{implicit_mesh, ImplicitOptions};
    let mut cloud = pss_core::Cloud::default();
    for (r, n) in [(1.0f64, 6000), (0.75, 3375)] {
        for i in 0..n {
            let z = 1.0 - 2.0 * (i as f64 + 0.5) / n as f64;
            let t = std::f64::consts::PI * (3.0 - 5f64.sqrt()) * i as f64;
            let q = (1.0 - z * z).sqrt();
            cloud.push(
                [q * t.cos(), q * t.sin(), z].map(|x| (r * x) as f32),
                None,
                None,
            );
        }
    }
    let backend = backends().into_iter().next().unwrap();
    let (m, st) =
        implicit_mesh(&cloud, &ImplicitOptions::default(), &backend, &|_, _, _| {}).unwrap();
    let piece = m.vertex_pieces();
    let mut parts: std::collections::BTreeMap<u32, (usize, f64, f64)> = Default::default();
    for t in &m.tri {
        let [a, b, c] = t.map(|v| glam::DVec3::from(m.pos[v as usize].map(|x| x as f64)));
        parts.entry(piece[t[0] as usize]).or_default().1 += a.dot(b.cross(c)) / 6.0;
    }
    for (v, p) in m.pos.iter().enumerate() {
        let r = glam::Vec3::from(*p).length() as f64;
        let e = parts.entry(piece[v]).or_default();
        e.0 += 1;
        e.2 += r;
        assert!(
            (r - 1.0).abs() < 0.03 || (r - 0.75).abs() < 0.03,
            "vertex {v} at r = {r}: on neither wall ({st:?})"
        );
    }
    let mut found: Vec<(f64, f64)> = parts
        .values()
        .map(|&(n, vol, r)| (r / n as f64, vol))
        .collect();
    found.sort_by(|a, b| a.0.total_cmp(&b.0));
    assert_eq!(
        found.len(),
        2,
        "components (mean radius, volume): {found:?}"
    );
    let ball = |r: f64| 4.0 / 3.0 * std::f64::consts::PI * r.powi(3);
    assert!(
        (found[0].1 + ball(0.75)).abs() < 0.05 * ball(0.75),
        "the inner wall faces its cavity: {found:?}"
    );
    assert!(
        (found[1].1 - ball(1.0)).abs() < 0.05 * ball(1.0),
        "the outer wall faces out: {found:?}"
    );
    assert_eq!(st.extra_components, 0, "two walls, two parts: {st:?}");
}
