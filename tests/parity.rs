//! Parity of every kernel with its CPU twin, on every OpenCL device found.
//! Fails (does not skip) when no OpenCL platform exists.

use pss_cl::stages::{self, VolumeStages};
use pss_core::candidates::Candidates;
use pss_core::weights;
use pss_core::{cpu, params_layout, Params};
use pss_tests::{runtimes, ulp_diff};

/// Weights, candidates and params for a small noisy, anisotropic torus.
fn case() -> (Params, weights::Weights) {
    case_with(None)
}

fn case_with(h: Option<f64>) -> (Params, weights::Weights) {
    case_in_band(h, pss::Band::Distance)
}

fn case_in_band(h: Option<f64>, band: pss::Band) -> (Params, weights::Weights) {
    pss_tests::torus_case(h, band)
}

/// How far an OpenCL device other than PoCL may be from the CPU twin, per
/// item, in ULPs ([`item_ulps`]): 2^12 is 4e-4 voxel at coordinates of 8 to
/// 16 voxels and 1e-3 on a normal's components. OpenCL lets division and
/// sqrt round within 2.5 and 3 ULPs (no fused multiply-adds: the kernels
/// turn FP_CONTRACT off), and the inverse power steps and the Cholesky
/// solves amplify that. Not yet measured on a GPU (none at hand): widen it
/// there with the worst item's numbers this prints, not by a share of items.
const DEVICE_ULPS: u32 = 1 << 12;

/// The ULPs between two items of a stage's output: positions xyz as they
/// are (voxel units, away from 0 inside the volume), the distance moved (w)
/// offset by `h` and the normal's components offset by 2 (counted in ULPs of
/// `h` and of 2, not of their own magnitude near 0); the normal's w is the
/// validity flag, compared apart.
fn item_ulps(h: f32, (ap, an): (&[f32; 4], &[f32; 4]), (bp, bn): (&[f32; 4], &[f32; 4])) -> u32 {
    let p = (0..3).map(|a| ulp_diff(ap[a], bp[a]));
    let w = ulp_diff(h + ap[3], h + bp[3]);
    let n = (0..3).map(|a| ulp_diff(2.0 + an[a], 2.0 + bn[a]));
    p.chain(n).fold(w, u32::max)
}

/// Compares two stage outputs item by item and reports the worst item: bit
/// for bit on PoCL, within [`DEVICE_ULPS`] per item elsewhere.
fn compare(
    name: &str,
    device: &str,
    h: f32,
    (cp, cn): (&[[f32; 4]], &[[f32; 4]]),
    (gp, gn): (&[[f32; 4]], &[[f32; 4]]),
) {
    let n = cp.len();
    assert!(gp.len() == n && cn.len() == n && gn.len() == n);
    let mut flag_mismatch = 0;
    let mut worst = (0u32, 0usize);
    for i in 0..n {
        if cn[i][3] != gn[i][3] {
            flag_mismatch += 1;
            continue;
        }
        if cn[i][3] == 0.0 {
            continue;
        }
        assert!(
            !gp[i].iter().chain(&gn[i]).any(|x| x.is_nan()),
            "{name} on {device}: NaN at item {i}: cpu {:?} gpu {:?}",
            cp[i],
            gp[i]
        );
        let u = item_ulps(h, (&cp[i], &cn[i]), (&gp[i], &gn[i]));
        if u > worst.0 {
            worst = (u, i);
        }
    }
    let (u, i) = worst;
    let bits = |v: &[f32; 4]| v.map(f32::to_bits);
    let not_bits = (0..n)
        .filter(|&i| bits(&cp[i]) != bits(&gp[i]) || bits(&cn[i]) != bits(&gn[i]))
        .count();
    eprintln!("{name} on {device}: {n} items, {flag_mismatch} validity mismatches, worst {u} ULPs at {i}, {not_bits} not bit-identical");
    // the twins repeat the kernels' operations and summation order: on PoCL
    // (no fused multiply-adds, correctly rounded sqrt and division) every
    // item is the same bit for bit
    if device.contains("Portable Computing Language") {
        assert_eq!(
            not_bits, 0,
            "{name} on {device}: {not_bits} of {n} items not bit-identical to the CPU twin"
        );
    }
    assert_eq!(
        flag_mismatch, 0,
        "{name} on {device}: {flag_mismatch} of {n} items valid on one side only"
    );
    assert!(
        u <= DEVICE_ULPS,
        "{name} on {device}: item {i}: cpu p {:?} n {:?} vs opencl p {:?} n {:?}: {u} ULPs > {DEVICE_ULPS}",
        cp[i],
        cn[i],
        gp[i],
        gn[i]
    );
}

