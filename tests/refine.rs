//! The refinement on the field values (`--stage refine`, `kernels-cl/refine.cl`):
//! kernel against twin on every device, and its accuracy against the paper's
//! stages and marching cubes on analytic volumes of several smoothnesses,
//! spacings, types and noise levels. Distances in voxel units.

use pss::{extract, Backend, ExtractOptions, RefineOptions};
use pss_core::cpu::refine::Edge;
use pss_core::synth::{Profile, Shape, Spec};
use pss_core::{mc, weights, DType};
use pss_tests::{errors, rms_of, runtimes};

fn backends() -> Vec<Backend> {
    let mut b = vec![Backend::Cpu];
    b.extend(runtimes().into_iter().map(|r| Backend::OpenCl(Box::new(r))));
    b
}

fn options(refine: bool) -> ExtractOptions {
    ExtractOptions {
        refine: refine.then(RefineOptions::default),
        ..ExtractOptions::iso(127.5)
    }
}

/// rms, p99 and normal p95 of a set of points.
type Errors = (f64, f64, f64);

/// The errors of the corrector and of the refinement, MC's rms, and the points.
fn measure(spec: &Spec, backend: &Backend) -> (Errors, Errors, f64, usize) {
    let vol = spec.sample();
    let unit = vol.voxel_unit();
    let corr = extract(&vol, &options(false), backend, &|_, _, _| {}).unwrap();
    let refd = extract(&vol, &options(true), backend, &|_, _, _| {}).unwrap();
    let mcv = rms_of(spec, &mc::edge_vertices(&vol, 127.5), unit);
    (
        errors(spec, &corr.points, unit),
        errors(spec, &refd.points, unit),
        mcv,
        refd.stats.unrefined,
    )
}

fn case(shape: Shape, n: usize, spacing: [f64; 3], blur: f64, noise: f64, dtype: DType) -> Spec {
    Spec {
        spacing,
        blur,
        noise,
        dtype,
        seed: 11,
        ..Spec::cube(shape, n)
    }
}

#[test]
fn refinement_beats_the_corrector_and_marching_cubes_on_clean_volumes() {
    let aniso = [1.0, 1.0, 1.6];
    let thick = [0.5, 0.5, 1.25];
    let iso = [1.0; 3];
    for (name, spec) in [
        (
            "sphere blur 2 u8",
            case(Shape::Sphere, 48, iso, 2.0, 0.0, DType::U8),
        ),
        (
            "torus blur 0.7 u8",
            case(Shape::Torus, 56, iso, 0.7, 0.0, DType::U8),
        ),
        (
            "torus blur 4 f32",
            case(Shape::Torus, 56, iso, 4.0, 0.0, DType::F32),
        ),
        (
            "torus blur 2 aniso u8",
            case(Shape::Torus, 56, aniso, 2.0, 0.0, DType::U8),
        ),
        // slices 2.5x the pixels (a CT of 0.5 mm pixels, 1.25 mm slices):
        // with h = 1.25 voxels the fit's ball held two slices where it sat
        // between them, and 11% of the points were left unrefined
        (
            "torus blur 4 thick slices f32",
            case(Shape::Torus, 64, thick, 4.0, 0.0, DType::F32),
        ),
        (
            "sphere blur 4 thick slices u8",
            case(Shape::Sphere, 64, thick, 4.0, 0.0, DType::U8),
        ),
    ] {
        for backend in backends() {
            let (c, r, mcv, unrefined) = measure(&spec, &backend);
            eprintln!(
                "{name} on {}: corrector rms {:.4} p95n {:.2} | refine rms {:.4} p99 {:.4} p95n {:.2} (unrefined {unrefined}) | MC rms {mcv:.4}",
                backend.device(), c.0, c.2, r.0, r.1, r.2
            );
            assert!(r.0 <= 0.02, "{name}: refined rms {} > 0.02 voxel", r.0);
            assert!(
                r.0 <= mcv,
                "{name}: refined rms {} above marching cubes' {mcv}",
                r.0
            );
            assert!(
                r.0 < 0.5 * c.0,
                "{name}: refined rms {} not below half the corrector's {}",
                r.0,
                c.0
            );
            assert!(r.2 <= 1.0, "{name}: normal p95 {} > 1 degree", r.2);
            assert_eq!(unrefined, 0, "{name}");
        }
    }
}

