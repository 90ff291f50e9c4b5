//! Bricking: a volume processed in tiny z slabs (forced by a memory limit)
//! gives the same points as one brick, bit for bit, on every backend.

use pss::extract::{Band, SurfaceOpt};
use pss::{extract, plan_bricks, Backend, ExtractError, ExtractOptions};
use pss_core::synth::{Shape, Spec};
use pss_tests::runtimes;

/// Every surface the weights sweep knows (the refinement's width chosen from
/// the noise at the candidates, the gradient modes normalised by the whole
/// volume's largest gradient) gives the same points in tiny bricks as in one.
#[test]
fn tiny_bricks_give_the_same_points() {
    let spec = Spec {
        noise: 0.05,
        dims: [40, 36, 48],
        ..Spec::cube(Shape::Torus, 40)
    };
    let vol = spec.sample();
    // a sharp sphere: the step fit places most points (and reads its window
    // around each, beyond the quadratic's ball)
    let sharp = Spec {
        shape: Shape::Sphere,
        blur: 0.6,
        noise: 0.03,
        dtype: pss_core::DType::F32,
        ..spec
    }
    .sample();
    let refined = ExtractOptions {
        refine: Some(Default::default()),
        ..ExtractOptions::iso(127.5)
    };
    let ridge = ExtractOptions {
        surface: SurfaceOpt::Gradient(None),
        ..ExtractOptions::iso(127.5)
    };
    let gradient = ExtractOptions {
        band: Band::Value,
        ..ridge.clone()
    };
    // beyond what the candidates take, room for about 24 slices at 12 bytes
    // (a halo of 11 slices: cores of 2; the weights' slabs get half of the
    // limit); the refinement keeps the values too and has a halo of 14
    let plane = 40 * 36;
    let cases = [
        ("iso", &vol, ExtractOptions::iso(127.5), 24 * plane * 12, 10),
        ("iso refined", &vol, refined.clone(), 40 * plane * 16, 4),
        ("iso refined, sharp", &sharp, refined, 28 * plane * 16, 3),
        ("gradient ridge", &vol, ridge, 24 * plane * 12, 10),
        ("gradient", &vol, gradient, 24 * plane * 12, 10),
    ];
    let mut backends = vec![Backend::Cpu];
    backends.extend(runtimes().into_iter().map(|r| Backend::OpenCl(Box::new(r))));
    for backend in backends {
        let dev = backend.device();
        for &(what, vol, ref opts, limit, bricks) in &cases {
            let whole = extract(vol, opts, &backend, &|_, _, _| {}).unwrap();
            assert_eq!(whole.stats.bricks, 1);
            let mut o = opts.clone();
            o.max_memory = Some(whole.stats.candidate_bytes + limit as u64);
            let bricked = extract(vol, &o, &backend, &|_, _, _| {}).unwrap();
            assert!(
                bricked.stats.bricks >= bricks,
                "{what}: {} bricks",
                bricked.stats.bricks
            );
            let (a, b) = (&whole.points, &bricked.points);
            assert!(a.len() > 1000, "{what}: {} points", a.len());
            assert_eq!(a.len(), b.len(), "{what} on {dev}: point counts");
            assert_eq!(whole.stats.refine_h, bricked.stats.refine_h, "{what}");
            assert_eq!(whole.stats.edge_fitted, bricked.stats.edge_fitted, "{what}");
            if what.ends_with("sharp") {
                assert!(
                    whole.stats.edge_fitted * 2 >= a.len(),
                    "{what}: {} of {} points placed by the step fit",
                    whole.stats.edge_fitted,
                    a.len()
                );
            }
            // bricks keep global coordinates: the same bits, in the same order
            for i in 0..a.len() {
                let same = (0..3).all(|k| {
                    a.pos[i][k].to_bits() == b.pos[i][k].to_bits()
                        && a.nrm[i][k].to_bits() == b.nrm[i][k].to_bits()
                });
                assert!(
                    same,
                    "{what} on {dev}: point {i} differs: {:?} {:?} vs {:?} {:?}",
                    a.pos[i], a.nrm[i], b.pos[i], b.nrm[i]
                );
            }
            assert!(
                bricked.stats.weight_slabs >= 2,
                "{what}: {} weight slabs",
                bricked.stats.weight_slabs
            );
            eprintln!(
                "{what}: {} bricks, {} weight slabs on {dev}: {} points, all bit-identical",
                bricked.stats.bricks,
                bricked.stats.weight_slabs,
                a.len()
            );
        }
    }
}

