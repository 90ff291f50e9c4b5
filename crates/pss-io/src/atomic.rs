//! Output files that appear whole or not at all.
//!
//! Every write goes to a hidden temporary file beside its target and is
//! renamed into place only when complete. Inside a [`Batch`] the renames wait
//! for [`Batch::commit`], so a command leaves all of its outputs or none;
//! dropping the batch removes every temporary file. Symbolic links are
//! written through: the file they lead to is replaced atomically and the
//! link stays. FIFOs, character devices and `-` (standard output) cannot be
//! replaced, so they are written directly. Every temporary and spool file is
//! registered, so that [`remove_temporaries`] (called by the command line's
//! signal handler) can delete them when the process is interrupted.

use crate::WriteError;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Mutex, MutexGuard};

/// Temporary files that exist now, and the renames a batch holds back.
struct Registry {
    /// Set by [`remove_temporaries`]: no temporary file may be made after it.
    closed: bool,
    live: Vec<PathBuf>,
    /// The renames held back by the batch of one thread (the one that began it).
    deferred: Option<(std::thread::ThreadId, Vec<(PathBuf, PathBuf)>)>,
}

static REGISTRY: Mutex<Registry> = Mutex::new(Registry {
    closed: false,
    live: Vec::new(),
    deferred: None,
});

fn registry() -> MutexGuard<'static, Registry> {
    // a panic elsewhere must not stop the clean-up
    REGISTRY.lock().unwrap_or_else(|e| e.into_inner())
}

/// Creates a temporary file (with `open`) and records it, under the
/// registry's lock, so that a signal's clean-up either sees it or comes
/// before it is made (and then it is not made).
pub(crate) fn create_registered(
    p: &Path,
    open: impl FnOnce(&Path) -> std::io::Result<File>,
) -> std::io::Result<File> {
    let mut r = registry();
    if r.closed {
        return Err(std::io::Error::other("interrupted"));
    }
    let f = open(p)?;
    r.live.push(p.to_path_buf());
    Ok(f)
}

/// Forgets a temporary file that was renamed or removed.
pub(crate) fn unregister(p: &Path) {
    let mut r = registry();
    if let Some(i) = r.live.iter().rposition(|q| q == p) {
        r.live.swap_remove(i);
    }
}

/// Removes a temporary file and forgets it.
pub(crate) fn discard(p: &Path) {
    let _ = std::fs::remove_file(p);
    unregister(p);
}

/// Deletes every temporary and spool file of this process (for a signal
/// handler: the process exits right after). Returns how many were removed.
pub fn remove_temporaries() -> usize {
    let mut r = registry();
    r.closed = true;
    let mut n = 0;
    for p in r.live.drain(..) {
        if std::fs::remove_file(&p).is_ok() {
            n += 1;
        }
    }
    r.deferred = None;
    n
}

/// Where writing a path leads.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Target {
    /// A regular file (that may not exist yet): written through a temporary
    /// file beside it, then renamed. Symbolic links are already followed.
    File(PathBuf),
    /// A FIFO or character device: written directly.
    Stream(PathBuf),
    /// `-`: standard output, written directly.
    Stdout,
}

/// Resolves what writing `path` would write: `-` is standard output,
/// symbolic links are followed to the file they name (which need not exist
/// yet), FIFOs and character devices are streams. Directories, block
/// devices and sockets are refused.
pub fn resolve(path: &Path) -> std::io::Result<Target> {
    use std::io::{Error, ErrorKind};
    use std::os::unix::fs::FileTypeExt;
    if path.as_os_str() == "-" {
        return Ok(Target::Stdout);
    }
    // the descriptors of this process (/dev/stdout, /proc/self/fd/1) are
    // streams whatever they lead to: a pipe, a terminal, or a file the shell opened
    let s = path.to_string_lossy();
    if ["/dev/stdout", "/dev/stderr", "/dev/fd/", "/proc/self/fd/"]
        .iter()
        .any(|d| s.starts_with(d))
    {
        return Ok(Target::Stream(path.to_path_buf()));
    }
    // what the kernel finds (it follows every link, /proc's magic ones too)
    if let Ok(m) = std::fs::metadata(path) {
        let ft = m.file_type();
        return if ft.is_file() {
            Ok(Target::File(std::fs::canonicalize(path)?))
        } else if ft.is_fifo() || ft.is_char_device() || ft.is_socket() {
            Ok(Target::Stream(path.to_path_buf()))
        } else if ft.is_dir() {
            Err(Error::new(ErrorKind::IsADirectory, "is a directory"))
        } else {
            Err(Error::other(
                "is not a regular file, FIFO or character device",
            ))
        };
    }
    // a new file, possibly behind a dangling link: follow the links by hand
    let mut p = path.to_path_buf();
    for _ in 0..40 {
        match std::fs::symlink_metadata(&p) {
            Ok(m) if m.file_type().is_symlink() => {
                let t = std::fs::read_link(&p)?;
                p = if t.is_absolute() {
                    t
                } else {
                    p.parent().unwrap_or(Path::new("")).join(t)
                };
            }
            Ok(_) => return Err(Error::other("cannot be resolved")),
            Err(e) if e.kind() == ErrorKind::NotFound => return Ok(Target::File(p)),
            Err(e) => return Err(e),
        }
    }
    Err(Error::other("too many levels of symbolic links"))
}

