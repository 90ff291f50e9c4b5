//! Scale invariance (ARCHITECTURE.md, Decisions): the kernels see voxel units
//! (volumes) or mean sample spacings about the cloud's centre (clouds), so the
//! same data at any spacing, radius or (representable) position gives the
//! same points; what float32 cannot hold is refused with an error, never an
//! empty success. Also the iteration caps, the ray caster's step cap and the
//! camera validation.

use pss::project::{project, ProjectError, ProjectOptions};
use pss::render::{frame_box, prepare, raycast_volume, RenderOptions, View};
use pss::{extract, Backend, ExtractError, ExtractOptions, IsoUse, Stage, SurfaceOpt};
use pss_core::synth::{Shape, Spec};
use pss_core::{Cloud, Volume};
use pss_tests::runtimes;

fn backends() -> Vec<Backend> {
    let mut b = vec![Backend::Cpu];
    b.extend(runtimes().into_iter().map(|r| Backend::OpenCl(Box::new(r))));
    b
}

fn no_progress(_: &str, _: usize, _: usize) {}

/// A small noisy torus at spacing 1 (48 x 40 x 44 voxels).
fn torus() -> Volume {
    Spec {
        noise: 0.05,
        seed: 3,
        dims: [48, 40, 44],
        ..Spec::cube(Shape::Torus, 48)
    }
    .sample()
}

/// Worst `|p / s - q|` (world points `p` of the scaled run rescaled to the
/// reference's units) over all points, in units of `h`.
fn worst(a: &[[f32; 3]], a_origin: [f64; 3], s: [f64; 3], b: &[[f32; 3]], h: f64) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(p, q)| {
            (0..3)
                .map(|k| ((p[k] as f64 - a_origin[k]) / s[k] - q[k] as f64).abs())
                .fold(0.0, f64::max)
        })
        .fold(0.0, f64::max)
        / h
}

/// Spacings 1e-8 .. 1e8, isotropic and anisotropic: the same point count and
/// the same points after rescaling, within 1e-5 h (the kernels see the same
/// voxel units, so only the host's f64 -> f32 rescaling differs: half an f32
/// ulp of coordinates up to 48 voxels, 2e-6 voxel = 1e-6 h); powers of two
/// give bit-identical points.
#[test]
fn volume_spacings_from_1e_8_to_1e8_give_the_same_points() {
    let base = torus();
    for backend in backends() {
        let dev = backend.device();
        for aniso in [[1.0, 1.0, 1.0], [1.0, 1.25, 0.8], [0.5, 1.0, 3.0]] {
            let at = |s: f64| {
                let mut v = base.clone();
                v.spacing = aniso.map(|a| a * s);
                v
            };
            let mut o = ExtractOptions::iso(127.5);
            o.stage = Stage::Corrector;
            let reference = extract(&at(1.0), &o, &backend, &no_progress).unwrap();
            let r = &reference.points;
            assert!(r.len() > 1000, "{} points", r.len());
            let h = reference.stats.h;
            for s in [1e-8, 1e-4, 1e4, 1e8] {
                let v = at(s);
                let e = extract(&v, &o, &backend, &no_progress).unwrap();
                assert_eq!(e.points.len(), r.len(), "on {dev}: spacing {:?}", v.spacing);
                let d = worst(&e.points.pos, v.origin, [s; 3], &r.pos, h);
                eprintln!(
                    "{dev}: spacing {:?}: {} points, worst {d:.2e} h",
                    v.spacing,
                    r.len()
                );
                assert!(d <= 1e-5, "on {dev}: spacing {:?}: {d:e} h", v.spacing);
                for (m, n) in e.points.nrm.iter().zip(&r.nrm) {
                    assert!(
                        (0..3).all(|k| (m[k] - n[k]).abs() <= 1e-6),
                        "{m:?} vs {n:?}"
                    );
                }
            }
            for k in [-40, -20, 20, 40] {
                let s = 2f64.powi(k);
                let e = extract(&at(s), &o, &backend, &no_progress).unwrap();
                assert_eq!(e.points.len(), r.len());
                for (p, q) in e.points.pos.iter().zip(&r.pos) {
                    let want = q.map(|x| (x as f64 * s) as f32);
                    assert_eq!(
                        p.map(f32::to_bits),
                        want.map(f32::to_bits),
                        "on {dev}: 2^{k}: {p:?} vs {want:?}"
                    );
                }
            }
        }
    }
}

