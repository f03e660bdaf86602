//! Time of one 640×480 pair: the default method, Farneback at OpenCV's parameters, DIC.
//! `RAYON_NUM_THREADS=2 cargo bench -p gsis --bench flow` (and =1 for single-thread).

use criterion::{criterion_group, criterion_main, Criterion};
use gsis::flow::{displacement, DicParams, FarnebackParams, Method};
use gsis::simulate::background::DotPattern;
use gsis::simulate::flow_cases::{render_pair, Field};

fn bench(c: &mut Criterion) {
    let pair = render_pair(Field::Jet { peak_px: 2.0, sigma_px: 24.0 }, 640, 480, &DotPattern::default(), 7);
    let mut g = c.benchmark_group("flow_640x480");
    g.sample_size(10);
    for (name, m) in [
        ("default", Method::default()),
        ("farneback_opencv_params", Method::Farneback(FarnebackParams::opencv())),
        ("dic", Method::Dic(DicParams::default())),
    ] {
        g.bench_function(name, |b| {
            b.iter(|| displacement(pair.reference.view(), pair.flow.view(), &m).unwrap())
        });
    }
    // The pipeline's per-frame cost: the reference prepared once per camera.
    let prepared = gsis::flow::Reference::new(pair.reference.view(), &Method::default()).unwrap();
    g.bench_function("default_prepared_reference", |b| {
        b.iter(|| prepared.displacement(pair.flow.view()).unwrap())
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
