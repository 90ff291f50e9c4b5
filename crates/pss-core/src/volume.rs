/// Sample type of a volume as stored in its file.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DType {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    F32,
    F64,
}

impl DType {
    pub const ALL: [DType; 8] = [
        DType::I8,
        DType::U8,
        DType::I16,
        DType::U16,
        DType::I32,
        DType::U32,
        DType::F32,
        DType::F64,
    ];

    pub fn size(self) -> usize {
        match self {
            DType::I8 | DType::U8 => 1,
            DType::I16 | DType::U16 => 2,
            DType::I32 | DType::U32 | DType::F32 => 4,
            DType::F64 => 8,
        }
    }

    /// The one sample at the start of `b` (at least [`Self::size`] bytes),
    /// in f64 (exact for every type).
    pub fn value_at(self, b: &[u8], big_endian: bool) -> f64 {
        self.decode_one(&b[..self.size()], big_endian)
    }

    /// Short name as used by `--dtype` and raw file names (`u8`, `f32`, ...).
    pub fn short(self) -> &'static str {
        match self {
            DType::I8 => "i8",
            DType::U8 => "u8",
            DType::I16 => "i16",
            DType::U16 => "u16",
            DType::I32 => "i32",
            DType::U32 => "u32",
            DType::F32 => "f32",
            DType::F64 => "f64",
        }
    }

    /// Accepts short names and the long ones in raw file names (`uint8`, `float32`, ...).
    pub fn parse(s: &str) -> Option<DType> {
        Some(match s.to_ascii_lowercase().as_str() {
            "i8" | "int8" | "sint8" => DType::I8,
            "u8" | "uint8" | "uchar" => DType::U8,
            "i16" | "int16" | "sint16" | "short" => DType::I16,
            "u16" | "uint16" | "ushort" => DType::U16,
            "i32" | "int32" | "sint32" | "int" => DType::I32,
            "u32" | "uint32" | "uint" => DType::U32,
            "f32" | "float" | "float32" => DType::F32,
            "f64" | "double" | "float64" => DType::F64,
            _ => return None,
        })
    }

    /// Decodes `bytes` (exactly `n * size`) into f32 values; a large block
    /// in parallel, written in place (the first touch of a fresh buffer's
    /// pages, most of the cost, shared by the threads).
    pub fn decode(self, bytes: &[u8], big_endian: bool, out: &mut Vec<f32>) {
        use rayon::prelude::*;
        let par = bytes.len() >= PAR_DECODE_BYTES;
        macro_rules! go {
            ($t:ty, $n:expr) => {{
                let one = |c: &[u8]| {
                    let a: [u8; $n] = c.try_into().unwrap();
                    (if big_endian {
                        <$t>::from_be_bytes(a)
                    } else {
                        <$t>::from_le_bytes(a)
                    }) as f32
                };
                if par {
                    out.par_extend(bytes.par_chunks_exact($n).map(one))
                } else {
                    out.extend(bytes.chunks_exact($n).map(one))
                }
            }};
        }
        match self {
            DType::I8 => go!(i8, 1),
            DType::U8 => go!(u8, 1),
            DType::I16 => go!(i16, 2),
            DType::U16 => go!(u16, 2),
            DType::I32 => go!(i32, 4),
            DType::U32 => go!(u32, 4),
            DType::F32 => go!(f32, 4),
            DType::F64 => go!(f64, 8),
        }
    }

    /// One sample (`bytes` exactly `size` long) as stored, in float64 (a
    /// double keeps its value even beyond float32's range).
    pub fn decode_one(self, b: &[u8], big_endian: bool) -> f64 {
        macro_rules! one {
            ($t:ty) => {{
                let a = b.try_into().unwrap();
                (if big_endian {
                    <$t>::from_be_bytes(a)
                } else {
                    <$t>::from_le_bytes(a)
                }) as f64
            }};
        }
        match self {
            DType::I8 => b[0] as i8 as f64,
            DType::U8 => b[0] as f64,
            DType::I16 => one!(i16),
            DType::U16 => one!(u16),
            DType::I32 => one!(i32),
            DType::U32 => one!(u32),
            DType::F32 => one!(f32),
            DType::F64 => one!(f64),
        }
    }

    /// The values a sample of this type can hold (float types: float32's
    /// finite range, which pss computes in).
    pub fn value_limits(self) -> (f64, f64) {
        match self {
            DType::I8 => (i8::MIN as f64, i8::MAX as f64),
            DType::U8 => (0.0, u8::MAX as f64),
            DType::I16 => (i16::MIN as f64, i16::MAX as f64),
            DType::U16 => (0.0, u16::MAX as f64),
            DType::I32 => (i32::MIN as f64, i32::MAX as f64),
            DType::U32 => (0.0, u32::MAX as f64),
            DType::F32 | DType::F64 => (-(f32::MAX as f64), f32::MAX as f64),
        }
    }

    /// Encodes one value (rounded and clamped for integer types).
    pub fn encode(self, v: f32, big_endian: bool, out: &mut Vec<u8>) {
        macro_rules! put {
            ($x:expr) => {
                if big_endian {
                    out.extend_from_slice(&$x.to_be_bytes())
                } else {
                    out.extend_from_slice(&$x.to_le_bytes())
                }
            };
        }
        let r = v.round();
        match self {
            DType::I8 => put!((r.clamp(-128.0, 127.0)) as i8),
            DType::U8 => put!((r.clamp(0.0, 255.0)) as u8),
            DType::I16 => put!((r.clamp(-32768.0, 32767.0)) as i16),
            DType::U16 => put!((r.clamp(0.0, 65535.0)) as u16),
            DType::I32 => put!((r as f64).clamp(i32::MIN as f64, i32::MAX as f64) as i32),
            DType::U32 => put!((r as f64).clamp(0.0, u32::MAX as f64) as u32),
            DType::F32 => put!(v),
            DType::F64 => put!(v as f64),
        }
    }
}