/// Far from the origin: at origin 1e6 with spacing 1 the kernels give the
/// same points (they work relative to the origin), within the half f32 ulp
/// of the written coordinates (0.03125 = 0.016 h); at origin 1e6 with spacing
/// 1e-3 neighbouring floats are 31 h apart, which is refused.
#[test]
fn volumes_far_from_the_origin_are_exact_or_refused() {
    let base = torus();
    let o = ExtractOptions::iso(127.5);
    let reference = extract(&base, &o, &Backend::Cpu, &no_progress).unwrap();
    let mut far = base.clone();
    far.origin = [1e6, -1e6, 1e6];
    let e = extract(&far, &o, &Backend::Cpu, &no_progress).unwrap();
    assert_eq!(e.points.len(), reference.points.len());
    let d = worst(
        &e.points.pos,
        far.origin,
        [1.0; 3],
        &reference.points.pos,
        1.0,
    );
    eprintln!("origin 1e6, spacing 1: worst {d:.3e} voxel");
    assert!(d <= 0.5 * 0.0625, "{d} voxel");
    // a million voxels away at spacing 1e-3, 1e3 from 0: 6e-5 apart (0.03 h)
    let mut far = base.clone();
    far.origin = [1e3; 3];
    far.spacing = [1e-3; 3];
    let e = extract(&far, &o, &Backend::Cpu, &no_progress).unwrap();
    let d = worst(
        &e.points.pos,
        far.origin,
        [1e-3; 3],
        &reference.points.pos,
        2.0,
    );
    eprintln!("origin 1e3, spacing 1e-3: worst {d:.3e} h");
    assert!(d <= 0.5 * 6.2e-5 / 2e-3, "{d} h");
    far.origin = [1e6; 3];
    match extract(&far, &o, &Backend::Cpu, &no_progress) {
        Err(e @ ExtractError::Scale(_)) => {
            assert!(e.is_user_error());
            assert!(e.to_string().contains("float32"), "{e}");
        }
        Err(e) => panic!("unexpected error {e}"),
        Ok(x) => panic!("must be refused, got {} points", x.points.len()),
    }
    far.spacing = [1e38; 3];
    far.origin = [0.0; 3];
    assert!(matches!(
        extract(&far, &o, &Backend::Cpu, &no_progress),
        Err(ExtractError::Scale(_))
    ));
}

#[test]
fn an_extraction_that_drops_every_candidate_is_an_error() {
    let vol = torus();
    let mut o = ExtractOptions::iso(127.5);
    // rho = 1.1 voxel around each voxel (the value band's predictor centres
    // its ball on the voxel; the distance band's, on the surface, may hold a
    // cube of 8): at most the 6 face neighbours and the voxel itself, fewer
    // than 8 everywhere (below a voxel spacing is refused up front)
    o.h = Some(0.55);
    o.band = pss::extract::Band::Value;
    match extract(&vol, &o, &Backend::Cpu, &no_progress) {
        Err(e @ ExtractError::AllDropped { .. }) => {
            assert!(e.is_user_error(), "{e}");
            eprintln!("{e}");
        }
        Err(e) => panic!("unexpected error {e}"),
        Ok(x) => panic!("must fail, got {} points", x.points.len()),
    }
    // a 2x2x2 step: no h helps, and the error says why (it said "try a
    // larger h")
    let tiny = pss_core::Volume {
        dims: [2, 2, 2],
        spacing: [1.0; 3],
        origin: [0.0; 3],
        data: vec![0.0, 100.0, 0.0, 100.0, 0.0, 100.0, 0.0, 100.0],
        dtype: pss_core::DType::F32,
    };
    let mut o = ExtractOptions::iso(50.0);
    o.h = Some(4.0);
    match extract(&tiny, &o, &Backend::Cpu, &no_progress) {
        Err(e @ ExtractError::TooSmall { .. }) => {
            assert!(e.to_string().contains("2x2x2"), "{e}");
        }
        Err(e) => panic!("unexpected error {e}"),
        Ok(x) => panic!("must fail, got {} points", x.points.len()),
    }
}

