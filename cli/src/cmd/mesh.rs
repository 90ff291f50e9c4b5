//! `pss mesh`: triangle meshes of a volume or a cloud.

use super::*;
use crate::outputs::ext_in;

#[derive(Args)]
// extraction's flags as a volume's mesh and a cloud's take them: the
// smoothing length is a cloud's (a volume's mesh refines marching cubes'
// vertices, --refine-h), and the predictor's and corrector's never run
#[command(
    mut_arg("h", |a| a.help("Clouds: smoothing length h in world units [default: 2.5x the mean sample spacing]; a volume's mesh takes --refine-h")),
    mut_arg("radius", |a| a.help("Clouds: range query radius rho in world units [default: 2h]")),
    mut_arg("world", |a| a.help("Volumes: --refine-h and --edge-h in world units instead of voxels")),
    mut_arg("stage", |a| a.hide(true)),
    mut_arg("a1", |a| a.hide(true)),
    mut_arg("iters", |a| a.hide(true)),
    mut_arg("corr_iters", |a| a.hide(true)),
    mut_arg("max_memory", |a| a.hide(true)),
)]
pub struct MeshArgs {
    /// A volume (extracted first, with the extraction's flags) or a point
    /// cloud (projected onto its PSS first; .las / .laz: vertices in its
    /// world coordinates, double in PLY and OBJ, the glTF node translated;
    /// - reads a cloud from standard input).
    input: PathBuf,
    /// Output mesh: .glb, .gltf, .ply or .obj; repeat for several.
    #[arg(short, long, required = true)]
    output: Vec<PathBuf>,
    /// The classic marching-cubes mesh of a volume instead of the PSS mesh.
    #[arg(long)]
    marching_cubes: bool,
    /// How a cloud is meshed: `implicit` (default: marching cubes of the
    /// PSS's signed distance on a grid of --cell mean spacings, vertices
    /// projected onto the PSS; closed and manifold) or `local` (the projected
    /// points themselves as vertices, joined by local Delaunay triangulations
    /// in their tangent planes: keeps every point, may leave holes).
    #[arg(long, value_enum, default_value = "implicit")]
    mesher: Mesher,
    /// --mesher implicit: grid edge in mean sample spacings.
    #[arg(long, default_value_t = 1.0)]
    cell: f64,
    /// --mesher implicit: close holes whose border is at most this long, in
    /// mean sample spacings (sampling holes such as a scan's flat soles); 0
    /// keeps every border open. An open scan's longer border stays open, and
    /// so does a border whose fill would cross the surface (each counted).
    #[arg(long, default_value_t = 128.0)]
    max_hole: f64,
    /// --mesher implicit: smoothing length that grows where the cloud is
    /// sampled 2x or more sparsely than its median and shrinks where a part
    /// is thinner than the fit's ball or bends tightly (the default unless
    /// --h is given, as `render` and `project`: the horse thinned 10x over
    /// its upper half meshes with 690 boundary edges instead of 1590, the
    /// horse at a tenth of its vertices with 151 instead of 690).
    #[arg(long, conflicts_with = "fixed_h")]
    adaptive_h: bool,
    /// --mesher implicit: one smoothing length everywhere (the default with
    /// --h).
    #[arg(long)]
    fixed_h: bool,
    /// Write the mesh's counts and quality (and the implicit mesher's
    /// figures) as JSON.
    #[arg(long, value_name = "FILE.json")]
    stats: Option<PathBuf>,
    /// Compress the .glb/.gltf outputs (KHR_mesh_quantization: 16-bit
    /// positions on the bounding box's longest side, 10-bit octahedral
    /// normals; EXT_meshopt_compression), as `pss extract --compress`.
    #[arg(long)]
    compress: bool,
    /// The up axis of .obj outputs: z (pss's) or y, as Blender's OBJ
    /// importer takes it (x, z, -y written for x, y, z) [default: z]. PLY
    /// stays Z up; glTF is Y up by its node.
    #[arg(long, value_enum)]
    up: Option<super::UpArg>,
    /// What the vertices' colour shows (PLY red/green/blue, OBJ `v x y z r g b`, glTF COLOR_0) [default: constant: a cloud's own colours, each vertex its nearest sample's; else the default ivory, in glTF only]: value (a volume's value at the vertex, through --colormap), normal (the unit normal as RGB) or curvature (the mean curvature, through --colormap).
    #[arg(long, value_enum)]
    color: Option<super::ColorArg>,
    /// The colormap of --color value and curvature [default: viridis].
    #[arg(long, value_enum)]
    colormap: Option<super::ColormapArg>,
    #[command(flatten)]
    pss: PssArgs,
    #[command(flatten)]
    backend: BackendArgs,
    #[command(flatten)]
    raw: RawArgs,
    #[command(flatten)]
    las: LasArgs,
}

