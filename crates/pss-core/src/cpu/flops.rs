//! FLOPs counted from the kernels, through their CPU twins: each twin adds,
//! at the place where the kernel runs a block of code, the number of
//! floating-point operations the kernel's source performs there (each add,
//! subtract, multiply, divide, `fmin`/`fmax` and library `sqrt`/`exp` is one;
//! comparisons, selects and integer work are not counted; a float8 step
//! counts all 8 lanes, since the device executes them). The twins run the
//! same blocks the same number of times as the kernels (the parity tests
//! check that they compute the same), so a counted twin run gives the
//! kernel's FLOPs per item. Counting is off except on the threads of a
//! [`count`] call: its closure runs in a thread pool of its own, whose
//! threads alone add to the counts, so twins running at the same time on
//! other threads (other tests of the same binary) are not counted.

use std::cell::Cell;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Mutex;

thread_local! {
    /// Set on the threads of the running [`count`]'s pool.
    static COUNTING: Cell<bool> = const { Cell::new(false) };
}
/// One [`count`] at a time: the totals are shared by its pool's threads.
static LOCK: Mutex<()> = Mutex::new(());
static EXECUTED: AtomicU64 = AtomicU64::new(0);
static USEFUL: AtomicU64 = AtomicU64::new(0);

#[inline(always)]
fn counting() -> bool {
    COUNTING.with(|c| c.get())
}

/// Operations counted by [`count`]: `executed` counts every lane of a float8
/// step (the device runs them all); `useful` only the lanes that hold a
/// neighbour, what an implementation without idle lanes would spend.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Counts {
    pub executed: u64,
    pub useful: u64,
}

/// Adds `n` operations of scalar code when counting is on.
#[inline(always)]
pub fn add(n: u64) {
    if counting() {
        EXECUTED.fetch_add(n, Ordering::Relaxed);
        USEFUL.fetch_add(n, Ordering::Relaxed);
    }
}

/// Adds a float8 step of `per_lane` operations per lane, `active` lanes of
/// which hold a neighbour.
#[inline(always)]
pub fn add_lanes(per_lane: u64, active: u64) {
    if counting() {
        EXECUTED.fetch_add(8 * per_lane, Ordering::Relaxed);
        USEFUL.fetch_add(active * per_lane, Ordering::Relaxed);
    }
}

/// Runs `f` with counting on, in a thread pool of its own (as many threads
/// as rayon's global pool; the twins' parallel loops run on it); returns its
/// result and the operations counted on that pool. Calls from several
/// threads take turns.
pub fn count<R: Send>(f: impl FnOnce() -> R + Send) -> (R, Counts) {
    let _turn = LOCK.lock().unwrap_or_else(|e| e.into_inner());
    EXECUTED.store(0, Ordering::SeqCst);
    USEFUL.store(0, Ordering::SeqCst);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(rayon::current_num_threads())
        .start_handler(|_| COUNTING.with(|c| c.set(true)))
        .build()
        .expect("a thread pool for counting FLOPs");
    let r = pool.install(f);
    drop(pool);
    let c = Counts {
        executed: EXECUTED.swap(0, Ordering::SeqCst),
        useful: USEFUL.swap(0, Ordering::SeqCst),
    };
    (r, c)
}

// pss_math.h
/// `frame_tangents`: a, b, u, v.
pub const FRAME_TANGENTS: u64 = 14;
/// `inverse_power`: shift and adjugate (24), 8 steps of product, length and
/// scale (24 each), the final orientation dot (5).
pub const INVERSE_POWER: u64 = 24 + 8 * 24 + 5;
/// `poly4_add`: 3 monomials, 10 matrix and 4 right-hand entries of 3 each.
pub const POLY4_ADD: u64 = 3 + 10 * 3 + 4 * 3;
/// `poly4_solve`: ridge (8), Cholesky (30), two triangular solves (16 each).
pub const POLY4_SOLVE: u64 = 8 + 30 + 16 + 16;
/// `walk_init`: the reach and its square (2), two corners of 3 adds and 3
/// divides (12), clamped (12), 1/sx.
pub const WALK_INIT: u64 = 2 + 12 + 12 + 1;
/// `walk_span`, per bundle in the walk's box: the rows' y and z (4), the two
/// gaps (8) and what is left of the reach (4).
pub const WALK_BUNDLE: u64 = 16;
/// `walk_span`, per bundle the ball reaches: the chord (sqrt, 2 ends) and
/// its cells (2 multiplies, 2 clamps of 2).
pub const WALK_RUN: u64 = 1 + 2 + 2 + 4;
/// `gather_next`, per lane of a float8 step: offset to the centre (3) and
/// squared length (5).
pub const CAND_LANE: u64 = 3 + 5;

