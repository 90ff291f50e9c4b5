//! Accuracy of the extraction on analytic volumes (issue: extraction).
//! Distances in voxel units; marching-cubes vertices of the same volume as the
//! baseline, computed here too.

use pss::{extract, Backend, ExtractOptions, Stage};
use pss_core::synth::{Shape, Spec};
use pss_core::{mc, Volume};
use pss_tests::{errors, rms_of, runtimes};

/// The CPU reference and every OpenCL device.
fn backends() -> Vec<Backend> {
    let mut b = vec![Backend::Cpu];
    b.extend(runtimes().into_iter().map(|r| Backend::OpenCl(Box::new(r))));
    b
}

fn run(vol: &Volume, stage: Stage, backend: &Backend) -> pss_core::PointSet {
    let mut o = ExtractOptions::iso(127.5);
    o.stage = stage;
    extract(vol, &o, backend, &|_, _, _| {}).unwrap().points
}

fn report(name: &str, spec: &Spec, backend: &Backend) -> [(f64, f64, f64); 2] {
    let vol = spec.sample();
    let pred = run(&vol, Stage::Predictor, backend);
    let corr = run(&vol, Stage::Corrector, backend);
    let ep = errors(spec, &pred, 1.0);
    let ec = errors(spec, &corr, 1.0);
    let mcv = rms_of(spec, &mc::edge_vertices(&vol, 127.5), 1.0);
    eprintln!(
        "{name} noise {:.2}: predictor rms {:.4} p95n {:.2}deg ({} pts) | corrector rms {:.4} p95n {:.2}deg ({} pts) | MC rms {mcv:.4}",
        spec.noise,
        ep.0,
        ep.2,
        pred.len(),
        ec.0,
        ec.2,
        corr.len()
    );
    [ep, ec]
}

#[test]
fn clean_sphere_and_torus() {
    for backend in backends() {
        for shape in [Shape::Sphere, Shape::Torus] {
            let spec = Spec::cube(shape, 48);
            let [p, c] = report(
                &format!("{shape:?} on {}", backend.device()),
                &spec,
                &backend,
            );
            assert!(
                p.0 <= 0.1 && c.0 <= 0.1,
                "{shape:?}: rms predictor {} corrector {} > 0.1 voxel",
                p.0,
                c.0
            );
            assert!(
                p.2 <= 10.0 && c.2 <= 10.0,
                "{shape:?}: normal p95 predictor {} corrector {} > 10 deg",
                p.2,
                c.2
            );
        }
    }
}

#[test]
fn noisy_sphere_and_torus() {
    for backend in backends() {
        for shape in [Shape::Sphere, Shape::Torus] {
            let spec = Spec {
                noise: 0.08,
                seed: 3,
                ..Spec::cube(shape, 48)
            };
            let vol = spec.sample();
            let mcv = rms_of(&spec, &mc::edge_vertices(&vol, 127.5), 1.0);
            let [p, c] = report(
                &format!("{shape:?} on {}", backend.device()),
                &spec,
                &backend,
            );
            assert!(
                c.0 <= 0.5 * mcv,
                "{shape:?}: corrector rms {} > half of marching cubes {mcv}",
                c.0
            );
            assert!(
                c.0 <= p.0 * 1.02,
                "{shape:?}: corrector rms {} worse than predictor {}",
                c.0,
                p.0
            );
            // the corrector's normals stay within 10% of the predictor's (the
            // distance band's weights leave it 5% behind on the noisy sphere)
            // and within the 5 degrees the extraction promises
            assert!(
                c.2 <= p.2 * 1.10 && c.2 <= 5.0,
                "{shape:?}: corrector normal p95 {} worse than predictor {}",
                c.2,
                p.2
            );
        }
    }
}

