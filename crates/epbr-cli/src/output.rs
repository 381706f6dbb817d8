//! Outputs, all or nothing: every file a run will write is checked before any work (its
//! name, its folder, what is there already, collisions with other outputs and with the
//! inputs); files are written to staging names beside their targets and committed
//! together once all are written; a new file is created exclusively (two runs racing for
//! one name cannot both win); staging files are removed when the run fails or is stopped
//! by SIGINT, SIGTERM or SIGHUP.

use crate::usage::usage_bail;
use anyhow::{bail, Context, Result};
use std::path::{Component, Path, PathBuf};
use std::sync::Mutex;

/// Staging files that exist right now (removed by the signal handler).
static STAGING: Mutex<Vec<PathBuf>> = Mutex::new(Vec::new());
/// Folders created for outputs not committed yet (removed by the signal handler).
static STAGING_FOLDERS: Mutex<Vec<PathBuf>> = Mutex::new(Vec::new());

/// The longest file name the staging name leaves room for (255-byte names, less
/// `.` + `.epbr-<pid>.part` + the writer's own `.` + `.<pid>.tmp`).
const MAX_NAME_BYTES: usize = 255 - 2 * (1 + 6 + 10 + 5);

/// Remove staging files when the process is interrupted, then exit 130 (as a shell
/// reports a death by signal).
pub fn remove_staging_on_signals() {
    let _ = ctrlc::set_handler(|| {
        if let Ok(staging) = STAGING.lock() {
            for tmp in staging.iter() {
                let _ = std::fs::remove_file(tmp);
                let _ = std::fs::remove_file(writer_temp(tmp));
            }
        }
        if let Ok(folders) = STAGING_FOLDERS.lock() {
            for dir in folders.iter().rev() {
                let _ = std::fs::remove_dir(dir);
            }
        }
        std::process::exit(130);
    });
}

/// The temporary file `epbr_core::io::write_atomic` writes `path` through.
fn writer_temp(path: &Path) -> PathBuf {
    let name = path.file_name().map(|f| f.to_string_lossy().to_string()).unwrap_or_default();
    folder_of(path).join(format!(".{name}.{}.tmp", std::process::id()))
}

/// The folder a file goes in (`.` for a bare name).
pub fn folder_of(path: &Path) -> PathBuf {
    path.parent().filter(|p| !p.as_os_str().is_empty()).map_or_else(|| PathBuf::from("."), Path::to_path_buf)
}

/// `path` made absolute and cleaned of `.` and `..` without touching the file system (the
/// file need not exist), so that two spellings of one output compare equal.
pub fn normalized(path: &Path) -> PathBuf {
    let absolute =
        if path.is_absolute() { path.to_path_buf() } else { std::env::current_dir().unwrap_or_default().join(path) };
    let mut out = PathBuf::new();
    for c in absolute.components() {
        match c {
            Component::ParentDir => {
                out.pop();
            }
            Component::CurDir => {}
            other => out.push(other.as_os_str()),
        }
    }
    // Resolve the folder's links where it exists: `a/../b` and a linked folder name the
    // same files.
    match (out.parent().and_then(|p| p.canonicalize().ok()), out.file_name()) {
        (Some(dir), Some(name)) => dir.join(name),
        _ => out,
    }
}

/// The files a run reads: they are never outputs, `--force` or not.
pub fn input_files(inputs: &[PathBuf], camera: Option<&Path>) -> Vec<PathBuf> {
    let mut files = Vec::new();
    for input in inputs {
        if input.is_dir() {
            if let Ok(entries) = std::fs::read_dir(input) {
                files.extend(entries.filter_map(|e| e.ok()).map(|e| e.path()));
            }
        } else {
            files.push(input.clone());
            let dir = folder_of(input);
            for sibling in ["camera.json", "environment.exr", "environment.json", "environment_distance.exr"] {
                files.push(dir.join(sibling));
            }
        }
    }
    files.extend(camera.map(Path::to_path_buf));
    files.iter().map(|f| normalized(f)).collect()
}

