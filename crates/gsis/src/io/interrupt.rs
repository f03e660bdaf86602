//! SIGTERM and SIGINT (how services and users stop a run): the run's own staging folders are
//! removed and the process exits with 128 + the signal's number, so an interrupted run leaves
//! no `.OUT.partial-PID` behind. The handler only writes the signal's number to a pipe (the
//! one thing a handler may safely do); a thread reads it, removes the folders registered by
//! [`crate::io::StagedDir`] and exits. A commit holds the same lock as the cleanup, so a
//! folder is either renamed into place whole or removed, never half of each.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicI32, Ordering};
use std::sync::{Mutex, MutexGuard, Once};

/// A staging folder of this process and how to remove it.
struct Live {
    path: PathBuf,
    /// Whether it holds an earlier output being replaced (removed only as far as gsis's).
    replaced: bool,
}

static LIVE: Mutex<Vec<Live>> = Mutex::new(Vec::new());
static PIPE_WRITE: AtomicI32 = AtomicI32::new(-1);
static INSTALL: Once = Once::new();

fn lock() -> MutexGuard<'static, Vec<Live>> {
    LIVE.lock().unwrap_or_else(|p| p.into_inner())
}

/// Registers a staging folder for removal on a signal.
pub(crate) fn register(path: &Path) {
    lock().push(Live { path: path.to_path_buf(), replaced: false });
}

/// Forgets a staging folder (committed, or removed by its owner).
pub(crate) fn unregister(path: &Path) {
    lock().retain(|l| l.path != path);
}

/// Held by a commit while it renames: no signal cleanup runs meanwhile.
pub(crate) struct CommitGuard(MutexGuard<'static, Vec<Live>>);

impl CommitGuard {
    /// Forgets `path` (renamed into place).
    pub(crate) fn forget(&mut self, path: &Path) {
        self.0.retain(|l| l.path != path);
    }
    /// Registers `path` (an earlier output moved aside, removed as far as it is gsis's).
    pub(crate) fn register_replaced(&mut self, path: &Path) {
        self.0.push(Live { path: path.to_path_buf(), replaced: true });
    }
}

/// Takes the lock a commit holds while it renames.
pub(crate) fn commit_guard() -> CommitGuard {
    CommitGuard(lock())
}

extern "C" fn on_signal(sig: libc::c_int) {
    let fd = PIPE_WRITE.load(Ordering::Relaxed);
    if fd >= 0 {
        let b = sig as u8;
        // SAFETY: write(2) is async-signal-safe; the pipe stays open for the process's life.
        unsafe {
            libc::write(fd, (&b as *const u8).cast(), 1);
        }
    }
}

/// Installs the SIGTERM/SIGINT cleanup (once per process; later calls do nothing).
pub fn install_signal_cleanup() -> std::io::Result<()> {
    let mut result = Ok(());
    INSTALL.call_once(|| result = install());
    result
}

fn install() -> std::io::Result<()> {
    let mut fds = [0 as libc::c_int; 2];
    // SAFETY: pipe(2) fills the two descriptors.
    if unsafe { libc::pipe(fds.as_mut_ptr()) } != 0 {
        return Err(std::io::Error::last_os_error());
    }
    let (read_fd, write_fd) = (fds[0], fds[1]);
    PIPE_WRITE.store(write_fd, Ordering::Relaxed);
    std::thread::Builder::new().name("gsis-signals".into()).spawn(move || loop {
        let mut b = 0u8;
        // SAFETY: reads one byte into `b` from the pipe this thread owns.
        let n = unsafe { libc::read(read_fd, (&mut b as *mut u8).cast(), 1) };
        if n == 1 {
            cleanup_and_exit(libc::c_int::from(b));
        }
        if n == 0 || (n < 0 && std::io::Error::last_os_error().kind() != std::io::ErrorKind::Interrupted) {
            return;
        }
    })?;
    for sig in [libc::SIGTERM, libc::SIGINT] {
        // SAFETY: a zeroed sigaction with a handler that only writes to a pipe.
        unsafe {
            let mut sa: libc::sigaction = std::mem::zeroed();
            sa.sa_sigaction = on_signal as extern "C" fn(libc::c_int) as usize;
            sa.sa_flags = libc::SA_RESTART;
            libc::sigemptyset(&mut sa.sa_mask);
            if libc::sigaction(sig, &sa, std::ptr::null_mut()) != 0 {
                return Err(std::io::Error::last_os_error());
            }
        }
    }
    Ok(())
}

fn cleanup_and_exit(sig: libc::c_int) -> ! {
    // The lock is held until the exit: no commit can start after the cleanup.
    let g = lock();
    let name = if sig == libc::SIGINT { "SIGINT" } else { "SIGTERM" };
    let mut removed = Vec::new();
    for l in g.iter() {
        let ok = if l.replaced {
            super::owned::remove_owned(&l.path).is_ok()
        } else {
            super::owned::remove_staging_tree(&l.path).is_ok()
        };
        if ok {
            removed.push(l.path.display().to_string());
        }
    }
    if removed.is_empty() {
        eprintln!("gsis: stopped by {name}");
    } else {
        eprintln!("gsis: stopped by {name}; removed the unfinished {}", removed.join(", "));
    }
    std::process::exit(128 + sig)
}
