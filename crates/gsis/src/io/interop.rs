//! Displacement fields of other tools (PIVlab, OpenPIV, LaVision DaVis) read and resampled onto
//! the image grid in the contract's convention (docs/dataset.md section 2): `(H, W, 2)`, pixels,
//! `[.., 0] = w_u` along the image columns, `[.., 1] = w_v` along the rows (down), the content
//! at `q` of the reference found at `q + w(q)` in the flow image.
//!
//! A PIV vector is the shift of an interrogation window of the first image (the reference)
//! found in the second one, placed at the window's centre in the first: that is the measured
//! `w` at the window centre, and only the axes need mapping:
//!
//! | source | positions | `u`, `v` | default `y_axis` |
//! | --- | --- | --- | --- |
//! | PIVlab `.mat` (`x`, `y`, `u_original`, `v_original`) | MATLAB pixel coordinates, 1-based, `y` down the rows | px/frame, `v` positive down | `down` |
//! | OpenPIV text (`x y u v [flags mask]`) | 0-based pixels; `tools.transform_coordinates` (the tutorials' step before `tools.save`) mirrors `y` within the vector grid | `v` positive up after that step | `up-grid` |
//! | DaVis text (`x y Vx Vy`, `#DaVis` header or Tecplot `VARIABLES`) | origin at the bottom-left, `y` up | `Vy` positive up | `up` |
//!
//! With `y_axis = up` a vector at height `y` sits on row `H − 1 − y` (0-based) and `w_v = −v`;
//! with `up-grid` on row `y_min + y_max − y` (the mirror OpenPIV applied) and `w_v = −v`. Files
//! in physical units (mm, m/s) need `position_scale` (px per file unit of position) and
//! `vector_scale` (px per file unit of displacement, e.g. px/m × Δt for a velocity).
//!
//! MATLAB files: levels 5 and 7 (7 is level 5 with zlib-compressed variables) are read by the
//! reader below; level 7.3 is HDF5 and is refused with a message saying so.

use std::path::{Path, PathBuf};

use ndarray::{Array2, Array3};

use crate::error::{Error, Result};

/// The tool that wrote a displacement file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Source {
    /// PIVlab's MAT export or session (`x`, `y`, `u_original`, `v_original`).
    Pivlab,
    /// OpenPIV's text output (`openpiv.tools.save`: `x y u v [flags mask]`).
    Openpiv,
    /// LaVision DaVis's vector text export (`x y Vx Vy ...`).
    Davis,
}

impl std::str::FromStr for Source {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s.trim().to_ascii_lowercase().as_str() {
            "pivlab" => Ok(Source::Pivlab),
            "openpiv" => Ok(Source::Openpiv),
            "davis" => Ok(Source::Davis),
            other => Err(Error::param("source", format!("`{other}` is not one of pivlab, openpiv, davis"))),
        }
    }
}

impl Source {
    /// The axis convention the tool writes by default (see the module's table).
    pub(crate) fn default_y_axis(self) -> YAxis {
        match self {
            Source::Pivlab => YAxis::Down,
            Source::Openpiv => YAxis::UpGrid,
            Source::Davis => YAxis::Up,
        }
    }

    /// Index of the first pixel in the file's positions (MATLAB counts from 1).
    pub(crate) fn default_index_base(self) -> f64 {
        match self {
            Source::Pivlab => 1.0,
            Source::Openpiv | Source::Davis => 0.0,
        }
    }

    /// Guessed from the extension and, for text, the first lines.
    pub(crate) fn detect(path: &Path, head: &[u8]) -> Result<Source> {
        let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("").to_ascii_lowercase();
        if ext == "mat" {
            return Ok(Source::Pivlab);
        }
        if ext == "vc7" || ext == "im7" {
            return Err(Error::dataset(
                path,
                "DaVis binary .vc7/.im7 is not read (its layout has no public description): \
                 export the vectors from DaVis as text (x y Vx Vy) and read that",
            ));
        }
        let text = String::from_utf8_lossy(&head[..head.len().min(4096)]).to_ascii_lowercase();
        if text.starts_with("#davis") || text.contains("variables") || text.contains("\"vx\"") {
            return Ok(Source::Davis);
        }
        if matches!(ext.as_str(), "txt" | "dat" | "vec" | "csv") {
            return Ok(Source::Openpiv);
        }
        Err(Error::dataset(path, "cannot tell the source tool; name it (pivlab, openpiv, davis)"))
    }
}

/// Which way the file's `y` axis runs and where it starts (see the module's table).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum YAxis {
    /// `y` grows down the image rows, `v` positive down (image coordinates).
    Down,
    /// `y` grows up from the bottom row, `v` positive up: row `H − 1 − y`.
    Up,
    /// `y` and `v` point up, mirrored within the vector grid: row `y_min + y_max − y`.
    UpGrid,
}

impl std::str::FromStr for YAxis {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s.trim().to_ascii_lowercase().as_str() {
            "down" => Ok(YAxis::Down),
            "up" => Ok(YAxis::Up),
            "up-grid" | "up_grid" => Ok(YAxis::UpGrid),
            other => Err(Error::param("y_axis", format!("`{other}` is not one of down, up, up-grid"))),
        }
    }
}

