//! glTF `--compress`: the writer's streams quantized (KHR_mesh_quantization)
//! and encoded with meshoptimizer's codecs (EXT_meshopt_compression, through
//! the `meshopt` crate), in the same geometry and order as the plain file.
//!
//! - POSITION: unsigned 16-bit integers `q` with `p = lo + step q`, where
//!   `lo` is the bounding box's low corner and `step` its longest side over
//!   65535 (one step for every axis, so the dequantizing scale is uniform
//!   and normals stay normals); `lo` and `step` are a child node's
//!   translation and scale under the Z-up to Y-up node, so the positions'
//!   precision does not depend on how far the origin lies. Each coordinate
//!   is within `step / 2` of the float one ([`position_step`]). Where that
//!   would put two distinct points on one (parts far apart in one file),
//!   the positions stay float, `(p - lo) / step` under the same node.
//! - NORMAL: 10-bit octahedral ([`NORMAL_BITS`], meshopt's OCTAHEDRAL
//!   filter) decoded into normalized shorts: within 0.25 degrees
//!   ([`NORMAL_DEGREES`]).
//! - Instance ROTATION: meshopt's QUATERNION filter ([`ROTATION_BITS`]) into
//!   normalized shorts.
//! - COLOR_0 / `_COLOR_0` (16-bit linear), `_RADIUS`, `_QUALITY`, instance TRANSLATION
//!   and SCALE (float: EXT_mesh_gpu_instancing allows no integers there),
//!   the instanced disc and every index: exact.
//!
//! Every buffer view is compressed: vertex data with the attribute codec
//! (`ATTRIBUTES`, bitstream version 0, header 0xa0, as EXT_meshopt_compression
//! specifies; KHR_meshopt_compression reads it too), indices with the
//! triangle codec (`TRIANGLES`). The views' uncompressed layout points into
//! a fallback buffer without data (marked `fallback`), so
//! EXT_meshopt_compression (and KHR_mesh_quantization where positions are
//! quantized) are required extensions.

use super::{bin_uri, emit, push_mesh, translation, unit_disc, Geometry, GltfSink, Z_UP_TO_Y_UP};
use crate::WriteError;
use gltf_json as json;
use json::accessor::{ComponentType, Type};
use json::validation::Checked::Valid;
use json::validation::USize64;
use std::collections::BTreeMap;
use std::io::Write;

/// Bits per component of the octahedral normals, stored in shorts: 8 bits
/// in bytes (gltfpack's default) err by up to 1.23 degrees, 10 by 0.24, for
/// 14% more bytes on the MNI brain's points (8% on its discs).
pub const NORMAL_BITS: i32 = 10;
/// The normals' largest angular error in degrees, as a reader sees them
/// (measured over 10^6 directions: 0.236).
pub const NORMAL_DEGREES: f64 = 0.25;
/// Bits per component of the instances' quaternions (stored in shorts).
pub const ROTATION_BITS: i32 = 12;
/// Quantization steps along the bounding box's longest side.
pub const POSITION_LEVELS: f64 = 65535.0;

const EXT: &str = "EXT_meshopt_compression";
const QUANT: &str = "KHR_mesh_quantization";

/// The quantization step of positions whose bounding box is `lo..hi`: the
/// longest side over [`POSITION_LEVELS`], rounded up in f32 so that `hi`
/// is at most 65535 steps from `lo` (1 for an empty or single-point box).
pub fn position_step(lo: [f32; 3], hi: [f32; 3]) -> f32 {
    let side = (0..3)
        .map(|a| hi[a] as f64 - lo[a] as f64)
        .fold(0.0f64, f64::max);
    if !(side > 0.0) || !side.is_finite() {
        return 1.0;
    }
    let mut step = (side / POSITION_LEVELS) as f32;
    while (step as f64) * POSITION_LEVELS < side {
        step = step.next_up();
    }
    step
}

