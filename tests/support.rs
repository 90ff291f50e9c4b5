//! Helpers shared by the integration tests: error metrics against analytic
//! surfaces, and the OpenCL runtimes that every parity test runs on.

use pss_core::synth::Spec;
use pss_core::PointSet;

/// RMS and p95 of |signed distance| (in voxel units of `unit`) and the p95
/// normal angle error (degrees) of `pts` against the analytic surface of
/// `spec`. Positions are world coordinates with the volume origin at 0.
pub fn errors(spec: &Spec, pts: &PointSet, unit: f64) -> (f64, f64, f64) {
    let mut d2 = 0.0;
    let mut dists = Vec::with_capacity(pts.len());
    let mut angles = Vec::with_capacity(pts.len());
    for (p, n) in pts.pos.iter().zip(&pts.nrm) {
        let q = [p[0] as f64, p[1] as f64, p[2] as f64];
        let d = spec.signed_distance(q).unwrap() / unit;
        d2 += d * d;
        dists.push(d.abs());
        let t = spec.true_normal(q).unwrap();
        let c = (t[0] * n[0] as f64 + t[1] * n[1] as f64 + t[2] * n[2] as f64).clamp(-1.0, 1.0);
        angles.push(c.acos().to_degrees());
    }
    let rms = (d2 / pts.len().max(1) as f64).sqrt();
    (
        rms,
        percentile(&mut dists, 0.95),
        percentile(&mut angles, 0.95),
    )
}

/// RMS distance (voxel units) of bare points to the analytic surface.
pub fn rms_of(spec: &Spec, pts: &[[f64; 3]], unit: f64) -> f64 {
    let s: f64 = pts
        .iter()
        .map(|p| (spec.signed_distance(*p).unwrap() / unit).powi(2))
        .sum();
    (s / pts.len().max(1) as f64).sqrt()
}

pub fn percentile(v: &mut [f64], q: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(|a, b| a.total_cmp(b));
    v[((v.len() - 1) as f64 * q).round() as usize]
}

/// How many representable f32 lie between `a` and `b` (units in the last
/// place): 0 when they are equal (+0 and -0 too) and for two NaNs,
/// `u32::MAX` for a NaN and a number.
pub fn ulp_diff(a: f32, b: f32) -> u32 {
    match (a.is_nan(), b.is_nan()) {
        (true, true) => return 0,
        (true, false) | (false, true) => return u32::MAX,
        _ => {}
    }
    // the floats in order as integers: -x below +0 by the bits of x
    let key = |x: f32| {
        let b = x.to_bits();
        if b >> 31 == 1 {
            -((b & 0x7fff_ffff) as i64)
        } else {
            b as i64
        }
    };
    (key(a) - key(b)).unsigned_abs().min(u32::MAX as u64) as u32
}

/// Every OpenCL device, each with its program built. Fails (never skips) when
/// there is no platform: the tests need PoCL or a GPU driver.
///
/// The tests run under the settings of production: [`pss_cl::tune_pocl`]
/// (PoCL's `loops` work-group method, a writable PoCL cache), as `pss`
/// sets them at start, once per test binary and before its first platform
/// query (every test reaches OpenCL through here).
pub fn runtimes() -> Vec<pss_cl::Runtime> {
    static TUNE: std::sync::Once = std::sync::Once::new();
    TUNE.call_once(pss_cl::tune_pocl);
    match pss_cl::Runtime::all() {
        Ok(r) if !r.is_empty() => r,
        Ok(_) => panic!("no OpenCL device found: install pocl-opencl-icd (scripts/test does)"),
        Err(e) => panic!("OpenCL required for this test: {e}"),
    }
}

/// The CPU reference, then every OpenCL device ([`runtimes`]).
pub fn backends() -> Vec<pss::Backend> {
    let mut b = vec![pss::Backend::Cpu];
    b.extend(
        runtimes()
            .into_iter()
            .map(|r| pss::Backend::OpenCl(Box::new(r))),
    );
    b
}

/// Params and weights for a small noisy, anisotropic torus (40 x 34 x 44,
/// noise 5%), with `h` (voxels) and the candidate band given.
pub fn torus_case(
    h: Option<f64>,
    band: pss::Band,
) -> (pss_core::Params, pss_core::weights::Weights) {
    use pss_core::synth::Shape;
    let spec = Spec {
        noise: 0.05,
        seed: 11,
        spacing: [1.0, 1.25, 0.8],
        dims: [40, 34, 44],
        ..Spec::cube(Shape::Torus, 40)
    };
    let vol = spec.sample();
    let opts = pss::ExtractOptions {
        surface: pss::SurfaceOpt::Iso(127.5),
        h,
        band,
        ..pss::ExtractOptions::iso(127.5)
    };
    let (params, surface, _) = pss::resolve(&vol, &opts).unwrap();
    (params, pss_core::weights::compute(&vol, surface))
}

/// `name` in the scratch folder `pss-{prefix}-{pid}` under the temp dir
/// (made when missing; `prefix` names the test file).
/// The horse of data/cache (run data/fetch.sh): its mesh (the vertices as a
/// cloud, the faces and their BVH) and the cloud of its vertices thinned
/// `k`-fold as [`pss::truth::thin_half`] does along `axis` (3: everywhere).
pub fn thinned_horse(
    k: usize,
    axis: usize,
) -> (
    pss_core::Cloud,
    Vec<[u32; 3]>,
    pss_core::bvh::TriBvh,
    pss_core::Cloud,
) {
    let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/cache/horse_48485v.ply");
    assert!(p.exists(), "{} missing: run data/fetch.sh", p.display());
    let (full, tri) = pss_io::cloud::read_mesh(&p).unwrap();
    let bvh = pss_core::bvh::TriBvh::new(&full.pos, &tri);
    let cloud = pss_core::Cloud {
        pos: pss::truth::thin_half(&full.pos, k, axis),
        ..Default::default()
    };
    (full, tri, bvh, cloud)
}

