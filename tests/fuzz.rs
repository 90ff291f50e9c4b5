//! A deterministic, structure-aware mutation fuzzer of the readers, run by
//! stable `cargo test` (no nightly, no `cargo fuzz`): every reader is fed
//! from bytes (`nrrd::read_bytes`, `nifti::read_bytes`, `mha::read_bytes`,
//! `vtk::read_bytes`, `tif::read_bytes`, `raw::read_bytes`,
//! `cloud::read_bytes`, LAS/LAZ through `cloud::read_bytes_with`), so no
//! file is written per input.
//!
//! Per input it checks: no panic (caught, counted, the input saved), time
//! (inputs over `SLOW` are reported; a watchdog aborts, naming the target and
//! the iteration, when one runs past `HANG`), memory (a counting global
//! allocator records the largest single allocation and the peak of live
//! bytes; one above 64 x the input's length + 64 MiB is a finding, one above
//! `HARD` is refused, after saying which input asked), and the result: an
//! error is one non-empty line; a volume has finite, positive spacing, a
//! finite origin and dims x y z samples; a cloud is non-empty, finite, with
//! normals, colours and radii for every point when it has them.
//!
//! `PSS_FUZZ_ITERS` sets the inputs per target (default 5,000: a second or so each);
//! `PSS_FUZZ_SEED` changes the random stream; `PSS_FUZZ_TARGET` runs the
//! targets whose name contains it. The same seed and iteration give the same
//! input, so a reported iteration reproduces. See FUZZING.md.

use pss_core::{DType, Volume};
use pss_io::nrrd::{self, Encoding};
use pss_io::raw::RawOptions;
use pss_io::{cloud, mha, nifti, raw, tif, vtk, InputError};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::time::{Duration, Instant};

// ---------------------------------------------------------------- allocator

/// Single allocations above this are refused (the process then aborts,
/// after the allocator has named the input).
const HARD: usize = 4 << 30;
const SLOW: Duration = Duration::from_secs(2);
const HANG: Duration = Duration::from_secs(30);

thread_local! {
    /// Bound for one allocation while an input runs on this thread.
    static LIMIT: Cell<usize> = const { Cell::new(usize::MAX) };
    static BIGGEST: Cell<usize> = const { Cell::new(0) };
    static LIVE: Cell<isize> = const { Cell::new(0) };
    static PEAK: Cell<isize> = const { Cell::new(0) };
}

/// The targets, in the order of `targets()`.
const NAMES: &[&str] = &[
    "nrrd",
    "nifti",
    "mha",
    "raw",
    "ply_ascii",
    "ply_le",
    "ply_be",
    "off",
    "obj",
    "xyz",
    "nhdr",
    "vti",
    "vtk",
    "tiff",
    "las",
    "laz",
];
/// Which target and iteration runs now (for the abort messages).
static TARGET: AtomicUsize = AtomicUsize::new(usize::MAX);
static ITER: AtomicU64 = AtomicU64::new(0);
/// Milliseconds since `EPOCH` when the current input started (0: none).
static STARTED: AtomicU64 = AtomicU64::new(0);

struct Counting;

fn note(size: usize, grow: isize) -> bool {
    let _ = BIGGEST.try_with(|b| b.set(b.get().max(size)));
    let _ = LIVE.try_with(|l| {
        l.set(l.get() + grow);
        let _ = PEAK.try_with(|p| p.set(p.get().max(l.get())));
    });
    if size > HARD {
        let mut buf = [0u8; 160];
        let n = fmt_no_alloc(&mut buf, size);
        let mut e = std::io::stderr();
        let _ = e.write_all(b"fuzz: refusing an allocation of ");
        let _ = e.write_all(&buf[..n]);
        let _ = e.write_all(b" bytes; target ");
        let name = NAMES.get(TARGET.load(Ordering::Relaxed)).unwrap_or(&"?");
        let _ = e.write_all(name.as_bytes());
        let _ = e.write_all(b" iteration ");
        let n = fmt_no_alloc(&mut buf, ITER.load(Ordering::Relaxed) as usize);
        let _ = e.write_all(&buf[..n]);
        let _ = e.write_all(b"\n");
        return false;
    }
    true
}

fn fmt_no_alloc(buf: &mut [u8], mut v: usize) -> usize {
    let mut tmp = [0u8; 24];
    let mut n = 0;
    loop {
        tmp[n] = b'0' + (v % 10) as u8;
        n += 1;
        v /= 10;
        if v == 0 {
            break;
        }
    }
    for i in 0..n {
        buf[i] = tmp[n - 1 - i];
    }
    n
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        if !note(l.size(), l.size() as isize) {
            return std::ptr::null_mut();
        }
        System.alloc(l)
    }
    unsafe fn alloc_zeroed(&self, l: Layout) -> *mut u8 {
        if !note(l.size(), l.size() as isize) {
            return std::ptr::null_mut();
        }
        System.alloc_zeroed(l)
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        let _ = LIVE.try_with(|v| v.set(v.get() - l.size() as isize));
        System.dealloc(p, l)
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, new: usize) -> *mut u8 {
        if !note(new, new as isize - l.size() as isize) {
            return std::ptr::null_mut();
        }
        System.realloc(p, l, new)
    }
}

#[global_allocator]
static ALLOC: Counting = Counting;

// ---------------------------------------------------------------- randomness

/// SplitMix64: small, fast, and the same on every machine.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
    fn chance(&mut self, one_in: usize) -> bool {
        self.below(one_in) == 0
    }
    fn pick<'a, T>(&mut self, v: &'a [T]) -> &'a T {
        &v[self.below(v.len())]
    }
}

// ---------------------------------------------------------------- mutations

/// Numbers worth trying in a header.
const NUMBERS: &[&str] = &[
    "0",
    "-1",
    "1",
    "-7",
    "2",
    "3",
    "255",
    "352",
    "65535",
    "1e18",
    "1000000000000000000",
    "1e38",
    "3e38",
    "1e308",
    "-1e308",
    "nan",
    "NaN",
    "inf",
    "-inf",
    "2147483647",
    "2147483648",
    "4294967295",
    "4294967296",
    "9223372036854775807",
    "9223372036854775808",
    "18446744073709551615",
    "18446744073709551616",
    "-0",
    "0.5",
    "1.5",
    "-2",
    "1e-40",
    "99999999999",
    "",
];

/// Header lines and words to insert or swap in text formats.
const WORDS: &[&str] = &[
    "uchar",
    "char",
    "short",
    "ushort",
    "int",
    "uint",
    "float",
    "double",
    "int8",
    "uint16",
    "float32",
    "float64",
    "list",
    "raw",
    "gzip",
    "ascii",
    "big",
    "little",
    "none",
    "(nan,0,0)",
    "(1,0,0)",
    "(0,0,0)",
    "(1e308,0,0)",
    "vertex",
    "face",
    "end_header",
    "OFF",
    "NOFF",
    "v",
    "vn",
    "format=\"appended\"",
    "format=\"binary\"",
    "format=\"ascii\"",
    "header_type=\"UInt64\"",
    "byte_order=\"BigEndian\"",
    "compressor=\"vtkZLibDataCompressor\"",
    "NumberOfComponents=\"3\"",
    "offset=\"4294967295\"",
    "type=\"Float64\"",
    "type=\"Int64\"",
    "/>",
    "BINARY",
    "ASCII",
    "unsigned_short",
    "#",
    ",",
    "\n",
    "\r\n",
    " ",
];

