//! Writing outputs safely: whole files, whole output directories, never through a link.
//!
//! Every output marr writes goes through this module:
//!
//! * [`write_file`] writes one file to a temporary sibling and renames it into place, so a
//!   reader (or a crash) sees the old file or the new one, never half of one. The
//!   temporary name ([`temp_sibling`]) is short (at most 255 bytes for any legal file
//!   name) and carries the writer's process id, so temporaries left behind by a process
//!   that was killed are removed by the next write into that directory
//!   ([`clean_stale_temps`], Linux: the process is dead when `/proc/<pid>` is gone).
//! * [`check_output_file`] is the one rule for an output path, checked before any work:
//!   an existing entry (a file, or a link, even a dangling one) is replaced only with
//!   `overwrite`, and then the entry itself is replaced: a link is never followed, so a
//!   link in an output directory cannot make marr write outside it. The directory above
//!   the output must exist: marr never creates missing parents.
//! * [`OutputDir`] writes a set of files (`marr segment`, `marr represent`, `marr demo`)
//!   into a staging directory beside the target and puts the whole set in place at once
//!   ([`OutputDir::commit`]): a reader sees the whole old set or the whole new one, a
//!   failing `--force` rerun leaves the old set, and a failed first run leaves no
//!   directory at all.

use crate::IoError;
use std::ffi::OsStr;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

/// Every temporary file or directory marr creates starts with this.
const TMP_PREFIX: &str = ".marr-tmp-";

/// Bytes of the final name kept in a temporary name, for people looking at the directory.
const TMP_NAME_HINT_BYTES: usize = 48;

/// Distinguishes the temporaries of one process.
static TMP_COUNTER: AtomicU64 = AtomicU64::new(0);

/// A fresh temporary path beside `path`: `.marr-tmp-<pid>-<n>-<start of the name>`, at
/// most 85 bytes long whatever the length of the name (a 255-byte name stays writable).
pub fn temp_sibling(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let mut hint = String::new();
    for c in name.chars() {
        if hint.len() + c.len_utf8() > TMP_NAME_HINT_BYTES {
            break;
        }
        hint.push(c);
    }
    let n = TMP_COUNTER.fetch_add(1, Ordering::Relaxed);
    path.with_file_name(format!("{TMP_PREFIX}{}-{n}-{hint}", std::process::id()))
}

/// The process id a temporary name of marr's carries: `.marr-tmp-<pid>-...` (this
/// version), or `.NAME.marr-tmp-<pid>` (the temporary files of earlier versions).
fn temp_owner(name: &OsStr) -> Option<u32> {
    let name = name.to_str()?;
    if let Some(rest) = name.strip_prefix(TMP_PREFIX) {
        let (pid, _) = rest.split_once('-')?;
        return pid.parse().ok();
    }
    let (head, pid) = name.rsplit_once(".marr-tmp-")?;
    if head.starts_with('.') && !pid.is_empty() && pid.bytes().all(|b| b.is_ascii_digit()) {
        return pid.parse().ok();
    }
    None
}

/// Whether `pid` is known to be dead: on Linux, `/proc` is mounted and `/proc/<pid>` is
/// absent. Elsewhere nothing is known, and nothing is cleaned.
fn process_is_dead(pid: u32) -> bool {
    if pid == std::process::id() {
        return false;
    }
    cfg!(target_os = "linux")
        && Path::new("/proc/self").exists()
        && !Path::new(&format!("/proc/{pid}")).exists()
}

/// Removes the temporary files and directories that marr processes which are no longer
/// running left in `dir` (killed while writing), and returns how many were removed.
///
/// Best effort: entries that cannot be removed are left, and errors are ignored. Only
/// names marr itself gives its temporaries are touched (see [`temp_sibling`]).
pub fn clean_stale_temps(dir: &Path) -> usize {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return 0;
    };
    let mut removed = 0;
    for e in entries.flatten() {
        let name = e.file_name();
        let Some(pid) = temp_owner(&name) else {
            continue;
        };
        if !process_is_dead(pid) {
            continue;
        }
        let p = e.path();
        let is_dir = std::fs::symlink_metadata(&p).is_ok_and(|m| m.is_dir());
        let ok = if is_dir {
            std::fs::remove_dir_all(&p).is_ok()
        } else {
            std::fs::remove_file(&p).is_ok()
        };
        removed += usize::from(ok);
    }
    removed
}