#[test]
fn non_finite_origin_or_spacing_is_refused() {
    let o = ExtractOptions::iso(127.5);
    for (origin, spacing) in [
        ([f64::NAN, 0.0, 0.0], [1.0; 3]),
        ([0.0, f64::INFINITY, 0.0], [1.0; 3]),
        ([0.0; 3], [1.0, f64::NAN, 1.0]),
        ([0.0; 3], [1.0, 1.0, f64::INFINITY]),
        ([0.0; 3], [0.0, 1.0, 1.0]),
        ([0.0; 3], [1e-320, 1.0, 1.0]),
    ] {
        let mut v = Spec::cube(Shape::Sphere, 16).sample();
        v.origin = origin;
        v.spacing = spacing;
        match extract(&v, &o, &Backend::Cpu, &no_progress) {
            Err(e @ ExtractError::BadVolume(_)) => {
                assert!(e.is_user_error());
                let m = e.to_string();
                let what = if origin.iter().all(|o| o.is_finite()) {
                    "spacing"
                } else {
                    "origin"
                };
                assert!(m.starts_with(what), "{m}");
            }
            Err(e) => panic!("{origin:?} {spacing:?}: unexpected error {e}"),
            Ok(_) => panic!("{origin:?} {spacing:?} must be refused"),
        }
    }
}

#[test]
fn iteration_counts_are_capped() {
    let vol = Spec::cube(Shape::Sphere, 16).sample();
    let bad = |o: &ExtractOptions, field: &str| match pss::resolve(&vol, o) {
        Err(e @ ExtractError::BadOption { option, .. }) => {
            option == field && e.is_user_error() && e.to_string().contains("64")
        }
        _ => false,
    };
    for n in [0, 65, 1_000_000_000] {
        let mut o = ExtractOptions::iso(127.5);
        o.pred_iters = n;
        assert!(bad(&o, "pred_iters"), "predictor iterations {n}");
        let mut o = ExtractOptions::iso(127.5);
        o.corr_iters = n;
        assert!(bad(&o, "corr_iters"), "corrector iterations {n}");
    }
    let mut o = ExtractOptions::iso(127.5);
    o.pred_iters = 64;
    o.corr_iters = 64;
    assert!(pss::resolve(&vol, &o).is_ok());
    // the corrector's count does not matter when it does not run
    o.stage = Stage::Predictor;
    o.corr_iters = 0;
    assert!(pss::resolve(&vol, &o).is_ok());
    let cloud = sphere_cloud(500, 1.0, [0.0; 3]);
    for n in [0, 65, 1_000_000_000] {
        let opts = ProjectOptions {
            iterations: n,
            ..Default::default()
        };
        match project(&cloud, &opts, &Backend::Cpu, &no_progress) {
            Err(
                e @ ProjectError::BadOption {
                    option: "iterations",
                    ..
                },
            ) => assert!(e.is_user_error()),
            Err(e) => panic!("unexpected error {e}"),
            Ok(_) => panic!("project iterations {n} must be refused"),
        }
        let opts = RenderOptions {
            iterations: n,
            ..Default::default()
        };
        assert!(
            matches!(
                prepare(&cloud, &opts, &Backend::Cpu),
                Err(ProjectError::BadOption {
                    option: "iterations",
                    ..
                })
            ),
            "render iterations {n}"
        );
    }
}

