//! Iso-surfaces of the density volume by marching tetrahedra (the paper's Sect. 2.7 extracts
//! iso-surfaces by marching cubes; tetrahedra give the same linear-interpolated surface with no
//! ambiguous cases and no case table), and binary STL output.
//!
//! Each cube of the voxel lattice is cut into the six tetrahedra of the Kuhn triangulation
//! (paths from corner 000 to 111 along the axes in every order), which every cube shares, so
//! neighbouring cubes cut their common face along the same diagonal and the surface is closed.
//! The volume is padded by one layer of zeros so a plume that reaches the edge of the grid is
//! closed there too.

use std::collections::HashMap;
use std::path::Path;

use ndarray::ArrayView3;
use rayon::prelude::*;

use crate::geometry::Grid;
use crate::volume::{Error, Result};

/// A triangle mesh in world mm with outward unit vertex normals.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Mesh {
    /// Vertex positions (X, Y, Z), mm.
    pub vertices: Vec<[f32; 3]>,
    /// Outward unit normal per vertex (area-weighted mean of the faces around it).
    pub normals: Vec<[f32; 3]>,
    /// Triangles as vertex indices, counter-clockwise seen from outside.
    pub triangles: Vec<[u32; 3]>,
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}
fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
fn f64x3(v: [f32; 3]) -> [f64; 3] {
    [v[0] as f64, v[1] as f64, v[2] as f64]
}

impl Mesh {
    /// Enclosed volume by the divergence theorem, `Σ v0·(v1 × v2)/6`, mm³ (positive for a
    /// closed mesh with outward faces).
    pub fn enclosed_volume_mm3(&self) -> f64 {
        self.triangles
            .iter()
            .map(|t| {
                let [a, b, c] = t.map(|i| f64x3(self.vertices[i as usize]));
                dot(a, cross(b, c)) / 6.0
            })
            .sum()
    }

    /// Total surface area, mm².
    pub fn area_mm2(&self) -> f64 {
        self.triangles
            .iter()
            .map(|t| {
                let [a, b, c] = t.map(|i| f64x3(self.vertices[i as usize]));
                let n = cross(sub(b, a), sub(c, a));
                0.5 * dot(n, n).sqrt()
            })
            .sum()
    }

    /// Unit normal of triangle `k` (right-hand rule; outward), zero for a degenerate one.
    pub(crate) fn face_normal(&self, k: usize) -> [f32; 3] {
        let [a, b, c] = self.triangles[k].map(|i| f64x3(self.vertices[i as usize]));
        let n = cross(sub(b, a), sub(c, a));
        let l = dot(n, n).sqrt();
        if l > 0.0 {
            [(n[0] / l) as f32, (n[1] / l) as f32, (n[2] / l) as f32]
        } else {
            [0.0; 3]
        }
    }
}

/// Offsets (dz, dy, dx) of the 8 cube corners, bit 0 = x, bit 1 = y, bit 2 = z.
const fn corner(bits: usize) -> [usize; 3] {
    [(bits >> 2) & 1, (bits >> 1) & 1, bits & 1]
}

/// The six Kuhn tetrahedra as corner numbers: from 000 to 111 adding the axes in each order.
const TETS: [[usize; 4]; 6] = {
    let orders = [[1, 2, 4], [1, 4, 2], [2, 1, 4], [2, 4, 1], [4, 1, 2], [4, 2, 1]];
    let mut t = [[0usize; 4]; 6];
    let mut k = 0;
    while k < 6 {
        let o = orders[k];
        t[k] = [0, o[0], o[0] | o[1], 7];
        k += 1;
    }
    t
};

/// One slab's output: triangles with vertices named by lattice edge, and their positions.
struct Slab {
    triangles: Vec<[u64; 3]>,
    positions: HashMap<u64, [f32; 3]>,
}

