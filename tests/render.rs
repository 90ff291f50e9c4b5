//! Ray tracing analytic clouds: coverage away from the silhouette, no hits
//! off the surface, hit distance and normal accuracy, on every backend.

use pss::render::{prepare, RenderOptions, View};
use pss::Backend;
use pss_core::Cloud;
use pss_tests::runtimes;

fn backends() -> Vec<Backend> {
    let mut b = vec![Backend::Cpu];
    b.extend(runtimes().into_iter().map(|r| Backend::OpenCl(Box::new(r))));
    b
}

/// Fibonacci samples of a sphere of radius r at c with seeded Gaussian noise.
fn sphere_cloud(n: usize, r: f64, c: [f64; 3], sigma: f64) -> Cloud {
    let mut cloud = Cloud::default();
    let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    for i in 0..n {
        let y = 1.0 - 2.0 * (i as f64 + 0.5) / n as f64;
        let s = (1.0 - y * y).sqrt();
        let th = golden * i as f64;
        let d = [s * th.cos(), y, s * th.sin()];
        let p = [0, 1, 2].map(|a| (c[a] + r * d[a] + sigma * pss_core::synth::gaussian(17, (3 * i + a) as u64)) as f32);
        cloud.push(p, None, None);
    }
    cloud
}

/// Analytic ray-sphere hit distance, if any.
fn ray_sphere(o: [f64; 3], d: [f64; 3], c: [f64; 3], r: f64) -> Option<f64> {
    let e = [o[0] - c[0], o[1] - c[1], o[2] - c[2]];
    let b = e[0] * d[0] + e[1] * d[1] + e[2] * d[2];
    let cc = e[0] * e[0] + e[1] * e[1] + e[2] * e[2] - r * r;
    let disc = b * b - cc;
    (disc >= 0.0).then(|| -b - disc.sqrt())
}

#[test]
fn sphere_coverage_distance_and_normals() {
    let (r, c) = (1.0, [0.2, 0.1, -0.3]);
    let n = 20_000;
    let spacing = (4.0 * std::f64::consts::PI / n as f64).sqrt();
    let cloud = sphere_cloud(n, r, c, 0.1 * spacing);
    let (w, h) = (96u32, 96u32);
    let view = View {
        width: w,
        height: h,
        eye: [c[0] as f32, (c[1] - 4.0) as f32, (c[2] + 0.5) as f32],
        target: [c[0] as f32, c[1] as f32, c[2] as f32],
        up: [0.0, 0.0, 1.0],
        fov: 40.0,
        light: [-3.0, -5.0, 4.0],
        reflect: false,
        shadows: false,
    };
    for backend in backends() {
        let dev = backend.device();
        let mut prep = prepare(&cloud, &RenderOptions::default(), &backend).unwrap();
        let hh = prep.stats.h;
        let rp = view.params(&prep.params, pss::render::MAX_RESTARTS);
        let frame = prep.render(&view, &|_, _, _| {}).unwrap();
        // the analytic image
        let hit = |pix: u32| {
            let (o, d) = pss_core::cpu::render::camera_ray(&rp, pix);
            ray_sphere([o.x as f64, o.y as f64, o.z as f64], [d.x as f64, d.y as f64, d.z as f64], c, r)
        };
        let truth: Vec<bool> = (0..w * h).map(|p| hit(p).is_some()).collect();
        let band = |p: u32| {
            let (i, j) = ((p % w) as i64, (p / w) as i64);
            (-1..=1).any(|dj| (-1..=1).any(|di| {
                let (x, y) = (i + di, j + dj);
                x >= 0 && y >= 0 && x < w as i64 && y < h as i64 && truth[(y * w as i64 + x) as usize] != truth[p as usize]
            }))
        };
        let (mut inside, mut covered, mut false_hits) = (0, 0, 0);
        let mut d2 = 0.0;
        let mut angles = Vec::new();
        for p in 0..w * h {
            let got = frame.hit_p[p as usize][3] == 1.0;
            if band(p) {
                continue;
            }
            if truth[p as usize] {
                inside += 1;
                if got {
                    covered += 1;
                }
            } else if got {
                false_hits += 1;
            }
            if got {
                let q = frame.hit_p[p as usize];
                let m = frame.hit_n[p as usize];
                assert!(q.iter().chain(&m).all(|x| x.is_finite()), "NaN at pixel {p}");
                let v = [q[0] as f64 - c[0], q[1] as f64 - c[1], q[2] as f64 - c[2]];
                let len = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
                d2 += (len - r).powi(2);
                let cosang = (v[0] * m[0] as f64 + v[1] * m[1] as f64 + v[2] * m[2] as f64) / len;
                angles.push(cosang.clamp(-1.0, 1.0).acos().to_degrees());
            }
        }
        let rms = (d2 / covered.max(1) as f64).sqrt() / hh;
        angles.sort_by(|a, b| a.partial_cmp(b).unwrap());
        let p95 = angles[(angles.len() - 1) * 95 / 100];
        eprintln!("sphere on {dev}: {covered}/{inside} covered, {false_hits} false hits, rms {rms:.4} h, normal p95 {p95:.2} deg, iterations {:.2}", prep.stats.mean_iterations);
        assert!(covered * 100 >= inside * 99, "{dev}: {covered} of {inside} pixels hit");
        assert_eq!(false_hits, 0, "{dev}: hits where the analytic ray misses");
        assert!(rms <= 0.1, "{dev}: rms {rms} h");
        assert!(p95 <= 5.0, "{dev}: normal p95 {p95}");
    }
}

