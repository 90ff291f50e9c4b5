//! FLOPs counted through the CPU twins (`pss_core::cpu::flops`). The
//! counters are process-global, so this test has a binary of its own: no
//! other test's twins can run while it counts (issue 10: it shared one with
//! the parity tests, whose work a machine with more cores could count).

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
    let (_, one) =
        cpu::flops::count(|| cpu::predict_one(&c, &params, xyz(w.pos[0]), xyz(w.nrm[0])));
    let (_, two) = cpu::flops::count(|| {
        cpu::predict_one(&c, &params, xyz(w.pos[0]), xyz(w.nrm[0]));
        cpu::predict_one(&c, &params, xyz(w.pos[0]), xyz(w.nrm[0]));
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
    cpu::predict_one(&c, &params, xyz(w.pos[0]), xyz(w.nrm[0]));
    assert_eq!(zero, cpu::flops::Counts::default());
}
