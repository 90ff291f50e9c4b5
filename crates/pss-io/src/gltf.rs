//! glTF 2.0 outputs, streamed through one spool file per buffer view:
//! - **points**: one primitive with `mode: 0` (POINTS), POSITION (with
//!   min/max), NORMAL, COLOR_0 (the points' sRGB colours decoded to linear,
//!   16-bit normalised, as glTF defines it), `_RADIUS` and `_QUALITY` (the
//!   distance the last stage moved the point, PLY's `quality`);
//! - **discs** (`--splats discs`): each point a hexagonal disc of its radius
//!   (7 vertices, 6 triangles) in its tangent plane, indexed, with NORMAL and
//!   COLOR_0 per vertex and a double-sided material, so any renderer shows a
//!   closed-looking surface.
//!
//! - `--compress` ([`GltfSink::compressed`], `gltf/compress.rs`): the same
//!   geometry quantized (KHR_mesh_quantization) and meshopt-compressed
//!   (EXT_meshopt_compression).
//!
//! Volumes and clouds are Z-up; glTF is Y-up. The buffers keep world
//! coordinates and the node carries a rotation of -90 degrees about X, which
//! maps +Z to +Y, so models stand upright in Blender. Points relative to an
//! origin far from 0 (a LAS cloud's, [`GltfSink::at`]) keep their precision:
//! the node's translation is the origin rounded to an integer (in the
//! rotated frame), the buffers hold the f32 positions relative to that.

use crate::atomic::write_atomic;
use crate::spool::{PointSink, Spool};
use crate::WriteError;
use gltf_json as json;
use json::accessor::{ComponentType, Type};
use json::validation::Checked::Valid;
use json::validation::USize64;
use pss_core::PointSet;
use std::collections::BTreeMap;
use std::io::Write;
use std::path::Path;

mod compress;
pub use compress::{position_step, NORMAL_BITS, NORMAL_DEGREES, POSITION_LEVELS, ROTATION_BITS};

/// Node rotation (x, y, z, w) taking Z-up to Y-up.
pub const Z_UP_TO_Y_UP: [f32; 4] = [
    -std::f32::consts::FRAC_1_SQRT_2,
    0.0,
    0.0,
    std::f32::consts::FRAC_1_SQRT_2,
];

/// Rim vertices of a disc.
pub const DISC_SIDES: usize = 6;

/// How a point sink draws its points in glTF.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GltfKind {
    /// POINTS primitives with normals, colours, radii and quality.
    Points,
    /// A disc of [`DISC_SIDES`] triangles per point, one mesh.
    Discs,
    /// One disc mesh drawn once per point with `EXT_mesh_gpu_instancing`
    /// (per-instance TRANSLATION, ROTATION, SCALE and `_COLOR_0`).
    Instanced,
}

/// What a [`GltfSink`] writes: a point sink's kind, or a triangle mesh
/// ([`write_mesh`]: POSITION, NORMAL, COLOR_0, indices), which no point
/// sink offers.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Geometry {
    Points,
    Discs,
    Mesh,
    Instanced,
}

impl From<GltfKind> for Geometry {
    fn from(k: GltfKind) -> Geometry {
        match k {
            GltfKind::Points => Geometry::Points,
            GltfKind::Discs => Geometry::Discs,
            GltfKind::Instanced => Geometry::Instanced,
        }
    }
}

/// One vertex attribute as laid out in the buffer.
struct Attr {
    semantic: json::mesh::Semantic,
    ct: ComponentType,
    ty: Type,
    normalized: bool,
    elem: usize,
}

