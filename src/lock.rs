//! Exclusive locks on outputs that several processes may reach at once: two `cfra train -o DIR` into one
//! folder, or two jobs of one reproduction (`--jobs`, Slurm) at one stage of a shared folder.
//!
//! A lock is a file, created atomically and holding who holds it: host, pid, the process's start (so a
//! reused pid is not mistaken for the holder), when it was taken and when last renewed, and a lease.
//! It is written whole to a temporary file and hard-linked into place, which fails when the lock
//! exists, on local disks and on NFS alike, so a reader never sees half a lock. While held, a thread
//! renews it every quarter of the lease. A lock is stale, and taken over, when its holder is gone: on
//! the same host, when no process of that pid and start exists; from another host (whose processes we
//! cannot see), when its lease has run out without a renewal. The take-over renames the stale file
//! away (one process wins the rename) and checks that what it moved is what it judged stale, putting it
//! back otherwise.
//!
//! Not covered: clocks that disagree between hosts by more than the lease, and a holder frozen for
//! longer than its lease (its lock can then be taken over; it notices at its next renewal, stops
//! renewing and reports [`Lock::lost`]).

use crate::clock::{unix_now, utc_of_unix};
use crate::{Error, Result};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// The lease of a lock another host holds, in seconds (`CFRA_LOCK_LEASE_S` sets another; the holder
/// renews every quarter of it).
pub const LEASE_S: u64 = 300;

/// Who holds a lock (the lock file's content).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Holder {
    /// What is locked, for messages (`stage train-cornell-image-wise`, `training`).
    pub what: String,
    pub host: String,
    pub pid: u32,
    /// The holder's start on its host (Linux: clock ticks since boot), to tell a reused pid.
    pub process_start: Option<u64>,
    /// When the lock was taken and last renewed (seconds since the epoch).
    pub taken: u64,
    pub renewed: u64,
    pub lease_s: u64,
    /// Unique to this taking.
    pub token: String,
}

impl std::fmt::Display for Holder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} by pid {} on {} since {}",
            self.what,
            self.pid,
            self.host,
            utc_of_unix(self.taken)
        )
    }
}

impl Holder {
    fn new(what: &str) -> Holder {
        let now = unix_now();
        let pid = std::process::id();
        let nanos = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.subsec_nanos());
        Holder {
            what: what.to_string(),
            host: host_name(),
            pid,
            process_start: process_start(pid),
            taken: now,
            renewed: now,
            lease_s: lease_s(),
            token: format!("{pid:x}-{now:x}-{nanos:x}"),
        }
    }

    /// Whether the holder is gone: a dead process on this host, or a lease run out elsewhere.
    pub fn is_stale(&self) -> bool {
        if self.host == host_name() {
            match (process_start(self.pid), self.process_start) {
                (None, _) => true,
                (Some(now), Some(then)) => now != then,
                (Some(_), None) => false,
            }
        } else {
            unix_now() > self.renewed.saturating_add(self.lease_s)
        }
    }
}

fn lease_s() -> u64 {
    std::env::var("CFRA_LOCK_LEASE_S")
        .ok()
        .and_then(|v| v.parse().ok())
        .filter(|&s| s > 0)
        .unwrap_or(LEASE_S)
}

/// This machine's name.
pub fn host_name() -> String {
    let mut buf = [0u8; 256];
    // SAFETY: the buffer is valid for its length; gethostname writes at most that many bytes.
    let rc = unsafe { libc::gethostname(buf.as_mut_ptr().cast(), buf.len()) };
    if rc != 0 {
        return "unknown-host".into();
    }
    let end = buf.iter().position(|&b| b == 0).unwrap_or(buf.len());
    String::from_utf8_lossy(&buf[..end]).into_owned()
}

/// When process `pid` started (Linux: field 22 of /proc/PID/stat), or none when there is no such
/// process. Elsewhere a process that exists has no known start (`Some(0)`).
fn process_start(pid: u32) -> Option<u64> {
    if cfg!(target_os = "linux") {
        let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
        // The command name (field 2) is in parentheses and may hold spaces: count after its end.
        let rest = &stat[stat.rfind(')')? + 1..];
        rest.split_whitespace().nth(19)?.parse().ok()
    } else {
        // SAFETY: signal 0 only asks whether the process exists.
        let alive = unsafe { libc::kill(pid as libc::pid_t, 0) } == 0
            || std::io::Error::last_os_error().raw_os_error() == Some(libc::EPERM);
        alive.then_some(0)
    }
}

