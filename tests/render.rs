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
        let p = [0, 1, 2].map(|a| {
            (c[a] + r * d[a] + sigma * pss_core::synth::gaussian(17, (3 * i + a) as u64)) as f32
        });
        cloud.push(p, None, None);
    }
    cloud
}

/// Analytic test surfaces, centred at the origin before the scene transform.
#[derive(Clone, Copy, Debug)]
enum Shape {
    Sphere,
    /// Semi-axes 1, 0.7, 0.5.
    Ellipsoid,
    /// Major radius 1, minor 0.4, around z.
    Torus,
}

const AXES: [f64; 3] = [1.0, 0.7, 0.5];

impl Shape {
    /// Samples with spacing about `spacing` and Gaussian noise `sigma`.
    fn cloud(self, spacing: f64, sigma: f64) -> Vec<[f64; 3]> {
        let mut out = Vec::new();
        let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
        let noise = |i: usize, a: usize| sigma * pss_core::synth::gaussian(23, (3 * i + a) as u64);
        match self {
            Shape::Sphere | Shape::Ellipsoid => {
                let area = if matches!(self, Shape::Sphere) {
                    4.0 * std::f64::consts::PI
                } else {
                    4.0 * std::f64::consts::PI * 0.62
                };
                let n = (area / (spacing * spacing)) as usize;
                for i in 0..n {
                    let y = 1.0 - 2.0 * (i as f64 + 0.5) / n as f64;
                    let s = (1.0 - y * y).sqrt();
                    let th = golden * i as f64;
                    let d = [s * th.cos(), y, s * th.sin()];
                    let k = if matches!(self, Shape::Sphere) {
                        [1.0; 3]
                    } else {
                        AXES
                    };
                    out.push([0, 1, 2].map(|a| k[a] * d[a] + noise(i, a)));
                }
            }
            Shape::Torus => {
                let (big, small) = (1.0, 0.4);
                let n = (4.0 * std::f64::consts::PI.powi(2) * big * small / (spacing * spacing))
                    as usize;
                let mut i = 0;
                let mut k = 0u64;
                while i < n {
                    k += 1;
                    let u = 2.0 * std::f64::consts::PI * ((k as f64 * 0.618_033_988_75) % 1.0);
                    let v = 2.0 * std::f64::consts::PI * ((k as f64 * 0.754_877_666_2) % 1.0);
                    // keep points with probability proportional to the area element
                    let keep = (pss_core::synth::gaussian(5, k).abs() * 1e6) % 1.0;
                    if keep > (big + small * v.cos()) / (big + small) {
                        continue;
                    }
                    let p = [
                        (big + small * v.cos()) * u.cos(),
                        (big + small * v.cos()) * u.sin(),
                        small * v.sin(),
                    ];
                    out.push([0, 1, 2].map(|a| p[a] + noise(i, a)));
                    i += 1;
                }
            }
        }
        out
    }

    fn sdf(self, p: [f64; 3]) -> f64 {
        match self {
            Shape::Sphere => (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt() - 1.0,
            Shape::Ellipsoid => {
                // not exact away from the surface; used only near it for the distance metric
                let q = [p[0] / AXES[0], p[1] / AXES[1], p[2] / AXES[2]];
                let k0 = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2]).sqrt();
                let g = [
                    p[0] / (AXES[0] * AXES[0]),
                    p[1] / (AXES[1] * AXES[1]),
                    p[2] / (AXES[2] * AXES[2]),
                ];
                let k1 = (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt();
                k0 * (k0 - 1.0) / k1
            }
            Shape::Torus => {
                let q = (p[0] * p[0] + p[1] * p[1]).sqrt() - 1.0;
                (q * q + p[2] * p[2]).sqrt() - 0.4
            }
        }
    }