fn attrs(kind: Geometry) -> Vec<Attr> {
    use json::mesh::Semantic::*;
    let mut v = vec![
        Attr {
            semantic: Positions,
            ct: ComponentType::F32,
            ty: Type::Vec3,
            normalized: false,
            elem: 12,
        },
        Attr {
            semantic: Normals,
            ct: ComponentType::F32,
            ty: Type::Vec3,
            normalized: false,
            elem: 12,
        },
    ];
    {
        // glTF colours are linear: the points' sRGB colours decoded, in 16
        // bits so dark tones keep their steps
        v.push(Attr {
            semantic: Colors(0),
            ct: ComponentType::U16,
            ty: Type::Vec4,
            normalized: true,
            elem: 8,
        });
    }
    if kind == Geometry::Points {
        v.push(Attr {
            semantic: Extras("RADIUS".into()),
            ct: ComponentType::F32,
            ty: Type::Scalar,
            normalized: false,
            elem: 4,
        });
        // the distance the last stage moved each point (PLY's `quality`)
        v.push(Attr {
            semantic: Extras("QUALITY".into()),
            ct: ComponentType::F32,
            ty: Type::Scalar,
            normalized: false,
            elem: 4,
        });
    }
    v
}

/// Makes `node` the document's one scene.
pub(crate) fn set_scene(root: &mut json::Root, node: json::Index<json::Node>) {
    let scene = root.push(json::Scene {
        extensions: Default::default(),
        extras: Default::default(),
        name: None,
        nodes: vec![node],
    });
    root.scene = Some(scene);
}

/// A tightly packed accessor of `count` elements at the start of `view`,
/// with its bounds when given (`(min, max)` per component).
pub(crate) fn accessor(
    view: json::Index<json::buffer::View>,
    count: usize,
    ct: json::accessor::ComponentType,
    ty: json::accessor::Type,
    normalized: bool,
    minmax: Option<(Vec<f32>, Vec<f32>)>,
) -> json::Accessor {
    json::Accessor {
        buffer_view: Some(view),
        byte_offset: Some(USize64(0)),
        count: USize64::from(count),
        component_type: Valid(json::accessor::GenericComponentType(ct)),
        extensions: Default::default(),
        extras: Default::default(),
        type_: Valid(ty),
        min: minmax.as_ref().map(|m| json::Value::from(m.0.clone())),
        max: minmax.map(|m| json::Value::from(m.1)),
        name: None,
        normalized,
        sparse: None,
    }
}

/// An 8-bit sRGB colour as glTF's linear COLOR_0 (IEC 61966-2-1 decoding),
/// 16-bit normalised RGBA with alpha 1.
pub fn linear_rgba16(c: [u8; 3]) -> [u16; 4] {
    let lin = |v: u8| {
        let x = v as f64 / 255.0;
        let l = if x <= 0.04045 {
            x / 12.92
        } else {
            ((x + 0.055) / 1.055).powf(2.4)
        };
        (l * 65535.0).round() as u16
    };
    [lin(c[0]), lin(c[1]), lin(c[2]), u16::MAX]
}

fn linear_rgba(c: &[[u8; 3]]) -> Vec<[u16; 4]> {
    c.iter().map(|&c| linear_rgba16(c)).collect()
}

/// Streams points into spool files (one per attribute, plus indices for
/// discs); `finish` writes the document and the binary buffer.
pub struct GltfSink {
    path: std::path::PathBuf,
    kind: Geometry,
    spool: Spool,
    points: usize,
    mesh_indices: usize,
    lo: [f32; 3],
    hi: [f32; 3],
    /// The node's translation (Z-up), the origin rounded to an integer ...
    shift: [f32; 3],
    /// ... and what that rounding left, added to every position.
    rest: [f64; 3],
    /// Quantized and meshopt-compressed buffers (`compress.rs`).
    compress: bool,
}

impl GltfSink {
    pub fn create(path: &Path, kind: GltfKind) -> Result<GltfSink, WriteError> {
        GltfSink::create_as(path, kind.into())
    }

    /// A sink of `kind`, a mesh's too.
    fn create_as(path: &Path, kind: Geometry) -> Result<GltfSink, WriteError> {
        let names: &[&str] = match kind {
            Geometry::Points => &["position", "normal", "color", "radius", "quality"],
            Geometry::Discs => &["position", "normal", "color", "indices"],
            Geometry::Mesh => &["position", "normal", "color", "indices"],
            Geometry::Instanced => &["translation", "rotation", "scale", "color"],
        };
        Ok(GltfSink {
            path: path.to_path_buf(),
            kind,
            spool: Spool::new(path, names)?,
            points: 0,
            mesh_indices: 0,
            lo: [f32::INFINITY; 3],
            hi: [f32::NEG_INFINITY; 3],
            shift: [0.0; 3],
            rest: [0.0; 3],
            compress: false,
        })
    }

