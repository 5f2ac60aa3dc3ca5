//! SIGINT and SIGTERM leave nothing behind: every temporary output of this process (a file or a
//! folder being built beside its destination, see [`super::atomic`]) is registered here, and on
//! either signal a watcher thread removes them all and exits 130 (SIGINT) or 143 (SIGTERM).
//!
//! The signal handler only writes the signal's number to a pipe (async-signal-safe); the watcher
//! thread reads it, takes the registry's lock (so a commit that is renaming finished files
//! completes first, and no new temporary can be created), removes every registered path and exits
//! while still holding the lock.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicI32, Ordering};
use std::sync::{Mutex, MutexGuard, Once};

/// A registered temporary: a file, or a folder removed with everything in it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Temporary {
    File(PathBuf),
    Folder(PathBuf),
}

impl Temporary {
    fn path(&self) -> &Path {
        match self {
            Temporary::File(p) | Temporary::Folder(p) => p,
        }
    }

    fn remove(&self) {
        let _ = match self {
            Temporary::File(p) => std::fs::remove_file(p),
            Temporary::Folder(p) => std::fs::remove_dir_all(p),
        };
    }
}

static REGISTRY: Mutex<Vec<Temporary>> = Mutex::new(Vec::new());
static INSTALL: Once = Once::new();
static PIPE_WRITE: AtomicI32 = AtomicI32::new(-1);

/// The registry's lock (a panic elsewhere while it was held does not stop the clean-up).
pub fn lock() -> MutexGuard<'static, Vec<Temporary>> {
    install();
    REGISTRY.lock().unwrap_or_else(|p| p.into_inner())
}

/// Adds `temporary` to the locked registry `held`. Files that no longer exist (a temporary dropped
/// on an error path, which `tempfile` removes) are pruned on the way, so the list stays short.
pub fn register_locked(held: &mut Vec<Temporary>, temporary: Temporary) {
    held.retain(|t| t.path().exists());
    held.push(temporary);
}

/// Removes `path` from the locked registry `held` (after its rename, or after removing it).
pub fn forget_locked(held: &mut Vec<Temporary>, path: &Path) {
    held.retain(|t| t.path() != path);
}

/// Removes `path` from the registry.
pub fn forget(path: &Path) {
    forget_locked(&mut lock(), path);
}

/// The paths now registered (for tests).
pub fn registered() -> Vec<Temporary> {
    lock().clone()
}

extern "C" fn on_signal(signal: libc::c_int) {
    let fd = PIPE_WRITE.load(Ordering::Relaxed);
    if fd >= 0 {
        let byte = signal as u8;
        // SAFETY: write(2) is async-signal-safe; the byte lives on this stack frame.
        unsafe { libc::write(fd, (&byte as *const u8).cast(), 1) };
    }
}

/// Installs the SIGINT and SIGTERM handlers and their watcher thread, once per process. Called by
/// every registration and by `log::run_tool`, so every tool has it before its first output.
pub fn install() {
    INSTALL.call_once(|| {
        let mut fds = [0 as libc::c_int; 2];
        // SAFETY: `fds` is a valid array of two ints.
        if unsafe { libc::pipe(fds.as_mut_ptr()) } != 0 {
            return;
        }
        let (read_fd, write_fd) = (fds[0], fds[1]);
        // SAFETY: fcntl on descriptors we just created.
        unsafe {
            libc::fcntl(read_fd, libc::F_SETFD, libc::FD_CLOEXEC);
            libc::fcntl(write_fd, libc::F_SETFD, libc::FD_CLOEXEC);
            libc::fcntl(write_fd, libc::F_SETFL, libc::O_NONBLOCK);
        }
        PIPE_WRITE.store(write_fd, Ordering::Relaxed);
        let spawned = std::thread::Builder::new().name("printvol-interrupt".into()).spawn(move || watch(read_fd));
        if spawned.is_err() {
            return;
        }
        for signal in [libc::SIGINT, libc::SIGTERM] {
            // SAFETY: a zeroed sigaction with a handler that only calls write(2).
            unsafe {
                let mut action: libc::sigaction = std::mem::zeroed();
                action.sa_sigaction = on_signal as extern "C" fn(libc::c_int) as libc::sighandler_t;
                action.sa_flags = libc::SA_RESTART;
                libc::sigemptyset(&mut action.sa_mask);
                libc::sigaction(signal, &action, std::ptr::null_mut());
            }
        }
    });
}

fn watch(read_fd: libc::c_int) {
    let mut byte = 0u8;
    loop {
        // SAFETY: reading one byte into a local.
        let n = unsafe { libc::read(read_fd, (&mut byte as *mut u8).cast(), 1) };
        if n == 1 {
            break;
        }
        if n < 0 && std::io::Error::last_os_error().kind() == std::io::ErrorKind::Interrupted {
            continue;
        }
        return;
    }
    let code = 128 + byte as i32;
    let held = REGISTRY.lock().unwrap_or_else(|p| p.into_inner());
    for temporary in held.iter().rev() {
        temporary.remove();
    }
    let name = if byte as i32 == libc::SIGINT { "SIGINT" } else { "SIGTERM" };
    let removed = held.len();
    let _ = std::io::Write::write_all(
        &mut std::io::stderr(),
        format!("error: interrupted by {name}; removed {removed} temporary output(s)\n").as_bytes(),
    );
    // Exit with the lock held: no other thread can create or rename a temporary from here on.
    // SAFETY: _exit ends the process at once, without running other threads' code.
    unsafe { libc::_exit(code) };
}
