//! Every file a command reads and writes, checked before any work: each
//! output's extension, that its directory exists and takes a new file, and
//! that no output is an input (same inode or same canonical path: hard and
//! symbolic links included) or another output. The sidecars a format adds
//! (`.gltf` -> `.bin`, `.nhdr` -> `.raw`) count as outputs, and a detached
//! NRRD header's data files as inputs. Any collision or impossible path is
//! the user's (exit 2), named with both paths.

use crate::UserError;
use anyhow::Result;
use pss_io::atomic::{self, Identity, Target};
use std::path::{Path, PathBuf};

fn user(msg: String) -> anyhow::Error {
    UserError(msg).into()
}

/// What an output flag accepts.
pub struct Kind {
    /// Accepted endings (lower case), for regular files.
    pub exts: &'static [&'static str],
    /// Whether `-`, FIFOs and character devices may take it (streamable
    /// formats; a stream's format is the first of `exts`).
    pub stream: bool,
}

/// Point outputs (extract, project, convert): PLY, glTF, and positions
/// with normals as text.
pub const POINTS: Kind = Kind {
    exts: &[".ply", ".glb", ".gltf", ".xyz", ".xyzn", ".obj", ".off"],
    stream: true,
};
pub const MESH: Kind = Kind {
    exts: &[".glb", ".gltf", ".ply", ".obj"],
    stream: false,
};
pub const JSON: Kind = Kind {
    exts: &[".json"],
    stream: true,
};
pub const PNG: Kind = Kind {
    exts: &[".png"],
    stream: true,
};
pub const HITS: Kind = Kind {
    exts: &[".ply"],
    stream: true,
};
pub const VOLUME: Kind = Kind {
    exts: &[".nrrd", ".nhdr", ".nii", ".nii.gz"],
    stream: false,
};

/// The inputs and outputs of one command.
#[derive(Default)]
pub struct Plan {
    inputs: Vec<PathBuf>,
    /// (what names it, the path): `-o`, `--stats`, or the sidecar's owner.
    outputs: Vec<(String, PathBuf)>,
}

fn lower_name(p: &Path) -> String {
    p.file_name()
        .map(|n| n.to_string_lossy().to_lowercase())
        .unwrap_or_default()
}

