//! `pss extract`: a volume's point set surface, streamed brick by brick to every output.

use super::*;

#[derive(Args)]
pub struct ExtractArgs {
    /// Volume: .nrrd, .nhdr, .nii, .nii.gz, .mha, .mhd, .vti, .vtk, .tif/.tiff (or a folder of TIFF slices), DICOM (a folder of slices or one file), or raw (--dims/--dtype, or a name like vol_256x256x128_uint8.raw).
    input: PathBuf,
    /// Output points: .ply (splat PLY: --format, one per .ply in their order), .glb or .gltf (+ .bin), or .xyzn (Open3D's points with normals) / .xyz (CloudCompare, MeshLab), .obj / .off (MeshLab, Blender; Open3D's point reader takes neither) (positions and normals as text); repeat for several.
    #[arg(short, long, required = true)]
    output: Vec<PathBuf>,
    #[command(flatten)]
    pss: PssArgs,
    #[command(flatten)]
    backend: BackendArgs,
    #[command(flatten)]
    side: SideArgs,
    #[command(flatten)]
    out: OutputArgs,
    #[command(flatten)]
    raw: RawArgs,
}

/// What decides where extract's flags apply.
pub(super) struct Ctx {
    stage: StageArg,
    /// --h, --radius or --refine-h given.
    lengths: bool,
    /// --gradient given.
    gradient: bool,
}

/// Where extract's flags apply: the stages run up to `--stage`.
pub(super) const APPLIES: Table<Ctx> = Table {
    rules: &[
        Rule {
            flags: &["--a1", "--corr-iters"],
            applies: |c| !matches!(c.stage, StageArg::Predictor),
            why: "is for the corrector; --stage predictor stops before it",
        },
        Rule {
            flags: &["--refine-h", "--refine-iters", "--edge-fit", "--edge-h"],
            applies: |c| matches!(c.stage, StageArg::Refine),
            why: "is for --stage refine (the default with --iso; --gradient and --stage corrector stop before it)",
        },
        Rule {
            flags: &["--threshold"],
            applies: |c| c.gradient,
            why: "is for --gradient (the surfaces of high gradient magnitude)",
        },
        Rule {
            flags: &["--world"],
            applies: |c| c.lengths,
            why: "puts --h, --radius, --refine-h and --edge-h in world units, and none is given",
        },
    ],
    everywhere: &[
        &[
            "--output", "--iso", "--gradient", "--stage", "--h", "--radius", "--band",
            "--k", "--tau", "--iters", "--max-memory", "--stats", "--preview",
        ],
        applies::BACKEND,
        applies::OUTPUT,
        applies::RAW,
    ],
};