#[test]
fn parity_point_frame_and_render() {
    let cloud = sphere_cloud(8000, 1.0, [0.0; 3], 0.002);
    let view = View {
        width: 64,
        height: 48,
        eye: [0.3, -3.5, 1.0],
        target: [0.0; 3],
        up: [0.0, 0.0, 1.0],
        fov: 45.0,
        light: [-3.0, -5.0, 4.0],
        reflect: true,
        shadows: true,
    };
    let cpu = prepare(&cloud, &RenderOptions::default(), &Backend::Cpu).unwrap();
    let rp = view.params(&cpu.params, pss::render::MAX_RESTARTS);
    let scene = pss_core::cpu::render::Scene {
        pts: &cpu.grid.pts,
        start: &cpu.grid.start,
        balls: &cpu.balls.balls,
        ball_start: &cpu.balls.start,
        frame_n: &cpu.frame_n,
        frame_c: &cpu.frame_c,
        colors: &cpu.colors,
        g: &cpu.params,
        r: &rp,
    };
    let n = (view.width * view.height) as usize;
    let (mut img, mut hp, mut hn) = (vec![0u32; n], vec![[0f32; 4]; n], vec![[0f32; 4]; n]);
    pss_core::cpu::render::render(&scene, 0, &mut img, &mut hp, &mut hn);
    assert!(hp.iter().filter(|p| p[3] == 1.0).count() > n / 4);
    for rt in runtimes() {
        let dev = rt.info.label();
        let st = pss_cl::stages::RenderStages::new(&rt, &cpu.params, &cpu.grid.pts, &cpu.grid.start, &cpu.balls.balls, &cpu.balls.start, &cpu.colors).unwrap();
        // point_frame on the device against the CPU frames
        let hint: Vec<[f32; 4]> = cpu.grid.pts.iter().map(|p| {
            let l = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
            [p[0] / l, p[1] / l, p[2] / l, 0.0]
        }).collect();
        let (gfn, gfc) = st.point_frame(&hint).unwrap();
        let h = cpu.params.h;
        for i in 0..cpu.frame_n.len() {
            assert_eq!(gfn[i][3], cpu.frame_n[i][3], "{dev}: frame {i} validity");
            let dn = (0..3).map(|a| (gfn[i][a] - cpu.frame_n[i][a]).abs()).fold(0.0, f32::max);
            let dc = (0..4).map(|a| (gfc[i][a] - cpu.frame_c[i][a]).abs()).fold(0.0, f32::max);
            assert!(dn < 1e-4 && dc < 1e-4 * h.max(1.0), "{dev}: frame {i}: {:?} {:?} vs {:?} {:?}", gfn[i], gfc[i], cpu.frame_n[i], cpu.frame_c[i]);
        }
        // render with the CPU's frames so that only the ray kernel is compared
        st.set_frames(&cpu.frame_n, &cpu.frame_c).unwrap();
        st.set_view(&rp).unwrap();
        let (mut gi, mut gp, mut gn) = (vec![0u32; n], vec![[0f32; 4]; n], vec![[0f32; 4]; n]);
        st.render(0, &mut gi, &mut gp, &mut gn).unwrap();
        let mut mismatch = 0;
        let mut worst = 0f32;
        for k in 0..n {
            if hp[k][3] != gp[k][3] {
                mismatch += 1;
                continue;
            }
            if hp[k][3] == 1.0 {
                let d = (0..3).map(|a| (hp[k][a] - gp[k][a]).abs()).fold(0.0, f32::max) / h;
                worst = worst.max(d);
                let channels = |c: u32| c.to_le_bytes();
                let (a, b) = (channels(img[k]), channels(gi[k]));
                assert!((0..4).all(|q| (a[q] as i32 - b[q] as i32).abs() <= 2), "{dev}: pixel {k} colour {a:?} vs {b:?}");
            }
        }
        eprintln!("render on {dev}: {n} pixels, {mismatch} hit mismatches, worst hit {worst:.2e} h");
        assert!(mismatch * 500 <= n, "{dev}: {mismatch} pixels hit on one side only");
        assert!(worst < 1e-3, "{dev}: hits differ by {worst} h");
    }
}

