//! What fires a node's exposure: the scheduled instant on the node's clock (the coordinator's
//! instant corrected by the node's measured offset), or a rising edge on a GPIO line read
//! through the Linux sysfs GPIO interface (`/sys/class/gpio/gpio<PIN>/value`).

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use crate::error::{Error, Result};

use crate::clock::now_unix_ns;

/// The trigger of a node.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Trigger {
    /// Fire at the scheduled instant.
    Schedule,
    /// Fire on the first rising edge of this GPIO line after the scheduled instant minus the
    /// lead, polling `<root>/gpio<pin>/value` (root normally `/sys/class/gpio`).
    Gpio {
        /// Line number (BCM numbering on a Raspberry Pi).
        pin: u32,
        /// The sysfs GPIO folder.
        root: PathBuf,
    },
}

impl Trigger {
    /// Parses `schedule` or `gpio:PIN`; a GPIO line must be present (exported) under `root`.
    pub fn parse(text: &str, gpio_root: &Path) -> Result<Trigger> {
        if text == "schedule" {
            return Ok(Trigger::Schedule);
        }
        let pin = text
            .strip_prefix("gpio:")
            .and_then(|p| p.parse::<u32>().ok())
            .ok_or_else(|| Error::param("trigger", format!("`{text}`: expected `schedule` or `gpio:PIN`")))?;
        let value = gpio_root.join(format!("gpio{pin}")).join("value");
        if !value.is_file() {
            return Err(Error::param(
                "trigger",
                format!(
                    "{} is not present: export the line first (echo {pin} > {}/export, direction in), \
                     or this kernel has no sysfs GPIO",
                    value.display(),
                    gpio_root.display()
                ),
            ));
        }
        Ok(Trigger::Gpio { pin, root: gpio_root.to_path_buf() })
    }

    /// Name as reported in the metadata.
    pub fn label(&self) -> String {
        match self {
            Trigger::Schedule => "schedule".into(),
            Trigger::Gpio { pin, .. } => format!("gpio:{pin}"),
        }
    }

    /// Blocks until the trigger fires for an exposure scheduled at `at_ns` (node clock, with
    /// `skew_ns` added to the system clock); returns the instant it fired, node clock.
    pub fn wait(&self, at_ns: i64, skew_ns: i64, timeout: Duration) -> Result<i64> {
        let now = || now_unix_ns().saturating_add(skew_ns);
        match self {
            Trigger::Schedule => {
                // The kernel's nanosleep wakes within tens of µs; sleep in steps so a clock
                // step during a long wait is followed.
                loop {
                    let left = at_ns.saturating_sub(now());
                    if left <= 0 {
                        return Ok(now());
                    }
                    std::thread::sleep(Duration::from_nanos(left.min(200_000_000) as u64));
                }
            }
            Trigger::Gpio { pin, root } => {
                let path = root.join(format!("gpio{pin}")).join("value");
                let read = || -> Result<bool> {
                    let s = std::fs::read_to_string(&path).map_err(|e| Error::io(&path, e))?;
                    Ok(s.trim() == "1")
                };
                let start = Instant::now();
                let mut last = read()?;
                loop {
                    let v = read()?;
                    if v && !last {
                        return Ok(now());
                    }
                    last = v;
                    if start.elapsed() > timeout {
                        return Err(Error::failed(
                            "trigger",
                            format!("no rising edge on GPIO {pin} within {:.1} s", timeout.as_secs_f64()),
                        ));
                    }
                    std::thread::sleep(Duration::from_micros(50));
                }
            }
        }
    }
}

/// While alive, the calling thread (the one that waits for each trigger instant) runs under
/// the real-time FIFO policy: the scheduler then wakes it ahead of any normal thread, so the
/// readout, storage and transfers of the node and of other programs cannot delay a trigger.
/// Such a thread only sleeps between instants, so it cannot starve the machine. Dropping it
/// gives the thread back the policy it had.
pub struct RealtimeGuard {
    #[cfg(target_os = "linux")]
    previous: (libc::c_int, libc::sched_param),
}

impl RealtimeGuard {
    /// Enters the FIFO policy; refused (the OS error) without root, `CAP_SYS_NICE` or an
    /// `RLIMIT_RTPRIO` grant, and on systems other than Linux.
    pub fn enter() -> std::io::Result<RealtimeGuard> {
        #[cfg(target_os = "linux")]
        // SAFETY: the pthread scheduling calls read and write only the plain structs passed
        // by pointer, for the calling thread.
        unsafe {
            let me = libc::pthread_self();
            let mut policy = 0;
            let mut old: libc::sched_param = std::mem::zeroed();
            let rc = libc::pthread_getschedparam(me, &mut policy, &mut old);
            if rc != 0 {
                return Err(std::io::Error::from_raw_os_error(rc));
            }
            let mut fifo: libc::sched_param = std::mem::zeroed();
            fifo.sched_priority = 10;
            let rc = libc::pthread_setschedparam(me, libc::SCHED_FIFO, &fifo);
            if rc != 0 {
                return Err(std::io::Error::from_raw_os_error(rc));
            }
            Ok(RealtimeGuard { previous: (policy, old) })
        }
        #[cfg(not(target_os = "linux"))]
        Err(std::io::Error::new(std::io::ErrorKind::Unsupported, "real-time policy on Linux only"))
    }
}

impl Drop for RealtimeGuard {
    fn drop(&mut self) {
        #[cfg(target_os = "linux")]
        // SAFETY: as in `enter`.
        unsafe {
            libc::pthread_setschedparam(libc::pthread_self(), self.previous.0, &self.previous.1);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn schedule_fires_on_time() {
        let at = now_unix_ns() + 20_000_000;
        let fired = Trigger::Schedule.wait(at, 0, Duration::from_secs(1)).unwrap();
        assert!(fired >= at && fired - at < 50_000_000, "late by {} ns", fired - at);
        // With a node clock 1 s ahead, the same system instant is 1 s later on the node.
        let at = now_unix_ns() + 1_000_000_000 + 10_000_000;
        let fired = Trigger::Schedule.wait(at, 1_000_000_000, Duration::from_secs(1)).unwrap();
        assert!(fired >= at && fired - at < 50_000_000);
    }

    #[test]
    fn gpio_edge_on_a_fake_sysfs_line() {
        let d = tempfile::tempdir().unwrap();
        assert!(Trigger::parse("gpio:17", d.path()).unwrap_err().to_string().contains("export"));
        assert!(Trigger::parse("gpio:x", d.path()).is_err() && Trigger::parse("now", d.path()).is_err());
        let line = d.path().join("gpio17");
        std::fs::create_dir_all(&line).unwrap();
        std::fs::write(line.join("value"), "1\n").unwrap();
        let t = Trigger::parse("gpio:17", d.path()).unwrap();
        assert_eq!(t.label(), "gpio:17");
        // A line already high is not an edge: the edge is the 0 → 1 written later.
        let v = line.join("value");
        let writer = std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(20));
            std::fs::write(&v, "0\n").unwrap();
            std::thread::sleep(Duration::from_millis(30));
            let t = now_unix_ns();
            std::fs::write(&v, "1\n").unwrap();
            t
        });
        let fired = t.wait(0, 0, Duration::from_secs(2)).unwrap();
        let edge = writer.join().unwrap();
        assert!(fired >= edge && fired - edge < 20_000_000, "{} ns after the edge", fired - edge);
        assert!(t.wait(0, 0, Duration::from_millis(30)).unwrap_err().to_string().contains("no rising edge"));
    }
}
