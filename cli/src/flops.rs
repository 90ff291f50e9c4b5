//! `pss bench flops`: the predictor and the primary ray pass against the
//! device's limit. FLOPs per item come from the kernels' own operation counts
//! (`pss_core::cpu::flops`, counted through the bit-identical CPU twins on a
//! sample of the items); the seconds from the OpenCL kernels; the peak from
//! the `fma_peak` micro-kernel, all in one run.

use crate::cmd::{BackendArg, BackendArgs};
use anyhow::{anyhow, bail, Result};
use clap::Args;
use pss::Backend;
use pss_core::cpu;
use pss_core::synth::{Shape, Spec};
use serde::Serialize;
use std::path::PathBuf;
use std::time::Instant;

#[derive(Args)]
pub struct FlopsBench {
    /// Volume for the predictor [default: the MNI brain from data/cache at
    /// --iso 90, else a synthetic 128^3 torus].
    #[arg(long)]
    volume: Option<PathBuf>,
    /// Iso-value for --volume.
    #[arg(long, default_value_t = 90.0)]
    iso: f64,
    /// Cloud for the ray pass [default: the horse from data/cache].
    #[arg(long)]
    cloud: Option<PathBuf>,
    /// Timed runs per measurement; the median is reported.
    #[arg(long, default_value_t = 3)]
    repeat: usize,
    /// Also write the results as JSON.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Use the first OpenCL device whose "platform / name" contains this.
    #[arg(long)]
    device: Option<String>,
}

#[derive(Serialize)]
struct Row {
    kernel: String,
    input: String,
    items: usize,
    /// Every lane of the float8 steps, as the device runs them.
    flops_per_item: f64,
    /// Only the lanes that hold a neighbour.
    useful_flops_per_item: f64,
    seconds: f64,
    gflops: f64,
    useful_gflops: f64,
    fraction_of_peak: f64,
}

impl Row {
    fn new(
        kernel: &str,
        input: String,
        items: usize,
        c: cpu::flops::Counts,
        sampled: usize,
        seconds: f64,
        peak: f64,
    ) -> Row {
        let per = c.executed as f64 / sampled.max(1) as f64;
        let useful = c.useful as f64 / sampled.max(1) as f64;
        let gflops = per * items as f64 / seconds / 1e9;
        Row {
            kernel: kernel.into(),
            input,
            items,
            flops_per_item: per,
            useful_flops_per_item: useful,
            seconds,
            gflops,
            useful_gflops: useful * items as f64 / seconds / 1e9,
            fraction_of_peak: gflops / peak,
        }
    }
}