    fn normal(self, p: [f64; 3]) -> [f64; 3] {
        let e = 1e-6;
        let mut g = [0.0; 3];
        for a in 0..3 {
            let (mut lo, mut hi) = (p, p);
            lo[a] -= e;
            hi[a] += e;
            g[a] = self.sdf(hi) - self.sdf(lo);
        }
        let l = (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt();
        g.map(|x| x / l)
    }

    /// First analytic hit of a ray (local frame).
    fn intersect(self, o: [f64; 3], d: [f64; 3]) -> Option<f64> {
        match self {
            Shape::Sphere | Shape::Ellipsoid => {
                let k = if matches!(self, Shape::Sphere) {
                    [1.0; 3]
                } else {
                    AXES
                };
                let (o, d) = (
                    [0, 1, 2].map(|a| o[a] / k[a]),
                    [0, 1, 2].map(|a| d[a] / k[a]),
                );
                let a = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
                let b = o[0] * d[0] + o[1] * d[1] + o[2] * d[2];
                let c = o[0] * o[0] + o[1] * o[1] + o[2] * o[2] - 1.0;
                let disc = b * b - a * c;
                (disc >= 0.0).then(|| (-b - disc.sqrt()) / a)
            }
            Shape::Torus => {
                // sphere tracing with the exact signed distance
                let mut s = 0.0;
                for _ in 0..400 {
                    let p = [o[0] + s * d[0], o[1] + s * d[1], o[2] + s * d[2]];
                    let dist = self.sdf(p);
                    if dist < 1e-9 {
                        return Some(s);
                    }
                    s += dist;
                    if s > 100.0 {
                        break;
                    }
                }
                None
            }
        }
    }
}

/// A rotation (about an oblique axis) and a scale applied to cloud and camera alike.
#[derive(Clone, Copy)]
struct Xf {
    rot: [[f64; 3]; 3],
    scale: f64,
    shift: [f64; 3],
}

impl Xf {
    fn new(angle_deg: f64, scale: f64) -> Xf {
        let (x, y, z) = (0.48f64, -0.6, 0.64);
        let l = (x * x + y * y + z * z).sqrt();
        let (x, y, z) = (x / l, y / l, z / l);
        let (s, c) = angle_deg.to_radians().sin_cos();
        let t = 1.0 - c;
        let rot = [
            [t * x * x + c, t * x * y - s * z, t * x * z + s * y],
            [t * x * y + s * z, t * y * y + c, t * y * z - s * x],
            [t * x * z - s * y, t * y * z + s * x, t * z * z + c],
        ];
        Xf {
            rot,
            scale,
            shift: [0.7 * scale, -0.2 * scale, 0.4 * scale],
        }
    }
    fn dir(&self, v: [f64; 3]) -> [f64; 3] {
        [0, 1, 2].map(|r| self.rot[r][0] * v[0] + self.rot[r][1] * v[1] + self.rot[r][2] * v[2])
    }
    fn point(&self, v: [f64; 3]) -> [f64; 3] {
        let r = self.dir(v);
        [0, 1, 2].map(|a| self.scale * r[a] + self.shift[a])
    }
    /// World to the shape's frame.
    fn inv_point(&self, w: [f64; 3]) -> [f64; 3] {
        let q = [0, 1, 2].map(|a| (w[a] - self.shift[a]) / self.scale);
        [0, 1, 2].map(|c| self.rot[0][c] * q[0] + self.rot[1][c] * q[1] + self.rot[2][c] * q[2])
    }
    fn inv_dir(&self, w: [f64; 3]) -> [f64; 3] {
        [0, 1, 2].map(|c| self.rot[0][c] * w[0] + self.rot[1][c] * w[1] + self.rot[2][c] * w[2])
    }
}

fn f32x3(v: [f64; 3]) -> [f32; 3] {
    v.map(|x| x as f32)
}

/// Renders `shape` under `xf` and checks coverage, false hits, distance and normals.
fn check_shape(shape: Shape, xf: Xf, backend: &Backend) -> (f64, f64) {
    let spacing = 0.04;
    let mut cloud = Cloud::default();
    for p in shape.cloud(spacing, 0.1 * spacing) {
        cloud.push(f32x3(xf.point(p)), None, None);
    }
    let (w, h) = (96u32, 96u32);
    let view = View {
        width: w,
        height: h,
        eye: f32x3(xf.point([0.3, -4.0, 1.6])),
        target: f32x3(xf.point([0.0; 3])),
        up: f32x3(xf.dir([0.0, 0.0, 1.0])),
        fov: 40.0,
        light: f32x3(xf.point([-3.0, -5.0, 4.0])),
        reflect: false,
        shadows: false,
    };
    let dev = backend.device();
    let mut prep = prepare(&cloud, &RenderOptions::default(), backend).unwrap();
    let hh = prep.stats.h / xf.scale;
    let rp = view.params(&prep.params, pss::render::MAX_RESTARTS);
    let frame = prep.render(&view, &|_, _, _| {}).unwrap();
    let truth: Vec<bool> = (0..w * h)
        .map(|pix| {
            let (o, d) = pss_core::cpu::render::camera_ray(&rp, pix);
            let (o, d) = (
                xf.inv_point([o.x as f64, o.y as f64, o.z as f64]),
                xf.inv_dir([d.x as f64, d.y as f64, d.z as f64]),
            );
            shape.intersect(o, d).is_some()
        })
        .collect();
    let band = |p: u32| {
        let (i, j) = ((p % w) as i64, (p / w) as i64);
        (-1..=1).any(|dj| {
            (-1..=1).any(|di| {
                let (x, y) = (i + di, j + dj);
                x >= 0
                    && y >= 0
                    && x < w as i64
                    && y < h as i64
                    && truth[(y * w as i64 + x) as usize] != truth[p as usize]
            })
        })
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
            covered += got as usize;
        } else if got {
            false_hits += 1;
        }
        if got {
            let q = frame.hit_p[p as usize];
            let m = frame.hit_n[p as usize];
            assert!(
                q.iter().chain(&m).all(|x| x.is_finite()),
                "NaN at pixel {p}"
            );
            let local = xf.inv_point([q[0] as f64, q[1] as f64, q[2] as f64]);
            d2 += shape.sdf(local).powi(2);
            let t = shape.normal(local);
            let mn = xf.inv_dir([m[0] as f64, m[1] as f64, m[2] as f64]);
            let cosang = (t[0] * mn[0] + t[1] * mn[1] + t[2] * mn[2]).abs();
            angles.push(cosang.clamp(-1.0, 1.0).acos().to_degrees());
        }
    }
    let rms = (d2 / covered.max(1) as f64).sqrt() / hh;
    angles.sort_by(|a, b| a.total_cmp(b));
    let p95 = angles[(angles.len() - 1) * 95 / 100];
    eprintln!("{shape:?} scale {} on {dev}: {covered}/{inside} covered, {false_hits} false hits, rms {rms:.4} h, normal p95 {p95:.2} deg", xf.scale);
    assert!(
        covered * 100 >= inside * 99,
        "{shape:?} on {dev}: {covered} of {inside} pixels hit"
    );
    assert_eq!(
        false_hits, 0,
        "{shape:?} on {dev}: hits where the analytic ray misses"
    );
    assert!(rms <= 0.1, "{shape:?} on {dev}: rms {rms} h");
    assert!(p95 <= 5.0, "{shape:?} on {dev}: normal p95 {p95}");
    (rms, p95)
}