    /// Writes the buffers quantized (KHR_mesh_quantization: positions as
    /// 16-bit integers on the bounding box's longest side, dequantized by a
    /// child node's translation and uniform scale, so each coordinate is
    /// within `side / 131070` of the float one; normals as 10-bit
    /// octahedral, within 0.25 degrees) and compressed with meshoptimizer's codecs
    /// (EXT_meshopt_compression, required); colours, radii and instance
    /// translations and scales are kept exactly. The writer then holds one
    /// attribute stream in memory at a time when it finishes.
    pub fn compressed(mut self, on: bool) -> GltfSink {
        self.compress = on;
        self
    }

    /// Points given relative to `origin`: the node is translated to the
    /// origin rounded to an integer (exact in f32 and in the JSON's shortest
    /// decimal below 2^24, so readers in f32 and in f64 agree), and the
    /// positions are written relative to that (the rounding's remainder
    /// added in f64, then rounded once).
    pub fn at(mut self, origin: [f64; 3]) -> GltfSink {
        self.shift = origin.map(|o| o.round() as f32);
        self.rest = [0, 1, 2].map(|a| origin[a] - self.shift[a] as f64);
        self
    }

    /// A position as the buffer holds it.
    fn local(&self, p: [f32; 3]) -> [f32; 3] {
        if self.rest == [0.0; 3] {
            p
        } else {
            [0, 1, 2].map(|a| (p[a] as f64 + self.rest[a]) as f32)
        }
    }

    fn locals(&self, p: &[[f32; 3]]) -> Vec<[f32; 3]> {
        p.iter().map(|&q| self.local(q)).collect()
    }

    fn grow(&mut self, p: [f32; 3]) {
        for a in 0..3 {
            self.lo[a] = self.lo[a].min(p[a]);
            self.hi[a] = self.hi[a].max(p[a]);
        }
    }

    fn vertices(&self) -> usize {
        match self.kind {
            Geometry::Points | Geometry::Mesh | Geometry::Instanced => self.points,
            Geometry::Discs => self.points * (DISC_SIDES + 1),
        }
    }

    fn indices(&self) -> usize {
        match self.kind {
            Geometry::Points => 0,
            Geometry::Discs => self.points * 3 * DISC_SIDES,
            Geometry::Mesh => self.mesh_indices,
            Geometry::Instanced => 0,
        }
    }
}

