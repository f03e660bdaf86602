use gsis::flow::*;
use gsis::io::image::read_luminance;
use gsis::io::npy::read_npy;
use gsis::poisson::*;
use std::path::Path;
fn stats(name: &str, rho: &ndarray::Array2<f32>, truth: &ndarray::Array2<f32>) {
    let row: Vec<f32> = (100..540).map(|u| rho[[240, u]]).collect();
    let m = row.iter().sum::<f32>() / row.len() as f32;
    let sd = (row.iter().map(|x| (x - m) * (x - m)).sum::<f32>() / row.len() as f32).sqrt();
    println!("{name}: pnrms {:.4} centre mean {:.5} std {:.5}", peak_normalised_rms(rho.view(), truth.view()), m, sd);
}
fn main() {
    let d = Path::new("data/lab-pipe-independent");
    let truth = read_npy(&d.join("truth/frame_0001/cam0/line_integral.npy")).unwrap().into_dimensionality::<ndarray::Ix2>().unwrap();
    let c = 0.003636525284142692;
    let r = read_luminance(&d.join("cam0/reference.png")).unwrap();
    let f = read_luminance(&d.join("cam0/frame_0001.png")).unwrap();
    for m in ["farneback", "dic"] {
        let m: Method = m.parse().unwrap();
        let w = displacement(r.view(), f.view(), &m).unwrap();
        let rho1 = line_integral(ray_from_measured(&w).view(), c, &PoissonParams::default()).unwrap();
        let mut wb = displacement(f.view(), r.view(), &m).unwrap();
        wb.mapv_inplace(|x| -x);
        let rho2 = line_integral(wb.view(), c, &PoissonParams::default()).unwrap();
        stats(&format!("{} forward", m.name()), &rho1, &truth);
        stats(&format!("{} backward", m.name()), &rho2, &truth);
        let avg = (&rho1 + &rho2) * 0.5;
        stats(&format!("{} average", m.name()), &avg, &truth);
    }
}