/// Fibonacci points on a sphere (radius `r`, centre `c`) with a little
/// deterministic noise.
/// A refused option says which one (the field of `ExtractOptions`), and
/// what needs an iso-surface says what needs it.
#[test]
fn refused_options_name_the_option() {
    let vol = Spec::cube(Shape::Sphere, 16).sample();
    let refused = |o: &ExtractOptions| match pss::resolve(&vol, o) {
        Err(e @ ExtractError::BadOption { option, .. }) => {
            assert!(e.is_user_error());
            option
        }
        Err(e) => panic!("unexpected error {e}"),
        Ok(_) => panic!("must be refused"),
    };
    let o = ExtractOptions {
        a1: 1.5,
        ..ExtractOptions::iso(127.5)
    };
    assert_eq!(refused(&o), "a1");
    let o = ExtractOptions {
        radius: Some(0.4),
        ..ExtractOptions::iso(127.5)
    };
    assert_eq!(refused(&o), "radius");
    let o = ExtractOptions {
        surface: SurfaceOpt::Gradient(Some(1.0)),
        ..ExtractOptions::iso(127.5)
    };
    assert_eq!(refused(&o), "threshold");
    let gradient = ExtractOptions {
        surface: SurfaceOpt::Gradient(None),
        refine: Some(Default::default()),
        ..ExtractOptions::iso(127.5)
    };
    let needs = |r: Result<(), ExtractError>| match r {
        Err(e @ ExtractError::NeedsIso { by }) => {
            assert!(e.is_user_error());
            assert!(e.to_string().ends_with("needs --iso"), "{e}");
            by
        }
        Err(e) => panic!("unexpected error {e}"),
        Ok(()) => panic!("must be refused"),
    };
    assert_eq!(
        needs(extract(&vol, &gradient, &Backend::Cpu, &no_progress).map(|_| ())),
        IsoUse::Refine
    );
    assert_eq!(
        needs(
            pss::extract::refined_marching_cubes(&vol, &gradient, &Backend::Cpu, &no_progress)
                .map(|_| ())
        ),
        IsoUse::Mesh
    );
    let view = frame_box(&[[0.0; 3], [15.0; 3]], 8, 8, 40.0);
    assert_eq!(
        needs(raycast_volume(&vol, &gradient, &view, &Backend::Cpu, &no_progress).map(|_| ())),
        IsoUse::Raycast
    );
}

fn sphere_cloud(n: usize, r: f64, c: [f64; 3]) -> Cloud {
    let mut cloud = Cloud::default();
    let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    let spacing = r * (4.0 * std::f64::consts::PI / n as f64).sqrt();
    for i in 0..n {
        let y = 1.0 - 2.0 * (i as f64 + 0.5) / n as f64;
        let s = (1.0 - y * y).sqrt();
        let th = golden * i as f64;
        let d = [s * th.cos(), y, s * th.sin()];
        let e = 0.2 * spacing * pss_core::synth::gaussian(7, i as u64);
        cloud.push(
            [0, 1, 2].map(|a| (c[a] + (r + e) * d[a]) as f32),
            None,
            None,
        );
    }
    cloud
}

fn scaled(cloud: &Cloud, s: f64) -> Cloud {
    let mut c = cloud.clone();
    for p in &mut c.pos {
        *p = p.map(|x| (x as f64 * s) as f32);
    }
    c
}

fn scaled_view(v: &View, s: f64) -> View {
    let m = |p: [f32; 3]| p.map(|x| (x as f64 * s) as f32);
    View {
        eye: m(v.eye),
        target: m(v.target),
        light: m(v.light),
        ..v.clone()
    }
}

/// Clouds scaled by 1e-8 .. 1e8: projection gives the same points after
/// rescaling within 1e-5 h (the scaled inputs are rounded to f32, so the
/// kernels see coordinates that differ by an ulp; measured: below 1e-6 h),
/// powers of two bit-identical ones.
#[test]
fn clouds_scaled_from_1e_8_to_1e8_project_to_the_same_points() {
    let base = sphere_cloud(6000, 1.0, [0.25, -0.5, 0.75]);
    for backend in backends() {
        let dev = backend.device();
        let opts = ProjectOptions::default();
        let reference = project(&base, &opts, &backend, &no_progress).unwrap();
        let r = &reference.points;
        let h = reference.stats.h;
        assert!(
            r.len() * 100 >= base.len() * 99,
            "{} of {}",
            r.len(),
            base.len()
        );
        for s in [1e-8, 1e-4, 1e4, 1e8] {
            let out = project(&scaled(&base, s), &opts, &backend, &no_progress).unwrap();
            assert_eq!(
                out.index, reference.index,
                "on {dev}: scale {s}: dropped points"
            );
            let d = worst(&out.points.pos, [0.0; 3], [s; 3], &r.pos, h);
            eprintln!("project on {dev}: scale {s:e}: worst {d:.2e} h");
            assert!(d <= 1e-5, "on {dev}: scale {s}: {d:e} h");
            assert!((out.stats.h / s / h - 1.0).abs() < 1e-6);
        }
        for k in [-40, 40] {
            let s = 2f64.powi(k);
            let out = project(&scaled(&base, s), &opts, &backend, &no_progress).unwrap();
            assert_eq!(out.index, reference.index);
            for (p, q) in out.points.pos.iter().zip(&r.pos) {
                let want = q.map(|x| (x as f64 * s) as f32);
                assert_eq!(p.map(f32::to_bits), want.map(f32::to_bits), "2^{k}");
            }
        }
    }
}