/// The directory an output path is written into (`.` for a bare file name).
fn parent_dir(path: &Path) -> &Path {
    match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    }
}

fn not_found(path: &Path, what: String) -> IoError {
    IoError::Io {
        path: path.to_path_buf(),
        source: std::io::Error::new(std::io::ErrorKind::NotFound, what),
    }
}

/// Checks, before any work, that `path` may be written: its directory exists (marr never
/// creates missing parents), it is not a directory, and it does not exist unless
/// `overwrite`. A link counts as existing (even a dangling one): with `overwrite` the link
/// itself is replaced, never its target.
///
/// # Errors
/// [`IoError::Io`] (not found) naming the missing directory, [`IoError::IsDirectory`],
/// [`IoError::WouldOverwrite`].
pub fn check_output_file(path: &Path, overwrite: bool) -> Result<(), IoError> {
    let dir = parent_dir(path);
    if !dir.is_dir() {
        return Err(not_found(
            path,
            format!(
                "the output directory {} does not exist (marr does not create it)",
                dir.display()
            ),
        ));
    }
    match std::fs::symlink_metadata(path) {
        Ok(m) if m.is_dir() => Err(IoError::IsDirectory {
            path: path.to_path_buf(),
        }),
        Ok(_) if !overwrite => Err(IoError::WouldOverwrite {
            path: path.to_path_buf(),
        }),
        _ => Ok(()),
    }
}

/// Writes `bytes` to `path` whole: into a fresh temporary sibling (never a link's target),
/// then renamed over `path`, replacing an existing file or link only with `overwrite`
/// ([`check_output_file`]). Stale temporaries of dead processes in the directory are
/// removed first ([`clean_stale_temps`]).
///
/// # Errors
/// As [`check_output_file`], and [`IoError::Io`] when writing or renaming fails (the
/// temporary is then removed).
pub fn write_file(path: &Path, bytes: &[u8], overwrite: bool) -> Result<(), IoError> {
    write_file_with(path, overwrite, |f| f.write_all(bytes))
}

/// [`write_file`] with the content produced by `fill` into the open temporary file.
///
/// # Errors
/// As [`write_file`].
pub fn write_file_with(
    path: &Path,
    overwrite: bool,
    fill: impl FnOnce(&mut dyn Write) -> std::io::Result<()>,
) -> Result<(), IoError> {
    check_output_file(path, overwrite)?;
    clean_stale_temps(parent_dir(path));
    let tmp = temp_sibling(path);
    let io = |source| IoError::Io {
        path: path.to_path_buf(),
        source,
    };
    let result = (|| {
        // create_new: a link planted at the temporary name is an error, not followed.
        let file = std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&tmp)?;
        let mut w = std::io::BufWriter::new(file);
        fill(&mut w)?;
        w.into_inner().map_err(|e| e.into_error())?;
        std::fs::rename(&tmp, path)
    })();
    result.map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        io(e)
    })
}