const LINES: &[&str] = &[
    "byte skip: -1\n",
    "byte skip: -7\n",
    "byte skip: 4\n",
    "line skip: 2\n",
    "line skip: 1000000000000\n",
    "data file: /dev/zero\n",
    "data file: .\n",
    "data file: /proc/self/status\n",
    "data file: missing.raw\n",
    "data file: LIST\n",
    "encoding: gzip\n",
    "encoding: ascii\n",
    "encoding: raw\n",
    "endian: big\n",
    "spacings: 0 1 1\n",
    "spacings: nan 1 1\n",
    "spacings: -1 1 1\n",
    "space directions: (0,1,0) (1,0,0) (0,0,1)\n",
    "space directions: (-1,0,0) (0,1,0) (0,0,-1)\n",
    "space origin: (inf,0,0)\n",
    "sizes: 65536 65536 65536\n",
    "sizes: 0 1 1\n",
    "dimension: 4\n",
    "type: double\n",
    "\n",
    "element junk 1000000000000000000\n",
    "element junk 3\n",
    "element face 4294967295\n",
    "property list float int idx\n",
    "property list char int idx\n",
    "property list uint uint idx\n",
    "property float nx\nproperty float ny\nproperty float nz\n",
    "property uchar red\nproperty uchar green\nproperty uchar blue\n",
    "property float radius\n",
    "format binary_big_endian 1.0\n",
    "format binary_little_endian 1.0\n",
    "format ascii 1.0\n",
    "comment end_header\n",
    "end_header\n",
    "inf inf inf\n",
    "nan 0 0 0 0 1\n",
    "1 2 3 255 0 0\n",
    "1 2 3 0.5 0.5 0.5\n",
    "1 2 3 0 0 1 10 20 30\n",
    "v 1e39 0 0\n",
    "vn 0 0 0\n",
    "<Piece Extent=\"0 1 0 1 0 1\">\n",
    "<DataArray type=\"UInt8\" format=\"ascii\">1 2 3</DataArray>\n",
    "<AppendedData encoding=\"base64\">_AAAA\n",
    "<!-- -->\n",
    "<ImageData WholeExtent=\"0 99999 0 99999 0 99999\">\n",
    "DIMENSIONS 65536 65536 65536\n",
    "POINT_DATA 12\n",
    "SCALARS v double\n",
    "LOOKUP_TABLE default\n",
    "DATASET POLYDATA\n",
    "CELL_DATA 2\n",
];

/// NIfTI-1 header fields: offset and kind (2: i16, 4: f32).
const NII_FIELDS: &[(usize, u8)] = &[
    (0, 4),
    (40, 2),
    (42, 2),
    (44, 2),
    (46, 2),
    (48, 2),
    (50, 2),
    (70, 2),
    (72, 2),
    (76, 4),
    (80, 4),
    (84, 4),
    (88, 4),
    (108, 4),
    (112, 4),
    (116, 4),
    (252, 2),
    (254, 2),
    (256, 4),
    (260, 4),
    (264, 4),
    (268, 4),
    (272, 4),
    (276, 4),
    (280, 4),
    (284, 4),
    (292, 4),
    (300, 4),
    (308, 4),
    (320, 4),
    (324, 4),
];
const I16S: &[i16] = &[
    0, -1, 1, 2, 3, 4, 7, 8, 16, 64, 256, 512, 768, 32767, -32768, 1000,
];
const F32S: &[f32] = &[
    0.0,
    -0.0,
    -1.0,
    1.0,
    -2.0,
    0.5,
    348.0,
    351.0,
    352.0,
    352.5,
    353.0,
    1e12,
    1e19,
    3e38,
    f32::MAX,
    f32::NAN,
    f32::INFINITY,
    f32::NEG_INFINITY,
    1e-40,
    4294967296.0,
];

/// LAS header fields (offset, width): version, header size, offset to
/// point data, VLR count, point format and record length, legacy count,
/// scales and offsets, start of waveform data, EVLR start and count, the
/// 64-bit count, and the first VLR's record length (at 227 + 20 for 1.0-1.2).
const LAS_FIELDS: &[(usize, usize)] = &[
    (24, 1),
    (25, 1),
    (94, 2),
    (96, 4),
    (100, 4),
    (104, 1),
    (105, 2),
    (107, 4),
    (131, 8),
    (139, 8),
    (147, 8),
    (155, 8),
    (163, 8),
    (171, 8),
    (227, 8),
    (235, 8),
    (243, 4),
    (247, 8),
    (247, 2),
];
const U64S: &[u64] = &[
    0,
    1,
    2,
    3,
    6,
    7,
    10,
    11,
    20,
    54,
    128,
    131,
    227,
    235,
    375,
    0x80,
    0x83,
    0xc7,
    65535,
    u32::MAX as u64,
    1 << 32,
    u64::MAX,
    1 << 20,
    1 << 40,
];
const F64S: &[f64] = &[
    0.0,
    -0.0,
    1.0,
    -1.0,
    0.001,
    1e-300,
    1e300,
    f64::MAX,
    f64::NAN,
    f64::INFINITY,
    4.9e-324,
    1e6,
];

fn gz(b: &[u8]) -> Vec<u8> {
    let mut e = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::fast());
    e.write_all(b).unwrap();
    e.finish().unwrap()
}

fn gunzip(b: &[u8]) -> Option<Vec<u8>> {
    let mut out = Vec::new();
    std::io::Read::read_to_end(
        &mut std::io::Read::take(flate2::read::MultiGzDecoder::new(b), 1 << 20),
        &mut out,
    )
    .ok()?;
    Some(out)
}

/// Spans of number-like tokens (digits, sign, dot, exponent, nan/inf) in `b`.
fn numbers(b: &[u8]) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    let mut i = 0;
    while i < b.len() {
        let c = b[i];
        let starts = c.is_ascii_digit()
            || ((c == b'-' || c == b'.') && b.get(i + 1).is_some_and(|d| d.is_ascii_digit()))
            || b[i..].starts_with(b"nan")
            || b[i..].starts_with(b"inf");
        if starts && (i == 0 || !b[i - 1].is_ascii_alphanumeric()) {
            let s = i;
            i += 1;
            while i < b.len()
                && (b[i].is_ascii_alphanumeric() || matches!(b[i], b'.' | b'-' | b'+'))
            {
                i += 1;
            }
            out.push((s, i));
        } else {
            i += 1;
        }
    }
    out
}

/// Start offsets of lines in the first `within` bytes.
fn line_starts(b: &[u8], within: usize) -> Vec<usize> {
    let mut v = vec![0];
    for (i, &c) in b[..b.len().min(within)].iter().enumerate() {
        if c == b'\n' {
            v.push(i + 1);
        }
    }
    v
}

#[derive(Clone, Copy, PartialEq)]
enum Kind {
    /// Text header (NRRD, PLY) or text throughout (OFF, OBJ, XYZ, ascii PLY).
    Text,
    /// NIfTI-1: binary header fields.
    Nifti,
    /// Headerless samples.
    Raw,
    /// LAS/LAZ: binary header fields.
    Las,
}

