//! VTK XML files for ParaView: the density volume as ImageData (`.vti`, docs/dataset.md section 6)
//! and iso-surfaces as PolyData (`.vtp`), both with raw appended little-endian binary data.

use std::path::Path;

use ndarray::ArrayView3;

use super::mesh::Mesh;
use crate::geometry::Grid;
use crate::io::pieces::Piece;
use crate::volume::{Error, Result};

/// One array of the appended block: its XML attributes and its bytes, which go straight from
/// the array into the file's blocks (a volume's arrays are 45 MB each: no copy of them is
/// made first).
struct Appended<'a> {
    xml_attrs: String,
    piece: Piece<'a>,
}

impl<'a> Appended<'a> {
    fn new(xml_attrs: &str, piece: Piece<'a>) -> Self {
        Appended { xml_attrs: xml_attrs.into(), piece }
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
        *offset += 8 + a.piece.len();
    }
}

fn write_file(path: &Path, xml: &str, arrays: &[&Appended]) -> Result<()> {
    const OPEN: &[u8] = b"  <AppendedData encoding=\"raw\">\n   _";
    const CLOSE: &[u8] = b"\n  </AppendedData>\n</VTKFile>\n";
    let counts: Vec<[u8; 8]> = arrays.iter().map(|a| (a.piece.len() as u64).to_le_bytes()).collect();
    let mut pieces = vec![Piece::Bytes(xml.as_bytes()), Piece::Bytes(OPEN)];
    for (a, count) in arrays.iter().zip(&counts) {
        pieces.push(Piece::Bytes(count));
        pieces.push(a.piece);
    }
    pieces.push(Piece::Bytes(CLOSE));
    Ok(crate::io::atomic_write_pieces(path, &pieces)?)
}

const HEADER: &str = "<?xml version=\"1.0\"?>\n";

/// Names of the point arrays in a `.vti` with their units, each followed by the contract's
/// name for the same array (docs/dataset.md section 6), which the checkers read.
pub const VTI_ARRAYS: [(&str, &str); 2] =
    [("density_kg_m3", "density"), ("delta_density_kg_m3", "delta_density")];

/// Writes the volume as VTK ImageData: point arrays `density_kg_m3` (ρ = ρ0 + Δρ) and
/// `delta_density_kg_m3` (Δρ), and the same two arrays under the contract's names `density` and
/// `delta_density`: the second tag of each pair points at the same bytes of the appended block
/// (VTK reads each `DataArray` at its own offset), so the names with units cost no space.
/// Origin the centre of voxel `[0, 0, 0]` in world mm, Spacing `(h, h, Δz)`, VTK x/y/z = world
/// X/Y/Z, x fastest (the `(nz, ny, nx)` C order). Atomic.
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
    // The C order of `(nz, ny, nx)`, whatever the view's strides.
    let values = delta_density.as_standard_layout();
    let values = values.as_slice().expect("standard layout");
    let attrs = |name: &str| format!("type=\"Float32\" Name=\"{name}\" NumberOfComponents=\"1\"");
    let [(density_name, density_alias), (delta_name, delta_alias)] = VTI_ARRAYS;
    let density = Appended::new(&attrs(density_name), Piece::F32 { values, add: Some(rho0_kg_m3 as f32) });
    let delta = Appended::new(&attrs(delta_name), Piece::F32 { values, add: None });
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
    xml.push_str(&format!("      <PointData Scalars=\"{density_name}\">\n"));
    let mut offset = 0;
    for (a, alias) in [(&density, density_alias), (&delta, delta_alias)] {
        let at = offset;
        appended_tags(&[a], &mut xml, "        ", &mut offset);
        xml.push_str(&format!("        <DataArray {} format=\"appended\" offset=\"{at}\"/>\n", attrs(alias)));
    }
    xml.push_str("      </PointData>\n      <CellData>\n      </CellData>\n    </Piece>\n  </ImageData>\n");
    write_file(path, &xml, &[&density, &delta])
}

/// Writes a triangle mesh as VTK PolyData with point array `Normals` (outward unit normals).
/// Coordinates are world mm. Atomic.
pub fn write_vtp(path: &Path, mesh: &Mesh) -> Result<()> {
    let nv = mesh.vertices.len();
    let nt = mesh.triangles.len();
    let points = Appended::new(
        "type=\"Float32\" Name=\"Points\" NumberOfComponents=\"3\"",
        Piece::F32 { values: mesh.vertices.as_flattened(), add: None },
    );
    let normals = Appended::new(
        "type=\"Float32\" Name=\"Normals\" NumberOfComponents=\"3\"",
        Piece::F32 { values: mesh.normals.as_flattened(), add: None },
    );
    let mut conn = Vec::with_capacity(8 * 3 * nt);
    for t in &mesh.triangles {
        for &i in t {
            conn.extend_from_slice(&(i as i64).to_le_bytes());
        }
    }
    let connectivity = Appended::new("type=\"Int64\" Name=\"connectivity\"", Piece::Bytes(&conn));
    let mut offs = Vec::with_capacity(8 * nt);
    for k in 1..=nt {
        offs.extend_from_slice(&(3 * k as i64).to_le_bytes());
    }
    let offsets = Appended::new("type=\"Int64\" Name=\"offsets\"", Piece::Bytes(&offs));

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