#[test]
fn refinement_on_noisy_volumes() {
    let iso = [1.0; 3];
    for (name, spec) in [
        (
            "sphere blur 2 noise 5% u8",
            case(Shape::Sphere, 48, iso, 2.0, 0.05, DType::U8),
        ),
        (
            "torus blur 3 noise 8% f32",
            case(Shape::Torus, 56, iso, 3.0, 0.08, DType::F32),
        ),
    ] {
        let (c, r, mcv, dropped) = measure(&spec, &Backend::Cpu);
        eprintln!(
            "{name}: corrector rms {:.4} p95n {:.2} | refine rms {:.4} p99 {:.4} p95n {:.2} (unrefined {dropped}) | MC rms {mcv:.4}",
            c.0, c.2, r.0, r.1, r.2
        );
        assert!(
            r.0 <= 0.35 * mcv,
            "{name}: refined rms {} > 0.35 x marching cubes {mcv}",
            r.0
        );
        assert!(
            r.0 < c.0,
            "{name}: refined rms {} not below the corrector's {}",
            r.0,
            c.0
        );
        assert!(r.2 <= 5.0, "{name}: normal p95 {} > 5 degrees", r.2);
    }
}

/// Smooth volumes (edges of 2-4 voxels), where the fit's bend and cubic
/// terms and the wider windows they allow pay (docs/ALGORITHM.md section
/// 4b, session 19): clean, a tenth of marching cubes' RMS; at 3% noise a
/// quarter, the target (session 18's quadric: 0.38x clean, 0.31x
/// and 0.33x noisy on these volumes).
#[test]
fn smooth_volumes_beat_marching_cubes_by_far() {
    let iso = [1.0; 3];
    for (name, spec, share) in [
        (
            "sphere blur 4 clean",
            case(Shape::Sphere, 64, iso, 4.0, 0.0, DType::F32),
            0.1,
        ),
        (
            "sphere blur 2 noise 3%",
            case(Shape::Sphere, 64, iso, 2.0, 0.03, DType::F32),
            0.25,
        ),
        (
            "torus blur 2 noise 3%",
            case(Shape::Torus, 64, iso, 2.0, 0.03, DType::F32),
            0.25,
        ),
    ] {
        let (_, r, mcv, _) = measure(&spec, &Backend::Cpu);
        eprintln!(
            "{name}: refine rms {:.4} p95n {:.2} | MC rms {mcv:.4}",
            r.0, r.2
        );
        assert!(
            r.0 <= share * mcv,
            "{name}: refined rms {} > {share} x marching cubes {mcv}",
            r.0
        );
        assert!(r.2 <= 5.0, "{name}: normal p95 {} > 5 degrees", r.2);
    }
}

/// The curvature that bounds the refinement's width (`refine_width`): the
/// probes' lower quartile of the largest principal curvature is the exact
/// one within 10% on a sphere (1/R) and a torus (its tube's 1/r), clean and
/// at 6% noise, and one candidate in about [`KAPPA_EVERY`] is probed.
#[test]
fn curvature_probes_measure_the_surface() {
    for (shape, exact) in [
        (Shape::Sphere, 1.0 / (0.3 * 63.0)),
        (Shape::Torus, 1.0 / (0.12 * 63.0)),
    ] {
        for noise in [0.0, 0.06] {
            let spec = case(shape, 64, [1.0; 3], 2.0, noise, DType::F32);
            let vol = spec.sample();
            let samples =
                pss::extract::noise_samples(&vol, &ExtractOptions::iso(127.5), None).unwrap();
            let mut k: Vec<f32> = samples
                .iter()
                .map(|s| s[2])
                .filter(|k| k.is_finite())
                .collect();
            let every = samples.len() as f64 / k.len() as f64;
            k.sort_by(f32::total_cmp);
            let q25 = k[k.len() / 4] as f64;
            eprintln!("{shape:?} noise {noise}: kappa q25 {q25:.4} (exact {exact:.4}), one in {every:.1} probed");
            assert!(
                (q25 / exact - 1.0).abs() < 0.1,
                "{shape:?} {noise}: {q25} vs {exact}"
            );
            let want = pss::extract::KAPPA_EVERY as f64;
            assert!(every > 0.7 * want && every < 1.4 * want, "one in {every}");
        }
    }
}

/// At 30% noise the fits near the border extrapolate: the refinement took
/// points up to 5 voxels out of the volume (a new user's trial); now a
/// point it would take more than half a voxel out keeps its corrector
/// position (which lies within a voxel of the box).
#[test]
fn very_noisy_volumes_keep_their_points_inside() {
    let spec = case(Shape::Sphere, 64, [1.0; 3], 2.0, 0.3, DType::F32);
    let vol = spec.sample();
    let e = extract(&vol, &options(true), &Backend::Cpu, &|_, _, _| {}).unwrap();
    let end = 63.0 * vol.spacing[0] as f32 + vol.origin[0] as f32;
    let worst = e
        .points
        .pos
        .iter()
        .flat_map(|p| p.iter().map(|&x| (-x).max(x - end)))
        .fold(f32::NEG_INFINITY, f32::max);
    eprintln!(
        "30% noise: {} points, farthest {worst:.2} voxel outside",
        e.points.pos.len()
    );
    assert!(worst <= 1.0, "a point {worst} voxel outside the volume");
}

