//! Per-sample cost of the simulated stage: `SimulatedStage` without extensions against
//! `HammersteinPlant` on 000's plant, with every extension, and `Model::simulate`.

use control::hysteresis::PrandtlIshlinskii;
use control::model::extra::parse_extra_physics;
use control::model::{
    DynamicsSpec, HysteresisSpec, InputSpec, MODEL_FORMAT, Model, ModelFile, OutputSpec,
};
use control::plants;
use control::scenario::{HammersteinPlant, Plant};
use control::stage::SimulatedStage;
use criterion::{Criterion, Throughput};
use std::hint::black_box;

const N: usize = 100_000;

/// Table 1's P-I and 000's repaired dynamics at 5 kHz.
fn model_000() -> Model {
    let g = plants::ming2018_repaired();
    let h = PrandtlIshlinskii::ming2018_table1();
    Model::new(ModelFile {
        format: MODEL_FORMAT.into(),
        sample_rate_hz: 5000.0,
        input: InputSpec {
            unit: "V".into(),
            min: 0.0,
            max: 10.0,
        },
        output: OutputSpec { unit: "V".into() },
        hysteresis: Some(HysteresisSpec::PrandtlIshlinskii {
            thresholds: h.thresholds().to_vec(),
            weights: h.weights().to_vec(),
        }),
        dynamics: DynamicsSpec::DiscreteStateSpace {
            a: g.a_flat().chunks(g.order()).map(<[f64]>::to_vec).collect(),
            b: g.b_flat().to_vec(),
            c: g.c_flat().to_vec(),
            d: g.d(),
        },
        extensions: vec![],
    })
    .expect("000's model validates")
}

fn run(plant: &mut impl Plant, u: &[f64]) -> f64 {
    plant.reset();
    let mut acc = 0.0;
    for &uk in u {
        acc += plant.measure();
        plant.apply(uk);
    }
    acc
}

fn bench(c: &mut Criterion) {
    let u: Vec<f64> = (0..N)
        .map(|k| 5.0 + 4.5 * (2.0 * std::f64::consts::PI * k as f64 / 5000.0).sin())
        .collect();
    let plain = model_000();
    let extra = parse_extra_physics(
        "input_saturation:min=0.2,max=9.8;slew_rate_limit:v_per_s=4000;input_delay:samples=2;\
         unmodeled_resonance:freq_hz=800,zeta=0.05,gain=0.02;creep:tau_s=0.5,gain=0.05;\
         creep:tau_s=20,gain=0.02;gain_error:factor=1.02;sensor_drift:um_per_s=0.01;\
         sensor_noise:rms=0.001,seed=3",
    )
    .expect("the extra physics parses");
    let full = plain
        .with_extra(&extra)
        .expect("the extra physics validates");
    let mut group = c.benchmark_group("stage");
    group.throughput(Throughput::Elements(N as u64));
    group.bench_function("hammerstein_plant_000", |b| {
        let mut p = HammersteinPlant::new(
            Some(PrandtlIshlinskii::ming2018_table1()),
            plants::ming2018_repaired(),
        );
        b.iter(|| black_box(run(&mut p, &u)))
    });
    group.bench_function("simulated_stage_000", |b| {
        let mut p = SimulatedStage::new(&plain);
        b.iter(|| black_box(run(&mut p, &u)))
    });
    group.bench_function("simulated_stage_000_all_extensions", |b| {
        let mut p = SimulatedStage::new(&full);
        b.iter(|| black_box(run(&mut p, &u)))
    });
    group.bench_function("model_simulate_000", |b| {
        b.iter(|| black_box(plain.simulate(&u).expect("finite input").len()))
    });
    group.finish();
}

fn main() {
    let mut c = Criterion::default().configure_from_args();
    bench(&mut c);
    c.final_summary();
}
