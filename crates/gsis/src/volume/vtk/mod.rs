//! VTK XML files for ParaView: the density volume as ImageData (`.vti`, DATASET.md section 6)
//! and iso-surfaces as PolyData (`.vtp`), both with raw appended little-endian binary data.

use std::path::Path;

use ndarray::ArrayView3;

use super::mesh::Mesh;
use crate::error::{Error, Result};
use crate::geometry::Grid;

/// One array of the appended block: its XML attributes, its byte length and what writes its
/// little-endian bytes, straight into the file's buffer (a volume's arrays are 45 MB each:
/// no copy of them is made first).
struct Appended<'a> {
    xml_attrs: String,
    len: usize,
    fill: Fill<'a>,
}

/// Writes an array's bytes into a slice of exactly its length.
type Fill<'a> = Box<dyn Fn(&mut [u8]) + 'a>;

impl<'a> Appended<'a> {
    fn bytes(xml_attrs: &str, bytes: Vec<u8>) -> Self {
        Appended {
            xml_attrs: xml_attrs.into(),
            len: bytes.len(),
            fill: Box::new(move |out| out.copy_from_slice(&bytes)),
        }
    }

    /// `len` f32 values that `values` yields afresh on each call.
    fn f32s<I: Iterator<Item = f32>>(xml_attrs: &str, len: usize, values: impl Fn() -> I + 'a) -> Self {
        let fill = move |out: &mut [u8]| {
            for (o, v) in out.chunks_exact_mut(4).zip(values()) {
                o.copy_from_slice(&v.to_le_bytes());
            }
        };
        Appended { xml_attrs: xml_attrs.into(), len: 4 * len, fill: Box::new(fill) }
    }
}

/// Writes `<DataArray .../>` tags into `xml`; `offset` runs over the appended block, where
/// each array is a UInt64 byte count followed by its bytes, in the order of the tags.
fn appended_tags(arrays: &[&Appended], xml: &mut String, indent: &str, offset: &mut usize) {
    for a in arrays {
        xml.push_str(&format!(
            "{indent}<DataArray {} format=\"appended\" offset=\"{offset}\"/>\n",
            a.xml_attrs
        ));
        *offset += 8 + a.len;
    }
}

fn write_file(path: &Path, xml: &str, arrays: &[&Appended]) -> Result<()> {
    const OPEN: &[u8] = b"  <AppendedData encoding=\"raw\">\n   _";
    const CLOSE: &[u8] = b"\n  </AppendedData>\n</VTKFile>\n";
    let len = xml.len() + OPEN.len() + arrays.iter().map(|a| 8 + a.len).sum::<usize>() + CLOSE.len();
    crate::io::atomic_write_filled(path, len, |mut out| {
        take(&mut out, xml.len()).copy_from_slice(xml.as_bytes());
        take(&mut out, OPEN.len()).copy_from_slice(OPEN);
        for a in arrays {
            take(&mut out, 8).copy_from_slice(&(a.len as u64).to_le_bytes());
            (a.fill)(take(&mut out, a.len));
        }
        take(&mut out, CLOSE.len()).copy_from_slice(CLOSE);
        debug_assert!(out.is_empty(), "the buffer holds exactly the file");
    })
}

/// The first `n` bytes of `out`, which moves past them.
fn take<'b>(out: &mut &'b mut [u8], n: usize) -> &'b mut [u8] {
    let (head, tail) = std::mem::take(out).split_at_mut(n);
    *out = tail;
    head
}

const HEADER: &str = "<?xml version=\"1.0\"?>\n";

