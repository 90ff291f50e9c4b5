//! `project`: points of noisy analytic clouds moved onto their PSS, on every
//! backend, and parity of the kernel with its CPU twin.

use pss::project::{mean_spacing, project, ProjectOptions};
use pss::Backend;
use pss_core::grid::Grid;
use pss_core::{cpu, Cloud, CloudParams};
use pss_tests::runtimes;

/// Fibonacci points on a sphere of radius `r` at `c`, Gaussian noise `sigma`
/// along random directions (seeded), unit normals.
pub fn noisy_sphere(n: usize, r: f32, c: [f32; 3], sigma: f64, seed: u64) -> Cloud {
    let mut cloud = Cloud {
        nrm: None,
        ..Default::default()
    };
    let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    for i in 0..n {
        let y = 1.0 - 2.0 * (i as f64 + 0.5) / n as f64;
        let s = (1.0 - y * y).sqrt();
        let th = golden * i as f64;
        let d = [s * th.cos(), y, s * th.sin()];
        let e = [0, 1, 2].map(|a| sigma * pss_core::synth::gaussian(seed, (3 * i + a) as u64));
        let p = [0, 1, 2].map(|a| (c[a] as f64 + r as f64 * d[a] + e[a]) as f32);
        cloud.push(p, None, None);
    }
    cloud
}

fn rms(pts: &[[f32; 3]], r: f32, c: [f32; 3]) -> f64 {
    let s: f64 = pts
        .iter()
        .map(|p| {
            let d = ((0..3).map(|a| ((p[a] - c[a]) as f64).powi(2)).sum::<f64>()).sqrt() - r as f64;
            d * d
        })
        .sum();
    (s / pts.len() as f64).sqrt()
}

fn backends() -> Vec<Backend> {
    let mut b = vec![Backend::Cpu];
    b.extend(runtimes().into_iter().map(|r| Backend::OpenCl(Box::new(r))));
    b
}

#[test]
fn projection_reduces_noise_threefold_at_every_scale() {
    for scale in [1.0f32, 1e3, 1e-3] {
        let (r, c) = (1.0 * scale, [0.3 * scale, -2.0 * scale, 5.0 * scale]);
        let n = 20_000;
        let spacing = (4.0 * std::f64::consts::PI / n as f64).sqrt() * scale as f64;
        let cloud = noisy_sphere(n, r, c, 0.4 * spacing, 5);
        let before = rms(&cloud.pos, r, c);
        for backend in backends() {
            let out = project(&cloud, &ProjectOptions::default(), &backend, &|_, _, _| {}).unwrap();
            let after = rms(&out.points.pos, r, c);
            let outward = out
                .points
                .pos
                .iter()
                .zip(&out.points.nrm)
                .filter(|(p, m)| (0..3).map(|a| (p[a] - c[a]) * m[a]).sum::<f32>() > 0.0)
                .count();
            eprintln!(
                "scale {scale} on {}: rms {:.3e} -> {:.3e} ({:.1}x), h {:.3e}, {} dropped",
                backend.device(),
                before / scale as f64,
                after / scale as f64,
                before / after,
                out.stats.h / scale as f64,
                out.stats.dropped
            );
            assert!(
                after * 3.0 <= before,
                "scale {scale}: rms {after} not 3x below {before}"
            );
            assert_eq!(out.stats.dropped, 0);
            assert_eq!(
                outward,
                out.points.len(),
                "normals orient away from the centroid"
            );
        }
    }
}

#[test]
fn mean_spacing_of_a_regular_grid() {
    let pos: Vec<[f32; 3]> = (0..400)
        .map(|i| [(i % 20) as f32 * 0.5, (i / 20) as f32 * 0.5, 0.0])
        .collect();
    let s = mean_spacing(&pos).unwrap();
    // the 8th neighbour of a square lattice point is at sqrt(2) spacings: 0.5 sqrt(2) sqrt(pi/8)
    assert!(
        (s - 0.5 * (std::f64::consts::PI / 4.0).sqrt()).abs() < 1e-6,
        "{s}"
    );
    // on a noisy sphere, the estimate stays near the true spacing
    let cloud = noisy_sphere(20_000, 1.0, [0.0; 3], 0.01, 3);
    let truth = (4.0 * std::f64::consts::PI / 20_000.0).sqrt();
    let s = mean_spacing(&cloud.pos).unwrap();
    assert!((s / truth - 1.0).abs() < 0.15, "spacing {s} vs {truth}");
    assert!(
        mean_spacing(&[[1.0, 2.0, 3.0]; 50]).is_none(),
        "coincident points have no spacing"
    );
}