#[test]
fn sphere_ellipsoid_torus_coverage_distance_and_normals() {
    for backend in backends() {
        for shape in [Shape::Sphere, Shape::Ellipsoid, Shape::Torus] {
            check_shape(shape, Xf::new(0.0, 1.0), &backend);
        }
    }
}

#[test]
fn the_same_under_rotation_and_scaling() {
    for backend in backends() {
        let base = check_shape(Shape::Torus, Xf::new(0.0, 1.0), &backend);
        for xf in [Xf::new(37.0, 1.0), Xf::new(37.0, 1e3), Xf::new(-71.0, 1e-3)] {
            let got = check_shape(Shape::Torus, xf, &backend);
            assert!(
                (got.0 - base.0).abs() < 0.02 && (got.1 - base.1).abs() < 1.0,
                "{got:?} vs {base:?}"
            );
        }
    }
}

/// The twin's frames and pixels against every device's, for `cloud` seen
/// by `view`: frames and hits bit for bit on PoCL (where the kernels and
/// the twin run the same float operations in the same order), within
/// 1e-4 (frames) and 1e-3 h (hits) elsewhere.
fn parity_render(cloud: &Cloud, opts: &RenderOptions, view: &View) {
    let cpu = prepare(cloud, opts, &Backend::Cpu).unwrap();
    let rp = cpu.view_params(view);
    let scene = cpu.scene(&rp);
    let n = (view.width * view.height) as usize;
    let (mut img, mut hp, mut hn) = (vec![0u32; n], vec![[0f32; 4]; n], vec![[0f32; 4]; n]);
    pss_core::cpu::render::render(&scene, 0, &mut img, &mut hp, &mut hn);
    assert!(hp.iter().filter(|p| p[3] == 1.0).count() > n / 4);
    let h = cpu.params.h;
    let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    for rt in runtimes() {
        let dev = rt.info.label();
        let exact = rt.info.is_pocl();
        let st = pss_cl::stages::RenderStages::new(
            &rt,
            &cpu.levels,
            &cpu.lanes,
            &cpu.starts,
            &cpu.balls.balls,
            &cpu.balls.start,
            &cpu.ball_ratio,
            &cpu.colors,
        )
        .unwrap();
        // point_frame on the device against the CPU frames
        let (gfn, gfc) = st.point_frame(&cpu.hint).unwrap();
        for i in 0..cpu.frame_n.len() {
            let at = format!(
                "{dev}: frame {i}: {:?} {:?} vs {:?} {:?}",
                gfn[i], gfc[i], cpu.frame_n[i], cpu.frame_c[i]
            );
            if exact {
                assert!(
                    bits(&gfn[i]) == bits(&cpu.frame_n[i])
                        && bits(&gfc[i]) == bits(&cpu.frame_c[i]),
                    "{at}"
                );
                continue;
            }
            assert_eq!(gfn[i][3], cpu.frame_n[i][3], "{at}: validity and h ratio");
            let dn = (0..3)
                .map(|a| (gfn[i][a] - cpu.frame_n[i][a]).abs())
                .fold(0.0, f32::max);
            let dc = (0..4)
                .map(|a| (gfc[i][a] - cpu.frame_c[i][a]).abs())
                .fold(0.0, f32::max);
            assert!(dn < 1e-4 && dc < 1e-4 * h.max(1.0), "{at}");
        }
        // render with the CPU's frames so that only the ray kernel is compared
        st.set_frames(&cpu.frame_n, &cpu.frame_c).unwrap();
        st.set_view(&rp).unwrap();
        let (mut gi, mut gp, mut gn) = (vec![0u32; n], vec![[0f32; 4]; n], vec![[0f32; 4]; n]);
        st.render(0, &mut gi, &mut gp, &mut gn).unwrap();
        if exact {
            for k in 0..n {
                assert!(
                    img[k] == gi[k] && bits(&hp[k]) == bits(&gp[k]) && bits(&hn[k]) == bits(&gn[k]),
                    "{dev}: pixel {k}: {:x} {:?} {:?} vs {:x} {:?} {:?}",
                    img[k],
                    hp[k],
                    hn[k],
                    gi[k],
                    gp[k],
                    gn[k]
                );
            }
            continue;
        }
        let mut mismatch = 0;
        let mut worst = 0f32;
        for k in 0..n {
            if hp[k][3] != gp[k][3] {
                mismatch += 1;
                continue;
            }
            if hp[k][3] == 1.0 {
                let d = (0..3)
                    .map(|a| (hp[k][a] - gp[k][a]).abs())
                    .fold(0.0, f32::max)
                    / h;
                worst = worst.max(d);
                let channels = |c: u32| c.to_le_bytes();
                let (a, b) = (channels(img[k]), channels(gi[k]));
                assert!(
                    (0..4).all(|q| (a[q] as i32 - b[q] as i32).abs() <= 2),
                    "{dev}: pixel {k} colour {a:?} vs {b:?}"
                );
            }
        }
        eprintln!(
            "render on {dev}: {n} pixels, {mismatch} hit mismatches, worst hit {worst:.2e} h"
        );
        assert!(
            mismatch * 500 <= n,
            "{dev}: {mismatch} pixels hit on one side only"
        );
        assert!(worst < 1e-3, "{dev}: hits differ by {worst} h");
    }
}