/// A scalar volume. Voxel `(i, j, k)` lies at `origin + (i sx, j sy, k sz)`
/// in world units and is stored at `(k ny + j) nx + i` (x fastest).
#[derive(Clone, Debug)]
pub struct Volume {
    pub dims: [usize; 3],
    pub spacing: [f64; 3],
    pub origin: [f64; 3],
    pub data: Vec<f32>,
    /// The type the samples had in the file.
    pub dtype: DType,
}

impl Volume {
    pub fn len(&self) -> usize {
        self.dims[0] * self.dims[1] * self.dims[2]
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    #[inline]
    pub fn index(&self, i: usize, j: usize, k: usize) -> usize {
        (k * self.dims[1] + j) * self.dims[0] + i
    }

    /// Minimum and maximum over the finite samples; `None` when there are none.
    pub fn value_range(&self) -> Option<(f32, f32)> {
        use rayon::prelude::*;
        let none = (f32::INFINITY, f32::NEG_INFINITY);
        let span = |(lo, hi): (f32, f32), v: &f32| (lo.min(*v), hi.max(*v));
        // in parallel blocks, each a branch-free min / max (which skip NaN)
        // unless it holds an infinity, which is then left out one by one
        let (lo, hi) = self
            .data
            .par_chunks(1 << 16)
            .map(|c| {
                let (lo, hi) = c.iter().fold(none, span);
                if lo.is_finite() && hi.is_finite() {
                    return (lo, hi);
                }
                c.iter().filter(|v| v.is_finite()).fold(none, span)
            })
            .reduce(|| none, |a, b| (a.0.min(b.0), a.1.max(b.1)));
        (lo <= hi).then_some((lo, hi))
    }

    /// The range of the signal without its noise: the 0.1 and 99.9
    /// percentiles of the volume smoothed by a 3x3x3 mean (of the finite
    /// samples), over up to about 2^18 voxels spread evenly through it.
    /// Noise widens min..max (at Gaussian noise of 12% of a 0-255 signal,
    /// min..max spans about 500), and the default iso weight width and
    /// candidate band, 15% of the value range, widened with it until the band
    /// took in the background; smoothing shrinks the noise about 5x and the
    /// percentiles ignore what is left in the tails and single hot voxels.
    /// `None` without finite samples.
    pub fn signal_range(&self) -> Option<(f32, f32)> {
        signal_range_of(self.dims, |i| self.data[i])
    }

    /// Samples that are NaN or infinite: treated as missing everywhere.
    pub fn missing_count(&self) -> usize {
        use rayon::prelude::*;
        self.data
            .par_chunks(1 << 16)
            .map(|c| c.iter().map(|v| !v.is_finite() as usize).sum::<usize>())
            .sum()
    }
}

/// [`Volume::signal_range`] of a `dims` volume whose sample `i` is `at(i)`.
fn signal_range_of(dims: [usize; 3], at: impl Fn(usize) -> f32) -> Option<(f32, f32)> {
    {
        let [nx, ny, nz] = dims;
        let index = |i: usize, j: usize, k: usize| (k * ny + j) * nx + i;
        let n = nx * ny * nz;
        if n == 0 {
            return None;
        }
        let step = ((n as f64 / (1u64 << 18) as f64).cbrt().floor() as usize).max(1);
        let mut v = Vec::with_capacity(n / step.pow(3) + 1);
        for k in (0..nz).step_by(step) {
            for j in (0..ny).step_by(step) {
                for i in (0..nx).step_by(step) {
                    let (mut sum, mut count) = (0f64, 0u32);
                    for c in k.saturating_sub(1)..(k + 2).min(nz) {
                        for b in j.saturating_sub(1)..(j + 2).min(ny) {
                            for a in i.saturating_sub(1)..(i + 2).min(nx) {
                                let x = at(index(a, b, c));
                                if x.is_finite() {
                                    sum += x as f64;
                                    count += 1;
                                }
                            }
                        }
                    }
                    if count > 0 {
                        v.push((sum / count as f64) as f32);
                    }
                }
            }
        }
        if v.is_empty() {
            return None;
        }
        let at = |v: &mut Vec<f32>, q: f64| {
            let k = (((v.len() - 1) as f64) * q).round() as usize;
            *v.select_nth_unstable_by(k, |a, b| a.total_cmp(b)).1
        };
        Some((at(&mut v, 0.001), at(&mut v, 0.999)))
    }
}

impl Volume {
    /// The voxel unit: the geometric mean of the spacing (the spacing itself
    /// when isotropic). Computed on the spacings divided by a power of two
    /// taken from the first, so that scaling the spacing by `2^k` scales the
    /// unit by exactly `2^k` (and powers-of-two scalings give bit-identical
    /// kernel inputs). Needs positive, finite, normal spacings.
    pub fn voxel_unit(&self) -> f64 {
        voxel_unit(self.spacing)
    }

