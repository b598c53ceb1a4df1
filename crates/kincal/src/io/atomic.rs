//! Writing output files safely: never a half-written file, never over an input, never over
//! something that is not a regular file.
//!
//! The semantics of an output path, checked for every output of a command before any is
//! written ([`check_output`]):
//! - a new name in an existing directory: the file is created;
//! - an existing regular file: it is replaced whole (a temporary file, then a rename);
//! - a symbolic link to a regular file: the write goes through the link to its target, which is
//!   replaced atomically; the link stays a link;
//! - anything else is refused: a dangling link, a directory, a FIFO, a device, a socket, and `-`
//!   (outputs are files; tables and JSON go to stdout).

use std::fs::{self, File};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use super::{IoError, IoErrorKind};

/// Where an output path really writes: the path itself, or the target of the symbolic link it
/// is. Refuses paths that are not (or do not name) a regular file in an existing directory.
pub fn check_output(path: &Path) -> Result<PathBuf, IoError> {
    let refuse = |why: String| Err(IoError::new(IoErrorKind::Invalid, path, why));
    if path.as_os_str() == "-" {
        return refuse(
            "\"-\" (stdout) is not an output file here; give a file path (tables and --json \
             already go to stdout)"
                .into(),
        );
    }
    if path.file_name().is_none() {
        return refuse("the path names no file".into());
    }
    let target = match fs::symlink_metadata(path) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => path.to_path_buf(),
        Err(e) => return Err(IoError::os(path, "checking", &e)),
        Ok(meta) if meta.file_type().is_symlink() => match fs::canonicalize(path) {
            Ok(t) => t,
            Err(_) => {
                let to = fs::read_link(path).unwrap_or_default();
                return refuse(format!(
                    "is a symbolic link to {}, which does not exist; refusing to write through it",
                    to.display()
                ));
            }
        },
        Ok(_) => path.to_path_buf(),
    };
    match fs::metadata(&target) {
        Ok(meta) if meta.is_file() => {}
        Ok(meta) => {
            return refuse(format!(
                "is {}, not a regular file; outputs are only written to regular files",
                describe(&meta.file_type())
            ));
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
        Err(e) => return Err(IoError::os(path, "checking", &e)),
    }
    let dir = parent_dir(&target);
    match fs::metadata(&dir) {
        Ok(meta) if meta.is_dir() => Ok(target),
        Ok(_) => refuse(format!("{} is not a directory", dir.display())),
        Err(e) => Err(IoError::new(
            IoErrorKind::Io,
            path,
            format!(
                "writing failed: the directory {} cannot be used ({e})",
                dir.display()
            ),
        )),
    }
}

/// "a directory", "a FIFO", ... for an error message.
fn describe(t: &fs::FileType) -> &'static str {
    #[cfg(unix)]
    {
        use std::os::unix::fs::FileTypeExt;
        if t.is_fifo() {
            return "a FIFO (named pipe)";
        }
        if t.is_char_device() {
            return "a character device";
        }
        if t.is_block_device() {
            return "a block device";
        }
        if t.is_socket() {
            return "a socket";
        }
    }
    if t.is_dir() {
        "a directory"
    } else {
        "not a regular file"
    }
}

fn parent_dir(path: &Path) -> PathBuf {
    match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    }
}

/// Writes `bytes` to `path` atomically: into a temporary file in the same directory, flushed to
/// disk (fsync), then renamed over `path`. A reader sees the old file or the new one, never a
/// part; on failure the temporary file is removed and `path` is untouched. `path` follows the
/// rules of [`check_output`].
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), IoError> {
    write_all_atomic(&[(path, bytes)])
}

/// Writes several files as one: every path is checked ([`check_output`], no two the same file)
/// and every temporary file written and flushed before the first rename, so that a bad path,
/// a missing directory or a full disk leaves every output untouched.
pub fn write_all_atomic(files: &[(&Path, &[u8])]) -> Result<(), IoError> {
    stage_all(files)?.commit()
}