/// A lock this process holds; dropping it removes the file (when it is still this process's).
pub struct Lock {
    path: PathBuf,
    holder: Holder,
    stop: Arc<AtomicBool>,
    lost: Arc<AtomicBool>,
    renewer: Option<std::thread::JoinHandle<()>>,
}

impl Lock {
    /// Takes the lock at `path` when it is free or stale; otherwise returns who holds it.
    pub fn try_take(path: &Path, what: &str) -> Result<std::result::Result<Lock, Holder>> {
        if let Some(dir) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
        }
        for _ in 0..8 {
            let holder = Holder::new(what);
            let tmp = beside(path, &format!("{}.tmp", holder.token));
            let text = serde_json::to_string(&holder).expect("a holder serialises");
            match crate::files::link_new(&tmp, path, text.as_bytes()) {
                Ok(true) => {
                    remove_leftovers(path);
                    return Ok(Ok(Lock::held(path, holder)));
                }
                Ok(false) => {}
                // Our temporary file went: the holder cleared it as a killed process's leftover.
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => continue,
                Err(e) => return Err(Error::io(path, e)),
            }
            let Some(current) = read_holder(path)? else {
                continue; // released between our link and our read
            };
            if !current.is_stale() {
                return Ok(Err(current));
            }
            take_over(path, &current)?;
        }
        Err(Error::Invalid(format!(
            "{}: the lock keeps changing hands; try again",
            path.display()
        )))
    }

    /// Takes the lock, or fails naming its holder.
    pub fn take(path: &Path, what: &str) -> Result<Lock> {
        match Lock::try_take(path, what)? {
            Ok(lock) => Ok(lock),
            Err(holder) => Err(Error::Invalid(format!(
                "{} is held: {holder}; wait for it to finish, or remove the lock file if that \
                 process is gone",
                path.display()
            ))),
        }
    }

    /// Takes the lock, waiting (polling every `poll`) while another live process holds it; `waiting` is
    /// told the holder once each time a new one is seen. Ctrl-C stops the wait.
    pub fn wait_for(
        path: &Path,
        what: &str,
        poll: Duration,
        waiting: &dyn Fn(&Holder),
    ) -> Result<Lock> {
        let mut seen: Option<String> = None;
        loop {
            match Lock::try_take(path, what)? {
                Ok(lock) => return Ok(lock),
                Err(holder) => {
                    if seen.as_deref() != Some(holder.token.as_str()) {
                        waiting(&holder);
                        seen = Some(holder.token.clone());
                    }
                }
            }
            if crate::interrupt::requested() {
                return Err(Error::Interrupted(format!("while waiting for {what}")));
            }
            std::thread::sleep(poll);
        }
    }

    fn held(path: &Path, holder: Holder) -> Lock {
        let (stop, lost) = (
            Arc::new(AtomicBool::new(false)),
            Arc::new(AtomicBool::new(false)),
        );
        let renewer = {
            let (path, mut mine) = (path.to_path_buf(), holder.clone());
            let (stop, lost) = (stop.clone(), lost.clone());
            let every = Duration::from_secs((holder.lease_s / 4).max(1));
            std::thread::spawn(move || {
                let mut since = std::time::Instant::now();
                while !stop.load(Ordering::Relaxed) {
                    // Woken early by the drop (unpark); a spurious wake-up only checks again.
                    std::thread::park_timeout(every.saturating_sub(since.elapsed()));
                    if stop.load(Ordering::Relaxed) || since.elapsed() < every {
                        continue;
                    }
                    since = std::time::Instant::now();
                    let ours = matches!(read_holder(&path), Ok(Some(h)) if h.token == mine.token);
                    if !ours {
                        lost.store(true, Ordering::Relaxed);
                        return;
                    }
                    mine.renewed = unix_now();
                    let text = serde_json::to_string(&mine).expect("a holder serialises");
                    let _ = crate::files::write_atomic(&path, text.as_bytes());
                }
            })
        };
        Lock {
            path: path.to_path_buf(),
            holder,
            stop,
            lost,
            renewer: Some(renewer),
        }
    }

    /// Whether another process took this lock over (this one was presumed gone).
    pub fn lost(&self) -> bool {
        self.lost.load(Ordering::Relaxed)
    }

    pub fn holder(&self) -> &Holder {
        &self.holder
    }
}