    /// The spacing the kernels see: `spacing / voxel_unit`, near 1 (f32).
    pub fn kernel_spacing(&self) -> [f32; 3] {
        let u = self.voxel_unit();
        self.spacing.map(|s| (s / u) as f32)
    }

    /// Reverses the samples along `axis` (used to make negative spacings positive).
    pub fn flip_axis(&mut self, axis: usize) {
        let [nx, ny, nz] = self.dims;
        for k in 0..nz {
            for j in 0..ny {
                for i in 0..nx {
                    let (mut i2, mut j2, mut k2) = (i, j, k);
                    match axis {
                        0 => i2 = nx - 1 - i,
                        1 => j2 = ny - 1 - j,
                        _ => k2 = nz - 1 - k,
                    }
                    let a = self.index(i, j, k);
                    let b = self.index(i2, j2, k2);
                    if a < b {
                        self.data.swap(a, b);
                    }
                }
            }
        }
    }
}

/// A volume read z slab by z slab: the extraction sees its volume only
/// through this, so that a large one need not be in memory as float32 all
/// at once ([`Volume`]: all of it in memory; [`PackedVolume`]: the samples
/// as stored, decoded a slab at a time).
pub trait VolumeSource: Sync {
    fn dims(&self) -> [usize; 3];
    fn spacing(&self) -> [f64; 3];
    fn origin(&self) -> [f64; 3];
    /// See [`Volume::value_range`].
    fn value_range(&self) -> Option<(f32, f32)>;
    /// See [`Volume::signal_range`].
    fn signal_range(&self) -> Option<(f32, f32)>;
    /// See [`Volume::missing_count`].
    fn missing_count(&self) -> usize;
    /// The slices `k0 .. k1` as a volume (its origin at slice `k0`).
    fn slab(&self, k0: usize, k1: usize) -> std::borrow::Cow<'_, Volume>;
    /// The sample of voxel `(i, j, k)`.
    fn value(&self, i: usize, j: usize, k: usize) -> f32;
    /// Bytes its samples take in memory.
    fn resident_bytes(&self) -> u64;
    /// See [`Volume::voxel_unit`].
    fn voxel_unit(&self) -> f64 {
        voxel_unit(self.spacing())
    }
    /// See [`Volume::kernel_spacing`].
    fn kernel_spacing(&self) -> [f32; 3] {
        let u = self.voxel_unit();
        self.spacing().map(|s| (s / u) as f32)
    }
    /// Voxels in all.
    fn voxels(&self) -> usize {
        self.dims().iter().product()
    }
    /// The first slice that holds samples: the slices below it are absent
    /// (read as missing, never stored; [`Placed`]), so the extraction neither
    /// sweeps nor decodes them.
    fn data_start(&self) -> usize {
        0
    }
}

/// The slices of a larger volume from slice `first` on (a distributed
/// task's z slab, `pss.dask`): its dims, origin and voxel positions are the
/// whole's, the slices below `first` are missing (NaN) without being
/// stored, so the slab's points are the whole's, bit for bit, for the
/// candidates the slab's halo covers, in the memory of the slab.
#[derive(Clone, Debug)]
pub struct Placed {
    /// The slab itself (its origin: the whole's at slice `first`).
    pub vol: Volume,
    /// Its first slice's index in the whole.
    pub first: usize,
    /// The whole volume's origin.
    pub origin: [f64; 3],
}

impl VolumeSource for Placed {
    fn dims(&self) -> [usize; 3] {
        let [nx, ny, nz] = self.vol.dims;
        [nx, ny, self.first + nz]
    }
    fn spacing(&self) -> [f64; 3] {
        self.vol.spacing
    }
    fn origin(&self) -> [f64; 3] {
        self.origin
    }
    fn value_range(&self) -> Option<(f32, f32)> {
        self.vol.value_range()
    }
    fn signal_range(&self) -> Option<(f32, f32)> {
        self.vol.signal_range()
    }
    /// The slab's missing samples (the absent slices are not counted).
    fn missing_count(&self) -> usize {
        self.vol.missing_count()
    }
    fn value(&self, i: usize, j: usize, k: usize) -> f32 {
        if k < self.first {
            f32::NAN
        } else {
            self.vol.value(i, j, k - self.first)
        }
    }
    fn resident_bytes(&self) -> u64 {
        self.vol.resident_bytes()
    }
    fn data_start(&self) -> usize {
        self.first
    }
    /// The slab itself when asked for exactly its slices, else a copy;
    /// slices below `first` come as NaN.
    fn slab(&self, k0: usize, k1: usize) -> std::borrow::Cow<'_, Volume> {
        let [nx, ny, nz] = self.dims();
        assert!(k0 <= k1 && k1 <= nz, "slab {k0}..{k1} of {nz} slices");
        if (k0, k1) == (self.first, nz) {
            return std::borrow::Cow::Borrowed(&self.vol);
        }
        let plane = nx * ny;
        let below = self.first.clamp(k0, k1) - k0;
        let mut data = vec![f32::NAN; below * plane];
        let from = k0.max(self.first) - self.first;
        let to = k1.max(self.first) - self.first;
        data.extend_from_slice(&self.vol.data[from * plane..to * plane]);
        let mut origin = self.origin;
        origin[2] += k0 as f64 * self.vol.spacing[2];
        std::borrow::Cow::Owned(Volume {
            dims: [nx, ny, k1 - k0],
            spacing: self.vol.spacing,
            origin,
            data,
            dtype: self.vol.dtype,
        })
    }
}