/// The `refine` kernel against `cpu::refine` item by item on every OpenCL
/// device: bit for bit on PoCL (no fused multiply-adds, same lane order).
/// The quadratic alone on a smooth torus, then with the step fit on a sharp
/// sphere (edges of 0.7 voxel), where it places most points.
#[test]
fn refine_kernel_matches_its_twin() {
    for (shape, blur, edge) in [
        (Shape::Torus, 2.0, Edge::OFF),
        (
            Shape::Sphere,
            0.7,
            Edge {
                ht: 2.5,
                wmax: pss::extract::EDGE_WMAX,
            },
        ),
    ] {
        let spec = Spec {
            spacing: [1.0, 1.25, 0.8],
            dims: [40, 34, 44],
            noise: 0.03,
            blur,
            dtype: DType::F32,
            ..Spec::cube(shape, 40)
        };
        let vol = spec.sample();
        let opts = options(false);
        let (params, surface, _) = pss::resolve(&vol, &opts).unwrap();
        let wts = weights::compute(&vol, surface);
        // start from the candidates themselves: the refinement's own steps do the rest
        let rp = pss_core::Params {
            h: 1.5,
            rho: (3.0 * (1.0 - 5e-6)) as f32,
            pred_iters: 3,
            min_neighbours: 20,
            ..params
        };
        let n = wts.pos.len();
        assert!(n > 1000);
        let (mut cp, mut cn) = (vec![[0f32; 4]; n], vec![[0f32; 4]; n]);
        pss_core::cpu::refine(
            &vol.data,
            &rp,
            127.5,
            1.0 / 127.5,
            edge,
            &wts.pos,
            &wts.nrm,
            &mut cp,
            &mut cn,
        );
        let valid = cn.iter().filter(|m| m[3] != 0.0).count();
        let stepped = cn.iter().filter(|m| m[3] == 2.0).count();
        assert!(valid * 100 >= n * 95, "{valid} of {n} refined");
        if edge.ht > 0.0 {
            assert!(stepped * 2 >= n, "{stepped} of {n} placed by the step fit");
        } else {
            assert_eq!(stepped, 0);
        }
        for rt in runtimes() {
            let dev = rt.info.name.clone();
            let stage =
                pss_cl::stages::RefineStage::new(&rt, &rp, &vol.data, 127.5, 1.0 / 127.5, edge)
                    .unwrap();
            let (mut gp, mut gn) = (vec![[0f32; 4]; n], vec![[0f32; 4]; n]);
            let chunk = pss_cl::stages::CHUNK;
            for s in (0..n).step_by(chunk) {
                let e = (s + chunk).min(n);
                stage
                    .refine(&wts.pos[s..e], &wts.nrm[s..e], &mut gp[s..e], &mut gn[s..e])
                    .unwrap();
            }
            let bits = |v: &[f32; 4]| v.map(f32::to_bits);
            let differ = (0..n)
                .filter(|&i| bits(&cp[i]) != bits(&gp[i]) || bits(&cn[i]) != bits(&gn[i]))
                .count();
            let worst = (0..n)
                .map(|i| {
                    (0..3)
                        .map(|a| (cp[i][a] - gp[i][a]).abs())
                        .fold(0f32, f32::max)
                })
                .fold(0f32, f32::max);
            eprintln!(
                "refine (step fit {}) on {dev}: {differ} of {n} items differ in their bits, worst {worst:e}, {stepped} stepped",
                edge.ht
            );
            if rt.info.platform.contains("Portable Computing Language") {
                assert_eq!(
                    differ, 0,
                    "{dev}: kernel and twin differ (worst {worst:e} voxel)"
                );
            } else {
                assert!(worst <= 1e-3 * rp.h, "{dev}: worst {worst} > 1e-3 h");
            }
        }
    }
}

