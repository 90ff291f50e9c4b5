//! The MNI ICBM152 brain MRI (fetched by data/fetch.sh): extraction on every
//! backend gives finite points inside the volume, oriented outward, and the
//! backends agree.

use pss::{extract, Backend, ExtractOptions, Stage};
use pss_io::raw::RawOptions;
use pss_tests::runtimes;
use std::path::Path;

#[test]
fn mni_brain_extracts_on_every_backend() {
    let p =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/cache/mni152_t1_197x233x189_u8.nii.gz");
    assert!(
        p.exists(),
        "{} missing: run data/fetch.sh mni (scripts/test does)",
        p.display()
    );
    let vol = pss_io::read_volume(&p, &RawOptions::default()).unwrap();
    let mut o = ExtractOptions::iso(90.0);
    o.stage = Stage::Predictor;
    let mut counts = Vec::new();
    for backend in std::iter::once(Backend::Cpu)
        .chain(runtimes().into_iter().map(|r| Backend::OpenCl(Box::new(r))))
    {
        let e = extract(&vol, &o, &backend, &|_, _, _| {}).unwrap();
        let pts = &e.points;
        // a surface sampling: about as many points as marching cubes has
        // vertices on the same iso-value (166,894), at most 3x
        let mc = pss_core::mesh::marching_cubes(&vol, 90.0).pos.len();
        assert!(
            pts.len() * 10 > mc * 8 && pts.len() < 3 * mc,
            "{} points against {mc} marching-cubes vertices",
            pts.len()
        );
        assert!(
            e.stats.dropped * 100 < e.stats.candidates,
            "{} of {} dropped",
            e.stats.dropped,
            e.stats.candidates
        );
        let lo = vol.origin.map(|o| o as f32 - 1.0);
        let hi = [0, 1, 2]
            .map(|a| (vol.origin[a] + (vol.dims[a] - 1) as f64 * vol.spacing[a]) as f32 + 1.0);
        let mut centre = [0f64; 3];
        for p in &pts.pos {
            assert!(p.iter().all(|x| x.is_finite()));
            assert!(
                (0..3).all(|a| p[a] >= lo[a] && p[a] <= hi[a]),
                "{p:?} outside the volume"
            );
            for a in 0..3 {
                centre[a] += p[a] as f64 / pts.len() as f64;
            }
        }
        // normals point from bright tissue to dark: mostly away from the head's centre
        let outward = pts
            .pos
            .iter()
            .zip(&pts.nrm)
            .filter(|(p, n)| {
                (0..3)
                    .map(|a| (p[a] as f64 - centre[a]) * n[a] as f64)
                    .sum::<f64>()
                    > 0.0
            })
            .count();
        assert!(
            outward * 10 > pts.len() * 6,
            "only {outward} of {} normals point outward",
            pts.len()
        );
        counts.push((backend.device(), pts.len()));
    }
    let n0 = counts[0].1 as i64;
    for (dev, n) in &counts {
        assert!(
            (*n as i64 - n0).abs() * 1000 <= n0,
            "{dev}: {n} points vs {n0} on the CPU reference"
        );
    }
}

/// The refinement on the MNI brain at a mid-grey iso-value (130), where
/// sulci bring two sheets of the surface within a few voxels: the
/// corrector's points there sit in the gap, the fit's zero lies beyond 2h
/// of them, and 14% of the points kept their corrector position (more than
/// 1 voxel off the value surface for 16.5% of all). A point the fit cannot
/// refine is tried again from its candidate voxel, which lies in the band.
#[test]
fn mni_brain_refined_points_lie_on_the_value_surface() {
    let iso = 130.0;
    let (vol, e) = refined_brain(iso);
    let n = e.points.pos.len();
    assert!(
        e.stats.unrefined * 100 <= n,
        "{} of {n} points unrefined",
        e.stats.unrefined
    );
    // first-order distance to the trilinear field's iso-surface, in voxels
    let value = |q: [f32; 3]| pss::color::sample(&vol, q);
    let far = e
        .points
        .pos
        .iter()
        .filter(|q| {
            let g: f64 = (0..3)
                .map(|a| {
                    let (mut lo, mut hi) = (**q, **q);
                    lo[a] -= 0.5;
                    hi[a] += 0.5;
                    (value(hi) - value(lo)).powi(2)
                })
                .sum::<f64>()
                .sqrt();
            (value(**q) - iso).abs() > g
        })
        .count();
    eprintln!(
        "{n} points, {} unrefined, {far} more than 1 voxel off the value surface",
        e.stats.unrefined
    );
    assert!(
        far * 100 <= 5 * n,
        "{far} of {n} points more than 1 voxel off the value surface"
    );
}

