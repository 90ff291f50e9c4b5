//! Each command end to end, asserting what it wrote: `render` of a cloud and
//! of a volume with `--hits` and `--stats`, `--preview`, `info`, `--world`,
//! `--device` without a match, and the `auto` backend falling back to the
//! CPU reference when no OpenCL platform exists.

mod common;
use common::*;
use std::path::{Path, PathBuf};
use std::process::Output;

fn ok(args: &[&str]) -> Output {
    let o = pss(args);
    assert!(o.status.success(), "{args:?}: {}", stderr(&o));
    o
}

fn json(p: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(p).unwrap()).unwrap()
}

/// Vertex count and the byte size of one record of a binary PLY.
fn ply_vertices(p: &Path) -> (usize, Vec<u8>) {
    let bytes = std::fs::read(p).unwrap();
    let head = bytes
        .windows(11)
        .position(|w| w == b"end_header\n")
        .unwrap()
        + 11;
    let text = String::from_utf8_lossy(&bytes[..head]).to_string();
    let n = text
        .lines()
        .find_map(|l| l.strip_prefix("element vertex "))
        .unwrap()
        .trim()
        .parse()
        .unwrap();
    (n, bytes[head..].to_vec())
}

/// The drawn (alpha > 0) pixels of an image: their count, centroid and
/// bounding box size.
struct Coverage {
    n: usize,
    centre: [f64; 2],
    size: [u32; 2],
}

fn coverage(img: &image::RgbaImage) -> Coverage {
    let (mut n, mut sx, mut sy) = (0usize, 0f64, 0f64);
    let (mut lo, mut hi) = ([u32::MAX; 2], [0u32; 2]);
    for (x, y, p) in img.enumerate_pixels() {
        if p[3] > 0 {
            n += 1;
            sx += x as f64;
            sy += y as f64;
            lo = [lo[0].min(x), lo[1].min(y)];
            hi = [hi[0].max(x), hi[1].max(y)];
        }
    }
    assert!(n > 0, "nothing drawn");
    Coverage {
        n,
        centre: [sx / n as f64, sy / n as f64],
        size: [hi[0] - lo[0] + 1, hi[1] - lo[1] + 1],
    }
}

/// A sphere of radius 1 sampled on a Fibonacci lattice, as XYZ.
fn sphere_cloud(d: &Path, n: usize) -> PathBuf {
    ellipsoid_cloud(d, n, [1.0; 3])
}

/// The `n` points of a Fibonacci lattice on the unit sphere, in order of
/// falling z.
fn sphere_lattice(n: usize) -> impl Iterator<Item = [f64; 3]> {
    let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    (0..n).map(move |i| {
        let z = 1.0 - 2.0 * (i as f64 + 0.5) / n as f64;
        let r = (1.0 - z * z).sqrt();
        let t = golden * i as f64;
        [r * t.cos(), r * t.sin(), z]
    })
}