/// Ray tracing the same clouds with the camera scaled alike: the same hits,
/// at the same points after rescaling. Scales 1e-8 .. 1e8 change the f32
/// inputs (points and camera) by an ulp. A ray's refinement stops once the
/// ray point is within eps_hit = 1e-3 h of the PSS (along its normal), so two
/// runs whose inputs differ by an ulp may stop at different iterations, up
/// to 2 eps_hit / cos(incidence) apart along the ray: the bound is 1e-2 h
/// (measured: 3.4e-3 h), and at most 1% of the hits may flip at grazing
/// silhouettes (measured: none). Powers of two give the same hits, bit for bit.
#[test]
fn clouds_scaled_from_1e_8_to_1e8_render_the_same_hits() {
    let base = sphere_cloud(6000, 1.0, [0.25, -0.5, 0.75]);
    let view = frame_box(&base.pos, 48, 40, 35.0);
    for backend in backends() {
        let dev = backend.device();
        let mut prep = prepare(&base, &RenderOptions::default(), &backend).unwrap();
        let h = prep.stats.h;
        let reference = prep.render(&view, &no_progress).unwrap();
        let hits = reference.hit_p.iter().filter(|p| p[3] == 1.0).count();
        assert!(hits > 300, "{hits} hits");
        for s in [1e-8, 1e-4, 1e4, 1e8, 2f64.powi(-40), 2f64.powi(40)] {
            let exact = s.log2().fract() == 0.0;
            let mut prep = prepare(&scaled(&base, s), &RenderOptions::default(), &backend).unwrap();
            let f = prep.render(&scaled_view(&view, s), &no_progress).unwrap();
            let (mut differ, mut worst_d) = (0, 0.0f64);
            for (p, q) in f.hit_p.iter().zip(&reference.hit_p) {
                if p[3] != q[3] {
                    differ += 1;
                    continue;
                }
                if p[3] != 1.0 {
                    continue;
                }
                if exact {
                    let want = [0, 1, 2].map(|a| (q[a] as f64 * s) as f32);
                    assert_eq!([p[0], p[1], p[2]], want, "on {dev}: scale {s}");
                }
                let d = (0..3)
                    .map(|a| (p[a] as f64 / s - q[a] as f64).abs())
                    .fold(0.0, f64::max)
                    / h;
                worst_d = worst_d.max(d);
            }
            eprintln!("render on {dev}: scale {s:e}: {differ} of {hits} hits differ, worst {worst_d:.2e} h");
            if exact {
                assert_eq!(differ, 0, "on {dev}: scale {s}");
            }
            assert!(
                differ * 100 <= hits,
                "on {dev}: scale {s}: {differ} of {hits}"
            );
            assert!(worst_d <= 1e-2, "on {dev}: scale {s}: {worst_d:e} h");
        }
    }
}

/// A cloud 1e6 from the origin with spacing 1e-3 was quantised by its f32
/// coordinates (0.0625 apart): refused. 1e3 from the origin (6e-5 apart,
/// 0.001 h) it projects like the centred cloud within 0.01 h.
#[test]
fn clouds_far_from_the_origin_are_close_or_refused() {
    let r = 1.0; // spacing of 6000 points: 0.046
    let base = sphere_cloud(6000, r, [0.0; 3]);
    let opts = ProjectOptions::default();
    let reference = project(&base, &opts, &Backend::Cpu, &no_progress).unwrap();
    let h = reference.stats.h;
    let far = sphere_cloud(6000, r, [1e3, -1e3, 1e3]);
    let out = project(&far, &opts, &Backend::Cpu, &no_progress).unwrap();
    assert!(out.points.len() * 100 >= reference.points.len() * 99);
    // compare with the nearest reference point (the inputs differ by the quantisation)
    let mut worst_d = 0.0f64;
    for (k, &i) in out.index.iter().enumerate() {
        if let Some(j) = reference.index.iter().position(|&x| x == i) {
            let p = out.points.pos[k];
            let q = reference.points.pos[j];
            let d = [1e3, -1e3, 1e3]
                .iter()
                .enumerate()
                .map(|(a, c)| (p[a] as f64 - c - q[a] as f64).abs())
                .fold(0.0, f64::max);
            worst_d = worst_d.max(d / h);
        }
    }
    eprintln!("cloud 1e3 from the origin: worst {worst_d:.2e} h");
    assert!(worst_d <= 1e-2, "{worst_d} h");
    // spacing 4.6e-4 at 1e4, where floats are 9.8e-4 apart: quantised, refused
    let far = sphere_cloud(6000, 1e-2, [1e4; 3]);
    for e in [
        project(&far, &opts, &Backend::Cpu, &no_progress).err(),
        prepare(&far, &RenderOptions::default(), &Backend::Cpu).err(),
    ] {
        match e {
            Some(e @ ProjectError::Scale(_)) => {
                assert!(
                    e.is_user_error() && e.to_string().contains("float32"),
                    "{e}"
                )
            }
            Some(e) => panic!("unexpected error {e}"),
            None => panic!("must be refused"),
        }
    }
    // spacing 1e-3 at 1e6 (floats 0.0625 apart): the f32 points coincide
    let far = sphere_cloud(6000, 1e-3 / 0.046, [1e6; 3]);
    match project(&far, &opts, &Backend::Cpu, &no_progress) {
        Err(e @ (ProjectError::Scale(_) | ProjectError::NoSpacing | ProjectError::Coincide(_))) => {
            assert!(e.is_user_error(), "{e}");
            eprintln!("{e}");
        }
        Err(e) => panic!("unexpected error {e}"),
        Ok(x) => panic!("must be refused, got {} points", x.points.len()),
    }
}