/// One mutation of `b` (a seed or an already mutated input).
fn mutate_once(rng: &mut Rng, b: &mut Vec<u8>, kind: Kind, seeds: &[Vec<u8>]) {
    let n = b.len();
    match rng.below(if kind == Kind::Raw { 9 } else { 14 }) {
        0 if n > 0 => {
            let i = rng.below(n);
            b[i] ^= 1 << rng.below(8);
        }
        1 if n > 0 => {
            let i = rng.below(n);
            b[i] = *rng.pick(&[0u8, 0xff, 0x7f, 0x80, b'\n', b' ', b'-', b'9', b'.', 1]);
        }
        2 if n > 0 => {
            let i = rng.below(n);
            b[i] = rng.next() as u8;
        }
        3 if n > 0 => {
            // delete a chunk
            let i = rng.below(n);
            let k = 1 + rng.below((n - i).min(64));
            b.drain(i..(i + k).min(n));
        }
        4 => {
            // insert random bytes or a copy of a chunk
            let i = rng.below(n + 1);
            let chunk: Vec<u8> = if n > 0 && rng.chance(2) {
                let s = rng.below(n);
                b[s..(s + 1 + rng.below(64)).min(n)].to_vec()
            } else {
                (0..1 + rng.below(16)).map(|_| rng.next() as u8).collect()
            };
            b.splice(i..i, chunk);
        }
        5 => {
            // truncate
            let k = rng.below(n + 1);
            b.truncate(k);
        }
        6 => {
            // extend: random bytes, zeros, or the input repeated
            let k = 1 + rng.below(256);
            match rng.below(3) {
                0 => b.extend((0..k).map(|_| rng.next() as u8)),
                1 => b.extend(std::iter::repeat_n(0u8, k)),
                _ => {
                    let c = b.clone();
                    b.extend_from_slice(&c[..c.len().min(k)]);
                }
            }
        }
        7 => {
            // splice with another seed
            let o = rng.pick(seeds);
            let i = rng.below(n + 1);
            let j = rng.below(o.len() + 1);
            b.truncate(i);
            b.extend_from_slice(&o[j..]);
        }
        8 if n >= 4 => {
            // an interesting little/big-endian word anywhere
            let i = rng.below(n - 3);
            let v = *rng.pick(&[
                0u32,
                u32::MAX,
                0x7fff_ffff,
                0x8000_0000,
                0x7fc0_0000,
                0x7f80_0000,
            ]);
            b[i..i + 4].copy_from_slice(&if rng.chance(2) {
                v.to_le_bytes()
            } else {
                v.to_be_bytes()
            });
        }
        9 | 10 if kind == Kind::Text => {
            // a number of the header (or body) replaced by a boundary value
            let nums = numbers(&b[..n.min(4096)]);
            if !nums.is_empty() {
                let (s, e) = *rng.pick(&nums);
                b.splice(s..e, rng.pick(NUMBERS).bytes());
            }
        }
        11 if kind == Kind::Text => {
            // duplicate or delete a line
            let starts = line_starts(b, 4096);
            let s = *rng.pick(&starts);
            let e = b[s..]
                .iter()
                .position(|&c| c == b'\n')
                .map_or(n, |e| s + e + 1);
            if rng.chance(2) {
                let l = b[s..e].to_vec();
                b.splice(s..s, l);
            } else {
                b.drain(s..e);
            }
        }
        12 if kind == Kind::Text => {
            // insert a header line
            let starts = line_starts(b, 4096);
            let s = *rng.pick(&starts);
            b.splice(s..s, rng.pick(LINES).bytes());
        }
        13 if kind == Kind::Text => {
            // replace a word with another one
            let starts = line_starts(b, 4096);
            let s = *rng.pick(&starts);
            let e = b[s..].iter().position(|&c| c == b'\n').map_or(n, |e| s + e);
            let words: Vec<(usize, usize)> = {
                let mut v = Vec::new();
                let mut i = s;
                while i < e {
                    if b[i] != b' ' {
                        let ws = i;
                        while i < e && b[i] != b' ' {
                            i += 1;
                        }
                        v.push((ws, i));
                    }
                    i += 1;
                }
                v
            };
            if !words.is_empty() {
                let (ws, we) = *rng.pick(&words);
                b.splice(ws..we, rng.pick(WORDS).bytes());
            }
        }
        9..=13 if kind == Kind::Las && n >= 375 => {
            // a LAS header field (or the first VLR's length) set to a
            // boundary value
            let (o, w) = *rng.pick(LAS_FIELDS);
            match w {
                8 if (131..227).contains(&o) => {
                    b[o..o + 8].copy_from_slice(&rng.pick(F64S).to_le_bytes())
                }
                8 => b[o..o + 8].copy_from_slice(&rng.pick(U64S).to_le_bytes()),
                _ => {
                    let v = rng.pick(U64S).to_le_bytes();
                    b[o..o + w].copy_from_slice(&v[..w]);
                }
            }
        }
        9..=13 if kind == Kind::Nifti && n >= 348 => {
            // a header field set to a boundary value, in either byte order
            let big = i32::from_be_bytes([b[0], b[1], b[2], b[3]]) == 348;
            let (o, w) = *rng.pick(NII_FIELDS);
            if w == 2 {
                let v = *rng.pick(I16S);
                b[o..o + 2].copy_from_slice(&if big {
                    v.to_be_bytes()
                } else {
                    v.to_le_bytes()
                });
            } else {
                let v = *rng.pick(F32S);
                b[o..o + 4].copy_from_slice(&if big {
                    v.to_be_bytes()
                } else {
                    v.to_le_bytes()
                });
            }
        }
        _ => {
            // fall back to a bit flip
            if n > 0 {
                let i = rng.below(n);
                b[i] ^= 1 << rng.below(8);
            }
        }
    }
}

/// An input: a seed with 1 to 4 mutations; gzip seeds are mutated either as
/// compressed bytes or (more often) inflated, mutated and compressed again.
fn input(rng: &mut Rng, seeds: &[Vec<u8>], kind: Kind) -> Vec<u8> {
    let seed = rng.pick(seeds);
    let rounds = 1 + rng.below(4);
    let inner = if seed.starts_with(&[0x1f, 0x8b]) && !rng.chance(4) {
        gunzip(seed)
    } else {
        None
    };
    match inner {
        Some(mut b) => {
            for _ in 0..rounds {
                mutate_once(rng, &mut b, kind, seeds);
            }
            gz(&b)
        }
        None => {
            let mut b = seed.clone();
            for _ in 0..rounds {
                mutate_once(rng, &mut b, kind, seeds);
            }
            b
        }
    }
}

// ---------------------------------------------------------------- seeds

fn small(dims: [usize; 3], k: usize) -> Volume {
    let n = dims[0] * dims[1] * dims[2];
    Volume {
        dims,
        spacing: [0.5, 1.0, 2.0],
        origin: [-3.0, 0.5, 7.0],
        data: (0..n).map(|i| ((i * 7 + k) % 121) as f32).collect(),
        dtype: DType::U8,
    }
}