impl PointSink for GltfSink {
    fn push(&mut self, pts: &PointSet) -> Result<(), WriteError> {
        match self.kind {
            // only write_mesh makes a mesh's sink, and pushes no points
            Geometry::Mesh => unreachable!("a mesh's glTF sink takes no points"),
            Geometry::Instanced => {
                let pos = self.locals(&pts.pos);
                for p in &pos {
                    self.grow(*p);
                }
                let rot: Vec<[f32; 4]> = pts
                    .nrm
                    .iter()
                    .map(|&n| {
                        let q = crate::ply::quat_z_to(n);
                        [q[1], q[2], q[3], q[0]]
                    })
                    .collect();
                let scale: Vec<[f32; 3]> = pts.radius.iter().map(|&r| [r, r, r]).collect();
                self.spool.append(0, &crate::le::le_bytes(&pos))?;
                self.spool.append(1, &crate::le::le_bytes(&rot))?;
                self.spool.append(2, &crate::le::le_bytes(&scale))?;
                self.spool
                    .append(3, &crate::le::le_bytes(&linear_rgba(&pts.color)))?;
            }
            Geometry::Points => {
                let pos = self.locals(&pts.pos);
                for p in &pos {
                    self.grow(*p);
                }
                self.spool.append(0, &crate::le::le_bytes(&pos))?;
                self.spool.append(1, &crate::le::le_bytes(&pts.nrm))?;
                self.spool
                    .append(2, &crate::le::le_bytes(&linear_rgba(&pts.color)))?;
                self.spool.append(3, &crate::le::le_bytes(&pts.radius))?;
                self.spool.append(4, &crate::le::le_bytes(&pts.quality))?;
            }
            Geometry::Discs => {
                let k = DISC_SIDES + 1;
                let mut pos = Vec::with_capacity(pts.len() * k);
                let mut nrm = Vec::with_capacity(pts.len() * k);
                let mut col = Vec::with_capacity(pts.len() * k);
                let mut idx: Vec<u32> = Vec::with_capacity(pts.len() * 3 * DISC_SIDES);
                for i in 0..pts.len() {
                    let (c, n, r) = (self.local(pts.pos[i]), pts.nrm[i], pts.radius[i]);
                    let (u, v) = pss_core::cpu::common::tangents(n);
                    let base = ((self.points + i) * k) as u32;
                    pos.push(c);
                    for s in 0..DISC_SIDES {
                        let th = 2.0 * std::f32::consts::PI * s as f32 / DISC_SIDES as f32;
                        let (cs, sn) = (th.cos() * r, th.sin() * r);
                        pos.push([0, 1, 2].map(|a| c[a] + cs * u[a] + sn * v[a]));
                        idx.extend_from_slice(&[
                            base,
                            base + 1 + s as u32,
                            base + 1 + ((s + 1) % DISC_SIDES) as u32,
                        ]);
                    }
                    let rgba = linear_rgba16(pts.color[i]);
                    for _ in 0..k {
                        nrm.push(n);
                        col.push(rgba);
                    }
                }
                for p in &pos {
                    self.grow(*p);
                }
                self.spool.append(0, &crate::le::le_bytes(&pos))?;
                self.spool.append(1, &crate::le::le_bytes(&nrm))?;
                self.spool.append(2, &crate::le::le_bytes(&col))?;
                self.spool.append(3, &crate::le::le_bytes(&idx))?;
            }
        }
        self.points += pts.len();
        Ok(())
    }

    fn finish(self: Box<Self>) -> Result<(), WriteError> {
        if self.compress {
            return compress::finish(*self);
        }
        if self.kind == Geometry::Instanced {
            return finish_instanced(*self);
        }
        let verts = self.vertices();
        let indices = self.indices();
        let GltfSink {
            path,
            kind,
            spool,
            lo,
            hi,
            shift,
            ..
        } = *self;
        let bounds = if verts > 0 {
            (lo, hi)
        } else {
            ([0.0; 3], [0.0; 3])
        };
        let attributes = attrs(kind);
        let bin_len: usize = attributes.iter().map(|a| a.elem * verts).sum::<usize>() + 4 * indices;
        let parts = attributes.len() + (indices > 0) as usize;
        let copy_all = |w: &mut std::io::BufWriter<std::fs::File>,
                        p: &mut crate::spool::Parts|
         -> std::io::Result<()> {
            for i in 0..parts {
                p.copy(i, w)?;
            }
            Ok(())
        };
        let glb = is_glb(&path);
        let root = document(
            kind,
            verts,
            indices,
            bounds,
            bin_uri(&path, glb),
            translation(shift),
        );
        emit(&path, spool, &root, bin_len, glb, copy_all)
    }
}

/// The unit disc of the instanced variant: centre and rim in the XY plane,
/// normal +Z, as (positions, indices).
fn unit_disc() -> (Vec<[f32; 3]>, Vec<u32>) {
    let mut pos = vec![[0.0f32; 3]];
    let mut idx = Vec::new();
    for s in 0..DISC_SIDES {
        let th = 2.0 * std::f32::consts::PI * s as f32 / DISC_SIDES as f32;
        pos.push([th.cos(), th.sin(), 0.0]);
        idx.extend_from_slice(&[0, 1 + s as u32, 1 + ((s + 1) % DISC_SIDES) as u32]);
    }
    (pos, idx)
}