/// Off PoCL, [`compare`] takes items within [`DEVICE_ULPS`] and refuses one
/// item beyond, or one item valid on one side only.
#[test]
fn compare_bounds_every_item_in_ulps_off_pocl() {
    let h = 2.0;
    let cp: Vec<[f32; 4]> = (0..100)
        .map(|i| [3.0 + i as f32 * 0.37, 7.5, 20.0, 0.01])
        .collect();
    let cn: Vec<[f32; 4]> = (0..100).map(|_| [0.0, 0.6, -0.8, 1.0]).collect();
    // `u` ULPs up on component `a` of item 17
    let moved = |v: &[[f32; 4]], a: usize, u: u32| {
        let mut v = v.to_vec();
        v[17][a] = f32::from_bits(v[17][a].to_bits() + u);
        v
    };
    let run = |gp: &[[f32; 4]], gn: &[[f32; 4]]| {
        std::panic::catch_unwind(|| compare("test", "a GPU", h, (&cp, &cn), (gp, gn))).is_ok()
    };
    assert!(run(&cp, &cn), "the same items");
    assert!(run(&moved(&cp, 0, DEVICE_ULPS), &cn), "at the bound");
    assert!(
        !run(&moved(&cp, 0, DEVICE_ULPS + 1), &cn),
        "a position beyond it"
    );
    // a normal component near 0 counts in ULPs of 2: 2^-22 off is 1 of them
    let mut gn = cn.clone();
    gn[17][0] = 2f32.powi(-22) * DEVICE_ULPS as f32;
    assert!(run(&cp, &gn), "a normal at the bound");
    gn[17][0] *= 1.01;
    assert!(!run(&cp, &gn), "a normal beyond it");
    let mut gn = cn.clone();
    gn[42][3] = 0.0;
    assert!(!run(&cp, &gn), "one item valid on one side only");
    // and on PoCL, one ULP is too many
    let pocl = std::panic::catch_unwind(|| {
        compare(
            "test",
            "Portable Computing Language / cpu",
            h,
            (&cp, &cn),
            (&moved(&cp, 1, 1), &cn),
        )
    });
    assert!(pocl.is_err(), "PoCL must be bit for bit");
}

/// [`ulp_diff`] counts the floats between two values.
#[test]
fn ulps_count_the_floats_between() {
    let next = |x: f32| f32::from_bits(x.to_bits() + 1);
    assert_eq!(ulp_diff(1.0, 1.0), 0);
    assert_eq!(ulp_diff(0.0, -0.0), 0);
    assert_eq!(ulp_diff(1.0, next(1.0)), 1);
    assert_eq!(ulp_diff(next(1.0), 1.0), 1);
    assert_eq!(ulp_diff(1.0, next(next(1.0))), 2);
    // across 0: the smallest subnormals on either side are 2 apart
    assert_eq!(ulp_diff(-f32::from_bits(1), f32::from_bits(1)), 2);
    assert_eq!(ulp_diff(1.0, 2.0), 1 << 23);
    assert_eq!(ulp_diff(f32::MAX, f32::INFINITY), 1);
    assert_eq!(ulp_diff(f32::NAN, -f32::NAN), 0, "two NaNs agree");
    assert_eq!(ulp_diff(f32::NAN, 1.0), u32::MAX);
    assert_eq!(ulp_diff(f32::NEG_INFINITY, f32::INFINITY), 2 * 0x7f80_0000);
}

#[test]
fn layout_params() {
    for rt in runtimes() {
        let dev = stages::layout::<11>(&rt, "layout").unwrap();
        assert_eq!(
            dev,
            params_layout(),
            "Params layout differs on {}: device {dev:?} host {:?}",
            rt.info.label(),
            params_layout()
        );
    }
}

/// The tests run under the settings `pss` runs with: `runtimes` applies
/// [`pss_cl::tune_pocl`] before the first platform query, so even a plain
/// `cargo test` runs PoCL's `loops` work-group method (unless the caller
/// chose one).
#[test]
fn the_tests_run_under_the_production_pocl_settings() {
    let chosen = std::env::var_os("POCL_WORK_GROUP_METHOD");
    let rts = runtimes();
    assert!(!rts.is_empty());
    let now = std::env::var_os("POCL_WORK_GROUP_METHOD");
    match chosen {
        Some(c) => assert_eq!(now, Some(c), "the caller's choice is kept"),
        None => assert_eq!(
            now.as_deref(),
            Some(std::ffi::OsStr::new("loops")),
            "runtimes() must call pss_cl::tune_pocl"
        ),
    }
}

