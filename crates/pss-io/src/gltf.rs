//! glTF 2.0 point clouds: one primitive with `mode: 0` (POINTS), POSITION
//! (with min/max), NORMAL, COLOR_0 (the normal as RGB) and `_RADIUS`.
//!
//! Volumes and clouds are Z-up; glTF is Y-up. The points keep their world
//! coordinates in the buffer and the node carries a rotation of -90 degrees
//! about X, which maps +Z to +Y, so models stand upright in Blender.

use crate::atomic::write_atomic;
use crate::sink::{PointSink, Spool};
use crate::WriteError;
use gltf_json as json;
use json::validation::Checked::Valid;
use json::validation::USize64;
use pss_core::PointSet;
use std::collections::BTreeMap;
use std::io::Write;
use std::path::Path;

/// Node rotation (x, y, z, w) taking Z-up to Y-up.
pub const Z_UP_TO_Y_UP: [f32; 4] = [-std::f32::consts::FRAC_1_SQRT_2, 0.0, 0.0, std::f32::consts::FRAC_1_SQRT_2];

/// Streams points into one spool file per attribute; `finish` writes the
/// document and the binary buffer (attributes one after another).
pub struct GltfSink {
    path: std::path::PathBuf,
    spool: Spool,
    count: usize,
    lo: [f32; 3],
    hi: [f32; 3],
}

impl GltfSink {
    pub fn create(path: &Path) -> Result<GltfSink, WriteError> {
        Ok(GltfSink {
            path: path.to_path_buf(),
            spool: Spool::new(path, &["position", "normal", "color", "radius"])?,
            count: 0,
            lo: [f32::INFINITY; 3],
            hi: [f32::NEG_INFINITY; 3],
        })
    }
}

impl PointSink for GltfSink {
    fn push(&mut self, pts: &PointSet) -> Result<(), WriteError> {
        if let Some((lo, hi)) = pts.bounds() {
            for a in 0..3 {
                self.lo[a] = self.lo[a].min(lo[a]);
                self.hi[a] = self.hi[a].max(hi[a]);
            }
        }
        self.count += pts.len();
        self.spool.append(0, bytemuck::cast_slice(&pts.pos))?;
        self.spool.append(1, bytemuck::cast_slice(&pts.nrm))?;
        self.spool.append(2, bytemuck::cast_slice(&pts.normal_colors()))?;
        self.spool.append(3, bytemuck::cast_slice(&pts.radius))
    }

    fn finish(self: Box<Self>) -> Result<(), WriteError> {
        let GltfSink { path, spool, count, lo, hi } = *self;
        let err = |m: String| WriteError { path: path.clone(), msg: m };
        let bounds = if count > 0 { (lo, hi) } else { ([0.0; 3], [0.0; 3]) };
        let glb = path.extension().map(|e| e.eq_ignore_ascii_case("glb")).unwrap_or(false);
        let bin_len = 32 * count;
        let copy_all = |w: &mut std::io::BufWriter<std::fs::File>, parts: &mut crate::sink::Parts| -> std::io::Result<()> {
            for i in 0..4 {
                parts.copy(i, w)?;
            }
            Ok(())
        };
        if glb {
            let root = document(count, bounds, None);
            let mut json_bytes = json::serialize::to_vec(&root).map_err(|e| err(e.to_string()))?;
            while json_bytes.len() % 4 != 0 {
                json_bytes.push(b' ');
            }
            let total = 12 + 8 + json_bytes.len() + 8 + bin_len;
            let total: u32 = total.try_into().map_err(|_| err("output exceeds the 4 GiB limit of binary glTF".into()))?;
            spool.finish(|w, parts| {
                w.write_all(b"glTF")?;
                w.write_all(&2u32.to_le_bytes())?;
                w.write_all(&total.to_le_bytes())?;
                w.write_all(&(json_bytes.len() as u32).to_le_bytes())?;
                w.write_all(b"JSON")?;
                w.write_all(&json_bytes)?;
                w.write_all(&(bin_len as u32).to_le_bytes())?;
                w.write_all(b"BIN\0")?;
                copy_all(w, parts)
            })
        } else {
            let bin_path = path.with_extension("bin");
            let uri = bin_path.file_name().unwrap().to_string_lossy().to_string();
            let root = document(count, bounds, Some(uri));
            let text = json::serialize::to_string_pretty(&root).map_err(|e| err(e.to_string()))?;
            spool.finish_as(&bin_path, copy_all)?;
            write_atomic(&path, |w| w.write_all(text.as_bytes()))
        }
    }
}

