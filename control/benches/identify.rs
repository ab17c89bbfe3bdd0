//! Identification on long records, one core: the H1 frequency-response estimate of
//! a 1 M-sample sine sweep (000 §2.3.1 at 5 kHz: 200 s), the 6th-order fit to it,
//! and the P-I least squares of 000 §2.3.2 with Table 1's ten thresholds on 1 M
//! samples. Targets: 200 ms each for the estimate and the least squares.

use std::f64::consts::PI;
use std::hint::black_box;
use std::time::Duration;

use control::hysteresis::PrandtlIshlinskii;
use control::identify::{DynamicsFitConfig, fit_frequency_response, pi_least_squares};
use control::metrics::h1_estimate;
use control::plants;
use control::reference::{Reference, Sweep, SweepLaw};
use criterion::Criterion;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

const N: usize = 1_000_000;
const SEGMENT_LEN: usize = 16384;

fn noise(n: usize, sigma: f64, seed: u64) -> Vec<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let d = Normal::new(0.0, sigma).unwrap();
    (0..n).map(|_| d.sample(&mut rng)).collect()
}

fn bench(c: &mut Criterion) {
    let g = plants::ming2018_repaired();
    let ts = g.ts_s();
    // 0.1-500 Hz at 200 mV over the first 196.7 s, then one segment at rest.
    let sweep = Sweep::new(
        0.1,
        500.0,
        (N - SEGMENT_LEN) as f64 * ts,
        0.2,
        0.0,
        SweepLaw::Logarithmic,
    )
    .unwrap();
    let u = Reference::Sweep(sweep).samples(ts, N);
    let y: Vec<f64> = g
        .dlsim(&u)
        .iter()
        .zip(noise(N, 0.001, 1))
        .map(|(a, b)| a + b)
        .collect();

    let mut group = c.benchmark_group("identify");
    group.sample_size(10);
    group.measurement_time(Duration::from_secs(10));
    group.bench_function("h1_estimate_1m_samples", |b| {
        b.iter(|| black_box(h1_estimate(&u, &y, 1.0 / ts, SEGMENT_LEN).unwrap()))
    });
    let frf = h1_estimate(&u, &y, 1.0 / ts, SEGMENT_LEN).unwrap();
    let config = DynamicsFitConfig::new(ts, 6, 1, 0, 1.0, 500.0, 0.5).unwrap();
    group.bench_function("fit_6th_order_1_to_500_hz", |b| {
        b.iter(|| black_box(fit_frequency_response(&frf, &config).unwrap()))
    });

    // 000's identification input u = 5 sin(0.2πt) V at 5 kHz: 20 periods.
    let table1 = PrandtlIshlinskii::ming2018_table1();
    let u_pi: Vec<f64> = (0..N)
        .map(|k| 5.0 * (0.2 * PI * k as f64 * ts).sin())
        .collect();
    let y_pi: Vec<f64> = table1
        .evaluate(&u_pi)
        .iter()
        .zip(noise(N, 0.01, 2))
        .map(|(a, b)| a + b)
        .collect();
    group.bench_function("pi_least_squares_1m_samples_10_thresholds", |b| {
        b.iter(|| black_box(pi_least_squares(&u_pi, &y_pi, table1.thresholds()).unwrap()))
    });
    group.finish();
}

fn main() {
    let mut c = Criterion::default().configure_from_args();
    bench(&mut c);
    c.final_summary();
}