#[test]
fn layout_render_params() {
    for rt in runtimes() {
        let dev = pss_cl::stages::layout::<11>(&rt, "layout_render").unwrap();
        assert_eq!(dev, pss_core::render_params_layout(), "RenderParams layout differs on {}", rt.info.label());
    }
}

#[test]
fn real_clouds_render_without_nan_and_cover_their_silhouette() {
    let cache = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/cache");
    for name in ["horse_48485v.ply", "dragon_vrip_res2_100250v.ply.gz"] {
        let p = cache.join(name);
        assert!(p.exists(), "{} missing: run data/fetch.sh (scripts/test does)", p.display());
        let cloud = pss_io::cloud::read(&p).unwrap();
        let (w, h) = (160u32, 160u32);
        let view = pss::render::frame_box(&cloud.pos, w, h, 30.0);
        for backend in backends() {
            let dev = backend.device();
            let mut prep = prepare(&cloud, &RenderOptions::default(), &backend).unwrap();
            let rp = view.params(&prep.params, pss::render::MAX_RESTARTS);
            let frame = prep.render(&view, &|_, _, _| {}).unwrap();
            assert!(frame.hit_p.iter().chain(&frame.hit_n).all(|v| v.iter().all(|x| x.is_finite())), "{name} on {dev}: NaN");
            // the silhouette: pixels the samples project to, eroded by one pixel
            let (eye, wv, uv, vv) = (rp.eye, rp.w, rp.u, rp.v);
            let mut mask = vec![false; (w * h) as usize];
            for q in &cloud.pos {
                let e = [q[0] - eye[0], q[1] - eye[1], q[2] - eye[2]];
                let z = e[0] * wv[0] + e[1] * wv[1] + e[2] * wv[2];
                let x = (e[0] * uv[0] + e[1] * uv[1] + e[2] * uv[2]) / z / (eye[3] * uv[3]);
                let y = (e[0] * vv[0] + e[1] * vv[1] + e[2] * vv[2]) / z / eye[3];
                let (i, j) = (((x + 1.0) / 2.0 * w as f32) as i64, ((1.0 - y) / 2.0 * h as f32) as i64);
                if i >= 0 && j >= 0 && i < w as i64 && j < h as i64 {
                    mask[(j * w as i64 + i) as usize] = true;
                }
            }
            let inner = |k: usize| {
                let (i, j) = ((k % w as usize) as i64, (k / w as usize) as i64);
                (-1..=1).all(|dj| (-1..=1).all(|di| {
                    let (x, y) = (i + di, j + dj);
                    x >= 0 && y >= 0 && x < w as i64 && y < h as i64 && mask[(y * w as i64 + x) as usize]
                }))
            };
            let (mut total, mut hit) = (0, 0);
            for k in 0..(w * h) as usize {
                if inner(k) {
                    total += 1;
                    if frame.hit_p[k][3] == 1.0 {
                        hit += 1;
                    }
                }
            }
            eprintln!("{name} on {dev}: {hit} of {total} silhouette pixels hit ({:.1}%)", 100.0 * hit as f64 / total as f64);
            assert!(total > 1000 && hit * 100 > total * 95, "{name} on {dev}: {hit} of {total}");
        }
    }
}