/// Writes the instanced variant: the disc's own buffer views first, then
/// the per-instance streams from the spool.
fn finish_instanced(sink: GltfSink) -> Result<(), WriteError> {
    let GltfSink {
        path,
        spool,
        points: n,
        shift,
        ..
    } = sink;
    let (disc, idx) = unit_disc();
    let nrm = vec![[0.0f32, 0.0, 1.0]; disc.len()];
    let mut head: Vec<u8> = Vec::new();
    head.extend_from_slice(&crate::le::le_bytes(&disc));
    head.extend_from_slice(&crate::le::le_bytes(&nrm));
    head.extend_from_slice(&crate::le::le_bytes(&idx));
    let bin_len = head.len() + n * (12 + 16 + 12 + 8);
    let glb = is_glb(&path);
    let uri = bin_uri(&path, glb);

    let mut root = json::Root::default();
    root.asset.generator = Some(format!("pss {}", env!("CARGO_PKG_VERSION")));
    root.extensions_used = vec!["EXT_mesh_gpu_instancing".into()];
    let buffer = root.push(json::Buffer {
        byte_length: USize64::from(bin_len),
        extensions: Default::default(),
        extras: Default::default(),
        name: None,
        uri,
    });
    let mut offset = 0usize;
    let mut acc = |root: &mut json::Root,
                   len: usize,
                   count: usize,
                   ct,
                   ty,
                   normalized: bool,
                   target: Option<json::buffer::Target>,
                   minmax: Option<(Vec<f32>, Vec<f32>)>| {
        let view = root.push(json::buffer::View {
            buffer,
            byte_length: USize64::from(len),
            byte_offset: Some(USize64::from(offset)),
            byte_stride: None,
            extensions: Default::default(),
            extras: Default::default(),
            name: None,
            target: target.map(Valid),
        });
        offset += len;
        root.push(accessor(view, count, ct, ty, normalized, minmax))
    };
    let lo: Vec<f32> = (0..3)
        .map(|a| disc.iter().map(|p| p[a]).fold(f32::INFINITY, f32::min))
        .collect();
    let hi: Vec<f32> = (0..3)
        .map(|a| disc.iter().map(|p| p[a]).fold(f32::NEG_INFINITY, f32::max))
        .collect();
    let a_pos = acc(
        &mut root,
        12 * disc.len(),
        disc.len(),
        ComponentType::F32,
        Type::Vec3,
        false,
        Some(json::buffer::Target::ArrayBuffer),
        Some((lo, hi)),
    );
    let a_nrm = acc(
        &mut root,
        12 * disc.len(),
        disc.len(),
        ComponentType::F32,
        Type::Vec3,
        false,
        Some(json::buffer::Target::ArrayBuffer),
        None,
    );
    let a_idx = acc(
        &mut root,
        4 * idx.len(),
        idx.len(),
        ComponentType::U32,
        Type::Scalar,
        false,
        Some(json::buffer::Target::ElementArrayBuffer),
        None,
    );
    let a_t = acc(
        &mut root,
        12 * n,
        n,
        ComponentType::F32,
        Type::Vec3,
        false,
        None,
        None,
    );
    let a_r = acc(
        &mut root,
        16 * n,
        n,
        ComponentType::F32,
        Type::Vec4,
        false,
        None,
        None,
    );
    let a_s = acc(
        &mut root,
        12 * n,
        n,
        ComponentType::F32,
        Type::Vec3,
        false,
        None,
        None,
    );
    let a_c = acc(
        &mut root,
        8 * n,
        n,
        ComponentType::U16,
        Type::Vec4,
        true,
        None,
        None,
    );
    let mut map = BTreeMap::new();
    map.insert(Valid(json::mesh::Semantic::Positions), a_pos);
    map.insert(Valid(json::mesh::Semantic::Normals), a_nrm);
    // the splat material of the other kinds (metallic 0, roughness 0.8;
    // glTF's default is a metal of roughness 1)
    let mesh = push_mesh(&mut root, Geometry::Instanced, map, Some(a_idx));
    let mut others = serde_json::Map::new();
    others.insert(
        "EXT_mesh_gpu_instancing".into(),
        serde_json::json!({ "attributes": { "TRANSLATION": a_t.value(), "ROTATION": a_r.value(), "SCALE": a_s.value(), "_COLOR_0": a_c.value() } }),
    );
    let node = root.push(json::Node {
        mesh: Some(mesh),
        name: Some("pss instanced splats (Z-up to Y-up)".into()),
        rotation: Some(json::scene::UnitQuaternion(Z_UP_TO_Y_UP)),
        translation: translation(shift),
        extensions: Some(json::extensions::scene::Node { others }),
        ..Default::default()
    });
    set_scene(&mut root, node);
    let copy_all = |w: &mut std::io::BufWriter<std::fs::File>,
                    p: &mut crate::spool::Parts|
     -> std::io::Result<()> {
        w.write_all(&head)?;
        for i in 0..4 {
            p.copy(i, w)?;
        }
        Ok(())
    };
    emit(&path, spool, &root, bin_len, glb, copy_all)
}

