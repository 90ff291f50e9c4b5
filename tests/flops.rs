//! FLOPs counted through the CPU twins (`pss_core::cpu::flops`). A count
//! runs on a thread pool of its own and counts only its threads' work, so
//! twins running at the same time elsewhere (other tests of a binary) do
//! not leak into it (issue 10: the counters were process-global).

use pss_core::candidates::Candidates;
use pss_core::{cpu, weights, Params};

/// Weights, candidates and params for a small noisy, anisotropic torus.
fn case() -> (Params, weights::Weights) {
    pss_tests::torus_case(None, pss::Band::Distance)
}

#[test]
fn flops_are_counted_through_the_twins() {
    // the count is the kernel's: a fixed block per iteration and per voxel
    let (params, w) = case();
    let c = Candidates::build(&w.w, &params);
    let xyz = |v: [f32; 4]| glam::Vec3::new(v[0], v[1], v[2]);
    let (_, one) = cpu::flops::count(|| {
        cpu::predict_one(&c, &params, xyz(w.pos[0]), xyz(w.nrm[0]), w.nrm[0][3])
    });
    let (_, two) = cpu::flops::count(|| {
        cpu::predict_one(&c, &params, xyz(w.pos[0]), xyz(w.nrm[0]), w.nrm[0][3]);
        cpu::predict_one(&c, &params, xyz(w.pos[0]), xyz(w.nrm[0]), w.nrm[0][3]);
    });
    assert!(
        one.useful > cpu::flops::PRED_ITERATION + cpu::flops::FIT_POLY_FIXED,
        "{one:?}"
    );
    assert!(
        one.executed > one.useful,
        "idle lanes are executed: {one:?}"
    );
    assert_eq!(two.executed, 2 * one.executed);
    assert_eq!(two.useful, 2 * one.useful);
    // nothing is counted outside `count`
    let (_, zero) = cpu::flops::count(|| ());
    cpu::predict_one(&c, &params, xyz(w.pos[0]), xyz(w.nrm[0]), w.nrm[0][3]);
    assert_eq!(zero, cpu::flops::Counts::default());
    // twins busy on other threads while a count runs are not counted
    let stop = std::sync::atomic::AtomicBool::new(false);
    let counts = std::thread::scope(|s| {
        for _ in 0..2 {
            s.spawn(|| {
                while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                    cpu::predict_one(&c, &params, xyz(w.pos[1]), xyz(w.nrm[1]), w.nrm[1][3]);
                }
            });
        }
        let counts: Vec<_> = (0..20)
            .map(|_| {
                cpu::flops::count(|| {
                    cpu::predict_one(&c, &params, xyz(w.pos[0]), xyz(w.nrm[0]), w.nrm[0][3])
                })
                .1
            })
            .collect();
        // the busy threads stop before any assertion (the scope waits for them)
        stop.store(true, std::sync::atomic::Ordering::Relaxed);
        counts
    });
    for again in counts {
        assert_eq!(again, one, "work on other threads leaked into the count");
    }
}

/// One count by hand from the kernel's source: `camera_ray` in
/// kernels-cl/render.cl (the integer pixel indices and their conversions
/// not counted):
///
/// ```text
/// x = (2 (pi + 0.5) / W - 1) eye.w u.w       + * / - * *            6
/// y = (1 - 2 (pj + 0.5) / H) eye.w           + * / - *              5
/// w + x u + y v                              3 * 3 * 3 + 3 +       12
/// normalize: dot, sqrt, 3 divides            3 * 2 + sqrt 3 /       9
///                                                          total   32
/// ```
///
/// (The count was 35 until this test.)
#[test]
fn camera_ray_flops_are_the_hand_count() {
    assert_eq!(cpu::flops::CAMERA_RAY, 32);
}

/// One count by hand from the kernel's source: `exp_neg` in
/// kernels-cl/common/pss_math.h (per lane; `select`, the integer work on k
/// and the conversion are not counted, see pss_core::cpu::flops):
///
/// ```text
/// t  = fmax(x * EXP_NEG_LOG2E, -64)          * fmax                 2
/// kf = (t + 12582912) - 12582912             + -                    2
/// f  = t - kf                                -                      1
/// f2 = f * f;  f4 = f2 * f2                  * *                    2
/// a  = 1 + P1 * f                            + *                    2
/// b  = P2 + P3 * f                           + *                    2
/// c  = P4 + P5 * f                           + *                    2
/// p  = (a + f2 * b) + f4 * (c + f2 * P6)     * + * + * +            6
/// p * as_float((k + 127) << 23)              *                      1
///                                                          total   20
/// ```
///
/// (The count was 22 until this test: the polynomial was taken for 16.)
#[test]
fn exp_neg_flops_are_the_hand_count() {
    assert_eq!(cpu::flops::EXP_NEG, 20);
    // and the range fit's lanes count it once each: weight, w d, covariance
    assert_eq!(cpu::flops::FIT_PASS1_LANE, 1 + 20 + 3 + 12);
}
