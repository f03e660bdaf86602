//! The displacement of one image pair: a random-dot background seen through a uniform shift.
//!
//! The flow image is rendered with every pixel seeing the background `(0.35, −0.6)` px away
//! (`I_flow(p) = I_ref(p − w_ray)`, docs/dataset.md section 2), so the texture moves by exactly
//! that much and `gsis::flow::displacement` must return it everywhere. Run with
//! `cargo run --release --example flow_of_two_images`.

use gsis::flow::{displacement, Method};
use gsis::simulate::background::{to_counts, DotBackground, DotPattern};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let (w, h) = (320, 240);
    let shift_px = [0.35, -0.6];
    let pattern = DotPattern::default();
    let bg = DotBackground::new(w, h, 8.0, &pattern, 7);
    let reference = to_counts(&bg.render(w, h, |_, _| [0.0, 0.0]), &pattern, 1);
    let flow = to_counts(&bg.render(w, h, |_, _| shift_px), &pattern, 2);

    // (H, W, 2): w_u and w_v in pixels, content at q of the reference is at q + w(q).
    let d = displacement(reference.view(), flow.view(), &Method::default())?;

    // Away from the border, where the windows see the whole pattern.
    let inner = d.slice(ndarray::s![24..h - 24, 24..w - 24, ..]);
    let n = (inner.len() / 2) as f64;
    let mean = [
        inner.index_axis(ndarray::Axis(2), 0).sum() as f64 / n,
        inner.index_axis(ndarray::Axis(2), 1).sum() as f64 / n,
    ];
    let worst =
        inner.indexed_iter().map(|((_, _, c), &x)| (x as f64 - shift_px[c]).abs()).fold(0.0, f64::max);
    println!("applied shift ({:+.4}, {:+.4}) px", shift_px[0], shift_px[1]);
    println!("measured mean ({:+.4}, {:+.4}) px, largest error {worst:.4} px", mean[0], mean[1]);
    if worst > 0.01 {
        return Err(format!("the displacement is off by {worst:.4} px (more than 0.01 px)").into());
    }
    Ok(())
}