/// Which of `exts` (lower case, with the dot) the file name of `p` ends
/// with, whatever its case: the longest (`.nii.gz` before `.gz`).
pub fn ext_in(p: &Path, exts: &[&'static str]) -> Option<&'static str> {
    longest_ending(&lower_name(p), exts)
}

/// The longest of `exts` that `name` ends with.
fn longest_ending(name: &str, exts: &[&'static str]) -> Option<&'static str> {
    exts.iter()
        .filter(|e| name.ends_with(**e))
        .max_by_key(|e| e.len())
        .copied()
}

/// [`ext_in`] of the name without a trailing `.gz` (the readers take
/// gzipped clouds: `scan.las.gz`).
pub fn ext_in_unzipped(p: &Path, exts: &[&'static str]) -> Option<&'static str> {
    let name = lower_name(p);
    longest_ending(name.strip_suffix(".gz").unwrap_or(&name), exts)
}

/// The data files a detached NRRD header names (single file or `LIST`);
/// relative names are relative to the header's directory.
fn nhdr_data_files(header: &Path) -> Vec<PathBuf> {
    use std::io::Read;
    let mut text = String::new();
    let Ok(f) = std::fs::File::open(header) else {
        return Vec::new();
    };
    let _ = f.take(1 << 16).read_to_string(&mut text);
    let dir = atomic::parent_dir(header);
    let at = |n: &str| {
        let p = Path::new(n.trim());
        if p.is_absolute() {
            p.to_path_buf()
        } else {
            dir.join(p)
        }
    };
    let mut out = Vec::new();
    let mut lines = text.lines();
    while let Some(l) = lines.next() {
        let Some((key, value)) = l.split_once(':') else {
            continue;
        };
        let key = key.trim();
        if key != "data file" && key != "datafile" {
            continue;
        }
        let value = value.trim_start_matches('=').trim();
        if value.starts_with("LIST") {
            out.extend(lines.by_ref().filter(|l| !l.trim().is_empty()).map(at));
        } else if !value.contains('%') {
            out.push(at(value));
        }
        break;
    }
    out
}

/// Whether the existing file `owner` names `side` (so replacing `side`
/// replaces the owner's own sidecar, not an unrelated file).
fn names_sidecar(owner: &Path, side: &Path) -> bool {
    use std::io::Read;
    let Some(name) = side.file_name().map(|n| n.to_string_lossy().to_string()) else {
        return false;
    };
    let mut text = Vec::new();
    let Ok(f) = std::fs::File::open(owner) else {
        return false;
    };
    let _ = f.take(1 << 20).read_to_end(&mut text);
    let text = String::from_utf8_lossy(&text);
    text.contains(&name) || text.contains(&name.replace(' ', "%20"))
}

impl Plan {
    pub fn new() -> Plan {
        Plan::default()
    }

    /// An input file, and the data files of a detached NRRD header.
    pub fn input(&mut self, p: &Path) -> &mut Plan {
        if lower_name(p).ends_with(".nhdr") {
            self.inputs.extend(nhdr_data_files(p));
        }
        self.inputs.push(p.to_path_buf());
        self
    }

    /// An output named by `flag`, with its sidecar when the format has one.
    pub fn output(&mut self, flag: &str, p: &Path, kind: &Kind) -> Result<&mut Plan> {
        if p.as_os_str().as_encoded_bytes().ends_with(b"/") {
            return Err(user(format!(
                "{}: {flag} names a directory (a trailing /), not a file",
                p.display()
            )));
        }
        let target = atomic::resolve(p).map_err(|e| user(format!("{}: {e}", p.display())))?;
        let name = lower_name(p);
        match &target {
            Target::File(_) => {
                if !kind.exts.iter().any(|e| name.ends_with(e)) {
                    return Err(user(format!(
                        "{}: {flag} must end in {}",
                        p.display(),
                        or_list(kind.exts)
                    )));
                }
            }
            Target::Stream(_) | Target::Stdout => {
                if !kind.stream {
                    return Err(user(format!(
                        "{}: {flag} cannot be written to a stream (it is not streamable)",
                        p.display()
                    )));
                }
                if name.ends_with(".gltf") {
                    return Err(user(format!(
                        "{}: a .gltf has a .bin beside it and cannot be a stream; write a .glb",
                        p.display()
                    )));
                }
            }
        }
        self.outputs.push((flag.to_string(), p.to_path_buf()));
        if let Target::File(real) = &target {
            let side = if name.ends_with(".gltf") {
                Some(real.with_extension("bin"))
            } else if name.ends_with(".nhdr") {
                Some(real.with_extension("raw"))
            } else {
                None
            };
            if let Some(side) = side {
                if side.exists() && !(real.exists() && names_sidecar(real, &side)) {
                    return Err(user(format!(
                        "{}: writing it would replace {}, which it does not name; remove that file or choose another name",
                        p.display(),
                        side.display()
                    )));
                }
                self.outputs
                    .push((format!("the sidecar of {}", p.display()), side));
            }
        }
        Ok(self)
    }

    /// Checks every output's directory and every pair of files.
    pub fn check(&self) -> Result<()> {
        for (_, o) in &self.outputs {
            atomic::check_writable(o).map_err(|e| user(format!("{}: {e}", o.display())))?;
        }
        let ins: Vec<Identity> = self
            .inputs
            .iter()
            .map(|p| atomic::input_identity(p))
            .collect();
        let outs: Vec<Identity> = self
            .outputs
            .iter()
            .map(|(_, p)| atomic::identity(p))
            .collect();
        for (i, (flag, o)) in self.outputs.iter().enumerate() {
            if let Some(j) = ins.iter().position(|x| *x == outs[i]) {
                return Err(user(format!(
                    "{}: {flag} would overwrite the input {}",
                    o.display(),
                    self.inputs[j].display()
                )));
            }
            if is_char_device(o) {
                continue; // /dev/null may take several outputs
            }
            if let Some(j) = outs[..i].iter().position(|x| *x == outs[i]) {
                let (other_flag, other) = &self.outputs[j];
                let stdout = |p: &Path| p.as_os_str() == "-" || p.starts_with("/dev/stdout");
                return Err(user(
                    if outs[i] == Identity::Stdout || stdout(o) || stdout(other) {
                        format!("standard output (-) is named by both {other_flag} and {flag}")
                    } else {
                        format!(
                            "{}: {flag} is the same file as {} ({other_flag})",
                            o.display(),
                            other.display()
                        )
                    },
                ));
            }
        }
        Ok(())
    }
}

/// `/dev/null` and the like (`-` counts when standard output is a terminal
/// or such a device), which may take several outputs.
fn is_char_device(p: &Path) -> bool {
    use std::os::unix::fs::FileTypeExt;
    if p.as_os_str() == "-" {
        return false; // two outputs on one standard output interleave
    }
    std::fs::metadata(p).is_ok_and(|m| m.file_type().is_char_device())
}

fn or_list(exts: &[&str]) -> String {
    match exts {
        [] => String::new(),
        [one] => one.to_string(),
        [rest @ .., last] => format!("{} or {last}", rest.join(", ")),
    }
}
