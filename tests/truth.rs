//! The ray-traced PSS of real scans against the truth (issue 15): the
//! horse's and the dragon's own triangle meshes ray cast through a BVH with
//! the same camera rays, their vertices (no normals given) rendered as a
//! PSS, compared per pixel from fourteen cameras around them (the six axes
//! and the eight corners of the box, above and below), on the CPU twin and
//! every OpenCL device (`pss::truth`). `pss bench truth` prints the same
//! table at any size and writes the images.

use pss::render::{frame_box, prepare, RenderOptions};
use pss::truth::{cast_mesh, compare, views_around, views_corners, SAMPLED_SPACINGS};
use pss_tests::backends;

/// Coverage, see-through, depth and dark pixels within the targets
/// on every view of both scans. Before the ball test took the root inside
/// the ball (the nearer root of the quadratic often lies outside it while
/// the other is the surface), 2-10% of the interior pixels of these views
/// hit a surface behind the true one.
#[test]
fn real_scans_render_like_their_meshes_from_fourteen_cameras() {
    let cache = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/cache");
    for name in ["horse_48485v.ply", "dragon_vrip_res2_100250v.ply.gz"] {
        let p = cache.join(name);
        assert!(
            p.exists(),
            "{} missing: run data/fetch.sh (scripts/test does)",
            p.display()
        );
        let (mut cloud, tri) = pss_io::cloud::read_mesh(&p).unwrap();
        cloud.nrm = None;
        let bvh = pss_core::bvh::TriBvh::new(&cloud.pos, &tri);
        assert_eq!(bvh.len(), tri.len(), "{name}: every face is kept");
        for backend in backends() {
            let dev = backend.device();
            let mut prep = prepare(&cloud, &RenderOptions::default(), &backend).unwrap();
            let spacing = prep.norm.scale;
            // the six axis views, and eight oblique ones from the box's
            // corners, above and below (low cameras looking up)
            let views = views_around(&cloud.pos, 256, 256, 30.0)
                .into_iter()
                .chain(views_corners(&cloud.pos, 256, 256, 30.0));
            for (view_name, view) in views {
                let frame = prep.render(&view, &|_, _, _| {}).unwrap();
                let cast = cast_mesh(
                    &bvh,
                    &cloud.pos,
                    &tri,
                    &view,
                    (SAMPLED_SPACINGS * spacing) as f32,
                );
                let st = compare(&view_name, &frame, &view, &cast, &bvh, spacing, None);
                let at = format!("{name} {view_name} on {dev}: {st:?}");
                assert!(st.interior > 2500, "{at}: the object fills the view");
                assert!(
                    st.unsampled * 10 < st.interior,
                    "{at}: most of the mesh is sampled"
                );
                assert!(st.coverage >= 0.995, "{at}: coverage");
                // the target: at most 0.5% false hits (behind, off
                // the surface or outside it); with h = 2.5 spacings the
                // dragon's rounded horns and spines gave up to 1.2%
                assert!(st.false_hits <= 0.005, "{at}: false hits");
                assert!(st.depth_median <= 0.5, "{at}: median depth error");
                assert!(st.depth_p95 <= 2.0, "{at}: p95 depth error");
                assert!(
                    st.near_black <= 0.15,
                    "{at}: dark pixels with the default light"
                );
            }
        }
    }
}

/// The default camera looks along the thinnest axis of the box (the largest
/// silhouette) with a stated up vector, and the light sits above and to the
/// left of the eye, on the side the camera sees.
#[test]
fn default_camera_sees_the_largest_silhouette_and_its_light_follows_it() {
    let boxed = |e: [f32; 3]| -> Vec<[f32; 3]> {
        (0..8)
            .map(|k| [0, 1, 2].map(|a| if k >> a & 1 == 1 { e[a] } else { -e[a] }))
            .collect()
    };
    for (ext, axis, up) in [
        ([0.1, 2.0, 1.0], 0usize, [0.0, 0.0, 1.0]),
        ([2.0, 0.1, 1.0], 1, [0.0, 0.0, 1.0]),
        ([2.0, 1.0, 0.1], 2, [0.0, 1.0, 0.0]),
    ] {
        let v = frame_box(&boxed(ext), 64, 48, 30.0);
        let d: Vec<f32> = (0..3).map(|a| v.target[a] - v.eye[a]).collect();
        let len = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
        // mostly along the thin axis (20 degrees of elevation)
        assert!(d[axis].abs() / len > 0.9, "{ext:?}: view {d:?}");
        assert_eq!(v.up, up, "{ext:?}");
        // the light is on the eye's side of the object, above the view axis
        let l: Vec<f32> = (0..3).map(|a| v.light[a] - v.target[a]).collect();
        let towards_eye = -(0..3).map(|a| l[a] * d[a]).sum::<f32>();
        assert!(
            towards_eye > 0.0,
            "{ext:?}: light {:?} behind the object",
            v.light
        );
        let above = (0..3).map(|a| (v.light[a] - v.eye[a]) * up[a]).sum::<f32>();
        assert!(above > 0.0, "{ext:?}: light {:?} below the eye", v.light);
    }
}