#[test]
fn parity_predictor() {
    let (params, w) = case();
    let c = Candidates::build(&w.w, &params);
    let n = w.pos.len().min(stages::CHUNK);
    let mut cp = vec![[0f32; 4]; n];
    let mut cn = vec![[0f32; 4]; n];
    cpu::predictor(&c, &params, &w.pos[..n], &w.nrm[..n], &mut cp, &mut cn);
    assert!(
        cn.iter().filter(|m| m[3] == 1.0).count() * 10 > n * 9,
        "most predictor items must be valid"
    );
    // each device as the kernels build there, and built portably (no
    // target builtins: the code other devices run)
    let all = runtimes()
        .into_iter()
        .flat_map(|rt| {
            let portable = rt.portable().unwrap();
            [rt, portable]
        })
        .collect::<Vec<_>>();
    for (at, rt) in all.iter().enumerate() {
        let st = VolumeStages::new(rt, &params, &c).unwrap();
        let mut gp = vec![[0f32; 4]; n];
        let mut gn = vec![[0f32; 4]; n];
        st.predictor(&w.pos[..n], &w.nrm[..n], &mut gp, &mut gn)
            .unwrap();
        let build = if at % 2 == 0 { "" } else { " (portable build)" };
        compare(
            "predictor",
            &format!("{}{build}", rt.info.label()),
            params.h,
            (&cp, &cn),
            (&gp, &gn),
        );
    }
}

#[test]
fn parity_corrector() {
    corrector_case(case());
}

/// Neighbourhoods too big to gather into private memory at once: every
/// pass gathers them again, MAX_NB at a time.
#[test]
fn parity_corrector_large_neighbourhoods() {
    let (params, w) = case_with(Some(5.0));
    let c = Candidates::build(&w.w, &params);
    let chunked = w.pos.iter().take(400).filter(|q| {
        let s = glam::Vec3::new(q[0], q[1], q[2]);
        !cpu::corrector::Hood::gather(&c, &params, s).fits
    });
    let chunked = chunked.count();
    assert!(
        chunked > 100,
        "the case must exercise the chunked gathering ({chunked} of 400)"
    );
    corrector_case((params, w));
}

fn corrector_case((params, w): (Params, weights::Weights)) {
    let c = Candidates::build(&w.w, &params);
    let n = w.pos.len().min(stages::CHUNK);
    // the corrector starts from the CPU predictor's points, for both sides
    let mut sp = vec![[0f32; 4]; n];
    let mut sn = vec![[0f32; 4]; n];
    cpu::predictor(&c, &params, &w.pos[..n], &w.nrm[..n], &mut sp, &mut sn);
    let (sp, sn): (Vec<_>, Vec<_>) = sp.into_iter().zip(sn).filter(|(_, m)| m[3] == 1.0).unzip();
    let n = sp.len();
    let mut cp = vec![[0f32; 4]; n];
    let mut cn = vec![[0f32; 4]; n];
    cpu::corrector(&c, &params, &sp, &sn, &mut cp, &mut cn);
    for rt in runtimes() {
        let st = VolumeStages::new(&rt, &params, &c).unwrap();
        let mut gp = vec![[0f32; 4]; n];
        let mut gn = vec![[0f32; 4]; n];
        st.corrector(&sp, &sn, &mut gp, &mut gn).unwrap();
        compare(
            "corrector",
            &rt.info.label(),
            params.h,
            (&cp, &cn),
            (&gp, &gn),
        );
    }
}

#[test]
fn a_build_error_names_the_device_and_shows_the_log() {
    for rt in runtimes() {
        let e = rt
            .compile("__kernel void broken(__global float* x) { x[0] = undeclared_name; }")
            .unwrap_err()
            .to_string();
        assert!(e.contains(&rt.info.name), "{e}");
        assert!(
            e.contains("undeclared_name"),
            "the compiler log must be in the error: {e}"
        );
        // and the embedded program itself builds
        rt.compile(&pss_cl::program_source()).unwrap();
    }
}