#[test]
fn a_limit_below_one_brick_is_a_clear_error() {
    let vol = Spec::cube(Shape::Sphere, 32).sample();
    let mut o = ExtractOptions::iso(127.5);
    o.max_memory = Some(32 * 32 * 4 * 5);
    match extract(&vol, &o, &Backend::Cpu, &|_, _, _| {}) {
        Err(e @ ExtractError::BrickTooLarge { .. }) => {
            assert!(e.is_user_error() && e.to_string().contains("memory limit"))
        }
        Err(e) => panic!("unexpected error {e}"),
        Ok(_) => panic!("must fail"),
    }
    let (params, _, _) = pss::resolve(&vol, &o).unwrap();
    let plan = plan_bricks(&vol, &params, &Backend::Cpu, Some(32 * 32 * 4 * 32)).unwrap();
    assert_eq!(plan.len(), 1, "a volume that fits is one brick");
}

/// The MNI brain (fetched by data/fetch.sh) in one piece and in >= 5 bricks
/// (`max_memory` 8 MiB: 9 bricks): the same points bit for bit, in the same
/// order, on the CPU backend and on every OpenCL device. Bricks keep global
/// coordinates and only index their weights from the slab's first slice.
#[test]
fn mni_brain_bricks_are_bit_identical() {
    let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../data/cache/mni152_t1_197x233x189_u8.nii.gz");
    assert!(
        p.exists(),
        "{} missing: run data/fetch.sh mni (scripts/test does)",
        p.display()
    );
    let vol = pss_io::read_volume(&p, &pss_io::raw::RawOptions::default()).unwrap();
    let stored = pss_io::read_volume_packed(&p, &pss_io::raw::RawOptions::default()).unwrap();
    assert_eq!(stored.bytes.len(), vol.data.len(), "one byte per sample");
    let mut backends = vec![Backend::Cpu];
    backends.extend(runtimes().into_iter().map(|r| Backend::OpenCl(Box::new(r))));
    for backend in backends {
        let dev = backend.device();
        let mut one = ExtractOptions::iso(90.0);
        one.max_memory = Some(u64::MAX);
        let whole = extract(&vol, &one, &backend, &|_, _, _| {}).unwrap();
        assert_eq!(whole.stats.bricks, 1);
        let mut o = ExtractOptions::iso(90.0);
        o.max_memory = Some(whole.stats.candidate_bytes + (16 << 20));
        let bricked = extract(&vol, &o, &backend, &|_, _, _| {}).unwrap();
        assert!(bricked.stats.bricks >= 5, "{} bricks", bricked.stats.bricks);
        assert!(
            bricked.stats.weight_slabs >= 5,
            "{} weight slabs",
            bricked.stats.weight_slabs
        );
        let (a, b) = (&whole.points, &bricked.points);
        assert!(a.len() > 140_000, "{} points", a.len());
        assert_eq!(a.len(), b.len(), "on {dev}: point counts");
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<u32>>();
        let mut differ = 0;
        for i in 0..a.len() {
            if bits(&a.pos[i]) != bits(&b.pos[i])
                || bits(&a.nrm[i]) != bits(&b.nrm[i])
                || a.quality[i].to_bits() != b.quality[i].to_bits()
            {
                differ += 1;
            }
        }
        eprintln!(
            "{} bricks on {dev}: {} points, {differ} not bit-identical",
            bricked.stats.bricks,
            a.len()
        );
        assert_eq!(differ, 0, "on {dev}: {differ} points differ in their bits");
        assert_eq!(whole.stats.dropped, bricked.stats.dropped);
        // the samples kept as stored (uint8), decoded slab by slab: the same
        let packed = extract(&stored, &o, &backend, &|_, _, _| {}).unwrap();
        let c = &packed.points;
        assert_eq!(a.len(), c.len(), "on {dev}: point counts, packed");
        let same = (0..a.len())
            .all(|i| bits(&a.pos[i]) == bits(&c.pos[i]) && bits(&a.nrm[i]) == bits(&c.nrm[i]));
        assert!(same, "on {dev}: the packed volume's points differ");
    }
}