/// Writes several files that belong together but live beside each other (`register
/// --pose-out`'s JSON and `.conf`) as nearly one set as sibling files can be: every output
/// is checked first ([`check_output_file`]), every content is written to its temporary, and
/// only then are the temporaries renamed into place, back to back. A failure while writing
/// leaves every old file as it was; when a rename fails, the files already renamed get
/// their old content back (kept as a hard link until the set is in place) or are removed if
/// they are new. What remains is the microseconds between two renames: a kill -9 there
/// leaves one new file beside one old one. A set that must be atomic goes in a directory
/// ([`OutputDir`]).
///
/// # Errors
/// As [`check_output_file`]; [`IoError::Io`] when writing or renaming fails.
pub fn write_sibling_files(files: &[(&Path, &[u8])], overwrite: bool) -> Result<(), IoError> {
    for (path, _) in files {
        check_output_file(path, overwrite)?;
    }
    for (path, _) in files {
        clean_stale_temps(parent_dir(path));
    }
    let io = |path: &Path| {
        let path = path.to_path_buf();
        move |source| IoError::Io { path, source }
    };
    // 1. Every content into its temporary.
    let mut temps: Vec<PathBuf> = Vec::with_capacity(files.len());
    let remove_all = |v: &[PathBuf]| {
        for t in v {
            let _ = std::fs::remove_file(t);
        }
    };
    for (path, bytes) in files {
        let tmp = temp_sibling(path);
        let written = (|| {
            let mut f = std::fs::OpenOptions::new()
                .write(true)
                .create_new(true)
                .open(&tmp)?;
            f.write_all(bytes)?;
            f.sync_all()
        })();
        if let Err(e) = written {
            let _ = std::fs::remove_file(&tmp);
            remove_all(&temps);
            return Err(io(path)(e));
        }
        temps.push(tmp);
    }
    // 2. The old entries kept (a hard link to each; a link itself, never its target).
    let mut backups: Vec<Option<PathBuf>> = Vec::with_capacity(files.len());
    for (path, _) in files {
        let b = if std::fs::symlink_metadata(path).is_ok() {
            let b = temp_sibling(path);
            if let Err(e) = std::fs::hard_link(path, &b) {
                remove_all(&temps);
                remove_all(&backups.iter().flatten().cloned().collect::<Vec<_>>());
                return Err(io(path)(e));
            }
            Some(b)
        } else {
            None
        };
        backups.push(b);
    }
    // 3. Every temporary into place; on failure, the ones already placed are undone.
    for (k, ((path, _), tmp)) in files.iter().zip(&temps).enumerate() {
        if let Err(e) = std::fs::rename(tmp, path) {
            for ((p, _), b) in files.iter().zip(&backups).take(k) {
                match b {
                    Some(b) => {
                        let _ = std::fs::rename(b, p);
                    }
                    None => {
                        let _ = std::fs::remove_file(p);
                    }
                }
            }
            remove_all(&temps[k..]);
            remove_all(
                &backups
                    .iter()
                    .skip(k)
                    .flatten()
                    .cloned()
                    .collect::<Vec<_>>(),
            );
            return Err(io(path)(e));
        }
    }
    remove_all(&backups.into_iter().flatten().collect::<Vec<_>>());
    Ok(())
}

/// A set of output files written into a staging directory beside the target directory
/// and put in place whole by [`OutputDir::commit`] (see the module docs).
///
/// The target may hold other files besides the set (they are kept: linked into the new
/// directory); it may not hold other directories, which could not be carried over
/// atomically ([`OutputDir::begin`] refuses). Dropping an `OutputDir` without committing
/// removes the staging directory and leaves the target as it was.
///
/// # Example
/// ```
/// let base = std::env::temp_dir().join(format!("marr-outdir-doc-{}", std::process::id()));
/// let _ = std::fs::remove_dir_all(&base);
/// std::fs::create_dir_all(&base).unwrap();
/// let out = base.join("result");
/// let set = marr_io::output::OutputDir::begin(&out, &["a.txt", "b.txt"], false).unwrap();
/// std::fs::write(set.path("a.txt"), "one").unwrap();
/// std::fs::write(set.path("b.txt"), "two").unwrap();
/// set.commit().unwrap();
/// assert_eq!(std::fs::read_to_string(out.join("b.txt")).unwrap(), "two");
/// std::fs::remove_dir_all(&base).unwrap();
/// ```
#[derive(Debug)]
pub struct OutputDir {
    target: PathBuf,
    staging: PathBuf,
    names: Vec<String>,
    committed: bool,
}