/// Removes the temporary and spool files that killed runs (SIGKILL, power
/// loss) left beside `target`: hidden `.NAME.*tmp-PID-N` names whose process
/// no longer exists. Returns how many were removed.
pub fn remove_stale_beside(target: &Path) -> usize {
    let Some(name) = target.file_name().map(|n| n.to_string_lossy().to_string()) else {
        return 0;
    };
    let Ok(dir) = std::fs::read_dir(parent_dir(target)) else {
        return 0;
    };
    let prefix = format!(".{name}.");
    let mut n = 0;
    for e in dir.flatten() {
        let f = e.file_name().to_string_lossy().to_string();
        let Some(rest) = f.strip_prefix(&prefix) else {
            continue;
        };
        let Some((_, tail)) = rest.rsplit_once("tmp-") else {
            continue;
        };
        let Some((pid, count)) = tail.split_once('-') else {
            continue;
        };
        let (Ok(pid), true) = (
            pid.parse::<u32>(),
            count.chars().all(|c| c.is_ascii_digit()),
        ) else {
            continue;
        };
        let alive = pid == std::process::id() || Path::new(&format!("/proc/{pid}")).exists();
        if !alive && std::fs::remove_file(e.path()).is_ok() {
            n += 1;
        }
    }
    n
}

static COUNTER: AtomicUsize = AtomicUsize::new(0);

/// A hidden name beside `path` that no other write of this process uses:
/// `.NAME.TAG.tmp-PID-N`.
pub(crate) fn hidden_beside(path: &Path, tag: &str) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().to_string())
        .unwrap_or_default();
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    let tag = if tag.is_empty() {
        String::new()
    } else {
        format!(".{tag}")
    };
    path.with_file_name(format!(".{name}{tag}.tmp-{}-{n}", std::process::id()))
}

/// The directory a regular-file target lives in (`.` for a bare name).
pub fn parent_dir(p: &Path) -> &Path {
    match p.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    }
}

/// Checks before any work that `path` can be written: its directory exists,
/// is a directory and takes a new file (probed with a temporary file). Says
/// what is wrong in words, for a one-line error naming the path.
pub fn check_writable(path: &Path) -> Result<Target, String> {
    let t = resolve(path).map_err(|e| e.to_string())?;
    if let Target::File(p) = &t {
        remove_stale_beside(p);
        let dir = parent_dir(p);
        match std::fs::metadata(dir) {
            Ok(m) if m.is_dir() => {}
            Ok(_) => return Err(format!("{} is not a directory", dir.display())),
            Err(_) => return Err(format!("directory {} does not exist", dir.display())),
        }
        let probe = hidden_beside(p, "probe");
        let r = create_registered(&probe, |q| File::create(q));
        discard(&probe);
        if let Err(e) = r {
            return Err(format!("cannot write in {}: {e}", dir.display()));
        }
        // a file the user made read-only is kept, as cp would without -f
        if let Ok(m) = std::fs::metadata(p) {
            if m.permissions().readonly() {
                return Err(
                    "is read-only (no write permission); remove it or make it writable".into(),
                );
            }
        }
    }
    Ok(t)
}

/// A file's identity: device and inode when it exists (hard and symbolic
/// links to one file agree), else its absolute path with the directory
/// canonicalised. `-` is standard output.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Identity {
    Inode(u64, u64),
    Path(PathBuf),
    Stdout,
}

