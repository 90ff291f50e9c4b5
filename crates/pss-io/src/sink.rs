//! Streaming point output: writers take points a batch at a time (one brick
//! of a volume, say) and keep only spool files on disk, never a second copy
//! of all points in memory. `finish` assembles the final file beside the
//! target and renames it; dropping an unfinished sink removes everything.
//! This module picks the writer by file name (`open`); the writers build on
//! [`crate::spool`], so no module here imports the one that imports it.

use crate::WriteError;
use std::path::Path;

pub use crate::spool::PointSink;

/// How point outputs are written, beyond what the file name says.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct OutputFormat {
    /// PLY layout: surfels, 3D Gaussian splats, or surfels under
    /// CloudCompare's scalar-field names.
    pub ply: crate::ply::PlyKind,
    /// ascii PLY instead of binary.
    pub ascii: bool,
    /// glTF geometry: points or splat discs.
    pub gltf: crate::gltf::GltfKind,
    /// glTF: quantized (KHR_mesh_quantization) and meshopt-compressed
    /// (EXT_meshopt_compression) buffers, [`crate::gltf::GltfSink::compressed`].
    pub gltf_compress: bool,
    /// 3DGS PLY: spherical-harmonic degree of the colour (0..=3); the
    /// `3 ((d + 1)^2 - 1)` higher coefficients `f_rest_*` are written as 0.
    pub sh_degree: u8,
    /// The text outputs (`.xyz`, `.obj`, `.off`) Y up, as Blender's and
    /// most DCC tools' OBJ importers take it: `(x, y, z)` written as
    /// `(x, z, -y)`, normals alike (a rotation: faces keep their winding).
    /// PLY stays Z up; glTF is Y up by its node.
    pub y_up: bool,
    /// The points' colours are their own (a `--color`, or the input's):
    /// the text formats with a place for them write them (OBJ `v x y z r g
    /// b`, OFF `CNOFF`); PLY and glTF always carry colour.
    pub colors: bool,
}

impl Default for OutputFormat {
    fn default() -> Self {
        OutputFormat {
            ply: crate::ply::PlyKind::Surfel,
            ascii: false,
            gltf: crate::gltf::GltfKind::Points,
            gltf_compress: false,
            sh_degree: crate::ply::DEFAULT_SH_DEGREE,
            y_up: false,
            colors: false,
        }
    }
}

/// Opens the sink for an output name: `.ply`, `.glb`, `.gltf`, or the text
/// formats `.xyz`, `.obj`, `.off` (positions and normals); streams
/// (`-`, FIFOs, character devices) not named `.glb` take PLY.
pub fn open(path: &Path, format: OutputFormat) -> Result<Box<dyn PointSink>, WriteError> {
    open_at(path, format, [0.0; 3])
}

/// [`open`] for points given relative to `origin` (a LAS cloud's
/// [`pss_core::Cloud::origin`]), which every format but one puts back in
/// world coordinates without losing precision: surfel PLY writes `double x
/// y z` (`origin + p` in f64) when the origin is not zero, text formats the
/// f64 sums in their shortest round-trip form, glTF the origin as the
/// node's translation (rounded to an integer, the remainder added to the
/// f32 local positions, so `translation + local` is the world position). The one
/// exception is the 3DGS PLY, whose float `x y z` splat viewers assume: it
/// stays relative, with the origin in a `comment pss origin X Y Z` line
/// ([`re_centres`] tells the caller so).
pub fn open_at(
    path: &Path,
    format: OutputFormat,
    origin: [f64; 3],
) -> Result<Box<dyn PointSink>, WriteError> {
    let name = path.to_string_lossy().to_lowercase();
    let gltf = name.ends_with(".glb") || name.ends_with(".gltf");
    if is_ply(path) {
        Ok(Box::new(
            crate::ply::PlySink::create_with_sh(path, format.ply, format.ascii, format.sh_degree)?
                .at(origin),
        ))
    } else if gltf {
        Ok(Box::new(
            crate::gltf::GltfSink::create(path, format.gltf)?
                .at(origin)
                .compressed(format.gltf_compress),
        ))
    } else if let Some(text) = crate::text::TextSink::create(path) {
        Ok(Box::new(
            text?.at(origin).y_up(format.y_up).colors(format.colors),
        ))
    } else {
        Err(WriteError::new(
            path,
            crate::WriteErrorKind::Extension(
                "output must end in .ply, .glb, .gltf, .xyz, .obj or .off",
            ),
        ))
    }
}

/// Whether [`open`] writes `path` as PLY: a `.ply` name, or a stream (`-`,
/// a FIFO, a character device) without a glTF or text name.
pub fn is_ply(path: &Path) -> bool {
    let name = path.to_string_lossy().to_lowercase();
    if name.ends_with(".ply") {
        return true;
    }
    let stream = !matches!(
        crate::atomic::resolve(path),
        Ok(crate::atomic::Target::File(_))
    );
    let gltf = name.ends_with(".glb") || name.ends_with(".gltf");
    stream && !gltf && !crate::text::is_text(path)
}

/// Whether [`open_at`] writes `path` relative to a non-zero `origin`
/// instead of in world coordinates (a 3DGS PLY).
pub fn re_centres(path: &Path, format: OutputFormat, origin: [f64; 3]) -> bool {
    origin != [0.0; 3] && format.ply == crate::ply::PlyKind::Gaussian && is_ply(path)
}