/// The document for `n` points laid out as position, normal, colour, radius.
fn document(n: usize, (lo, hi): ([f32; 3], [f32; 3]), uri: Option<String>) -> json::Root {
    let views = [(0, 12 * n), (12 * n, 12 * n), (24 * n, 4 * n), (28 * n, 4 * n)];
    let mut root = json::Root::default();
    root.asset.generator = Some(format!("pss {}", env!("CARGO_PKG_VERSION")));
    let buffer = root.push(json::Buffer {
        byte_length: USize64::from(32 * n),
        extensions: Default::default(),
        extras: Default::default(),
        name: None,
        uri,
    });
    let specs: [(json::accessor::ComponentType, json::accessor::Type, bool); 4] = [
        (json::accessor::ComponentType::F32, json::accessor::Type::Vec3, false),
        (json::accessor::ComponentType::F32, json::accessor::Type::Vec3, false),
        (json::accessor::ComponentType::U8, json::accessor::Type::Vec4, true),
        (json::accessor::ComponentType::F32, json::accessor::Type::Scalar, false),
    ];
    let mut accessors = Vec::new();
    for (i, (off, len)) in views.iter().enumerate() {
        let view = root.push(json::buffer::View {
            buffer,
            byte_length: USize64::from(*len),
            byte_offset: Some(USize64::from(*off)),
            byte_stride: None,
            extensions: Default::default(),
            extras: Default::default(),
            name: None,
            target: Some(Valid(json::buffer::Target::ArrayBuffer)),
        });
        let (ct, ty, normalized) = specs[i];
        accessors.push(root.push(json::Accessor {
            buffer_view: Some(view),
            byte_offset: Some(USize64(0)),
            count: USize64::from(n),
            component_type: Valid(json::accessor::GenericComponentType(ct)),
            extensions: Default::default(),
            extras: Default::default(),
            type_: Valid(ty),
            min: (i == 0).then(|| json::Value::from(lo.to_vec())),
            max: (i == 0).then(|| json::Value::from(hi.to_vec())),
            name: None,
            normalized,
            sparse: None,
        }));
    }
    let mut attributes = BTreeMap::new();
    attributes.insert(Valid(json::mesh::Semantic::Positions), accessors[0]);
    attributes.insert(Valid(json::mesh::Semantic::Normals), accessors[1]);
    attributes.insert(Valid(json::mesh::Semantic::Colors(0)), accessors[2]);
    attributes.insert(Valid(json::mesh::Semantic::Extras("RADIUS".into())), accessors[3]);
    let mesh = root.push(json::Mesh {
        extensions: Default::default(),
        extras: Default::default(),
        name: Some("pss points".into()),
        primitives: vec![json::mesh::Primitive {
            attributes,
            extensions: Default::default(),
            extras: Default::default(),
            indices: None,
            material: None,
            mode: Valid(json::mesh::Mode::Points),
            targets: None,
        }],
        weights: None,
    });
    let node = root.push(json::Node {
        mesh: Some(mesh),
        name: Some("pss (Z-up to Y-up)".into()),
        rotation: Some(json::scene::UnitQuaternion(Z_UP_TO_Y_UP)),
        ..Default::default()
    });
    let scene = root.push(json::Scene { extensions: Default::default(), extras: Default::default(), name: None, nodes: vec![node] });
    root.scene = Some(scene);
    root
}

/// Writes `.glb` (binary) or `.gltf` with a `.bin` beside it, atomically.
pub fn write(path: &Path, pts: &PointSet) -> Result<(), WriteError> {
    let mut s = Box::new(GltfSink::create(path)?);
    s.push(pts)?;
    s.finish()
}