fn sphere_view(eye: [f32; 3], fov: f32) -> View {
    View {
        width: 24,
        height: 24,
        eye,
        target: [23.5; 3],
        up: [0.0, 0.0, 1.0],
        fov,
        light: [-50.0, -80.0, 100.0],
        reflect: false,
        shadows: false,
    }
}

/// Volume ray casting at spacings 1e-8 .. 1e8 with the camera scaled alike:
/// the same hits (the kernels see the same voxel units; the camera differs by
/// an ulp, which moves hits by up to a few eps_hit = 1e-3 h as for clouds:
/// bound 1e-2 h = 0.02 voxel, measured 4.8e-3 voxel; except that a ray may
/// switch to or from ending in a cycle, whose middle is the hit, within
/// 0.05 h / max(cos, 0.2) = 0.5 voxel: at most 1% of the hits, measured one
/// hit 0.4 voxel off at 1e8; with the distance band's candidates, one of about
/// 600 hits 0.046 voxel off at 1e-8 and 1e-4), bit for bit for powers of two; and an eye 1e7 or
/// 1e8 voxels away, where `s + step` rounds to `s`, still returns a finite
/// image (the march is capped at the box diagonal over the step).
#[test]
fn volume_ray_casting_is_scale_free_and_far_eyes_return() {
    let base = Spec::cube(Shape::Sphere, 48).sample();
    // 48 x 48 pixels (about 600 hits): the 1% allowance counts rays
    let v = View {
        width: 48,
        height: 48,
        ..sphere_view([33.5, -66.5, 53.5], 30.0)
    };
    for backend in backends() {
        let dev = backend.device();
        let o = ExtractOptions::iso(127.5);
        let (reference, _) = raycast_volume(&base, &o, &v, &backend, &no_progress).unwrap();
        let hits = reference.hit_p.iter().filter(|p| p[3] == 1.0).count();
        assert!(hits > 100, "{hits} hits");
        for s in [1e-8, 1e-4, 1e4, 1e8, 2f64.powi(-30), 2f64.powi(30)] {
            let exact = s.log2().fract() == 0.0;
            let mut vol = base.clone();
            vol.spacing = [s; 3];
            let (f, _) =
                raycast_volume(&vol, &o, &scaled_view(&v, s), &backend, &no_progress).unwrap();
            let (mut differ, mut loose) = (0, 0);
            let mut worst_d = 0.0f64;
            for (p, q) in f.hit_p.iter().zip(&reference.hit_p) {
                if p[3] != q[3] {
                    differ += 1;
                } else if p[3] == 1.0 {
                    if exact {
                        let want = [0, 1, 2].map(|a| (q[a] as f64 * s) as f32);
                        assert_eq!([p[0], p[1], p[2]], want, "on {dev}: spacing {s}");
                    }
                    let d = (0..3)
                        .map(|a| (p[a] as f64 / s - q[a] as f64).abs())
                        .fold(0.0, f64::max);
                    worst_d = worst_d.max(d);
                    loose += (d > 0.02) as usize;
                }
            }
            eprintln!(
                "raycast on {dev}: spacing {s:e}: {differ} hits differ, {loose} beyond 0.02 voxel, worst {worst_d:.2e} voxel"
            );
            // a ray that ends in a cycle takes its middle, within 0.05 h / max(cos, 0.2) = 0.5 voxel
            assert!(
                differ * 100 <= hits && loose * 100 <= hits && worst_d <= 0.5,
                "on {dev}: spacing {s}"
            );
            if exact {
                assert_eq!(differ, 0, "on {dev}: spacing {s}");
            }
        }
        for dist in [1e7f64, 1e8] {
            // looking at the sphere from `dist` voxels away, through a narrow cone
            let dir = [0.1f64, -0.9, 0.3];
            let l = (dir.iter().map(|x| x * x).sum::<f64>()).sqrt();
            let eye = [0, 1, 2].map(|a| (23.5 + dist * dir[a] / l) as f32);
            let fov = (2.0 * (20.0 / dist).atan()).to_degrees() as f32;
            let t = std::time::Instant::now();
            let (f, _) =
                raycast_volume(&base, &o, &sphere_view(eye, fov), &backend, &no_progress).unwrap();
            assert!(
                f.hit_p
                    .iter()
                    .chain(&f.hit_n)
                    .all(|p| p.iter().all(|x| x.is_finite())),
                "on {dev}: non-finite hits at {dist:e}"
            );
            eprintln!(
                "raycast on {dev}: eye {dist:e} away: {} hits in {:.2} s",
                f.hit_p.iter().filter(|p| p[3] == 1.0).count(),
                t.elapsed().as_secs_f64()
            );
        }
    }
}