impl VolumeSource for Volume {
    fn dims(&self) -> [usize; 3] {
        self.dims
    }
    fn spacing(&self) -> [f64; 3] {
        self.spacing
    }
    fn origin(&self) -> [f64; 3] {
        self.origin
    }
    fn value_range(&self) -> Option<(f32, f32)> {
        Volume::value_range(self)
    }
    fn signal_range(&self) -> Option<(f32, f32)> {
        Volume::signal_range(self)
    }
    fn missing_count(&self) -> usize {
        Volume::missing_count(self)
    }
    fn value(&self, i: usize, j: usize, k: usize) -> f32 {
        self.data[self.index(i, j, k)]
    }
    fn resident_bytes(&self) -> u64 {
        4 * self.data.len() as u64
    }
    /// The whole volume is borrowed; a part is copied.
    fn slab(&self, k0: usize, k1: usize) -> std::borrow::Cow<'_, Volume> {
        let [nx, ny, nz] = self.dims;
        assert!(k0 <= k1 && k1 <= nz, "slab {k0}..{k1} of {nz} slices");
        if (k0, k1) == (0, nz) {
            return std::borrow::Cow::Borrowed(self);
        }
        let plane = nx * ny;
        let mut origin = self.origin;
        origin[2] += k0 as f64 * self.spacing[2];
        std::borrow::Cow::Owned(Volume {
            dims: [nx, ny, k1 - k0],
            spacing: self.spacing,
            origin,
            data: self.data[k0 * plane..k1 * plane].to_vec(),
            dtype: self.dtype,
        })
    }
}