/// Files written and flushed to disk under temporary names beside their targets, not yet in
/// place: [`StagedFiles::commit`] renames them over the targets; dropping them removes them.
/// Staging is the slow part of an atomic write (the fsync), so it can run beside other work
/// and the outputs still appear only once the work has succeeded.
#[must_use = "staged files are removed unless committed"]
#[derive(Debug)]
pub struct StagedFiles {
    /// (as the caller named it, for errors; the checked target; its temporary file)
    files: Vec<(PathBuf, PathBuf, PathBuf)>,
}

/// The first half of [`write_all_atomic`]: the checks, and every temporary file written and
/// flushed.
pub fn stage_all(files: &[(&Path, &[u8])]) -> Result<StagedFiles, IoError> {
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    let mut targets: Vec<PathBuf> = Vec::with_capacity(files.len());
    for (k, (path, _)) in files.iter().enumerate() {
        let target = check_output(path)?;
        if targets.iter().any(|t| same_file(t, &target)) {
            return Err(IoError::new(
                IoErrorKind::Invalid,
                path,
                format!("is given as two outputs ({})", files[k].0.display()),
            ));
        }
        targets.push(target);
    }
    // On an error, dropping `staged` removes the temporary files made so far.
    let mut staged = StagedFiles {
        files: Vec::with_capacity(files.len()),
    };
    for ((path, bytes), target) in files.iter().zip(targets) {
        let dir = parent_dir(&target);
        let name = target.file_name().expect("checked: names a file");
        let tmp = dir.join(format!(
            ".{}.tmp-{}-{}",
            name.to_string_lossy(),
            std::process::id(),
            COUNTER.fetch_add(1, Ordering::Relaxed)
        ));
        let mut f = File::create_new(&tmp).map_err(|e| IoError::os(path, "writing", &e))?;
        staged.files.push((path.to_path_buf(), target, tmp));
        f.write_all(bytes)
            .and_then(|()| f.sync_all())
            .map_err(|e| IoError::os(path, "writing", &e))?;
    }
    Ok(staged)
}

impl StagedFiles {
    /// Renames every staged file over its target, in order.
    pub fn commit(mut self) -> Result<(), IoError> {
        let files = std::mem::take(&mut self.files);
        for (k, (path, target, tmp)) in files.iter().enumerate() {
            if let Err(e) = fs::rename(tmp, target) {
                // The rest are removed with `self`.
                self.files = files[k..].to_vec();
                return Err(IoError::os(path, "writing", &e));
            }
            // Make the rename itself durable. Some systems cannot open a directory; the data is
            // already safe on disk, so that is not an error.
            if let Ok(d) = File::open(parent_dir(target)) {
                let _ = d.sync_all();
            }
        }
        Ok(())
    }
}

impl Drop for StagedFiles {
    fn drop(&mut self) {
        for (_, _, tmp) in &self.files {
            let _ = fs::remove_file(tmp);
        }
    }
}

/// Refuses an output path that is one of the inputs (compared after resolving `.`/`..` and
/// symbolic links), so that a command cannot overwrite the data it reads.
pub fn ensure_not_input<P: AsRef<Path>>(out: &Path, inputs: &[P]) -> Result<(), IoError> {
    let Some(out_real) = canonical_maybe_new(out) else {
        return Ok(());
    };
    for input in inputs {
        let input = input.as_ref();
        if let Ok(input_real) = input.canonicalize()
            && input_real == out_real
        {
            return Err(IoError::new(
                IoErrorKind::WouldOverwriteInput,
                out,
                format!(
                    "refusing to overwrite input file {}; choose another output path",
                    input.display()
                ),
            ));
        }
    }
    Ok(())
}

/// The canonical form of a path that may not exist yet: its directory's canonical form joined
/// with its file name. `None` if even the directory cannot be resolved (then it is no input).
/// Whether two paths name the same file (canonical paths; for files that do not exist yet, their
/// canonical directory and name). Paths that cannot be resolved compare as written.
pub fn same_file(a: &Path, b: &Path) -> bool {
    match (canonical_maybe_new(a), canonical_maybe_new(b)) {
        (Some(x), Some(y)) => x == y,
        _ => a == b,
    }
}

fn canonical_maybe_new(path: &Path) -> Option<PathBuf> {
    if let Ok(p) = path.canonicalize() {
        return Some(p);
    }
    let name = path.file_name()?;
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    Some(dir.canonicalize().ok()?.join(name))
}