/// The identity of what reading or writing `path` touches.
pub fn identity(path: &Path) -> Identity {
    use std::os::unix::fs::MetadataExt;
    if path.as_os_str() == "-" {
        // what descriptor 1 is: the input itself when a shell redirected it
        // there (`-o - 1<>in.nrrd`, `>> in.ply`), the same pipe as /dev/stdout
        return stdout_file()
            .and_then(|f| f.metadata())
            .map(|m| Identity::Inode(m.dev(), m.ino()))
            .unwrap_or(Identity::Stdout);
    }
    if let Ok(m) = std::fs::metadata(path) {
        return Identity::Inode(m.dev(), m.ino());
    }
    let p = match resolve(path) {
        Ok(Target::File(p)) | Ok(Target::Stream(p)) => p,
        _ => path.to_path_buf(),
    };
    let dir = std::fs::canonicalize(parent_dir(&p)).unwrap_or_else(|_| parent_dir(&p).into());
    Identity::Path(dir.join(p.file_name().unwrap_or_default()))
}

/// The identity of an input `path`: [`identity`], but `-` is standard
/// input (what descriptor 0 is: a pipe, or the file a shell redirected from,
/// which an output then must not replace).
pub fn input_identity(path: &Path) -> Identity {
    use std::os::unix::fs::MetadataExt;
    if path.as_os_str() == "-" {
        return std::fs::metadata("/dev/stdin")
            .map(|m| Identity::Inode(m.dev(), m.ino()))
            .unwrap_or_else(|_| Identity::Path(PathBuf::from("/dev/stdin")));
    }
    identity(path)
}

/// Holds back every rename of [`write_atomic`] (and so of every writer of
/// this crate) until [`Batch::commit`]; dropping it uncommitted removes the
/// temporary files. One batch at a time per process; it holds back the
/// writes of the thread that began it.
pub struct Batch {
    active: bool,
}

impl Batch {
    pub fn begin() -> Batch {
        let mut r = registry();
        assert!(r.deferred.is_none(), "one output batch at a time");
        r.deferred = Some((std::thread::current().id(), Vec::new()));
        Batch { active: true }
    }

    /// Renames every finished output into place.
    pub fn commit(mut self) -> Result<(), WriteError> {
        self.active = false;
        let pending = registry().deferred.take().map(|d| d.1).unwrap_or_default();
        let mut first_err = None;
        for (tmp, dst) in pending {
            if first_err.is_some() {
                discard(&tmp);
                continue;
            }
            match std::fs::rename(&tmp, &dst) {
                Ok(()) => unregister(&tmp),
                Err(e) => {
                    discard(&tmp);
                    first_err = Some(WriteError::io(&dst, e));
                }
            }
        }
        first_err.map_or(Ok(()), Err)
    }
}

impl Drop for Batch {
    fn drop(&mut self) {
        if self.active {
            let pending = registry().deferred.take().map(|d| d.1).unwrap_or_default();
            for (tmp, _) in pending {
                discard(&tmp);
            }
        }
    }
}

/// Opens standard output as a file (a duplicate of descriptor 1).
fn stdout_file() -> std::io::Result<File> {
    use std::os::fd::AsFd;
    Ok(File::from(std::io::stdout().as_fd().try_clone_to_owned()?))
}

/// Calls `write` on a buffered temporary file next to `path` (or on `path`
/// itself for streams, see [`Target`]) and renames it to `path` only when
/// everything succeeded, at once or when the [`Batch`] commits; otherwise
/// removes it. An existing target keeps its permissions.
pub fn write_atomic<F>(path: &Path, write: F) -> Result<(), WriteError>
where
    F: FnOnce(&mut BufWriter<File>) -> std::io::Result<()>,
{
    let err = |e: std::io::Error| WriteError::io(path, e);
    let direct = |f: File, write: F| -> std::io::Result<()> {
        let mut w = BufWriter::with_capacity(1 << 20, f);
        write(&mut w)?;
        w.flush()
    };
    let real = match resolve(path).map_err(err)? {
        Target::Stdout => return direct(stdout_file().map_err(err)?, write).map_err(err),
        Target::Stream(p) => {
            let f = File::options().write(true).open(&p).map_err(err)?;
            return direct(f, write).map_err(err);
        }
        Target::File(p) => p,
    };
    let tmp = hidden_beside(&real, "");
    let result = (|| {
        let f = create_registered(&tmp, |q| File::create(q))?;
        if let Ok(m) = std::fs::metadata(&real) {
            f.set_permissions(m.permissions())?;
        }
        let mut w = BufWriter::with_capacity(1 << 20, f);
        write(&mut w)?;
        w.flush()?;
        w.get_ref().sync_all()?;
        drop(w);
        let mut r = registry();
        if let Some((owner, d)) = r.deferred.as_mut() {
            if *owner == std::thread::current().id() {
                d.push((tmp.clone(), real.clone()));
                return Ok(());
            }
        }
        drop(r);
        std::fs::rename(&tmp, &real)?;
        unregister(&tmp);
        Ok(())
    })();
    if result.is_err() {
        discard(&tmp);
    }
    result.map_err(err)
}