#[test]
fn parity_fma_peak() {
    // fma is correctly rounded on every OpenCL device and in Rust: bit-exact
    let (items, rounds) = (1000, 300);
    let mut want = vec![[0f32; 4]; items];
    cpu::peak::fma_peak(&mut want, rounds);
    assert!(
        want.iter().flatten().all(|v| v.is_finite() && *v > 0.0),
        "the chains stay finite"
    );
    for rt in runtimes() {
        let (got, secs) = stages::fma_peak(&rt, items, rounds).unwrap();
        assert!(secs > 0.0);
        for i in 0..items {
            assert_eq!(
                got[i].map(f32::to_bits),
                want[i].map(f32::to_bits),
                "item {i} on {}",
                rt.info.label()
            );
        }
    }
}

/// The constants the kernels share with their twins are written once, in
/// Rust, and `#define`d at the head of the program: no kernel file defines
/// one by hand (issue 10), and every one is used by some kernel file.
#[test]
fn shared_constants_are_single_sourced() {
    let shared = pss_cl::source::shared_constants();
    for (name, value) in &shared {
        let mut used = false;
        for (file, text) in pss_cl::source::files() {
            for (k, line) in text.lines().enumerate() {
                let t: Vec<&str> = line.split_whitespace().collect();
                assert!(
                    !(t.first() == Some(&"#define") && t.get(1) == Some(name)),
                    "kernels-cl/{file}:{}: {name} is defined by hand; it comes from Rust ({value})",
                    k + 1
                );
                used |= !line.trim_start().starts_with("//")
                    && line
                        .split(|c: char| !(c.is_alphanumeric() || c == '_'))
                        .any(|w| w == *name);
            }
        }
        assert!(
            used,
            "{name} is passed to the kernels but no kernel uses it"
        );
    }
    // nor does a kernel file write a shared float by hand under another
    // spelling (`1.44269504f` for EXP_NEG_LOG2E = 1.442695e0f): no float
    // literal in kernels-cl/ has the bits of a shared float constant of 4 or
    // more significant digits (shorter ones, as 0.8f or 3.f, occur by chance)
    let floats: Vec<(&str, u32)> = shared
        .iter()
        .filter_map(|(name, value)| {
            let number = value.strip_suffix('f')?;
            let digits = number.split('e').next()?;
            let significant = digits.trim_start_matches(['-', '0', '.']).replace('.', "");
            let x = number.parse::<f32>().ok()?;
            (significant.len() >= 4).then_some((*name, x.to_bits()))
        })
        .collect();
    assert!(
        floats.iter().any(|(n, _)| *n == "EXP_NEG_P1"),
        "the exp_neg coefficients are checked"
    );
    for (file, text) in pss_cl::source::files() {
        for (k, line) in text.lines().enumerate() {
            for lit in float_literals(line) {
                let Ok(x) = lit.trim_end_matches(['f', 'F']).parse::<f32>() else {
                    continue;
                };
                for (name, bits) in &floats {
                    assert!(
                        x.to_bits() != *bits,
                        "kernels-cl/{file}:{}: {lit} is {name} written by hand; use the name (it comes from Rust)",
                        k + 1
                    );
                }
            }
        }
    }
    let src = pss_cl::source::program_source();
    assert!(src.starts_with("#line 1"), "the constants come first");
    for (name, value) in &shared {
        assert!(src.contains(&format!("#define {name} {value}\n")), "{name}");
    }
}

/// The decimal float literals of a line of C (`1.f`, `.5`, `6.93e-1f`; not
/// hexadecimal ones, nor digits inside identifiers).
fn float_literals(line: &str) -> Vec<&str> {
    let b = line.as_bytes();
    let mut out = Vec::new();
    let mut i = 0;
    while i < b.len() {
        let starts =
            b[i].is_ascii_digit() || (b[i] == b'.' && b.get(i + 1).is_some_and(u8::is_ascii_digit));
        let inside_word = i > 0 && (b[i - 1].is_ascii_alphanumeric() || b[i - 1] == b'_');
        if !starts || inside_word {
            i += 1;
            continue;
        }
        let start = i;
        if b[i] == b'0' && matches!(b.get(i + 1), Some(b'x' | b'X')) {
            // digits, a point and a binary exponent (`0x1p-3f`)
            while i < b.len()
                && (b[i].is_ascii_alphanumeric()
                    || b[i] == b'.'
                    || (matches!(b[i], b'+' | b'-') && matches!(b[i - 1], b'p' | b'P')))
            {
                i += 1;
            }
            continue;
        }
        while i < b.len() && (b[i].is_ascii_digit() || b[i] == b'.') {
            i += 1;
        }
        if i < b.len() && matches!(b[i], b'e' | b'E') {
            let mut j = i + 1;
            if j < b.len() && matches!(b[j], b'+' | b'-') {
                j += 1;
            }
            if j < b.len() && b[j].is_ascii_digit() {
                i = j;
                while i < b.len() && b[i].is_ascii_digit() {
                    i += 1;
                }
            }
        }
        if i < b.len() && matches!(b[i], b'f' | b'F') {
            i += 1;
        }
        out.push(&line[start..i]);
    }
    out
}