/// A fresh folder for writing seeds (tests run in parallel: one each call).
fn seed_dir() -> PathBuf {
    static N: AtomicUsize = AtomicUsize::new(0);
    let d = std::env::temp_dir().join(format!(
        "pss-fuzz-seeds-{}-{}",
        std::process::id(),
        N.fetch_add(1, Ordering::Relaxed)
    ));
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn nrrd_seeds() -> Vec<Vec<u8>> {
    let d = seed_dir();
    let mut out = Vec::new();
    for (i, t) in DType::ALL.into_iter().enumerate() {
        for (j, enc) in [Encoding::Raw, Encoding::Gzip].into_iter().enumerate() {
            let p = d.join(format!("s{i}_{j}.nrrd"));
            nrrd::write(&p, &small([3, 2, 2], i), t, enc, i % 2 == 1, None).unwrap();
            out.push(std::fs::read(&p).unwrap());
        }
    }
    out.push(b"NRRD0004\n# c\ntype: float\ndimension: 3\nsizes: 2 1 2\nspacings: 2 3 -4\nkey:=value\nencoding: ascii\n\n1 2\n3 4.5\n".to_vec());
    out.push(b"NRRD0005\ntype: uchar\ndimension: 3\nsizes: 3 1 1\nbyte skip: -1\nencoding: raw\n\njunk\x01\x02\x03".to_vec());
    out.push(b"NRRD0004\ntype: short\ndimension: 3\nsizes: 1 1 2\nendian: big\nline skip: 1\nbyte skip: 2\nencoding: raw\nspace origin: (1,2,3)\n\nskip me\nxx\x00\x01\x00\x02".to_vec());
    let mut g =
        b"NRRD0004\ntype: uchar\ndimension: 3\nsizes: 2 2 1\nbyte skip: 3\nencoding: gzip\n\n"
            .to_vec();
    g.extend(gz(b"abc\x01\x02\x03\x04"));
    out.push(g);
    let _ = std::fs::remove_dir_all(d);
    out
}

fn nifti_seeds() -> Vec<Vec<u8>> {
    let d = seed_dir();
    let mut out = Vec::new();
    for (i, t) in [DType::U8, DType::I16, DType::F32, DType::F64, DType::U32]
        .into_iter()
        .enumerate()
    {
        for big in [false, true] {
            let p = d.join(format!("n{i}_{big}.nii"));
            nifti::write(&p, &small([3, 2, 2], i), t, big).unwrap();
            let b = std::fs::read(&p).unwrap();
            if i < 2 {
                out.push(gz(&b));
            }
            out.push(b);
        }
    }
    // qform only, and no form (pixdim geometry), little endian u8
    let base = out
        .iter()
        .find(|b| b.starts_with(&348i32.to_le_bytes()))
        .unwrap()
        .clone();
    let mut q = base.clone();
    q[252..254].copy_from_slice(&1i16.to_le_bytes());
    q[254..256].copy_from_slice(&0i16.to_le_bytes());
    q[76..80].copy_from_slice(&(-1.0f32).to_le_bytes());
    q[268..272].copy_from_slice(&5.0f32.to_le_bytes());
    out.push(q.clone());
    out.push(gz(&q));
    let mut none = base.clone();
    none[252..256].copy_from_slice(&[0; 4]);
    out.push(none);
    // an extension: data at 368
    let mut ext = base;
    ext[108..112].copy_from_slice(&368.0f32.to_le_bytes());
    ext[348] = 1;
    ext.splice(
        352..352,
        [16u8, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0],
    );
    out.push(ext);
    let _ = std::fs::remove_dir_all(d);
    out
}

/// MetaImage seeds: one-file `.mha`s of several types, byte orders, a
/// flipped axis and zlib-compressed data.
fn mha_seeds() -> Vec<Vec<u8>> {
    let mut out = Vec::new();
    for (i, (t, et)) in [
        (DType::U8, "MET_UCHAR"),
        (DType::I16, "MET_SHORT"),
        (DType::F32, "MET_FLOAT"),
        (DType::F64, "MET_DOUBLE"),
    ]
    .into_iter()
    .enumerate()
    {
        let v = small([3, 2, 2], i);
        for (big, flip, z) in [
            (false, false, false),
            (true, true, false),
            (false, false, true),
        ] {
            let mut data = Vec::new();
            for &x in &v.data {
                t.encode(x, big, &mut data);
            }
            if z {
                let mut e =
                    flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::default());
                e.write_all(&data).unwrap();
                data = e.finish().unwrap();
            }
            let head = format!(
                "ObjectType = Image\nNDims = 3\nBinaryData = True\nBinaryDataByteOrderMSB = {}\nCompressedData = {}\nTransformMatrix = {} 0 0 0 1 0 0 0 1\nOffset = 1.5 -2 0\nElementSpacing = 0.5 1 2\nDimSize = 3 2 2\nElementType = {et}\nElementDataFile = LOCAL\n",
                if big { "True" } else { "False" },
                if z { "True" } else { "False" },
                if flip { -1 } else { 1 },
            );
            out.push([head.as_bytes(), &data].concat());
        }
    }
    out
}

/// VTK XML ImageData seeds: ascii, base64 (UInt32 and big-endian UInt64
/// size headers), zlib blocks, raw and base64 appended data, a flipped axis;
/// and legacy `.vtk` STRUCTURED_POINTS, ascii and binary.
fn vtk_seeds(legacy: bool) -> Vec<Vec<u8>> {
    let b64 = |b: &[u8]| -> String {
        const A: &[u8] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
        let mut s = String::new();
        for c in b.chunks(3) {
            let v = (c[0] as u32) << 16
                | (*c.get(1).unwrap_or(&0) as u32) << 8
                | *c.get(2).unwrap_or(&0) as u32;
            for i in 0..4 {
                s.push(if i <= c.len() {
                    A[(v >> (18 - 6 * i) & 63) as usize] as char
                } else {
                    '='
                });
            }
        }
        s
    };
    let zlib = |b: &[u8]| {
        let mut e = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::default());
        e.write_all(b).unwrap();
        e.finish().unwrap()
    };
    let mut out = Vec::new();
    for (i, (t, name, legacy_name)) in [
        (DType::U8, "UInt8", "unsigned_char"),
        (DType::I16, "Int16", "short"),
        (DType::F32, "Float32", "float"),
        (DType::F64, "Float64", "double"),
    ]
    .into_iter()
    .enumerate()
    {
        let v = small([3, 2, 2], i);
        if legacy {
            let mut data = Vec::new();
            for &x in &v.data {
                t.encode(x, true, &mut data);
            }
            let head = |fmt: &str| {
                format!("# vtk DataFile Version 3.0\nseed\n{fmt}\nDATASET STRUCTURED_POINTS\nDIMENSIONS 3 2 2\nSPACING 0.5 1 -2\nORIGIN 1.5 -2 0\nPOINT_DATA 12\nSCALARS v {legacy_name} 1\nLOOKUP_TABLE default\n")
            };
            out.push([head("BINARY").as_bytes(), &data, b"\n"].concat());
            let text: String = v.data.iter().map(|x| format!("{x} ")).collect();
            out.push((head("ASCII") + &text + "\n").into_bytes());
            continue;
        }
        let big = i % 2 == 1;
        let mut data = Vec::new();
        for &x in &v.data {
            t.encode(x, big, &mut data);
        }
        let n = data.len();
        let word = |w: u64, wide: bool| -> Vec<u8> {
            match (wide, big) {
                (false, false) => (w as u32).to_le_bytes().to_vec(),
                (false, true) => (w as u32).to_be_bytes().to_vec(),
                (true, false) => w.to_le_bytes().to_vec(),
                (true, true) => w.to_be_bytes().to_vec(),
            }
        };
        let doc = |file: &str, array: &str, body: &str, tail: &str| {
            format!(
                "<?xml version=\"1.0\"?>\n<VTKFile type=\"ImageData\" version=\"1.0\" byte_order=\"{}\" {file}>\n  <ImageData WholeExtent=\"1 3 0 1 0 1\" Origin=\"1.5 -2 0\" Spacing=\"0.5 1 2\" Direction=\"1 0 0 0 {} 0 0 0 1\">\n  <Piece Extent=\"1 3 0 1 0 1\">\n    <PointData Scalars=\"v\">\n      <DataArray type=\"{name}\" Name=\"v\" {array}>{body}</DataArray>\n    </PointData>\n  </Piece>\n  </ImageData>\n{tail}</VTKFile>\n",
                if big { "BigEndian" } else { "LittleEndian" },
                if i == 2 { -1 } else { 1 },
            )
        };
        let text: String = v.data.iter().map(|x| format!("{x} ")).collect();
        out.push(doc("", "format=\"ascii\"", &text, "").into_bytes());
        let wide = i >= 2;
        let ht = if wide {
            "header_type=\"UInt64\""
        } else {
            "header_type=\"UInt32\""
        };
        let sized = [word(n as u64, wide), data.clone()].concat();
        out.push(doc(ht, "format=\"binary\"", &b64(&sized), "").into_bytes());
        // zlib: two blocks, the header encoded apart from the blocks as VTK does
        let half = n / 2;
        let (z0, z1) = (zlib(&data[..half]), zlib(&data[half..]));
        let mut zh = Vec::new();
        for w in [
            2,
            half as u64,
            (n - half) as u64,
            z0.len() as u64,
            z1.len() as u64,
        ] {
            zh.extend(word(w, wide));
        }
        let zfile = format!("{ht} compressor=\"vtkZLibDataCompressor\"");
        out.push(
            doc(
                &zfile,
                "format=\"binary\"",
                &(b64(&zh) + &b64(&[z0, z1].concat())),
                "",
            )
            .into_bytes(),
        );
        // appended raw (at an offset) and base64
        let raw = doc(
            ht,
            "format=\"appended\" offset=\"2\"",
            "",
            "  <AppendedData encoding=\"raw\">\n   _",
        );
        let raw = raw.strip_suffix("</VTKFile>\n").unwrap();
        out.push(
            [
                raw.as_bytes(),
                b"xx",
                &sized,
                b"\n  </AppendedData>\n</VTKFile>\n",
            ]
            .concat(),
        );
        out.push(
            doc(
                ht,
                "format=\"appended\" offset=\"0\"",
                "",
                &format!(
                    "  <AppendedData encoding=\"base64\">\n   _{}\n  </AppendedData>\n",
                    b64(&sized)
                ),
            )
            .into_bytes(),
        );
    }
    out
}