#[derive(Clone, Copy, PartialEq, clap::ValueEnum)]
enum Mesher {
    Implicit,
    Local,
}

/// What decides where mesh's flags apply.
pub(super) struct Ctx {
    volume: bool,
    marching_cubes: bool,
    local: bool,
    /// A volume's mesh still measures the noise (a width not given).
    noise: bool,
    /// --refine-h or --edge-h given.
    lengths: bool,
}

/// The PSS flags of a volume: extraction's ([`PssArgs`]).
const VOLUME_PSS: &[&str] = &[
    "--iso",
    "--gradient",
    "--threshold",
    "--stage",
    "--band",
    "--k",
    "--tau",
    "--a1",
    "--iters",
    "--corr-iters",
    "--refine-h",
    "--refine-iters",
    "--edge-fit",
    "--edge-h",
    "--world",
    "--max-memory",
];

/// Where mesh's flags apply: a volume's mesh is marching cubes' topology
/// with its vertices refined (only the refinement's flags and the
/// candidates of its noise estimate take part), or the classic one
/// (`--marching-cubes`: `--iso` alone); a cloud's is the implicit or the
/// local mesher's.
pub(super) const APPLIES: Table<Ctx> = Table {
    rules: &[
        Rule {
            flags: VOLUME_PSS,
            applies: |c| c.volume,
            why: "is for volumes; this is read as a point cloud",
        },
        Rule {
            flags: &["--marching-cubes"],
            applies: |c| c.volume,
            why: "is for volumes (the classic mesh of the voxels); this is read as a point cloud",
        },
        Rule {
            flags: applies::RAW,
            applies: |c| c.volume,
            why: "is for volumes; this is read as a point cloud",
        },
        Rule {
            flags: &["--mesher", "--cell", "--max-hole", "--adaptive-h", "--fixed-h"],
            applies: |c| !c.volume,
            why: "is for point clouds; this is read as a volume",
        },
        Rule {
            flags: &["--class"],
            applies: |c| !c.volume,
            why: "keeps LAS/LAZ points by class; this is read as a volume",
        },
        Rule {
            flags: &["--cell", "--max-hole", "--adaptive-h", "--fixed-h"],
            applies: |c| !c.local,
            why: "is for --mesher implicit (--mesher local joins the projected points themselves)",
        },
        Rule {
            flags: &[
                "--h", "--radius", "--gradient", "--threshold", "--stage", "--band", "--k", "--tau",
                "--a1", "--iters", "--corr-iters", "--refine-h", "--refine-iters", "--edge-fit", "--edge-h", "--world",
                "--max-memory", "--backend", "--device",
            ],
            applies: |c| !c.marching_cubes,
            why: "does not apply to --marching-cubes (the classic mesh of the voxels at --iso, computed on the host)",
        },
        Rule {
            flags: &["--h", "--radius", "--stage", "--a1", "--iters", "--corr-iters", "--max-memory"],
            applies: |c| !c.volume,
            why: "does not apply to a volume's mesh: marching cubes' vertices moved onto the refined surface (--refine-h and --refine-iters set the fit; --band, --k and --tau the candidates of its noise estimate)",
        },
        Rule {
            flags: &["--band", "--k", "--tau"],
            applies: |c| !c.volume || c.noise,
            why: "does not apply with --refine-h (and --edge-h or --edge-fit off): a volume's mesh takes the candidates only to estimate the noise that sets the fits' widths",
        },
        Rule {
            flags: &["--world"],
            applies: |c| c.lengths,
            why: "puts --refine-h and --edge-h in world units, and neither is given",
        },
    ],
    everywhere: &[&["--output", "--stats", "--compress", "--up", "--color", "--colormap"]],
};