// predictor.cl
/// `predict_frame`, once: the lane sums of the moments (10 x 7), and after
/// the iterations e = t n and q = r + e.
pub const PRED_MOMENTS: u64 = 10 * 7 + 6;
/// `predict_frame`, per iteration: t_new, e, the moved covariance (39),
/// inverse_power, dt.
pub const PRED_ITERATION: u64 = 6 + 3 + 39 + INVERSE_POWER + 1;
/// `predict_frame`, per lane of a float8 step over the gathered
/// neighbours: w d (3), sw and s1 (4), the covariance sums (12).
pub const PRED_LANE: u64 = 3 + 4 + 12;
/// `fit_poly` set-up: frame, 1/h, lane sums of the normal equations
/// (14 x 7) and the solve.
pub const FIT_POLY_FIXED: u64 = FRAME_TANGENTS + 1 + 14 * 7 + POLY4_SOLVE;
/// `fit_poly`, per lane of a float8 step over the gathered neighbours: the
/// offset by e (3), its squared length (5), x, y, z (17) and poly4_add.
pub const FIT_POLY_LANE: u64 = 3 + 5 + 17 + POLY4_ADD;
/// `predict_one`: p and |p - r|.
pub const PREDICT_ONE: u64 = 12;

// project.cl
/// `FOR_RANGE` set-up: the cell box (12) and the reach (3).
pub const RANGE_SETUP: u64 = 15;
/// `FOR_RANGE`, per cell row: two slab gaps and the rest.
pub const RANGE_ROW: u64 = 20;
/// `FOR_RANGE`, per row that is not skipped: sqrt and the x cell range.
pub const RANGE_ROW_SPAN: u64 = 9;
/// `FOR_RANGE`, per lane of a float8 step: offset (3) and squared length (5).
pub const RANGE_LANE: u64 = 8;
/// `exp_neg`: argument scale, clamp, rounding (2), fraction, the Estrin
/// polynomial (f2, f4, three pairs of 2 and the 6 that join them: 14),
/// the scale by 2^k (`tests/flops.rs` holds the count by hand).
pub const EXP_NEG: u64 = 1 + 1 + 2 + 1 + 14 + 1;
/// `local_fit` first pass, per lane: weight (1 + exp_neg), w d (3)
/// and the covariance sums (12).
pub const FIT_PASS1_LANE: u64 = 1 + EXP_NEG + 3 + 12;
/// `local_fit` second pass, per lane: weight, x, y, z (17) and poly4_add.
pub const FIT_PASS2_LANE: u64 = 1 + EXP_NEG + 17 + POLY4_ADD;
/// `local_fit` between and after the passes: 1/h, 1/h^2 (3), lane sums of
/// the covariance (6 x 7), inverse_power, frame, lane sums of the normal
/// equations (14 x 7), poly4_solve.
pub const FIT_FIXED: u64 = 3 + 6 * 7 + INVERSE_POWER + FRAME_TANGENTS + 14 * 7 + POLY4_SOLVE;
/// `project_one`, per iteration: r + D n.
pub const PROJECT_STEP: u64 = 6;

// render.cl
/// `camera_ray`: x (6), y (5), `w + x u + y v` (12) and its normalising
/// (dot 5, sqrt, 3 divides); counted by hand in tests/flops.rs.
pub const CAMERA_RAY: u64 = 32;
/// `first_hit` set-up: the grid box slab test and the DDA start.
pub const FIRST_HIT_SETUP: u64 = 30;
/// `first_hit`, per cell the DDA visits.
pub const DDA_STEP: u64 = 3;
/// `first_hit`, per valid ball in a cell: the ray's distance to its centre.
pub const BALL_TEST: u64 = 20;
/// `ray_poly`: frame, 6 dots, the quadratic's coefficients and roots.
pub const RAY_POLY: u64 = 96;
/// The hit's distance to the ball centre, after `ray_poly`.
pub const BALL_HIT: u64 = 14;
/// `trace_ray`, per refinement iteration: the ray point.
pub const REFINE_STEP: u64 = 6;
/// `shade` with `phong`, and `pack_rgba`.
pub const SHADE: u64 = 58;