/// The step fit (docs/ALGORITHM.md section 4c) where the edge is half a
/// voxel to a voxel wide, on the tanh profile and on the erf profile (a
/// step blurred by a Gaussian, which the fit's tanh does not match): the
/// quadratic alone is pulled off such an edge, the step fit places the
/// points well within marching cubes' error, clean and at 3% noise. Wide
/// edges (4 voxels) are left to the quadratic.
#[test]
fn step_fit_places_sharp_edges() {
    let iso = [1.0; 3];
    let erf = |mut s: Spec| {
        s.profile = Profile::Erf;
        s
    };
    // name, volume, largest RMS (voxels) with the step fit, largest share
    // of marching cubes' RMS, largest share of the fit's own RMS without it
    // (an erf edge one voxel wide: the fit's cubic follows it better, 0.0028
    // against the step fit's 0.0040, whose thresholds were set against the
    // quadric: BENCHMARKS.md session 19)
    for (name, spec, most, share, gain) in [
        (
            "sphere tanh 0.5 clean",
            case(Shape::Sphere, 48, iso, 0.5, 0.0, DType::F32),
            0.004,
            0.15,
            0.75,
        ),
        (
            "torus erf 1 clean",
            erf(case(Shape::Torus, 56, iso, 1.0, 0.0, DType::F32)),
            0.006,
            0.5,
            1.5,
        ),
        (
            "sphere erf 0.5 noise 3%",
            erf(case(Shape::Sphere, 48, iso, 0.5, 0.03, DType::F32)),
            0.02,
            0.3,
            0.75,
        ),
        (
            "torus tanh 0.5 aniso noise 3%",
            case(Shape::Torus, 56, [1.0, 1.0, 1.6], 0.5, 0.03, DType::F32),
            0.03,
            0.35,
            0.75,
        ),
    ] {
        let vol = spec.sample();
        let unit = vol.voxel_unit();
        let run = |edge: bool| {
            let opts = ExtractOptions {
                refine: Some(RefineOptions {
                    edge,
                    ..Default::default()
                }),
                ..ExtractOptions::iso(127.5)
            };
            extract(&vol, &opts, &Backend::Cpu, &|_, _, _| {}).unwrap()
        };
        let (off, on) = (run(false), run(true));
        let (e_off, e_on) = (
            errors(&spec, &off.points, unit),
            errors(&spec, &on.points, unit),
        );
        let mcv = rms_of(&spec, &mc::edge_vertices(&vol, 127.5), unit);
        eprintln!(
            "{name}: quadratic rms {:.4} p95n {:.2} | step fit rms {:.4} p95n {:.2} ({} of {} points) | MC rms {mcv:.4}",
            e_off.0, e_off.2, e_on.0, e_on.2, on.stats.edge_fitted, on.stats.output_points
        );
        assert_eq!(off.stats.edge_fitted, 0, "{name}");
        assert!(
            on.stats.edge_fitted * 2 >= on.stats.output_points,
            "{name}: the step fit placed {} of {} points",
            on.stats.edge_fitted,
            on.stats.output_points
        );
        assert!(e_on.0 <= most, "{name}: rms {} > {most} voxel", e_on.0);
        assert!(
            e_on.0 <= share * mcv,
            "{name}: rms {} above {share} x marching cubes' {mcv}",
            e_on.0
        );
        assert!(
            e_on.0 < gain * e_off.0,
            "{name}: rms {} not below {gain} x the fit's own {}",
            e_on.0,
            e_off.0
        );
        assert!(e_on.2 <= 3.0, "{name}: normal p95 {} > 3 degrees", e_on.2);
    }
    // a wide edge: (almost) no point for the step fit, the same accuracy
    let spec = case(Shape::Torus, 56, iso, 4.0, 0.03, DType::F32);
    let vol = spec.sample();
    let e = extract(&vol, &options(true), &Backend::Cpu, &|_, _, _| {}).unwrap();
    assert!(
        e.stats.edge_fitted * 100 <= e.stats.output_points,
        "blur 4: the step fit placed {} of {} points",
        e.stats.edge_fitted,
        e.stats.output_points
    );
}