#[test]
fn degenerate_views_are_refused_naming_the_field() {
    let good = sphere_view([33.5, -66.5, 53.5], 30.0);
    assert_eq!(good.validate(), Ok(()));
    let cases: Vec<(&str, View)> = vec![
        (
            "eye",
            View {
                eye: [f32::NAN, 0.0, 0.0],
                ..good.clone()
            },
        ),
        (
            "eye",
            View {
                eye: [f32::INFINITY, 0.0, 0.0],
                ..good.clone()
            },
        ),
        (
            "target",
            View {
                target: [0.0, f32::NAN, 0.0],
                ..good.clone()
            },
        ),
        (
            "up",
            View {
                up: [0.0, 0.0, f32::NAN],
                ..good.clone()
            },
        ),
        (
            "light",
            View {
                light: [0.0, f32::NEG_INFINITY, 0.0],
                ..good.clone()
            },
        ),
        (
            "eye",
            View {
                eye: good.target,
                ..good.clone()
            },
        ),
        (
            "up",
            View {
                up: [0.0; 3],
                ..good.clone()
            },
        ),
        (
            "up",
            View {
                eye: [23.5, 23.5, 80.0],
                ..good.clone()
            },
        ),
        (
            "up",
            View {
                up: [-10.0, 90.0, -30.0],
                ..good.clone()
            },
        ),
        (
            "fov",
            View {
                fov: 0.0,
                ..good.clone()
            },
        ),
        (
            "fov",
            View {
                fov: 180.0,
                ..good.clone()
            },
        ),
        (
            "fov",
            View {
                fov: -5.0,
                ..good.clone()
            },
        ),
        (
            "fov",
            View {
                fov: f32::NAN,
                ..good.clone()
            },
        ),
        (
            "width",
            View {
                width: 0,
                ..good.clone()
            },
        ),
    ];
    let vol = Spec::cube(Shape::Sphere, 16).sample();
    let cloud = sphere_cloud(500, 1.0, [0.0; 3]);
    let mut prep = prepare(&cloud, &RenderOptions::default(), &Backend::Cpu).unwrap();
    for (field, v) in cases {
        let e = v.validate().expect_err(field);
        assert!(e.starts_with(field), "{field}: {e}");
        match raycast_volume(
            &vol,
            &ExtractOptions::iso(127.5),
            &v,
            &Backend::Cpu,
            &no_progress,
        ) {
            Err(e @ ExtractError::BadView(_)) => assert!(e.is_user_error()),
            _ => panic!("raycast_volume must refuse the {field} case"),
        }
        match prep.render(&v, &no_progress) {
            Err(e @ ProjectError::BadView(_)) => assert!(e.is_user_error()),
            _ => panic!("render must refuse the {field} case"),
        }
    }
}

