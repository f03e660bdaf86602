//! The least work any Farnebäck chain must do for one `lab-pipe` frame, timed on one thread:
//! decoding a camera's two PNGs, one polynomial expansion of a 640×480 image, and the cheapest
//! Farnebäck there is (the original level only, one iteration, no warp, no smoothing), beside
//! the default Farnebäck (without the pixel-scale refinement the pipeline runs after it).
//! `flow_floor DATASET [REPS]` prints the medians (ms, wall, one thread
//! when run with `RAYON_NUM_THREADS=1`). It bounds what issue 7's point 3 (100× the peer chain,
//! about 20–30 ms a frame on two cores, as the host runs) leaves for everything else.

use std::path::Path;
use std::time::Instant;

use gsis::flow::filters::Plane;
use gsis::flow::poly::PolyBasis;
use gsis::flow::{FarnebackParams, Method, Reference};
use gsis::io::image::read_luminance;

fn median_ms(reps: usize, mut f: impl FnMut()) -> f64 {
    f();
    let mut t: Vec<f64> = (0..reps)
        .map(|_| {
            let s = Instant::now();
            f();
            s.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    t.sort_by(f64::total_cmp);
    t[t.len() / 2]
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let ds = Path::new(args.get(1).ok_or("usage: flow_floor DATASET [REPS]")?);
    let reps: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(11);
    let (ref_png, flow_png) = (ds.join("cam1/reference.png"), ds.join("cam1/frame_0001.png"));
    let decode_ms = median_ms(reps, || {
        read_luminance(&ref_png).expect("reference");
        read_luminance(&flow_png).expect("frame");
    });
    let a = read_luminance(&ref_png)?;
    let b = read_luminance(&flow_png)?;
    let (h, w) = a.dim();
    let plane = Plane { w, h, data: b.iter().copied().collect() };
    let basis = PolyBasis::new(7, 1.5);
    let mut hz = Vec::new();
    let mut coeffs = vec![[0.0f32; 5]; w * h];
    let expand_ms = median_ms(reps, || basis.expand_into(&plane, &mut hz, &mut coeffs));
    let cheapest = Method::Farneback(FarnebackParams {
        levels: 0,
        iterations: 1,
        warp: false,
        flow_smooth_px: 0.0,
        final_smooth_px: 0.0,
        ..FarnebackParams::default()
    });
    let r = Reference::new(a.view(), &cheapest)?;
    let cheapest_ms = median_ms(reps, || {
        r.displacement(b.view()).expect("cheapest");
    });
    let r = Reference::new(a.view(), &Method::default())?;
    let default_ms = median_ms(reps, || {
        r.displacement(b.view()).expect("default");
    });
    println!(
        "{w}x{h}: decode_two_png_ms {decode_ms:.2} expand_one_ms {expand_ms:.2} \
         cheapest_farneback_pair_ms {cheapest_ms:.2} default_farneback_pair_ms {default_ms:.2}"
    );
    Ok(())
}