#[test]
fn float_literals_are_found() {
    assert_eq!(
        float_literals("x * 1.44269504f + .5f - 2 * a1.y + 6.931e-1f*f4 + 0x1p-3f + 1e6f + 3."),
        ["1.44269504f", ".5f", "2", "6.931e-1f", "1e6f", "3."]
    );
}

/// The inputs of the math probe: 384 items of 16 floats, uniform in [-1, 1]
/// times a scale that cycles through 1, 3, 0.1, 0 (all zero), 1e-20, 1e-39
/// (subnormal), 1e15, 1e30 and -7; `exp_neg`'s lanes (0..8) kept in its
/// domain (x <= 0, some up to 88); the first 40 items' lanes are edge cases
/// of `exp_neg` (0, -0, subnormals, the cut at -64 ln 2, -inf, NaN, ..).
fn math_probe_inputs() -> Vec<f32> {
    use cpu::math_probe::MATH_PROBE_IN;
    const SCALES: [f32; 9] = [1.0, 3.0, 0.1, 0.0, 1e-20, 1e-39, 1e15, 1e30, -7.0];
    const EDGES: [f32; 40] = [
        0.0,
        -0.0,
        -1e-45,
        -1e-38,
        -1e-7,
        -0.25,
        -0.5,
        -std::f32::consts::LN_2,
        -1.0,
        -2.5,
        -10.0,
        -30.0,
        -44.3,
        -44.36,
        -44.361_42,
        -44.4,
        -44.5,
        -60.0,
        -87.3,
        -88.8,
        -100.0,
        -1e10,
        -1e30,
        -f32::MAX,
        f32::NEG_INFINITY,
        f32::NAN,
        1e-7,
        0.5,
        1.0,
        10.0,
        44.0,
        80.0,
        88.0,
        88.7,
        -3.0e-3,
        -0.693,
        -1.5,
        -5.0,
        -17.5,
        -40.0,
    ];
    let mut state = 0x2545_f491_4f6c_dd1du64;
    let mut uniform = || {
        // xorshift64*: 24 bits to [-1, 1]
        state ^= state >> 12;
        state ^= state << 25;
        state ^= state >> 27;
        let r = state.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 40;
        r as f32 / (1u32 << 23) as f32 - 1.0
    };
    let items = 384;
    let mut x = Vec::with_capacity(items * MATH_PROBE_IN);
    for i in 0..items {
        let scale = SCALES[i % SCALES.len()];
        for k in 0..MATH_PROBE_IN {
            let mut v = uniform() * scale;
            if k < 8 {
                v = if i < EDGES.len() {
                    EDGES[(i + 7 * k) % EDGES.len()]
                } else if i % 5 == 0 {
                    v.abs().min(88.0)
                } else {
                    -v.abs()
                };
            }
            x.push(v);
        }
    }
    x
}

