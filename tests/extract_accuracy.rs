//! Accuracy of the extraction on analytic volumes (issue: extraction).
//! Distances in voxel units; marching-cubes vertices of the same volume as the
//! baseline, computed here too.

use pss::{extract, Backend, ExtractOptions, Stage};
use pss_core::synth::{Shape, Spec};
use pss_core::{mc, Volume};
use pss_tests::{errors, rms_of};

fn run(vol: &Volume, stage: Stage, backend: &Backend) -> pss_core::PointSet {
    let mut o = ExtractOptions::iso(127.5);
    o.stage = stage;
    extract(vol, &o, backend, &|_, _, _| {}).unwrap().points
}

fn report(name: &str, spec: &Spec, backend: &Backend) -> [(f64, f64, f64); 2] {
    let vol = spec.sample();
    let pred = run(&vol, Stage::Predictor, backend);
    let corr = run(&vol, Stage::Corrector, backend);
    let ep = errors(spec, &pred, 1.0);
    let ec = errors(spec, &corr, 1.0);
    let mcv = rms_of(spec, &mc::edge_vertices(&vol, 127.5), 1.0);
    eprintln!(
        "{name} noise {:.2}: predictor rms {:.4} p95n {:.2}deg ({} pts) | corrector rms {:.4} p95n {:.2}deg ({} pts) | MC rms {mcv:.4}",
        spec.noise,
        ep.0,
        ep.2,
        pred.len(),
        ec.0,
        ec.2,
        corr.len()
    );
    [ep, ec]
}

#[test]
fn clean_sphere_and_torus_cpu() {
    for shape in [Shape::Sphere, Shape::Torus] {
        let spec = Spec::cube(shape, 48);
        let [p, c] = report(&format!("{shape:?}"), &spec, &Backend::Cpu);
        assert!(p.0 <= 0.1 && c.0 <= 0.1, "{shape:?}: rms predictor {} corrector {} > 0.1 voxel", p.0, c.0);
        assert!(p.2 <= 10.0 && c.2 <= 10.0, "{shape:?}: normal p95 predictor {} corrector {} > 10 deg", p.2, c.2);
    }
}

#[test]
fn noisy_sphere_and_torus_cpu() {
    for shape in [Shape::Sphere, Shape::Torus] {
        let spec = Spec { noise: 0.08, seed: 3, ..Spec::cube(shape, 48) };
        let vol = spec.sample();
        let mcv = rms_of(&spec, &mc::edge_vertices(&vol, 127.5), 1.0);
        let [p, c] = report(&format!("{shape:?}"), &spec, &Backend::Cpu);
        assert!(c.0 <= 0.5 * mcv, "{shape:?}: corrector rms {} > half of marching cubes {mcv}", c.0);
        assert!(c.0 <= p.0 * 1.02, "{shape:?}: corrector rms {} worse than predictor {}", c.0, p.0);
        assert!(c.2 <= p.2 * 1.05, "{shape:?}: corrector normal p95 {} worse than predictor {}", c.2, p.2);
    }
}