fn parity_view() -> View {
    View {
        width: 64,
        height: 48,
        eye: [0.3, -3.5, 1.0],
        target: [0.0; 3],
        up: [0.0, 0.0, 1.0],
        fov: 45.0,
        light: [-3.0, -5.0, 4.0],
        reflect: true,
        shadows: true,
    }
}

#[test]
fn parity_point_frame_and_render() {
    let cloud = sphere_cloud(8000, 1.0, [0.0; 3], 0.002);
    parity_render(&cloud, &RenderOptions::default(), &parity_view());
}

/// A sphere sampled 10x more sparsely on its +x half than on its -x half.
fn half_sparse_sphere(n: usize) -> Cloud {
    let mut cloud = sphere_cloud(n, 1.0, [0.0; 3], 0.002);
    let keep: Vec<bool> = cloud
        .pos
        .iter()
        .enumerate()
        .map(|(i, p)| p[0] < 0.0 || i % 10 == 0)
        .collect();
    let mut k = keep.iter();
    cloud.pos.retain(|_| *k.next().unwrap());
    cloud
}

/// --adaptive-h: the samples' own h (frame_n.w), their balls and the grids
/// of every level agree between the twin and the kernels.
#[test]
fn parity_point_frame_and_render_adaptive_h() {
    let cloud = half_sparse_sphere(20000);
    let opts = RenderOptions {
        adaptive: true,
        ..Default::default()
    };
    let prep = prepare(&cloud, &opts, &Backend::Cpu).unwrap();
    let sparse = cloud.pos.iter().filter(|p| p[0] > 0.0).count();
    assert!(
        prep.levels.len() >= 2 && prep.stats.adaptive_points * 2 > sparse,
        "the sparse half takes a larger h: {:?}",
        prep.stats
    );
    parity_render(&cloud, &opts, &parity_view());
}