pub fn mesh(a: MeshArgs, given: &Given) -> Result<()> {
    if a.compress
        && !a
            .output
            .iter()
            .any(|o| ext_in(o, &[".glb", ".gltf"]).is_some())
    {
        return Err(user(
            "--compress compresses glTF outputs, but no output is a .glb or .gltf",
        ));
    }
    if a.up.is_some() && !a.output.iter().any(|o| ext_in(o, &[".obj"]).is_some()) {
        return Err(user(
            "--up sets the .obj outputs' up axis, but no output is a .obj (PLY stays Z up, glTF is Y up by its node)",
        ));
    }
    let mut plan = Plan::new();
    plan.input(&a.input);
    for o in &a.output {
        plan.output("-o", o, &outputs::MESH)?;
    }
    if let Some(j) = &a.stats {
        plan.output("--stats", j, &outputs::JSON)?;
    }
    plan.check()?;
    let volume = is_volume_name(&a.input, &a.raw);
    // refused before any work (mesh_colors says the same after it)
    match a.color {
        Some(super::ColorArg::Quality) => {
            return Err(user("--color quality is the distance a point was projected; a mesh's vertices have none (use normal or curvature, or value on a volume)"))
        }
        Some(super::ColorArg::Value) if !volume => {
            return Err(user("--color value samples a volume; this mesh is of a cloud (use normal, or constant for the cloud's own colours)"))
        }
        _ => {}
    }
    if a.colormap.is_some()
        && !matches!(
            a.color,
            Some(super::ColorArg::Value | super::ColorArg::Curvature)
        )
    {
        return Err(user("--colormap applies to --color value or curvature"));
    }
    APPLIES.check(
        given,
        a.input.display(),
        &Ctx {
            volume,
            marching_cubes: a.marching_cubes,
            local: a.mesher == Mesher::Local,
            noise: a.pss.refine_h.is_none()
                || (a.pss.edge_fit == super::OnOff::On && a.pss.edge_h.is_none()),
            lengths: a.pss.refine_h.is_some() || a.pss.edge_h.is_some(),
        },
    )?;
    let t = Instant::now();
    let mut origin = [0.0; 3];
    if a.marching_cubes {
        let iso = a
            .pss
            .iso
            .ok_or_else(|| user("--marching-cubes needs --iso V"))?;
        let vol = read_for_extraction(&a.input, &a.raw)?;
        let (lo, hi) = vol.value_range().ok_or_else(|| {
            user(format!(
                "{}: the volume has no finite samples",
                a.input.display()
            ))
        })?;
        if !(iso > lo as f64 && iso < hi as f64) {
            return Err(user(format!(
                "{}: iso-value {iso} is not strictly inside the data range [{lo}, {hi}]: no voxel lies on each side of it",
                a.input.display()
            )));
        }
        let m = pss_core::mesh::marching_cubes(&vol, iso as f32);
        let colors = mesh_colors(&a, &m, Paint::Volume(&vol))?;
        finish_mesh(&a, &m, t, None, origin, colors)
    } else {
        let backend = a.backend.open()?;
        if volume {
            // marching cubes' closed topology, every vertex on the refined surface
            let vol = read_for_extraction(&a.input, &a.raw)?;
            let opts = a.pss.options()?;
            let pb = progress_bar();
            let progress = report_to(&pb);
            let (m, kept, untangled) =
                pss::extract::refined_marching_cubes(&vol, &opts, &backend, &progress)
                    .map_err(blame(&a.input, "meshing"))?;
            pb.finish_and_clear();
            untangled_note(&a.input, untangled);
            if kept > 0 {
                crate::info!(
                    "pss: {}: {kept} of {} vertices kept their marching-cubes position (the refinement could not place them within a voxel)",
                    a.input.display(),
                    m.pos.len()
                );
            }
            let colors = mesh_colors(&a, &m, Paint::Volume(&vol))?;
            return finish_mesh(&a, &m, t, None, [0.0; 3], colors);
        }
        if !(a.cell.is_finite() && a.cell >= 0.1 && a.cell <= 16.0) {
            return Err(user(format!(
                "--cell {} must lie in [0.1, 16] mean spacings",
                a.cell
            )));
        }
        if !(a.max_hole.is_finite() && a.max_hole >= 0.0) {
            return Err(user(format!(
                "--max-hole {} must be 0 or more mean spacings",
                a.max_hole
            )));
        }
        if a.mesher == Mesher::Implicit {
            let cloud = read_cloud_with(&a.input, &a.las)?;
            check_cloud_memory(&a.input, &cloud)?;
            let opts = pss::meshing::ImplicitOptions {
                h: a.pss.h,
                radius: a.pss.radius,
                cell: a.cell,
                max_hole: a.max_hole,
                adaptive: super::adaptive_h(a.adaptive_h, a.fixed_h, a.pss.h),
            };
            let pb = progress_bar();
            let progress = report_to(&pb);
            let (m, st) = pss::meshing::implicit_mesh(&cloud, &opts, &backend, &progress)
                .map_err(blame(&a.input, "meshing"))?;
            pb.finish_and_clear();
            if st.cell_spacings > a.cell * 1.001 {
                crate::info!(
                    "pss: {}: the grid was coarsened to {:.2} mean spacings (at {} it would exceed {} vertices)",
                    a.input.display(),
                    st.cell_spacings,
                    a.cell,
                    pss::meshing::MAX_GRID_VERTICES
                );
            }
            if st.holes + st.specks + st.strays > 0 {
                crate::info!(
                    "pss: {}: {} closed (borders up to {} spacings; --max-hole 0 keeps them open), {} inside the main one dropped, {} left out",
                    a.input.display(),
                    plural(st.holes, "hole", "holes"),
                    a.max_hole,
                    plural(st.specks, "small piece", "small pieces"),
                    plural(st.strays, "stray point", "stray points")
                );
            }
            if st.open_long + st.open_crossing > 0 {
                crate::info!(
                    "pss: {}: {} left open: {} longer than --max-hole {} spacings (or of more than 512 edges), {} whose fill would cross the surface",
                    a.input.display(),
                    plural(st.open_long + st.open_crossing, "border", "borders"),
                    st.open_long,
                    a.max_hole,
                    st.open_crossing
                );
            }
            super::adaptive_note(&a.input, (0, st.bent), st.points, 1.0);
            untangled_note(&a.input, st.untangled);
            if st.unprojected > 0 {
                crate::info!(
                    "pss: {}: {} of {} vertices kept their marching-cubes position (the projection failed or moved them more than a cell)",
                    a.input.display(),
                    st.unprojected,
                    m.pos.len()
                );
            }
            if st.scales > 1 {
                let s: Vec<String> = st
                    .scale_spacings
                    .iter()
                    .map(|s| format!("{s:.3e}"))
                    .collect();
                crate::info!(
                    "pss: {}: parts sampled at different densities meshed each at its own spacing ({} groups, mean spacings {})",
                    a.input.display(),
                    st.scales,
                    s.join(", ")
                );
            }
            // a warning, shown under --quiet too
            if st.extra_components > 0 || st.density_spread >= pss::meshing::DENSITY_WARN {
                // what was seen, and only the remedies not already taken
                let mut seen = Vec::new();
                if st.extra_components > 0 {
                    seen.push(format!(
                        "the mesh has {} components more than the cloud has separate parts ({})",
                        st.extra_components, st.parts
                    ));
                }
                if st.density_spread >= pss::meshing::DENSITY_WARN {
                    seen.push(format!(
                        "the sampling density varies up to {:.1}x within one part",
                        st.density_spread
                    ));
                }
                let grow = if opts.adaptive {
                    ""
                } else {
                    "--adaptive-h grows h there, "
                };
                crate::note!(
                    "pss: {}: warning: {}: where it is much sparser than the rest, the mesh may have holes, bubbles or loose fragments; {grow}a larger --cell meshes coarser, or mesh the sparse part on its own",
                    a.input.display(),
                    seen.join(", and ")
                );
            }
            let colors = mesh_colors(&a, &m, Paint::Samples(&cloud.pos, cloud.color.as_deref()))?;
            return finish_mesh(
                &a,
                &m,
                t,
                serde_json::to_value(&st).ok(),
                cloud.origin,
                colors,
            );
        }
        let cloud = read_cloud_with(&a.input, &a.las)?;
        origin = cloud.origin;
        let had_color = cloud.color.is_some();
        let pts = {
            check_cloud_memory(&a.input, &cloud)?;
            let opts = pss::project::ProjectOptions {
                h: a.pss.h,
                radius: a.pss.radius,
                iterations: 2,
                ..Default::default()
            };
            let pb = progress_bar();
            let pts = pss::project::project(&cloud, &opts, &backend, &report_to(&pb))
                .map_err(blame(&a.input, "meshing"))?
                .points;
            pb.finish_and_clear();
            drop(cloud);
            pts
        };
        let m = pss::meshing::mesh_points(&pts).ok_or_else(|| {
            user(format!(
                "{}: the points have no spacing to mesh with",
                a.input.display()
            ))
        })?;
        let own = had_color.then_some(pts.color.as_slice());
        let colors = mesh_colors(&a, &m, Paint::Samples(&pts.pos, own))?;
        finish_mesh(&a, &m, t, None, origin, colors)
    }
}