#[test]
fn parity_project() {
    parity_project_with(|_| None);
}

/// Queries with their own h and rho (`pos.w`, `hint.w`: the adaptive
/// smoothing length), up to 3x the grid's: the range reads more cells.
#[test]
fn parity_project_own_supports() {
    parity_project_with(|i| (i % 3 != 0).then_some(1.0 + (i % 7) as f32 / 3.0));
}

/// `ratio(i)`: query `i`'s h and rho over the cloud's, `None` for the cloud's.
fn parity_project_with(ratio: impl Fn(usize) -> Option<f32>) {
    let cloud = noisy_sphere(6000, 2.0, [0.0; 3], 0.01, 9);
    let h = 2.0 * mean_spacing(&cloud.pos).unwrap() as f32;
    let grid = Grid::build(&cloud.pos, h, 2.0 * h);
    let lanes = grid.lanes();
    let params = CloudParams {
        origin: [grid.origin[0], grid.origin[1], grid.origin[2], grid.cell],
        dims: [
            grid.dims[0],
            grid.dims[1],
            grid.dims[2],
            pss_core::grid::lane_stride(grid.pts.len()) as i32,
        ],
        h,
        rho: 2.0 * h,
        iterations: 3,
        min_neighbours: 8,
        levels: [0; 4],
    };
    let w = |i: usize, of: f32| ratio(i).map_or(0.0, |r| r * of);
    let pos: Vec<[f32; 4]> = (cloud.pos.iter().enumerate())
        .map(|(i, p)| [p[0], p[1], p[2], w(i, h)])
        .collect();
    let hint: Vec<[f32; 4]> = (cloud.pos.iter().enumerate())
        .map(|(i, p)| [p[0] / 2.0, p[1] / 2.0, p[2] / 2.0, w(i, 2.0 * h)])
        .collect();
    let n = pos.len();
    let (mut cp, mut cn) = (vec![[0f32; 4]; n], vec![[0f32; 4]; n]);
    cpu::project(&lanes, &grid.start, &params, &pos, &hint, &mut cp, &mut cn);
    for rt in runtimes() {
        let st = pss_cl::stages::CloudStages::new(&rt, &params, &lanes, &grid.start).unwrap();
        let (mut gp, mut gn) = (vec![[0f32; 4]; n], vec![[0f32; 4]; n]);
        st.project(&pos, &hint, &mut gp, &mut gn).unwrap();
        let mut worst = (0f32, 0);
        for i in 0..n {
            assert_eq!(
                cn[i][3],
                gn[i][3],
                "validity of item {i} on {}",
                rt.info.label()
            );
            // the twin repeats the kernel's operations: on PoCL, bit for bit
            if rt.info.label().contains("Portable Computing Language") {
                let bits = |v: &[f32; 4]| v.map(f32::to_bits);
                assert_eq!(
                    (bits(&cp[i]), bits(&cn[i])),
                    (bits(&gp[i]), bits(&gn[i])),
                    "item {i} on {}",
                    rt.info.label()
                );
            }
            let d = (0..3)
                .map(|a| (cp[i][a] - gp[i][a]).abs().max((cn[i][a] - gn[i][a]).abs()))
                .fold(0.0, f32::max);
            if d > worst.0 {
                worst = (d, i);
            }
        }
        let (d, i) = worst;
        eprintln!(
            "project on {}: {n} items, worst {d:.2e} at {i}",
            rt.info.label()
        );
        assert!(
            d <= 1e-3 * h,
            "item {i}: cpu {:?} {:?} vs opencl {:?} {:?}",
            cp[i],
            cn[i],
            gp[i],
            gn[i]
        );
    }
}

#[test]
fn layout_cloud_params() {
    for rt in runtimes() {
        let dev = pss_cl::stages::layout::<8>(&rt, "layout_cloud").unwrap();
        assert_eq!(
            dev,
            pss_core::cloud_params_layout(),
            "CloudParams layout differs on {}",
            rt.info.label()
        );
    }
}

