//! Ray casting volume PSS (section 5): an analytic sphere volume is covered
//! away from its silhouette, hits lie on the sphere, normals are right; the
//! kernel matches its CPU twin.

use pss::render::{raycast_volume, View};
use pss::{Backend, ExtractOptions};
use pss_core::synth::{Shape, Spec};
use pss_tests::runtimes;

fn view(w: u32) -> View {
    View {
        width: w,
        height: w,
        eye: [23.5 + 10.0, 23.5 - 90.0, 23.5 + 30.0],
        target: [23.5, 23.5, 23.5],
        up: [0.0, 0.0, 1.0],
        fov: 14.0,
        light: [-50.0, -80.0, 100.0],
        reflect: false,
        shadows: false,
    }
}

#[test]
fn sphere_volume_coverage_distance_normals_and_parity() {
    let spec = Spec::cube(Shape::Sphere, 48);
    let vol = spec.sample();
    let v = view(80);
    let (c, r) = ([23.5f64; 3], 0.3 * 47.0);
    let mut backends = vec![Backend::Cpu];
    backends.extend(runtimes().into_iter().map(|r| Backend::OpenCl(Box::new(r))));
    for refine in [false, true] {
        let stage = if refine { "refine" } else { "predictor" };
        let mut frames = Vec::new();
        for backend in &backends {
            let (frame, stats) = raycast_volume(
                &vol,
                &stage_options(127.5, refine),
                &v,
                backend,
                &|_, _, _| {},
            )
            .unwrap();
            let rp = v.params(
                &pss_core::CloudParams {
                    h: stats.h as f32,
                    ..Default::default()
                },
                8,
            );
            let (mut inside, mut covered, mut false_hits) = (0, 0, 0);
            let mut d2 = 0.0;
            let mut worst_angle: f64 = 0.0;
            let mut back = 0;
            for pix in 0..v.width * v.height {
                let (o, d) = pss_core::cpu::render::camera_ray(&rp, pix);
                let e = [o.x as f64 - c[0], o.y as f64 - c[1], o.z as f64 - c[2]];
                let b = e[0] * d.x as f64 + e[1] * d.y as f64 + e[2] * d.z as f64;
                let ee = e[0] * e[0] + e[1] * e[1] + e[2] * e[2];
                let closest = (ee - b * b).max(0.0).sqrt();
                let got = frame.hit_p[pix as usize][3] == 1.0;
                if closest < r - 1.0 {
                    inside += 1;
                    covered += got as usize;
                } else if closest > r + 1.0 && got {
                    false_hits += 1;
                }
                // distances and normals away from the silhouette (grazing rays)
                if got && closest < r - 1.0 {
                    let q = frame.hit_p[pix as usize];
                    let m = frame.hit_n[pix as usize];
                    let dv = [q[0] as f64 - c[0], q[1] as f64 - c[1], q[2] as f64 - c[2]];
                    let len = (dv[0] * dv[0] + dv[1] * dv[1] + dv[2] * dv[2]).sqrt();
                    d2 += (len - r).powi(2);
                    let cosang =
                        (dv[0] * m[0] as f64 + dv[1] * m[1] as f64 + dv[2] * m[2] as f64) / len;
                    worst_angle = worst_angle.max(cosang.clamp(-1.0, 1.0).acos().to_degrees());
                    back += (cosang < 0.0) as usize;
                }
            }
            let rms = (d2 / covered.max(1) as f64).sqrt();
            eprintln!("volume sphere, {stage}, on {}: {covered}/{inside} covered, {false_hits} false, rms {rms:.4} voxel, worst normal {worst_angle:.2} deg, {back} back-side hits, iterations {:.2}", backend.device(), stats.mean_iterations);
            assert!(
                covered * 100 >= inside * 99,
                "{stage}: {covered} of {inside}"
            );
            assert_eq!(false_hits, 0, "{stage}");
            // the refinement's surface is extraction's: a tenth of the predictor's error
            let (rms_max, angle_max) = if refine { (0.01, 2.0) } else { (0.1, 10.0) };
            assert!(rms <= rms_max, "{stage}: rms {rms} voxel");
            assert!(
                worst_angle <= angle_max,
                "{stage}: normal {worst_angle} deg"
            );
            frames.push(frame);
        }
        // parity: every device against the CPU twin: hits, normals and
        // colours bit for bit on PoCL (the twin repeats the kernels'
        // operations in their order), close elsewhere
        let cpu = &frames[0];
        let bits = |v: &[f32; 4]| v.map(f32::to_bits);
        for (f, be) in frames.iter().zip(&backends).skip(1) {
            let n = cpu.hit_p.len();
            assert!(f.hit_p.len() == n && f.hit_n.len() == n && f.rgba.len() == n);
            let exact = matches!(be, Backend::OpenCl(rt) if rt.info.is_pocl());
            let not_bits = (0..n)
                .filter(|&k| {
                    cpu.rgba[k] != f.rgba[k]
                        || bits(&cpu.hit_p[k]) != bits(&f.hit_p[k])
                        || bits(&cpu.hit_n[k]) != bits(&f.hit_n[k])
                })
                .count();
            let mismatch = (0..n).filter(|&k| cpu.hit_p[k][3] != f.hit_p[k][3]).count();
            let both: Vec<usize> = (0..n)
                .filter(|&k| cpu.hit_p[k][3] == 1.0 && f.hit_p[k][3] == 1.0)
                .collect();
            let worst = |a: &[[f32; 4]], b: &[[f32; 4]]| {
                both.iter()
                    .map(|&k| {
                        (0..3)
                            .map(|q| (a[k][q] - b[k][q]).abs())
                            .fold(0.0, f32::max)
                    })
                    .fold(0.0, f32::max)
            };
            let (worst_p, worst_n) = (worst(&cpu.hit_p, &f.hit_p), worst(&cpu.hit_n, &f.hit_n));
            let worst_rgba = both
                .iter()
                .map(|&k| {
                    let (a, b) = (cpu.rgba[k].to_le_bytes(), f.rgba[k].to_le_bytes());
                    (0..4)
                        .map(|q| (a[q] as i32 - b[q] as i32).abs())
                        .max()
                        .unwrap()
                })
                .max()
                .unwrap_or(0);
            eprintln!(
                "raycast parity ({stage}) on {}: {mismatch} of {n} pixels differ in hit, worst {worst_p:.2e} voxel, normal {worst_n:.2e}, colour {worst_rgba}; {not_bits} not bit-identical",
                be.device()
            );
            if exact {
                let k = (0..n).find(|&k| {
                    cpu.rgba[k] != f.rgba[k]
                        || bits(&cpu.hit_p[k]) != bits(&f.hit_p[k])
                        || bits(&cpu.hit_n[k]) != bits(&f.hit_n[k])
                });
                assert!(
                    k.is_none(),
                    "{stage} on {}: {not_bits} of {n} pixels not bit-identical to the CPU twin, first {k:?}: cpu {:x} {:?} {:?} vs {:x} {:?} {:?}",
                    be.device(),
                    cpu.rgba[k.unwrap()],
                    cpu.hit_p[k.unwrap()],
                    cpu.hit_n[k.unwrap()],
                    f.rgba[k.unwrap()],
                    f.hit_p[k.unwrap()],
                    f.hit_n[k.unwrap()]
                );
                continue;
            }
            assert!(
                mismatch * 200 <= n && worst_p < 0.01,
                "{stage}: {mismatch} mismatches, worst {worst_p}"
            );
            assert!(worst_n < 1e-3, "{stage}: normals differ by {worst_n}");
            assert!(
                worst_rgba <= 2,
                "{stage}: colours differ by {worst_rgba} of 255"
            );
        }
    }
}