#[derive(Serialize)]
struct Report {
    device: String,
    peak_gflops: f64,
    peak_seconds: f64,
    rows: Vec<Row>,
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

/// Every `stride`-th item of `0..n`, at least one.
fn sample(n: usize, stride: usize) -> impl Iterator<Item = usize> {
    (0..n).step_by(stride.max(1))
}

pub fn run(b: FlopsBench) -> Result<()> {
    crate::bench::plan_json(b.json.as_deref())?;
    let backend = BackendArgs {
        backend: BackendArg::Opencl,
        device: b.device.clone(),
    }
    .open()?;
    let Backend::OpenCl(rt) = &backend else {
        bail!("no OpenCL device")
    };
    let repeat = b.repeat.max(1);
    let device = rt.info.label();

    // the peak: 2^16 items of 2^12 rounds (2.1e10 FLOPs)
    let (items, rounds) = (1usize << 16, 1u32 << 12);
    let mut times = Vec::new();
    for _ in 0..repeat {
        times.push(pss_cl::stages::fma_peak(rt, items, rounds)?.1);
    }
    let peak_seconds = median(times);
    let peak = (items as u64 * cpu::peak::peak_flops(rounds)) as f64 / peak_seconds / 1e9;

    let mut rows = Vec::new();
    // the predictor on a volume
    let (vol, iso, input) = match &b.volume {
        Some(p) => (
            pss_io::read_volume(p, &Default::default())?,
            b.iso,
            p.display().to_string(),
        ),
        None => {
            let mni = PathBuf::from("data/cache/mni152_t1_197x233x189_u8.nii.gz");
            if mni.exists() {
                (
                    pss_io::read_volume(&mni, &Default::default())?,
                    b.iso,
                    mni.display().to_string(),
                )
            } else {
                let spec = Spec::cube(Shape::Torus, 128);
                (spec.sample(), 127.5, "synthetic torus 128^3".into())
            }
        }
    };
    let opts = pss::ExtractOptions::iso(iso);
    let (params, surface, _) =
        pss::extract::resolve(&vol, &opts).map_err(|e| anyhow!("{input}: {e}"))?;
    let wts = pss_core::weights::compute(&vol, surface);
    let n = wts.pos.len();
    let cands = pss_core::candidates::Candidates::build(&wts.w, &params);
    let st = pss_cl::stages::VolumeStages::new(rt, &params, &cands)?;
    let mut out_p = vec![[0f32; 4]; n];
    let mut out_n = vec![[0f32; 4]; n];
    let mut run_pred = || -> Result<f64> {
        let t = Instant::now();
        let mut done = 0;
        while done < n {
            let end = (done + pss_cl::stages::CHUNK).min(n);
            st.predictor(
                &wts.pos[done..end],
                &wts.nrm[done..end],
                &mut out_p[done..end],
                &mut out_n[done..end],
            )?;
            done = end;
        }
        Ok(t.elapsed().as_secs_f64())
    };
    run_pred()?; // compiles the kernel
    let mut times = Vec::new();
    for _ in 0..repeat {
        times.push(run_pred()?);
    }
    let seconds = median(times);
    let picked: Vec<usize> = sample(n, 16).collect();
    let (_, counted) = cpu::flops::count(|| {
        for &i in &picked {
            let xyz = |v: [f32; 4]| glam::Vec3::new(v[0], v[1], v[2]);
            let _ = cpu::predict_one(
                &cands,
                &params,
                xyz(wts.pos[i]),
                xyz(wts.nrm[i]),
                wts.nrm[i][3],
            );
        }
    });
    rows.push(Row::new(
        "predictor",
        input,
        n,
        counted,
        picked.len(),
        seconds,
        peak,
    ));

    // the primary ray pass (2 iterations, no secondary rays) at 512x512
    let path = b
        .cloud
        .clone()
        .unwrap_or_else(|| PathBuf::from("data/cache/horse_48485v.ply"));
    let cloud = pss_io::cloud::read(&path)?;
    let name = path.display().to_string();
    let mut prep = pss::render::prepare(&cloud, &Default::default(), &backend)
        .map_err(|e| anyhow!("{name}: {e}"))?;
    let view = pss::render::frame_box(&cloud.pos, 512, 512, 30.0);
    prep.render(&view, &|_, _, _| {})
        .map_err(|e| anyhow!("{e}"))?;
    let mut times = Vec::new();
    for _ in 0..repeat {
        times.push(
            prep.render(&view, &|_, _, _| {})
                .map_err(|e| anyhow!("{e}"))?
                .seconds,
        );
    }
    let seconds = median(times);
    // counted on the same camera at 128x128: the same rays, sampled
    let small = pss::render::View {
        width: 128,
        height: 128,
        ..view.clone()
    };
    let rp = prep.view_params(&small);
    let scene = prep.scene(&rp);
    let pixels = 128 * 128;
    let (_, counted) = cpu::flops::count(|| {
        for pix in 0..pixels {
            let _ = cpu::render::render_one(&scene, pix);
        }
    });
    let rays = 512 * 512;
    rows.push(Row::new(
        "render (primary rays, 2 iterations)",
        name,
        rays,
        counted,
        pixels as usize,
        seconds,
        peak,
    ));

    crate::say!("device: {device}");
    crate::say!(
        "float4 FMA peak (fma_peak, {items} items x {rounds} rounds x 8 chains): {peak:.1} GFLOP/s ({peak_seconds:.3} s)"
    );
    crate::say!("| kernel | input | items | FLOPs per item (all lanes) | of which on neighbours | seconds | GFLOP/s | fraction of peak | useful GFLOP/s |");
    crate::say!("|---|---|---|---|---|---|---|---|---|");
    for r in &rows {
        crate::say!(
            "| {} | {} | {} | {:.0} | {:.0} | {:.3} | {:.2} | {:.1}% | {:.2} |",
            r.kernel,
            r.input,
            r.items,
            r.flops_per_item,
            r.useful_flops_per_item,
            r.seconds,
            r.gflops,
            100.0 * r.fraction_of_peak,
            r.useful_gflops
        );
    }
    let rep = Report {
        device,
        peak_gflops: peak,
        peak_seconds,
        rows,
    };
    crate::cmd::write_stats(b.json.as_deref(), &rep)?;
    Ok(())
}
