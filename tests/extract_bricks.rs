//! Bricking: a volume processed in tiny z slabs (forced by a memory limit)
//! gives the same points as one brick, on every backend.

use pss::{extract, plan_bricks, Backend, ExtractError, ExtractOptions};
use pss_core::synth::{Shape, Spec};
use pss_tests::runtimes;

#[test]
fn tiny_bricks_give_the_same_points() {
    let spec = Spec {
        noise: 0.05,
        dims: [40, 36, 48],
        ..Spec::cube(Shape::Torus, 40)
    };
    let vol = spec.sample();
    let mut backends = vec![Backend::Cpu];
    backends.extend(runtimes().into_iter().map(|r| Backend::OpenCl(Box::new(r))));
    for backend in backends {
        let dev = backend.device();
        let whole = extract(&vol, &ExtractOptions::iso(127.5), &backend, &|_, _, _| {}).unwrap();
        assert_eq!(whole.stats.bricks, 1);
        // halo = ceil(2 rho + b) + 1 = 11 slices; room for 24 slices: cores of 2
        let mut o = ExtractOptions::iso(127.5);
        o.max_memory = Some(24 * 40 * 36 * 4);
        let bricked = extract(&vol, &o, &backend, &|_, _, _| {}).unwrap();
        assert!(
            bricked.stats.bricks >= 20,
            "{} bricks",
            bricked.stats.bricks
        );
        let (a, b) = (&whole.points, &bricked.points);
        assert_eq!(a.len(), b.len(), "on {dev}: point counts");
        let mut loose = 0;
        for i in 0..a.len() {
            let d = (0..3)
                .map(|k| (a.pos[i][k] - b.pos[i][k]).abs())
                .fold(0.0f32, f32::max);
            let dn = (0..3)
                .map(|k| (a.nrm[i][k] - b.nrm[i][k]).abs())
                .fold(0.0f32, f32::max);
            assert!(
                d < 0.05 && dn < 0.05,
                "on {dev}: point {i} differs by {d} voxel, normal by {dn}"
            );
            if d > 1e-3 {
                loose += 1;
            }
        }
        assert!(
            loose * 200 <= a.len(),
            "on {dev}: {loose} of {} points differ by more than 1e-3 voxel",
            a.len()
        );
        eprintln!(
            "{} bricks on {dev}: {} points, {loose} beyond 1e-3 voxel",
            bricked.stats.bricks,
            a.len()
        );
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