/// `pss render VOLUME`'s options at `iso`: the refinement's surface (the
/// command line's default) or the paper's predictor.
fn stage_options(iso: f64, refine: bool) -> ExtractOptions {
    let mut o = ExtractOptions::iso(iso);
    o.refine = refine.then(Default::default);
    o
}

/// The ray cast PSS of a real, skull-stripped MRI (the MNI brain at iso 90)
/// against the marching-cubes mesh of the same iso-value, ray cast through a
/// BVH with the same rays, from the six axis views (`pss::truth`; `pss bench
/// truth --volume` prints the table). The brain mask's edge is a step from 0
/// to grey or white matter with no voxel within the paper's value band of
/// the iso-value; with that band for the predictor's candidates 21-25% of the
/// top and back views' interior pixels saw through it to the cortex behind
/// (depth p95 100-156 voxels); with the extraction's distance band 1.2-3.1%
/// (the midline fissure, one or two voxels wide, and terraces of the mask
/// seen at grazing angles).
#[test]
fn a_skull_stripped_brain_is_ray_cast_like_its_marching_cubes_mesh() {
    let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../data/cache/mni152_t1_197x233x189_u8.nii.gz");
    assert!(p.exists(), "{} missing: run data/fetch.sh", p.display());
    let vol = pss_io::read_volume(&p, &Default::default()).unwrap();
    for backend in pss_tests::backends() {
        let dev = backend.device();
        for refine in [false, true] {
            for (name, st) in against_marching_cubes(&vol, 90.0, refine, &backend) {
                let at = format!("MNI iso 90 {name}, refine {refine}, on {dev}: {st:?}");
                eprintln!("{at}");
                assert!(st.interior > 5000, "{at}: the brain fills the view");
                assert!(st.coverage >= 0.995, "{at}: coverage");
                // the refinement: the false-hit target of issue 15 (0.5%)
                let (behind, false_hits) = if refine {
                    (0.0075, 0.0075)
                } else {
                    (0.05, 0.06)
                };
                assert!(st.behind <= behind, "{at}: see-through");
                assert!(st.false_hits <= false_hits, "{at}: false hits");
                assert!(st.depth_median <= 0.5, "{at}: median depth error (voxels)");
                assert!(st.depth_p95 <= 2.5, "{at}: p95 depth error (voxels)");
            }
        }
    }
}