/// A scan whose density varies 10x across its surface (the horse's
/// vertices, one in ten kept above its median height: body, neck and head;
/// all below: the legs), against its mesh from six cameras. With the
/// global h the sparse half lets rays through (68-94% coverage, 8-62% of
/// the interior pixels hit a surface behind the true one, measured);
/// `--adaptive-h` gives its samples an h and a ball that follow their
/// spacing: no holes and no see-through. The hits off the surface left
/// (muzzle and ears, thinner there than two of their h) are the sampling's:
/// the same vertices thinned 10x everywhere render them the same with their
/// own global h (BENCHMARKS.md), so they get a bound, not the dense target.
#[test]
fn a_scan_sampled_ten_times_more_sparsely_on_one_half_renders_whole_with_adaptive_h() {
    let (full, tri, bvh, cloud) = pss_tests::thinned_horse(10, 2);
    assert!(
        cloud.len() * 10 < full.len() * 6,
        "half the vertices thinned 10x"
    );
    let views = views_around(&full.pos, 160, 160, 30.0);
    for (k, backend) in backends().iter().enumerate() {
        let dev = backend.device();
        let adaptive = RenderOptions {
            adaptive: true,
            ..Default::default()
        };
        let mut prep = prepare(&cloud, &adaptive, backend).unwrap();
        assert!(prep.levels.len() >= 3, "{dev}: {:?}", prep.stats);
        let mut global =
            (k == 0).then(|| prepare(&cloud, &RenderOptions::default(), backend).unwrap());
        let spacing = prep.norm.scale;
        let local = pss::truth::LocalSpacing::new(&cloud.pos, spacing);
        if k == 0 {
            // the samples' own spacing: the mean's in the dense half (the
            // legs), about sqrt(10) of it in the sparse one
            let z = |f: fn(f32, f32) -> f32, x| full.pos.iter().fold(x, |m, p| f(m, p[2]));
            let (lo, hi) = (
                [0.0, 0.0, z(f32::min, f32::INFINITY)],
                [0.0, 0.0, z(f32::max, f32::NEG_INFINITY)],
            );
            let band = |a: f32, b: f32| {
                let (a, b) = (lo[2] + a * (hi[2] - lo[2]), lo[2] + b * (hi[2] - lo[2]));
                let mut v: Vec<f64> = (full.pos.iter())
                    .filter(|p| (a..b).contains(&p[2]))
                    .map(|p| local.at(*p) / spacing)
                    .collect();
                v.sort_by(f64::total_cmp);
                v[v.len() / 2]
            };
            let (legs, back) = (band(0.2, 0.4), band(0.7, 0.9));
            assert!(legs < 1.3, "{dev}: local spacing in the dense half {legs}");
            assert!(
                (2.2..4.5).contains(&back),
                "{dev}: local spacing in the sparse half {back}"
            );
        }
        let (mut worst_global, mut worst_behind) = (0f64, 0f64);
        for (view_name, view) in &views {
            let mesh = (&full.pos[..], &tri[..], &bvh);
            let (st, cast) = against_mesh(&mut prep, (view_name, view), mesh, &local);
            let at = format!("{view_name} on {dev}: {st:?}");
            assert!(st.coverage >= 0.995, "{at}: coverage");
            // see-through: 0.05-0.36% (0.17-0.81% when the samples on the
            // sparse side of the density step kept the global h: a line of
            // it along the step)
            assert!(st.behind <= 0.005, "{at}: see-through");
            // false hits in the dense half's spacing (measured 0.3-1.7%, on
            // the ears and the muzzle), and in the samples' own (0.15-0.44%;
            // 0.21-1.24% before thin parts shrank their fits' h,
            // `pss::project::bend_ratios`)
            assert!(st.false_hits <= 0.03, "{at}: false hits");
            assert!(
                st.false_hits_local <= 0.006,
                "{at}: false hits, local spacing"
            );
            assert!(st.depth_median <= 0.5, "{at}: median depth error");
            assert!(st.depth_p95 <= 2.0, "{at}: p95 depth error");
            assert!(st.near_black <= 0.15, "{at}: dark pixels");
            worst_behind = worst_behind.max(st.behind);
            if let Some(g) = global.as_mut() {
                let frame = g.render(view, &|_, _, _| {}).unwrap();
                let gs = compare(view_name, &frame, view, &cast, &bvh, spacing, None);
                worst_global = worst_global.max(gs.behind + gs.missed);
            }
        }
        if global.is_some() {
            assert!(
                worst_global > 0.1 && worst_global > 10.0 * worst_behind,
                "{dev}: the global h should fail this cloud ({worst_global}), or the test shows nothing"
            );
        }
    }
}