/// The unit sphere's lattice scaled by `axes`, as XYZ.
fn ellipsoid_cloud(d: &Path, n: usize, axes: [f64; 3]) -> PathBuf {
    let p = d.join("sphere.xyz");
    let [a, b, c] = axes;
    let text: String = sphere_lattice(n)
        .map(|[x, y, z]| format!("{} {} {}\n", a * x, b * y, c * z))
        .collect();
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn render_a_cloud_with_hits_and_stats() {
    let d = dir("render-cloud");
    let cloud = sphere_cloud(&d, 4000);
    let (png, hits, stats) = (d.join("a.png"), d.join("h.ply"), d.join("s.json"));
    ok(&[
        "render",
        s(&cloud),
        "-o",
        s(&png),
        "--size",
        "64x48",
        "--hits",
        s(&hits),
        "--stats",
        s(&stats),
    ]);
    let img = image::open(&png).unwrap().to_rgba8();
    assert_eq!(img.dimensions(), (64, 48));
    let covered = coverage(&img);
    let st = json(&stats);
    let n_hits = st["hits"].as_u64().unwrap() as usize;
    assert_eq!(covered.n, n_hits, "drawn pixels are the hits");
    // the sphere, framed, is a disc in the middle of the frame
    let [cx, cy] = covered.centre;
    assert!(
        (cx - 31.5).abs() < 1.0 && (cy - 23.5).abs() < 1.0,
        "centred: {cx} {cy}"
    );
    let [w, h] = covered.size;
    assert!(w.abs_diff(h) <= 2, "a disc, not {w}x{h}");
    let disc = std::f64::consts::PI * (w + h) as f64 * (w + h) as f64 / 16.0;
    assert!(
        (covered.n as f64 - disc).abs() < 0.1 * disc,
        "{} pixels in a {w}x{h} box",
        covered.n
    );
    // the sphere fills a disc of the frame: a good share of the pixels, not all
    assert!(n_hits > 64 * 48 / 5 && n_hits < 64 * 48, "{n_hits}");
    let (n, body) = ply_vertices(&hits);
    assert_eq!(n, n_hits);
    assert_eq!(body.len(), n * 32, "6 floats and 2 ints per hit");
    for rec in body.chunks_exact(32) {
        let f = |o: usize| f32::from_le_bytes(rec[o..o + 4].try_into().unwrap());
        let r = (f(0).powi(2) + f(4).powi(2) + f(8).powi(2)).sqrt();
        assert!((r - 1.0).abs() < 0.02, "hit {r} off the unit sphere");
        let px = i32::from_le_bytes(rec[24..28].try_into().unwrap());
        let py = i32::from_le_bytes(rec[28..32].try_into().unwrap());
        assert!((0..64).contains(&px) && (0..48).contains(&py));
        assert!(
            img.get_pixel(px as u32, py as u32)[3] > 0,
            "a hit on an empty pixel"
        );
    }
    assert_eq!(
        (st["width"].as_u64(), st["height"].as_u64()),
        (Some(64), Some(48))
    );
    assert_eq!(st["points"].as_u64(), Some(4000));
}

#[test]
fn render_a_volume_with_hits() {
    let d = dir("render-volume");
    let vol = d.join("s.nrrd");
    ok(&["synth", "sphere", "-o", s(&vol), "--size", "32"]);
    let (png, hits, stats) = (d.join("v.png"), d.join("h.ply"), d.join("s.json"));
    ok(&[
        "render",
        s(&vol),
        "--iso",
        "127.5",
        "-o",
        s(&png),
        "--size",
        "40x40",
        "--hits",
        s(&hits),
        "--stats",
        s(&stats),
    ]);
    let st = json(&stats);
    let n_hits = st["hits"].as_u64().unwrap() as usize;
    let (n, body) = ply_vertices(&hits);
    assert_eq!(n, n_hits);
    assert!(n > 100, "{n}");
    // the image: the hits' pixels drawn, nothing else; the sphere in the middle
    let img = image::open(&png).unwrap().to_rgba8();
    assert_eq!(img.dimensions(), (40, 40));
    let covered = coverage(&img);
    assert_eq!(covered.n, n_hits, "drawn pixels are the hits");
    let [cx, cy] = covered.centre;
    assert!(
        (cx - 19.5).abs() < 1.0 && (cy - 19.5).abs() < 1.0,
        "centred: {cx} {cy}"
    );
    let [w, h] = covered.size;
    assert!(
        w.abs_diff(h) <= 2 && w < 40,
        "a disc inside the frame, not {w}x{h}"
    );
    for rec in body.chunks_exact(32) {
        let px = i32::from_le_bytes(rec[24..28].try_into().unwrap());
        let py = i32::from_le_bytes(rec[28..32].try_into().unwrap());
        assert!(
            img.get_pixel(px as u32, py as u32)[3] > 0,
            "a hit on an empty pixel"
        );
    }
    // the synthetic sphere: centre at the volume's centre, radius 0.3 of its extent
    let (c, radius) = (31.0 / 2.0, 0.3 * 31.0);
    for rec in body.chunks_exact(32) {
        let f = |o: usize| f32::from_le_bytes(rec[o..o + 4].try_into().unwrap());
        let r = ((f(0) - c).powi(2) + (f(4) - c).powi(2) + (f(8) - c).powi(2)).sqrt();
        assert!((r - radius).abs() < 0.25, "hit at radius {r}, not {radius}");
    }
}

/// The kernels' binary cache (`PSS_KERNEL_CACHE`): the first run writes
/// one entry, the second builds from it and gives the same bytes, a
/// corrupt entry is refused by the driver, replaced and gives them again.
#[test]
fn the_kernel_cache_is_written_read_and_mended() {
    let d = dir("kcache");
    let cache = d.join("cache");
    let vol = d.join("t.nii");
    ok(&["synth", "sphere", "-o", s(&vol), "--size", "24"]);
    let run = |name: &str| {
        let out = d.join(name);
        let args = [
            "extract",
            s(&vol),
            "--iso",
            "127.5",
            "--stage",
            "predictor",
            "--backend",
            "opencl",
            "-o",
            s(&out),
        ];
        let o = pss_env(&args, &[("PSS_KERNEL_CACHE", s(&cache))]);
        assert!(o.status.success(), "{}", stderr(&o));
        std::fs::read(out).unwrap()
    };
    let entries = || {
        let mut e: Vec<_> = std::fs::read_dir(&cache)
            .map(|r| r.map(|e| e.unwrap().path()).collect())
            .unwrap_or_default();
        e.sort();
        e
    };
    let first = run("a.ply");
    let made = entries();
    assert_eq!(made.len(), 1, "one entry, no temporary file left: {made:?}");
    assert!(made[0].extension().is_some_and(|x| x == "bin"), "{made:?}");
    let stamp = std::fs::metadata(&made[0]).unwrap().modified().unwrap();
    assert_eq!(run("b.ply"), first, "built from the cache: the same points");
    assert_eq!(
        std::fs::metadata(&made[0]).unwrap().modified().unwrap(),
        stamp,
        "read, not rewritten"
    );
    std::fs::write(&made[0], b"not a program binary").unwrap();
    assert_eq!(run("c.ply"), first, "a corrupt entry: built from source");
    assert!(
        std::fs::read(&made[0]).unwrap().len() > 1000,
        "the corrupt entry replaced"
    );
    // an entry cut short or overwritten in its middle (PoCL aborted on
    // such a binary: an assertion in its deserializer) is refused by its
    // length and hash before the driver sees it, and rebuilt
    let good = std::fs::read(&made[0]).unwrap();
    let mut holed = good.clone();
    let mid = holed.len() / 2;
    holed[mid..mid + 4096].fill(0);
    for bad in [
        good[..1000].to_vec(),
        good[..good.len() / 2].to_vec(),
        holed,
    ] {
        std::fs::write(&made[0], &bad).unwrap();
        assert_eq!(run("e.ply"), first, "a damaged entry: built from source");
        let now = std::fs::read(&made[0]).unwrap();
        assert!(
            now != bad && now.len() > 1000,
            "the damaged entry rewritten"
        );
    }
    // old entries (other versions, other drivers) beyond 16 are pruned, the
    // oldest first, when an entry is written
    let old = std::time::SystemTime::UNIX_EPOCH + std::time::Duration::from_secs(1_600_000_000);
    for i in 0..20u64 {
        let p = cache.join(format!("{i:016x}.bin"));
        std::fs::write(&p, b"old").unwrap();
        let f = std::fs::File::options().write(true).open(&p).unwrap();
        f.set_modified(old + std::time::Duration::from_secs(i))
            .unwrap();
    }
    std::fs::remove_file(&made[0]).unwrap();
    assert_eq!(run("d.ply"), first);
    let left = entries();
    assert_eq!(left.len(), 16, "{left:?}");
    assert!(left.contains(&made[0]), "the new entry kept");
    assert!(
        !left.contains(&cache.join(format!("{:016x}.bin", 4))),
        "the oldest removed"
    );
    assert!(
        left.contains(&cache.join(format!("{:016x}.bin", 5))),
        "the newer kept"
    );
    let _ = std::fs::remove_dir_all(&d);
}

/// `info --json`: one object with what the text shows, for a volume and
/// for a cloud.
#[test]
fn info_json_of_a_volume_and_a_cloud() {
    let d = dir("infojson");
    let vol = d.join("t.nrrd");
    ok(&[
        "synth",
        "torus",
        "-o",
        s(&vol),
        "--size",
        "20",
        "--spacing",
        "0.5,0.25,2",
    ]);
    let v: serde_json::Value =
        serde_json::from_slice(&ok(&["info", "--json", s(&vol)]).stdout).unwrap();
    assert_eq!(v["kind"], "volume");
    assert_eq!(v["dims"], serde_json::json!([20, 20, 20]));
    assert_eq!(v["voxels"], 8000);
    assert_eq!(v["spacing"], serde_json::json!([0.5, 0.25, 2.0]));
    assert_eq!(v["type"], "u8");
    let r = v["range"].as_array().unwrap();
    assert!(r[0].as_f64().unwrap() < r[1].as_f64().unwrap(), "{v}");
    let xyz = d.join("c.xyz");
    std::fs::write(&xyz, "0 0 0\n1 0 0\n0 2 0\n0 0 3\n1 2 3\n").unwrap();
    let c: serde_json::Value =
        serde_json::from_slice(&ok(&["info", "--json", s(&xyz)]).stdout).unwrap();
    assert_eq!(c["kind"], "cloud");
    assert_eq!(c["points"], 5);
    assert_eq!(c["faces"], 0);
    assert_eq!(c["bounds"]["min"], serde_json::json!([0.0, 0.0, 0.0]));
    assert_eq!(c["bounds"]["max"], serde_json::json!([1.0, 2.0, 3.0]));
    assert_eq!(c["size"], serde_json::json!([1.0, 2.0, 3.0]));
    let _ = std::fs::remove_dir_all(&d);
}

/// `convert --stats`: what was estimated, counted per point.
#[test]
fn convert_stats_count_what_was_estimated() {
    let d = dir("convstats");
    let xyz = d.join("c.xyz");
    let mut text = String::new();
    for i in 0..40 {
        for j in 0..40 {
            text.push_str(&format!("{} {} 0\n", i as f32 * 0.1, j as f32 * 0.1));
        }
    }
    std::fs::write(&xyz, text).unwrap();
    let (ply, st) = (d.join("c.ply"), d.join("c.json"));
    ok(&["convert", s(&xyz), "-o", s(&ply), "--stats", s(&st)]);
    let j = json(&st);
    assert_eq!(j["points"], 1600);
    assert_eq!(j["normals_estimated"], 1600);
    assert_eq!(j["radii_from_spacing"], 1600);
    let sp = j["spacing"].as_f64().unwrap();
    assert!(sp > 0.05 && sp < 0.15, "about the grid step 0.1: {j}");
    assert_eq!(j["colours_given"], false);
    // the PLY it wrote carries all of them: nothing estimated again
    let st2 = d.join("c2.json");
    ok(&[
        "convert",
        s(&ply),
        "-o",
        s(&d.join("c.glb")),
        "--stats",
        s(&st2),
    ]);
    let j = json(&st2);
    assert_eq!(
        (
            j["normals_estimated"].as_u64(),
            j["radii_from_spacing"].as_u64()
        ),
        (Some(0), Some(0))
    );
    assert_eq!(j["colours_given"], true);
    // the spacing is measured though the radii were given
    let sp2 = j["spacing"].as_f64().unwrap();
    assert!((sp2 - sp).abs() < 1e-6 * sp, "{sp2} vs {sp}");
    // one point converts: facing +z, radius 0, both said
    let one = d.join("one.xyz");
    std::fs::write(&one, "1 2 3\n").unwrap();
    let (one_ply, st3) = (d.join("one.ply"), d.join("one.json"));
    let o = ok(&["convert", s(&one), "-o", s(&one_ply), "--stats", s(&st3)]);
    assert!(
        stderr(&o).contains("1 point is too few to estimate normals")
            && stderr(&o).contains("the radii it lacks are 0"),
        "{}",
        stderr(&o)
    );
    let c = pss_io::cloud::read(&one_ply).unwrap();
    assert_eq!(c.nrm, Some(vec![[0.0, 0.0, 1.0]]));
    let j = json(&st3);
    assert_eq!(
        (
            j["normals_estimated"].as_u64(),
            j["normals_facing_z"].as_u64()
        ),
        (Some(0), Some(1)),
        "{j}"
    );
    assert_eq!(j["spacing"], serde_json::Value::Null, "{j}");
    let _ = std::fs::remove_dir_all(&d);
}

/// `mesh --color`: a volume's value at each vertex through the colormap
/// (PLY red/green/blue, OBJ `v x y z r g b`); a coloured cloud's own
/// colours on its mesh; the colours that do not apply refused.
#[test]
fn mesh_colours() {
    let d = dir("meshcolor");
    let vol = d.join("t.nii");
    ok(&["synth", "torus", "-o", s(&vol), "--size", "32"]);
    let (ply, obj) = (d.join("v.ply"), d.join("v.obj"));
    ok(&[
        "mesh",
        s(&vol),
        "--iso",
        "127.5",
        "--color",
        "value",
        "--colormap",
        "grey",
        "-o",
        s(&ply),
        "-o",
        s(&obj),
    ]);
    let mesh = pss_io::cloud::read_mesh(&ply).unwrap().0;
    let c = mesh.color.expect("vertex colours in the PLY");
    // grey: r = g = b; the vertices lie near the iso-value, mid-range
    assert!(c.iter().all(|c| c[0] == c[1] && c[1] == c[2]), "grey");
    let mean = c.iter().map(|c| c[0] as f64).sum::<f64>() / c.len() as f64;
    assert!((60.0..200.0).contains(&mean), "mean grey {mean}");
    let text = std::fs::read_to_string(&obj).unwrap();
    let v = text.lines().find(|l| l.starts_with("v ")).unwrap();
    assert_eq!(v.split_whitespace().count(), 7, "{v}");
    // a red cloud: a red mesh
    let cloud = d.join("red.ply");
    let mut body = Vec::new();
    let n = 1500;
    for i in 0..n {
        let z = 1.0 - 2.0 * (i as f32 + 0.5) / n as f32;
        let t = std::f32::consts::PI * (3.0 - 5f32.sqrt()) * i as f32;
        let q = (1.0 - z * z).sqrt();
        for x in [q * t.cos(), q * t.sin(), z] {
            body.extend_from_slice(&x.to_le_bytes());
        }
        body.extend_from_slice(&[200, 10, 20]);
    }
    let head = format!("ply\nformat binary_little_endian 1.0\nelement vertex {n}\nproperty float x\nproperty float y\nproperty float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n");
    std::fs::write(&cloud, [head.as_bytes(), &body].concat()).unwrap();
    let out = d.join("m.ply");
    ok(&["mesh", s(&cloud), "-o", s(&out)]);
    let c = pss_io::cloud::read_mesh(&out)
        .unwrap()
        .0
        .color
        .expect("the cloud's colours");
    assert!(
        c.iter().all(|&c| c == [200, 10, 20]),
        "every vertex the cloud's red"
    );
    // curvature: a torus's outer equator (both curvatures convex) brighter
    // in grey than its inner one (a saddle), on the mesh as on the points
    let tm = d.join("c.ply");
    let tp = d.join("p.ply");
    ok(&[
        "mesh",
        s(&vol),
        "--iso",
        "127.5",
        "--color",
        "curvature",
        "--colormap",
        "grey",
        "-o",
        s(&tm),
    ]);
    ok(&[
        "extract",
        s(&vol),
        "--iso",
        "127.5",
        "--color",
        "curvature",
        "--colormap",
        "grey",
        "-o",
        s(&tp),
    ]);
    for file in [&tm, &tp] {
        let (c, pos) = match pss_io::cloud::read_mesh(file) {
            Ok((m, _)) => (m.color.clone().unwrap(), m.pos.clone()),
            Err(_) => {
                let m = pss_io::cloud::read(file).unwrap();
                (m.color.clone().unwrap(), m.pos.clone())
            }
        };
        let n = pos.len() as f32;
        let centre = [0, 1].map(|a| pos.iter().map(|p| p[a]).sum::<f32>() / n);
        let rho: Vec<f32> = pos
            .iter()
            .map(|p| (p[0] - centre[0]).hypot(p[1] - centre[1]))
            .collect();
        let (lo, hi) = rho
            .iter()
            .fold((f32::MAX, 0f32), |(a, b), &r| (a.min(r), b.max(r)));
        let mean = |f: &dyn Fn(f32) -> bool| {
            let v: Vec<f64> = rho
                .iter()
                .zip(&c)
                .filter(|(r, _)| f(**r))
                .map(|(_, c)| c[0] as f64)
                .collect();
            v.iter().sum::<f64>() / v.len() as f64
        };
        let outer = mean(&|r| r > hi - 0.05 * (hi - lo));
        let inner = mean(&|r| r < lo + 0.05 * (hi - lo));
        assert!(
            outer > inner + 40.0,
            "{}: outer {outer}, inner {inner}",
            file.display()
        );
    }
    for (args, why) in [
        (vec!["--color", "quality"], "a mesh's vertices have none"),
        (vec!["--color", "value"], "samples a volume"),
    ] {
        let mut all = vec!["mesh", s(&cloud), "-o", s(&out)];
        all.extend(args);
        let o = pss(&all);
        assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
        assert!(stderr(&o).contains(why), "{}", stderr(&o));
    }
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn extract_preview_info_and_world_units() {
    let d = dir("preview");
    let vol = d.join("t.nrrd");
    ok(&[
        "synth",
        "torus",
        "-o",
        s(&vol),
        "--size",
        "32",
        "--spacing",
        "0.5,0.5,0.5",
    ]);
    let info = String::from_utf8(ok(&["info", s(&vol)]).stdout).unwrap();
    assert!(info.contains("32 x 32 x 32 (32768 voxels)"), "{info}");
    assert!(info.contains("spacing: 0.5 0.5 0.5"), "{info}");
    assert!(info.contains("type:    u8"), "{info}");
    let (ply, png, st) = (d.join("t.ply"), d.join("t.png"), d.join("t.json"));
    ok(&[
        "extract",
        s(&vol),
        "--iso",
        "127.5",
        "-o",
        s(&ply),
        "--preview",
        s(&png),
        "--stats",
        s(&st),
    ]);
    let img = image::open(&png).unwrap().to_rgba8();
    let drawn = coverage(&img);
    assert!(drawn.n > 1000, "the preview shows {} pixels", drawn.n);
    // the front view (x to the left, z up) of a torus about z, framed on the
    // volume's box (0.92 of the frame for its 15.5 world units): a band
    // 2 (R + r) = 12.4 wide and 2 r = 3.72 tall, plus a splat radius (0.375)
    // each side, in the middle
    let size = img.width() as f64;
    assert_eq!(img.height(), img.width());
    let unit = 0.92 * size / 15.5;
    let [w, h] = drawn.size.map(|x| x as f64 / unit);
    assert!(
        (w - 13.15).abs() < 0.5 && (h - 4.47).abs() < 0.5,
        "{w} x {h}"
    );
    let [cx, cy] = drawn.centre.map(|c| c / size);
    assert!(
        (cx - 0.5).abs() < 0.01 && (cy - 0.5).abs() < 0.01,
        "{cx} {cy}"
    );
    // h in voxels (default 2) and in world units (--world: 1.0 = 2 voxels here)
    let h_vox = json(&st)["h"].as_f64().unwrap();
    assert!((h_vox - 1.0).abs() < 1e-9, "2 voxels of 0.5 = {h_vox}");
    // the default stage for --iso is the refinement, and the statistic says so
    assert_eq!(json(&st)["stage"], "refine");
    ok(&[
        "extract",
        s(&vol),
        "--iso",
        "127.5",
        "-o",
        s(&ply),
        "--h",
        "1.5",
        "--world",
        "--stats",
        s(&st),
    ]);
    let st = json(&st);
    assert!((st["h"].as_f64().unwrap() - 1.5).abs() < 1e-9, "{st}");
    assert!((st["rho"].as_f64().unwrap() - 3.0).abs() < 1e-9, "{st}");
}

#[test]
fn a_device_without_a_match_is_refused() {
    let d = dir("device");
    let vol = d.join("t.nrrd");
    ok(&["synth", "torus", "-o", s(&vol), "--size", "16"]);
    let out = d.join("x.ply");
    let o = pss(&[
        "extract",
        s(&vol),
        "--iso",
        "127.5",
        "-o",
        s(&out),
        "--device",
        "no-such-device-xyz",
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("no-such-device-xyz"), "{}", stderr(&o));
    assert!(!out.exists());
}

#[test]
fn auto_falls_back_to_the_cpu_without_a_platform() {
    let d = dir("fallback");
    let vol = d.join("t.nrrd");
    ok(&["synth", "torus", "-o", s(&vol), "--size", "24"]);
    let empty = d.join("no-vendors");
    std::fs::create_dir_all(&empty).unwrap();
    let (out, st) = (d.join("x.ply"), d.join("s.json"));
    let env = [
        ("OCL_ICD_VENDORS", s(&empty)),
        ("OPENCL_VENDOR_PATH", s(&empty)),
    ];
    let o = pss_env(
        &[
            "extract",
            s(&vol),
            "--iso",
            "127.5",
            "-o",
            s(&out),
            "--stats",
            s(&st),
        ],
        &env,
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("CPU"),
        "a notice names the fallback: {}",
        stderr(&o)
    );
    assert_eq!(json(&st)["backend"], "cpu");
    // the same points as the CPU backend chosen by name
    let out2 = d.join("y.ply");
    ok(&[
        "extract",
        s(&vol),
        "--iso",
        "127.5",
        "-o",
        s(&out2),
        "--backend",
        "cpu",
    ]);
    assert_eq!(std::fs::read(&out).unwrap(), std::fs::read(&out2).unwrap());
    // a device named on the command line needs OpenCL: refused, not the CPU
    let out3 = d.join("z.ply");
    let o = pss_env(
        &[
            "extract",
            s(&vol),
            "--iso",
            "127.5",
            "-o",
            s(&out3),
            "--device",
            "pthread",
        ],
        &env,
    );
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("no OpenCL platform"), "{}", stderr(&o));
    assert!(!out3.exists());
    // asking for OpenCL there is refused, not answered by the CPU
    let o = pss_env(
        &[
            "extract",
            s(&vol),
            "--iso",
            "127.5",
            "-o",
            s(&d.join("z.ply")),
            "--backend",
            "opencl",
        ],
        &env,
    );
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(!d.join("z.ply").exists());
}

#[test]
fn an_eye_too_far_for_float32_rays_is_refused() {
    let d = dir("far-eye");
    let cloud = sphere_cloud(&d, 4000);
    let png = d.join("far.png");
    let o = pss(&[
        "render",
        s(&cloud),
        "-o",
        s(&png),
        "--size",
        "16x16",
        "--eye",
        "0,-1e5,0",
        "--fov",
        "0.01",
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("too far for float32 rays"),
        "{}",
        stderr(&o)
    );
    assert!(!png.exists());
    // near enough: rendered, with every pixel on the sphere
    let o = pss(&[
        "render",
        s(&cloud),
        "-o",
        s(&png),
        "--size",
        "16x16",
        "--eye",
        "0,-30,0",
        "--fov",
        "1",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
}

/// The default light follows the eye the user gives: from the side opposite
/// the default camera the sphere is lit, not black (issue 15's target: at
/// most 15% of the hit pixels near-black). With the default view's light
/// kept there, this view was near-black; the headlight now keeps it off
/// black, but it is lit by the headlight alone.
#[test]
fn the_default_light_follows_the_eye() {
    let d = dir("light");
    let cloud = sphere_cloud(&d, 4000);
    let png = d.join("back.png");
    ok(&[
        "render",
        s(&cloud),
        "-o",
        s(&png),
        "--size",
        "64x64",
        "--eye",
        "0,6,1",
        "--target",
        "0,0,0",
    ]);
    let img = image::open(&png).unwrap().to_rgba8();
    let hits: Vec<_> = img.pixels().filter(|p| p[3] > 0).collect();
    assert!(hits.len() > 500, "{} hits", hits.len());
    let dark = hits
        .iter()
        .filter(|p| (p[0] as u32 + p[1] as u32 + p[2] as u32) < 3 * 40)
        .count();
    assert!(
        dark * 100 <= hits.len() * 15,
        "{dark} of {} hit pixels near-black",
        hits.len()
    );
    // the same view with the default view's light (behind the sphere here):
    // the headlight keeps it off black, but it is lit by it alone
    let png2 = d.join("back_old_light.png");
    ok(&[
        "render",
        s(&cloud),
        "-o",
        s(&png2),
        "--size",
        "64x64",
        "--eye",
        "0,6,1",
        "--target",
        "0,0,0",
        "--light",
        "-1.5,-3,3",
    ]);
    let img2 = image::open(&png2).unwrap().to_rgba8();
    let mean = |img: &image::RgbaImage| {
        let hit: Vec<f64> = img
            .pixels()
            .filter(|p| p[3] > 0)
            .map(|p| (p[0] as f64 + p[1] as f64 + p[2] as f64) / 3.0)
            .collect();
        hit.iter().sum::<f64>() / hit.len().max(1) as f64
    };
    let (lit, old) = (mean(&img), mean(&img2));
    assert!(
        lit > 1.4 * old,
        "the light that follows the eye should light the view: mean {lit:.0} against {old:.0} with the old light"
    );
    let dark2 = img2
        .pixels()
        .filter(|p| p[3] > 0 && (p[0] as u32 + p[1] as u32 + p[2] as u32) < 3 * 40)
        .count();
    assert!(
        dark2 * 100 <= hits.len() * 15,
        "the headlight keeps the old light's view off black: {dark2} near-black"
    );
}

/// `--color normal` writes each point's normal as its PLY colour; `--color
/// value` with a colormap spans the colormap on a gradient surface; the
/// flags refuse what they cannot do (a volume's value for a cloud, a
/// colormap for a non-scalar colouring) with exit 2 and no output.
#[test]
fn points_are_coloured_by_normal_or_value() {
    let d = dir("color");
    let cloud = sphere_cloud(&d, 3000);
    let out = d.join("n.ply");
    ok(&["project", s(&cloud), "-o", s(&out), "--color", "normal"]);
    let (n, body) = ply_vertices(&out);
    assert_eq!(body.len(), n * 35);
    for r in body.chunks(35) {
        let f = |k: usize| f32::from_le_bytes(r[4 * k..4 * k + 4].try_into().unwrap());
        for a in 0..3 {
            let want = ((f(3 + a) + 1.0) * 0.5 * 255.0).round();
            assert!(
                (r[28 + a] as f32 - want).abs() <= 1.0,
                "colour {:?} for normal {:?}",
                &r[28..31],
                [f(3), f(4), f(5)]
            );
        }
    }
    // an iso-surface's points sit at the iso-value: mid-range, one grey
    // (0..255 data, iso 127.5); iso 60 darker, iso 200 lighter
    let vol = d.join("s.nrrd");
    ok(&[
        "synth",
        "sphere",
        "-o",
        s(&vol),
        "--size",
        "40",
        "--blur",
        "2",
    ]);
    let mut means = Vec::new();
    for iso in ["60", "127.5", "200"] {
        let out2 = d.join("v.ply");
        ok(&[
            "extract",
            s(&vol),
            "--iso",
            iso,
            "-o",
            s(&out2),
            "--color",
            "value",
            "--colormap",
            "grey",
        ]);
        let (n2, body2) = ply_vertices(&out2);
        let greys: Vec<f64> = body2.chunks(35).map(|r| r[28] as f64).collect();
        assert!(n2 > 1000 && greys.len() == n2);
        let mean = greys.iter().sum::<f64>() / n2 as f64;
        let spread = greys.iter().map(|g| (g - mean).abs()).fold(0.0, f64::max);
        assert!(
            spread < 25.0,
            "iso {iso}: greys spread by {spread} around {mean}"
        );
        assert!(
            body2.chunks(35).all(|r| r[28] == r[29] && r[29] == r[30]),
            "grey"
        );
        means.push(mean);
    }
    assert!(
        means[0] + 40.0 < means[1] && means[1] + 40.0 < means[2],
        "greys {means:?} follow the value"
    );
    for (args, msg) in [
        (
            vec!["project", s(&cloud), "-o", "x.ply", "--color", "value"],
            "samples a volume",
        ),
        (
            vec!["project", s(&cloud), "-o", "x.ply", "--colormap", "magma"],
            "--colormap applies",
        ),
        (
            vec!["project", s(&cloud), "-o", "x.xyz", "--color", "normal"],
            ".xyz has no colour column",
        ),
    ] {
        let o = common::pss(&args);
        assert_eq!(o.status.code(), Some(2), "{args:?}");
        assert!(stderr(&o).contains(msg), "{}", stderr(&o));
    }
    // the text formats with a place for colour carry it (and read it
    // back); .xyz beside them is written without, and said so
    let (obj, off, xyz) = (d.join("n.obj"), d.join("n.off"), d.join("n.xyz"));
    let o = ok(&[
        "convert",
        s(&out),
        "-o",
        s(&obj),
        "-o",
        s(&off),
        "-o",
        s(&xyz),
    ]);
    assert!(
        stderr(&o).contains("the points' colours are not written"),
        "{}",
        stderr(&o)
    );
    let want = pss_io::cloud::read(&out).unwrap().color.unwrap();
    for f in [&obj, &off] {
        let got = pss_io::cloud::read(f).unwrap().color;
        assert_eq!(got.as_ref(), Some(&want), "{}", f.display());
    }
    assert!(std::fs::read_to_string(&off)
        .unwrap()
        .starts_with("CNOFF\n"));
    assert_eq!(pss_io::cloud::read(&xyz).unwrap().color, None);
}

/// `pss mesh CLOUD --stats` writes the mesh's quality: a sphere cloud meshes
/// watertight in one piece (Euler 2), with the implicit mesher's figures.
#[test]
fn mesh_stats_of_a_cloud() {
    let d = dir("mesh_stats");
    let cloud = sphere_cloud(&d, 3000);
    let (out, js) = (d.join("m.ply"), d.join("m.json"));
    ok(&["mesh", s(&cloud), "-o", s(&out), "--stats", s(&js)]);
    let j = json(&js);
    assert_eq!(j["watertight"], true, "{j}");
    assert_eq!(j["components"], 1);
    assert_eq!(j["euler_characteristic"], 2);
    assert_eq!(j["implicit"]["strays"], 0);
    assert!(j["vertices"].as_u64().unwrap() > 1000);
    // the local mesher takes no implicit-mesher flags
    let o = common::pss(&[
        "mesh",
        s(&cloud),
        "-o",
        s(&out),
        "--mesher",
        "local",
        "--cell",
        "2",
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
}

/// `pss completions SHELL` prints a script the shell accepts (bash parses
/// it: `bash -n`), naming every command; `pss man [COMMAND]` prints roff
/// pages that `man -l` could render (the title and every flag of the
/// command), and an unknown command is refused with exit 2.
#[test]
fn completions_and_man_pages() {
    for shell in ["bash", "zsh", "fish", "elvish", "powershell"] {
        let o = ok(&["completions", shell]);
        let text = String::from_utf8_lossy(&o.stdout).to_string();
        for cmd in ["extract", "project", "render", "mesh", "convert", "info"] {
            assert!(text.contains(cmd), "{shell}: no {cmd} in the script");
        }
        if shell == "bash" {
            let d = std::env::temp_dir().join(format!("pss-compl-{}.bash", std::process::id()));
            std::fs::write(&d, &text).unwrap();
            let st = std::process::Command::new("bash")
                .arg("-n")
                .arg(&d)
                .status()
                .unwrap();
            let _ = std::fs::remove_file(&d);
            assert!(st.success(), "bash -n rejects the completion script");
        }
    }
    let root = String::from_utf8_lossy(&ok(&["man"]).stdout).to_string();
    assert!(
        root.starts_with(".ie") || root.contains(".TH pss"),
        "{}",
        &root[..200.min(root.len())]
    );
    let page = String::from_utf8_lossy(&ok(&["man", "extract"]).stdout).to_string();
    assert!(
        page.contains(".TH pss-extract"),
        "{}",
        &page[..200.min(page.len())]
    );
    for flag in ["iso", "gradient", "max\\-memory", "stage"] {
        assert!(
            page.contains(&format!("\\-\\-{flag}")),
            "man extract: no --{flag}"
        );
    }
    let o = pss(&["man", "nope"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("no command \"nope\""), "{}", stderr(&o));
}

/// `-q` leaves standard error silent on a run that succeeds (no progress,
/// no closing line), before or after the command; `-v` adds the run's
/// statistics as JSON; both at once are refused with exit 2.
#[test]
fn quiet_and_verbose() {
    let d = dir("verbosity");
    let vol = d.join("s.nrrd");
    let o = ok(&["-q", "synth", "sphere", "-o", s(&vol), "--size", "24"]);
    assert_eq!(stderr(&o), "", "synth -q");
    let out = d.join("p.ply");
    let o = ok(&["extract", s(&vol), "--iso", "127.5", "-o", s(&out), "-q"]);
    assert_eq!(stderr(&o), "", "extract -q");
    assert!(out.exists());
    let o = ok(&["extract", s(&vol), "--iso", "127.5", "-o", s(&out), "-v"]);
    let e = stderr(&o);
    assert!(
        e.contains("wrote ") && e.contains("\"output_points\""),
        "{e}"
    );
    let o = pss(&["-q", "-v", "info", s(&vol)]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
}

/// A camera given without `--up` gets the help's up: +Z (+Y when the view
/// runs along Z), whatever way the default view would have looked. An
/// object flat in Z (whose default view looks down Z with +Y up) seen from
/// -Y: the image's top rows show its top (larger z). Before, up came out
/// as +X there, the object on its side.
#[test]
fn a_given_eye_takes_the_documented_up() {
    let d = dir("up");
    let cloud = ellipsoid_cloud(&d, 6000, [2.0, 2.0, 0.6]);
    let (png, hits) = (d.join("f.png"), d.join("h.ply"));
    ok(&[
        "render",
        s(&cloud),
        "-o",
        s(&png),
        "--size",
        "64x64",
        "--eye",
        "0,-8,0",
        "--target",
        "0,0,0",
        "--hits",
        s(&hits),
        "-q",
    ]);
    let (_, body) = ply_vertices(&hits);
    let (mut top, mut bottom) = ((0.0f64, 0), (0.0f64, 0));
    for rec in body.chunks_exact(32) {
        let f = |o: usize| f32::from_le_bytes(rec[o..o + 4].try_into().unwrap());
        // px, py: the pixel (ints; py from the top)
        let py = i32::from_le_bytes(rec[28..32].try_into().unwrap());
        let z = f(8) as f64;
        if py < 29 {
            top = (top.0 + z, top.1 + 1);
        } else if py > 35 {
            bottom = (bottom.0 + z, bottom.1 + 1);
        }
    }
    assert!(top.1 > 20 && bottom.1 > 20, "{top:?} {bottom:?}");
    let (zt, zb) = (top.0 / top.1 as f64, bottom.0 / bottom.1 as f64);
    assert!(
        zt > 0.2 && zb < -0.2,
        "top rows at z {zt}, bottom rows at z {zb}: up is not +Z"
    );
}

/// The rows of a text point file (`.xyz`, `.off` after its two header lines,
/// `.obj` as `v` lines), each x y z parsed as float32.
fn text_positions(p: &Path) -> Vec<[f32; 3]> {
    let text = std::fs::read_to_string(p).unwrap();
    let name = p.to_string_lossy().to_lowercase();
    let rows: Vec<&str> = if name.ends_with(".off") {
        let mut l = text.lines();
        assert_eq!(l.next(), Some("NOFF"), "{name}");
        let n: usize = l
            .next()
            .unwrap()
            .split(' ')
            .next()
            .unwrap()
            .parse()
            .unwrap();
        let rows: Vec<&str> = l.collect();
        assert_eq!(rows.len(), n, "{name}: the header's count");
        rows
    } else if name.ends_with(".obj") {
        text.lines().filter_map(|l| l.strip_prefix("v ")).collect()
    } else {
        text.lines().collect()
    };
    rows.iter()
        .map(|r| {
            let v: Vec<f32> = r.split(' ').map(|x| x.parse().unwrap()).collect();
            assert!(
                v.len() >= 3 && v.iter().all(|x| x.is_finite()),
                "{name}: {r}"
            );
            [v[0], v[1], v[2]]
        })
        .collect()
}

#[test]
fn extract_and_project_write_text_points() {
    let d = dir("text-points");
    let vol = d.join("s.nrrd");
    ok(&["synth", "sphere", "-o", s(&vol), "--size", "32"]);
    let (ply, xyz, off, obj) = (
        d.join("a.ply"),
        d.join("a.xyz"),
        d.join("a.off"),
        d.join("a.OBJ"),
    );
    ok(&[
        "extract",
        s(&vol),
        "--iso",
        "127.5",
        "-o",
        s(&ply),
        "-o",
        s(&xyz),
        "-o",
        s(&off),
        "-o",
        s(&obj),
    ]);
    // the PLY's positions, bit for bit, in each text file
    let (n, body) = ply_vertices(&ply);
    assert!(n > 100, "{n} points");
    let rec = body.len() / n;
    let want: Vec<[f32; 3]> = (0..n)
        .map(|i| {
            [0, 1, 2].map(|a| {
                let o = i * rec + 4 * a;
                f32::from_le_bytes(body[o..o + 4].try_into().unwrap())
            })
        })
        .collect();
    for p in [&xyz, &off, &obj] {
        assert_eq!(text_positions(p), want, "{}", p.display());
    }
    let cloud = sphere_cloud(&d, 800);
    let out = d.join("p.xyz");
    let xyzn = d.join("p.xyzn");
    ok(&["project", s(&cloud), "-o", s(&out), "-o", s(&xyzn)]);
    assert_eq!(text_positions(&out).len(), 800);
    assert_eq!(std::fs::read(&out).unwrap(), std::fs::read(&xyzn).unwrap());
    // and read back as a cloud
    ok(&["convert", s(&xyzn), "-o", s(&d.join("back.ply"))]);
    // no spool file is left beside the outputs
    let left: Vec<_> = std::fs::read_dir(&d)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().to_string())
        .filter(|f| f.starts_with('.'))
        .collect();
    assert!(left.is_empty(), "{left:?}");
}

/// `--spacing` and `--origin` replace a file's geometry (they were ignored
/// for every format but raw); `--series` is refused for a non-DICOM input.
#[test]
fn spacing_and_origin_replace_the_files() {
    let d = dir("geometry-flags");
    let vol = d.join("s.nii");
    ok(&["synth", "sphere", "-o", s(&vol), "--size", "24"]);
    let info = |extra: &[&str]| {
        let mut a = vec!["info", s(&vol)];
        a.extend_from_slice(extra);
        String::from_utf8(ok(&a).stdout).unwrap()
    };
    assert!(info(&[]).contains("spacing: 1 1 1"), "{}", info(&[]));
    let got = info(&["--spacing", "0.5,0.5,2", "--origin", "-3,4,5"]);
    assert!(got.contains("spacing: 0.5 0.5 2"), "{got}");
    assert!(got.contains("origin:  -3 4 5"), "{got}");
    // the points follow: the sphere's extent along z is 4x that along x
    let out = d.join("p.xyz");
    ok(&[
        "extract",
        s(&vol),
        "--iso",
        "127.5",
        "--spacing",
        "0.5,0.5,2",
        "-o",
        s(&out),
    ]);
    let rows: Vec<Vec<f64>> = std::fs::read_to_string(&out)
        .unwrap()
        .lines()
        .map(|l| l.split(' ').map(|x| x.parse().unwrap()).collect())
        .collect();
    let extent = |a: usize| {
        let v = rows.iter().map(|r| r[a]);
        v.clone().fold(f64::NEG_INFINITY, f64::max) - v.fold(f64::INFINITY, f64::min)
    };
    let ratio = extent(2) / extent(0);
    assert!((ratio - 4.0).abs() < 0.2, "z/x extent {ratio}");
    let o = pss(&["info", s(&vol), "--series", "1.2.3"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("not DICOM"), "{}", stderr(&o));
    let o = pss(&["info", s(&vol), "--spacing", "1,0,1"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    // on a point cloud they would change nothing: refused, not ignored
    let cloud = sphere_cloud(&d, 400);
    let png = d.join("c.png");
    for flag in [["--spacing", "2,2,2"], ["--series", "1.2.3"]] {
        let mut args = vec!["render", s(&cloud), "-o", s(&png), "--size", "32x32"];
        args.extend_from_slice(&flag);
        let o = pss(&args);
        assert_eq!(o.status.code(), Some(2), "{flag:?}: {}", stderr(&o));
        assert!(stderr(&o).contains("for volumes"), "{}", stderr(&o));
        assert!(!png.exists());
    }
}

/// A tilted planar lidar patch 40 m across at UTM coordinates, written by
/// laspy as `x.las` and `x.laz` (scale 1 mm, 16-bit RGB, classes 2 and 6
/// alternating), point 0 at (500000.123, 4100000.456, 12.789); `x.txt`
/// holds laspy's f64 positions. The plane: z = 12.789 + 0.01 dx + 0.02 dy.
const UTM_PATCH: &str = r#"
import sys, os, numpy as np, laspy
d = sys.argv[1]
rng = np.random.default_rng(3)
n = 800
h = laspy.LasHeader(point_format=3, version="1.2")
h.scales = [0.001] * 3
h.offsets = [500000.0, 4100000.0, 0.0]
l = laspy.LasData(h)
dx = rng.uniform(-20, 20, n); dy = rng.uniform(-20, 20, n)
dx[0], dy[0] = 0.0, 0.0
l.x = 500000.123 + dx; l.y = 4100000.456 + dy
l.z = 12.789 + 0.01 * dx + 0.02 * dy
l.classification = np.where(np.arange(n) % 2 == 0, 2, 6).astype(np.uint8)
l.red = np.full(n, 65535, np.uint16); l.green = np.full(n, 32768, np.uint16); l.blue = np.zeros(n, np.uint16)
l.write(os.path.join(d, "x.las")); l.write(os.path.join(d, "x.laz"))
r = laspy.read(os.path.join(d, "x.las"))
np.savetxt(os.path.join(d, "x.txt"), np.stack([r.x, r.y, r.z], 1), fmt="%.6f")
"#;

fn utm_patch(d: &Path) -> Vec<[f64; 3]> {
    let py = Path::new(env!("CARGO_MANIFEST_DIR")).join("../target/test-venv/bin/python");
    let o = std::process::Command::new(&py)
        .args(["-c", UTM_PATCH, s(d)])
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "laspy failed (scripts/ensure-deps installs laspy, lazrs): {}",
        String::from_utf8_lossy(&o.stderr)
    );
    std::fs::read_to_string(d.join("x.txt"))
        .unwrap()
        .lines()
        .map(|l| {
            let v: Vec<f64> = l.split(' ').map(|t| t.parse().unwrap()).collect();
            [v[0], v[1], v[2]]
        })
        .collect()
}

/// `x y z` (double) and `red green blue` of a binary surfel PLY with double
/// positions, as pss writes for a cloud with an origin.
fn ply_world(p: &Path) -> Vec<([f64; 3], [u8; 3])> {
    let (n, body) = ply_vertices(p);
    let text = String::from_utf8_lossy(&std::fs::read(p).unwrap()).to_string();
    assert!(text.contains("property double x\nproperty double y\nproperty double z\n"));
    let rec = 24 + 16 + 3 + 4;
    assert_eq!(body.len(), n * rec);
    (0..n)
        .map(|i| {
            let r = &body[i * rec..];
            let f = |k: usize| f64::from_le_bytes(r[8 * k..8 * k + 8].try_into().unwrap());
            ([f(0), f(1), f(2)], [r[40], r[41], r[42]])
        })
        .collect()
}

/// The precision of issue 13: a LAS point at (500000.123, 4100000.456,
/// 12.789) with scale 0.001 comes out of `pss convert` (PLY double, text,
/// glTF translation + f32 local) and `pss project` (onto the plane it lies
/// on) within 1 mm, as does every other point; `render --hits` hits the
/// plane within 1 cm in world coordinates (the ray's tolerance, 1e-3 h);
/// `mesh` writes its vertices there too (PLY double, OBJ); `--class` keeps one class and a
/// class the file lacks is refused with one line, writing nothing.
#[test]
fn las_world_coordinates_survive_convert_project_and_render() {
    let d = dir("las-utm");
    let want = utm_patch(&d);
    let (las, laz) = (d.join("x.las"), d.join("x.laz"));
    let (ply, xyz, glb) = (d.join("y.ply"), d.join("y.xyz"), d.join("y.glb"));
    ok(&[
        "convert",
        s(&las),
        "-o",
        s(&ply),
        "-o",
        s(&xyz),
        "-o",
        s(&glb),
    ]);
    let got = ply_world(&ply);
    assert_eq!(got.len(), want.len());
    let worst = |a: &[[f64; 3]], b: &[[f64; 3]]| {
        a.iter()
            .zip(b)
            .map(|(p, q)| (0..3).map(|k| (p[k] - q[k]).abs()).fold(0.0, f64::max))
            .fold(0.0, f64::max)
    };
    let pos: Vec<[f64; 3]> = got.iter().map(|g| g.0).collect();
    assert!(
        worst(&pos, &want) < 1e-3,
        "convert PLY: {} m",
        worst(&pos, &want)
    );
    for k in 0..3 {
        assert!(
            (pos[0][k] - [500000.123, 4100000.456, 12.789][k]).abs() < 1e-3,
            "{:?}",
            pos[0]
        );
    }
    assert_eq!(got[0].1, [255, 128, 0], "16-bit RGB to 8 bits");
    let text: Vec<[f64; 3]> = std::fs::read_to_string(&xyz)
        .unwrap()
        .lines()
        .map(|l| {
            let v: Vec<f64> = l.split(' ').take(3).map(|t| t.parse().unwrap()).collect();
            [v[0], v[1], v[2]]
        })
        .collect();
    assert!(
        worst(&text, &want) < 1e-3,
        "convert XYZ: {} m",
        worst(&text, &want)
    );
    // glTF: node translation (Y-up: x, z, -y) plus the f32 local positions
    let g = std::fs::read(&glb).unwrap();
    let jl = u32::from_le_bytes(g[12..16].try_into().unwrap()) as usize;
    let doc: serde_json::Value = serde_json::from_slice(&g[20..20 + jl]).unwrap();
    let t: Vec<f64> = doc["nodes"][0]["translation"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    let shift = [t[0], -t[2], t[1]];
    let view = &doc["bufferViews"][doc["accessors"][0]["bufferView"].as_u64().unwrap() as usize];
    let bin = &g[20 + jl + 8..];
    let at = view["byteOffset"].as_u64().unwrap_or(0) as usize;
    let local: Vec<[f64; 3]> = (0..want.len())
        .map(|i| {
            [0, 1, 2].map(|k| {
                let o = at + 12 * i + 4 * k;
                shift[k] + f32::from_le_bytes(bin[o..o + 4].try_into().unwrap()) as f64
            })
        })
        .collect();
    assert!(
        worst(&local, &want) < 1e-3,
        "convert glTF: {} m",
        worst(&local, &want)
    );
    // projection onto the PSS of a plane moves every point along the
    // normal, by the file's quantisation (0.5 mm): x and y stay (measured:
    // 14 micrometres), z lands on the plane (0.36 mm)
    let proj = d.join("p.ply");
    ok(&["project", s(&laz), "-o", s(&proj)]);
    let p: Vec<[f64; 3]> = ply_world(&proj).iter().map(|g| g.0).collect();
    assert_eq!(p.len(), want.len());
    for (q, w) in p.iter().zip(&want) {
        let (x, y) = (q[0] - 500000.123, q[1] - 4100000.456);
        let off = q[2] - (12.789 + 0.01 * x + 0.02 * y);
        assert!(
            (q[0] - w[0]).abs() < 1e-3 && (q[1] - w[1]).abs() < 1e-3 && off.abs() < 1e-3,
            "project: {q:?} from {w:?}, {off} m off the plane"
        );
    }
    // ray hits on the plane, in world coordinates
    let (png, hits) = (d.join("r.png"), d.join("hits.ply"));
    ok(&[
        "render",
        s(&las),
        "-o",
        s(&png),
        "--size",
        "64x64",
        "--hits",
        s(&hits),
    ]);
    let bytes = std::fs::read(&hits).unwrap();
    let head = bytes
        .windows(11)
        .position(|w| w == b"end_header\n")
        .unwrap()
        + 11;
    let rec = 24 + 12 + 8;
    let n = (bytes.len() - head) / rec;
    assert!(n > 1000, "{n} hits");
    for i in 0..n {
        let r = &bytes[head + i * rec..];
        let f = |k: usize| f64::from_le_bytes(r[8 * k..8 * k + 8].try_into().unwrap());
        let (x, y, z) = (f(0) - 500000.123, f(1) - 4100000.456, f(2));
        let off = z - (12.789 + 0.01 * x + 0.02 * y);
        // the ray stops within 1e-3 h of the surface (h about 3.5 m here);
        // in f32 world coordinates the steps there would be 0.5 m
        assert!(
            off.abs() < 1e-2 && x.abs() < 25.0 && y.abs() < 25.0,
            "hit {i}: {off} m off the plane at {x}, {y}"
        );
    }
    // the implicit mesh of the patch: vertices in world coordinates, on the
    // plane (measured: 98% within 1 mm, the border's unprojected ones 3.6 mm)
    let (mply, mobj) = (d.join("m.ply"), d.join("m.obj"));
    ok(&["mesh", s(&las), "-o", s(&mply), "-o", s(&mobj)]);
    let bytes = std::fs::read(&mply).unwrap();
    let text = String::from_utf8_lossy(&bytes[..400]).to_string();
    assert!(text.contains("property double x\nproperty double y\nproperty double z\n"));
    let head = bytes
        .windows(11)
        .position(|w| w == b"end_header\n")
        .unwrap()
        + 11;
    let n: usize = text
        .lines()
        .find_map(|l| l.strip_prefix("element vertex "))
        .unwrap()
        .parse()
        .unwrap();
    let offs: Vec<f64> = (0..n)
        .map(|i| {
            // x y z double, normal float, and the cloud's colours (LAS:
            // RGB or intensity) as red green blue
            let rec = if text.contains("property uchar red\n") {
                39
            } else {
                36
            };
            let r = &bytes[head + rec * i..];
            let f = |k: usize| f64::from_le_bytes(r[8 * k..8 * k + 8].try_into().unwrap());
            let (x, y) = (f(0) - 500000.123, f(1) - 4100000.456);
            assert!(
                x.abs() < 25.0 && y.abs() < 25.0,
                "mesh vertex {i} at {x}, {y}"
            );
            (f(2) - (12.789 + 0.01 * x + 0.02 * y)).abs()
        })
        .collect();
    let near = offs.iter().filter(|&&o| o < 1e-3).count();
    assert!(
        offs.iter().all(|&o| o < 1e-2) && near * 100 >= 95 * n,
        "mesh: {near} of {n} within 1 mm"
    );
    let first = std::fs::read_to_string(&mobj).unwrap();
    let v: Vec<f64> = first
        .lines()
        .find_map(|l| l.strip_prefix("v "))
        .unwrap()
        .split(' ')
        .map(|t| t.parse().unwrap())
        .collect();
    assert!(
        (v[0] - 500000.123).abs() < 25.0 && (v[1] - 4100000.456).abs() < 25.0,
        "{v:?}"
    );
    // --class
    let two = d.join("two.ply");
    ok(&["convert", s(&laz), "--class", "2", "-o", s(&two)]);
    assert_eq!(ply_world(&two).len(), want.len() / 2);
    let none = d.join("none.ply");
    let o = pss(&["convert", s(&las), "--class", "9,17", "-o", s(&none)]);
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{e}");
    assert_eq!(e.trim().lines().count(), 1, "{e}");
    assert!(
        e.contains(s(&las)) && e.contains("no points of class 9, 17"),
        "{e}"
    );
    assert!(!none.exists());
    let o = pss(&["convert", s(&ply), "--class", "2", "-o", s(&none)]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("not a LAS/LAZ file"), "{}", stderr(&o));
    let o = pss(&["render", s(&las), "--iso", "1", "-o", s(&png)]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
}

/// `pss info` of a LAS/LAZ file: format, count, scale, offset, bounds on
/// the file's lattice, where the colour comes from, the classes.
#[test]
fn info_of_a_las_file() {
    let d = dir("las-info");
    utm_patch(&d);
    let o = ok(&["info", s(&d.join("x.laz"))]);
    let t = String::from_utf8_lossy(&o.stdout).to_string();
    for want in [
        "format:  LAS 1.2, point format 3 (LAZ)",
        "points:  800",
        "scale:   0.001 0.001 0.001",
        "offset:  500000 4100000 0",
        "colour:  RGB (16-bit)",
        "classes: 2 ground (400), 6 building (400)",
    ] {
        assert!(t.contains(want), "{want:?} in {t}");
    }
    let b = t.lines().find(|l| l.starts_with("bounds:")).unwrap();
    assert!(b.contains(".") && !b.contains("0000000"), "{b}");
    // gzipped, as the readers take it (it was read as a raw volume's name)
    let gz = d.join("y.laz.gz");
    let z = std::process::Command::new("gzip")
        .arg("-c")
        .arg(d.join("x.laz"))
        .output()
        .unwrap();
    std::fs::write(&gz, z.stdout).unwrap();
    let o = ok(&["info", s(&gz)]);
    let tz = String::from_utf8_lossy(&o.stdout).to_string();
    assert!(
        tz.contains("points:  800") && tz.contains("classes: 2 ground (400)"),
        "{tz}"
    );
    // and on standard input, gzipped or not: the same LAS facts
    for bytes in [
        std::fs::read(d.join("x.laz")).unwrap(),
        std::fs::read(&gz).unwrap(),
    ] {
        let o = pss_stdin(&["info", "-"], &bytes);
        let ts = String::from_utf8_lossy(&o.stdout).to_string();
        assert!(
            ts.contains("format:  LAS 1.2, point format 3 (LAZ)") && ts.contains("points:  800"),
            "{ts}{}",
            stderr(&o)
        );
    }
}

/// `pss info` of a point cloud: its points, faces, attributes, bounds and
/// mean spacing (it refused every cloud but LAS/LAZ as "unknown format").
/// A PLY box written here (8 corners, 12 triangles), and an XYZ with normals.
#[test]
fn info_describes_a_point_cloud() {
    let d = dir("info-cloud");
    let off = d.join("box.ply");
    let mut text = String::from("ply\nformat ascii 1.0\nelement vertex 8\nproperty float x\nproperty float y\nproperty float z\nelement face 12\nproperty list uchar int vertex_indices\nend_header\n");
    for i in 0..8 {
        text += &format!("{} {} {}\n", i & 1, (i >> 1) & 1, 2 * ((i >> 2) & 1));
    }
    for q in [
        [0, 1, 3, 2],
        [4, 6, 7, 5],
        [0, 4, 5, 1],
        [2, 3, 7, 6],
        [0, 2, 6, 4],
        [1, 5, 7, 3],
    ] {
        text += &format!(
            "3 {} {} {}\n3 {} {} {}\n",
            q[0], q[1], q[2], q[0], q[2], q[3]
        );
    }
    std::fs::write(&off, text).unwrap();
    let out = String::from_utf8(ok(&["info", s(&off)]).stdout).unwrap();
    assert!(out.contains("points:  8\n"), "{out}");
    assert!(out.contains("faces:   12 triangles"), "{out}");
    assert!(out.contains("holds:   positions\n"), "{out}");
    assert!(out.contains("bounds:  [0, 1] x [0, 1] x [0, 2]"), "{out}");
    assert!(out.contains("size:    1 x 1 x 2"), "{out}");
    assert!(out.contains("spacing: "), "{out}");
    // the same box on standard input: its faces counted too
    let o = pss_stdin(&["info", "-"], &std::fs::read(&off).unwrap());
    let ts = String::from_utf8_lossy(&o.stdout).to_string();
    assert!(
        ts.contains("points:  8\n") && ts.contains("faces:   12 triangles"),
        "{ts}"
    );
    // a face naming a vertex past the last: said, not counted as none
    let bad = d.join("bad_face.ply");
    std::fs::write(
        &bad,
        std::fs::read_to_string(&off)
            .unwrap()
            .replacen("3 0 1 3\n", "3 0 1 9\n", 1),
    )
    .unwrap();
    let out = String::from_utf8(ok(&["info", s(&bad)]).stdout).unwrap();
    assert!(
        out.contains("points:  8\n")
            && out.contains("faces:   not read: face 0 names vertex 9, but there are 8\n"),
        "{out}"
    );
    let j: serde_json::Value =
        serde_json::from_slice(&ok(&["info", "--json", s(&bad)]).stdout).unwrap();
    assert_eq!(j["faces"], 0, "{j}");
    assert!(
        j["faces_error"]
            .as_str()
            .unwrap()
            .contains("names vertex 9"),
        "{j}"
    );
    let xyz = d.join("p.xyz");
    std::fs::write(
        &xyz,
        "0 0 0 0 0 1\n1 0 0 0 0 1\n0 1 0 0 0 1\nnan 0 0 0 0 1\n",
    )
    .unwrap();
    let out = String::from_utf8(ok(&["info", s(&xyz)]).stdout).unwrap();
    assert!(out.contains("points:  3\n"), "{out}");
    assert!(out.contains("dropped: 1 points"), "{out}");
    assert!(out.contains("holds:   positions, normals\n"), "{out}");
    assert!(!out.contains("faces:"), "{out}");
    // a volume's flags do not apply to a cloud
    let o = pss(&["info", s(&xyz), "--dtype", "u8"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    // glTF is written, not read: said so (it listed volume formats only)
    let glb = d.join("x.glb");
    std::fs::write(&glb, b"glTF").unwrap();
    let o = pss(&["info", s(&glb)]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("glTF is an output"), "{}", stderr(&o));
}

/// A scan in UTM coordinates (double PLY, eastings 5e5 m, northings 4.1e6
/// m, a 10 m sphere sampled 0.3 m apart) projects and renders: the reader
/// measures it from its box's centre and the writers put the origin back in
/// f64. Before, every command refused it (float32 world coordinates 0.25-0.5
/// m apart there, more than h/16).
#[test]
fn a_scan_in_utm_coordinates_projects_and_renders() {
    let d = dir("utm");
    let ply = d.join("utm.ply");
    let n = 6000;
    let c = [500_000.0f64, 4_100_000.0, 250.0];
    let mut bytes = format!("ply\nformat binary_little_endian 1.0\nelement vertex {n}\nproperty double x\nproperty double y\nproperty double z\nend_header\n").into_bytes();
    // a Fibonacci sphere of radius 10 m
    for i in 0..n {
        let z = 1.0 - (2 * i + 1) as f64 / n as f64;
        let r = (1.0 - z * z).sqrt();
        let a = i as f64 * 2.399_963_229_728_653;
        for (k, v) in [r * a.cos(), r * a.sin(), z].iter().enumerate() {
            bytes.extend_from_slice(&(c[k] + 10.0 * v).to_le_bytes());
        }
    }
    std::fs::write(&ply, bytes).unwrap();
    let out = d.join("p.xyz");
    let o = ok(&["project", s(&ply), "-o", s(&out)]);
    assert!(!stderr(&o).contains("float32"), "{}", stderr(&o));
    // the same stored as float32: quantised at 0.25-0.5 m by the file, said
    let f32ply = d.join("utm_f32.ply");
    let mut fb = format!("ply\nformat binary_little_endian 1.0\nelement vertex {n}\nproperty float x\nproperty float y\nproperty float z\nend_header\n").into_bytes();
    for i in 0..n {
        let z = 1.0 - (2 * i + 1) as f64 / n as f64;
        let r = (1.0 - z * z).sqrt();
        let a = i as f64 * 2.399_963_229_728_653;
        for (k, v) in [r * a.cos(), r * a.sin(), z].iter().enumerate() {
            fb.extend_from_slice(&((c[k] + 10.0 * v) as f32).to_le_bytes());
        }
    }
    std::fs::write(&f32ply, fb).unwrap();
    let o = pss(&["project", s(&f32ply), "-o", s(&d.join("q.xyz"))]);
    assert!(stderr(&o).contains("stored as float32"), "{}", stderr(&o));
    let text = std::fs::read_to_string(&out).unwrap();
    let mut worst = 0f64;
    for l in text.lines() {
        let v: Vec<f64> = l.split_whitespace().map(|t| t.parse().unwrap()).collect();
        let r = (0..3).map(|k| (v[k] - c[k]).powi(2)).sum::<f64>().sqrt();
        worst = worst.max((r - 10.0).abs());
    }
    assert_eq!(text.lines().count(), n);
    // the spacing is 0.23 m: within a hundredth of it
    assert!(worst < 2e-3, "farthest from the sphere: {worst} m");
    ok(&["render", s(&ply), "-o", s(&d.join("u.png"))]);
}

/// A cloud of a few dozen points (20 on a sphere): each fit takes in most
/// of it and each sample's ball is a good part of its box, so the default
/// camera frames the box grown by the balls (the points' box alone put the
/// eye inside the surface, 94% of the frame drawn); the user is told the
/// surface is rough. A few hundred points get no notice.
#[test]
fn a_cloud_of_a_few_dozen_points_renders_whole_with_a_notice() {
    let d = dir("few-points");
    let png = d.join("few.png");
    let few = sphere_cloud(&d, 20);
    let o = ok(&["render", s(&few), "-o", s(&png), "--size", "64x64"]);
    let e = stderr(&o);
    assert!(e.contains("20 points") && e.contains("rough"), "{e}");
    let img = image::open(&png).unwrap().to_rgba8();
    let c = coverage(&img);
    // drawn, and clear of the frame's border all round
    assert!(
        c.n > 200 && c.size[0] < 60 && c.size[1] < 60,
        "{} px, {:?}",
        c.n,
        c.size
    );
    let many = sphere_cloud(&d, 400);
    let o = ok(&["render", s(&many), "-o", s(&png), "--size", "64x64"]);
    assert!(!stderr(&o).contains("rough"), "{}", stderr(&o));
}

/// `-` reads a cloud from standard input, its format from its content
/// (PLY, gzipped PLY, XYZ, LAS), so commands compose in a pipe with `-o -`;
/// what standard input cannot be read as is one line naming `<stdin>` and
/// exit 2; an output that is the file standard input was redirected from
/// is refused.
#[test]
fn clouds_come_from_standard_input() {
    let d = dir("stdin");
    let xyz = sphere_cloud(&d, 400);
    let text = std::fs::read(&xyz).unwrap();
    // text in, a PLY on standard output
    let o = pss_stdin(&["project", "-", "-o", "-", "-q"], &text);
    assert!(o.status.success(), "{}", stderr(&o));
    let ply = o.stdout;
    assert!(ply.starts_with(b"ply\n"), "{:?}", &ply[..16.min(ply.len())]);
    let head = String::from_utf8_lossy(&ply[..ply.len().min(400)]).to_string();
    assert!(head.contains("element vertex 400"), "{head}");
    // that PLY back in, gzipped, for info: its points
    let gz = std::process::Command::new("gzip")
        .arg("-c")
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .spawn()
        .and_then(|mut c| {
            use std::io::Write;
            c.stdin.take().unwrap().write_all(&ply)?;
            c.wait_with_output()
        })
        .unwrap()
        .stdout;
    let o = pss_stdin(&["info", "-"], &gz);
    assert!(o.status.success(), "{}", stderr(&o));
    let t = String::from_utf8_lossy(&o.stdout).to_string();
    assert!(t.contains("points:  400") && t.contains("normals"), "{t}");
    // OFF with normals (NOFF, as `pss convert` writes it) and a comment first
    let mut off = String::from("# a sphere\nNOFF\n400 0 0\n");
    for l in String::from_utf8_lossy(&text).lines() {
        // the unit sphere's points are their own normals
        let v: Vec<&str> = l.split_whitespace().take(3).collect();
        off += &format!("{} {}\n", v.join(" "), v.join(" "));
    }
    let o = pss_stdin(&["info", "-"], off.as_bytes());
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(String::from_utf8_lossy(&o.stdout).contains("points:  400"));
    // a render from standard input writes its image
    let png = d.join("s.png");
    let o = pss_stdin(
        &["render", "-", "-o", s(&png), "--size", "32x32", "-q"],
        &text,
    );
    assert!(o.status.success() && png.exists(), "{}", stderr(&o));
    // bad streams: one line, exit 2, nothing written
    let out = d.join("bad.ply");
    for (input, why) in [(&b"garbage\n"[..], "columns"), (&b""[..], "empty")] {
        let o = pss_stdin(&["project", "-", "-o", s(&out)], input);
        let e = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{e}");
        assert!(
            e.contains("<stdin>") && e.contains(why) && e.trim().lines().count() == 1,
            "{e}"
        );
        assert!(!out.exists());
    }
    // `< file.ply -o file.ply`: the input would be replaced
    let f = d.join("in.ply");
    std::fs::write(&f, &ply).unwrap();
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_pss"))
        .args(["project", "-", "-o", s(&f)])
        .stdin(std::fs::File::open(&f).unwrap())
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("would overwrite the input"),
        "{}",
        stderr(&o)
    );
    assert_eq!(std::fs::read(&f).unwrap(), ply);
}

/// A sphere whose upper half is sampled 40x more sparsely than its lower
/// half, seen from above: by default the smoothing length grows on the
/// sparse half and the rays hit it; with one h (`--fixed-h`, or a given
/// `--h`) most of them pass between its samples to the dense half behind.
#[test]
fn a_cloud_whose_density_varies_renders_whole_by_default() {
    let d = dir("render-adaptive");
    // one point in 40 of the upper half kept
    let text: String = sphere_lattice(20000)
        .enumerate()
        .filter(|(i, p)| p[2] < 0.0 || i % 40 == 0)
        .map(|(_, [x, y, z])| format!("{x} {y} {z}\n"))
        .collect();
    let cloud = d.join("half.xyz");
    std::fs::write(&cloud, text).unwrap();
    // hits on the upper (sparse) half, all hits, samples whose h grew, stderr
    let run = |name: &str, extra: &[&str]| {
        let (png, hits, stats) = (
            d.join(format!("{name}.png")),
            d.join(format!("{name}.ply")),
            d.join(format!("{name}.json")),
        );
        let mut args = vec![
            "render",
            s(&cloud),
            "-o",
            s(&png),
            "--size",
            "64x64",
            "--eye",
            "0,0,4",
            "--target",
            "0,0,0",
            "--up",
            "0,1,0",
            "--hits",
            s(&hits),
            "--stats",
            s(&stats),
        ];
        args.extend_from_slice(extra);
        let o = ok(&args);
        let (count, body) = ply_vertices(&hits);
        let upper = body
            .chunks_exact(32)
            .filter(|r| f32::from_le_bytes(r[8..12].try_into().unwrap()) > 0.0)
            .count();
        let st = json(&stats);
        (
            upper,
            count,
            st["adaptive_points"].as_u64().unwrap(),
            stderr(&o),
        )
    };
    let (front, all, grown, said) = run("default", &[]);
    let (fixed, _, none, _) = run("fixed", &["--fixed-h"]);
    let (given, _, given_grown, _) = run("given", &["--h", "0.05"]);
    let (again, _, grown_again, _) = run("given-adaptive", &["--h", "0.05", "--adaptive-h"]);
    eprintln!(
        "upper-half hits of {all}: default {front} ({grown} samples grown), --fixed-h {fixed}, --h {given}, --h --adaptive-h {again}"
    );
    assert!(grown > 200 && none == 0 && given_grown == 0 && grown_again > 200);
    assert!(said.contains("--fixed-h keeps one h"), "{said}");
    assert!(
        front * 100 >= all * 99,
        "default: {front} of {all} hits on the near half"
    );
    assert!(
        again * 100 >= all * 97,
        "--h with --adaptive-h: {again} of {all}"
    );
    assert!(fixed * 2 < all, "one h: {fixed} of {all} on the near half");
    assert!(given * 2 < all, "--h: {given} of {all} on the near half");
}

/// A few points far from the object (a cluster 500 radii away, one a
/// million away) do not set the default view: it frames the object, and
/// says what it left out.
#[test]
fn far_outliers_do_not_shrink_the_default_view() {
    let d = dir("far-outliers");
    let mut text: String = sphere_lattice(4000)
        .map(|[x, y, z]| format!("{x} {y} {z}\n"))
        .collect();
    for i in 0..20 {
        let t = i as f64 * 0.3;
        text += &format!("{} {} {}\n", 500.0 + t.cos(), t.sin(), 0.1 * t);
    }
    for (name, extra) in [("cluster", ""), ("million", "1000000 0 0\n1000000 1 0\n")] {
        let cloud = d.join(format!("{name}.xyz"));
        std::fs::write(&cloud, format!("{text}{extra}")).unwrap();
        let (png, stats) = (
            d.join(format!("{name}.png")),
            d.join(format!("{name}.json")),
        );
        let o = ok(&[
            "render",
            s(&cloud),
            "-o",
            s(&png),
            "--size",
            "64x64",
            "--stats",
            s(&stats),
        ]);
        let hits = json(&stats)["hits"].as_u64().unwrap();
        // the unit sphere framed fills a good share of the frame
        assert!(hits > 64 * 64 / 5, "{name}: {hits} hits\n{}", stderr(&o));
        assert!(stderr(&o).contains("left out"), "{}", stderr(&o));
    }
}