/// The same brain with every fifth slice kept (spacing 1, 1, 5 mm, as
/// clinical CT and many MRI series are acquired), against the marching
/// cubes of that volume. The predictor's neighbourhood changes by a slice
/// as the ray point moves, and its points cycled 0.1-0.3 h apart without
/// converging: the rays so given up went on to a surface behind (see-through
/// 5-17% of the interior pixels, in lines along the slices). The cycle's
/// middle is the hit now (`RAYCAST_CYCLE`), and the band holds an end of
/// every marching-cubes edge (`pss_core::weights`): 2.7-8.2% at 128 px, the
/// rest at the midline fissure and the mask's terraces, which the slices
/// make five times as tall. (The marching cubes are terraced too: "off"
/// counts hits on the smooth PSS between their steps.)
#[test]
fn a_brain_in_thick_slices_is_ray_cast_without_seeing_through_between_them() {
    let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../data/cache/mni152_t1_197x233x189_u8.nii.gz");
    assert!(p.exists(), "{} missing: run data/fetch.sh", p.display());
    let full = pss_io::read_volume(&p, &Default::default()).unwrap();
    let [nx, ny, nz] = full.dims;
    let keep: Vec<usize> = (0..nz).step_by(5).collect();
    let mut data = Vec::with_capacity(nx * ny * keep.len());
    for &k in &keep {
        data.extend_from_slice(&full.data[k * nx * ny..(k + 1) * nx * ny]);
    }
    let vol = pss_core::Volume {
        dims: [nx, ny, keep.len()],
        spacing: [full.spacing[0], full.spacing[1], 5.0 * full.spacing[2]],
        data,
        ..full
    };
    for backend in pss_tests::backends() {
        let dev = backend.device();
        for refine in [false, true] {
            let mut worst = 0f64;
            for (name, st) in against_marching_cubes(&vol, 90.0, refine, &backend) {
                eprintln!(
                    "thick MNI {name}, refine {refine}, on {dev}: coverage {:.4} behind {:.4} off {:.4} false {:.4}",
                    st.coverage, st.behind, st.off, st.false_hits
                );
                assert!(st.coverage >= 0.99, "{name} on {dev}: coverage {st:?}");
                worst = worst.max(st.behind);
            }
            // the refinement's ball spans several slices where the
            // predictor's plane has one or two
            let bound = if refine { 0.01 } else { 0.10 };
            assert!(
                worst <= bound,
                "{dev}, refine {refine}: see-through {worst}"
            );
        }
    }
}

/// The volume's PSS ray cast at `iso` (`pss render VOLUME`) against the
/// marching cubes of the same iso-value, ray cast through a BVH with the
/// same rays, from the six axis views at 128 px (`pss::truth`).
fn against_marching_cubes(
    vol: &pss_core::Volume,
    iso: f64,
    refine: bool,
    backend: &pss::Backend,
) -> Vec<(String, pss::truth::TruthStats)> {
    let mesh = pss_core::mesh::marching_cubes(vol, iso as f32);
    let bvh = pss_core::bvh::TriBvh::new(&mesh.pos, &mesh.tri);
    let spacing = vol.voxel_unit();
    pss::truth::views_around(&mesh.pos, 128, 128, 30.0)
        .into_iter()
        .map(|(name, view)| {
            let (frame, _) = raycast_volume(
                vol,
                &stage_options(iso, refine),
                &view,
                backend,
                &|_, _, _| {},
            )
            .unwrap();
            let cast = pss::truth::cast_mesh(
                &bvh,
                &mesh.pos,
                &mesh.tri,
                &view,
                (pss::truth::SAMPLED_SPACINGS * spacing) as f32,
            );
            let st = pss::truth::compare(&name, &frame, &view, &cast, &bvh, spacing, None);
            (name, st)
        })
        .collect()
}