#[test]
fn parity_grid_build() {
    let cloud = noisy_sphere(20_000, 1.0, [0.5, 0.0, -1.0], 0.01, 2);
    let mut cloud_pos = cloud.pos.clone();
    cloud_pos.push([1e6, -1e6, 3e6]); // a far outlier: clamped into a border cell
    let host = Grid::build(&cloud_pos, 0.05, 0.1);
    let params = CloudParams {
        origin: [host.origin[0], host.origin[1], host.origin[2], host.cell],
        dims: [host.dims[0], host.dims[1], host.dims[2], 0],
        ..Default::default()
    };
    let pos: Vec<[f32; 4]> = cloud_pos.iter().map(|p| [p[0], p[1], p[2], 0.0]).collect();
    // the CPU twin of the device build gives exactly the host grid
    let mut cell_of = vec![0u32; pos.len()];
    let mut counts = vec![0u32; host.cells()];
    pss_core::cpu::grid::grid_count(&pos, &params, &mut cell_of, &mut counts);
    let start = pss_core::cpu::grid::offsets(&counts);
    let mut fill = start.clone();
    let mut sorted = vec![[0f32; 4]; pos.len()];
    pss_core::cpu::grid::grid_scatter(&pos, &cell_of, &mut fill, &mut sorted);
    assert_eq!(start, host.start);
    assert_eq!(
        sorted
            .iter()
            .map(|p| p.map(f32::to_bits))
            .collect::<Vec<_>>(),
        host.pts
            .iter()
            .map(|p| p.map(f32::to_bits))
            .collect::<Vec<_>>()
    );
    for rt in runtimes() {
        let (dstart, dpts) = pss_cl::stages::build_grid(&rt, &params, &pos).unwrap();
        assert_eq!(dstart, host.start, "cell offsets on {}", rt.info.label());
        // the same points per cell; their order inside a cell follows the atomics
        for c in 0..host.cells() {
            let r = host.start[c] as usize..host.start[c + 1] as usize;
            let mut a: Vec<u32> = host.pts[r.clone()].iter().map(|p| p[3].to_bits()).collect();
            let mut b: Vec<u32> = dpts[r].iter().map(|p| p[3].to_bits()).collect();
            a.sort_unstable();
            b.sort_unstable();
            assert_eq!(a, b, "cell {c} on {}", rt.info.label());
        }
    }
}

/// A sphere whose lower half is sampled 10x more sparsely (100x fewer points
/// per area), both halves with noise of 0.3 of their own spacing: with the
/// global h (from the mean spacing, set by the dense half) the sparse half's
/// neighbourhoods are degenerate and its points are dropped; `adaptive`
/// grows h there, keeps them and removes most of their noise, and leaves the
/// dense half as it was (measured: 6% -> 94% of the sparse half kept).
#[test]
fn adaptive_h_projects_a_cloud_whose_density_varies_tenfold() {
    let (dense, sparse) = (40_000, 400);
    let mut cloud = Cloud {
        nrm: None,
        ..Default::default()
    };
    for (n, upper, seed) in [(dense, true, 11u64), (sparse, false, 12)] {
        let spacing = (2.0 * std::f64::consts::PI / n as f64).sqrt();
        let half = noisy_sphere(2 * n, 1.0, [0.0; 3], 0.0, 0);
        for (k, p) in half
            .pos
            .iter()
            .filter(|p| (p[1] > 0.0) == upper)
            .enumerate()
        {
            let e = 0.3 * spacing * pss_core::synth::gaussian(seed, k as u64);
            cloud.push(p.map(|x| (x as f64 * (1.0 + e)) as f32), None, None);
        }
    }
    let halves = |pts: &[[f32; 3]]| -> [(usize, f64); 2] {
        [true, false].map(|upper| {
            let h: Vec<[f32; 3]> = pts
                .iter()
                .copied()
                .filter(|p| (p[1] > 0.0) == upper)
                .collect();
            (h.len(), rms(&h, 1.0, [0.0; 3]))
        })
    };
    let [_, (_, sparse_before)] = halves(&cloud.pos);
    for backend in backends() {
        let run = |adaptive| {
            let opts = ProjectOptions {
                adaptive,
                ..Default::default()
            };
            project(&cloud, &opts, &backend, &|_, _, _| {}).unwrap()
        };
        let (fixed, adapt) = (run(false), run(true));
        let [(_, dense_fixed), (kept_fixed, _)] = halves(&fixed.points.pos);
        let [(_, dense_adapt), (kept_adapt, sparse_adapt)] = halves(&adapt.points.pos);
        let label = backend.device();
        assert!(
            kept_fixed < sparse / 2,
            "{label}: the global h kept {kept_fixed} of {sparse}"
        );
        // (the few left lie mostly within a sparse spacing of the density
        // step, where the 8 nearest neighbours are the dense half's)
        assert!(
            kept_adapt >= sparse * 90 / 100,
            "{label}: adaptive h kept {kept_adapt} of {sparse}"
        );
        assert!(
            sparse_adapt < 0.6 * sparse_before,
            "{label}: sparse half RMS {sparse_adapt:.5} from {sparse_before:.5}"
        );
        assert!(
            dense_adapt <= 1.02 * dense_fixed,
            "{label}: dense half RMS {dense_adapt:.6} against {dense_fixed:.6} with the global h"
        );
        assert!(adapt.stats.adaptive_points >= kept_adapt * 9 / 10);
        assert!(adapt.stats.h_ratio_max > 4.0 && adapt.stats.h_ratio_max <= 8.0);
        eprintln!(
            "{label}: sparse half kept {kept_fixed} -> {kept_adapt} of {sparse}, RMS {sparse_before:.5} -> {sparse_adapt:.5}; dense RMS {dense_fixed:.6} / {dense_adapt:.6}; h ratio up to {:.2}",
            adapt.stats.h_ratio_max
        );
    }
}