/// The brain's mesh at iso 90 (an integer iso on uint8 samples: many lie
/// at it) has no slivers: marching cubes keeps its vertices 1e-3 of an
/// edge off such a sample, and the faces about it, 1e-3 voxel across, were
/// taken by Open3D's `is_self_intersecting` (which tests with an absolute
/// tolerance) for 25 overlapping pairs. Their edges are collapsed, and the
/// mesh stays watertight in one topology.
#[test]
fn mni_brain_mesh_has_no_slivers() {
    let p =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/cache/mni152_t1_197x233x189_u8.nii.gz");
    assert!(p.exists(), "{} missing: run data/fetch.sh mni", p.display());
    let vol = pss_io::read_volume(&p, &RawOptions::default()).unwrap();
    let backend = runtimes()
        .into_iter()
        .next()
        .map(|r| Backend::OpenCl(Box::new(r)))
        .unwrap_or(Backend::Cpu);
    let (m, _, _) = pss::extract::refined_marching_cubes(
        &vol,
        &ExtractOptions::iso(90.0),
        &backend,
        &|_, _, _| {},
    )
    .unwrap();
    let q = m.quality();
    assert!(q.is_watertight(), "{q:?}");
    let min = pss_core::mesh::SLIVER_EDGE * vol.voxel_unit() as f32;
    let short = m.short_edges(min);
    // marching cubes alone has thousands
    let mc_short = pss_core::mesh::marching_cubes(&vol, 90.0).short_edges(min);
    assert!(mc_short > 1000, "marching cubes' slivers: {mc_short}");
    assert!(
        short * 100 < mc_short,
        "{short} edges under {min} left (marching cubes {mc_short})"
    );
}

/// The MNI template is left-right symmetric: candidates either side of its
/// midline fold onto one refined point (83 of them at iso 90 bit for bit,
/// 81 more 7.6e-6 voxel apart). The output keeps one of each (no two points
/// within 1e-3 voxel), and counts the others.
#[test]
fn mni_brain_points_are_distinct() {
    let (_, e) = refined_brain(90.0);
    // pairs within 1e-3 voxel (1 mm voxels): sorted along x, each point
    // against those after it within that of its x
    let mut pts = e.points.pos.clone();
    pts.sort_by(|a, b| a[0].total_cmp(&b[0]));
    let eps = 1e-3f32;
    let mut repeated = 0;
    for (i, p) in pts.iter().enumerate() {
        for q in pts[i + 1..].iter().take_while(|q| q[0] - p[0] <= eps) {
            if (0..3).map(|a| (p[a] - q[a]).powi(2)).sum::<f32>() <= eps * eps {
                repeated += 1;
            }
        }
    }
    eprintln!(
        "{} points, {} duplicates left out, {repeated} repeated",
        e.stats.output_points, e.stats.duplicates
    );
    assert_eq!(repeated, 0, "pairs of points within {eps} voxel");
    assert!(
        e.stats.duplicates > 0,
        "the midline's folded points were not seen"
    );
    assert_eq!(
        e.stats.output_points + e.stats.dropped,
        e.stats.candidates,
        "every candidate a point or counted as dropped"
    );
}

/// The MNI brain and its refined extraction at `iso` (the default stage)
/// on the first OpenCL device, or the CPU twins without one.
fn refined_brain(iso: f64) -> (pss_core::Volume, pss::Extraction) {
    let p =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/cache/mni152_t1_197x233x189_u8.nii.gz");
    let vol = pss_io::read_volume(&p, &RawOptions::default()).unwrap();
    let o = ExtractOptions {
        refine: Some(pss::RefineOptions::default()),
        ..ExtractOptions::iso(iso)
    };
    let backend = runtimes()
        .into_iter()
        .next()
        .map(|r| Backend::OpenCl(Box::new(r)))
        .unwrap_or(Backend::Cpu);
    let e = extract(&vol, &o, &backend, &|_, _, _| {}).unwrap();
    (vol, e)
}