/// `pss mesh` of a volume: marching cubes' topology with the vertices on the
/// refined surface stays watertight (closed, manifold, oriented, nothing
/// degenerate), one component of the right genus, and its vertices are
/// nearer the exact surface than marching cubes' own.
#[test]
fn refined_marching_cubes_is_watertight_and_more_accurate() {
    for (shape, euler) in [(Shape::Sphere, 2), (Shape::Torus, 0)] {
        let spec = Spec {
            spacing: [1.0, 1.0, 1.3],
            ..Spec::cube(shape, 48)
        };
        let vol = spec.sample();
        for backend in backends() {
            let (m, kept, _) = pss::extract::refined_marching_cubes(
                &vol,
                &ExtractOptions::iso(127.5),
                &backend,
                &|_, _, _| {},
            )
            .unwrap();
            let q = m.quality();
            assert!(q.is_watertight(), "{shape:?}: {q:?}");
            assert_eq!((q.components, q.euler), (1, euler), "{shape:?}: {q:?}");
            let unit = vol.voxel_unit();
            let verts: Vec<[f64; 3]> = m.pos.iter().map(|p| p.map(|x| x as f64)).collect();
            let mc = pss_core::mesh::marching_cubes(&vol, 127.5);
            let mcv: Vec<[f64; 3]> = mc.pos.iter().map(|p| p.map(|x| x as f64)).collect();
            let (r, r0) = (rms_of(&spec, &verts, unit), rms_of(&spec, &mcv, unit));
            eprintln!(
                "{shape:?} on {}: refined MC rms {r:.4} (kept {kept}) vs MC {r0:.4}",
                backend.device()
            );
            assert!(
                r < 0.8 * r0,
                "{shape:?}: refined {r} not below marching cubes' {r0}"
            );
            assert!(kept * 100 < m.pos.len(), "{kept} of {} kept", m.pos.len());
        }
    }
}

/// The refinement does not depend on the values' scale: a sharp sphere's
/// values times 1e30 or 1e-30 (and its iso-value with them) give the same
/// points to float32's rounding. Its fits once left float32's range (1e30:
/// every point kept the corrector's position, silently; 1e-30: every point
/// unrefined).
#[test]
fn refinement_does_not_depend_on_the_values_scale() {
    let spec = case(Shape::Sphere, 40, [1.0; 3], 0.7, 0.02, DType::F32);
    let base = spec.sample();
    let run = |k: f32| {
        let mut vol = base.clone();
        vol.data.iter_mut().for_each(|v| *v *= k);
        let opts = ExtractOptions {
            refine: Some(RefineOptions::default()),
            ..ExtractOptions::iso(127.5 * k as f64)
        };
        extract(&vol, &opts, &Backend::Cpu, &|_, _, _| {}).unwrap()
    };
    let one = run(1.0);
    assert!(one.stats.edge_fitted * 2 > one.points.len());
    for k in [1e30f32, 1e-30] {
        let e = run(k);
        assert_eq!(e.points.len(), one.points.len(), "scale {k}");
        assert_eq!(e.stats.unrefined, one.stats.unrefined, "scale {k}");
        assert_eq!(e.stats.edge_fitted, one.stats.edge_fitted, "scale {k}");
        let worst = (0..e.points.len())
            .map(|i| {
                (0..3)
                    .map(|a| (e.points.pos[i][a] - one.points.pos[i][a]).abs())
                    .fold(0f32, f32::max)
            })
            .fold(0f32, f32::max);
        assert!(
            worst < 1e-3,
            "scale {k}: points {worst} voxel from scale 1's"
        );
    }
}

/// The gyroid (`pss synth gyroid`: folds with radii of curvature of about
/// 2.5 voxels everywhere, like a brain's at 2 mm). With an edge of 2 voxels
/// the refinement is more accurate than marching cubes; with a sharp one
/// (0.7 voxel) it is not, the open finding of BENCHMARKS.md (session 12):
/// its windows span the folds. This guards both: a change that widens the
/// gap fails here.
#[test]
fn gyroid_folds() {
    for (blur, most) in [(2.0, 1.0), (0.7, 2.0)] {
        let spec = case(Shape::Gyroid, 64, [1.0; 3], blur, 0.0, DType::F32);
        let vol = spec.sample();
        let unit = vol.voxel_unit();
        let e = extract(&vol, &options(true), &Backend::Cpu, &|_, _, _| {}).unwrap();
        let r = errors(&spec, &e.points, unit);
        let mcv = rms_of(&spec, &mc::edge_vertices(&vol, 127.5), unit);
        eprintln!(
            "gyroid blur {blur}: rms {:.4} p95n {:.2} | MC {mcv:.4}",
            r.0, r.2
        );
        assert!(
            r.0 <= most * mcv,
            "gyroid blur {blur}: rms {} above {most} x marching cubes' {mcv}",
            r.0
        );
    }
}

