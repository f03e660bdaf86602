//! Writes the standard 640×480 random-dot test pairs with their truth for the Python peers,
//! and times gsis on them: `flow_pairs write DIR` and `flow_pairs run DIR METHOD REPS`
//! (METHOD: default | default-prepared | opencv | opencv-linear | dic); `run` prints one JSON line per case and
//! writes `DIR/<case>/est_<METHOD>.npy`.

use std::path::Path;
use std::time::Instant;

use gsis::flow::{displacement, FarnebackParams, Interp, Method, Reference};
use gsis::io::npy::{read_npy, write_npy};
use gsis::simulate::background::DotPattern;
use gsis::simulate::flow_cases::{render_pair, Field};

fn cases() -> Vec<(&'static str, Field, DotPattern)> {
    let clean = DotPattern::default();
    let noisy = DotPattern { bits: 8, noise_rms_counts: 2.0, ..Default::default() };
    let t = |du_px, dv_px| Field::Translation { du_px, dv_px };
    vec![
        ("trans_0.5_0", t(0.5, 0.0), clean.clone()),
        ("trans_0.8_0.45", t(0.8, 0.45), clean.clone()),
        ("trans_1.3_-0.7", t(1.3, -0.7), clean.clone()),
        ("trans_2.6_1.7", t(2.6, 1.7), clean.clone()),
        ("trans_-4.1_2.3", t(-4.1, 2.3), clean.clone()),
        ("rot_0.1", Field::Rotation { deg: 0.1 }, clean.clone()),
        ("rot_0.5", Field::Rotation { deg: 0.5 }, clean.clone()),
        ("rot_1.0", Field::Rotation { deg: 1.0 }, clean.clone()),
        ("jet_2px_s24", Field::Jet { peak_px: 2.0, sigma_px: 24.0 }, clean.clone()),
        ("blob_2px_s30", Field::Blob { peak_px: 2.0, sigma_px: 30.0 }, clean.clone()),
        ("noisy8_trans_1.3_-0.7", t(1.3, -0.7), noisy.clone()),
        ("noisy8_jet_2px_s24", Field::Jet { peak_px: 2.0, sigma_px: 24.0 }, noisy.clone()),
    ]
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let dir = Path::new(args.get(2).ok_or("usage: flow_pairs write|run DIR [METHOD REPS]")?);
    match args[1].as_str() {
        "write" => {
            for (i, (name, field, pat)) in cases().into_iter().enumerate() {
                let p = render_pair(field, 640, 480, &pat, 1000 + i as u64);
                let d = dir.join(name);
                std::fs::create_dir_all(&d)?;
                write_npy(&d.join("reference.npy"), &p.reference)?;
                write_npy(&d.join("flow.npy"), &p.flow)?;
                write_npy(&d.join("w.npy"), &p.w)?;
                write_npy(&d.join("w_ray.npy"), &p.w_ray)?;
                gsis::io::image::write_png16(&d.join("reference.png"), &p.reference)?;
                gsis::io::image::write_png16(&d.join("flow.png"), &p.flow)?;
                println!("{name}");
            }
        }
        "run" => {
            let which = args.get(3).map(String::as_str).unwrap_or("default");
            let reps: usize = args.get(4).and_then(|s| s.parse().ok()).unwrap_or(5);
            // `default-prepared`: the default method with the reference prepared once per
            // pair outside the timing (`flow::Reference`), as the pipeline runs every frame.
            let method = match which {
                "default" | "default-prepared" => Method::default(),
                "opencv" => Method::Farneback(FarnebackParams::opencv()),
                "opencv-linear" => {
                    Method::Farneback(FarnebackParams { interp: Interp::Linear, ..FarnebackParams::opencv() })
                }
                other => other.parse()?,
            };
            for (name, _, _) in cases() {
                let d = dir.join(name);
                let a = read_npy(&d.join("reference.npy"))?.into_dimensionality::<ndarray::Ix2>()?;
                let b = read_npy(&d.join("flow.npy"))?.into_dimensionality::<ndarray::Ix2>()?;
                let mut times = Vec::new();
                let mut est = None;
                let prepared =
                    if which == "default-prepared" { Some(Reference::new(a.view(), &method)?) } else { None };
                for _ in 0..reps {
                    let t = Instant::now();
                    est = Some(match &prepared {
                        Some(r) => r.displacement(b.view())?,
                        None => displacement(a.view(), b.view(), &method)?,
                    });
                    times.push(t.elapsed().as_secs_f64() * 1e3);
                }
                times.sort_by(f64::total_cmp);
                write_npy(&d.join(format!("est_{which}.npy")), &est.expect("reps ≥ 1"))?;
                println!(
                    "{{\"case\": \"{name}\", \"method\": \"{which}\", \"median_ms\": {:.2}, \"min_ms\": {:.2}}}",
                    times[times.len() / 2],
                    times[0]
                );
            }
        }
        other => return Err(format!("unknown command {other}").into()),
    }
    Ok(())
}
