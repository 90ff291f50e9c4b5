//! The layer under every point writer: the [`PointSink`] they implement,
//! and [`Spool`], the named spool files beside a target that hold a
//! writer's streams until `finish` assembles the file (removed when
//! dropped). The writers (`ply`, `gltf`, `text`) build on this; the factory
//! that picks one by file name (`sink`) builds on them.

use crate::WriteError;
use pss_core::PointSet;
use std::fs::File;
use std::io::{BufWriter, Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

/// Where points go, batch by batch.
pub trait PointSink {
    fn push(&mut self, pts: &PointSet) -> Result<(), WriteError>;
    /// Writes the file; nothing exists at the target before this succeeds.
    fn finish(self: Box<Self>) -> Result<(), WriteError>;
}

/// Named spool files beside a target, removed when dropped.
pub struct Spool {
    target: PathBuf,
    files: Vec<(PathBuf, BufWriter<File>)>,
}

/// Read access to the spooled parts while the final file is written.
pub struct Parts<'a> {
    files: &'a mut [(PathBuf, BufWriter<File>)],
}

impl Parts<'_> {
    /// Copies part `i` into `w`.
    pub fn copy(&mut self, i: usize, w: &mut dyn Write) -> std::io::Result<()> {
        let f = self.files[i].1.get_mut();
        f.seek(SeekFrom::Start(0))?;
        let mut buf = vec![0u8; 1 << 20];
        loop {
            let n = f.read(&mut buf)?;
            if n == 0 {
                return Ok(());
            }
            w.write_all(&buf[..n])?;
        }
    }
}

impl Spool {
    pub fn new(target: &Path, parts: &[&str]) -> Result<Spool, WriteError> {
        // built up in place, so that a failure removes the parts made so far
        let mut spool = Spool {
            target: target.to_path_buf(),
            files: Vec::new(),
        };
        for p in parts {
            let path = crate::atomic::spool_path(target, p);
            let f = crate::atomic::create_registered(&path, |q| {
                File::options()
                    .read(true)
                    .write(true)
                    .create(true)
                    .truncate(true)
                    .open(q)
            })
            .map_err(|e| WriteError::io(target, e))?;
            spool
                .files
                .push((path, BufWriter::with_capacity(1 << 20, f)));
        }
        Ok(spool)
    }

    fn err(&self, e: std::io::Error) -> WriteError {
        WriteError::io(&self.target, e)
    }

    pub fn append(&mut self, part: usize, bytes: &[u8]) -> Result<(), WriteError> {
        let r = self.files[part].1.write_all(bytes);
        r.map_err(|e| self.err(e))
    }

    /// Reads part `part` back whole, as elements of `T` (a writer that must
    /// see every element before writing any: glTF `--compress`).
    pub fn read<T: crate::le::LeScalars>(&mut self, part: usize) -> Result<Vec<T>, WriteError> {
        let f = &mut self.files[part].1;
        let r = (|| {
            f.flush()?;
            let f = f.get_mut();
            let len = f.seek(SeekFrom::End(0))? as usize;
            let mut v = vec![T::zeroed(); len / std::mem::size_of::<T>()];
            f.seek(SeekFrom::Start(0))?;
            f.read_exact(bytemuck::cast_slice_mut(&mut v))?;
            // the spools hold little-endian bytes (`crate::le`)
            crate::le::from_le(&mut v);
            Ok(v)
        })();
        r.map_err(|e| self.err(e))
    }

    /// Writes the target through `assemble` (given the parts), atomically.
    pub fn finish<F>(self, assemble: F) -> Result<(), WriteError>
    where
        F: FnOnce(&mut BufWriter<File>, &mut Parts) -> std::io::Result<()>,
    {
        let target = self.target.clone();
        self.finish_as(&target, assemble)
    }

    /// Like [`Self::finish`], into another file than the one named at creation.
    pub fn finish_as<F>(mut self, target: &Path, assemble: F) -> Result<(), WriteError>
    where
        F: FnOnce(&mut BufWriter<File>, &mut Parts) -> std::io::Result<()>,
    {
        for (_, f) in &mut self.files {
            let r = f.flush();
            if let Err(e) = r {
                return Err(WriteError::io(&self.target, e));
            }
        }
        let mut parts = Parts {
            files: &mut self.files,
        };
        crate::atomic::write_atomic(target, |w| assemble(w, &mut parts))
    }
}

impl Drop for Spool {
    fn drop(&mut self) {
        for (p, _) in &self.files {
            crate::atomic::discard(p);
        }
    }
}