#[test]
fn layout_render_params() {
    for rt in runtimes() {
        let dev = pss_cl::stages::layout::<11>(&rt, "layout_render").unwrap();
        assert_eq!(
            dev,
            pss_core::render_params_layout(),
            "RenderParams layout differs on {}",
            rt.info.label()
        );
    }
}

#[test]
fn real_clouds_render_without_nan_and_cover_their_silhouette() {
    let cache = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/cache");
    for name in ["horse_48485v.ply", "dragon_vrip_res2_100250v.ply.gz"] {
        let p = cache.join(name);
        assert!(
            p.exists(),
            "{} missing: run data/fetch.sh (scripts/test does)",
            p.display()
        );
        let cloud = pss_io::cloud::read(&p).unwrap();
        let (w, h) = (160u32, 160u32);
        let view = pss::render::frame_box(&cloud.pos, w, h, 30.0);
        for backend in backends() {
            let dev = backend.device();
            let mut prep = prepare(&cloud, &RenderOptions::default(), &backend).unwrap();
            let rp = view.params(&prep.params, pss::render::MAX_RESTARTS);
            let frame = prep.render(&view, &|_, _, _| {}).unwrap();
            assert!(
                frame
                    .hit_p
                    .iter()
                    .chain(&frame.hit_n)
                    .all(|v| v.iter().all(|x| x.is_finite())),
                "{name} on {dev}: NaN"
            );
            // the silhouette: pixels the samples project to, eroded by one pixel
            let (eye, wv, uv, vv) = (rp.eye, rp.w, rp.u, rp.v);
            let mut mask = vec![false; (w * h) as usize];
            for q in &cloud.pos {
                let e = [q[0] - eye[0], q[1] - eye[1], q[2] - eye[2]];
                let z = e[0] * wv[0] + e[1] * wv[1] + e[2] * wv[2];
                let x = (e[0] * uv[0] + e[1] * uv[1] + e[2] * uv[2]) / z / (eye[3] * uv[3]);
                let y = (e[0] * vv[0] + e[1] * vv[1] + e[2] * vv[2]) / z / eye[3];
                let (i, j) = (
                    ((x + 1.0) / 2.0 * w as f32) as i64,
                    ((1.0 - y) / 2.0 * h as f32) as i64,
                );
                if i >= 0 && j >= 0 && i < w as i64 && j < h as i64 {
                    mask[(j * w as i64 + i) as usize] = true;
                }
            }
            let inner = |k: usize| {
                let (i, j) = ((k % w as usize) as i64, (k / w as usize) as i64);
                (-1..=1).all(|dj| {
                    (-1..=1).all(|di| {
                        let (x, y) = (i + di, j + dj);
                        x >= 0
                            && y >= 0
                            && x < w as i64
                            && y < h as i64
                            && mask[(y * w as i64 + x) as usize]
                    })
                })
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
            eprintln!(
                "{name} on {dev}: {hit} of {total} silhouette pixels hit ({:.1}%)",
                100.0 * hit as f64 / total as f64
            );
            assert!(
                total > 1000 && hit * 100 > total * 95,
                "{name} on {dev}: {hit} of {total}"
            );
        }
    }
}

/// Fibonacci points of a sphere with outward normals and one colour.
fn coloured_sphere(cloud: &mut Cloud, n: usize, r: f64, c: [f64; 3], rgb: [u8; 3]) {
    let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    for i in 0..n {
        let y = 1.0 - 2.0 * (i as f64 + 0.5) / n as f64;
        let s = (1.0 - y * y).sqrt();
        let th = golden * i as f64;
        let d = [s * th.cos(), y, s * th.sin()];
        cloud.push(
            f32x3([0, 1, 2].map(|a| c[a] + r * d[a])),
            Some(f32x3(d)),
            Some(rgb),
        );
    }
}

fn new_cloud() -> Cloud {
    Cloud {
        nrm: Some(Vec::new()),
        color: Some(Vec::new()),
        ..Default::default()
    }
}

fn sphere_hit(o: [f64; 3], d: [f64; 3], c: [f64; 3], r: f64) -> Option<(f64, f64)> {
    // (hit distance, closest approach of the ray line to the centre)
    let e = [o[0] - c[0], o[1] - c[1], o[2] - c[2]];
    let b = e[0] * d[0] + e[1] * d[1] + e[2] * d[2];
    let ee = e[0] * e[0] + e[1] * e[1] + e[2] * e[2];
    let closest = (ee - b * b).max(0.0).sqrt();
    let disc = b * b - (ee - r * r);
    if disc < 0.0 || -b - disc.sqrt() <= 0.0 {
        return None;
    }
    Some((-b - disc.sqrt(), closest))
}

#[test]
fn a_mirror_sphere_shows_the_red_one_where_the_analytic_reflection_says() {
    // grey sphere A at the origin, red sphere B beside and in front of it
    let (ca, ra, cb, rb) = ([0.0, 0.0, 0.0], 1.0, [1.6, -1.2, 0.0], 0.6);
    let mut cloud = new_cloud();
    coloured_sphere(&mut cloud, 9000, ra, ca, [180, 180, 180]);
    coloured_sphere(&mut cloud, 3300, rb, cb, [255, 0, 0]);
    let view = View {
        width: 96,
        height: 96,
        eye: [-0.8, -5.0, 0.4],
        target: [0.0, 0.0, 0.0],
        up: [0.0, 0.0, 1.0],
        fov: 30.0,
        light: [-4.0, -6.0, 5.0],
        reflect: true,
        shadows: false,
    };
    for backend in backends() {
        let dev = backend.device();
        let mut prep = prepare(&cloud, &RenderOptions::default(), &backend).unwrap();
        let rp = view.params(&prep.params, pss::render::MAX_RESTARTS);
        let frame = prep.render(&view, &|_, _, _| {}).unwrap();
        let (mut shows, mut should_show, mut clean, mut should_be_clean) = (0, 0, 0, 0);
        for pix in 0..view.width * view.height {
            let (o, d) = pss_core::cpu::render::camera_ray(&rp, pix);
            let (o, d) = (
                [o.x as f64, o.y as f64, o.z as f64],
                [d.x as f64, d.y as f64, d.z as f64],
            );
            // primary rays that clearly hit A and clearly miss B
            let Some((s, closest)) = sphere_hit(o, d, ca, ra) else {
                continue;
            };
            if closest > 0.9 * ra || sphere_hit(o, d, cb, rb * 1.2).is_some_and(|(sb, _)| sb < s) {
                continue;
            }
            let p = [0, 1, 2].map(|a| o[a] + s * d[a]);
            let n = [0, 1, 2].map(|a| (p[a] - ca[a]) / ra);
            let dn = d[0] * n[0] + d[1] * n[1] + d[2] * n[2];
            let rd = [0, 1, 2].map(|a| d[a] - 2.0 * dn * n[a]);
            let rgba = frame.rgba[pix as usize].to_le_bytes();
            let redness = rgba[0] as i32 - rgba[1] as i32;
            match sphere_hit(p, rd, cb, rb) {
                Some((_, closest)) if closest < 0.8 * rb => {
                    should_show += 1;
                    shows += (redness > 12) as usize;
                }
                _ if sphere_hit(p, rd, cb, 1.25 * rb).is_none() => {
                    should_be_clean += 1;
                    clean += (redness.abs() <= 2) as usize;
                }
                _ => {}
            }
        }
        eprintln!("mirror on {dev}: red shown in {shows}/{should_show}, absent in {clean}/{should_be_clean}");
        assert!(
            should_show > 30 && should_be_clean > 500,
            "the scene must test both cases"
        );
        assert!(
            shows * 100 >= should_show * 97,
            "{dev}: {shows} of {should_show}"
        );
        assert!(
            clean * 100 >= should_be_clean * 99,
            "{dev}: {clean} of {should_be_clean}"
        );
    }
}

#[test]
fn a_sphere_casts_its_analytic_shadow_on_a_plane() {
    let mut cloud = new_cloud();
    let step = 0.04;
    let k = (3.0 / step) as i32;
    for j in -k..=k {
        for i in -k..=k {
            cloud.push(
                [i as f32 * step as f32, j as f32 * step as f32, 0.0],
                Some([0.0, 0.0, 1.0]),
                Some([200, 200, 200]),
            );
        }
    }
    let (cs, rs) = ([0.2, 0.3, 1.0], 0.5);
    coloured_sphere(&mut cloud, 2000, rs, cs, [200, 200, 200]);
    let light = [1.0, -1.5, 5.0];
    let view = View {
        width: 96,
        height: 96,
        eye: [0.0, -4.5, 4.0],
        target: [0.0, 0.0, 0.0],
        up: [0.0, 0.0, 1.0],
        fov: 40.0,
        light: f32x3(light),
        reflect: false,
        shadows: true,
    };
    for backend in backends() {
        let dev = backend.device();
        let mut prep = prepare(&cloud, &RenderOptions::default(), &backend).unwrap();
        let rp = view.params(&prep.params, pss::render::MAX_RESTARTS);
        let frame = prep.render(&view, &|_, _, _| {}).unwrap();
        let (mut dark, mut shadowed, mut bright, mut lit) = (0, 0, 0, 0);
        for pix in 0..view.width * view.height {
            let (o, d) = pss_core::cpu::render::camera_ray(&rp, pix);
            let (o, d) = (
                [o.x as f64, o.y as f64, o.z as f64],
                [d.x as f64, d.y as f64, d.z as f64],
            );
            if d[2] >= 0.0 {
                continue;
            }
            let s = -o[2] / d[2];
            let p = [o[0] + s * d[0], o[1] + s * d[1], 0.0];
            if p[0].abs() > 2.5 || p[1].abs() > 2.5 || sphere_hit(o, d, cs, rs * 1.1).is_some() {
                continue;
            }
            let l = [light[0] - p[0], light[1] - p[1], light[2] - p[2]];
            let ll = (l[0] * l[0] + l[1] * l[1] + l[2] * l[2]).sqrt();
            let l = l.map(|x| x / ll);
            let g = frame.rgba[pix as usize].to_le_bytes()[1] as i32;
            // away from the penumbra of the discrete surface: 10% margins
            match sphere_hit(p, l, cs, rs) {
                Some((_, closest)) if closest < 0.9 * rs => {
                    shadowed += 1;
                    // ambient and the headlight only (the plane's normal is +Z)
                    use pss_core::cpu::render::{AMBIENT, HEADLIGHT};
                    let unlit = 200.0 * (AMBIENT as f64 + HEADLIGHT as f64 * (-d[2]).max(0.0));
                    dark += (g <= unlit as i32 + 2) as usize;
                }
                None if sphere_hit(p, l, cs, 1.1 * rs).is_none() => {
                    lit += 1;
                    bright += (g > 80) as usize;
                }
                _ => {}
            }
        }
        eprintln!("shadow on {dev}: dark {dark}/{shadowed}, bright {bright}/{lit}");
        assert!(
            shadowed > 50 && lit > 1000,
            "the scene must test both cases"
        );
        assert!(
            dark * 100 >= shadowed * 99,
            "{dev}: {dark} of {shadowed} shadowed pixels dark"
        );
        assert!(
            bright * 100 >= lit * 99,
            "{dev}: {bright} of {lit} lit pixels bright"
        );
    }
}

/// Two copies of the horse scan 200 of its lengths apart along the box's
/// diagonal, the camera on the first: each part is prepared on grids of its
/// own box, so the frame is the horse's alone (one grid over both had
/// cells of 350 mean spacings, 0.74 world units: 26 s a frame against
/// 0.1 s), and with the camera between them both are seen, each nearer
/// hit in front.
#[test]
fn parts_far_apart_render_each_on_its_own_grid() {
    let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/cache/horse_48485v.ply");
    assert!(p.exists(), "{} missing: run data/fetch.sh", p.display());
    let one = pss_io::cloud::read(&p).unwrap();
    let (lo, hi) = pss::render::bounds(&one.pos);
    let size = (0..3).map(|a| hi[a] - lo[a]).fold(0.0f32, f32::max);
    let c = [0, 1, 2].map(|a| 0.5 * (lo[a] + hi[a]));
    let shift = 200.0 * size;
    let mut two = Cloud::default();
    for s in [0.0, shift] {
        for q in &one.pos {
            two.push(q.map(|x| x + s), None, None);
        }
    }
    let mut alone = Cloud::default();
    for q in &one.pos {
        alone.push(*q, None, None);
    }
    let view = View {
        width: 96,
        height: 96,
        eye: [c[0] - 2.5 * size, c[1], c[2] + 0.5 * size],
        target: c,
        up: [0.0, 0.0, 1.0],
        fov: 30.0,
        light: [c[0] - 2.5 * size, c[1] + 2.0 * size, c[2] + 3.0 * size],
        reflect: false,
        shadows: false,
    };
    for backend in backends() {
        let dev = backend.device();
        let opts = RenderOptions::default();
        let mut a = prepare(&alone, &opts, &backend).unwrap();
        let mut b = prepare(&two, &opts, &backend).unwrap();
        let at = format!("{dev}: {:?}", b.stats);
        assert_eq!(a.stats.parts, 1, "{dev}");
        assert_eq!(b.stats.parts, 2, "{at}");
        assert!(
            (b.stats.grid_cell_size / a.stats.grid_cell_size - 1.0).abs() < 0.01,
            "{at}: cells {} against the horse's {}",
            b.stats.grid_cell_size,
            a.stats.grid_cell_size
        );
        let (fa, fb) = (
            a.render(&view, &|_, _, _| {}).unwrap(),
            b.render(&view, &|_, _, _| {}).unwrap(),
        );
        let hits = |f: &pss::render::Frame| f.hit_p.iter().filter(|p| p[3] == 1.0).count();
        let differ = (0..fa.hit_p.len())
            .filter(|&k| (fa.hit_p[k][3] == 1.0) != (fb.hit_p[k][3] == 1.0))
            .count();
        assert!(hits(&fa) > 1000, "{dev}: {} hits", hits(&fa));
        assert!(
            differ * 200 <= hits(&fa),
            "{at}: {differ} pixels differ in hit"
        );
        // from beyond the far copy, looking back at the first along the
        // diagonal: the far copy is the near one now and covers the first
        // (without the second part rendered no pixel would be near; with the
        // depth test reversed the first would show through)
        let back = c.map(|x| x + shift + 2.5 * size / 3f32.sqrt());
        // (a narrow view: the first copy fills half the frame, behind the
        // patch of the far copy's torso the rays cross first)
        let rev = View {
            eye: back,
            target: c,
            light: back.map(|x| x + size),
            fov: 0.5,
            ..view
        };
        let fr = b.render(&rev, &|_, _, _| {}).unwrap();
        let (mut near, mut far) = (0, 0);
        for k in (0..fr.hit_p.len()).filter(|&k| fr.hit_p[k][3] == 1.0) {
            let d2: f32 = (0..3).map(|x| (fr.hit_p[k][x] - back[x]).powi(2)).sum();
            if d2.sqrt() < 10.0 * size {
                near += 1;
            } else {
                far += 1;
            }
        }
        assert!(
            near > 1000 && far == 0,
            "{at}: {near} near hits, {far} on the far copy"
        );
    }
}

/// A copy of the horse so far out (7,000 of its lengths) that float32
/// cannot hold its positions to h/16 there is left out of the render, and
/// said so in the statistics; the horse near the origin renders (the whole
/// cloud was refused).
#[test]
fn a_part_too_far_for_float32_is_left_out_and_the_rest_renders() {
    let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/cache/horse_48485v.ply");
    let one = pss_io::cloud::read(&p).unwrap();
    let (lo, hi) = pss::render::bounds(&one.pos);
    let size = (0..3).map(|a| hi[a] - lo[a]).fold(0.0f32, f32::max);
    let c = [0, 1, 2].map(|a| 0.5 * (lo[a] + hi[a]));
    let mut two = Cloud::default();
    for s in [0.0, 7000.0 * size] {
        for q in &one.pos {
            two.push([q[0] + s, q[1], q[2]], None, None);
        }
    }
    let view = View {
        width: 64,
        height: 64,
        eye: [c[0] - 2.5 * size, c[1], c[2] + 0.5 * size],
        target: c,
        up: [0.0, 0.0, 1.0],
        fov: 30.0,
        light: [c[0] - 2.5 * size, c[1], c[2] + 3.0 * size],
        reflect: false,
        shadows: false,
    };
    let backend = Backend::Cpu;
    let mut b = prepare(&two, &RenderOptions::default(), &backend).unwrap();
    assert_eq!(b.stats.left_out_points, one.len(), "{:?}", b.stats);
    assert!(b
        .stats
        .left_out_why
        .as_deref()
        .unwrap_or("")
        .contains("float32"));
    let f = b.render(&view, &|_, _, _| {}).unwrap();
    let hits = f.hit_p.iter().filter(|p| p[3] == 1.0).count();
    assert!(hits > 500, "{hits} hits");
}