/// Writes the volume as VTK ImageData: point arrays `density` (ρ = ρ0 + Δρ, kg/m³) and
/// `delta_density` (Δρ, kg/m³); Origin the centre of voxel `[0, 0, 0]` in world mm, Spacing
/// `(h, h, Δz)`, VTK x/y/z = world X/Y/Z, x fastest (the `(nz, ny, nx)` C order). Atomic.
pub fn write_vti(path: &Path, grid: &Grid, delta_density: ArrayView3<f32>, rho0_kg_m3: f64) -> Result<()> {
    let (nz, ny, nx) = delta_density.dim();
    if nz == 0 || ny == 0 || nx == 0 {
        return Err(Error::param("delta_density", format!("empty volume {:?}", delta_density.shape())));
    }
    if [nz, ny, nx] != [grid.nz, grid.n, grid.n] {
        return Err(Error::Shape {
            what: format!("volume for {}", path.display()),
            expected: vec![grid.nz, grid.n, grid.n],
            found: vec![nz, ny, nx],
        });
    }
    let len = nz * ny * nx;
    // `iter()` walks a view in logical (C) order whatever its strides.
    let rho0 = rho0_kg_m3 as f32;
    let density = Appended::f32s("type=\"Float32\" Name=\"density\" NumberOfComponents=\"1\"", len, || {
        delta_density.iter().map(move |&d| rho0 + d)
    });
    let delta =
        Appended::f32s("type=\"Float32\" Name=\"delta_density\" NumberOfComponents=\"1\"", len, || {
            delta_density.iter().copied()
        });
    let extent = format!("0 {} 0 {} 0 {}", nx - 1, ny - 1, nz - 1);
    // A single slice still needs a positive spacing for VTK.
    let dz = if grid.dz_mm > 0.0 { grid.dz_mm } else { grid.voxel_mm };
    let mut xml = String::from(HEADER);
    xml.push_str(
        "<VTKFile type=\"ImageData\" version=\"1.0\" byte_order=\"LittleEndian\" header_type=\"UInt64\">\n",
    );
    xml.push_str(&format!(
        "  <ImageData WholeExtent=\"{extent}\" Origin=\"{} {} {}\" Spacing=\"{} {} {}\">\n",
        grid.coord_mm(0),
        grid.coord_mm(0),
        grid.z0_mm,
        grid.voxel_mm,
        grid.voxel_mm,
        dz
    ));
    xml.push_str(&format!("    <Piece Extent=\"{extent}\">\n"));
    xml.push_str("      <PointData Scalars=\"density\">\n");
    appended_tags(&[&density, &delta], &mut xml, "        ", &mut 0);
    xml.push_str("      </PointData>\n      <CellData>\n      </CellData>\n    </Piece>\n  </ImageData>\n");
    write_file(path, &xml, &[&density, &delta])
}

/// Writes a triangle mesh as VTK PolyData with point array `Normals` (outward unit normals).
/// Coordinates are world mm. Atomic.
pub fn write_vtp(path: &Path, mesh: &Mesh) -> Result<()> {
    let nv = mesh.vertices.len();
    let nt = mesh.triangles.len();
    let points = Appended::f32s("type=\"Float32\" Name=\"Points\" NumberOfComponents=\"3\"", 3 * nv, || {
        mesh.vertices.iter().flatten().copied()
    });
    let normals =
        Appended::f32s("type=\"Float32\" Name=\"Normals\" NumberOfComponents=\"3\"", 3 * nv, || {
            mesh.normals.iter().flatten().copied()
        });
    let mut conn = Vec::with_capacity(8 * 3 * nt);
    for t in &mesh.triangles {
        for &i in t {
            conn.extend_from_slice(&(i as i64).to_le_bytes());
        }
    }
    let connectivity = Appended::bytes("type=\"Int64\" Name=\"connectivity\"", conn);
    let mut offs = Vec::with_capacity(8 * nt);
    for k in 1..=nt {
        offs.extend_from_slice(&(3 * k as i64).to_le_bytes());
    }
    let offsets = Appended::bytes("type=\"Int64\" Name=\"offsets\"", offs);

    let mut xml = String::from(HEADER);
    xml.push_str(
        "<VTKFile type=\"PolyData\" version=\"1.0\" byte_order=\"LittleEndian\" header_type=\"UInt64\">\n",
    );
    xml.push_str("  <PolyData>\n");
    xml.push_str(&format!(
        "    <Piece NumberOfPoints=\"{nv}\" NumberOfVerts=\"0\" NumberOfLines=\"0\" NumberOfStrips=\"0\" NumberOfPolys=\"{nt}\">\n"
    ));
    let ind = "        ";
    let mut offset = 0;
    xml.push_str("      <PointData Normals=\"Normals\">\n");
    appended_tags(&[&normals], &mut xml, ind, &mut offset);
    xml.push_str("      </PointData>\n      <Points>\n");
    appended_tags(&[&points], &mut xml, ind, &mut offset);
    xml.push_str("      </Points>\n      <Polys>\n");
    appended_tags(&[&connectivity, &offsets], &mut xml, ind, &mut offset);
    xml.push_str("      </Polys>\n    </Piece>\n  </PolyData>\n");
    write_file(path, &xml, &[&normals, &points, &connectivity, &offsets])
}

#[cfg(test)]
pub(crate) mod tests;