#[test]
fn strong_noise_keeps_the_candidates_on_the_surface() {
    // Gaussian noise of 12% of the range, unquantised: min..max of the volume
    // doubles, and a candidate band taken from it lets the background in
    // (37% of the points more than a voxel off, RMS 8.9 voxels, before
    // `Volume::signal_range`)
    for backend in backends() {
        let spec = Spec {
            noise: 0.12,
            seed: 5,
            dtype: pss_core::DType::F32,
            ..Spec::cube(Shape::Sphere, 48)
        };
        let vol = spec.sample();
        let (lo, hi) = vol.value_range().unwrap();
        assert!(
            hi - lo > 1.6 * 255.0,
            "the noise widens min..max: {lo}..{hi}"
        );
        let (slo, shi) = vol.signal_range().unwrap();
        assert!(
            ((shi - slo) / 255.0 - 1.0).abs() < 0.2,
            "signal range {slo}..{shi}"
        );
        let pts = run(&vol, Stage::Predictor, &backend);
        let far = pts
            .pos
            .iter()
            .filter(|p| {
                let q = [p[0] as f64, p[1] as f64, p[2] as f64];
                spec.signed_distance(q).unwrap().abs() > 1.0
            })
            .count();
        let (rms, _, _) = errors(&spec, &pts, 1.0);
        let mcv = rms_of(&spec, &mc::edge_vertices(&vol, 127.5), 1.0);
        eprintln!(
            "12% noise on {}: {} points, {far} beyond a voxel, rms {rms:.3} (marching cubes {mcv:.3})",
            backend.device(),
            pts.len()
        );
        assert!(
            far * 100 <= pts.len(),
            "{far} of {} points beyond a voxel",
            pts.len()
        );
        assert!(rms <= 0.6 * mcv, "rms {rms} against marching cubes {mcv}");
    }
}

/// Positions in voxel units of an extraction, in candidate order.
fn voxel_points(vol: &Volume, backend: &Backend) -> Vec<[f64; 3]> {
    let pts = run(vol, Stage::Corrector, backend);
    pts.pos
        .iter()
        .map(|p| [0, 1, 2].map(|a| (p[a] as f64 - vol.origin[a]) / vol.spacing[a]))
        .collect()
}

#[test]
fn scaling_by_1e3_and_1e_minus_3_gives_the_same_voxel_points() {
    let spec = Spec {
        noise: 0.04,
        ..Spec::cube(Shape::Torus, 40)
    };
    let base = spec.sample();
    for backend in backends() {
        let want = voxel_points(&base, &backend);
        for scale in [1e3, 1e-3, 1024.0] {
            let mut v = base.clone();
            v.spacing = v.spacing.map(|s| s * scale);
            v.origin = [5.0 * scale, -2.0 * scale, 1.0 * scale];
            let got = voxel_points(&v, &backend);
            let dev = backend.device();
            assert_eq!(got.len(), want.len(), "scale {scale} on {dev}: point count");
            let d: Vec<f64> = got
                .iter()
                .zip(&want)
                .map(|(a, b)| (0..3).map(|i| (a[i] - b[i]).abs()).fold(0.0, f64::max))
                .collect();
            let worst = d.iter().cloned().fold(0.0, f64::max);
            let loose = d.iter().filter(|&&x| x > 1e-3).count();
            eprintln!(
                "scale {scale} on {dev}: worst {worst:.2e} voxel, {loose} of {} beyond 1e-3",
                d.len()
            );
            if scale == 1024.0 {
                // a power of two scales every float exactly: nothing may change but the origin's rounding
                assert!(
                    worst < 1e-4,
                    "scale {scale} on {dev}: points differ by {worst} voxel"
                );
            } else {
                // rounding may tip Brent's search on a flat E(t) for a rare point
                assert!(
                    loose * 200 <= d.len(),
                    "scale {scale} on {dev}: {loose} points differ by > 1e-3 voxel"
                );
                assert!(
                    worst < 0.05,
                    "scale {scale} on {dev}: a point differs by {worst} voxel"
                );
            }
        }
    }
}

#[test]
fn anisotropic_spacing_keeps_the_accuracy() {
    // the same sphere sampled 1 x 1 x 1.5 in world units: errors in units of the finest spacing
    let spec = Spec {
        dims: [56, 56, 38],
        spacing: [1.0, 1.0, 1.5],
        ..Spec::cube(Shape::Sphere, 56)
    };
    for backend in backends() {
        let vol = spec.sample();
        let pts = run(&vol, Stage::Corrector, &backend);
        let (rms, _, p95n) = errors(&spec, &pts, 1.0);
        eprintln!(
            "anisotropic sphere on {}: rms {rms:.4} p95n {p95n:.2}",
            backend.device()
        );
        assert!(
            rms <= 0.1 && p95n <= 10.0,
            "anisotropic on {}: rms {rms} normal p95 {p95n}",
            backend.device()
        );
    }
}