pub fn extract(a: ExtractArgs, given: &Given) -> Result<()> {
    plan_points(&a.input, &a.output, &a.side, &a.out)?;
    let p = &a.pss;
    let lengths = p.h.is_some() || p.radius.is_some() || p.refine_h.is_some() || p.edge_h.is_some();
    let ctx = Ctx {
        stage: p.stage(),
        lengths,
        gradient: p.gradient,
    };
    APPLIES.check(given, a.input.display(), &ctx)?;
    let mut opts = a.pss.options()?;
    let total_memory = opts.max_memory;
    let (backend, ((input, limit), read_s)) = a.backend.open_while(|| {
        let t = Instant::now();
        read_within(&a.input, &a.raw, opts.max_memory).map(|r| (r, t.elapsed().as_secs_f64()))
    })?;
    opts.max_memory = limit;
    let vol = input.source();
    let missing = vol.missing_count();
    if missing > 0 {
        crate::note!(
            "pss: {}: {missing} NaN/Inf voxels treated as missing",
            a.input.display()
        );
    }
    let pb = progress_bar();
    let progress = report_to(&pb);
    // every output streams brick by brick; nothing appears unless all succeed
    let mut sinks = a
        .output
        .iter()
        .zip(a.out.formats(&a.output))
        .map(|(o, f)| pss_io::sink::open(o, f))
        .collect::<Result<Vec<_>, _>>()?;
    let (o, dims, spacing) = (vol.origin(), vol.dims(), vol.spacing());
    let far = [0, 1, 2].map(|ax| (o[ax] + (dims[ax] - 1) as f64 * spacing[ax]) as f32);
    let mut canvas = a
        .side
        .preview
        .as_ref()
        .map(|_| pss_io::preview::Canvas::new(768, o.map(|x| x as f32), far));
    let mut write_s = 0.0;
    let (color_by, colormap) = a.out.coloring(true)?;
    // quality (the distance moved) over 0..1 voxel
    let unit = vol.voxel_unit();
    let range = match color_by {
        pss::color::ColorBy::Value => vol.value_range().map(|r| (vol, r)),
        _ => None,
    };
    let result = pss::extract::extract_each(vol, &opts, &backend, &progress, &mut |pts| {
        let t = Instant::now();
        let mut pts = pts;
        pss::color::apply(&mut pts, color_by, colormap, range, unit);
        for s in &mut sinks {
            s.push(&pts)?;
        }
        if let Some(c) = &mut canvas {
            c.draw(&pts);
        }
        write_s += t.elapsed().as_secs_f64();
        Ok(())
    });
    // a memory limit too small for a slab or the candidates: the total
    // --max-memory it takes (the library's is what the samples and the
    // runtime leave of it)
    let held = total_memory.zip(opts.max_memory).map(|(t, left)| t - left);
    let result = result.map_err(|e| match (&e, held) {
        (pss::ExtractError::BrickTooLarge { least, .. }, Some(held)) => user(format!(
            "{}: {e}; that needs --max-memory {} or more",
            a.input.display(),
            held + least
        )),
        (pss::ExtractError::CandidatesTooLarge { bytes, .. }, Some(held)) => user(format!(
            "{}: {e}; give more than {} (and room for a brick of slices on top)",
            a.input.display(),
            held + bytes
        )),
        // a raw file's wrong byte order reads as huge values
        (pss::ExtractError::ValuesTooLarge { .. }, _)
            if !a.input.is_dir()
                && crate::outputs::ext_in_unzipped(
                    &a.input,
                    &[
                        ".nrrd", ".nhdr", ".nii", ".mha", ".mhd", ".vti", ".vtk", ".dcm", ".tif",
                        ".tiff",
                    ],
                )
                .is_none() =>
        {
            user(format!(
                "{}: {e} (read as a headerless raw volume: is its byte order, --endian, right?)",
                a.input.display()
            ))
        }
        _ => blame(&a.input, "extracting")(e),
    });
    let mut stats = result?;
    stats.input = a.input.display().to_string();
    stats.seconds.read = read_s;
    let t = Instant::now();
    // assembling each output from its spool files (a copy of every point)
    let n_out = sinks.len();
    for (k, s) in sinks.into_iter().enumerate() {
        progress("write", k, n_out);
        s.finish()?;
    }
    progress("write", n_out, n_out);
    pb.finish_and_clear();
    if let (Some(p), Some(c)) = (&a.side.preview, &canvas) {
        c.save(p)?;
    }
    stats.seconds.write = write_s + t.elapsed().as_secs_f64();
    write_stats(a.side.stats.as_deref(), &stats)?;
    if stats.unrefined * 100 > stats.output_points {
        // the points are written, off the fit: worth saying
        crate::note!(
            "pss: {}: {} of {} points ({:.1}%) were not refined: the refinement's fit (h = {:.2} voxels) finds no zero of the values within 2h of them (thin features, sheets closer than 2h, volumes under 3 slices deep, values that near the iso-value without crossing it); they lie on the values' own crossing nearest them along their normal, or where the paper's stages left them; --stage corrector keeps the paper's points everywhere",
            a.input.display(),
            stats.unrefined,
            stats.output_points,
            100.0 * stats.unrefined as f64 / stats.output_points.max(1) as f64,
            stats.refine_h.unwrap_or(f64::NAN) / unit
        );
    }
    crate::info!(
        "wrote {} points to {} ({} candidates, {} dropped, {} on {}, {:.2} s)",
        stats.output_points,
        names(&a.output),
        stats.candidates,
        stats.dropped,
        stats.backend,
        stats.device,
        stats.seconds.read
            + stats.seconds.weights
            + stats.seconds.predictor
            + stats.seconds.corrector
            + stats.seconds.refine
            + stats.seconds.write
    );
    Ok(())
}