impl OutputDir {
    /// Checks the target and creates the staging directory, before any work.
    ///
    /// `names` are every file the command may write into the directory. The target's
    /// parent must exist; the target must be a directory or absent; without `overwrite`,
    /// none of `names` may exist in it; it may hold no directory that is not one of marr's
    /// temporaries. A link named as the target is resolved (the set replaces the linked
    /// directory, not the link). Stale temporaries of dead processes beside the target are
    /// removed.
    ///
    /// # Errors
    /// [`IoError::Io`] naming a missing parent, a target that is not a directory, a foreign
    /// sub-directory or an OS error; [`IoError::WouldOverwrite`] naming an existing output.
    pub fn begin(target: &Path, names: &[&str], overwrite: bool) -> Result<Self, IoError> {
        let io = |path: &Path, kind, what: String| IoError::Io {
            path: path.to_path_buf(),
            source: std::io::Error::new(kind, what),
        };
        let target = match std::fs::canonicalize(target) {
            Ok(t) => t,
            Err(_) if std::fs::symlink_metadata(target).is_ok() => {
                return Err(io(
                    target,
                    std::io::ErrorKind::NotFound,
                    "is a link to nothing; name an output directory".into(),
                ))
            }
            Err(_) => std::path::absolute(target).map_err(|source| IoError::Io {
                path: target.to_path_buf(),
                source,
            })?,
        };
        let Some(parent) = target.parent().map(Path::to_path_buf) else {
            return Err(io(
                &target,
                std::io::ErrorKind::InvalidInput,
                "cannot replace the root directory; name an output directory".into(),
            ));
        };
        if !parent.is_dir() {
            return Err(not_found(
                &target,
                format!(
                    "the directory {} does not exist (marr creates the output directory, \
                     not the directories above it)",
                    parent.display()
                ),
            ));
        }
        match std::fs::symlink_metadata(&target) {
            Ok(m) if !m.is_dir() => {
                return Err(io(
                    &target,
                    std::io::ErrorKind::AlreadyExists,
                    "exists and is not a directory".into(),
                ))
            }
            Ok(_) => {
                for name in names {
                    let p = target.join(name);
                    match std::fs::symlink_metadata(&p) {
                        Ok(m) if m.is_dir() => return Err(IoError::IsDirectory { path: p }),
                        Ok(_) if !overwrite => return Err(IoError::WouldOverwrite { path: p }),
                        _ => {}
                    }
                }
                let entries = std::fs::read_dir(&target).map_err(|source| IoError::Io {
                    path: target.clone(),
                    source,
                })?;
                for e in entries.flatten() {
                    let name = e.file_name();
                    let is_dir = e.file_type().is_ok_and(|t| t.is_dir());
                    if is_dir && temp_owner(&name).is_none() {
                        return Err(io(
                            &target,
                            std::io::ErrorKind::AlreadyExists,
                            format!(
                                "holds the directory {:?}, which is not one of the outputs; \
                                 the output set replaces the directory whole, so name a \
                                 directory of its own",
                                name
                            ),
                        ));
                    }
                }
            }
            Err(_) => {}
        }
        clean_stale_temps(&parent);
        let staging = temp_sibling(&target);
        std::fs::create_dir(&staging).map_err(|source| IoError::Io {
            path: staging.clone(),
            source,
        })?;
        Ok(Self {
            target,
            staging,
            names: names.iter().map(|s| s.to_string()).collect(),
            committed: false,
        })
    }

    /// Where to write output `name` now (inside the staging directory).
    pub fn path(&self, name: &str) -> PathBuf {
        self.staging.join(name)
    }

    /// Where output `name` will be once committed.
    pub fn final_path(&self, name: &str) -> PathBuf {
        self.target.join(name)
    }

    /// The target directory (absolute).
    pub fn target(&self) -> &Path {
        &self.target
    }

