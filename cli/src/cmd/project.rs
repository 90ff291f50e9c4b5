//! `pss project`: every point of a cloud moved onto its point set surface.

use super::*;

#[derive(Args)]
pub struct ProjectArgs {
    /// Point cloud: .ply (ascii or binary; a mesh's vertices), .off, .obj, .xyz; optionally .gz; .las / .laz (lidar; outputs in its world coordinates); - reads standard input (its format from its content).
    input: PathBuf,
    /// Output points: .ply (--format, one per .ply in their order), .glb or .gltf, or .xyzn (Open3D's points with normals) / .xyz (CloudCompare, MeshLab), .obj / .off (MeshLab, Blender; Open3D's point reader takes neither) (positions and normals as text); repeat for several.
    #[arg(short, long, required = true)]
    output: Vec<PathBuf>,
    /// Smoothing length h in world units [default: 2.5x the mean sample spacing].
    #[arg(long)]
    h: Option<f64>,
    /// Range query radius rho in world units [default: 2h].
    #[arg(long)]
    radius: Option<f64>,
    /// Projection iterations (1 to 64).
    #[arg(long, default_value_t = 2, value_parser = iterations)]
    iterations: u32,
    /// Smoothing length that grows where the cloud is sampled 1.5x or more
    /// sparsely than its median (in full from 2x), up to 8x, and shrinks where a part is
    /// thinner than the fit's ball or bends tightly, down to 0.51x (the
    /// default unless --h is given: the sparse parts of a cloud whose
    /// density varies are not dropped, and thin legs or ears keep their
    /// shape)
    #[arg(long, conflicts_with = "fixed_h")]
    adaptive_h: bool,
    /// One smoothing length everywhere (the default with --h).
    #[arg(long)]
    fixed_h: bool,
    #[command(flatten)]
    backend: BackendArgs,
    #[command(flatten)]
    side: SideArgs,
    #[command(flatten)]
    out: OutputArgs,
    #[command(flatten)]
    las: LasArgs,
}

pub fn project(a: ProjectArgs) -> Result<()> {
    plan_points(&a.input, &a.output, &a.side, &a.out)?;
    let t = Instant::now();
    let (backend, cloud) = a.backend.open_while(|| {
        let cloud = read_cloud_with(&a.input, &a.las)?;
        check_cloud_memory(&a.input, &cloud)?;
        Ok(cloud)
    })?;
    let read_s = t.elapsed().as_secs_f64();
    let opts = pss::project::ProjectOptions {
        h: a.h,
        radius: a.radius,
        iterations: a.iterations,
        adaptive: super::adaptive_h(a.adaptive_h, a.fixed_h, a.h),
    };
    let pb = progress_bar();
    let progress = report_to(&pb);
    let (color_by, colormap) = a.out.coloring(false)?;
    let mut result = pss::project::project(&cloud, &opts, &backend, &progress)
        .map_err(blame(&a.input, "projecting"))?;
    // quality (the distance moved) over 0..1 mean spacing
    let spacing = result.stats.mean_spacing;
    let scale = if spacing.is_finite() {
        spacing
    } else {
        result.stats.h
    };
    pss::color::apply(&mut result.points, color_by, colormap, None, scale);
    pb.finish_and_clear();
    let mut stats = result.stats;
    stats.input = a.input.display().to_string();
    if stats.strays > 0 {
        crate::info!(
            "pss: {}: {} stray point{} left out (fewer than 8 others within {} mean spacings: no fit can use them)",
            a.input.display(),
            stats.strays,
            if stats.strays == 1 { "" } else { "s" },
            pss::project::MAX_RADIUS_SPACINGS
        );
    }
    stats.seconds.read = read_s;
    let t = Instant::now();
    for (o, mut f) in a.output.iter().zip(a.out.formats(&a.output)) {
        // a coloured cloud's colours are its own too (not pss's default)
        f.colors |= cloud
            .color
            .as_ref()
            .is_some_and(|c| c.iter().any(|&x| x != pss_core::DEFAULT_COLOR));
        write_points(o, &result.points, f, cloud.origin)?;
    }
    stats.seconds.write = t.elapsed().as_secs_f64();
    if let Some(p) = &a.side.preview {
        pss_io::preview::write_png(p, &result.points, 768)?;
    }
    write_stats(a.side.stats.as_deref(), &stats)?;
    super::adaptive_note(
        &a.input,
        (stats.adaptive_points, stats.bent_points),
        cloud.len(),
        stats.h_ratio_max,
    );
    crate::info!(
        "wrote {} projected points to {} ({} dropped, h {:.4}, {} on {}, {:.2} s)",
        stats.output_points,
        names(&a.output),
        stats.dropped,
        stats.h,
        stats.backend,
        stats.device,
        stats.seconds.read
            + stats.seconds.strays
            + stats.seconds.orient
            + stats.seconds.grid
            + stats.seconds.project
            + stats.seconds.write
    );
    Ok(())
}
