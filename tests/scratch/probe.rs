use pss::{extract, Backend, ExtractOptions, Stage};
use pss_core::synth::{Shape, Spec};
fn main() {
    for noise in [0.0, 0.08] {
    for shape in [Shape::Sphere, Shape::Torus] {
        let spec = Spec { noise, seed: 3, ..Spec::cube(shape, 48) };
        let vol = spec.sample();
        for (stage, a1, h, tauf) in [(Stage::Predictor, 0.5, 2.0, 0.15), (Stage::Corrector, 0.5, 2.0, 0.15), (Stage::Corrector, 1.0, 2.0, 0.15), (Stage::Corrector, 0.0, 2.0, 0.15), (Stage::Predictor, 0.5, 2.0, 0.25),(Stage::Corrector, 0.5, 2.0, 0.25), (Stage::Predictor, 0.5, 3.0, 0.15),(Stage::Corrector, 0.5, 3.0, 0.15)] {
            let mut o = ExtractOptions::iso(127.5);
            o.stage = stage; o.a1 = a1; o.h = Some(h); o.k = Some(tauf*255.0);
            let pts = extract(&vol, &o, &Backend::Cpu, &|_, _, _| {}).unwrap().points;
            let (rms, _, p95n) = pss_tests::errors(&spec, &pts, 1.0);
            let mean: f64 = pts.pos.iter().map(|p| spec.signed_distance([p[0] as f64, p[1] as f64, p[2] as f64]).unwrap()).sum::<f64>() / pts.len() as f64;
            println!("{shape:?} n{noise} {stage:?} a1 {a1} h {h} k {tauf}: rms {rms:.4} mean {mean:+.4} p95n {p95n:.2} n={}", pts.len());
        }
    }}
}