    /// Puts the written set in place at once and returns the target directory.
    ///
    /// A new target is the staging directory renamed. An existing one keeps the files
    /// that are not outputs (hard-linked into the staging directory) and is exchanged with
    /// it in one step (Linux `renameat2(RENAME_EXCHANGE)`; elsewhere, or where the file
    /// system lacks it, two renames with a moment in which the directory is absent, never
    /// mixed); the old set is then removed.
    ///
    /// # Errors
    /// [`IoError::Io`] when a file cannot be carried over or a rename fails; the target is
    /// then as it was.
    pub fn commit(mut self) -> Result<PathBuf, IoError> {
        let io = |path: &Path| {
            let path = path.to_path_buf();
            move |source| IoError::Io { path, source }
        };
        match std::fs::symlink_metadata(&self.target) {
            Err(_) => {
                std::fs::rename(&self.staging, &self.target).map_err(io(&self.target))?;
            }
            Ok(meta) => {
                for e in std::fs::read_dir(&self.target)
                    .map_err(io(&self.target))?
                    .flatten()
                {
                    let name = e.file_name();
                    let ours = name
                        .to_str()
                        .is_some_and(|n| self.names.iter().any(|k| k == n));
                    if ours || temp_owner(&name).is_some() {
                        continue;
                    }
                    let dst = self.staging.join(&name);
                    if std::fs::symlink_metadata(&dst).is_ok() {
                        continue;
                    }
                    std::fs::hard_link(e.path(), &dst).map_err(|source| IoError::Io {
                        path: e.path(),
                        source: std::io::Error::new(
                            source.kind(),
                            format!(
                                "cannot keep this file (not an output) in the new output \
                                 directory: {source}"
                            ),
                        ),
                    })?;
                }
                let _ = std::fs::set_permissions(&self.staging, meta.permissions());
                exchange(&self.staging, &self.target).map_err(io(&self.target))?;
                // The staging path now holds the old set.
                let _ = std::fs::remove_dir_all(&self.staging);
            }
        }
        self.committed = true;
        Ok(self.target.clone())
    }
}

impl Drop for OutputDir {
    fn drop(&mut self) {
        if !self.committed {
            let _ = std::fs::remove_dir_all(&self.staging);
        }
    }
}