/// A volume whose samples stay as the file stores them (type and byte
/// order), decoded to float32 only a slab at a time: a uint8 volume takes a
/// quarter of its [`Volume`]. Readers make one, and [`PackedVolume::decode`]
/// turns it into a [`Volume`].
#[derive(Clone, Debug)]
pub struct PackedVolume {
    pub dims: [usize; 3],
    pub spacing: [f64; 3],
    pub origin: [f64; 3],
    /// The type the samples had in the file (the decoded volume's `dtype`).
    pub dtype: DType,
    /// How `bytes` hold the samples: their type and byte order.
    pub stored: DType,
    pub big_endian: bool,
    /// `value = sample * slope + intercept` in float64 (NIfTI's scl_slope,
    /// scl_inter), then rounded to float32; `None`: the samples themselves.
    pub scale: Option<(f64, f64)>,
    pub bytes: Vec<u8>,
}

/// Samples decoded at once by [`PackedVolume`]'s passes.
const PASS_CHUNK: usize = 1 << 20;

/// Blocks of this many bytes and more are decoded in parallel.
const PAR_DECODE_BYTES: usize = 1 << 22;

impl PackedVolume {
    /// Samples held.
    pub fn len(&self) -> usize {
        self.bytes.len() / self.stored.size()
    }

    pub fn is_empty(&self) -> bool {
        self.bytes.is_empty()
    }

    /// Appends the float32 values of samples `first .. first + n` to `out`.
    pub fn decode_into(&self, first: usize, n: usize, out: &mut Vec<f32>) {
        let sz = self.stored.size();
        let at = out.len();
        self.stored.decode(
            &self.bytes[first * sz..(first + n) * sz],
            self.big_endian,
            out,
        );
        if let Some((slope, inter)) = self.scale {
            use rayon::prelude::*;
            out[at..].par_chunks_mut(PASS_CHUNK).for_each(|c| {
                c.iter_mut()
                    .for_each(|v| *v = (*v as f64 * slope + inter) as f32)
            });
        }
    }