/// What the image pixels outside the vector grid's extent receive.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Outside {
    /// The nearest vector of the grid's edge (the border half-window of a PIV field is
    /// background, where `w` is near 0 and changes slowly).
    #[default]
    Nearest,
    /// NaN: invalid, left out of the Poisson solve and filled there harmonically.
    Nan,
}

impl std::str::FromStr for Outside {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s.trim().to_ascii_lowercase().as_str() {
            "nearest" => Ok(Outside::Nearest),
            "nan" => Ok(Outside::Nan),
            other => Err(Error::param("outside", format!("`{other}` is not one of nearest, nan"))),
        }
    }
}

/// How to read a file; `None` takes the source's default.
#[derive(Debug, Clone, PartialEq)]
pub struct ImportOptions {
    /// The writing tool (default: from the extension and the first lines).
    pub source: Option<Source>,
    /// Which frame of a multi-frame PIVlab file (0-based).
    pub frame: usize,
    /// The file's y axis (default: the source's).
    pub y_axis: Option<YAxis>,
    /// Index of the first pixel in the file's positions (default: 1 for PIVlab, else 0).
    pub index_base: Option<f64>,
    /// Pixels per file unit of position (default 1: positions in pixels).
    pub position_scale: f64,
    /// Pixels per file unit of displacement (default 1: vectors in pixels per frame pair).
    pub vector_scale: f64,
    /// PIVlab: which vectors, `original` (default), `filtered` or `smoothed`.
    pub pivlab_vectors: String,
    /// Pixels outside the vector grid.
    pub outside: Outside,
}

impl Default for ImportOptions {
    fn default() -> Self {
        ImportOptions {
            source: None,
            frame: 0,
            y_axis: None,
            index_base: None,
            position_scale: 1.0,
            vector_scale: 1.0,
            pivlab_vectors: "original".into(),
            outside: Outside::Nearest,
        }
    }
}

/// Vectors on a regular grid in the file's own axes, before mapping.
#[derive(Debug, Clone)]
struct RawGrid {
    /// Distinct x positions, ascending, file units.
    xs: Vec<f64>,
    /// Distinct y positions, ascending, file units.
    ys: Vec<f64>,
    /// `[iy, ix]` of the file's u and v (NaN where the file has no valid vector).
    u: Array2<f64>,
    v: Array2<f64>,
    /// Vectors the file marked invalid or masked (set to NaN).
    flagged: usize,
}

/// Vectors on a regular grid in image pixels and the contract's convention.
#[derive(Debug, Clone)]
pub struct VectorGrid {
    /// Column positions of the grid, 0-based pixels, ascending.
    pub u_px: Vec<f64>,
    /// Row positions, 0-based pixels (down), ascending.
    pub v_px: Vec<f64>,
    /// `[iy, ix, 0..2]`: `w_u`, `w_v` in pixels (NaN where invalid).
    pub w_px: Array3<f64>,
    /// Vectors the file marked invalid or masked.
    pub flagged: usize,
    /// The tool the file was read as.
    pub source: Source,
}

/// Reads a displacement file into its vector grid, mapped to image pixels; `height` is the
/// image's, needed by [`YAxis::Up`].
pub fn read_vectors(path: &Path, height: usize, opts: &ImportOptions) -> Result<VectorGrid> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let source = match opts.source {
        Some(s) => s,
        None => Source::detect(path, &bytes)?,
    };
    let raw = match source {
        Source::Pivlab => read_pivlab(path, &bytes, opts)?,
        Source::Openpiv | Source::Davis => read_text(path, &bytes, source)?,
    };
    for (name, s) in [("position_scale", opts.position_scale), ("vector_scale", opts.vector_scale)] {
        if !(s.is_finite() && s > 0.0) {
            return Err(Error::param(name, format!("{s} must be a positive number of pixels per unit")));
        }
    }
    let base = opts.index_base.unwrap_or(source.default_index_base());
    let y_axis = opts.y_axis.unwrap_or(source.default_y_axis());
    let (ps, vs) = (opts.position_scale, opts.vector_scale);
    let u_px: Vec<f64> = raw.xs.iter().map(|&x| x * ps - base).collect();
    let (ny, nx) = raw.u.dim();
    let (y_lo, y_hi) = (raw.ys[0], raw.ys[ny - 1]);
    // Row of each file row, and the sign that turns the file's v into w_v (down the rows).
    let (rows, v_sign): (Vec<f64>, f64) = match y_axis {
        YAxis::Down => (raw.ys.iter().map(|&y| y * ps - base).collect(), 1.0),
        YAxis::Up => (raw.ys.iter().map(|&y| (height as f64 - 1.0) - (y * ps - base)).collect(), -1.0),
        YAxis::UpGrid => (raw.ys.iter().map(|&y| (y_lo + y_hi - y) * ps - base).collect(), -1.0),
    };
    // Rows ascending in the image: an upward axis reverses the file's order.
    let order: Vec<usize> = if v_sign < 0.0 { (0..ny).rev().collect() } else { (0..ny).collect() };
    let v_px: Vec<f64> = order.iter().map(|&i| rows[i]).collect();
    let mut w_px = Array3::<f64>::zeros((ny, nx, 2));
    for (iy, &src) in order.iter().enumerate() {
        for ix in 0..nx {
            w_px[[iy, ix, 0]] = raw.u[[src, ix]] * vs;
            w_px[[iy, ix, 1]] = v_sign * raw.v[[src, ix]] * vs;
        }
    }
    Ok(VectorGrid { u_px, v_px, w_px, flagged: raw.flagged, source })
}

