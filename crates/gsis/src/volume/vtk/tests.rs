//! The VTK files are read back by a minimal parser written here from the VTK XML format's
//! description (attributes, `_` marker, UInt64 byte counts), sharing no code with the writer.

use ndarray::Array3;

use super::*;
use crate::volume::mesh::iso_surface;

/// Value of attribute `name` in the first tag that starts with `tag` and, if given, holds
/// `with` (e.g. `Name="density"`).
fn attr(xml: &str, tag: &str, with: Option<&str>, name: &str) -> String {
    let mut rest = xml;
    while let Some(i) = rest.find(&format!("<{tag}")) {
        let end = rest[i..].find('>').unwrap() + i;
        let t = &rest[i..end];
        if with.is_none_or(|w| t.contains(w)) {
            let key = format!(" {name}=\"");
            let a = t.find(&key).unwrap_or_else(|| panic!("{tag} lacks {name}")) + key.len();
            let b = t[a..].find('"').unwrap() + a;
            return t[a..b].to_string();
        }
        rest = &rest[end..];
    }
    panic!("no <{tag}> with {with:?}");
}

struct Parsed {
    xml: String,
    bytes: Vec<u8>,
    data_start: usize,
}

fn parse(path: &Path) -> Parsed {
    let bytes = std::fs::read(path).unwrap();
    let marker = b"<AppendedData encoding=\"raw\">";
    let at = bytes.windows(marker.len()).position(|w| w == marker).expect("appended block");
    let us = bytes[at..].iter().position(|&b| b == b'_').unwrap() + at;
    Parsed { xml: String::from_utf8(bytes[..at].to_vec()).unwrap(), bytes, data_start: us + 1 }
}

impl Parsed {
    fn array_f32(&self, name: &str) -> Vec<f32> {
        self.array(name).chunks(4).map(|c| f32::from_le_bytes(c.try_into().unwrap())).collect()
    }
    fn array_i64(&self, name: &str) -> Vec<i64> {
        self.array(name).chunks(8).map(|c| i64::from_le_bytes(c.try_into().unwrap())).collect()
    }
    fn array(&self, name: &str) -> &[u8] {
        let with = format!("Name=\"{name}\"");
        assert_eq!(attr(&self.xml, "DataArray", Some(&with), "format"), "appended");
        let off: usize = attr(&self.xml, "DataArray", Some(&with), "offset").parse().unwrap();
        let p = self.data_start + off;
        let n = u64::from_le_bytes(self.bytes[p..p + 8].try_into().unwrap()) as usize;
        &self.bytes[p + 8..p + 8 + n]
    }
}

fn nums(s: &str) -> Vec<f64> {
    s.split_whitespace().map(|x| x.parse().unwrap()).collect()
}

#[test]
fn vti_extent_origin_spacing_and_values() {
    let dir = tempfile_dir("vti");
    let g = Grid { voxel_mm: 0.5, n: 4, diameter_mm: 2.0, z0_mm: -1.0, dz_mm: 0.7, nz: 3 };
    let v = Array3::from_shape_fn((3, 4, 4), |(z, y, x)| (z * 100 + y * 10 + x) as f32 * 0.001);
    let path = dir.join("density.vti");
    write_vti(&path, &g, v.view(), 1.2).unwrap();
    let p = parse(&path);
    assert_eq!(attr(&p.xml, "VTKFile", None, "type"), "ImageData");
    assert_eq!(attr(&p.xml, "VTKFile", None, "byte_order"), "LittleEndian");
    assert_eq!(attr(&p.xml, "VTKFile", None, "header_type"), "UInt64");
    assert_eq!(nums(&attr(&p.xml, "ImageData", None, "WholeExtent")), vec![0.0, 3.0, 0.0, 3.0, 0.0, 2.0]);
    assert_eq!(nums(&attr(&p.xml, "Piece", None, "Extent")), vec![0.0, 3.0, 0.0, 3.0, 0.0, 2.0]);
    // Voxel [0,0,0] centre: X = (0 − 1.5)·0.5.
    assert_eq!(nums(&attr(&p.xml, "ImageData", None, "Origin")), vec![-0.75, -0.75, -1.0]);
    assert_eq!(nums(&attr(&p.xml, "ImageData", None, "Spacing")), vec![0.5, 0.5, 0.7]);
    let d = p.array_f32("delta_density_kg_m3");
    let rho = p.array_f32("density_kg_m3");
    assert_eq!(d.len(), 48);
    assert_eq!(rho.len(), 48);
    // The contract's names read the very same values.
    assert_eq!(p.array_f32("delta_density"), d);
    assert_eq!(p.array_f32("density"), rho);
    assert_eq!(attr(&p.xml, "PointData", None, "Scalars"), "density_kg_m3");
    // VTK point (i, j, k) with i fastest is voxel [k, j, i].
    for (i, j, k) in [(0, 0, 0), (2, 1, 2), (3, 3, 1), (1, 2, 0)] {
        let want = (k * 100 + j * 10 + i) as f32 * 0.001;
        let idx = i + 4 * (j + 4 * k);
        assert_eq!(d[idx], want);
        assert!((rho[idx] - (1.2 + want)).abs() < 1e-6);
    }
    // A volume that does not match the grid is refused.
    let t = v.view().reversed_axes();
    let g2 = Grid { n: 4, nz: 4, ..g };
    assert!(matches!(write_vti(&path, &g2, t, 1.2), Err(Error::Shape { .. })));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn vtp_holds_the_mesh() {
    let dir = tempfile_dir("vtp");
    let g = Grid { voxel_mm: 1.0, n: 12, diameter_mm: 12.0, z0_mm: 0.0, dz_mm: 1.0, nz: 12 };
    let v = Array3::from_shape_fn((12, 12, 12), |(z, y, x)| {
        let r = ((z as f64 - 5.5).powi(2) + (y as f64 - 5.5).powi(2) + (x as f64 - 5.5).powi(2)).sqrt();
        (1.0 - 0.1 * r) as f32
    });
    let m = iso_surface(v.view(), &g, 0.6).unwrap();
    let path = dir.join("iso.vtp");
    write_vtp(&path, &m).unwrap();
    let p = parse(&path);
    assert_eq!(attr(&p.xml, "VTKFile", None, "type"), "PolyData");
    let np: usize = attr(&p.xml, "Piece", None, "NumberOfPoints").parse().unwrap();
    let nt: usize = attr(&p.xml, "Piece", None, "NumberOfPolys").parse().unwrap();
    assert_eq!((np, nt), (m.vertices.len(), m.triangles.len()));
    let pts = p.array_f32("Points");
    assert_eq!(pts.len(), 3 * np);
    assert_eq!(&pts[..3], &m.vertices[0]);
    let conn = p.array_i64("connectivity");
    let offs = p.array_i64("offsets");
    assert_eq!(conn.len(), 3 * nt);
    assert_eq!(offs.last().copied(), Some(3 * nt as i64));
    assert_eq!(conn[3..6], m.triangles[1].map(|i| i as i64));
    assert_eq!(p.array_f32("Normals").len(), 3 * np);
    std::fs::remove_dir_all(&dir).ok();
}

pub(crate) fn tempfile_dir(tag: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("gsis-volume-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}