/// Writes `root` with its binary buffer (`bin_len` bytes written by
/// `copy_all` from the spool): one `.glb`, or `.gltf` plus its `.bin`.
fn emit<F>(
    path: &Path,
    spool: Spool,
    root: &impl serde::Serialize,
    bin_len: usize,
    glb: bool,
    copy_all: F,
) -> Result<(), WriteError>
where
    F: FnOnce(
        &mut std::io::BufWriter<std::fs::File>,
        &mut crate::spool::Parts,
    ) -> std::io::Result<()>,
{
    let err = |kind: crate::WriteErrorKind| WriteError::new(path, kind);
    if glb {
        let mut json_bytes = json::serialize::to_vec(root)
            .map_err(|e| err(crate::WriteErrorKind::Encode(e.to_string())))?;
        while json_bytes.len() % 4 != 0 {
            json_bytes.push(b' ');
        }
        let total: u32 = (12 + 8 + json_bytes.len() + 8 + bin_len)
            .try_into()
            .map_err(|_| {
                err(crate::WriteErrorKind::Unfit(
                    "output exceeds the 4 GiB limit of binary glTF".into(),
                ))
            })?;
        spool.finish(|w, p| {
            w.write_all(b"glTF")?;
            w.write_all(&2u32.to_le_bytes())?;
            w.write_all(&total.to_le_bytes())?;
            w.write_all(&(json_bytes.len() as u32).to_le_bytes())?;
            w.write_all(b"JSON")?;
            w.write_all(&json_bytes)?;
            w.write_all(&(bin_len as u32).to_le_bytes())?;
            w.write_all(b"BIN\0")?;
            copy_all(w, p)
        })
    } else {
        let text = json::serialize::to_string_pretty(root)
            .map_err(|e| err(crate::WriteErrorKind::Encode(e.to_string())))?;
        spool.finish_as(&path.with_extension("bin"), copy_all)?;
        write_atomic(path, |w| w.write_all(text.as_bytes()))
    }
}

/// Whether `path` names a binary glTF (`.glb`).
fn is_glb(path: &Path) -> bool {
    path.extension()
        .map(|e| e.eq_ignore_ascii_case("glb"))
        .unwrap_or(false)
}

/// The `uri` of the `.bin` beside a `.gltf`; none for a `.glb`.
pub(crate) fn bin_uri(path: &Path, glb: bool) -> Option<String> {
    (!glb).then(|| {
        let name = path.with_extension("bin");
        let name = name.file_name().unwrap_or_default().as_encoded_bytes();
        percent_encode(name)
    })
}

/// A relative URI reference for a file name: every byte but the unreserved
/// ones (RFC 3986: letters, digits, `-._~`) percent-encoded, so `#`, `%`,
/// `?`, spaces and UTF-8 reach the loader as the name.
pub(crate) fn percent_encode(name: &[u8]) -> String {
    let mut s = String::with_capacity(name.len());
    for &b in name {
        if b.is_ascii_alphanumeric() || b"-._~".contains(&b) {
            s.push(b as char);
        } else {
            s.push_str(&format!("%{b:02X}"));
        }
    }
    s
}