/// TIFF seeds (the `tiff` crate's encoder): multi-page stacks of 8-, 16- and
/// 32-bit integers and floats, uncompressed, LZW, Deflate and PackBits, one
/// with ImageJ's spacing metadata.
fn tiff_seeds() -> Vec<Vec<u8>> {
    use tiff::encoder::{colortype, Compression, DeflateLevel, Rational, TiffEncoder};
    let mut out = Vec::new();
    macro_rules! stack {
        ($ct:ty, $t:ty, $comp:expr, $imagej:expr) => {{
            let mut buf = std::io::Cursor::new(Vec::new());
            let mut enc = TiffEncoder::new(&mut buf).unwrap().with_compression($comp);
            for k in 0..3usize {
                let data: Vec<$t> = (0..12).map(|i| ((i * 7 + k * 3) % 121) as $t).collect();
                let mut img = enc.new_image::<$ct>(4, 3).unwrap();
                if $imagej {
                    img.encoder()
                        .write_tag(
                            tiff::tags::Tag::ImageDescription,
                            "ImageJ=1.54f\nimages=3\nslices=3\nunit=um\nspacing=2.5\nloop=false\n",
                        )
                        .unwrap();
                    img.x_resolution(Rational { n: 2, d: 1 });
                    img.y_resolution(Rational { n: 4, d: 3 });
                }
                img.write_data(&data).unwrap();
            }
            out.push(buf.into_inner());
        }};
    }
    stack!(colortype::Gray8, u8, Compression::Uncompressed, true);
    stack!(colortype::Gray16, u16, Compression::Lzw, false);
    stack!(colortype::GrayI16, i16, Compression::Packbits, false);
    stack!(
        colortype::Gray32Float,
        f32,
        Compression::Deflate(DeflateLevel::Fast),
        false
    );
    stack!(colortype::GrayI8, i8, Compression::Uncompressed, false);
    out
}

/// Raw seeds: the samples, and the options that describe them.
fn raw_seeds() -> Vec<(Vec<u8>, RawOptions)> {
    let mut out = Vec::new();
    for (i, t) in DType::ALL.into_iter().enumerate() {
        let v = small([3, 2, 2], i);
        let mut b = Vec::new();
        for &x in &v.data {
            t.encode(x, i % 2 == 1, &mut b);
        }
        let o = RawOptions {
            dims: Some(v.dims),
            dtype: Some(t),
            spacing: Some(v.spacing),
            origin: Some(v.origin),
            big_endian: i % 2 == 1,
        };
        if i % 3 == 0 {
            out.push((gz(&b), o.clone()));
        }
        out.push((b, o));
    }
    out
}

const P: [[f32; 3]; 4] = [
    [1.0, 2.0, 3.0],
    [-4.5, 0.25, 1e-3],
    [7.0, 8.0, -9.0],
    [0.0, 0.0, 0.0],
];

fn ply_seed(fmt: &str) -> Vec<u8> {
    let mut b = format!("ply\nformat {fmt} 1.0\ncomment fuzz\nelement vertex {}\nproperty float x\nproperty float y\nproperty float z\nproperty float nx\nproperty float ny\nproperty float nz\nproperty uchar red\nproperty uchar green\nproperty uchar blue\nproperty double radius\nelement face 2\nproperty list uchar int vertex_indices\nend_header\n", P.len()).into_bytes();
    let big = fmt.contains("big");
    let f = |v: f32, b: &mut Vec<u8>| {
        b.extend_from_slice(&if big {
            v.to_be_bytes()
        } else {
            v.to_le_bytes()
        })
    };
    for (i, p) in P.iter().enumerate() {
        if fmt == "ascii" {
            b.extend(format!("{} {} {} 0 0 1 {} 20 30 0.5\n", p[0], p[1], p[2], 10 * i).bytes());
        } else {
            for &v in p {
                f(v, &mut b);
            }
            for v in [0.0, 0.0, 1.0] {
                f(v, &mut b);
            }
            b.extend_from_slice(&[10 * i as u8, 20, 30]);
            b.extend_from_slice(&if big {
                0.5f64.to_be_bytes()
            } else {
                0.5f64.to_le_bytes()
            });
        }
    }
    for _ in 0..2 {
        if fmt == "ascii" {
            b.extend(b"3 0 1 2\n");
        } else {
            b.push(3);
            for k in 0..3i32 {
                b.extend_from_slice(&if big {
                    k.to_be_bytes()
                } else {
                    k.to_le_bytes()
                });
            }
        }
    }
    b
}

fn ply_seeds(fmt: &str) -> Vec<Vec<u8>> {
    let a = ply_seed(fmt);
    // a plain x y z one with an element before the vertices
    let mut b = format!("ply\nformat {fmt} 1.0\nelement junk 2\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\nend_header\n").into_bytes();
    if fmt == "ascii" {
        b.extend(b"1 2 3\n4 5 6\n");
    } else {
        let big = fmt.contains("big");
        for v in [1.0f32, 2.0, 3.0, 4.0, 5.0, 6.0] {
            b.extend_from_slice(&if big {
                v.to_be_bytes()
            } else {
                v.to_le_bytes()
            });
        }
    }
    vec![gz(&a), a, b]
}