/// Check every planned output before any work: a usable name, a distinct path, no input
/// among them, an existing folder we can write in, and nothing in the way unless `force`
/// (which replaces regular files only). `folders` are created by the run (layer folders):
/// their parent must exist.
pub fn check_all(outputs: &[PathBuf], folders: &[PathBuf], inputs: &[PathBuf], force: bool) -> Result<()> {
    let mut seen: Vec<(PathBuf, &Path)> = Vec::new();
    for path in outputs {
        let name = path.file_name().map(|n| n.len()).unwrap_or(0);
        if name == 0 {
            usage_bail!("{}: not a file name", path.display());
        }
        if name > MAX_NAME_BYTES {
            usage_bail!(
                "{}: the file name is {name} bytes; at most {MAX_NAME_BYTES} leave room for its staging name",
                path.display()
            );
        }
        let key = normalized(path);
        if let Some((_, other)) = seen.iter().find(|(k, _)| *k == key) {
            usage_bail!("{} and {} are the same output", other.display(), path.display());
        }
        if inputs.contains(&key) {
            usage_bail!("{}: is an input of this run; it is never overwritten", path.display());
        }
        seen.push((key, path));
    }
    for dir in folders {
        let parent = folder_of(dir);
        if !parent.is_dir() {
            bail!("{}: its folder {} does not exist", dir.display(), parent.display());
        }
        if dir.exists() && !dir.is_dir() {
            bail!("{}: exists and is not a folder", dir.display());
        }
    }
    let created: Vec<PathBuf> = folders.iter().map(|f| normalized(f)).collect();
    // Folders found writable (each is tried once, however many outputs go in it).
    let mut writable: Vec<PathBuf> = Vec::new();
    for path in outputs {
        let dir = folder_of(path);
        let dir_key = normalized(&dir);
        if created.contains(&dir_key) && !dir.exists() {
            continue;
        }
        if !dir.is_dir() {
            bail!("{}: output folder {} does not exist", path.display(), dir.display());
        }
        match std::fs::symlink_metadata(path) {
            Ok(meta) if !force => {
                let what = if meta.is_file() { "already exists (use --force to overwrite)" } else { "already exists" };
                bail!("{}: {what}", path.display());
            }
            Ok(meta) if !meta.file_type().is_file() => {
                bail!("{}: is not a regular file; --force replaces regular files only", path.display())
            }
            _ => {}
        }
        // Can we write there? Create (exclusively) and remove a staging file.
        if !writable.contains(&dir_key) {
            let probe = staging_name(path);
            std::fs::OpenOptions::new()
                .write(true)
                .create_new(true)
                .open(&probe)
                .with_context(|| format!("{}: cannot write in {}", path.display(), dir.display()))?;
            let _ = std::fs::remove_file(&probe);
            writable.push(dir_key);
        }
    }
    Ok(())
}

/// Where `path` is written before it is committed.
pub(crate) fn staging_name(path: &Path) -> PathBuf {
    let name = path.file_name().map(|f| f.to_string_lossy().to_string()).unwrap_or_default();
    folder_of(path).join(format!(".{name}.epbr-{}.part", std::process::id()))
}

/// The outputs of one item, staged and then committed together.
pub struct Transaction {
    force: bool,
    /// (staging file, target) of every staged output.
    staged: Vec<(PathBuf, PathBuf)>,
    /// Folders this transaction created (removed again if it fails).
    created: Vec<PathBuf>,
    committed: bool,
}

impl Transaction {
    /// A transaction that replaces existing files only with `force`.
    pub fn new(force: bool) -> Self {
        Self { force, staged: Vec::new(), created: Vec::new(), committed: false }
    }

    /// Create `dir` (a layers folder) if it does not exist; it is removed again if the
    /// transaction does not commit.
    pub fn folder(&mut self, dir: &Path) -> Result<()> {
        if !dir.is_dir() {
            std::fs::create_dir_all(dir).with_context(|| format!("{}: cannot create the folder", dir.display()))?;
            self.created.push(dir.to_path_buf());
            if let Ok(mut f) = STAGING_FOLDERS.lock() {
                f.push(dir.to_path_buf());
            }
        }
        Ok(())
    }

    /// Write `path` through `write` (which receives the staging path).
    pub fn write(&mut self, path: &Path, write: impl FnOnce(&Path) -> Result<()>) -> Result<()> {
        let tmp = staging_name(path);
        if let Ok(mut s) = STAGING.lock() {
            s.push(tmp.clone());
        }
        self.staged.push((tmp.clone(), path.to_path_buf()));
        write(&tmp)
    }

    /// Move every staged file into place. A new file is linked exclusively (it fails if
    /// another process created the name meanwhile); with `force` a regular file is
    /// replaced. If any step fails, what this transaction committed is removed again.
    pub fn commit(mut self) -> Result<()> {
        // A test seam: the signal tests stop the run while its outputs are staged.
        if let Some(ms) = std::env::var("EPBR_TEST_COMMIT_DELAY_MS").ok().and_then(|v| v.parse::<u64>().ok()) {
            std::thread::sleep(std::time::Duration::from_millis(ms));
        }
        let mut done: Vec<PathBuf> = Vec::new();
        let mut result = Ok(());
        for (tmp, path) in &self.staged {
            let step = if self.force && path.is_file() {
                std::fs::rename(tmp, path).with_context(|| format!("{}: cannot replace", path.display()))
            } else {
                match std::fs::hard_link(tmp, path) {
                    Ok(()) => {
                        let _ = std::fs::remove_file(tmp);
                        Ok(())
                    }
                    Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
                        Err(anyhow::anyhow!("{}: already exists (another run wrote it meanwhile)", path.display()))
                    }
                    Err(e) => Err(anyhow::Error::new(e).context(format!("{}: cannot create", path.display()))),
                }
            };
            match step {
                Ok(()) => done.push(path.clone()),
                Err(e) => {
                    result = Err(e);
                    break;
                }
            }
        }
        if result.is_err() {
            for path in &done {
                let _ = std::fs::remove_file(path);
            }
        } else {
            self.committed = true;
        }
        result
    }
}

impl Drop for Transaction {
    fn drop(&mut self) {
        for (tmp, _) in &self.staged {
            let _ = std::fs::remove_file(tmp);
            let _ = std::fs::remove_file(writer_temp(tmp));
        }
        if let Ok(mut s) = STAGING.lock() {
            s.retain(|t| !self.staged.iter().any(|(tmp, _)| tmp == t));
        }
        if !self.committed {
            for dir in self.created.iter().rev() {
                let _ = std::fs::remove_dir(dir);
            }
        }
        if let Ok(mut f) = STAGING_FOLDERS.lock() {
            f.retain(|d| !self.created.contains(d));
        }
    }
}