/// `--shadows` on a volume: two spheres on the x axis, the light far along
/// -x, so the first shades the light-facing half of the second (every
/// point of it within the first's radius of the axis), and neither shades
/// its own lit side (no self-shadowing: the shadow ray starts a march step
/// off the surface). Both stages, every backend.
#[test]
fn a_volume_casts_shadows_and_not_on_itself() {
    let (nx, ny, nz) = (96usize, 48usize, 48usize);
    let (ca, cb, r) = ([24.0f32, 23.5, 23.5], [72.0f32, 23.5, 23.5], 11.0f32);
    let mut data = Vec::with_capacity(nx * ny * nz);
    for k in 0..nz {
        for j in 0..ny {
            for i in 0..nx {
                let p = [i as f32, j as f32, k as f32];
                let d = |c: [f32; 3]| {
                    ((p[0] - c[0]).powi(2) + (p[1] - c[1]).powi(2) + (p[2] - c[2]).powi(2)).sqrt()
                        - r
                };
                let dist = d(ca).min(d(cb));
                data.push(127.5 * (1.0 - (dist / 1.5).tanh()));
            }
        }
    }
    let vol = pss_core::Volume {
        dims: [nx, ny, nz],
        spacing: [1.0; 3],
        origin: [0.0; 3],
        data,
        dtype: pss_core::DType::F32,
    };
    let mut view = View {
        width: 192,
        height: 128,
        eye: [48.0, -130.0, 23.5],
        target: [48.0, 23.5, 23.5],
        up: [0.0, 0.0, 1.0],
        fov: 30.0,
        light: [-400.0, 23.5, 23.5],
        reflect: false,
        shadows: false,
    };
    for backend in pss_tests::backends() {
        for refine in [false, true] {
            let at = format!("refine {refine} on {}", backend.device());
            view.shadows = false;
            let (plain, _) = raycast_volume(
                &vol,
                &stage_options(127.5, refine),
                &view,
                &backend,
                &|_, _, _| {},
            )
            .unwrap();
            view.shadows = true;
            let (shaded, _) = raycast_volume(
                &vol,
                &stage_options(127.5, refine),
                &view,
                &backend,
                &|_, _, _| {},
            )
            .unwrap();
            let (mut b_lit, mut b_dark, mut a_lit, mut a_changed) = (0, 0, 0, 0);
            for k in 0..plain.rgba.len() {
                let (p, n) = (plain.hit_p[k], plain.hit_n[k]);
                if p[3] != 1.0 || shaded.hit_p[k][3] != 1.0 {
                    continue;
                }
                // facing the light (-x) clearly, away from the rims
                if !(-n[0] > 0.3) {
                    continue;
                }
                let off_axis = ((p[1] - 23.5).powi(2) + (p[2] - 23.5).powi(2)).sqrt();
                if p[0] > 48.0 && off_axis < r - 1.5 {
                    b_lit += 1;
                    b_dark += (shaded.rgba[k] != plain.rgba[k]) as usize;
                } else if p[0] < 48.0 {
                    a_lit += 1;
                    a_changed += (shaded.rgba[k] != plain.rgba[k]) as usize;
                }
            }
            eprintln!("shadows, {at}: second sphere {b_dark} of {b_lit} lit pixels shaded, first {a_changed} of {a_lit} changed");
            assert!(b_lit > 100 && a_lit > 100, "{at}: {b_lit} / {a_lit} pixels");
            assert!(
                b_dark * 100 >= b_lit * 99,
                "{at}: the shadow: {b_dark} of {b_lit}"
            );
            assert!(
                a_changed * 200 <= a_lit,
                "{at}: self-shadowing: {a_changed} of {a_lit}"
            );
        }
    }
}

/// The default camera of a volume frames its iso-surface's box without a
/// few specks of noise that cross the iso-value far from it (a noisy MRI's
/// view framed the whole volume, the brain small in it).
#[test]
fn the_surface_box_leaves_out_far_specks() {
    let mut vol = Spec::cube(Shape::Sphere, 64).sample();
    let clean = pss::render::surface_box(&vol, 127.5).unwrap();
    let [nx, ny, _] = vol.dims;
    for (i, j, k) in [(1, 1, 1), (62, 2, 60), (3, 61, 2)] {
        vol.data[(k * ny + j) * nx + i] = 255.0;
    }
    let specks = pss::render::surface_box(&vol, 127.5).unwrap();
    assert_eq!(specks, clean, "{specks:?} against {clean:?}");
    assert!(
        clean.0.iter().all(|&x| x > 5) && clean.1.iter().all(|&x| x < 58),
        "{clean:?}"
    );
}