#[test]
fn gradient_mode_finds_the_steepest_shell() {
    // the tanh profile is steepest exactly on the sphere
    let spec = Spec::cube(Shape::Sphere, 48);
    let vol = spec.sample();
    for backend in backends() {
        let mut o = ExtractOptions::iso(0.0);
        o.surface = pss::SurfaceOpt::Gradient(None);
        let pts = extract(&vol, &o, &backend, &|_, _, _| {}).unwrap().points;
        let (rms, _, p95n) = errors(&spec, &pts, 1.0);
        eprintln!(
            "gradient mode on {}: {} points, rms {rms:.4}, normal p95 {p95n:.2}",
            backend.device(),
            pts.len()
        );
        assert!(
            pts.len() > 1000 && rms <= 0.1 && p95n <= 10.0,
            "rms {rms} p95n {p95n}"
        );
    }
}

/// Thick slices (spacing 1, 1, 5: CT's 5 mm slices): no hole. A surface
/// parallel to the slices lies up to half a slice (1.46 voxels) from the
/// nearest one, where the first-order distance of both ends of a marching
/// cubes edge can exceed the distance band's 1 voxel: the sphere's caps had
/// no candidate there, holes 3.1 voxels wide. Every point of the exact sphere
/// now lies within 1.46 voxels of a point (the band takes the nearer end of
/// every edge that had none: `pss_core::weights`), half a slice.
#[test]
fn thick_slices_leave_no_holes() {
    let spec = Spec {
        dims: [64, 64, 14],
        spacing: [1.0, 1.0, 5.0],
        ..Spec::cube(Shape::Sphere, 64)
    };
    let vol = spec.sample();
    let unit = vol.voxel_unit();
    // the exact sphere: centred in the box, radius 0.3 of its smallest extent
    let ext = [0, 1, 2].map(|a| (spec.dims[a] - 1) as f64 * spec.spacing[a]);
    let c = ext.map(|e| e / 2.0);
    let r = 0.3 * ext.iter().cloned().fold(f64::INFINITY, f64::min);
    let m = 4000;
    let exact: Vec<[f64; 3]> = (0..m)
        .map(|i| {
            let z = 1.0 - (2 * i + 1) as f64 / m as f64;
            let s = (1.0 - z * z).sqrt();
            let a = i as f64 * 2.399_963_229_728_653;
            [c[0] + r * s * a.cos(), c[1] + r * s * a.sin(), c[2] + r * z]
        })
        .collect();
    assert!(spec.signed_distance(exact[0]).unwrap().abs() < 1e-9);
    for backend in backends() {
        // the command line's default: the corrector, then the refinement
        let mut o = ExtractOptions::iso(127.5);
        o.stage = Stage::Corrector;
        o.refine = Some(Default::default());
        let pts = extract(&vol, &o, &backend, &|_, _, _| {}).unwrap().points;
        let worst = exact
            .iter()
            .map(|q| {
                pts.pos
                    .iter()
                    .map(|p| (0..3).map(|a| (p[a] as f64 - q[a]).powi(2)).sum::<f64>())
                    .fold(f64::INFINITY, f64::min)
                    .sqrt()
                    / unit
            })
            .fold(0.0, f64::max);
        let (rms, _, _) = errors(&spec, &pts, unit);
        eprintln!(
            "thick slices on {}: {} points, widest gap {worst:.2} voxels, rms {rms:.4}",
            backend.device(),
            pts.len()
        );
        // the points of a candidate row lie a slice (2.92 voxels) apart on a
        // wall across the slices: half of it is no hole
        let slice = 5.0 / unit;
        assert!(
            worst < 0.6 * slice,
            "a hole of {worst} voxels on {}",
            backend.device()
        );
    }
}