/// A placed slab (`pss_core::Placed`: the slices from `first` on, those
/// below absent, as a distributed task holds them) extracts in the whole's
/// frame: with all the slices its candidates read, the whole's points bit
/// for bit; cut through the surface, the whole's points from its first
/// slice plus a halo up. It never holds the absent slices.
#[test]
fn a_placed_slab_gives_the_wholes_points() {
    let vol = Spec {
        dims: [64, 64, 96],
        ..Spec::cube(Shape::Sphere, 64)
    }
    .sample();
    let plane = 64 * 64;
    let refined = ExtractOptions {
        refine: Some(pss::extract::RefineOptions {
            h: Some(1.5),
            ..Default::default()
        }),
        ..ExtractOptions::iso(127.5)
    };
    let corrected = ExtractOptions::iso(127.5);
    let mut backends = vec![Backend::Cpu];
    backends.extend(runtimes().into_iter().map(|r| Backend::OpenCl(Box::new(r))));
    let bits = |p: &[f32; 3]| p.map(f32::to_bits);
    for backend in backends {
        let dev = backend.device();
        // all the slices the candidates read, and a cut through the sphere
        // (z 28.6 .. 66.4) with the corrector's halo: the weights' 3 slices,
        // the stages' reach 2 rho + b (10) and the farthest a point moves
        // from its candidate, rho + b (6), as pss.dask.halo_slices counts
        // them, and 2
        for (first, from, opts) in [(6, 0.0f32, &refined), (34, 34.0 + 21.0, &corrected)] {
            let whole = extract(&vol, opts, &backend, &|_, _, _| {}).unwrap();
            let placed = pss_core::Placed {
                vol: pss_core::VolumeSource::slab(&vol, first, 96).into_owned(),
                first,
                origin: vol.origin,
            };
            assert_eq!(
                pss_core::VolumeSource::resident_bytes(&placed),
                4 * ((96 - first) * plane) as u64
            );
            let got = extract(&placed, opts, &backend, &|_, _, _| {}).unwrap();
            let keep = |x: &pss::Extraction| -> Vec<([u32; 3], [u32; 3])> {
                (0..x.points.len())
                    .filter(|&i| x.points.pos[i][2] >= from)
                    .map(|i| (bits(&x.points.pos[i]), bits(&x.points.nrm[i])))
                    .collect()
            };
            let (a, b) = (keep(&whole), keep(&got));
            assert!(
                a.len() > 300,
                "{dev} first {first}: {} points kept",
                a.len()
            );
            assert!(
                a == b,
                "{dev}: slab from slice {first}: {} points of the whole above z {from}, {} of the slab, not the same bits",
                a.len(),
                b.len()
            );
        }
    }
}

/// Thick slices (spacing 1, 1, 3): the voxels added at the ends of marching
/// cubes' edges without a candidate (`pss_core::weights`) are the same in
/// tiny bricks as in one, those on a brick's first slice included (their
/// edges start in the slice below).
#[test]
fn thick_slices_in_tiny_bricks_give_the_same_points() {
    let spec = Spec {
        dims: [40, 40, 40],
        spacing: [1.0, 1.0, 3.0],
        blur: 0.7,
        ..Spec::cube(Shape::Sphere, 40)
    };
    let vol = spec.sample();
    let opts = ExtractOptions::iso(127.5);
    let plane = 40 * 40;
    for backend in [Backend::Cpu]
        .into_iter()
        .chain(runtimes().into_iter().map(|r| Backend::OpenCl(Box::new(r))))
    {
        let dev = backend.device();
        let whole = extract(&vol, &opts, &backend, &|_, _, _| {}).unwrap();
        assert!(
            whole.stats.edge_voxels > 50,
            "{dev}: {}",
            whole.stats.edge_voxels
        );
        let mut o = opts.clone();
        o.max_memory = Some(whole.stats.candidate_bytes + (16 * plane * 12) as u64);
        let bricked = extract(&vol, &o, &backend, &|_, _, _| {}).unwrap();
        assert!(
            bricked.stats.weight_slabs >= 2,
            "{dev}: {:?}",
            bricked.stats.weight_slabs
        );
        assert_eq!(whole.stats.edge_voxels, bricked.stats.edge_voxels, "{dev}");
        let (a, b) = (&whole.points, &bricked.points);
        assert_eq!(a.len(), b.len(), "{dev}: point counts");
        for i in 0..a.len() {
            assert!(
                (0..3).all(|k| a.pos[i][k].to_bits() == b.pos[i][k].to_bits()),
                "{dev}: point {i}: {:?} vs {:?}",
                a.pos[i],
                b.pos[i]
            );
        }
    }
}