    /// The whole volume as float32.
    pub fn decode(self) -> Volume {
        let mut data = Vec::with_capacity(self.len());
        self.decode_into(0, self.len(), &mut data);
        Volume {
            dims: self.dims,
            spacing: self.spacing,
            origin: self.origin,
            data,
            dtype: self.dtype,
        }
    }

    /// Folds `f` over the samples' values, a chunk at a time in parallel.
    fn fold<T: Send>(
        &self,
        init: impl Fn() -> T + Sync + Send,
        f: impl Fn(T, f32) -> T + Sync + Send,
        merge: impl Fn(T, T) -> T + Sync + Send,
    ) -> T {
        use rayon::prelude::*;
        let n = self.len();
        (0..n.div_ceil(PASS_CHUNK))
            .into_par_iter()
            .map(|c| {
                let mut buf = Vec::with_capacity(PASS_CHUNK);
                let first = c * PASS_CHUNK;
                self.decode_into(first, PASS_CHUNK.min(n - first), &mut buf);
                buf.into_iter().fold(init(), &f)
            })
            .reduce(&init, merge)
    }

    /// The first finite sample float32 cannot hold (a double beyond its
    /// range, or a value the scaling takes beyond it): the sample as
    /// stored and what it became.
    pub fn first_beyond_f32(&self) -> Option<(f64, f64)> {
        use rayon::prelude::*;
        if self.scale.is_none() && self.stored != DType::F64 {
            return None; // every other type fits float32
        }
        let sz = self.stored.size();
        let n = self.len();
        (0..n.div_ceil(PASS_CHUNK))
            .into_par_iter()
            .find_map_first(|c| {
                let first = c * PASS_CHUNK;
                let m = PASS_CHUNK.min(n - first);
                let bytes = &self.bytes[first * sz..(first + m) * sz];
                if self.stored == DType::F64 {
                    for b in bytes.chunks_exact(8) {
                        let v = DType::F64.decode_one(b, self.big_endian);
                        if v.is_finite() && !(v as f32).is_finite() {
                            return Some((v, v));
                        }
                    }
                }
                let (slope, inter) = self.scale?;
                let mut buf = Vec::with_capacity(m);
                self.stored.decode(bytes, self.big_endian, &mut buf);
                buf.into_iter().find_map(|v| {
                    let scaled = v as f64 * slope + inter;
                    (v.is_finite() && !(scaled as f32).is_finite()).then_some((v as f64, scaled))
                })
            })
    }

    /// Reverses the samples along `axis` (a negative spacing made positive).
    pub fn flip_axis(&mut self, axis: usize) {
        let [nx, ny, nz] = self.dims;
        let sz = self.stored.size();
        let (row, plane) = (nx * sz, nx * ny * sz);
        let b = &mut self.bytes;
        match axis {
            0 => {
                for r in b.chunks_exact_mut(row) {
                    for i in 0..nx / 2 {
                        let (x, y) = (i * sz, (nx - 1 - i) * sz);
                        for e in 0..sz {
                            r.swap(x + e, y + e);
                        }
                    }
                }
            }
            1 => {
                for p in b.chunks_exact_mut(plane) {
                    for j in 0..ny / 2 {
                        let (top, bottom) = p.split_at_mut((ny - 1 - j) * row);
                        top[j * row..(j + 1) * row].swap_with_slice(&mut bottom[..row]);
                    }
                }
            }
            _ => {
                for k in 0..nz / 2 {
                    let (front, back) = b.split_at_mut((nz - 1 - k) * plane);
                    front[k * plane..(k + 1) * plane].swap_with_slice(&mut back[..plane]);
                }
            }
        }
    }
}