/// The accuracy sweep behind docs/ALGORITHM.md sections 4b-4c and
/// BENCHMARKS.md (not a check: run by hand, `cargo test --release --test
/// refine accuracy_sweep -- --ignored --nocapture`). 64^3 float32 spheres,
/// tori and gyroids (`PSS_SWEEP_SHAPES`, default `sphere,torus`), edges of
/// 0.5-4 voxels, isotropic and thick-slice spacings, noise 0-9%; per volume
/// the refinement's RMS distance to the exact surface (voxels), the points
/// the step fit placed, its h, and marching cubes' RMS. `PSS_SWEEP_H` fixes
/// h (voxels), `PSS_SWEEP_EDGE=off` skips the step fit, `PSS_SWEEP_BLURS`
/// `PSS_SWEEP_NOISES` and `PSS_SWEEP_SPACINGS` (`sx:sy:sz,...`) pick the
/// rows, `PSS_SWEEP_PROFILE` the edge (`tanh`, `erf`, `mask`);
/// `PSS_SWEEP_STAGE=corrector` stops where the paper stops.
#[test]
#[ignore]
fn accuracy_sweep() {
    let env = |k: &str| std::env::var(k).ok();
    let list = |k: &str, d: &str| -> Vec<String> {
        env(k)
            .unwrap_or(d.into())
            .split(',')
            .map(str::to_owned)
            .collect()
    };
    let h = env("PSS_SWEEP_H").map(|s| s.parse::<f64>().unwrap());
    let edge = env("PSS_SWEEP_EDGE").is_none_or(|s| s != "off");
    let refine = env("PSS_SWEEP_STAGE").is_none_or(|s| s == "refine");
    let shapes = list("PSS_SWEEP_SHAPES", "sphere,torus");
    let profile = match env("PSS_SWEEP_PROFILE").as_deref() {
        None | Some("tanh") => Profile::Tanh,
        Some("erf") => Profile::Erf,
        Some("mask") => Profile::Mask,
        Some(p) => panic!("profile {p}"),
    };
    let blurs: Vec<f64> = list("PSS_SWEEP_BLURS", "0.5,1,2,4")
        .iter()
        .map(|s| s.parse().unwrap())
        .collect();
    let noises: Vec<f64> = list("PSS_SWEEP_NOISES", "0,0.03,0.06,0.09")
        .iter()
        .map(|s| s.parse().unwrap())
        .collect();
    let spacings: Vec<[f64; 3]> = list("PSS_SWEEP_SPACINGS", "1:1:1,0.5:0.5:1.25,1:1:2")
        .iter()
        .map(|s| {
            let v: Vec<f64> = s.split(':').map(|x| x.parse().unwrap()).collect();
            [v[0], v[1], v[2]]
        })
        .collect();
    let (mut logs, mut n) = (0.0, 0);
    for sp in spacings {
        for shape in &shapes {
            let shape = match shape.as_str() {
                "sphere" => Shape::Sphere,
                "torus" => Shape::Torus,
                "gyroid" => Shape::Gyroid,
                s => panic!("shape {s}"),
            };
            for &blur in &blurs {
                for &noise in &noises {
                    let spec = Spec {
                        profile,
                        ..case(shape, 64, sp, blur, noise, DType::F32)
                    };
                    let vol = spec.sample();
                    let unit = vol.voxel_unit();
                    let opts = ExtractOptions {
                        refine: refine.then_some(RefineOptions {
                            h,
                            edge,
                            ..Default::default()
                        }),
                        ..ExtractOptions::iso(127.5)
                    };
                    let e = extract(&vol, &opts, &Backend::Cpu, &|_, _, _| {}).unwrap();
                    let r = errors(&spec, &e.points, unit);
                    let mcv = rms_of(&spec, &mc::edge_vertices(&vol, 127.5), unit);
                    println!(
                        "{sp:?} {shape:?} blur {blur} noise {noise}: rms {:.4} p95n {:.2} | MC {mcv:.4} ratio {:.3} | h {:.2} nu {:.3} edge {} of {} unrefined {} p99 {:.3}",
                        r.0,
                        r.2,
                        r.0 / mcv,
                        e.stats.refine_h.unwrap_or(f64::NAN) / unit,
                        e.stats.noise_to_slope.unwrap_or(f64::NAN),
                        e.stats.edge_fitted,
                        e.stats.output_points,
                        e.stats.unrefined,
                        r.1
                    );
                    logs += (r.0 / mcv).ln();
                    n += 1;
                }
            }
        }
    }
    println!(
        "geometric mean of the ratios: {:.4}",
        (logs / n as f64).exp()
    );
}