/// Two noisy spheres 10,000 radii apart: projected part by part (each on a
/// grid of its own box), both as close to their spheres as one sphere alone,
/// every normal pointing out of its own sphere (one grid over both faced
/// the normals away from the midpoint between them: half of each sphere's
/// normals pointed in).
#[test]
fn clouds_far_apart_project_part_by_part_each_like_one_alone() {
    let (r, sigma) = (1.0f32, 0.02);
    let a = noisy_sphere(3000, r, [0.0; 3], sigma, 7);
    let far = [1.0e4f32, 0.0, 0.0];
    let b = noisy_sphere(3000, r, far, sigma, 8);
    let mut both = a.clone();
    for p in &b.pos {
        both.push(*p, None, None);
    }
    for backend in backends() {
        let dev = backend.device();
        let opts = ProjectOptions::default();
        let pr = project(&both, &opts, &backend, &|_, _, _| {}).unwrap();
        let parts = pr.stats.parts;
        let alone = project(&a, &opts, &backend, &|_, _, _| {}).unwrap();
        assert_eq!(alone.stats.parts, 1, "{dev}");
        // one h for both, the spheres' own (the same sampling)
        assert!(
            (pr.stats.h / alone.stats.h - 1.0).abs() < 0.05,
            "{dev}: h {} against {}",
            pr.stats.h,
            alone.stats.h
        );
        let (mut pa, mut pb) = (Vec::new(), Vec::new());
        let mut inward = 0;
        for (k, &i) in pr.index.iter().enumerate() {
            let (p, n) = (pr.points.pos[k], pr.points.nrm[k]);
            let c = if i < a.len() { [0.0; 3] } else { far };
            let out: f32 = (0..3).map(|ax| (p[ax] - c[ax]) * n[ax]).sum();
            inward += (out < 0.0) as usize;
            if i < a.len() {
                pa.push(p)
            } else {
                pb.push(p)
            }
        }
        assert_eq!(inward, 0, "{dev}: normals pointing into their sphere");
        assert_eq!(parts, 2, "{dev}: {:?}", pr.stats);
        assert!(
            pa.len() > 2900 && pb.len() > 2900,
            "{dev}: {} and {} kept",
            pa.len(),
            pb.len()
        );
        let (ea, eb, e1) = (
            rms(&pa, r, [0.0; 3]),
            rms(&pb, r, far),
            rms(&alone.points.pos, r, [0.0; 3]),
        );
        eprintln!(
            "far apart on {dev}: rms {ea:.5} and {eb:.5} (sphere alone {e1:.5}, noise {sigma})"
        );
        // the far sphere's float32 coordinates are 1e4 radii out: ulps of 1e-3 r
        assert!(ea <= 1.05 * e1 + 1e-4 && eb <= 1.05 * e1 + 2e-3, "{dev}");
        assert!(e1 < 0.5 * sigma, "{dev}: the projection removes noise");
    }
}

