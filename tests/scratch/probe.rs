use pss::{extract, Backend, ExtractOptions, Stage};
use pss_core::synth::{Shape, Spec};
fn main() {
    let spec = Spec { noise: 0.04, ..Spec::cube(Shape::Torus, 40) };
    let base = spec.sample();
    for stage in [Stage::Predictor, Stage::Corrector] {
        let mut o = ExtractOptions::iso(127.5);
        o.stage = stage;
        let a = extract(&base, &o, &Backend::Cpu, &|_, _, _| {}).unwrap().points;
        for scale in [1e3, 1e-3, 1024.0] {
            let mut v = base.clone();
            v.spacing = v.spacing.map(|s| s * scale);
            let b = extract(&v, &o, &Backend::Cpu, &|_, _, _| {}).unwrap().points;
            let mut d: Vec<f64> = a.pos.iter().zip(&b.pos).map(|(p, q)| (0..3).map(|i| (p[i] as f64 - q[i] as f64 / scale).abs()).fold(0.0, f64::max)).collect();
            let n = d.len();
            let big = d.iter().filter(|&&x| x > 1e-3).count();
            d.sort_by(|a, b| a.partial_cmp(b).unwrap());
            println!("{stage:?} scale {scale}: n {n} big {big} p50 {:.2e} p99 {:.2e} max {:.2e}", d[n / 2], d[n * 99 / 100], d[n - 1]);
        }
    }
}