/// The document: attributes one after another in the buffer, then indices.
fn document(
    kind: Geometry,
    verts: usize,
    indices: usize,
    (lo, hi): ([f32; 3], [f32; 3]),
    uri: Option<String>,
    translation: Option<[f32; 3]>,
) -> json::Root {
    let attributes = attrs(kind);
    let bin_len: usize = attributes.iter().map(|a| a.elem * verts).sum::<usize>() + 4 * indices;
    let mut root = json::Root::default();
    root.asset.generator = Some(format!("pss {}", env!("CARGO_PKG_VERSION")));
    let buffer = root.push(json::Buffer {
        byte_length: USize64::from(bin_len),
        extensions: Default::default(),
        extras: Default::default(),
        name: None,
        uri,
    });
    let mut offset = 0;
    let mut push_accessor = |root: &mut json::Root,
                             len: usize,
                             count: usize,
                             ct,
                             ty,
                             normalized,
                             target,
                             minmax: bool| {
        let view = root.push(json::buffer::View {
            buffer,
            byte_length: USize64::from(len),
            byte_offset: Some(USize64::from(offset)),
            byte_stride: None,
            extensions: Default::default(),
            extras: Default::default(),
            name: None,
            target: Some(Valid(target)),
        });
        offset += len;
        let bounds = minmax.then(|| (lo.to_vec(), hi.to_vec()));
        root.push(accessor(view, count, ct, ty, normalized, bounds))
    };
    let mut map = BTreeMap::new();
    for (i, a) in attributes.iter().enumerate() {
        let acc = push_accessor(
            &mut root,
            a.elem * verts,
            verts,
            a.ct,
            a.ty,
            a.normalized,
            json::buffer::Target::ArrayBuffer,
            i == 0,
        );
        map.insert(Valid(a.semantic.clone()), acc);
    }
    let idx = (indices > 0).then(|| {
        push_accessor(
            &mut root,
            4 * indices,
            indices,
            ComponentType::U32,
            Type::Scalar,
            false,
            json::buffer::Target::ElementArrayBuffer,
            false,
        )
    });
    let mesh = push_mesh(&mut root, kind, map, idx);
    let node = root.push(json::Node {
        mesh: Some(mesh),
        name: Some("pss (Z-up to Y-up)".into()),
        rotation: Some(json::scene::UnitQuaternion(Z_UP_TO_Y_UP)),
        translation,
        ..Default::default()
    });
    set_scene(&mut root, node);
    root
}

/// The material (none for points) and the mesh of one primitive of `kind`.
fn push_mesh(
    root: &mut json::Root,
    kind: Geometry,
    attributes: BTreeMap<
        json::validation::Checked<json::mesh::Semantic>,
        json::Index<json::Accessor>,
    >,
    indices: Option<json::Index<json::Accessor>>,
) -> json::Index<json::Mesh> {
    let splat = matches!(kind, Geometry::Discs | Geometry::Instanced);
    let material = (kind != Geometry::Points).then(|| {
        root.push(json::Material {
            double_sided: splat,
            name: Some(if splat { "pss splat" } else { "pss surface" }.into()),
            pbr_metallic_roughness: json::material::PbrMetallicRoughness {
                metallic_factor: json::material::StrengthFactor(0.0),
                roughness_factor: json::material::StrengthFactor(0.8),
                ..Default::default()
            },
            ..Default::default()
        })
    });
    root.push(json::Mesh {
        extensions: Default::default(),
        extras: Default::default(),
        name: Some(
            match kind {
                Geometry::Points => "pss points",
                Geometry::Discs => "pss splat discs",
                Geometry::Mesh => "pss mesh",
                Geometry::Instanced => "pss splat disc",
            }
            .into(),
        ),
        primitives: vec![json::mesh::Primitive {
            attributes,
            extensions: Default::default(),
            extras: Default::default(),
            indices,
            material,
            mode: Valid(if kind == Geometry::Points {
                json::mesh::Mode::Points
            } else {
                json::mesh::Mode::Triangles
            }),
            targets: None,
        }],
        weights: None,
    })
}