/// A real scan without normals (the horse's vertices): the projected normals
/// face out of the horse, as its own mesh's do. The hints alone (away from
/// the centroid) turned 17.8% of them inward, mostly on the legs; the
/// normals are now oriented so that neighbours agree (0.2% left).
#[test]
fn a_scan_without_normals_projects_with_outward_normals() {
    let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/cache/horse_48485v.ply");
    assert!(p.exists(), "{} missing: run data/fetch.sh", p.display());
    let (mut cloud, tri) = pss_io::cloud::read_mesh(&p).unwrap();
    cloud.nrm = None;
    // the mesh's area-weighted vertex normals, turned outward by the sign of its volume
    let v = &cloud.pos;
    let mut vn = vec![[0f64; 3]; v.len()];
    let mut volume = 0f64;
    for t in &tri {
        let [a, b, c] = t.map(|i| v[i as usize].map(|x| x as f64));
        let (e, f) = (
            [0, 1, 2].map(|k| b[k] - a[k]),
            [0, 1, 2].map(|k| c[k] - a[k]),
        );
        let n = [
            e[1] * f[2] - e[2] * f[1],
            e[2] * f[0] - e[0] * f[2],
            e[0] * f[1] - e[1] * f[0],
        ];
        volume += (0..3).map(|k| a[k] * n[k]).sum::<f64>() / 6.0;
        for &i in t {
            for k in 0..3 {
                vn[i as usize][k] += n[k];
            }
        }
    }
    let out_sign = volume.signum();
    for backend in backends() {
        let dev = backend.device();
        let pr = project(&cloud, &ProjectOptions::default(), &backend, &|_, _, _| {}).unwrap();
        let inward = pr
            .index
            .iter()
            .zip(&pr.points.nrm)
            .filter(|(&i, m)| out_sign * (0..3).map(|k| vn[i][k] * m[k] as f64).sum::<f64>() < 0.0)
            .count();
        let share = inward as f64 / pr.index.len() as f64;
        eprintln!(
            "horse on {dev}: {:.2}% of the normals inward, {} flipped",
            100.0 * share,
            pr.stats.flipped
        );
        assert!(share < 0.01, "{dev}: {:.2}% inward", 100.0 * share);
    }
}

/// Strays (a scanner's stray returns, far outliers of a merged scan): the
/// horse with one point a million of its lengths away and 500 within 250 of
/// them projects, renders and meshes exactly as the horse alone, the strays
/// counted; before, the far one made every command refuse the cloud (float32
/// precision at 1e6) and the 500 took the projection from 0.4 s to 47 s (the
/// box, and with it the grid's cells, set by them) and the default camera of
/// `render` too far to see the horse.
#[test]
fn strays_are_left_out_and_change_nothing_else() {
    let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/cache/horse_48485v.ply");
    assert!(p.exists(), "{} missing: run data/fetch.sh", p.display());
    let mut horse = pss_io::cloud::read(&p).unwrap();
    horse.color = None;
    let n = horse.len();
    let mut noisy = horse.clone();
    noisy.push([1e6, 0.0, 0.0], None, None);
    for i in 0..500u64 {
        let q = [0, 1, 2].map(|a| (40.0 * pss_core::synth::gaussian(7, 3 * i + a)) as f32);
        noisy.push(q, None, None);
    }
    // and 100 near it: 0.25-0.5 from its centre (the horse is 0.18 long,
    // its spacing 0.0008), inside a box a first gate took for compact; their
    // neighbour search for the orientation alone took 12.8 s
    for i in 0..100u64 {
        let d = [0, 1, 2].map(|a| pss_core::synth::gaussian(9, 3 * i + a));
        let l = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
        let r = 0.25 + 0.25 * (i as f64 / 100.0);
        noisy.push(d.map(|x| (r * x / l) as f32), None, None);
    }
    // interleaved: a stray every 80 points
    let mut order: Vec<usize> = (0..noisy.len()).collect();
    order.sort_by_key(|&i| if i < n { i + i / 80 } else { (i - n) * 81 + 80 });
    let mixed = Cloud {
        pos: order.iter().map(|&i| noisy.pos[i]).collect(),
        ..Default::default()
    };
    let (rest, kept) = pss::project::drop_strays(&mixed).expect("strays found");
    assert_eq!(rest.len(), n);
    assert!(
        kept.iter().all(|&i| order[i] < n),
        "only strays are left out"
    );
    assert!(
        pss::project::drop_strays(&horse).is_none(),
        "the horse has none"
    );
    for backend in pss_tests::backends() {
        let dev = backend.device();
        let opts = ProjectOptions::default();
        let a = project(&horse, &opts, &backend, &|_, _, _| {}).unwrap();
        let b = project(&mixed, &opts, &backend, &|_, _, _| {}).unwrap();
        assert_eq!(b.stats.strays, 601, "{dev}");
        assert_eq!(b.stats.dropped, a.stats.dropped + 601, "{dev}");
        assert_eq!(a.points.pos, b.points.pos, "{dev}: the same projection");
        assert!(
            b.index.iter().zip(&a.index).all(|(&i, &j)| order[i] == j),
            "{dev}: output points name their input"
        );
        let opts = pss::render::RenderOptions::default();
        let prep = pss::render::prepare(&mixed, &opts, &backend).unwrap();
        assert_eq!((prep.stats.strays, prep.stats.points), (601, n), "{dev}");
    }
}