/// Says how many vertices moved back toward their marching-cubes
/// positions so that no faces cross.
/// `n` and the noun, singular for one.
fn plural(n: usize, one: &str, many: &str) -> String {
    format!("{n} {}", if n == 1 { one } else { many })
}

fn untangled_note(input: &std::path::Path, n: usize) {
    if n > 0 {
        crate::info!(
            "pss: {}: {n} vertices moved back toward their marching-cubes positions, where faces they moved would have crossed others",
            input.display()
        );
    }
}

/// Where a mesh's vertex colours come from.
enum Paint<'a> {
    /// A volume: `--color value` samples it.
    Volume(&'a dyn pss_core::VolumeSource),
    /// A cloud's samples and their colours (none: the default ivory).
    Samples(&'a [[f32; 3]], Option<&'a [[u8; 3]]>),
}

/// The vertices' colours for `--color` (`None`: the writers' default, no
/// colour in PLY and OBJ, ivory COLOR_0 in glTF).
fn mesh_colors(
    a: &MeshArgs,
    m: &pss_core::mesh::Mesh,
    from: Paint,
) -> Result<Option<Vec<[u8; 3]>>> {
    use super::ColorArg;
    let map = super::ColormapArg::colormap(a.colormap);
    match (a.color.unwrap_or(ColorArg::Constant), from) {
        (ColorArg::Quality, _) => Err(user(
            "--color quality is the distance a point was projected; a mesh's vertices have none (use normal or curvature, or value on a volume)",
        )),
        (ColorArg::Normal, _) => Ok(Some(m.nrm.iter().map(|&n| pss::color::normal_rgb(n)).collect())),
        (ColorArg::Curvature, _) => Ok(Some(pss::color::curvature_colors(&m.pos, &m.nrm, map))),
        (ColorArg::Value, Paint::Volume(vol)) => {
            let Some((lo, hi)) = vol.value_range() else {
                return Ok(None);
            };
            let span = (hi as f64 - lo as f64).max(f64::MIN_POSITIVE);
            Ok(Some(
                m.pos
                    .iter()
                    .map(|p| map.at((pss::color::sample(vol, *p) - lo as f64) / span))
                    .collect(),
            ))
        }
        (ColorArg::Value, Paint::Samples(..)) => Err(user(
            "--color value samples a volume; this mesh is of a cloud (use normal, or constant for the cloud's own colours)",
        )),
        (ColorArg::Constant, Paint::Samples(pos, Some(color))) if !pos.is_empty() => {
            let tree = pss_core::kdtree::KdTree::new(pos);
            Ok(Some(
                m.pos
                    .iter()
                    .map(|p| {
                        let i = tree.nearest(p, 1, u32::MAX).first().copied().unwrap_or(0);
                        color[i as usize]
                    })
                    .collect(),
            ))
        }
        (ColorArg::Constant, _) => Ok(None),
    }
}

