//! Tests: the closed-loop scenario runner.

use control::controller::Controller;
use control::hysteresis::PrandtlIshlinskii;
use control::linear::DiscreteSs;
use control::scenario::{HammersteinPlant, InputRange, Plant, ScenarioError, run_closed_loop};

/// Applies the reference sample as the command: the run must equal an open-loop simulation.
struct PassThrough;

impl Controller for PassThrough {
    fn step(&mut self, r: &[f64], _y: f64) -> f64 {
        r[0]
    }
    fn reset(&mut self) {}
}

/// Reads two samples ahead and records the windows it was given.
struct Peek(Vec<Vec<f64>>);

impl Controller for Peek {
    fn preview(&self) -> usize {
        2
    }
    fn step(&mut self, r: &[f64], _y: f64) -> f64 {
        self.0.push(r.to_vec());
        0.0
    }
    fn reset(&mut self) {}
}

fn lag() -> DiscreteSs {
    DiscreteSs::new(vec![vec![0.9]], vec![0.1], vec![1.0], 0.0, 1e-3).unwrap()
}

#[test]
fn pass_through_run_equals_open_loop_simulation() {
    let g = lag();
    let h = PrandtlIshlinskii::ming2018_table1();
    let u: Vec<f64> = (0..500)
        .map(|k| 3.0 + 2.0 * (k as f64 * 0.05).sin())
        .collect();
    let expected = g.dlsim(&h.evaluate(&u));
    let mut plant = HammersteinPlant::new(Some(h), g);
    let range = InputRange::new(0.0, 10.0).unwrap();
    let trace = run_closed_loop(&mut plant, &mut PassThrough, &u, range, 1e-3).unwrap();
    assert_eq!(trace.u, u);
    // D = 0, so the sensor reading before u(k) is applied is y(k) of the simulation.
    for (a, b) in trace.y.iter().zip(&expected) {
        assert!((a - b).abs() < 1e-12, "{a} vs {b}");
    }
    assert_eq!(trace.clamped, 0);
}

#[test]
fn biproper_plant_reads_the_held_input() {
    // y(k) = x(k) + 2 w(k-1): the sensor sees the previous command through D.
    let g = DiscreteSs::new(vec![vec![0.0]], vec![0.0], vec![1.0], 2.0, 1.0).unwrap();
    let mut plant = HammersteinPlant::new(None, g);
    assert_eq!(plant.measure(), 0.0);
    plant.apply(1.5);
    assert_eq!(plant.measure(), 3.0);
    plant.reset();
    assert_eq!(plant.measure(), 0.0);
}

#[test]
fn commands_are_clamped_and_counted() {
    let mut plant = HammersteinPlant::new(None, lag());
    let r = [-1.0, 0.5, 20.0, f64::MAX];
    let range = InputRange::new(0.0, 10.0).unwrap();
    let t = run_closed_loop(&mut plant, &mut PassThrough, &r, range, 1e-3).unwrap();
    assert_eq!(t.u, vec![0.0, 0.5, 10.0, 10.0]);
    assert_eq!(t.clamped, 3);
    assert_eq!(range.clamp(f64::NAN), 0.0);
}

#[test]
fn preview_past_the_end_repeats_the_last_sample() {
    let mut plant = HammersteinPlant::new(None, lag());
    let mut c = Peek(Vec::new());
    let range = InputRange::new(-1.0, 1.0).unwrap();
    run_closed_loop(&mut plant, &mut c, &[1.0, 2.0, 3.0], range, 1e-3).unwrap();
    assert_eq!(
        c.0,
        vec![
            vec![1.0, 2.0, 3.0],
            vec![2.0, 3.0, 3.0],
            vec![3.0, 3.0, 3.0]
        ]
    );
}

#[test]
fn bad_scenarios_are_refused_with_the_field() {
    let mut plant = HammersteinPlant::new(None, lag());
    let range = InputRange::new(0.0, 1.0).unwrap();
    let e = run_closed_loop(&mut plant, &mut PassThrough, &[], range, 1e-3).unwrap_err();
    assert_eq!(e, ScenarioError::EmptyReference);
    let e =
        run_closed_loop(&mut plant, &mut PassThrough, &[0.0, f64::NAN], range, 1e-3).unwrap_err();
    assert_eq!(e, ScenarioError::NonFiniteReference(1));
    assert!(e.to_string().contains("reference"));
    let e = InputRange::new(1.0, 1.0).unwrap_err();
    assert!(e.to_string().contains("u_range_v"), "{e}");
    assert!(InputRange::new(f64::NAN, 1.0).is_err());
}

#[test]
fn tracking_metrics_match_hand_computation() {
    let mut plant = HammersteinPlant::new(
        None,
        DiscreteSs::new(vec![vec![0.0]], vec![1.0], vec![1.0], 0.0, 1.0).unwrap(),
    );
    // y(k) = u(k-1) = r(k-1): e = [r0, r1 - r0, r2 - r1, r3 - r2].
    let r = [1.0, 3.0, 2.0, 2.0];
    let range = InputRange::new(-10.0, 10.0).unwrap();
    let t = run_closed_loop(&mut plant, &mut PassThrough, &r, range, 1.0).unwrap();
    assert_eq!(t.error(), vec![1.0, 2.0, -1.0, 0.0]);
    let m = t.tracking(1);
    assert!((m.rmse - (5.0f64 / 3.0).sqrt()).abs() < 1e-12);
    assert_eq!(m.maxe, 2.0);
    assert_eq!(m.reference_range, 1.0);
    assert!((m.maxe_pct() - 200.0).abs() < 1e-12);
}