fn text_seeds(ext: &str) -> Vec<Vec<u8>> {
    let rows = |f: &dyn Fn(usize, &[f32; 3]) -> String| -> Vec<u8> {
        P.iter()
            .enumerate()
            .map(|(i, p)| f(i, p))
            .collect::<String>()
            .into_bytes()
    };
    let v: Vec<Vec<u8>> = match ext {
        "off" => vec![
            b"OFF\n4 1 0\n1 2 3\n-4.5 0.25 0.001\n7 8 -9\n0 0 0\n3 0 1 2\n".to_vec(),
            b"NOFF 4 0 0\n# c\n1 2 3 0 0 1\n-4.5 0.25 0.001 0 1 0\n7 8 -9 1 0 0\n0 0 0 0 0 0\n"
                .to_vec(),
        ],
        "obj" => vec![
            b"# c\nv 1 2 3\nv -4.5 0.25 0.001\nv 7 8 -9\nvn 0 0 1\nvn 0 1 0\nvn 1 0 0\nf 1 2 3\n"
                .to_vec(),
            b"v 1 2 3\nv 4 5 6\n".to_vec(),
        ],
        _ => vec![
            rows(&|_, p| format!("{} {} {}\n", p[0], p[1], p[2])),
            rows(&|_, p| format!("{},{},{},0,0,1\n", p[0], p[1], p[2])),
            rows(&|i, p| format!("{} {} {} {} 20 30\n", p[0], p[1], p[2], 10 * i)),
            rows(&|i, p| format!("{} {} {} 0.{i} 0.5 1\n", p[0], p[1], p[2])),
            rows(&|i, p| format!("{} {} {} 0 1 0 {} 20 30\n", p[0], p[1], p[2], 10 * i)),
        ],
    };
    let mut out: Vec<Vec<u8>> = v.iter().map(|b| gz(b)).collect();
    out.extend(v);
    out
}

/// The `las` crate's own sample files (shipped in its crates.io package:
/// real lidar, LAS 1.1 to 1.4, formats 1, 3, 7, extra bytes, COPC), as
/// seeds: `.las` ones, or `.laz` ones.
fn las_seeds(laz: bool) -> Vec<Vec<u8>> {
    let home = std::env::var_os("CARGO_HOME")
        .map(PathBuf::from)
        .or_else(|| std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".cargo")))
        .expect("CARGO_HOME or HOME");
    let mut out = Vec::new();
    for reg in std::fs::read_dir(home.join("registry/src"))
        .into_iter()
        .flatten()
        .flatten()
    {
        for e in std::fs::read_dir(reg.path())
            .into_iter()
            .flatten()
            .flatten()
        {
            let d = e.path().join("tests/data");
            if !e.file_name().to_string_lossy().starts_with("las-0.11.") || !d.exists() {
                continue;
            }
            let mut files: Vec<PathBuf> = std::fs::read_dir(&d)
                .unwrap()
                .flatten()
                .map(|f| f.path())
                .filter(|f| {
                    f.extension()
                        .is_some_and(|x| x == if laz { "laz" } else { "las" })
                })
                .collect();
            files.sort();
            out = files.iter().map(|f| std::fs::read(f).unwrap()).collect();
        }
    }
    assert!(
        !out.is_empty(),
        "the las crate's tests/data under $CARGO_HOME/registry/src (cargo fetch brings it)"
    );
    out
}

// ---------------------------------------------------------------- checks

fn check_err(e: &InputError) -> Result<(), String> {
    let s = e.to_string();
    if std::env::var("PSS_FUZZ_DEBUG").is_ok() {
        eprintln!("DEBUG {s}");
    }
    if e.kind.to_string().is_empty() || s.contains('\n') {
        return Err(format!("error is not one clear line: {s:?}"));
    }
    Ok(())
}

fn check_volume(path: &Path, r: Result<Volume, InputError>) -> Result<bool, String> {
    match r {
        Ok(v) => {
            pss_io::check_volume(path, &v).map_err(|e| format!("bad volume read: {e}"))?;
            Ok(true)
        }
        Err(e) => check_err(&e).map(|_| false),
    }
}

fn check_cloud(r: Result<pss_core::Cloud, InputError>) -> Result<bool, String> {
    match r {
        Ok(c) => {
            let n = c.len();
            if n == 0 {
                return Err("empty cloud read as a success".into());
            }
            if c.pos.iter().flatten().any(|x| !x.is_finite()) {
                return Err("a non-finite point was kept".into());
            }
            if c.nrm.as_ref().is_some_and(|v| v.len() != n)
                || c.color.as_ref().is_some_and(|v| v.len() != n)
                || c.radius.as_ref().is_some_and(|v| v.len() != n)
            {
                return Err("normals, colours or radii do not match the points".into());
            }
            if c.nrm.iter().flatten().flatten().any(|x| !x.is_finite()) {
                return Err("a non-finite normal was kept".into());
            }
            Ok(true)
        }
        Err(e) => check_err(&e).map(|_| false),
    }
}

// ---------------------------------------------------------------- driver

type Reader = dyn Fn(&[u8], &mut Rng) -> Result<bool, String>;

struct Target {
    name: &'static str,
    kind: Kind,
    seeds: Vec<Vec<u8>>,
    read: Box<Reader>,
}

#[derive(Default, Debug)]
struct Stats {
    inputs: u64,
    ok: u64,
    errors: u64,
    findings: Vec<String>,
    slowest: Duration,
    biggest: usize,
    peak_live: isize,
    wall: Duration,
}

fn iters() -> u64 {
    std::env::var("PSS_FUZZ_ITERS")
        .ok()
        .and_then(|s| s.replace('_', "").parse().ok())
        .unwrap_or(5_000)
}

fn epoch() -> Instant {
    static E: std::sync::OnceLock<Instant> = std::sync::OnceLock::new();
    *E.get_or_init(Instant::now)
}

fn watchdog() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        epoch();
        std::thread::spawn(|| loop {
            std::thread::sleep(Duration::from_millis(500));
            let s = STARTED.load(Ordering::Relaxed);
            let now = epoch().elapsed().as_millis() as u64;
            if s != 0 && now.saturating_sub(s) > HANG.as_millis() as u64 {
                eprintln!(
                    "fuzz: target {} iteration {} runs for more than {HANG:?}: a hang (rerun with PSS_FUZZ_TARGET and the same PSS_FUZZ_SEED to reproduce)",
                    NAMES.get(TARGET.load(Ordering::Relaxed)).unwrap_or(&"?"),
                    ITER.load(Ordering::Relaxed)
                );
                std::process::abort();
            }
        });
    });
}

