//! ParaView collection (`.pvd`) of a stream's volumes: one time step per frame, so ParaView
//! opens `OUT/density.pvd` as a time series and plays the frames in order.

use std::path::Path;

use crate::volume::Result;

/// Name of the collection in a stream's output folder.
pub const PVD_FILE: &str = "density.pvd";

/// The `.pvd` XML of `frames` (`(time step, file relative to the .pvd)`).
pub(crate) fn pvd_xml(frames: &[(f64, String)]) -> String {
    let mut xml = String::from(
        "<?xml version=\"1.0\"?>\n<VTKFile type=\"Collection\" version=\"0.1\" byte_order=\"LittleEndian\">\n  <Collection>\n",
    );
    for (t, file) in frames {
        let file = file.replace('&', "&amp;").replace('"', "&quot;").replace('<', "&lt;");
        xml.push_str(&format!("    <DataSet timestep=\"{t}\" group=\"\" part=\"0\" file=\"{file}\"/>\n"));
    }
    xml.push_str("  </Collection>\n</VTKFile>\n");
    xml
}

/// Rewrites `out_dir/density.pvd` (atomically) over every frame folder of `out_dir` that holds
/// a `density.vti`, in name order (frames are named in capture order), time step = position;
/// hidden folders (frames still being staged) are left out.
pub(crate) fn write_stream_collection(out_dir: &Path) -> Result<()> {
    let entries = std::fs::read_dir(out_dir).map_err(|e| crate::Error::io(out_dir, e))?;
    let mut names: Vec<String> = entries
        .filter_map(|e| e.ok())
        .filter(|e| e.path().join("density.vti").is_file())
        .filter_map(|e| e.file_name().to_str().map(str::to_string))
        // A hidden folder is a frame being staged (`.<frame>.partial-<pid>`), not yet whole.
        .filter(|n| !n.starts_with('.'))
        .collect();
    names.sort();
    let frames: Vec<(f64, String)> =
        names.into_iter().enumerate().map(|(i, n)| (i as f64, format!("{n}/density.vti"))).collect();
    Ok(crate::io::atomic_write(&out_dir.join(PVD_FILE), pvd_xml(&frames).as_bytes())?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn collection_lists_the_frames_with_volumes_in_order() {
        let dir = tempfile::tempdir().unwrap();
        for f in ["frame_0002", "frame_0001", "frame_0003"] {
            std::fs::create_dir(dir.path().join(f)).unwrap();
        }
        std::fs::write(dir.path().join("frame_0002/density.vti"), "x").unwrap();
        std::fs::write(dir.path().join("frame_0001/density.vti"), "x").unwrap();
        std::fs::create_dir(dir.path().join(".frame_0003.partial-1")).unwrap();
        std::fs::write(dir.path().join(".frame_0003.partial-1/density.vti"), "x").unwrap();
        write_stream_collection(dir.path()).unwrap();
        let xml = std::fs::read_to_string(dir.path().join(PVD_FILE)).unwrap();
        let a = xml.find("timestep=\"0\" group=\"\" part=\"0\" file=\"frame_0001/density.vti\"").unwrap();
        let b = xml.find("timestep=\"1\" group=\"\" part=\"0\" file=\"frame_0002/density.vti\"").unwrap();
        assert!(a < b && !xml.contains("frame_0003"), "{xml}");
        assert!(xml.contains("type=\"Collection\""));
    }
}