impl VolumeSource for PackedVolume {
    fn dims(&self) -> [usize; 3] {
        self.dims
    }
    fn spacing(&self) -> [f64; 3] {
        self.spacing
    }
    fn origin(&self) -> [f64; 3] {
        self.origin
    }
    fn value_range(&self) -> Option<(f32, f32)> {
        let (lo, hi) = self.fold(
            || (f32::INFINITY, f32::NEG_INFINITY),
            |(lo, hi), v| {
                if v.is_finite() {
                    (lo.min(v), hi.max(v))
                } else {
                    (lo, hi)
                }
            },
            |a, b| (a.0.min(b.0), a.1.max(b.1)),
        );
        (lo <= hi).then_some((lo, hi))
    }
    fn signal_range(&self) -> Option<(f32, f32)> {
        let [nx, ny, _] = self.dims;
        signal_range_of(self.dims, |i| {
            self.value(i % nx, (i / nx) % ny, i / (nx * ny))
        })
    }
    fn missing_count(&self) -> usize {
        self.fold(|| 0, |n, v| n + !v.is_finite() as usize, |a, b| a + b)
    }
    fn slab(&self, k0: usize, k1: usize) -> std::borrow::Cow<'_, Volume> {
        let [nx, ny, nz] = self.dims;
        assert!(k0 <= k1 && k1 <= nz, "slab {k0}..{k1} of {nz} slices");
        let plane = nx * ny;
        let mut data = Vec::with_capacity((k1 - k0) * plane);
        self.decode_into(k0 * plane, (k1 - k0) * plane, &mut data);
        let mut origin = self.origin;
        origin[2] += k0 as f64 * self.spacing[2];
        std::borrow::Cow::Owned(Volume {
            dims: [nx, ny, k1 - k0],
            spacing: self.spacing,
            origin,
            data,
            dtype: self.dtype,
        })
    }
    /// As [`PackedVolume::decode_into`] gives it, without a buffer.
    fn value(&self, i: usize, j: usize, k: usize) -> f32 {
        let [nx, ny, _] = self.dims;
        let sz = self.stored.size();
        let at = ((k * ny + j) * nx + i) * sz;
        // float32 first, as the bulk decoding rounds it, then the scaling
        let v = self
            .stored
            .decode_one(&self.bytes[at..at + sz], self.big_endian) as f32;
        match self.scale {
            Some((slope, inter)) => (v as f64 * slope + inter) as f32,
            None => v,
        }
    }
    fn resident_bytes(&self) -> u64 {
        self.bytes.len() as u64
    }
}