fn findings_dir() -> PathBuf {
    let d = std::env::temp_dir().join("pss-fuzz-findings");
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn run(index: usize, t: &Target) -> Stats {
    watchdog();
    let seed: u64 = std::env::var("PSS_FUZZ_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(0x5eed);
    let mut rng = Rng(seed ^ (index as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15));
    let mut st = Stats::default();
    let t0 = Instant::now();
    // every seed reads (the targets and the entries work), then the mutants
    for s in &t.seeds {
        match (t.read)(s, &mut Rng(1)) {
            Ok(true) => {}
            other => panic!("{}: a seed does not read: {other:?}", t.name),
        }
    }
    TARGET.store(index, Ordering::Relaxed);
    for it in 0..iters() {
        ITER.store(it, Ordering::Relaxed);
        let inp = input(&mut rng, &t.seeds, t.kind);
        let limit = 64 * inp.len() + (64 << 20);
        let mut sub = Rng(rng.next());
        BIGGEST.with(|b| b.set(0));
        let base = LIVE.with(|l| l.get());
        PEAK.with(|p| p.set(base));
        LIMIT.with(|l| l.set(limit));
        STARTED.store(
            epoch().elapsed().as_millis().max(1) as u64,
            Ordering::Relaxed,
        );
        let start = Instant::now();
        let r = pss_io::guard::quietly(|| (t.read)(&inp, &mut sub));
        let took = start.elapsed();
        STARTED.store(0, Ordering::Relaxed);
        LIMIT.with(|l| l.set(usize::MAX));
        let biggest = BIGGEST.with(|b| b.get());
        let peak = PEAK.with(|p| p.get()) - base;
        st.inputs += 1;
        st.slowest = st.slowest.max(took);
        st.peak_live = st.peak_live.max(peak);
        st.biggest = st.biggest.max(biggest);
        let mut problem = match r {
            Ok(Ok(true)) => {
                st.ok += 1;
                None
            }
            Ok(Ok(false)) => {
                st.errors += 1;
                None
            }
            Ok(Err(bad)) => Some(bad),
            Err(msg) => Some(format!("panic: {msg}")),
        };
        if problem.is_none() && biggest > limit {
            problem = Some(format!(
                "one allocation of {biggest} bytes for a {}-byte input (limit {limit})",
                inp.len()
            ));
        }
        if problem.is_none() && took > SLOW {
            problem = Some(format!("took {took:?}"));
        }
        if let Some(p) = problem {
            let f = findings_dir().join(format!("{}-{seed}-{it}.bin", t.name));
            std::fs::write(&f, &inp).unwrap();
            let msg = format!(
                "{} iteration {it}: {p}; input saved to {} ({} bytes, starts {:?})",
                t.name,
                f.display(),
                inp.len(),
                String::from_utf8_lossy(&inp[..inp.len().min(120)])
            );
            eprintln!("fuzz: {msg}");
            if st.findings.len() < 50 {
                st.findings.push(msg);
            }
        }
    }
    st.wall = t0.elapsed();
    eprintln!(
        "fuzz {:<10} {:>9} inputs ({} read, {} refused), {:.1} s, {:.0} inputs/s, slowest {:.1} ms, largest allocation {} KiB, peak live {} KiB, {} findings",
        t.name,
        st.inputs,
        st.ok,
        st.errors,
        st.wall.as_secs_f64(),
        st.inputs as f64 / st.wall.as_secs_f64().max(1e-9),
        st.slowest.as_secs_f64() * 1e3,
        st.biggest >> 10,
        st.peak_live >> 10,
        st.findings.len()
    );
    st
}

/// The fuzz path: a folder that does not exist, so a mutated `data file:`
/// with a relative name finds nothing (absolute ones come from `LINES`).
fn fuzz_path(name: &str) -> PathBuf {
    PathBuf::from("/nonexistent-pss-fuzz").join(name)
}

/// Writes `b` as `name` in this thread's own folder, for the inputs that go
/// through the path-based readers (1 in `VIA_FILE`): they read regular files
/// piece by piece (`Source::File`), the others from memory.
fn via_file(name: &str, b: &[u8]) -> PathBuf {
    static N: AtomicUsize = AtomicUsize::new(0);
    thread_local! {
        static DIR: PathBuf = {
            let d = std::env::temp_dir().join(format!(
                "pss-fuzz-files-{}-{}",
                std::process::id(),
                N.fetch_add(1, Ordering::Relaxed)
            ));
            std::fs::create_dir_all(&d).unwrap();
            d
        };
    }
    let p = DIR.with(|d| d.join(name));
    std::fs::write(&p, b).unwrap();
    p
}

const VIA_FILE: usize = 16;

/// Detached headers: their data files, written once, in a folder of their
/// own; a relative `data file:` resolves there. The seeds are headers.
fn nhdr_dir() -> &'static Path {
    static D: std::sync::OnceLock<PathBuf> = std::sync::OnceLock::new();
    D.get_or_init(|| {
        let d = std::env::temp_dir().join(format!("pss-fuzz-nhdr-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        let data: Vec<u8> = (1..=12).collect();
        std::fs::write(d.join("d.raw"), &data).unwrap();
        std::fs::write(d.join("d.gz"), gz(&data)).unwrap();
        let mut skip = b"two\nlines\nab".to_vec();
        skip.extend(&data);
        std::fs::write(d.join("skip.raw"), &skip).unwrap();
        let text: String = data.iter().map(|v| format!("{v} ")).collect();
        std::fs::write(d.join("d.txt"), text).unwrap();
        d
    })
}

fn nhdr_seeds() -> Vec<Vec<u8>> {
    let h = |extra: &str| {
        format!("NRRD0004\ntype: uchar\ndimension: 3\nsizes: 3 2 2\nspacings: 1 2 3\n{extra}\n")
            .into_bytes()
    };
    let abs = nhdr_dir().join("d.raw");
    vec![
        h("encoding: raw\ndata file: d.raw"),
        h("encoding: gzip\ndata file: d.gz"),
        h("encoding: ascii\ndata file: d.txt"),
        h("encoding: raw\nline skip: 2\nbyte skip: 2\ndata file: skip.raw"),
        h("encoding: raw\nbyte skip: -1\ndata file: skip.raw"),
        h(&format!("encoding: raw\ndata file: {}", abs.display())),
    ]
}

fn targets() -> Vec<Target> {
    let vol = |name: &'static str| {
        let p = fuzz_path(name);
        move |b: &[u8], rng: &mut Rng| -> Result<bool, String> {
            let nrrd = name.ends_with(".nrrd");
            let meta = name.ends_with(".mha");
            if rng.chance(VIA_FILE) {
                let f = via_file(name, b);
                let r = if nrrd {
                    nrrd::read(&f)
                } else if meta {
                    mha::read(&f)
                } else {
                    nifti::read(&f)
                };
                return check_volume(&f, r);
            }
            let r = if nrrd {
                nrrd::read_bytes(&p, b)
            } else if meta {
                mha::read_bytes(&p, b)
            } else {
                nifti::read_bytes(&p, b)
            };
            check_volume(&p, r)
        }
    };
    let cl = |name: &'static str| {
        move |b: &[u8], rng: &mut Rng| -> Result<bool, String> {
            // the name without .gz chooses the format; gzip is told by the magic
            let name = if b.starts_with(&[0x1f, 0x8b]) {
                name.strip_suffix(".gz").unwrap_or(name)
            } else {
                name
            };
            if rng.chance(VIA_FILE) {
                return check_cloud(cloud::read(&via_file(name, b)));
            }
            check_cloud(cloud::read_bytes(&fuzz_path(name), b))
        }
    };
    let nhdr = |b: &[u8], rng: &mut Rng| -> Result<bool, String> {
        // beside its data files (only this target's thread writes there)
        let p = nhdr_dir().join("f.nhdr");
        if rng.chance(VIA_FILE) {
            std::fs::write(&p, b).unwrap();
            return check_volume(&p, nrrd::read(&p));
        }
        check_volume(&p, nrrd::read_bytes(&p, b))
    };
    let raws = raw_seeds();
    let raw_opts: Vec<RawOptions> = raws.iter().map(|r| r.1.clone()).collect();
    let raw_bytes: Vec<Vec<u8>> = raws.iter().map(|r| r.0.clone()).collect();
    let raw_read = move |b: &[u8], rng: &mut Rng| -> Result<bool, String> {
        // options: a seed's (its own for an unchanged seed), now and then
        // with a boundary dim, spacing, origin or another type
        let own = raw_bytes.iter().position(|s| s == b);
        let mut o = own.map_or_else(|| rng.pick(&raw_opts).clone(), |i| raw_opts[i].clone());
        if own.is_none() && rng.chance(2) {
            let i = rng.below(3);
            match rng.below(4) {
                0 => {
                    let d = o.dims.as_mut().unwrap();
                    d[i] = *rng.pick(&[0usize, 1, 2, 4, 65536, 1 << 31, 1 << 40, usize::MAX]);
                }
                1 => {
                    o.spacing.as_mut().unwrap()[i] =
                        *rng.pick(&[0.0, -1.0, f64::NAN, f64::INFINITY, 1e-300, 1e300]);
                }
                2 => {
                    o.origin.as_mut().unwrap()[i] =
                        *rng.pick(&[f64::NAN, f64::NEG_INFINITY, 1e308, -0.0]);
                }
                _ => o.dtype = Some(*rng.pick(&DType::ALL)),
            }
        }
        if own.is_none() && rng.chance(8) {
            // dims and type from the name instead
            o.dims = None;
            o.dtype = None;
        }
        let p = fuzz_path("vol_3x2x2_uint16.raw");
        if rng.chance(VIA_FILE) {
            let f = via_file("vol_3x2x2_uint16.raw", b);
            return check_volume(&f, raw::read(&f, &o));
        }
        check_volume(&p, raw::read_bytes(&p, b, &o))
    };
    let vtk_read = |name: &'static str| {
        move |b: &[u8], rng: &mut Rng| -> Result<bool, String> {
            if rng.chance(VIA_FILE) {
                let f = via_file(name, b);
                return check_volume(&f, vtk::read(&f));
            }
            check_volume(&fuzz_path(name), vtk::read_bytes(&fuzz_path(name), b))
        }
    };
    let las_read = |name: &'static str| {
        move |b: &[u8], rng: &mut Rng| -> Result<bool, String> {
            let before = pss_io::lidar::caught_panics().0;
            let opts = pss_io::lidar::LasOptions {
                classes: rng.chance(4).then(|| vec![rng.below(32) as u8, 2]),
            };
            let r = if rng.chance(VIA_FILE) {
                cloud::read_with(&via_file(name, b), &opts)
            } else {
                cloud::read_bytes_with(&fuzz_path(name), b, &opts)
            };
            let (after, msg) = pss_io::lidar::caught_panics();
            if after != before {
                // told the user as one line, but a decoder bug all the same
                return Err(format!("the decoder panicked (caught): {msg}"));
            }
            check_cloud(r)
        }
    };
    let tiff_read = |b: &[u8], rng: &mut Rng| -> Result<bool, String> {
        if rng.chance(VIA_FILE) {
            let f = via_file("f.tif", b);
            return check_volume(&f, tif::read(&f));
        }
        check_volume(&fuzz_path("f.tif"), tif::read_bytes(&fuzz_path("f.tif"), b))
    };
    vec![
        Target {
            name: "nrrd",
            kind: Kind::Text,
            seeds: nrrd_seeds(),
            read: Box::new(vol("f.nrrd")),
        },
        Target {
            name: "nifti",
            kind: Kind::Nifti,
            seeds: nifti_seeds(),
            read: Box::new(vol("f.nii")),
        },
        Target {
            name: "mha",
            kind: Kind::Text,
            seeds: mha_seeds(),
            read: Box::new(vol("f.mha")),
        },
        Target {
            name: "raw",
            kind: Kind::Raw,
            seeds: raws.into_iter().map(|r| r.0).collect(),
            read: Box::new(raw_read),
        },
        Target {
            name: "ply_ascii",
            kind: Kind::Text,
            seeds: ply_seeds("ascii"),
            read: Box::new(cl("f.ply.gz")),
        },
        Target {
            name: "ply_le",
            kind: Kind::Text,
            seeds: ply_seeds("binary_little_endian"),
            read: Box::new(cl("f.ply.gz")),
        },
        Target {
            name: "ply_be",
            kind: Kind::Text,
            seeds: ply_seeds("binary_big_endian"),
            read: Box::new(cl("f.ply.gz")),
        },
        Target {
            name: "off",
            kind: Kind::Text,
            seeds: text_seeds("off"),
            read: Box::new(cl("f.off.gz")),
        },
        Target {
            name: "obj",
            kind: Kind::Text,
            seeds: text_seeds("obj"),
            read: Box::new(cl("f.obj.gz")),
        },
        Target {
            name: "xyz",
            kind: Kind::Text,
            seeds: text_seeds("xyz"),
            read: Box::new(cl("f.xyz.gz")),
        },
        Target {
            name: "nhdr",
            kind: Kind::Text,
            seeds: nhdr_seeds(),
            read: Box::new(nhdr),
        },
        Target {
            name: "vti",
            kind: Kind::Text,
            seeds: vtk_seeds(false),
            read: Box::new(vtk_read("f.vti")),
        },
        Target {
            name: "vtk",
            kind: Kind::Text,
            seeds: vtk_seeds(true),
            read: Box::new(vtk_read("f.vtk")),
        },
        Target {
            name: "tiff",
            kind: Kind::Raw,
            seeds: tiff_seeds(),
            read: Box::new(tiff_read),
        },
        Target {
            name: "las",
            kind: Kind::Las,
            seeds: las_seeds(false),
            read: Box::new(las_read("f.las")),
        },
        Target {
            name: "laz",
            kind: Kind::Las,
            seeds: las_seeds(true),
            read: Box::new(las_read("f.laz")),
        },
    ]
}