/// Extracts the iso-surface `Δρ = level` of `volume` `(nz, n, n)` on `grid` (kg/m³, world
/// mm). The inside is where `Δρ ≥ level` for `level ≥ 0` and `Δρ ≤ level` for a negative
/// level (a plume lighter than ambient); normals point out of it. Non-finite values count as 0.
pub fn iso_surface(volume: ArrayView3<f32>, grid: &Grid, level: f64) -> Result<Mesh> {
    let (nz, ny, nx) = volume.dim();
    if [nz, ny, nx] != [grid.nz, grid.n, grid.n] {
        return Err(Error::Shape {
            what: "iso-surface volume (nz, n, n)".into(),
            expected: vec![grid.nz, grid.n, grid.n],
            found: vec![nz, ny, nx],
        });
    }
    if !level.is_finite() || level == 0.0 {
        return Err(Error::param("iso level", format!("must be finite and non-zero, got {level}")));
    }
    let sgn = if level < 0.0 { -1.0 } else { 1.0 };
    // Padded lattice: index i' = i + 1, with a layer of zeros around the volume.
    let (ez, ey, ex) = (nz + 2, ny + 2, nx + 2);
    // The signed distance to the level, `> 0` inside, on the padded lattice, computed once.
    let mut padded = vec![(-sgn * level) as f32; ez * ey * ex];
    padded.par_chunks_mut(ey * ex).enumerate().for_each(|(z, plane)| {
        if z == 0 || z > nz {
            return;
        }
        for y in 1..=ny {
            for x in 1..=nx {
                let v = volume[[z - 1, y - 1, x - 1]];
                let v = if v.is_finite() { v as f64 } else { 0.0 };
                plane[y * ex + x] = (sgn * (v - level)) as f32;
            }
        }
    });
    let g = |z: usize, y: usize, x: usize| -> f64 { padded[(z * ey + y) * ex + x] as f64 };
    let h = grid.voxel_mm;
    let dz = if grid.dz_mm > 0.0 { grid.dz_mm } else { h };
    let world = |z: f64, y: f64, x: f64| -> [f64; 3] {
        [
            (x - 1.0 - (nx as f64 - 1.0) / 2.0) * h,
            (y - 1.0 - (ny as f64 - 1.0) / 2.0) * h,
            grid.z0_mm + (z - 1.0) * dz,
        ]
    };
    let point_id = |z: usize, y: usize, x: usize| ((z * ey + y) * ex + x) as u64;

    let slabs: Vec<Slab> = (0..ez - 1)
        .into_par_iter()
        .map(|z| {
            let mut slab = Slab { triangles: Vec::new(), positions: HashMap::new() };
            let mut vals = [0.0f64; 8];
            let mut pos = [[0usize; 3]; 8];
            for y in 0..ey - 1 {
                for x in 0..ex - 1 {
                    let mut n_in = 0;
                    for (c, (v, p)) in vals.iter_mut().zip(pos.iter_mut()).enumerate() {
                        let [oz, oy, ox] = corner(c);
                        *p = [z + oz, y + oy, x + ox];
                        *v = g(p[0], p[1], p[2]);
                        n_in += (*v >= 0.0) as usize;
                    }
                    if n_in == 0 || n_in == 8 {
                        continue;
                    }
                    for tet in &TETS {
                        march_tet(tet, &vals, &pos, &mut slab, &world, &point_id);
                    }
                }
            }
            slab
        })
        .collect();

    // Merge: one vertex per lattice edge, shared between slabs.
    let mut index: HashMap<u64, u32> = HashMap::new();
    let mut mesh = Mesh::default();
    for slab in &slabs {
        for t in &slab.triangles {
            let tri = t.map(|key| {
                *index.entry(key).or_insert_with(|| {
                    mesh.vertices.push(slab.positions[&key]);
                    (mesh.vertices.len() - 1) as u32
                })
            });
            mesh.triangles.push(tri);
        }
    }
    let mut acc = vec![[0.0f64; 3]; mesh.vertices.len()];
    for t in &mesh.triangles {
        let [a, b, c] = t.map(|i| f64x3(mesh.vertices[i as usize]));
        let n = cross(sub(b, a), sub(c, a));
        for &i in t {
            let s = &mut acc[i as usize];
            s[0] += n[0];
            s[1] += n[1];
            s[2] += n[2];
        }
    }
    mesh.normals = acc
        .into_iter()
        .map(|n| {
            let l = dot(n, n).sqrt();
            if l > 0.0 {
                [(n[0] / l) as f32, (n[1] / l) as f32, (n[2] / l) as f32]
            } else {
                [0.0; 3]
            }
        })
        .collect();
    Ok(mesh)
}