/// The cloud ray tracer with an eye 1e7 radii away (its DDA and iterations
/// are bounded): a finite frame, in bounded time.
#[test]
fn cloud_render_with_a_far_eye_returns() {
    let cloud = sphere_cloud(3000, 1.0, [0.0; 3]);
    for backend in backends() {
        let mut prep = prepare(&cloud, &RenderOptions::default(), &backend).unwrap();
        for dist in [1e7f32, 1e8] {
            let v = View {
                width: 16,
                height: 16,
                eye: [0.1 * dist, -0.9 * dist, 0.3 * dist],
                target: [0.0; 3],
                up: [0.0, 0.0, 1.0],
                fov: (2.0 * (1.2 / dist as f64).atan()).to_degrees() as f32,
                light: [-3.0, -5.0, 4.0],
                reflect: true,
                shadows: true,
            };
            let f = prep.render(&v, &no_progress).unwrap();
            assert!(f
                .hit_p
                .iter()
                .chain(&f.hit_n)
                .all(|p| p.iter().all(|x| x.is_finite())));
            eprintln!(
                "render on {}: eye {dist:e} away: {} hits",
                backend.device(),
                f.hit_p.iter().filter(|p| p[3] == 1.0).count()
            );
        }
    }
}

/// With the paper's value band, values whose weight width k squared leaves
/// float32 (the weights are exp(-(v - f)^2 / k^2) in f32) are refused; the
/// distance band (k in voxels) takes values scaled by 1e-25 .. 1e25. Values
/// scaled by 1e-10 or 1e10 give about the same points (not bit for bit: the
/// scaled f32 values round differently, which may flip a voxel at the edge
/// of the candidate band; measured: the same count, within 1.4e-2 h).
#[test]
fn value_ranges_beyond_float32_weights_are_refused_by_the_value_band_only() {
    let base = torus();
    let reference = extract(
        &base,
        &ExtractOptions::iso(127.5),
        &Backend::Cpu,
        &no_progress,
    )
    .unwrap();
    let reference_value = extract(
        &base,
        &ExtractOptions {
            band: pss::Band::Value,
            ..ExtractOptions::iso(127.5)
        },
        &Backend::Cpu,
        &no_progress,
    )
    .unwrap();
    // the paper's value band squares k (value units): beyond float32 at 1e+-25;
    // the distance band measures k in voxels and takes every value scale
    for (s, band, ok) in [
        (1e-25f32, pss::Band::Value, false),
        (1e-10, pss::Band::Value, true),
        (1e10, pss::Band::Value, true),
        (1e25, pss::Band::Value, false),
        (1e-25f32, pss::Band::Distance, true),
        (1e-10, pss::Band::Distance, true),
        (1e10, pss::Band::Distance, true),
        (1e25, pss::Band::Distance, true),
    ] {
        let mut v = base.clone();
        for x in &mut v.data {
            *x *= s;
        }
        let o = ExtractOptions {
            band,
            ..ExtractOptions::iso(127.5 * s as f64)
        };
        let reference = if band == pss::Band::Value {
            &reference_value
        } else {
            &reference
        };
        match extract(&v, &o, &Backend::Cpu, &no_progress) {
            Ok(e) if ok => {
                let (n, n0) = (e.points.len(), reference.points.len());
                assert!(
                    n.abs_diff(n0) * 100 <= n0,
                    "values x {s} ({band:?} band): {n} vs {n0} points"
                );
                if n == n0 {
                    let d = worst(
                        &e.points.pos,
                        [0.0; 3],
                        [1.0; 3],
                        &reference.points.pos,
                        2.0,
                    );
                    eprintln!("values x {s:e} ({band:?} band): {n} points, worst {d:.2e} h");
                }
            }
            Err(e @ ExtractError::Scale(_)) if !ok => {
                assert!(
                    e.is_user_error() && e.to_string().contains("float32"),
                    "{e}"
                )
            }
            Err(e) => panic!("values x {s} ({band:?} band): unexpected error {e}"),
            Ok(_) => panic!("values x {s} ({band:?} band) must be refused"),
        }
    }
}
