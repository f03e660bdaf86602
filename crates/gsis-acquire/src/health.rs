//! What a node reports about itself: SoC temperature from the Linux thermal sysfs
//! (`/sys/class/thermal/thermal_zone*/temp`, millidegrees Celsius) and free disk (statvfs).

use std::path::Path;

/// Temperature of the first thermal zone under `root` (normally `/sys/class/thermal`), °C;
/// a zone of type `cpu-thermal` (the Raspberry Pi's SoC) is preferred. `None` without one.
pub fn temperature_c(root: &Path) -> Option<f64> {
    let mut zones: Vec<_> = std::fs::read_dir(root)
        .ok()?
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.file_name().is_some_and(|n| n.to_string_lossy().starts_with("thermal_zone")))
        .collect();
    zones.sort();
    let read = |p: &Path| -> Option<f64> {
        let milli: f64 = std::fs::read_to_string(p.join("temp")).ok()?.trim().parse().ok()?;
        Some(milli / 1000.0)
    };
    let is_cpu = |p: &Path| std::fs::read_to_string(p.join("type")).is_ok_and(|t| t.trim() == "cpu-thermal");
    zones.iter().find(|p| is_cpu(p)).and_then(|p| read(p)).or_else(|| zones.iter().find_map(|p| read(p)))
}

/// Free space available to this user on the file system holding `path`, bytes.
#[cfg(unix)]
pub fn free_disk_bytes(path: &Path) -> Option<u64> {
    use std::os::unix::ffi::OsStrExt;
    let c = std::ffi::CString::new(path.as_os_str().as_bytes()).ok()?;
    let mut st: libc::statvfs = unsafe { std::mem::zeroed() };
    // SAFETY: `c` is a valid NUL-terminated path and `st` a properly sized, writable statvfs.
    let rc = unsafe { libc::statvfs(c.as_ptr(), &mut st) };
    (rc == 0).then(|| st.f_bavail as u64 * st.f_frsize as u64)
}

/// Free space (unknown off Unix).
#[cfg(not(unix))]
pub fn free_disk_bytes(_path: &Path) -> Option<u64> {
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn thermal_zone_parsed_and_cpu_preferred() {
        let d = tempfile::tempdir().unwrap();
        assert_eq!(temperature_c(d.path()), None);
        for (z, ty, t) in [("thermal_zone0", "gpu", "40000"), ("thermal_zone1", "cpu-thermal", "51234")] {
            std::fs::create_dir_all(d.path().join(z)).unwrap();
            std::fs::write(d.path().join(z).join("type"), ty).unwrap();
            std::fs::write(d.path().join(z).join("temp"), format!("{t}\n")).unwrap();
        }
        assert_eq!(temperature_c(d.path()), Some(51.234));
        assert!(temperature_c(Path::new("/nonexistent/thermal")).is_none());
        assert!(free_disk_bytes(d.path()).is_some_and(|b| b > 0));
    }
}