/// How a view is encoded.
#[derive(Clone, Copy, PartialEq)]
enum Mode {
    Attributes(Option<&'static str>),
    Triangles,
}

/// The document being built: compressed data in buffer 0 (the GLB's binary
/// chunk or the `.bin`), the views' decoded layout in buffer 1 (the fallback).
struct Doc {
    root: json::Root,
    bin: Vec<u8>,
    fallback: usize,
    path: std::path::PathBuf,
    /// Node values written as the f64 that equals their f32 (see
    /// [`Doc::exact`]).
    exact: Vec<(usize, &'static str, Vec<f32>)>,
}

impl Doc {
    fn new(path: &std::path::Path, uri: Option<String>) -> Doc {
        let mut root = json::Root::default();
        root.asset.generator = Some(format!("pss {}", env!("CARGO_PKG_VERSION")));
        root.push(json::Buffer {
            byte_length: USize64(0),
            extensions: Default::default(),
            extras: Default::default(),
            name: None,
            uri,
        });
        Doc {
            root,
            bin: Vec::new(),
            fallback: 0,
            path: path.to_path_buf(),
            exact: Vec::new(),
        }
    }

    /// Writes node `node`'s `key` (its translation or scale) in the JSON
    /// as the f64 equal to each f32 instead of the f32's shortest decimal,
    /// which a reader in f64 takes for a value up to half an f32 ulp away:
    /// readers in f32 and f64 then dequantize with the same numbers, and the
    /// positions stay within half a step for both.
    fn exact(&mut self, node: json::Index<json::Node>, key: &'static str, v: &[f32]) {
        self.exact.push((node.value(), key, v.to_vec()));
    }

    fn err(&self, e: impl std::fmt::Display) -> WriteError {
        WriteError::new(
            &self.path,
            crate::WriteErrorKind::Encode(format!("meshopt compression: {e}")),
        )
    }

    /// A view of `count` elements of `stride` bytes as the decoder gives
    /// them back, `encoded` as meshopt wrote them.
    fn view(
        &mut self,
        encoded: Vec<u8>,
        stride: usize,
        count: usize,
        mode: Mode,
        target: Option<json::buffer::Target>,
    ) -> json::Index<json::buffer::View> {
        let mut ext = serde_json::json!({
            "buffer": 0,
            "byteOffset": self.bin.len(),
            "byteLength": encoded.len(),
            "byteStride": stride,
            "count": count,
            "mode": match mode {
                Mode::Attributes(_) => "ATTRIBUTES",
                Mode::Triangles => "TRIANGLES",
            },
        });
        if let Mode::Attributes(Some(f)) = mode {
            ext["filter"] = f.into();
        }
        let mut others = serde_json::Map::new();
        others.insert(EXT.into(), ext);
        let view = self.root.push(json::buffer::View {
            buffer: json::Index::new(1),
            byte_length: USize64::from(stride * count),
            byte_offset: Some(USize64::from(self.fallback)),
            // vertex data states its stride (elements padded to 4 bytes);
            // index views may not
            byte_stride: matches!(mode, Mode::Attributes(_))
                .then_some(json::buffer::Stride(stride)),
            extensions: Some(json::extensions::buffer::View { others }),
            extras: Default::default(),
            name: None,
            target: target.map(Valid),
        });
        self.fallback += (stride * count).next_multiple_of(4);
        self.bin.extend_from_slice(&encoded);
        self.bin.resize(self.bin.len().next_multiple_of(4), 0);
        view
    }

    /// Vertex data encoded by the attribute codec (version 0, as
    /// EXT_meshopt_compression requires), with an optional filter.
    #[allow(clippy::too_many_arguments)]
    fn attribute<T: crate::le::LeScalars>(
        &mut self,
        data: &[T],
        ct: ComponentType,
        ty: Type,
        normalized: bool,
        filter: Option<&'static str>,
        target: Option<json::buffer::Target>,
        minmax: Option<(Vec<f32>, Vec<f32>)>,
    ) -> Result<json::Index<json::Accessor>, WriteError> {
        let stride = std::mem::size_of::<T>();
        debug_assert!(stride.is_multiple_of(4) && stride <= 256);
        // bitstream version 0: the one EXT_meshopt_compression defines
        // the codec keeps bytes as they are: little-endian values in
        let encoded = meshopt::encode_vertex_buffer_level(&crate::le::to_le(data), 2, Some(0))
            .map_err(|e| self.err(e))?;
        let view = self.view(
            encoded,
            stride,
            data.len(),
            Mode::Attributes(filter),
            target,
        );
        Ok(self.accessor(view, data.len(), ct, ty, normalized, minmax))
    }