/// `w` `(H, W, 2)` in pixels on every image pixel, bilinear between the grid's vectors (a
/// cell with a NaN corner gives NaN); outside the grid as `outside` says.
pub fn resample(grid: &VectorGrid, height: usize, width: usize, outside: Outside) -> Array3<f32> {
    let mut out = Array3::<f32>::zeros((height, width, 2));
    let (nx, ny) = (grid.u_px.len(), grid.v_px.len());
    // Cell index and fraction of one coordinate on an ascending axis (None: outside with NaN).
    let locate = |axis: &[f64], x: f64| -> Option<(usize, f64)> {
        let n = axis.len();
        if (x < axis[0] || x > axis[n - 1]) && outside == Outside::Nan {
            return None;
        }
        let x = x.clamp(axis[0], axis[n - 1]);
        let i = axis.partition_point(|&a| a <= x).clamp(1, n - 1) - 1;
        Some((i, (x - axis[i]) / (axis[i + 1] - axis[i])))
    };
    let cols: Vec<Option<(usize, f64)>> = (0..width).map(|u| locate(&grid.u_px, u as f64)).collect();
    for v in 0..height {
        let row = locate(&grid.v_px, v as f64);
        for (u, col) in cols.iter().enumerate() {
            for c in 0..2 {
                out[[v, u, c]] = match (row, *col) {
                    (Some((iy, fy)), Some((ix, fx))) => {
                        debug_assert!(iy + 1 < ny && ix + 1 < nx);
                        let at = |j: usize, i: usize| grid.w_px[[j, i, c]];
                        let a = at(iy, ix) * (1.0 - fx) + at(iy, ix + 1) * fx;
                        let b = at(iy + 1, ix) * (1.0 - fx) + at(iy + 1, ix + 1) * fx;
                        (a * (1.0 - fy) + b * fy) as f32
                    }
                    _ => f32::NAN,
                };
            }
        }
    }
    out
}

/// [`read_vectors`] then [`resample`] onto an image of `height` × `width` pixels.
pub fn read_displacement(
    path: &Path,
    height: usize,
    width: usize,
    opts: &ImportOptions,
) -> Result<Array3<f32>> {
    if height < 2 || width < 2 {
        return Err(Error::param("shape", format!("{height}×{width}: the image needs at least 2×2 pixels")));
    }
    let grid = read_vectors(path, height, opts)?;
    Ok(resample(&grid, height, width, opts.outside))
}

// ---------------------------------------------------------------------------------------------
// Text: OpenPIV and DaVis.

/// Columns of x, y, u, v (and optional validity) found by header names or position.
fn read_text(path: &Path, bytes: &[u8], source: Source) -> Result<RawGrid> {
    let text =
        std::str::from_utf8(bytes).map_err(|_| Error::dataset(path, "not a text file (invalid UTF-8)"))?;
    let split = |l: &str| -> Vec<String> {
        l.split(|c: char| c.is_whitespace() || c == ',' || c == ';')
            .filter(|s| !s.is_empty())
            .map(|s| s.trim_matches('"').to_string())
            .collect()
    };
    let mut names: Option<Vec<String>> = None;
    let mut rows: Vec<(usize, Vec<f64>)> = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let t = line.trim();
        if t.is_empty() {
            continue;
        }
        let lower = t.to_ascii_lowercase();
        if let Some(rest) = lower.strip_prefix("variables") {
            // Tecplot: VARIABLES = "x", "y", "Vx", "Vy", ...
            names = Some(split(rest.trim_start_matches([' ', '=']).trim()));
            continue;
        }
        if lower.starts_with("title") || lower.starts_with("zone") || lower.starts_with("#davis") {
            continue;
        }
        if let Some(rest) = t.strip_prefix('#') {
            let fields = split(rest);
            // OpenPIV's header: "# x y u v flags mask".
            if fields.len() >= 4 && fields.iter().all(|f| f.parse::<f64>().is_err()) {
                names = Some(fields.iter().map(|f| f.to_ascii_lowercase()).collect());
            }
            continue;
        }
        let fields = split(t);
        let nums: std::result::Result<Vec<f64>, _> = fields.iter().map(|f| f.parse::<f64>()).collect();
        match nums {
            Ok(v) => rows.push((i + 1, v)),
            // A first line of column names.
            Err(_) if rows.is_empty() && names.is_none() => {
                names = Some(fields.iter().map(|f| f.to_ascii_lowercase()).collect());
            }
            Err(_) => {
                return Err(Error::dataset(path, format!("line {}: `{t}` is not a row of numbers", i + 1)));
            }
        }
    }
    if rows.is_empty() {
        return Err(Error::dataset(path, "no rows of numbers"));
    }
    let ncol = rows[0].1.len();
    let find = |cands: &[&str]| -> Option<usize> {
        names.as_ref().and_then(|n| n.iter().position(|x| cands.contains(&x.to_ascii_lowercase().as_str())))
    };
    let (ix, iy) = (find(&["x"]).unwrap_or(0), find(&["y"]).unwrap_or(1));
    let iu = find(&["u", "vx", "dx", "u_px"]).unwrap_or(2);
    let iv = find(&["v", "vy", "dy", "v_px"]).unwrap_or(3);
    // Validity: OpenPIV's mask (1 = masked), DaVis's isValid (0 = invalid).
    let mask = find(&["mask"]);
    let is_valid = find(&["isvalid", "valid"]);
    let need = [ix, iy, iu, iv].into_iter().chain(mask).chain(is_valid).max().unwrap_or(3) + 1;
    if ncol < need.max(4) {
        return Err(Error::dataset(
            path,
            format!("{ncol} columns; x y u v ({source:?}) need at least {}", need.max(4)),
        ));
    }
    let mut pts = Vec::with_capacity(rows.len());
    let mut flagged = 0;
    for (line, r) in &rows {
        if r.len() != ncol {
            return Err(Error::dataset(
                path,
                format!("line {line}: {} columns, the first row has {ncol}", r.len()),
            ));
        }
        let bad = mask.is_some_and(|m| r[m] != 0.0) || is_valid.is_some_and(|k| r[k] == 0.0);
        flagged += bad as usize;
        let (u, v) = if bad { (f64::NAN, f64::NAN) } else { (r[iu], r[iv]) };
        pts.push((r[ix], r[iy], u, v));
    }
    let mut raw = grid_from_points(path, &pts)?;
    raw.flagged = flagged;
    Ok(raw)
}

