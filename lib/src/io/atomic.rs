//! Write to a temporary file in the destination's folder, then rename over the destination.
//!
//! Every temporary (a file beside its destination, or a folder being built beside its
//! destination) is registered with [`super::interrupt`], so SIGINT or SIGTERM removes it. Several
//! files that belong together go through a [`Transaction`] (all are written as temporaries and
//! renamed only once every one is complete); a folder output through an [`OutputFolder`].

use super::interrupt::{self, Temporary};
use crate::{Error, Result};
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

/// Runs `write` on a buffered temporary file beside `path` and renames it to `path` only if
/// `write` succeeded. On any error the temporary file is removed and `path` is untouched.
pub fn write_atomically<F>(path: &Path, write: F) -> Result<()>
where
    F: FnOnce(&mut BufWriter<&mut File>) -> std::io::Result<()>,
{
    let temp = write_temp(path, write)?;
    persist(temp, path)
}

/// `write` into a temporary beside `path`, flushed; not yet renamed.
fn write_temp<F>(path: &Path, write: F) -> Result<tempfile::NamedTempFile>
where
    F: FnOnce(&mut BufWriter<&mut File>) -> std::io::Result<()>,
{
    let mut temp = create_temp_beside(path)?;
    {
        let mut buffered = BufWriter::with_capacity(1 << 20, temp.as_file_mut());
        write(&mut buffered).map_err(|e| Error::io(path, e))?;
        std::io::Write::flush(&mut buffered).map_err(|e| Error::io(path, e))?;
    }
    Ok(temp)
}

fn folder_of(path: &Path) -> &Path {
    match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    }
}

fn hidden_prefix(path: &Path) -> String {
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    format!(".{name}.")
}

/// A temporary file beside `path` (same file system, so the final rename is atomic), registered
/// for removal on SIGINT/SIGTERM until [`persist`] renames it.
pub fn create_temp_beside(path: &Path) -> Result<tempfile::NamedTempFile> {
    let dir = folder_of(path);
    if !dir.is_dir() {
        return Err(Error::io(path, std::io::Error::new(std::io::ErrorKind::NotFound, "output folder does not exist")));
    }
    if path.is_dir() {
        return Err(Error::io(path, std::io::Error::new(std::io::ErrorKind::IsADirectory, "the output is a folder")));
    }
    let prefix = hidden_prefix(path);
    let mut builder = tempfile::Builder::new();
    builder.prefix(&prefix).suffix(".tmp");
    // Like `File::create` (0o666 less the umask), not tempfile's private 0o600.
    #[cfg(unix)]
    builder.permissions(<std::fs::Permissions as std::os::unix::fs::PermissionsExt>::from_mode(0o666));
    // Created under the registry's lock: a signal either finds it registered or stops the process
    // before it exists.
    let mut held = interrupt::lock();
    let temp = builder.tempfile_in(dir).map_err(|e| Error::io(path, e))?;
    interrupt::register_locked(&mut held, Temporary::File(temp.path().to_path_buf()));
    Ok(temp)
}

/// Syncs and renames a finished temporary file onto `path`.
pub fn persist(temp: tempfile::NamedTempFile, path: &Path) -> Result<()> {
    temp.as_file().sync_all().map_err(|e| Error::io(path, e))?;
    let mut held = interrupt::lock();
    persist_locked(&mut held, temp, path)
}

fn persist_locked(held: &mut Vec<Temporary>, temp: tempfile::NamedTempFile, path: &Path) -> Result<()> {
    let temp_path = temp.path().to_path_buf();
    let result = temp.persist(path).map(|_| ()).map_err(|e| Error::io(path, e.error));
    interrupt::forget_locked(held, &temp_path);
    result
}

/// Several files that belong together: each is written as a temporary beside its destination
/// ([`Self::write`]), and [`Self::commit`] renames them, in the order written, only once every one
/// is complete. Dropping it uncommitted (an error on the way) removes every temporary.
#[derive(Default)]
pub struct Transaction {
    staged: Vec<(tempfile::NamedTempFile, PathBuf)>,
}