/// The node's translation for a Z-up shift: glTF applies it after the
/// rotation, so it is the shift rotated into Y-up, `(x, z, -y)`; `None` for 0.
fn translation(shift: [f32; 3]) -> Option<[f32; 3]> {
    (shift != [0.0; 3]).then(|| [shift[0], shift[2], -shift[1]])
}

/// Writes `.glb` (binary) or `.gltf` with a `.bin` beside it, atomically.
pub fn write(path: &Path, pts: &PointSet, kind: GltfKind) -> Result<(), WriteError> {
    let mut s = Box::new(GltfSink::create(path, kind)?);
    s.push(pts)?;
    s.finish()
}

/// Writes a triangle mesh as `.glb` or `.gltf` (+ `.bin`), atomically.
pub fn write_mesh(path: &Path, mesh: &pss_core::mesh::Mesh) -> Result<(), WriteError> {
    write_mesh_at(path, mesh, [0.0; 3])
}

/// [`write_mesh`] of a mesh whose vertices are relative to `origin` (see
/// [`GltfSink::at`]).
pub fn write_mesh_at(
    path: &Path,
    mesh: &pss_core::mesh::Mesh,
    origin: [f64; 3],
) -> Result<(), WriteError> {
    write_mesh_with(path, mesh, origin, false)
}

/// [`write_mesh_at`], quantized and meshopt-compressed when `compress` is
/// set (see [`GltfSink::compressed`]).
pub fn write_mesh_with(
    path: &Path,
    mesh: &pss_core::mesh::Mesh,
    origin: [f64; 3],
    compress: bool,
) -> Result<(), WriteError> {
    write_mesh_colored(path, mesh, None, origin, compress)
}

/// [`write_mesh_with`] with sRGB vertex colours as COLOR_0 (linear, 16-bit;
/// `None`: every vertex the default ivory, as points without colours).
pub fn write_mesh_colored(
    path: &Path,
    mesh: &pss_core::mesh::Mesh,
    colors: Option<&[[u8; 3]]>,
    origin: [f64; 3],
    compress: bool,
) -> Result<(), WriteError> {
    let mut s = Box::new(
        GltfSink::create_as(path, Geometry::Mesh)?
            .at(origin)
            .compressed(compress),
    );
    // compressed: in the vertex cache's and fetch order (a smaller file,
    // the same triangles)
    let reordered;
    let (mesh, colors) = if compress && !mesh.tri.is_empty() {
        let (tri, order) = compress::mesh_order(&mesh.tri, mesh.pos.len());
        let pick = |v: &[[f32; 3]]| order.iter().map(|&o| v[o as usize]).collect();
        reordered = (
            pss_core::mesh::Mesh {
                pos: pick(&mesh.pos),
                nrm: pick(&mesh.nrm),
                tri,
            },
            colors.map(|c| order.iter().map(|&o| c[o as usize]).collect::<Vec<_>>()),
        );
        (&reordered.0, reordered.1.as_deref())
    } else {
        (mesh, colors)
    };
    let pos = s.locals(&mesh.pos);
    for p in &pos {
        s.grow(*p);
    }
    s.spool.append(0, &crate::le::le_bytes(&pos))?;
    s.spool.append(1, &crate::le::le_bytes(&mesh.nrm))?;
    let rgb = match colors {
        Some(c) => linear_rgba(c),
        None => linear_rgba(&vec![pss_core::DEFAULT_COLOR; mesh.pos.len()]),
    };
    s.spool.append(2, &crate::le::le_bytes(&rgb))?;
    s.spool.append(3, &crate::le::le_bytes(&mesh.tri))?;
    s.points = mesh.pos.len();
    s.mesh_indices = 3 * mesh.tri.len();
    s.finish()
}

#[cfg(test)]
mod uri_tests {
    #[test]
    fn buffer_uris_are_percent_encoded() {
        let u = super::bin_uri(std::path::Path::new("/x/a #1%20x?ö.gltf"), false).unwrap();
        assert_eq!(u, "a%20%231%2520x%3F%C3%B6.bin");
        assert_eq!(
            super::bin_uri(std::path::Path::new("plain_name-1.gltf"), false).unwrap(),
            "plain_name-1.bin"
        );
    }
}