/// See [`Volume::voxel_unit`].
pub fn voxel_unit(spacing: [f64; 3]) -> f64 {
    let [a, b, c] = spacing;
    if a == b && b == c {
        return a;
    }
    // 2^e with e the binary exponent of the first spacing (normal numbers)
    let e = ((a.to_bits() >> 52) & 0x7ff) as i32 - 1023;
    let p = 2f64.powi(e);
    ((a / p) * (b / p) * (c / p)).cbrt() * p
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A packed volume decodes, flips and summarises as its decoded twin,
    /// for every stored type, both byte orders and a scaling.
    #[test]
    fn packed_volumes_match_their_decoded_twins() {
        let dims = [5usize, 4, 3];
        let n = 60;
        for dtype in DType::ALL {
            for big in [false, true] {
                for scale in [None, Some((0.5, -3.0))] {
                    let mut bytes = Vec::new();
                    for i in 0..n {
                        let v = if matches!(dtype, DType::F32 | DType::F64) && i == 7 {
                            f32::NAN
                        } else {
                            ((i * 37) % 100) as f32
                        };
                        dtype.encode(v, big, &mut bytes);
                    }
                    let mut p = PackedVolume {
                        dims,
                        spacing: [1.0, 2.0, 0.5],
                        origin: [1.0, -2.0, 3.0],
                        dtype,
                        stored: dtype,
                        big_endian: big,
                        scale,
                        bytes,
                    };
                    let mut v = p.clone().decode();
                    assert_eq!(v.data.len(), n);
                    let (a, b) = (VolumeSource::value_range(&p), v.value_range());
                    assert_eq!(a, b, "{dtype:?}");
                    assert_eq!(VolumeSource::signal_range(&p), v.signal_range());
                    assert_eq!(VolumeSource::missing_count(&p), v.missing_count());
                    assert_eq!(
                        p.value(2, 3, 1).to_bits(),
                        v.data[v.index(2, 3, 1)].to_bits()
                    );
                    for axis in 0..3 {
                        p.flip_axis(axis);
                        v.flip_axis(axis);
                        let d = p.clone().decode();
                        let bits = |x: &[f32]| x.iter().map(|f| f.to_bits()).collect::<Vec<_>>();
                        assert_eq!(
                            bits(&d.data),
                            bits(&v.data),
                            "{dtype:?} flipped along {axis}"
                        );
                        let s = VolumeSource::slab(&p, 1, 3);
                        assert_eq!(bits(&s.data), bits(&v.data[20..]));
                        assert_eq!(s.origin[2], 3.5);
                    }
                }
            }
        }
    }

    /// A scaling or a double beyond float32 is found; an unscaled integer
    /// volume is not looked at.
    #[test]
    fn values_beyond_float32_are_found() {
        let mut bytes = Vec::new();
        for v in [1.0f64, 2.0, 1e300, 3.0] {
            bytes.extend_from_slice(&v.to_le_bytes());
        }
        let p = PackedVolume {
            dims: [4, 1, 1],
            spacing: [1.0; 3],
            origin: [0.0; 3],
            dtype: DType::F64,
            stored: DType::F64,
            big_endian: false,
            scale: None,
            bytes,
        };
        assert_eq!(p.first_beyond_f32(), Some((1e300, 1e300)));
        let q = PackedVolume {
            dtype: DType::I16,
            stored: DType::I16,
            scale: Some((1e37, 0.0)),
            bytes: [0i16, 100, 1]
                .iter()
                .flat_map(|v| v.to_le_bytes())
                .collect(),
            dims: [3, 1, 1],
            ..p.clone()
        };
        assert_eq!(q.first_beyond_f32().map(|b| b.0), Some(100.0));
        let r = PackedVolume { scale: None, ..q };
        assert_eq!(r.first_beyond_f32(), None);
    }

    #[test]
    fn voxel_unit_is_the_geometric_mean_and_exact_under_powers_of_two() {
        assert_eq!(voxel_unit([1e-7; 3]), 1e-7);
        let a = [0.5, 1.0, 3.0];
        let u = voxel_unit(a);
        assert!((u / 1.5f64.cbrt() - 1.0).abs() < 1e-15, "{u}");
        for k in [-60, -1, 1, 60] {
            let p = 2f64.powi(k);
            assert_eq!(voxel_unit(a.map(|x| x * p)), u * p, "2^{k}");
        }
        for s in [1e-8, 1e8] {
            let v = voxel_unit(a.map(|x| x * s));
            assert!((v / (u * s) - 1.0).abs() < 1e-15);
        }
    }

    fn two_phase(noise: f64, hot: bool) -> Volume {
        let n = 40;
        let mut data = Vec::with_capacity(n * n * n);
        for idx in 0..n * n * n {
            let i = idx % n;
            let v = if i < n / 2 { 0.0 } else { 255.0 };
            data.push((v + noise * 255.0 * crate::synth::gaussian(9, idx as u64)) as f32);
        }
        if hot {
            data[1234] = 1e6;
        }
        Volume {
            dims: [n; 3],
            spacing: [1.0; 3],
            origin: [0.0; 3],
            data,
            dtype: DType::F32,
        }
    }

    #[test]
    fn signal_range_ignores_noise_and_hot_voxels() {
        let clean = two_phase(0.0, false).signal_range().unwrap();
        assert_eq!(clean, (0.0, 255.0));
        let noisy = two_phase(0.15, false);
        let (lo, hi) = noisy.value_range().unwrap();
        assert!(hi - lo > 1.8 * 255.0, "{lo}..{hi}");
        let (slo, shi) = noisy.signal_range().unwrap();
        assert!((shi - slo - 255.0).abs() < 0.2 * 255.0, "{slo}..{shi}");
        let (hlo, hhi) = two_phase(0.0, true).signal_range().unwrap();
        assert_eq!((hlo, hhi), (0.0, 255.0), "one hot voxel");
    }
}
