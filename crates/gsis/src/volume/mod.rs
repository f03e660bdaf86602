//! Slices stacked to a volume and the files people open: VTK ImageData, iso-surfaces, STL,
//! pictures and an index page (Sect. 2.7 of the paper; docs/dataset.md section 6).
//!
//! Everything here takes arrays and a [`Grid`] and either returns owned data or writes one
//! file atomically through [`crate::io::atomic_write`].

pub mod html;
pub mod mesh;
pub mod picture;
pub mod pvd;
pub mod report;
pub mod vtk;

pub use html::{write_index_html, write_report, FigureFormat, IndexEntry, Report};
pub use mesh::{iso_surface, write_stl, Mesh};
pub use report::{peak_section, write_camera_pictures, write_frame_pictures, write_profile, ObjectPlane};
pub use vtk::{write_vti, write_vtp};

use ndarray::{Array3, ArrayView2};

use crate::geometry::Grid;

crate::error::stage_error!("volume", wraps {
    /// A file or folder of the volume's outputs could not be read or written.
    File(Box<crate::Error>),
});

impl From<crate::Error> for Error {
    fn from(e: crate::Error) -> Self {
        Error::File(Box::new(e))
    }
}

/// Stacks reconstructed cross-sections `(n, n)` `[iy, ix]`, in increasing Z, into the volume
/// `(nz, n, n)` `[iz, iy, ix]` of `grid` (the paper's Fig. 8).
pub fn stack(slices: &[ArrayView2<f32>], grid: &Grid) -> Result<Array3<f32>> {
    if slices.len() != grid.nz {
        return Err(Error::Shape {
            what: "slices to stack".into(),
            expected: vec![grid.nz],
            found: vec![slices.len()],
        });
    }
    let mut v = Array3::zeros((grid.nz, grid.n, grid.n));
    for (iz, s) in slices.iter().enumerate() {
        if s.dim() != (grid.n, grid.n) {
            return Err(Error::Shape {
                what: format!("slice {iz}"),
                expected: vec![grid.n, grid.n],
                found: s.shape().to_vec(),
            });
        }
        v.index_axis_mut(ndarray::Axis(0), iz).assign(s);
    }
    Ok(v)
}

#[cfg(test)]
mod tests;
