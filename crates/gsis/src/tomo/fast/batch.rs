//! Runs of warm-started TV slices, [`LANES`] runs at a time in lockstep: step `i` of every run
//! of a group is solved together by [`super::lanes::pdhg_lanes`], each run's slice from that
//! run's slice `i − 1`, so every slice sees exactly what it would see alone.

use ndarray::{ArrayView2, ArrayView3, ArrayViewMut3, Axis};

use super::lanes::{pdhg_lanes, Lane, LANES};
use crate::tomo::pdhg::Work;
use crate::tomo::projector::{Projector, Support};
use crate::tomo::regularised::{
    hull_threshold, slice_data, view_weights, visual_hull, warm_start, SliceData, TvParams,
};
use crate::tomo::Result;
use crate::tomo::{check_sino, tv_slice_into, wedge, Geometry};

/// One run of slices: where its results go and its sinograms (ρ*, kg/m², `(len, views, bins)`).
pub(in crate::tomo) type Run<'a> = (ArrayViewMut3<'a, f32>, ArrayView3<'a, f32>);

/// A run's state between two steps.
struct RunState {
    /// The TV weight relative to the largest projection that the run's last slice ended with.
    lambda_rel: f64,
    /// The solver's data of this step's slice (kg/m³·mm, plume positive).
    b: Vec<f32>,
    /// This step's slice as solved (plume positive).
    x: Vec<f32>,
    /// This step's slice once prepared, where it has anything to solve.
    ready: Option<Ready>,
}

/// A run's slice of this step, once prepared: what is left is the solve.
struct Ready {
    support: Support,
    sign: f64,
    bmax: f64,
    lambda: f32,
}

/// Every slice of up to [`LANES`] runs: the first of each from a cold start (coarse to fine,
/// λ by the discrepancy rule, as [`crate::tomo::reconstruct_batch`] does it alone), then each
/// following step of all runs together in lanes. `ext`: the wedge-filled projector, if any;
/// the solving projector (it, or `proj`) must have [`super::lanes::available`].
pub(in crate::tomo) fn tv_runs_in_lanes(
    proj: &Projector,
    ext: Option<&Projector>,
    geom: &Geometry,
    p: &TvParams,
    runs: &mut [Run],
) -> Result<()> {
    debug_assert!(runs.len() <= LANES);
    let solver = ext.unwrap_or(proj);
    let sg = solver.geometry();
    let (n, views) = (sg.n, sg.views());
    let measured = geom.views().clamp(1, views);
    let view_w = view_weights(views, measured, p);
    let mut work = Work { skip_residual: true, ..Work::default() };
    let mut states = Vec::with_capacity(runs.len());
    for (dst, src) in runs.iter_mut() {
        let s = src.index_axis(Axis(0), 0);
        check_sino(&s, geom)?;
        let mut first = dst.index_axis_mut(Axis(0), 0);
        let first = first.as_slice_mut().expect("slices of a standard-layout stack are contiguous");
        let report = tv_slice_into(proj, ext, s, p, None, first, &mut work)?;
        let lambda_rel = if report.lambda_rel > 0.0 { report.lambda_rel } else { p.lambda_rel };
        states.push(RunState { lambda_rel, b: Vec::new(), x: vec![0.0; n * n], ready: None });
    }
    let steps = runs.iter().map(|(_, src)| src.len_of(Axis(0))).max().unwrap_or(0);
    for iz in 1..steps {
        for ((dst, src), st) in runs.iter_mut().zip(states.iter_mut()) {
            st.ready = None;
            if iz >= src.len_of(Axis(0)) {
                continue;
            }
            let s = src.index_axis(Axis(0), iz);
            check_sino(&s, geom)?;
            let filled;
            let sino = match ext {
                Some(_) => {
                    filled = wedge::fill_sinogram_by(s, &geom.angles_deg, p.fill_gap_deg, p.fill_mode);
                    filled.view()
                }
                None => s,
            };
            let (before, mut rest) = dst.view_mut().split_at(Axis(0), iz);
            let mut cur = rest.index_axis_mut(Axis(0), 0);
            let out = cur.as_slice_mut().expect("slices of a standard-layout stack are contiguous");
            let prev = before.index_axis(Axis(0), iz - 1);
            st.ready = prepare(solver, sino, p, st, measured, prev, out);
        }
        let mut lanes: Vec<Lane> = states
            .iter_mut()
            .filter_map(|RunState { b, x, ready, .. }| {
                ready.as_ref().map(|rd| Lane { support: &rd.support, b, x, lambda: rd.lambda })
            })
            .collect();
        pdhg_lanes(solver, &mut lanes, p.warm_iterations, p, &view_w, &mut work);
        drop(lanes);
        for ((dst, _), st) in runs.iter_mut().zip(&mut states) {
            let Some(rd) = &st.ready else { continue };
            let mut cur = dst.index_axis_mut(Axis(0), iz);
            let out = cur.as_slice_mut().expect("contiguous");
            let s = rd.sign as f32;
            for (o, &v) in out.iter_mut().zip(&st.x) {
                *o = v * s;
            }
            st.lambda_rel = rd.lambda as f64 / rd.bmax;
        }
    }
    Ok(())
}

/// One warm slice made ready as [`crate::tomo::regularised::reconstruct_tv_into`] makes it with `init`
/// = `prev`: `None` where nothing is left to solve (`out` then holds the result already).
fn prepare(
    solver: &Projector,
    sino: ArrayView2<f32>,
    p: &TvParams,
    st: &mut RunState,
    measured: usize,
    prev: ArrayView2<f32>,
    out: &mut [f32],
) -> Option<Ready> {
    let g = solver.geometry();
    let SliceData { noise, sign, bmax } = slice_data(sino, p, measured, &mut st.b);
    out.fill(0.0);
    st.x.fill(0.0);
    if sign == 0.0 || !(bmax > 0.0) {
        return None;
    }
    let b = ArrayView2::from_shape((g.views(), g.bins), &st.b[..]).expect("shape");
    let support = visual_hull(solver, b, hull_threshold(p, bmax, noise * 1e3), p.hull_margin_px);
    if support.is_empty() {
        // What the single-slice path returns: its zero slice times the sign.
        let s = sign as f32;
        out.iter_mut().for_each(|o| *o = 0.0 * s);
        return None;
    }
    warm_start(&support, prev, sign, &mut st.x);
    Some(Ready { support, sign, bmax, lambda: (st.lambda_rel * bmax) as f32 })
}