impl Drop for Lock {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.renewer.take() {
            t.thread().unpark();
            let _ = t.join();
        }
        if matches!(read_holder(&self.path), Ok(Some(h)) if h.token == self.holder.token) {
            let _ = std::fs::remove_file(&self.path);
        }
    }
}

/// The holder a lock file names, or none when there is no lock file.
pub fn read_holder(path: &Path) -> Result<Option<Holder>> {
    match std::fs::read(path) {
        Ok(bytes) => serde_json::from_slice(&bytes).map(Some).map_err(|e| {
            Error::format(
                path,
                format!(
                    "not a cfra lock ({e}); remove it if no cfra process is working on this output"
                ),
            )
        }),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(e) => Err(Error::io(path, e)),
    }
}

/// The file `<lock file's name>.<suffix>` beside the lock: its temporary and set-aside copies.
fn beside(path: &Path, suffix: &str) -> PathBuf {
    let name = path.file_name().unwrap_or_default().to_string_lossy();
    path.with_file_name(format!("{name}.{suffix}"))
}

/// Removes the temporary and set-aside copies of a lock that killed processes left beside it (the
/// caller holds the lock, so no live process is between writing and linking one, or it retries).
fn remove_leftovers(path: &Path) {
    let (Some(dir), Some(name)) = (path.parent(), path.file_name()) else {
        return;
    };
    // `<name>.<token>.tmp`, `<name>.stale.<token>`, and a renewal's `.<name>.<pid>.tmp`.
    let name = name.to_string_lossy();
    let prefixes = [format!("{name}."), format!(".{name}.")];
    let dir = if dir.as_os_str().is_empty() {
        Path::new(".")
    } else {
        dir
    };
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for entry in entries.flatten() {
        let entry_name = entry.file_name().to_string_lossy().into_owned();
        if prefixes.iter().any(|p| entry_name.starts_with(p.as_str())) {
            let _ = std::fs::remove_file(entry.path());
        }
    }
}

/// Moves the stale lock `judged` out of the way; when the file moved is no longer it (someone took the
/// lock over in between), puts that one back.
fn take_over(path: &Path, judged: &Holder) -> Result<()> {
    let aside = beside(path, &format!("stale.{}", Holder::new("").token));
    match std::fs::rename(path, &aside) {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
        Err(e) => return Err(Error::io(path, e)),
    }
    let moved = read_holder(&aside).ok().flatten();
    if moved.as_ref() != Some(judged) {
        // A live lock: restore it unless yet another process has taken the place.
        let _ = std::fs::hard_link(&aside, path);
    }
    let _ = std::fs::remove_file(&aside);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_second_taker_is_refused_and_a_dead_holder_is_taken_over() {
        let dir = std::env::temp_dir().join(format!("cfra-lock-{}", std::process::id()));
        let path = dir.join("stage.lock");
        let first = Lock::take(&path, "stage a").unwrap();
        let refused = Lock::try_take(&path, "stage a").unwrap().err().unwrap();
        assert_eq!(refused.pid, std::process::id());
        let message = Lock::take(&path, "stage a").err().unwrap().to_string();
        assert!(message.contains("is held: stage a by pid"), "{message}");
        drop(first);
        assert!(!path.exists(), "the lock file goes with the lock");
        // A lock left by a process that is gone (an impossible start time for a live pid).
        let mut dead = Holder::new("stage a");
        dead.process_start = Some(u64::MAX);
        std::fs::write(&path, serde_json::to_string(&dead).unwrap()).unwrap();
        assert!(dead.is_stale());
        let taken = Lock::take(&path, "stage a").unwrap();
        assert_ne!(read_holder(&path).unwrap().unwrap().token, dead.token);
        drop(taken);
        // A killed taker's temporary file beside the lock goes with the next taking.
        let leftover = beside(&path, "1234-5678-9abc.tmp");
        std::fs::write(&leftover, "{}").unwrap();
        drop(Lock::take(&path, "stage a").unwrap());
        assert!(!leftover.exists());
        // Another host's lock within its lease is held; past it, stale.
        let mut other = Holder::new("stage a");
        other.host = "elsewhere".into();
        assert!(!other.is_stale());
        other.renewed = unix_now() - other.lease_s - 1;
        assert!(other.is_stale());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