/// Where the spool files of an output go: beside the file it resolves to,
/// or in the temporary directory for streams.
pub(crate) fn spool_path(target: &Path, tag: &str) -> PathBuf {
    match resolve(target) {
        Ok(Target::File(p)) => hidden_beside(&p, tag),
        _ => {
            let name = target
                .file_name()
                .filter(|n| *n != "-")
                .map(|n| n.to_string_lossy().to_string())
                .unwrap_or_else(|| "stdout".into());
            hidden_beside(&std::env::temp_dir().join(name), tag)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("pss-atomic-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn hidden(d: &Path) -> usize {
        std::fs::read_dir(d)
            .unwrap()
            .flatten()
            .filter(|e| e.file_name().to_string_lossy().contains(".tmp-"))
            .count()
    }

    #[test]
    fn a_batch_renames_at_commit_and_removes_when_dropped() {
        let d = dir("batch");
        let (a, b) = (d.join("a.txt"), d.join("b.txt"));
        {
            let _batch = Batch::begin();
            write_atomic(&a, |w| w.write_all(b"a")).unwrap();
            write_atomic(&b, |w| w.write_all(b"b")).unwrap();
            assert!(!a.exists() && !b.exists(), "renamed before the commit");
            assert_eq!(hidden(&d), 2);
        }
        assert!(!a.exists() && !b.exists());
        assert_eq!(hidden(&d), 0, "dropping the batch left temporaries");
        let batch = Batch::begin();
        write_atomic(&a, |w| w.write_all(b"a")).unwrap();
        batch.commit().unwrap();
        assert_eq!(std::fs::read(&a).unwrap(), b"a");
        assert_eq!(hidden(&d), 0);
    }

    #[test]
    fn a_failed_write_leaves_nothing_and_keeps_the_old_file() {
        let d = dir("fail");
        let a = d.join("a.txt");
        std::fs::write(&a, b"old").unwrap();
        let r = write_atomic(&a, |w| {
            w.write_all(b"new")?;
            Err(std::io::Error::other("disk on fire"))
        });
        let e = r.unwrap_err();
        assert!(
            matches!(&e.kind, crate::WriteErrorKind::Io(io) if io.to_string() == "disk on fire"),
            "{e:?}"
        );
        assert_eq!(std::fs::read(&a).unwrap(), b"old");
        assert_eq!(hidden(&d), 0);
    }

    #[test]
    fn links_resolve_to_their_files_and_devices_are_streams() {
        let d = dir("resolve");
        let f = d.join("f.txt");
        std::fs::write(&f, b"x").unwrap();
        let l = d.join("l.txt");
        std::os::unix::fs::symlink("f.txt", &l).unwrap();
        let canon = std::fs::canonicalize(&f).unwrap();
        assert_eq!(resolve(&l).unwrap(), Target::File(canon));
        let dangling = d.join("dangling.txt");
        std::os::unix::fs::symlink("new.txt", &dangling).unwrap();
        assert_eq!(resolve(&dangling).unwrap(), Target::File(d.join("new.txt")));
        assert_eq!(resolve(Path::new("-")).unwrap(), Target::Stdout);
        assert!(matches!(
            resolve(Path::new("/dev/null")).unwrap(),
            Target::Stream(_)
        ));
        assert!(resolve(&d).is_err());
        assert_eq!(identity(&l), identity(&f));
        assert_ne!(identity(&d.join("n1")), identity(&d.join("n2")));
        assert_eq!(identity(&d.join("n1")), identity(&d.join(".").join("n1")));
    }

    #[test]
    fn stale_temporaries_of_dead_processes_are_removed() {
        let d = dir("stale");
        let t = d.join("out.ply");
        // pid 4194305 is above Linux's pid_max limit: never alive
        std::fs::write(d.join(".out.ply.vertices.tmp-4194305-0"), b"x").unwrap();
        let mine = hidden_beside(&t, "vertices");
        std::fs::write(&mine, b"x").unwrap();
        std::fs::write(d.join(".other.ply.tmp-4194305-0"), b"x").unwrap();
        assert_eq!(remove_stale_beside(&t), 1);
        assert!(mine.exists(), "removed a live temporary");
        assert_eq!(hidden(&d), 2);
    }
}