/// The regular grid through scattered `(x, y, u, v)` points; every grid node must be present
/// exactly once.
fn grid_from_points(path: &Path, pts: &[(f64, f64, f64, f64)]) -> Result<RawGrid> {
    let axis = |vals: Vec<f64>| -> Vec<f64> {
        let mut v = vals;
        v.sort_by(f64::total_cmp);
        let span = (v[v.len() - 1] - v[0]).abs().max(1.0);
        let mut out: Vec<f64> = Vec::new();
        for x in v {
            if out.last().is_none_or(|&l| (x - l).abs() > 1e-6 * span) {
                out.push(x);
            }
        }
        out
    };
    if pts.iter().any(|p| !(p.0.is_finite() && p.1.is_finite())) {
        return Err(Error::dataset(path, "a vector position is not a finite number"));
    }
    let xs = axis(pts.iter().map(|p| p.0).collect());
    let ys = axis(pts.iter().map(|p| p.1).collect());
    let (nx, ny) = (xs.len(), ys.len());
    if nx < 2 || ny < 2 {
        return Err(Error::dataset(
            path,
            format!("{nx}×{ny} distinct positions: a field needs at least 2×2"),
        ));
    }
    if nx * ny != pts.len() {
        return Err(Error::dataset(
            path,
            format!("{} vectors are not a regular grid ({nx} x positions × {ny} y positions)", pts.len()),
        ));
    }
    let index = |axis: &[f64], x: f64| -> usize {
        let i = axis.partition_point(|&a| a < x);
        if i < axis.len() && (i == 0 || (axis[i] - x).abs() <= (axis[i - 1] - x).abs()) {
            i
        } else {
            i - 1
        }
    };
    let mut u = Array2::from_elem((ny, nx), f64::NAN);
    let mut v = Array2::from_elem((ny, nx), f64::NAN);
    let mut seen = Array2::from_elem((ny, nx), false);
    for &(x, y, pu, pv) in pts {
        let (i, j) = (index(&ys, y), index(&xs, x));
        if seen[[i, j]] {
            return Err(Error::dataset(path, format!("two vectors at x = {x}, y = {y}")));
        }
        seen[[i, j]] = true;
        u[[i, j]] = pu;
        v[[i, j]] = pv;
    }
    check_uniform(path, "x", &xs)?;
    check_uniform(path, "y", &ys)?;
    Ok(RawGrid { xs, ys, u, v, flagged: 0 })
}