/// The triangles of one tetrahedron (corner numbers `tet` of a cube with values `vals`, > 0
/// inside, at lattice points `pos`), oriented so their normals point from inside to outside.
fn march_tet(
    tet: &[usize; 4],
    vals: &[f64; 8],
    pos: &[[usize; 3]; 8],
    slab: &mut Slab,
    world: &impl Fn(f64, f64, f64) -> [f64; 3],
    point_id: &impl Fn(usize, usize, usize) -> u64,
) {
    let (mut ins, mut outs) = ([0usize; 4], [0usize; 4]);
    let (mut ni, mut no) = (0, 0);
    for &c in tet {
        if vals[c] >= 0.0 {
            ins[ni] = c;
            ni += 1;
        } else {
            outs[no] = c;
            no += 1;
        }
    }
    if ni == 0 || no == 0 {
        return;
    }
    // The vertex on the edge from inside corner a to outside corner b.
    let mut vertex = |a: usize, b: usize| -> ([f64; 3], u64) {
        let t = vals[a] / (vals[a] - vals[b]);
        let (pa, pb) = (pos[a], pos[b]);
        let p = world(
            pa[0] as f64 + t * (pb[0] as f64 - pa[0] as f64),
            pa[1] as f64 + t * (pb[1] as f64 - pa[1] as f64),
            pa[2] as f64 + t * (pb[2] as f64 - pa[2] as f64),
        );
        // The edge is named by its lower lattice point and its direction (bits z, y, x).
        let (lo, hi) = if pa <= pb { (pa, pb) } else { (pb, pa) };
        let dir = ((hi[0] - lo[0]) << 2) | ((hi[1] - lo[1]) << 1) | (hi[2] - lo[2]);
        let key = point_id(lo[0], lo[1], lo[2]) * 8 + dir as u64;
        slab.positions.entry(key).or_insert([p[0] as f32, p[1] as f32, p[2] as f32]);
        (p, key)
    };
    let centroid = |cs: &[usize]| -> [f64; 3] {
        let mut s = [0.0; 3];
        for &c in cs {
            let w = world(pos[c][0] as f64, pos[c][1] as f64, pos[c][2] as f64);
            for k in 0..3 {
                s[k] += w[k] / cs.len() as f64;
            }
        }
        s
    };
    let outward = sub(centroid(&outs[..no]), centroid(&ins[..ni]));
    let mut quad: [([f64; 3], u64); 4] = [([0.0; 3], 0); 4];
    let tris: &[[usize; 3]] = match (ni, no) {
        (1, 3) => {
            for k in 0..3 {
                quad[k] = vertex(ins[0], outs[k]);
            }
            &[[0, 1, 2]]
        }
        (3, 1) => {
            for k in 0..3 {
                quad[k] = vertex(ins[k], outs[0]);
            }
            &[[0, 1, 2]]
        }
        _ => {
            // Two in (a, b), two out (c, d): the quad a-c, a-d, b-d, b-c, in cyclic order.
            quad[0] = vertex(ins[0], outs[0]);
            quad[1] = vertex(ins[0], outs[1]);
            quad[2] = vertex(ins[1], outs[1]);
            quad[3] = vertex(ins[1], outs[0]);
            &[[0, 1, 2], [0, 2, 3]]
        }
    };
    for t in tris {
        let (a, b, c) = (quad[t[0]], quad[t[1]], quad[t[2]]);
        let n = cross(sub(b.0, a.0), sub(c.0, a.0));
        let d = dot(n, outward);
        if dot(n, n) == 0.0 || d == 0.0 {
            continue; // degenerate: a corner exactly on the level
        }
        slab.triangles.push(if d > 0.0 { [a.1, b.1, c.1] } else { [a.1, c.1, b.1] });
    }
}

/// Writes the mesh as binary STL (80-byte header, triangle count, per triangle the face
/// normal, three vertices in mm and a zero attribute). Atomic.
pub fn write_stl(path: &Path, mesh: &Mesh) -> Result<()> {
    let n = mesh.triangles.len();
    let count =
        u32::try_from(n).map_err(|_| Error::param("mesh", format!("{n} triangles exceed STL's limit")))?;
    let mut b = Vec::with_capacity(84 + 50 * n);
    let mut header = [b' '; 80];
    let text = b"gsis iso-surface, mm";
    header[..text.len()].copy_from_slice(text);
    b.extend_from_slice(&header);
    b.extend_from_slice(&count.to_le_bytes());
    for (k, t) in mesh.triangles.iter().enumerate() {
        for c in mesh.face_normal(k) {
            b.extend_from_slice(&c.to_le_bytes());
        }
        for &i in t {
            for c in mesh.vertices[i as usize] {
                b.extend_from_slice(&c.to_le_bytes());
            }
        }
        b.extend_from_slice(&0u16.to_le_bytes());
    }
    Ok(crate::io::atomic_write(path, &b)?)
}