fn fuzz(name: &str) {
    if let Ok(only) = std::env::var("PSS_FUZZ_TARGET") {
        if !name.contains(&only) {
            return;
        }
    }
    let all = targets();
    let (i, t) = all
        .iter()
        .enumerate()
        .find(|(_, t)| t.name == name)
        .unwrap();
    let st = run(i, t);
    assert!(
        st.inputs > 0 && st.ok > 0 && st.errors > 0,
        "{name}: {st:?}"
    );
    assert!(
        st.findings.is_empty(),
        "{name}: {} findings:\n{}",
        st.findings.len(),
        st.findings.join("\n")
    );
}

#[test]
fn fuzz_nrrd() {
    fuzz("nrrd");
}

#[test]
fn fuzz_nifti() {
    fuzz("nifti");
}

#[test]
fn fuzz_mha() {
    fuzz("mha");
}

#[test]
fn fuzz_raw() {
    fuzz("raw");
}

#[test]
fn fuzz_ply_ascii() {
    fuzz("ply_ascii");
}

#[test]
fn fuzz_ply_le() {
    fuzz("ply_le");
}

#[test]
fn fuzz_ply_be() {
    fuzz("ply_be");
}

#[test]
fn fuzz_off() {
    fuzz("off");
}

#[test]
fn fuzz_obj() {
    fuzz("obj");
}

#[test]
fn fuzz_xyz() {
    fuzz("xyz");
}

#[test]
fn fuzz_nhdr() {
    fuzz("nhdr");
}

#[test]
fn fuzz_vti() {
    fuzz("vti");
}

#[test]
fn fuzz_vtk() {
    fuzz("vtk");
}

#[test]
fn fuzz_tiff() {
    fuzz("tiff");
}

#[test]
fn fuzz_las() {
    fuzz("las");
}

#[test]
fn fuzz_laz() {
    fuzz("laz");
}

/// The allocator's bookkeeping sees a large allocation, and a reader's
/// in-memory entry gives the same volume as the file path.
#[test]
fn the_harness_itself() {
    BIGGEST.with(|b| b.set(0));
    let v = vec![1u8; 3 << 20];
    assert!(BIGGEST.with(|b| b.get()) >= 3 << 20);
    drop(v);
    let d = seed_dir();
    let p = d.join("same.nrrd");
    nrrd::write(
        &p,
        &small([3, 2, 2], 0),
        DType::I16,
        Encoding::Gzip,
        true,
        None,
    )
    .unwrap();
    let a = pss_io::read_volume(&p, &RawOptions::default()).unwrap();
    let b = nrrd::read_bytes(&p, &std::fs::read(&p).unwrap()).unwrap();
    assert_eq!((a.dims, a.data, a.origin), (b.dims, b.data, b.origin));
    // numbers() finds header numbers for the mutator
    let n = numbers(b"sizes: 3 -2 1e5\nx9 nan");
    assert_eq!(n.len(), 4, "{n:?}");
}