/// The shared math (exp_neg, inverse_power, the Cholesky solvers of the
/// fits, ray_poly, dbrent) on a few hundred varied inputs through the
/// `math_probe` kernel and its twin: the same bits on PoCL, within a bound
/// in ULPs elsewhere (exp_neg, with no division or sqrt, within 2; the rest,
/// where a device's 2.5 ULP division and 3 ULP sqrt meet ill-conditioned
/// systems, within 2^16 ULPs of each group's largest value, and the same
/// flags).
#[test]
fn parity_math_probe() {
    use cpu::math_probe::{MATH_PROBE_IN, MATH_PROBE_OUT};
    let x = math_probe_inputs();
    let n = x.len() / MATH_PROBE_IN;
    let params = Params {
        h: 1.5,
        a1: 0.25,
        b: 3.0,
        eps_t: 1e-4,
        ..Default::default()
    };
    let mut want = vec![0f32; n * MATH_PROBE_OUT];
    cpu::math_probe(&x, &params, &mut want);
    let at = |v: &[f32], i: usize, k: usize| v[i * MATH_PROBE_OUT + k];
    // the probe reaches the functions' branches: results and refusals
    for (flag, what) in [
        (12, "inverse_power"),
        (17, "poly4_solve"),
        (28, "sym10_solve"),
        (38, "sym9_solve"),
    ] {
        let ok = (0..n).filter(|&i| at(&want, i, flag) == 1.0).count();
        assert!(ok > n / 4 && ok < n, "{what}: {ok} of {n} items solved");
    }
    let hits = (0..n).filter(|&i| at(&want, i, 41).is_finite()).count();
    assert!(hits > n / 10 && hits < n, "ray_poly: {hits} of {n} hits");
    let moved = (0..n).filter(|&i| at(&want, i, 42) != 0.0).count();
    assert!(moved > n / 4, "dbrent: {moved} of {n} moved");
    // (first output, count, flag) of each group of outputs
    let groups: [(usize, usize, Option<usize>); 8] = [
        (0, 9, None),
        (9, 3, Some(12)),
        (13, 4, Some(17)),
        (18, 10, Some(28)),
        (29, 9, Some(38)),
        (39, 2, None),
        (41, 1, None),
        (42, 1, None),
    ];
    for rt in runtimes() {
        let dev = rt.info.label();
        let got = stages::math_probe(&rt, &params, &x).unwrap();
        assert_eq!(got.len(), want.len());
        let what = |k: usize| match k {
            0..=8 => "exp_neg",
            9..=12 => "inverse_power",
            13..=17 => "poly4_solve",
            18..=28 => "sym10_solve",
            29..=38 => "sym9_solve",
            39 | 40 => "ray_poly_roots",
            41 => "ray_poly",
            _ => "dbrent",
        };
        if rt.info.is_pocl() {
            // bit for bit, but a NaN is any NaN: IEEE 754 and OpenCL leave
            // its sign and payload to the implementation, and which of two
            // NaN operands an add or fmin passes on follows the compiler's
            // operand order (ray_poly_roots' two roots of an infinite ray
            // are NaNs of either sign, in either order)
            let pairs = || (0..n).flat_map(|i| (0..MATH_PROBE_OUT).map(move |k| (i, k)));
            let bits = |i: usize, k: usize| (at(&got, i, k).to_bits(), at(&want, i, k).to_bits());
            let nans = pairs()
                .filter(|&(i, k)| {
                    bits(i, k).0 != bits(i, k).1
                        && at(&got, i, k).is_nan()
                        && at(&want, i, k).is_nan()
                })
                .count();
            let differ: Vec<(usize, usize)> = pairs()
                .filter(|&(i, k)| {
                    bits(i, k).0 != bits(i, k).1
                        && !(at(&got, i, k).is_nan() && at(&want, i, k).is_nan())
                })
                .collect();
            eprintln!("math_probe on {dev}: {} of {} outputs not bit-identical, {nans} NaNs of another sign", differ.len(), want.len());
            if let Some(&(i, k)) = differ.first() {
                panic!(
                    "{dev}: {} outputs differ from the twin; first item {i} output {k} ({}): device {:e} ({:#x}) twin {:e} ({:#x}), inputs {:?}",
                    differ.len(),
                    what(k),
                    at(&got, i, k),
                    at(&got, i, k).to_bits(),
                    at(&want, i, k),
                    at(&want, i, k).to_bits(),
                    &x[i * MATH_PROBE_IN..(i + 1) * MATH_PROBE_IN]
                );
            }
            continue;
        }
        for i in 0..n {
            for &(first, len, flag) in &groups {
                if let Some(f) = flag {
                    assert_eq!(
                        at(&got, i, f),
                        at(&want, i, f),
                        "{dev}: item {i}: {} flag",
                        what(f)
                    );
                }
                let bound = if first == 0 { 2.0 } else { (1u32 << 16) as f32 };
                let scale = (first..first + len)
                    .map(|k| at(&want, i, k).abs())
                    .filter(|v| v.is_finite())
                    .fold(f32::MIN_POSITIVE, f32::max);
                let ulp = f32::from_bits(scale.to_bits() + 1) - scale;
                for k in first..first + len {
                    let (g, w) = (at(&got, i, k), at(&want, i, k));
                    let ulps = if g.is_finite() && w.is_finite() {
                        ((g - w).abs() / ulp).max(0.0).min(ulp_diff(g, w) as f32)
                    } else {
                        ulp_diff(g, w) as f32
                    };
                    assert!(
                        ulps <= bound,
                        "{dev}: item {i} output {k} ({}): device {g:e} twin {w:e}: {ulps} ULPs > {bound}",
                        what(k)
                    );
                }
            }
        }
    }
}