/// PIV grids are uniform; a non-uniform one is read as well (bilinear per cell) but a spacing
/// of zero would divide by zero.
fn check_uniform(path: &Path, name: &str, axis: &[f64]) -> Result<()> {
    if axis.windows(2).any(|w| !(w[1] > w[0])) {
        return Err(Error::dataset(path, format!("{name} positions do not increase")));
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// MATLAB level 5 / 7 files.

/// A variable of a MAT file.
#[derive(Debug, Clone)]
pub enum MatValue {
    /// A real numeric or logical array: dimensions and the data in column-major order.
    Numeric {
        /// MATLAB's dimensions (at least two).
        dims: Vec<usize>,
        /// The values, first index fastest.
        data: Vec<f64>,
    },
    /// A cell array: dimensions and the cells in column-major order.
    Cell {
        /// MATLAB's dimensions.
        dims: Vec<usize>,
        /// The cells.
        items: Vec<MatValue>,
    },
    /// A structure (first element of a struct array): field names and values.
    Struct(Vec<(String, MatValue)>),
    /// Text, complex, sparse, objects and empty values: kept only by name.
    Other,
}

/// The named variables of a MATLAB level-5 or level-7 `.mat` file.
pub fn read_mat(path: &Path) -> Result<Vec<(String, MatValue)>> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    parse_mat(path, &bytes)
}

fn parse_mat(path: &Path, bytes: &[u8]) -> Result<Vec<(String, MatValue)>> {
    let bad = |why: String| Error::dataset(path, format!("MAT file: {why}"));
    if bytes.len() >= 8 && &bytes[..8] == b"\x89HDF\r\n\x1a\n"
        || bytes.len() > 520 && &bytes[512..520] == b"\x89HDF\r\n\x1a\n"
    {
        return Err(v73(path));
    }
    if bytes.len() < 128 {
        return Err(bad(format!("{} bytes, shorter than the 128-byte header", bytes.len())));
    }
    let header = String::from_utf8_lossy(&bytes[..116]);
    if header.contains("MATLAB 7.3") {
        return Err(v73(path));
    }
    if bytes[..4].contains(&0) {
        return Err(bad("a level-4 MAT file (or not a MAT file): save with -v7 or -v6".into()));
    }
    let le = match &bytes[126..128] {
        b"IM" => true,
        b"MI" => false,
        _ => return Err(bad("no endian indicator in the header: not a MATLAB level-5 file".into())),
    };
    let mut out = Vec::new();
    let mut r = Reader { b: &bytes[128..], pos: 0, le, path };
    while r.pos + 8 <= r.b.len() {
        let (ty, data) = r.element()?;
        let value = match ty {
            MI_COMPRESSED => {
                let raw = inflate(data).map_err(|e| bad(format!("compressed variable: {e}")))?;
                let mut inner = Reader { b: &raw, pos: 0, le, path };
                let (ty, data) = inner.element()?;
                if ty != MI_MATRIX {
                    continue;
                }
                parse_matrix(path, data, le)?
            }
            MI_MATRIX => parse_matrix(path, data, le)?,
            _ => continue,
        };
        out.push(value);
    }
    Ok(out)
}

fn v73(path: &Path) -> Error {
    Error::dataset(
        path,
        "a MATLAB 7.3 (HDF5) MAT file is not supported: save it with `save(file, '-v7')` \
         (PIVlab: File > Save > MAT file writes level 7) or export the vectors as text",
    )
}

const MI_INT8: u32 = 1;
const MI_INT32: u32 = 5;
const MI_MATRIX: u32 = 14;
const MI_COMPRESSED: u32 = 15;

fn inflate(data: &[u8]) -> std::result::Result<Vec<u8>, String> {
    use std::io::Read;
    let mut out = Vec::new();
    flate2::read::ZlibDecoder::new(data).read_to_end(&mut out).map_err(|e| e.to_string())?;
    Ok(out)
}

struct Reader<'a> {
    b: &'a [u8],
    pos: usize,
    le: bool,
    path: &'a Path,
}

impl<'a> Reader<'a> {
    fn u32_at(&self, at: usize) -> u32 {
        let a = [self.b[at], self.b[at + 1], self.b[at + 2], self.b[at + 3]];
        if self.le {
            u32::from_le_bytes(a)
        } else {
            u32::from_be_bytes(a)
        }
    }

    /// The next data element: its type and data (small elements packed into the tag included).
    fn element(&mut self) -> Result<(u32, &'a [u8])> {
        let bad = |why: &str| Error::dataset(PathBuf::from(self.path), format!("MAT file: {why}"));
        if self.pos + 8 > self.b.len() {
            return Err(bad("truncated data element tag"));
        }
        let first = self.u32_at(self.pos);
        if first >> 16 != 0 {
            // Small data element: size in the upper half, type in the lower, data in 4 bytes.
            let (ty, n) = (first & 0xffff, (first >> 16) as usize);
            if n > 4 {
                return Err(bad("small data element longer than 4 bytes"));
            }
            let data = &self.b[self.pos + 4..self.pos + 4 + n];
            self.pos += 8;
            return Ok((ty, data));
        }
        let n = self.u32_at(self.pos + 4) as usize;
        let start = self.pos + 8;
        if start + n > self.b.len() {
            return Err(bad("data element runs past the end of the file"));
        }
        let data = &self.b[start..start + n];
        // Elements are padded to 8 bytes, compressed ones are not.
        self.pos = if first == MI_COMPRESSED { start + n } else { start + n.div_ceil(8) * 8 };
        Ok((first, data))
    }
}

