//! `pss convert`: points between PLY, glTF and text formats.

use super::*;

#[derive(Args)]
pub struct ConvertArgs {
    /// Points: .ply (any layout, its radius and colours kept), .off, .obj, .xyz / .xyzn, optionally .gz; .las / .laz (lidar: RGB or intensity as colour, world coordinates kept in double); - reads standard input (its format from its content).
    input: PathBuf,
    /// .ply (surfel, or --format 3dgs|cloudcompare: one --format per .ply in their order), .glb / .gltf (--splats points|discs|instanced), .xyzn (Open3D's points with normals) / .xyz (CloudCompare, MeshLab), .obj / .off (MeshLab, Blender; Open3D's point reader takes neither); repeat for several.
    #[arg(short, long, required = true)]
    output: Vec<PathBuf>,
    #[command(flatten)]
    out: OutputArgs,
    #[command(flatten)]
    backend: BackendArgs,
    #[command(flatten)]
    las: LasArgs,
    /// Write what the conversion did as JSON: points, how many normals were estimated and radii set from the mean spacing, which attributes the input held, seconds.
    #[arg(long, value_name = "FILE.json")]
    stats: Option<PathBuf>,
}

/// What `pss convert --stats` writes.
#[derive(serde::Serialize)]
struct ConvertStats {
    input: String,
    outputs: Vec<String>,
    points: usize,
    /// Points whose normal was estimated (the input had none, or zero).
    normals_estimated: usize,
    /// Points written facing +z: the input had no normal for them and too
    /// few points to estimate one.
    normals_facing_z: usize,
    /// Points whose radius was set to the mean spacing (none or <= 0 given).
    radii_from_spacing: usize,
    /// The cloud's mean sample spacing, which the radii the input lacked
    /// took (null when too few distinct points to measure one).
    spacing: Option<f32>,
    /// Whether the input held colours (else the default grey).
    colours_given: bool,
    seconds: f64,
}

/// Converts between point formats. Normals the input lacks are estimated by
/// one local fit per point (positions unchanged); radii it lacks are the mean
/// sample spacing; colours it lacks are a light grey.
pub fn convert(a: ConvertArgs) -> Result<()> {
    a.out.check(&a.output)?;
    let (color_by, colormap) = a.out.coloring(false)?;
    if color_by == pss::color::ColorBy::Quality {
        return Err(user("--color quality shows the projection's distance; convert does not project (use pss project)"));
    }
    let mut plan = Plan::new();
    plan.input(&a.input);
    for o in &a.output {
        plan.output("-o", o, &outputs::POINTS)?;
    }
    if let Some(j) = &a.stats {
        plan.output("--stats", j, &outputs::JSON)?;
    }
    plan.check()?;
    let t0 = std::time::Instant::now();
    let cloud = read_cloud_with(&a.input, &a.las)?;
    check_cloud_memory(&a.input, &cloud)?;
    let needs_normals = cloud
        .nrm
        .as_ref()
        .is_none_or(|v| v.iter().any(|n| n.iter().all(|&x| x == 0.0)));
    let needs_radius = cloud
        .radius
        .as_ref()
        .is_none_or(|v| v.iter().any(|&r| r <= 0.0));
    // too few points for a fit: written facing +z, and said
    let too_few = needs_normals && cloud.len() < pss::project::MIN_POINTS;
    if too_few {
        crate::note!(
            "pss: {}: {} point{} too few to estimate normals ({} needed): written facing +z (give normals, x y z nx ny nz, to keep your own)",
            a.input.display(),
            cloud.len(),
            if cloud.len() == 1 { " is" } else { "s are" },
            pss::project::MIN_POINTS
        );
    }
    let estimated = if needs_normals && !too_few {
        let backend = a.backend.open()?;
        Some({
            let pb = progress_bar();
            let normals = pss::project::estimate_normals_with(&cloud, &backend, &report_to(&pb))
                .map_err(blame(&a.input, "converting"))?;
            pb.finish_and_clear();
            normals
        })
    } else {
        None
    };
    let measured = (needs_radius || a.stats.is_some())
        .then(|| pss::project::mean_spacing(&cloud.pos))
        .flatten()
        .map(|s| s as f32);
    let spacing = measured.unwrap_or(0.0);
    if needs_radius && measured.is_none() {
        crate::note!(
            "pss: {}: too few distinct points to measure a spacing: the radii it lacks are 0 (give a radius property to size the splats)",
            a.input.display()
        );
    }
    let n = cloud.len();
    let (mut normals_estimated, mut radii_from_spacing) = (0, 0);
    let mut pts = pss_core::PointSet::default();
    for i in 0..n {
        pts.pos.push(cloud.pos[i]);
        let given = cloud
            .nrm
            .as_ref()
            .map(|v| v[i])
            .filter(|m| m.iter().any(|&x| x != 0.0));
        normals_estimated += given.is_none() as usize;
        pts.nrm.push(
            given
                .or_else(|| estimated.as_ref().map(|e| e[i]))
                .unwrap_or([0.0, 0.0, 1.0]),
        );
        let radius = cloud.radius.as_ref().map(|r| r[i]).filter(|&r| r > 0.0);
        radii_from_spacing += radius.is_none() as usize;
        pts.radius.push(radius.unwrap_or(spacing));
        pts.quality.push(0.0);
        pts.color.push(
            cloud
                .color
                .as_ref()
                .map_or(pss_core::DEFAULT_COLOR, |c| c[i]),
        );
    }
    pss::color::apply(&mut pts, color_by, colormap, None, 1.0);
    for (o, mut f) in a.output.iter().zip(a.out.formats(&a.output)) {
        // a coloured cloud's colours are its own too (not pss's default)
        f.colors |= cloud
            .color
            .as_ref()
            .is_some_and(|c| c.iter().any(|&x| x != pss_core::DEFAULT_COLOR));
        write_points(o, &pts, f, cloud.origin)?;
    }
    write_stats(
        a.stats.as_deref(),
        &ConvertStats {
            input: a.input.display().to_string(),
            outputs: a.output.iter().map(|o| o.display().to_string()).collect(),
            points: n,
            normals_estimated: if too_few { 0 } else { normals_estimated },
            normals_facing_z: if too_few { normals_estimated } else { 0 },
            radii_from_spacing,
            spacing: measured,
            colours_given: cloud.color.is_some(),
            seconds: t0.elapsed().as_secs_f64(),
        },
    )?;
    crate::info!(
        "wrote {n} points to {}{}",
        names(&a.output),
        if needs_normals && !too_few {
            " (normals estimated)"
        } else {
            ""
        }
    );
    Ok(())
}