impl Transaction {
    pub fn new() -> Self {
        Self::default()
    }

    /// Writes one file of the transaction (renamed at [`Self::commit`]).
    pub fn write<F>(&mut self, path: &Path, write: F) -> Result<()>
    where
        F: FnOnce(&mut BufWriter<&mut File>) -> std::io::Result<()>,
    {
        if self.staged.iter().any(|(_, p)| p == path) {
            return Err(Error::invalid(format!("{}: written twice in one transaction", path.display())));
        }
        let temp = write_temp(path, write)?;
        self.staged.push((temp, path.to_path_buf()));
        Ok(())
    }

    /// Syncs every temporary, checks every destination, then renames them all (the signal
    /// handler waits for the renames, so an interrupt leaves all of them or none).
    pub fn commit(self) -> Result<()> {
        for (temp, path) in &self.staged {
            temp.as_file().sync_all().map_err(|e| Error::io(path, e))?;
            if path.is_dir() {
                return Err(Error::io(
                    path,
                    std::io::Error::new(std::io::ErrorKind::IsADirectory, "the output is a folder"),
                ));
            }
        }
        let mut held = interrupt::lock();
        for (temp, path) in self.staged {
            persist_locked(&mut held, temp, &path)?;
        }
        Ok(())
    }
}

/// A folder output built under a temporary name beside its destination ([`Self::path`]) and
/// moved there by [`Self::commit`]: renamed as a whole if the destination does not exist, else
/// each entry renamed into it (other files already in the destination are kept). Dropping it
/// uncommitted removes the temporary folder and any parent folders it created.
pub struct OutputFolder {
    target: PathBuf,
    staging: Option<PathBuf>,
    created_parents: Vec<PathBuf>,
}

impl OutputFolder {
    pub fn create(target: &Path) -> Result<Self> {
        if target.exists() && !target.is_dir() {
            return Err(Error::io(
                target,
                std::io::Error::new(std::io::ErrorKind::AlreadyExists, "exists and is not a folder"),
            ));
        }
        let parent = folder_of(target).to_path_buf();
        let mut created_parents = Vec::new();
        let mut missing = parent.as_path();
        while !missing.as_os_str().is_empty() && !missing.exists() {
            created_parents.push(missing.to_path_buf());
            missing = folder_of(missing);
        }
        let mut folder = OutputFolder { target: target.to_path_buf(), staging: None, created_parents };
        std::fs::create_dir_all(&parent).map_err(|e| Error::io(target, e))?;
        let mut builder = tempfile::Builder::new();
        let prefix = hidden_prefix(target);
        builder.prefix(&prefix).suffix(".tmp");
        // Like `create_dir` (0o777 less the umask), not tempfile's private 0o700.
        #[cfg(unix)]
        builder.permissions(<std::fs::Permissions as std::os::unix::fs::PermissionsExt>::from_mode(0o777));
        let mut held = interrupt::lock();
        let staging = builder.tempdir_in(&parent).map_err(|e| Error::io(target, e))?.keep();
        interrupt::register_locked(&mut held, Temporary::Folder(staging.clone()));
        folder.staging = Some(staging);
        Ok(folder)
    }

    /// Where to write the folder's files until [`Self::commit`].
    pub fn path(&self) -> &Path {
        self.staging.as_deref().expect("an uncommitted output folder")
    }

    pub fn target(&self) -> &Path {
        &self.target
    }