/// Numbers of a numeric data element as f64.
fn numbers(path: &Path, ty: u32, d: &[u8], le: bool) -> Result<Vec<f64>> {
    macro_rules! conv {
        ($t:ty, $n:expr) => {
            d.chunks_exact($n)
                .map(|c| {
                    let a: [u8; $n] = c.try_into().expect("chunk size");
                    (if le { <$t>::from_le_bytes(a) } else { <$t>::from_be_bytes(a) }) as f64
                })
                .collect()
        };
    }
    Ok(match ty {
        1 => d.iter().map(|&x| x as i8 as f64).collect(),
        2 => d.iter().map(|&x| x as f64).collect(),
        3 => conv!(i16, 2),
        4 => conv!(u16, 2),
        5 => conv!(i32, 4),
        6 => conv!(u32, 4),
        7 => conv!(f32, 4),
        9 => conv!(f64, 8),
        12 => conv!(i64, 8),
        13 => conv!(u64, 8),
        other => return Err(Error::dataset(path, format!("MAT file: numeric data of element type {other}"))),
    })
}

/// One miMATRIX element: `(name, value)`.
fn parse_matrix(path: &Path, data: &[u8], le: bool) -> Result<(String, MatValue)> {
    if data.is_empty() {
        return Ok((String::new(), MatValue::Other));
    }
    let bad = |why: String| Error::dataset(path, format!("MAT file: {why}"));
    let mut r = Reader { b: data, pos: 0, le, path };
    let (_, flags) = r.element()?;
    if flags.len() < 8 {
        return Err(bad("array flags shorter than 8 bytes".into()));
    }
    let f0 = if le {
        u32::from_le_bytes(flags[..4].try_into().expect("4"))
    } else {
        u32::from_be_bytes(flags[..4].try_into().expect("4"))
    };
    let class = f0 & 0xff;
    let complex = f0 & 0x800 != 0;
    let (dty, dims) = r.element()?;
    if dty != MI_INT32 {
        return Err(bad(format!("dimensions of element type {dty}")));
    }
    let dims: Vec<usize> =
        numbers(path, MI_INT32, dims, le)?.into_iter().map(|x| x.max(0.0) as usize).collect();
    let (nty, name) = r.element()?;
    let name =
        if nty == MI_INT8 || nty == 2 { String::from_utf8_lossy(name).into_owned() } else { String::new() };
    let count: usize = dims.iter().product();
    let value = match class {
        // Cell array: every cell a miMATRIX.
        1 => {
            let mut items = Vec::with_capacity(count);
            for _ in 0..count {
                let (ty, d) = r.element()?;
                items.push(if ty == MI_MATRIX { parse_matrix(path, d, le)?.1 } else { MatValue::Other });
            }
            MatValue::Cell { dims, items }
        }
        // Struct: field-name length, names, then the fields of each element.
        2 => {
            let (_, len) = r.element()?;
            let len = numbers(path, MI_INT32, len, le)?.first().copied().unwrap_or(0.0) as usize;
            let (_, names) = r.element()?;
            let names: Vec<String> = if len == 0 {
                Vec::new()
            } else {
                names
                    .chunks(len)
                    .map(|c| String::from_utf8_lossy(c).trim_end_matches('\0').to_string())
                    .collect()
            };
            let mut fields = Vec::new();
            for el in 0..count.max(1) {
                for n in &names {
                    if r.pos + 8 > r.b.len() {
                        break;
                    }
                    let (ty, d) = r.element()?;
                    if el == 0 {
                        let v = if ty == MI_MATRIX { parse_matrix(path, d, le)?.1 } else { MatValue::Other };
                        fields.push((n.clone(), v));
                    }
                }
            }
            MatValue::Struct(fields)
        }
        // Numeric classes (double, single, integers); logical arrays are uint8 with a flag.
        6..=15 if !complex => {
            let (ty, d) = r.element()?;
            let data = numbers(path, ty, d, le)?;
            if data.len() != count {
                return Err(bad(format!("variable `{name}`: {} values for dimensions {dims:?}", data.len())));
            }
            MatValue::Numeric { dims, data }
        }
        _ => MatValue::Other,
    };
    Ok((name, value))
}

/// A 2-D real matrix `[row, col]` from a value, taking frame `frame` of a cell array.
fn matrix(path: &Path, name: &str, v: &MatValue, frame: usize) -> Result<Array2<f64>> {
    match v {
        MatValue::Numeric { dims, data } => {
            if dims.len() != 2 {
                return Err(Error::dataset(
                    path,
                    format!("`{name}` has dimensions {dims:?}, not a 2-D matrix"),
                ));
            }
            let (rows, cols) = (dims[0], dims[1]);
            // Column-major: element (i, j) at i + j·rows.
            Ok(Array2::from_shape_fn((rows, cols), |(i, j)| data[i + j * rows]))
        }
        MatValue::Cell { items, .. } => {
            let n = items.len();
            let item = items.get(frame).ok_or_else(|| {
                Error::param("frame", format!("{frame}: `{name}` in {} holds {n} frame(s)", path.display()))
            })?;
            matrix(path, name, item, 0)
        }
        _ => Err(Error::dataset(path, format!("`{name}` is not a real numeric matrix or a cell of them"))),
    }
}

