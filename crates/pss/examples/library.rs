//! The library in one run, as the command line uses it: the point set
//! surface of an analytic volume (`pss::extract`), a noisy copy of its points
//! moved back onto their PSS (`pss::project::project`), and that cloud ray
//! traced (`pss::render`), written as PLY and PNG.
//!
//! ```sh
//! cargo run --release -p pss --example library -- out/
//! ```
//!
//! OpenCL runs the kernels when a platform exists; otherwise the CPU
//! reference twins do (the same results, slower).

use pss::project::{project, ProjectOptions};
use pss::render::{frame_box, prepare, RenderOptions};
use pss::{extract, Backend, BackendChoice, ExtractOptions, RefineOptions};
use pss_core::synth::{Shape, Spec};
use std::path::PathBuf;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let out = PathBuf::from(std::env::args().nth(1).unwrap_or_else(|| "out".into()));
    std::fs::create_dir_all(&out)?;
    let (backend, notice) = Backend::open(BackendChoice::Auto, None)?;
    if let Some(n) = notice {
        eprintln!("{n}");
    }
    println!("backend: {}", backend.device());
    let quiet = |_: &str, _: usize, _: usize| {};

    // 1. a volume: a 64^3 torus with an exact surface, in voxel units
    let vol = Spec::cube(Shape::Torus, 64).sample();

    // 2. its PSS at the iso-value: the paper's predictor and corrector, then
    //    the refinement on the values (what `pss extract --iso` runs)
    let opts = ExtractOptions {
        refine: Some(RefineOptions::default()),
        ..ExtractOptions::iso(Shape::Torus.iso() as f64)
    };
    let surface = extract(&vol, &opts, &backend, &quiet)?;
    let st = &surface.stats;
    println!(
        "extract: {} candidates -> {} points ({} dropped)",
        st.candidates, st.output_points, st.dropped
    );
    pss_io::ply::write(&out.join("torus.ply"), &surface.points)?;

    // 3. the points with noise of a third of a voxel, moved back onto their PSS
    let pts = &surface.points;
    let noisy: Vec<[f32; 3]> = pts
        .pos
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let e = 0.3 * pss_core::synth::gaussian(7, i as u64) as f32;
            let n = pts.nrm[i];
            [p[0] + e * n[0], p[1] + e * n[1], p[2] + e * n[2]]
        })
        .collect();
    let cloud = pss_core::Cloud {
        pos: noisy,
        ..Default::default()
    };
    let smooth = project(&cloud, &ProjectOptions::default(), &backend, &quiet)?;
    println!(
        "project: {} points, mean spacing {:.3}",
        smooth.stats.output_points, smooth.stats.mean_spacing
    );
    pss_io::ply::write(&out.join("torus_projected.ply"), &smooth.points)?;

    // 4. the projected cloud ray traced from the default camera
    let cloud = pss_core::Cloud {
        pos: smooth.points.pos.clone(),
        nrm: Some(smooth.points.nrm.clone()),
        ..Default::default()
    };
    let mut scene = prepare(&cloud, &RenderOptions::default(), &backend)?;
    let view = frame_box(&cloud.pos, 320, 240, 40.0);
    let frame = scene.render(&view, &quiet)?;
    pss_io::preview::write_rgba_png(&out.join("torus.png"), view.width, view.height, &frame.rgba)?;
    println!(
        "render: {} hits in {:.3} s; wrote torus.ply, torus_projected.ply and torus.png in {}",
        scene.stats.hits,
        frame.seconds,
        out.display()
    );
    Ok(())
}