/// Swaps two directories: atomically where the OS can, else by two renames (`b` is absent
/// for a moment, never mixed).
fn exchange(a: &Path, b: &Path) -> std::io::Result<()> {
    #[cfg(target_os = "linux")]
    {
        use rustix::fs::{renameat_with, RenameFlags, CWD};
        match renameat_with(CWD, a, CWD, b, RenameFlags::EXCHANGE) {
            Ok(()) => return Ok(()),
            Err(e) if e == rustix::io::Errno::INVAL || e == rustix::io::Errno::NOSYS => {}
            Err(e) => return Err(e.into()),
        }
    }
    let aside = temp_sibling(b);
    std::fs::rename(b, &aside)?;
    if let Err(e) = std::fs::rename(a, b) {
        let _ = std::fs::rename(&aside, b);
        return Err(e);
    }
    std::fs::rename(&aside, a)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    fn base(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("marr-output-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn ls(dir: &Path) -> Vec<String> {
        let mut v: Vec<String> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    }

    /// Sibling files: all refused when one exists (nothing written), all replaced with
    /// `overwrite`, a link replaced and its target untouched, no temporary or backup left.
    #[test]
    fn sibling_files_are_checked_first_and_replaced_together() {
        let d = base("siblings");
        let (a, b) = (d.join("pose.json"), d.join("pose.conf"));
        std::fs::write(&b, "old conf").unwrap();
        let e = write_sibling_files(&[(&a, b"new json"), (&b, b"new conf")], false).unwrap_err();
        assert!(matches!(e, IoError::WouldOverwrite { .. }), "{e}");
        assert!(!a.exists(), "nothing is written when one output is refused");
        assert_eq!(std::fs::read(&b).unwrap(), b"old conf");
        write_sibling_files(&[(&a, b"new json"), (&b, b"new conf")], true).unwrap();
        assert_eq!(std::fs::read(&a).unwrap(), b"new json");
        assert_eq!(std::fs::read(&b).unwrap(), b"new conf");
        assert_eq!(ls(&d), ["pose.conf", "pose.json"]);
        #[cfg(unix)]
        {
            let outside = d.join("outside");
            std::fs::write(&outside, "precious").unwrap();
            std::fs::remove_file(&a).unwrap();
            std::os::unix::fs::symlink(&outside, &a).unwrap();
            write_sibling_files(&[(&a, b"json 2"), (&b, b"conf 2")], true).unwrap();
            assert_eq!(std::fs::read(&outside).unwrap(), b"precious");
            assert!(!std::fs::symlink_metadata(&a)
                .unwrap()
                .file_type()
                .is_symlink());
            assert_eq!(std::fs::read(&a).unwrap(), b"json 2");
            assert_eq!(ls(&d), ["outside", "pose.conf", "pose.json"]);
        }
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn temp_names_are_short_and_recognised() {
        let long = "a".repeat(250) + ".ply";
        let t = temp_sibling(&Path::new("/x").join(&long));
        let n = t.file_name().unwrap().to_str().unwrap();
        assert!(n.len() <= 85, "{} bytes: {n}", n.len());
        assert_eq!(temp_owner(t.file_name().unwrap()), Some(std::process::id()));
        assert_eq!(temp_owner(OsStr::new(".out.ply.marr-tmp-4242")), Some(4242));
        assert_eq!(temp_owner(OsStr::new("out.ply")), None);
        assert_eq!(temp_owner(OsStr::new(".marr-tmp-x-1-a")), None);
    }

    #[test]
    fn a_255_byte_name_is_writable() {
        let d = base("long");
        let p = d.join("b".repeat(251) + ".xyz");
        assert_eq!(p.file_name().unwrap().len(), 255);
        write_file(&p, b"1 2 3\n", false).unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"1 2 3\n");
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[cfg(target_os = "linux")]
    #[test]
    fn stale_temps_of_dead_processes_are_removed() {
        let d = base("stale");
        // A pid above the kernel's maximum (4194304) is never alive.
        let dead = [".out.ply.marr-tmp-99999999", ".marr-tmp-99999998-0-out.ply"];
        for n in dead {
            std::fs::write(d.join(n), b"half").unwrap();
        }
        std::fs::create_dir(d.join(".marr-tmp-99999997-3-seg")).unwrap();
        std::fs::write(d.join(".marr-tmp-99999997-3-seg/labels.png"), b"x").unwrap();
        let live = format!(".marr-tmp-{}-999-mine", std::process::id());
        std::fs::write(d.join(&live), b"in progress").unwrap();
        std::fs::write(d.join(".keep.marr-tmp-notapid"), b"user").unwrap();
        write_file(&d.join("new.txt"), b"x", false).unwrap();
        assert_eq!(
            ls(&d),
            vec![".keep.marr-tmp-notapid".to_string(), live, "new.txt".into()]
        );
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[cfg(unix)]
    #[test]
    fn links_are_replaced_never_followed() {
        let d = base("links");
        let outside = d.join("outside.txt");
        std::fs::write(&outside, b"precious").unwrap();
        let out = d.join("out");
        std::fs::create_dir(&out).unwrap();
        std::os::unix::fs::symlink(&outside, out.join("a.txt")).unwrap();
        let e = write_file(&out.join("a.txt"), b"new", false).unwrap_err();
        assert!(matches!(e, IoError::WouldOverwrite { .. }), "{e}");
        write_file(&out.join("a.txt"), b"new", true).unwrap();
        assert_eq!(std::fs::read(&outside).unwrap(), b"precious");
        assert!(!std::fs::symlink_metadata(out.join("a.txt"))
            .unwrap()
            .file_type()
            .is_symlink());
        // A dangling link is an existing output: its target is never created.
        let ghost = d.join("ghost.txt");
        std::os::unix::fs::symlink(&ghost, out.join("b.txt")).unwrap();
        let e = write_file(&out.join("b.txt"), b"new", false).unwrap_err();
        assert!(matches!(e, IoError::WouldOverwrite { .. }), "{e}");
        assert!(!ghost.exists());
        write_file(&out.join("b.txt"), b"new", true).unwrap();
        assert!(
            !ghost.exists(),
            "the link is replaced, its target not created"
        );
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn missing_parent_is_refused() {
        let d = base("parent");
        let e = write_file(&d.join("no/such/x.txt"), b"x", false).unwrap_err();
        assert!(e.to_string().contains("does not exist"), "{e}");
        let e = OutputDir::begin(&d.join("no/such"), &["a"], false).unwrap_err();
        assert!(e.to_string().contains("does not exist"), "{e}");
        assert!(!d.join("no").exists());
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn output_dir_is_whole_or_absent() {
        let d = base("set");
        let out = d.join("seg");
        // A failed first run leaves nothing.
        {
            let set = OutputDir::begin(&out, &["a", "b"], false).unwrap();
            std::fs::write(set.path("a"), "1").unwrap();
        }
        assert_eq!(ls(&d), Vec::<String>::new());
        let set = OutputDir::begin(&out, &["a", "b"], false).unwrap();
        std::fs::write(set.path("a"), "old a").unwrap();
        std::fs::write(set.path("b"), "old b").unwrap();
        set.commit().unwrap();
        std::fs::write(out.join("notes.txt"), "mine").unwrap();
        // Without overwrite an existing output is refused before any work.
        let e = OutputDir::begin(&out, &["a", "b"], false).unwrap_err();
        assert!(matches!(e, IoError::WouldOverwrite { .. }), "{e}");
        // A failing --force rerun leaves the old set.
        {
            let set = OutputDir::begin(&out, &["a", "b"], true).unwrap();
            std::fs::write(set.path("a"), "new a").unwrap();
        }
        assert_eq!(std::fs::read_to_string(out.join("a")).unwrap(), "old a");
        assert_eq!(std::fs::read_to_string(out.join("b")).unwrap(), "old b");
        // A whole rerun replaces the set, keeps other files, drops outputs not rewritten.
        let set = OutputDir::begin(&out, &["a", "b"], true).unwrap();
        std::fs::write(set.path("a"), "new a").unwrap();
        set.commit().unwrap();
        assert_eq!(ls(&out), vec!["a".to_string(), "notes.txt".into()]);
        assert_eq!(std::fs::read_to_string(out.join("a")).unwrap(), "new a");
        assert_eq!(
            std::fs::read_to_string(out.join("notes.txt")).unwrap(),
            "mine"
        );
        assert_eq!(ls(&d), vec!["seg".to_string()], "no staging left beside");
        // A foreign sub-directory cannot be carried over: refused up front.
        std::fs::create_dir(out.join("sub")).unwrap();
        let e = OutputDir::begin(&out, &["a", "b"], true).unwrap_err();
        assert!(e.to_string().contains("sub"), "{e}");
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[cfg(unix)]
    #[test]
    fn output_dir_replaces_links_inside_never_their_targets() {
        let d = base("setlinks");
        let out = d.join("seg");
        std::fs::create_dir(&out).unwrap();
        let outside = d.join("outside.png");
        std::fs::write(&outside, b"precious").unwrap();
        std::os::unix::fs::symlink(&outside, out.join("a")).unwrap();
        std::os::unix::fs::symlink(d.join("ghost"), out.join("b")).unwrap();
        let e = OutputDir::begin(&out, &["a", "b"], false).unwrap_err();
        assert!(matches!(e, IoError::WouldOverwrite { .. }), "{e}");
        let set = OutputDir::begin(&out, &["a", "b"], true).unwrap();
        std::fs::write(set.path("a"), "A").unwrap();
        std::fs::write(set.path("b"), "B").unwrap();
        set.commit().unwrap();
        assert_eq!(std::fs::read(&outside).unwrap(), b"precious");
        assert!(!d.join("ghost").exists());
        assert_eq!(std::fs::read_to_string(out.join("a")).unwrap(), "A");
        std::fs::remove_dir_all(&d).unwrap();
    }
}