/// Variables by name, looking into structs (a PIVlab session keeps the results in fields).
fn lookup<'a>(vars: &'a [(String, MatValue)], name: &str) -> Option<&'a MatValue> {
    for (n, v) in vars {
        if n == name {
            return Some(v);
        }
    }
    for (_, v) in vars {
        if let MatValue::Struct(fields) = v {
            if let Some(found) = lookup(fields, name) {
                return Some(found);
            }
        }
    }
    None
}

fn read_pivlab(path: &Path, bytes: &[u8], opts: &ImportOptions) -> Result<RawGrid> {
    let vars = parse_mat(path, bytes)?;
    let kind = opts.pivlab_vectors.as_str();
    if !["original", "filtered", "smoothed"].contains(&kind) {
        return Err(Error::param(
            "pivlab_vectors",
            format!("`{kind}` is not one of original, filtered, smoothed"),
        ));
    }
    let get = |name: &str| -> Result<Array2<f64>> {
        let v = lookup(&vars, name).ok_or_else(|| {
            let have: Vec<&str> = vars.iter().map(|(n, _)| n.as_str()).collect();
            Error::dataset(path, format!("no variable `{name}` (PIVlab export); the file holds {have:?}"))
        })?;
        matrix(path, name, v, opts.frame)
    };
    let (x, y) = (get("x")?, get("y")?);
    let (u, v) = (get(&format!("u_{kind}"))?, get(&format!("v_{kind}"))?);
    let dim = x.dim();
    for (n, a) in [("y", &y), ("u", &u), ("v", &v)] {
        if a.dim() != dim {
            return Err(Error::dataset(path, format!("`{n}` is {:?} but `x` is {dim:?}", a.dim())));
        }
    }
    let pts: Vec<(f64, f64, f64, f64)> =
        ndarray::Zip::from(&x).and(&y).and(&u).and(&v).fold(Vec::new(), |mut acc, &a, &b, &c, &d| {
            acc.push((a, b, c, d));
            acc
        });
    grid_from_points(path, &pts)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A MAT level-5 file written byte by byte from the format's description: the variables
    /// as cells of one double matrix each (PIVlab's export layout), optionally compressed.
    fn mat_file(vars: &[(&str, usize, usize, Vec<f64>)], compress: bool) -> Vec<u8> {
        let mut out = vec![b' '; 116];
        out[..20].copy_from_slice(b"MATLAB 5.0 MAT-file,");
        out.extend_from_slice(&[0; 8]);
        out.extend_from_slice(&0x0100u16.to_le_bytes());
        out.extend_from_slice(b"IM");
        let el = |ty: u32, data: &[u8]| -> Vec<u8> {
            let mut e = ty.to_le_bytes().to_vec();
            e.extend_from_slice(&(data.len() as u32).to_le_bytes());
            e.extend_from_slice(data);
            while e.len() % 8 != 0 {
                e.push(0);
            }
            e
        };
        let matrix = |class: u32, rows: usize, cols: usize, name: &str, body: Vec<u8>| -> Vec<u8> {
            let mut m = el(6, &[class.to_le_bytes(), 0u32.to_le_bytes()].concat());
            m.extend(el(5, &[(rows as i32).to_le_bytes(), (cols as i32).to_le_bytes()].concat()));
            m.extend(el(1, name.as_bytes()));
            m.extend(body);
            el(14, &m)
        };
        for (name, rows, cols, data) in vars {
            let bytes: Vec<u8> = data.iter().flat_map(|x| x.to_le_bytes()).collect();
            let inner = matrix(6, *rows, *cols, "", el(9, &bytes));
            let cell = matrix(1, 1, 1, name, inner);
            if compress {
                use std::io::Write;
                let mut z = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::default());
                z.write_all(&cell).unwrap();
                let z = z.finish().unwrap();
                out.extend_from_slice(&15u32.to_le_bytes());
                out.extend_from_slice(&(z.len() as u32).to_le_bytes());
                out.extend(z);
            } else {
                out.extend(cell);
            }
        }
        out
    }

    /// A field w = (a·u + b, c·v + d) (pixels) sampled on a PIV grid; linear, so bilinear
    /// resampling reproduces it exactly inside the grid.
    fn linear_w(u: f64, v: f64) -> (f64, f64) {
        (0.01 * u + 0.2, -0.02 * v + 0.5)
    }

    #[test]
    fn pivlab_mat_maps_to_the_contract_and_resamples_a_linear_field_exactly() {
        // 1-based MATLAB positions every 8 px from 9 (0-based pixel 8).
        let (rows, cols) = (5usize, 7usize);
        let mut x = vec![0.0; rows * cols];
        let mut y = x.clone();
        let mut u = x.clone();
        let mut v = x.clone();
        for j in 0..cols {
            for i in 0..rows {
                let k = i + j * rows;
                x[k] = 9.0 + 8.0 * j as f64;
                y[k] = 9.0 + 8.0 * i as f64;
                (u[k], v[k]) = linear_w(x[k] - 1.0, y[k] - 1.0);
            }
        }
        for compress in [false, true] {
            let bytes = mat_file(
                &[
                    ("x", rows, cols, x.clone()),
                    ("y", rows, cols, y.clone()),
                    ("u_original", rows, cols, u.clone()),
                    ("v_original", rows, cols, v.clone()),
                ],
                compress,
            );
            let dir = tempfile::tempdir().unwrap();
            let p = dir.path().join("PIVlab.mat");
            std::fs::write(&p, bytes).unwrap();
            let w = read_displacement(&p, 48, 64, &ImportOptions::default()).unwrap();
            for (vv, uu) in [(8usize, 8usize), (20, 33), (40, 56), (13, 17)] {
                let (eu, ev) = linear_w(uu as f64, vv as f64);
                assert!((w[[vv, uu, 0]] as f64 - eu).abs() < 1e-5, "{compress} {uu},{vv}");
                assert!((w[[vv, uu, 1]] as f64 - ev).abs() < 1e-5, "{compress} {uu},{vv}");
            }
            // Beyond the grid (pixel 0, row 47): the nearest edge vector.
            let (eu, ev) = linear_w(8.0, 40.0);
            assert!((w[[47, 0, 0]] as f64 - eu).abs() < 1e-5 && (w[[47, 0, 1]] as f64 - ev).abs() < 1e-5);
            let opts = ImportOptions { outside: Outside::Nan, ..Default::default() };
            assert!(read_displacement(&p, 48, 64, &opts).unwrap()[[0, 0, 0]].is_nan());
        }
    }

    #[test]
    fn openpiv_and_davis_text_flip_upward_axes() {
        let dir = tempfile::tempdir().unwrap();
        // The field w_v = 0.5 + 0.01·row (down) written as OpenPIV after transform_coordinates:
        // y mirrored within the grid, v = −w_v.
        let mut s = String::from("# x y u v flags mask\n");
        for (ky, row) in [4.0, 12.0, 20.0].iter().enumerate() {
            let y_up = 4.0 + 20.0 - row;
            for col in [4.0, 12.0, 20.0, 28.0] {
                let m = if ky == 1 && col == 12.0 { 1 } else { 0 };
                s += &format!("{col}\t{y_up}\t{}\t{}\t0\t{m}\n", 0.1, -(0.5 + 0.01 * row));
            }
        }
        let p = dir.path().join("field.txt");
        std::fs::write(&p, s).unwrap();
        let g = read_vectors(&p, 32, &ImportOptions::default()).unwrap();
        assert_eq!(g.source, Source::Openpiv);
        assert_eq!(g.v_px, vec![4.0, 12.0, 20.0]);
        assert_eq!(g.flagged, 1);
        assert!((g.w_px[[2, 0, 1]] - 0.7).abs() < 1e-12 && (g.w_px[[0, 3, 0]] - 0.1).abs() < 1e-12);
        assert!(g.w_px[[1, 1, 0]].is_nan());
        // DaVis: y up from the bottom row of a 32-row image, Vy = −w_v.
        let mut s = String::from(
            "#DaVis 10.2 2D-vector 4 3 \"\" \"px\" \"\" \"px\" \"displacement\" \"px\"\nx y Vx Vy\n",
        );
        for row in [4.0, 12.0, 20.0] {
            for col in [4.0, 12.0, 20.0, 28.0] {
                s += &format!("{col} {} 0.1 {}\n", 31.0 - row, -(0.5 + 0.01 * row));
            }
        }
        let p = dir.path().join("B0001.txt");
        std::fs::write(&p, s).unwrap();
        let g = read_vectors(&p, 32, &ImportOptions::default()).unwrap();
        assert_eq!(g.source, Source::Davis);
        assert_eq!(g.v_px, vec![4.0, 12.0, 20.0]);
        assert!((g.w_px[[2, 0, 1]] - 0.7).abs() < 1e-12);
    }

    #[test]
    fn bad_files_name_the_problem() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.mat");
        let mut hdf = vec![0u8; 600];
        hdf[..116].fill(b' ');
        hdf[..10].copy_from_slice(b"MATLAB 7.3");
        hdf[512..520].copy_from_slice(b"\x89HDF\r\n\x1a\n");
        std::fs::write(&p, &hdf).unwrap();
        let e = read_displacement(&p, 32, 32, &ImportOptions::default()).unwrap_err().to_string();
        assert!(e.contains("7.3") && e.contains("a.mat"), "{e}");
        let p = dir.path().join("b.txt");
        std::fs::write(&p, "1 2 3 4\n1 2 3\n").unwrap();
        let e = read_displacement(&p, 32, 32, &ImportOptions::default()).unwrap_err().to_string();
        assert!(e.contains("line 2"), "{e}");
        std::fs::write(&p, "0 0 1 1\n8 0 1 1\n0 8 1 1\n").unwrap();
        let e = read_displacement(&p, 32, 32, &ImportOptions::default()).unwrap_err().to_string();
        assert!(e.contains("regular grid"), "{e}");
        let p = dir.path().join("c.vc7");
        std::fs::write(&p, "x").unwrap();
        assert!(read_displacement(&p, 32, 32, &ImportOptions::default())
            .unwrap_err()
            .to_string()
            .contains("text"));
    }
}
