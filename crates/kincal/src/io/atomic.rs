//! Writing output files safely: never a half-written file, never over an input.

use std::fs::{self, File};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use super::{IoError, IoErrorKind};

/// Writes `bytes` to `path` atomically: into a temporary file in the same directory, flushed to
/// disk (fsync), then renamed over `path`. A reader sees the old file or the new one, never a
/// part; on failure the temporary file is removed and `path` is untouched.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), IoError> {
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let Some(file_name) = path.file_name() else {
        return Err(IoError::new(
            IoErrorKind::Io,
            path,
            "writing failed: the path names no file",
        ));
    };
    let tmp = dir.join(format!(
        ".{}.tmp-{}-{}",
        file_name.to_string_lossy(),
        std::process::id(),
        COUNTER.fetch_add(1, Ordering::Relaxed)
    ));
    let result = (|| -> std::io::Result<()> {
        let mut f = File::create_new(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        drop(f);
        fs::rename(&tmp, path)?;
        // Make the rename itself durable. Some systems cannot open a directory; the data is
        // already safe on disk, so that is not an error.
        if let Ok(d) = File::open(&dir) {
            let _ = d.sync_all();
        }
        Ok(())
    })();
    result.map_err(|e| {
        let _ = fs::remove_file(&tmp);
        IoError::os(path, "writing", &e)
    })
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