/// Label masks (0 / 255, as a segmentation writes them) and noisy sharp
/// steps: the step fit's profile cannot place a step narrower than a third
/// of a voxel (it falls between two samples), so the quadratic's point
/// stands (`EDGE_WMIN`): within 0.4x marching cubes' RMS, where the step
/// fit took the noisy mask sphere to 0.70x.
#[test]
fn label_masks_keep_the_quadrics_points() {
    for (shape, noise) in [
        (Shape::Sphere, 0.0),
        (Shape::Sphere, 0.06),
        (Shape::Torus, 0.06),
    ] {
        let spec = Spec {
            profile: Profile::Mask,
            ..case(shape, 64, [1.0; 3], 1.0, noise, DType::F32)
        };
        let vol = spec.sample();
        let unit = vol.voxel_unit();
        let e = extract(&vol, &options(true), &Backend::Cpu, &|_, _, _| {}).unwrap();
        let (rms, _, p95n) = errors(&spec, &e.points, unit);
        let mcv = rms_of(&spec, &mc::edge_vertices(&vol, 127.5), unit);
        eprintln!(
            "{shape:?} mask, noise {noise}: rms {rms:.4} (MC {mcv:.4}), normals p95 {p95n:.2}, {} of {} by the step fit",
            e.stats.edge_fitted, e.stats.output_points
        );
        assert!(
            rms <= 0.4 * mcv,
            "{shape:?} mask noise {noise}: rms {rms} against MC {mcv}"
        );
        assert!(
            p95n <= 5.0,
            "{shape:?} mask noise {noise}: normals p95 {p95n}"
        );
    }
}

/// Volumes one and two slices deep (a disk's edge across them): no fit
/// holds (the ball spans under three slices), so every point goes to the
/// values' own crossing along its normal, or down their slope where the
/// normal is the slices' (one slice), within 0.05 voxel of the exact circle
/// with its normal within 5 degrees of the radial direction (the paper's
/// points reached 0.30 voxel; one slice had every normal along z).
#[test]
fn thin_volumes_place_their_points_on_the_values() {
    let n = 40;
    let (cx, cy, radius) = (20.3f64, 19.7, 12.0);
    let off = |p: [f64; 3]| ((p[0] - cx).powi(2) + (p[1] - cy).powi(2)).sqrt() - radius;
    for nz in [1, 2] {
        let data: Vec<f32> = (0..n * n * nz)
            .map(|idx| {
                let (i, j) = (idx % n, (idx / n) % n);
                (127.5 * (1.0 - off([i as f64, j as f64, 0.0]).tanh())) as f32
            })
            .collect();
        let vol = pss_core::Volume {
            dims: [n, n, nz],
            spacing: [1.0; 3],
            origin: [0.0; 3],
            data,
            dtype: DType::F32,
        };
        let e = extract(&vol, &options(true), &Backend::Cpu, &|_, _, _| {}).unwrap();
        let (mut worst, mut worst_angle) = (0.0f64, 0.0f64);
        for (p, m) in e.points.pos.iter().zip(&e.points.nrm) {
            let q = [p[0] as f64, p[1] as f64, p[2] as f64];
            worst = worst.max(off(q).abs());
            let (dx, dy) = (q[0] - cx, q[1] - cy);
            let l = (dx * dx + dy * dy).sqrt();
            let c = (m[0] as f64 * dx + m[1] as f64 * dy) / l;
            worst_angle = worst_angle.max(c.clamp(-1.0, 1.0).acos().to_degrees());
        }
        eprintln!(
            "{nz} slices: {} points, {} unrefined, worst {worst:.4} voxel off the circle, normals within {worst_angle:.1} degrees",
            e.stats.output_points, e.stats.unrefined
        );
        assert_eq!(e.stats.unrefined, e.stats.output_points);
        assert!(
            worst <= 0.05,
            "{nz} slices: a point {worst} voxel off the circle"
        );
        assert!(
            worst_angle <= 5.0,
            "{nz} slices: a normal {worst_angle} degrees off"
        );
    }
}