/// Writes the mesh to every output and reports its quality.
fn finish_mesh(
    a: &MeshArgs,
    m: &pss_core::mesh::Mesh,
    t: Instant,
    mesher: Option<serde_json::Value>,
    origin: [f64; 3],
    colors: Option<Vec<[u8; 3]>>,
) -> Result<()> {
    let mesh_s = t.elapsed().as_secs_f64();
    let q = m.quality();
    let tw = Instant::now();
    for o in &a.output {
        pss_io::meshio::write_mesh_colored(
            o,
            m,
            colors.as_deref(),
            origin,
            a.compress,
            a.up == Some(super::UpArg::Y),
        )?;
    }
    let write_s = tw.elapsed().as_secs_f64();
    let r = q.edges;
    write_stats(
        a.stats.as_deref(),
        &serde_json::json!({
            "input": a.input.display().to_string(),
            "vertices": m.pos.len(),
            "triangles": m.tri.len(),
            "seconds": mesh_s,
            "write_seconds": write_s,
            "watertight": q.is_watertight(),
            "closed": q.is_closed(),
            "edges": r.edges,
            "boundary_edges": r.boundary,
            "non_manifold_edges": r.non_manifold,
            "flipped_edges": r.inconsistent,
            "non_manifold_vertices": q.non_manifold_vertices,
            "zero_area_faces": q.zero_area,
            "duplicate_faces": q.duplicate_faces,
            "coincident_vertices": q.coincident_vertices,
            "unreferenced_vertices": q.unreferenced,
            "components": q.components,
            "euler_characteristic": q.euler,
            "self_intersecting_face_pairs": q.self_intersecting,
            "implicit": mesher,
        }),
    )?;
    crate::info!(
        "wrote {} vertices, {} triangles to {} ({:.2} s; {}: {} boundary, {} non-manifold and {} flipped edges of {}, {} zero-area and {} duplicate faces, {} coincident, {} unreferenced and {} non-manifold vertices, {} crossing face pairs, {} components, Euler characteristic {})",
        m.pos.len(),
        m.tri.len(),
        names(&a.output),
        mesh_s,
        if q.is_watertight() {
            "watertight"
        } else if q.is_closed() {
            "closed, but faces cross"
        } else {
            "not watertight"
        },
        r.boundary,
        r.non_manifold,
        r.inconsistent,
        r.edges,
        q.zero_area,
        q.duplicate_faces,
        q.coincident_vertices,
        q.unreferenced,
        q.non_manifold_vertices,
        q.self_intersecting,
        q.components,
        q.euler
    );
    Ok(())
}