pub fn tmp_file(prefix: &str, name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("pss-{prefix}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d.join(name)
}

/// Runs the Khronos glTF-Validator (`tools/gltf-validator/validate.mjs`)
/// on the files: one JSON report per file (its `errors`, `warnings`, ...),
/// after checking that it ran and reported on every file.
pub fn gltf_validator(files: &[std::path::PathBuf]) -> Vec<serde_json::Value> {
    let tool = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../tools/gltf-validator");
    assert!(
        tool.join("node_modules/gltf-validator").exists(),
        "the glTF-Validator is not installed: run scripts/ensure-deps (scripts/test does)"
    );
    let out = std::process::Command::new("node")
        .arg(tool.join("validate.mjs"))
        .args(files)
        .output()
        .expect("node must be installed (scripts/ensure-deps installs it)");
    let text = String::from_utf8_lossy(&out.stdout);
    assert_eq!(text.lines().count(), files.len(), "{text}");
    assert!(
        out.status.success(),
        "{text}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    text.lines()
        .map(|line| serde_json::from_str(line).unwrap())
        .collect()
}

/// A spiral of `n` points on a sphere of radius 3 about (1, 0, -2), with
/// outward normals and radii, qualities and colours that vary along it.
pub fn spiral_points(n: usize) -> PointSet {
    let mut p = PointSet::default();
    for i in 0..n {
        let a = i as f32 * 0.731;
        let z = (i as f32 / n as f32) * 2.0 - 1.0;
        let s = (1.0 - z * z).sqrt();
        let nrm = [s * a.cos(), s * a.sin(), z];
        p.pos
            .push([3.0 * nrm[0] + 1.0, 3.0 * nrm[1], 3.0 * nrm[2] - 2.0]);
        p.nrm.push(nrm);
        p.radius.push(0.05 + 1e-4 * i as f32);
        p.quality.push(i as f32 * 1e-3);
        p.color.push([
            (i * 3 % 256) as u8,
            (i * 11 % 256) as u8,
            (255 - i % 256) as u8,
        ]);
    }
    p
}

/// What the reader tests share: files written by independent writers
/// (Python packages in the test venv) read back and compared bit for bit.
pub mod volumes {
    use pss_core::Volume;
    use std::path::{Path, PathBuf};

    /// An empty scratch folder `pss-{prefix}-{pid}-{name}` under the temp dir.
    pub fn dir(prefix: &str, name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("pss-{prefix}-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    /// The volume `pss_io::read_volume` makes of `p`, or its one-line error.
    pub fn read(p: &Path) -> Result<Volume, String> {
        pss_io::read_volume(p, &Default::default()).map_err(|e| e.to_string())
    }

    pub fn bits(v: &Volume) -> Vec<u32> {
        v.data.iter().map(|x| x.to_bits()).collect()
    }

    /// Same dims, spacing and origin (to 1e-12 and 1e-9 relative) and samples bit for bit.
    pub fn same(a: &Volume, b: &Volume, what: &str) {
        assert_eq!(a.dims, b.dims, "{what}: dims");
        for k in 0..3 {
            assert!(
                (a.spacing[k] - b.spacing[k]).abs() <= 1e-12 * a.spacing[k].abs()
                    && (a.origin[k] - b.origin[k]).abs() <= 1e-9 * (1.0 + a.origin[k].abs()),
                "{what}: geometry {:?} {:?} vs {:?} {:?}",
                a.spacing,
                a.origin,
                b.spacing,
                b.origin
            );
        }
        assert!(bits(a) == bits(b), "{what}: samples differ");
    }

    /// The CPU extraction at `iso` gives the same points, bit for bit, from
    /// `a` as from `b` (and more than 500 of them).
    pub fn same_points(a: &Volume, b: &Volume, iso: f64, what: &str) {
        let opts = pss::ExtractOptions::iso(iso);
        let pts = |v: &Volume| {
            let e = pss::extract(v, &opts, &pss::Backend::Cpu, &|_, _, _| {}).unwrap();
            e.points
                .pos
                .iter()
                .flat_map(|q| q.map(f32::to_bits))
                .collect::<Vec<_>>()
        };
        let (pa, pb) = (pts(a), pts(b));
        assert!(pa.len() > 3 * 500, "{what}: {} points", pa.len() / 3);
        assert!(pa == pb, "{what}: the points differ");
    }

    /// Runs `script` with the test venv's Python and `out` as its argument;
    /// `packages` names what the writer needs, for the failure message.
    pub fn run_python(script: &str, out: &Path, packages: &str) {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
        let python = root.join("target/test-venv/bin/python");
        assert!(
            python.exists(),
            "the test venv is missing: run scripts/ensure-deps (scripts/test does)"
        );
        let o = std::process::Command::new(&python)
            .args(["-c", script, out.to_str().unwrap()])
            .output()
            .unwrap();
        assert!(
            o.status.success(),
            "the Python writer failed (scripts/ensure-deps installs {packages}): {}",
            String::from_utf8_lossy(&o.stderr)
        );
    }
}