    pub fn commit(mut self) -> Result<()> {
        let staging = self.staging.clone().expect("an uncommitted output folder");
        let target = self.target.clone();
        let mut held = interrupt::lock();
        if !target.exists() {
            std::fs::rename(&staging, &target).map_err(|e| Error::io(&target, e))?;
        } else {
            let mut entries = Vec::new();
            for entry in std::fs::read_dir(&staging).map_err(|e| Error::io(&staging, e))? {
                let entry = entry.map_err(|e| Error::io(&staging, e))?;
                let dest = target.join(entry.file_name());
                let is_dir = entry.path().is_dir();
                if dest.is_dir() != is_dir && dest.exists() {
                    return Err(Error::io(
                        &dest,
                        std::io::Error::new(std::io::ErrorKind::AlreadyExists, "is in the way"),
                    ));
                }
                entries.push((entry.path(), dest, is_dir));
            }
            for (from, dest, is_dir) in entries {
                if is_dir && dest.exists() {
                    std::fs::remove_dir_all(&dest).map_err(|e| Error::io(&dest, e))?;
                }
                std::fs::rename(&from, &dest).map_err(|e| Error::io(&dest, e))?;
            }
            let _ = std::fs::remove_dir_all(&staging);
        }
        interrupt::forget_locked(&mut held, &staging);
        self.staging = None;
        self.created_parents.clear();
        Ok(())
    }
}

impl Drop for OutputFolder {
    fn drop(&mut self) {
        if let Some(staging) = self.staging.take() {
            let mut held = interrupt::lock();
            let _ = std::fs::remove_dir_all(&staging);
            interrupt::forget_locked(&mut held, &staging);
            for parent in &self.created_parents {
                let _ = std::fs::remove_dir(parent);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn leftovers(dir: &Path) -> Vec<String> {
        let mut names: Vec<String> =
            std::fs::read_dir(dir).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
        names.sort();
        names
    }

    #[test]
    fn temporaries_are_registered_until_renamed() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("a.bin");
        let temp = create_temp_beside(&out).unwrap();
        let temp_path = temp.path().to_path_buf();
        assert!(interrupt::registered().contains(&Temporary::File(temp_path.clone())));
        persist(temp, &out).unwrap();
        assert!(!interrupt::registered().contains(&Temporary::File(temp_path)));
        assert_eq!(leftovers(dir.path()), ["a.bin"]);
    }

    #[test]
    fn a_transaction_renames_all_or_nothing() {
        let dir = tempfile::tempdir().unwrap();
        let (a, b) = (dir.path().join("a.txt"), dir.path().join("b.txt"));
        let mut tx = Transaction::new();
        tx.write(&a, |w| std::io::Write::write_all(w, b"a")).unwrap();
        assert!(!a.exists());
        tx.write(&b, |w| std::io::Write::write_all(w, b"b")).unwrap();
        tx.commit().unwrap();
        assert_eq!(leftovers(dir.path()), ["a.txt", "b.txt"]);

        // The last destination is a folder: nothing is renamed, every temporary is removed.
        let other = tempfile::tempdir().unwrap();
        let (c, d) = (other.path().join("c.txt"), other.path().join("d"));
        let mut tx = Transaction::new();
        tx.write(&c, |w| std::io::Write::write_all(w, b"c")).unwrap();
        std::fs::create_dir(&d).unwrap();
        assert!(tx.write(&d, |w| std::io::Write::write_all(w, b"d")).is_err());
        drop(tx);
        assert_eq!(leftovers(other.path()), ["d"]);
    }

    #[test]
    fn an_output_folder_appears_only_when_committed() {
        let dir = tempfile::tempdir().unwrap();
        let target = dir.path().join("deep").join("model");
        let folder = OutputFolder::create(&target).unwrap();
        std::fs::write(folder.path().join("x"), b"x").unwrap();
        assert!(!target.exists());
        drop(folder);
        assert_eq!(leftovers(dir.path()), Vec::<String>::new(), "the created parent is removed too");

        let folder = OutputFolder::create(&target).unwrap();
        std::fs::write(folder.path().join("x"), b"x").unwrap();
        folder.commit().unwrap();
        assert_eq!(leftovers(&target), ["x"]);

        // Into an existing folder: its other files stay, ours replace theirs.
        std::fs::write(target.join("other"), b"o").unwrap();
        let folder = OutputFolder::create(&target).unwrap();
        std::fs::write(folder.path().join("x"), b"y").unwrap();
        folder.commit().unwrap();
        assert_eq!(leftovers(&target), ["other", "x"]);
        assert_eq!(std::fs::read(target.join("x")).unwrap(), b"y");
        assert_eq!(leftovers(target.parent().unwrap()), ["model"]);
    }
}