/// The horse at a tenth of its vertices, everywhere (4,851 samples): its
/// legs, 3-4 spacings across, are thinner than the balls, whose fits then
/// have no clear normal and stood out of them as fins (false hits in the
/// local spacing 0.7-4.5% per view, 3.1% over the six). Thin parts shrink
/// their fits' h (`pss::project::bend_ratios`) and keep their balls:
/// 0.6-4.2%, 1.4% over the six (the bottom view's hooves the worst).
#[test]
fn a_sparse_scan_of_thin_legs_renders_without_fins() {
    let (full, tri, bvh, cloud) = pss_tests::thinned_horse(10, 3);
    let views = views_around(&full.pos, 160, 160, 30.0);
    for backend in backends() {
        let dev = backend.device();
        let opts = RenderOptions {
            adaptive: true,
            ..Default::default()
        };
        let mut prep = prepare(&cloud, &opts, &backend).unwrap();
        assert!(
            prep.stats.bent_points * 10 >= cloud.len(),
            "{dev}: thin parts found: {:?}",
            prep.stats
        );
        let spacing = prep.norm.scale;
        let local = pss::truth::LocalSpacing::new(&cloud.pos, spacing);
        let mut sum = 0.0;
        for (view_name, view) in &views {
            let mesh = (&full.pos[..], &tri[..], &bvh);
            let (st, _) = against_mesh(&mut prep, (view_name, view), mesh, &local);
            let at = format!("{view_name} on {dev}: {st:?}");
            assert!(st.coverage >= 0.99, "{at}: coverage");
            assert!(
                st.false_hits_local <= 0.05,
                "{at}: false hits, local spacing"
            );
            sum += st.false_hits_local;
        }
        let mean = sum / views.len() as f64;
        assert!(mean <= 0.02, "{dev}: false hits over the six views {mean}");
    }
}

/// One view of `prep` against the mesh (`pos`, `tri`, `bvh`), with the false
/// hits also in the local spacing; the mesh's cast for further checks.
fn against_mesh(
    prep: &mut pss::render::Prepared,
    (name, view): (&str, &pss::render::View),
    (pos, tri, bvh): (&[[f32; 3]], &[[u32; 3]], &pss_core::bvh::TriBvh),
    local: &pss::truth::LocalSpacing,
) -> (pss::truth::TruthStats, pss::truth::MeshCast) {
    let spacing = prep.norm.scale;
    let cast = cast_mesh(bvh, pos, tri, view, (SAMPLED_SPACINGS * spacing) as f32);
    let frame = prep.render(view, &|_, _, _| {}).unwrap();
    let st = compare(name, &frame, view, &cast, bvh, spacing, Some(local));
    (st, cast)
}

/// Shadow rays on the real scans against the mesh's (through the BVH), from
/// six cameras with the default light: no self-shadowing on lit surfaces,
/// and the shadows the mesh casts are cast.
#[test]
fn real_scans_cast_the_shadows_of_their_meshes() {
    let cache = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/cache");
    for name in ["horse_48485v.ply", "dragon_vrip_res2_100250v.ply.gz"] {
        let (mut cloud, tri) = pss_io::cloud::read_mesh(&cache.join(name)).unwrap();
        cloud.nrm = None;
        let bvh = pss_core::bvh::TriBvh::new(&cloud.pos, &tri);
        for backend in backends() {
            let dev = backend.device();
            let mut prep = prepare(&cloud, &RenderOptions::default(), &backend).unwrap();
            let spacing = prep.norm.scale;
            for (view_name, view) in views_around(&cloud.pos, 128, 128, 30.0) {
                let lit = prep.render(&view, &|_, _, _| {}).unwrap();
                let sv = pss::render::View {
                    shadows: true,
                    ..view.clone()
                };
                let shadowed = prep.render(&sv, &|_, _, _| {}).unwrap();
                let cast = cast_mesh(
                    &bvh,
                    &cloud.pos,
                    &tri,
                    &view,
                    (SAMPLED_SPACINGS * spacing) as f32,
                );
                let st = pss::truth::compare_shadows(
                    &view_name, &lit, &shadowed, &view, &cast, &bvh, spacing,
                );
                eprintln!("{name} {view_name} on {dev}: {st:?}");
                let at = format!("{name} {view_name} on {dev}: {st:?}");
                assert!(st.compared > 1000, "{at}: enough pixels");
                assert!(st.false_shadow <= 0.02, "{at}: self-shadowing");
                if st.mesh_shadowed >= 50 {
                    assert!(st.missed_shadow <= 0.15, "{at}: shadows not cast");
                }
            }
        }
    }
}