/// Masks of plates two voxels thick (both faces within the fits' balls): a
/// refined point the fit took off its candidate's own sheet goes to the
/// values' crossing nearest its candidate. Before, the axis-aligned plate
/// had every point on its lower face, the tilted one 43% on its upper and
/// 184 normals facing in.
#[test]
fn thin_plates_keep_both_faces() {
    let n = 48usize;
    for (thick, tilt, mask, most) in [(2.0f64, 0.0f64, true, 1.6), (2.0, 0.3, true, 1.1)] {
        let nl = (1.0 + tilt * tilt).sqrt();
        let nn = [tilt / nl, 0.0, 1.0 / nl];
        let c = [23.7, 23.3, 23.6];
        let sd = |p: [f64; 3]| (0..3).map(|a| (p[a] - c[a]) * nn[a]).sum::<f64>();
        let data: Vec<f32> = (0..n * n * n)
            .map(|idx| {
                let (i, j, k) = (idx % n, (idx / n) % n, idx / (n * n));
                let d = sd([i as f64, j as f64, k as f64]).abs() - thick / 2.0;
                match (mask, d < 0.0) {
                    (true, true) => 255.0,
                    (true, false) => 0.0,
                    _ => (127.5 * (1.0 - (d / 0.6).tanh())) as f32,
                }
            })
            .collect();
        let vol = pss_core::Volume {
            dims: [n; 3],
            spacing: [1.0; 3],
            origin: [0.0; 3],
            data,
            dtype: DType::F32,
        };
        let e = extract(&vol, &options(true), &Backend::Cpu, &|_, _, _| {}).unwrap();
        let face = |p: [f64; 3]| sd(p).abs() - thick / 2.0;
        let (mut above, mut s2, mut inward) = (0, 0.0, 0);
        for (p, m) in e.points.pos.iter().zip(&e.points.nrm) {
            let q = [p[0] as f64, p[1] as f64, p[2] as f64];
            above += (sd(q) > 0.0) as usize;
            s2 += face(q).powi(2);
            let out = (0..3).map(|a| m[a] as f64 * nn[a]).sum::<f64>() * sd(q);
            inward += (out < 0.0) as usize;
        }
        let np = e.points.pos.len();
        let rms = (s2 / np as f64).sqrt();
        let v = mc::edge_vertices(&vol, 127.5);
        let mcv = (v.iter().map(|p| face(*p).powi(2)).sum::<f64>() / v.len() as f64).sqrt();
        eprintln!(
            "plate {thick} thick, tilt {tilt}, mask {mask}: {np} points, {above} above the middle, rms {rms:.4} (Flying Edges {mcv:.4}), {inward} normals facing in, {} off their sheet",
            e.stats.off_sheet
        );
        assert!(
            inward * 100 <= np,
            "plate {thick}: {inward} of {np} normals face in"
        );
        assert!(rms <= most * mcv, "plate {thick}: rms {rms} against {mcv}");
        assert!(
            above * 10 >= np * 4 && above * 10 <= np * 6,
            "plate {thick}: {above} of {np} points on its upper face"
        );
    }
}

/// A label mask extracted away from its mid value (0 / 255 at iso 25.5 and
/// 191.25): the wide fit's level set of the step moves with the level, and
/// points that land among voxels of one value (on no surface of the data)
/// go to the values' crossing nearest their candidate. A trial measured the
/// sphere 1.68 voxels out at iso 25.5 (Flying Edges 0.27); now within 1.6x
/// Flying Edges' RMS.
#[test]
fn label_masks_away_from_their_mid_value_stay_on_the_data() {
    for iso in [25.5, 191.25] {
        let spec = Spec {
            profile: Profile::Mask,
            ..case(Shape::Sphere, 64, [1.0; 3], 1.0, 0.0, DType::U8)
        };
        let vol = spec.sample();
        let unit = vol.voxel_unit();
        let o = ExtractOptions {
            refine: Some(RefineOptions::default()),
            ..ExtractOptions::iso(iso)
        };
        let e = extract(&vol, &o, &Backend::Cpu, &|_, _, _| {}).unwrap();
        let (rms, _, _) = errors(&spec, &e.points, unit);
        let mcv = rms_of(&spec, &mc::edge_vertices(&vol, iso as f32), unit);
        eprintln!(
            "mask at iso {iso}: rms {rms:.3} (Flying Edges {mcv:.3}), {} of {} off their sheet",
            e.stats.off_sheet, e.stats.output_points
        );
        assert!(rms <= 1.6 * mcv, "iso {iso}: rms {rms} against {mcv}");
    }
}

/// Very noisy smooth edges (9% noise on tanh edges of 4 voxels, noise over
/// slope 0.4): the values' crossings follow the noise, so refined points
/// are not held to them (`AGREE_NU_MAX`); held, two points went to noise
/// crossings voxels off the sphere and its RMS rose from 0.057 to 0.071.
#[test]
fn very_noisy_smooth_edges_keep_their_fitted_points() {
    let spec = case(Shape::Sphere, 64, [1.0; 3], 4.0, 0.09, DType::F32);
    let vol = spec.sample();
    let e = extract(&vol, &options(true), &Backend::Cpu, &|_, _, _| {}).unwrap();
    let (rms, _, _) = errors(&spec, &e.points, vol.voxel_unit());
    eprintln!(
        "sphere blur 4, 9% noise: rms {rms:.4}, {} off their sheet",
        e.stats.off_sheet
    );
    assert!(rms <= 0.062, "rms {rms}");
}