    /// Triangle indices encoded by the triangle codec, as 16-bit indices
    /// when every vertex index fits (below 65535), else 32-bit.
    fn triangles(
        &mut self,
        idx: &[u32],
        vertices: usize,
    ) -> Result<json::Index<json::Accessor>, WriteError> {
        let encoded = meshopt::encode_index_buffer(idx, vertices).map_err(|e| self.err(e))?;
        let (stride, ct) = if vertices <= 65535 {
            (2, ComponentType::U16)
        } else {
            (4, ComponentType::U32)
        };
        let view = self.view(
            encoded,
            stride,
            idx.len(),
            Mode::Triangles,
            Some(json::buffer::Target::ElementArrayBuffer),
        );
        Ok(self.accessor(view, idx.len(), ct, Type::Scalar, false, None))
    }

    fn accessor(
        &mut self,
        view: json::Index<json::buffer::View>,
        count: usize,
        ct: ComponentType,
        ty: Type,
        normalized: bool,
        minmax: Option<(Vec<f32>, Vec<f32>)>,
    ) -> json::Index<json::Accessor> {
        self.root
            .push(super::accessor(view, count, ct, ty, normalized, minmax))
    }

    /// Writes the file: the fallback buffer sized, the extensions declared.
    fn finish(
        mut self,
        spool: crate::spool::Spool,
        glb: bool,
        quantized: bool,
    ) -> Result<(), WriteError> {
        self.root.buffers[0].byte_length = USize64::from(self.bin.len());
        let mut fb = serde_json::Map::new();
        fb.insert(EXT.into(), serde_json::json!({ "fallback": true }));
        self.root.push(json::Buffer {
            byte_length: USize64::from(self.fallback.max(1)),
            extensions: Some(json::extensions::buffer::Buffer { others: fb }),
            extras: Default::default(),
            name: Some("uncompressed layout (EXT_meshopt_compression fallback, no data)".into()),
            uri: None,
        });
        let mut required = vec![EXT.to_string()];
        if quantized {
            required.push(QUANT.into());
        }
        for e in &required {
            if !self.root.extensions_used.contains(e) {
                self.root.extensions_used.push(e.clone());
            }
        }
        self.root.extensions_required = required;
        let Doc {
            root,
            bin,
            path,
            exact,
            ..
        } = self;
        // through the text, so that every other number keeps its f32's
        // shortest decimal (the plain files' node rotation, to the digit)
        let err = |e: serde_json::Error| {
            WriteError::new(&path, crate::WriteErrorKind::Encode(e.to_string()))
        };
        let text = serde_json::to_vec(&root).map_err(err)?;
        let mut root: serde_json::Value = serde_json::from_slice(&text).map_err(err)?;
        for (node, key, v) in exact {
            root["nodes"][node][key] = v.iter().map(|&x| x as f64).collect();
        }
        let copy = |w: &mut std::io::BufWriter<std::fs::File>,
                    _: &mut crate::spool::Parts|
         -> std::io::Result<()> { w.write_all(&bin) };
        emit(&path, spool, &root, bin.len(), glb, copy)
    }
}

/// Positions quantized on their box: `(q, min q, max q)`, the fourth
/// component 0 (elements padded to 8 bytes).
fn quantize_positions(
    pos: &[[f32; 3]],
    lo: [f32; 3],
    step: f32,
) -> (Vec<[u16; 4]>, Vec<f32>, Vec<f32>) {
    let mut qlo = [u16::MAX; 3];
    let mut qhi = [0u16; 3];
    let q: Vec<[u16; 4]> = pos
        .iter()
        .map(|p| {
            let mut q = [0u16; 4];
            for a in 0..3 {
                let v = ((p[a] as f64 - lo[a] as f64) / step as f64).round();
                q[a] = v.clamp(0.0, 65535.0) as u16;
                qlo[a] = qlo[a].min(q[a]);
                qhi[a] = qhi[a].max(q[a]);
            }
            q
        })
        .collect();
    if pos.is_empty() {
        (qlo, qhi) = ([0; 3], [0; 3]);
    }
    (
        q,
        qlo.iter().map(|&v| v as f32).collect(),
        qhi.iter().map(|&v| v as f32).collect(),
    )
}

/// Whether quantizing `pos` as `q` puts two distinct positions on one.
pub(crate) fn merges(pos: &[[f32; 3]], q: &[[u16; 4]]) -> bool {
    let distinct: std::collections::HashSet<[u32; 3]> =
        pos.iter().map(|p| p.map(f32::to_bits)).collect();
    let quantized: std::collections::HashSet<[u16; 3]> =
        q.iter().map(|v| [v[0], v[1], v[2]]).collect();
    quantized.len() < distinct.len()
}

/// Per-component minimum and maximum of `v` (zeros when empty).
fn float_bounds(v: &[[f32; 3]]) -> (Vec<f32>, Vec<f32>) {
    if v.is_empty() {
        return (vec![0.0; 3], vec![0.0; 3]);
    }
    let lo = (0..3)
        .map(|a| v.iter().map(|p| p[a]).fold(f32::INFINITY, f32::min))
        .collect();
    let hi = (0..3)
        .map(|a| v.iter().map(|p| p[a]).fold(f32::NEG_INFINITY, f32::max))
        .collect();
    (lo, hi)
}

/// Unit normals as octahedral at [`NORMAL_BITS`] in shorts (meshopt's
/// OCTAHEDRAL filter input; the decoder writes normalized shorts).
fn octahedral(nrm: &[[f32; 3]]) -> Vec<[i16; 4]> {
    let v: Vec<[f32; 4]> = nrm.iter().map(|n| [n[0], n[1], n[2], 0.0]).collect();
    meshopt::encode_filter_oct::<i16>(&v, NORMAL_BITS)
}

/// Writes a compressed points, discs or mesh file, or the instanced one.
/// The order a compressed mesh is written in: triangles reordered for the
/// post-transform vertex cache (meshoptimizer's `optimizeVertexCache`), then
/// vertices numbered in the order those triangles first use them (the
/// fetch order, written here rather than by the crate's remap, whose table
/// is cut short when a vertex is unused); unused vertices keep their place
/// at the end. Both codecs then see neighbours next to each other: the
/// index codec's deltas and the vertex codec's byte deltas shrink. Returns
/// the new triangles and, for each new vertex, its old index.
pub(crate) fn mesh_order(tri: &[[u32; 3]], vertices: usize) -> (Vec<[u32; 3]>, Vec<u32>) {
    let flat: &[u32] = bytemuck::cast_slice(tri);
    let cached = meshopt::optimize_vertex_cache(flat, vertices);
    let mut new_of = vec![u32::MAX; vertices];
    let mut order: Vec<u32> = Vec::with_capacity(vertices);
    let mut take = |v: usize, order: &mut Vec<u32>| {
        if new_of[v] == u32::MAX {
            new_of[v] = order.len() as u32;
            order.push(v as u32);
        }
        new_of[v]
    };
    let out: Vec<[u32; 3]> = cached
        .chunks_exact(3)
        .map(|t| [0, 1, 2].map(|k| take(t[k] as usize, &mut order)))
        .collect();
    for v in 0..vertices {
        take(v, &mut order);
    }
    (out, order)
}

pub(super) fn finish(sink: GltfSink) -> Result<(), WriteError> {
    if sink.kind == Geometry::Instanced {
        return finish_instanced(sink);
    }
    let verts = sink.vertices();
    let indices = sink.indices();
    let GltfSink {
        path,
        kind,
        mut spool,
        lo,
        hi,
        shift,
        ..
    } = sink;
    let glb = super::is_glb(&path);
    let mut doc = Doc::new(&path, bin_uri(&path, glb));
    let (lo, hi) = if verts > 0 {
        (lo, hi)
    } else {
        ([0.0; 3], [0.0; 3])
    };
    let step = position_step(lo, hi);
    let mut map = BTreeMap::new();
    use json::mesh::Semantic;
    {
        let pos: Vec<[f32; 3]> = spool.read(0)?;
        let (q, qlo, qhi) = quantize_positions(&pos, lo, step);
        // never merge points: when 16 bits over the box would put two
        // distinct positions on one (parts far apart, two horses 183 units
        // apart: 88% of the points merged), the positions stay float, in
        // the same steps (the node dequantizes them alike)
        let a = if merges(&pos, &q) {
            let f: Vec<[f32; 3]> = pos
                .iter()
                .map(|p| [0, 1, 2].map(|a| ((p[a] as f64 - lo[a] as f64) / step as f64) as f32))
                .collect();
            let (flo, fhi) = float_bounds(&f);
            drop(pos);
            doc.attribute(
                &f,
                ComponentType::F32,
                Type::Vec3,
                false,
                None,
                Some(json::buffer::Target::ArrayBuffer),
                Some((flo, fhi)),
            )?
        } else {
            drop(pos);
            doc.attribute(
                &q,
                ComponentType::U16,
                Type::Vec3,
                false,
                None,
                Some(json::buffer::Target::ArrayBuffer),
                Some((qlo, qhi)),
            )?
        };
        map.insert(Valid(Semantic::Positions), a);
    }
    {
        let nrm: Vec<[f32; 3]> = spool.read(1)?;
        let oct = octahedral(&nrm);
        drop(nrm);
        let a = doc.attribute(
            &oct,
            ComponentType::I16,
            Type::Vec3,
            true,
            Some("OCTAHEDRAL"),
            Some(json::buffer::Target::ArrayBuffer),
            None,
        )?;
        map.insert(Valid(Semantic::Normals), a);
    }
    {
        let col: Vec<[u16; 4]> = spool.read(2)?;
        let a = doc.attribute(
            &col,
            ComponentType::U16,
            Type::Vec4,
            true,
            None,
            Some(json::buffer::Target::ArrayBuffer),
            None,
        )?;
        map.insert(Valid(Semantic::Colors(0)), a);
    }
    if kind == Geometry::Points {
        // the points' scalars: _RADIUS and _QUALITY, as float
        for (part, name) in [(3, "RADIUS"), (4, "QUALITY")] {
            let v: Vec<f32> = spool.read(part)?;
            let a = doc.attribute(
                &v,
                ComponentType::F32,
                Type::Scalar,
                false,
                None,
                Some(json::buffer::Target::ArrayBuffer),
                None,
            )?;
            map.insert(Valid(Semantic::Extras(name.into())), a);
        }
    }
    let idx = if indices > 0 {
        // after position, normal and colour
        let idx: Vec<u32> = spool.read(3)?;
        Some(doc.triangles(&idx, verts)?)
    } else {
        None
    };
    let mesh = push_mesh(&mut doc.root, kind, map, idx);
    let child = doc.root.push(json::Node {
        mesh: Some(mesh),
        name: Some("pss quantized positions (KHR_mesh_quantization)".into()),
        translation: (lo != [0.0; 3]).then_some(lo),
        scale: Some([step; 3]),
        ..Default::default()
    });
    if lo != [0.0; 3] {
        doc.exact(child, "translation", &lo);
    }
    doc.exact(child, "scale", &[step; 3]);
    let node = doc.root.push(json::Node {
        children: Some(vec![child]),
        name: Some("pss (Z-up to Y-up)".into()),
        rotation: Some(json::scene::UnitQuaternion(Z_UP_TO_Y_UP)),
        translation: translation(shift),
        ..Default::default()
    });
    super::set_scene(&mut doc.root, node);
    doc.finish(spool, glb, true)
}

/// The instanced variant: the unit disc and the per-instance streams, all
/// compressed; rotations through the QUATERNION filter, the rest exact.
fn finish_instanced(sink: GltfSink) -> Result<(), WriteError> {
    let GltfSink {
        path,
        mut spool,
        points: n,
        shift,
        ..
    } = sink;
    let glb = super::is_glb(&path);
    let mut doc = Doc::new(&path, bin_uri(&path, glb));
    doc.root.extensions_used = vec!["EXT_mesh_gpu_instancing".into()];
    let (disc, didx) = unit_disc();
    let nrm = vec![[0.0f32, 0.0, 1.0]; disc.len()];
    let lo: Vec<f32> = (0..3)
        .map(|a| disc.iter().map(|p| p[a]).fold(f32::INFINITY, f32::min))
        .collect();
    let hi: Vec<f32> = (0..3)
        .map(|a| disc.iter().map(|p| p[a]).fold(f32::NEG_INFINITY, f32::max))
        .collect();
    let target = Some(json::buffer::Target::ArrayBuffer);
    let a_pos = doc.attribute(
        &disc,
        ComponentType::F32,
        Type::Vec3,
        false,
        None,
        target,
        Some((lo, hi)),
    )?;
    let a_nrm = doc.attribute(
        &nrm,
        ComponentType::F32,
        Type::Vec3,
        false,
        None,
        target,
        None,
    )?;
    let a_idx = doc.triangles(&didx, disc.len())?;
    let t: Vec<[f32; 3]> = spool.read(0)?;
    let a_t = doc.attribute(&t, ComponentType::F32, Type::Vec3, false, None, None, None)?;
    drop(t);
    let r: Vec<[f32; 4]> = spool.read(1)?;
    let rq = meshopt::encode_filter_quat(&r, ROTATION_BITS);
    drop(r);
    let a_r = doc.attribute(
        &rq,
        ComponentType::I16,
        Type::Vec4,
        true,
        Some("QUATERNION"),
        None,
        None,
    )?;
    drop(rq);
    let s: Vec<[f32; 3]> = spool.read(2)?;
    let a_s = doc.attribute(&s, ComponentType::F32, Type::Vec3, false, None, None, None)?;
    drop(s);
    let c: Vec<[u16; 4]> = spool.read(3)?;
    let a_c = doc.attribute(&c, ComponentType::U16, Type::Vec4, true, None, None, None)?;
    debug_assert_eq!(c.len(), n);
    drop(c);
    let mut map = BTreeMap::new();
    map.insert(Valid(json::mesh::Semantic::Positions), a_pos);
    map.insert(Valid(json::mesh::Semantic::Normals), a_nrm);
    let mesh = push_mesh(&mut doc.root, Geometry::Instanced, map, Some(a_idx));
    let mut others = serde_json::Map::new();
    others.insert(
        "EXT_mesh_gpu_instancing".into(),
        serde_json::json!({ "attributes": { "TRANSLATION": a_t.value(), "ROTATION": a_r.value(), "SCALE": a_s.value(), "_COLOR_0": a_c.value() } }),
    );
    let node = doc.root.push(json::Node {
        mesh: Some(mesh),
        name: Some("pss instanced splats (Z-up to Y-up)".into()),
        rotation: Some(json::scene::UnitQuaternion(Z_UP_TO_Y_UP)),
        translation: translation(shift),
        extensions: Some(json::extensions::scene::Node { others }),
        ..Default::default()
    });
    super::set_scene(&mut doc.root, node);
    doc.finish(spool, glb, false)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The normals' error as a reader sees it: octahedral at
    /// [`NORMAL_BITS`], decoded by meshopt's filter into normalized shorts,
    /// renormalized; over 10^6 directions (a Fibonacci sphere).
    #[test]
    fn octahedral_normals_stay_within_their_bound() {
        let n = 1_000_000;
        let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
        let nrm: Vec<[f32; 3]> = (0..n)
            .map(|i| {
                let z = 1.0 - 2.0 * (i as f64 + 0.5) / n as f64;
                let r = (1.0 - z * z).sqrt();
                let a = golden * i as f64;
                [(r * a.cos()) as f32, (r * a.sin()) as f32, z as f32]
            })
            .collect();
        let mut oct = octahedral(&nrm);
        meshopt::decode_filter_oct::<i16>(&mut oct);
        let mut worst = 0.0f64;
        for (p, q) in nrm.iter().zip(&oct) {
            let d = q.map(|c| (c as f64 / 32767.0).max(-1.0));
            let len = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
            let dot = (0..3).map(|a| p[a] as f64 * d[a] / len).sum::<f64>();
            worst = worst.max(dot.min(1.0).acos().to_degrees());
        }
        eprintln!("octahedral {NORMAL_BITS}-bit normals: worst {worst:.3} degrees");
        assert!(worst < NORMAL_DEGREES, "{worst}");
    }

    #[test]
    fn the_step_covers_the_longest_side() {
        let (lo, hi) = ([-1.5f32, 2.0, 0.0], [180.25f32, 3.0, 0.5]);
        let s = position_step(lo, hi);
        assert!(s as f64 * POSITION_LEVELS >= 181.75);
        assert!(s as f64 * POSITION_LEVELS < 181.75 * (1.0 + 1e-6));
        assert_eq!(position_step([1.0; 3], [1.0; 3]), 1.0);
        let (q, qlo, qhi) = quantize_positions(&[lo, hi], lo, s);
        assert_eq!(q[0], [0, 0, 0, 0]);
        assert_eq!(q[1][0], 65535);
        assert_eq!((qlo[0], qhi[0]), (0.0, 65535.0));
    }
}
