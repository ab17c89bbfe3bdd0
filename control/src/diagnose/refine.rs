//! After the greedy selection: every kept effect refitted with the others in place
//! (joint refinement), then backward elimination on the held-out blocks (an effect
//! whose removal costs less than the significance threshold is dropped), and each
//! named parameter's uncertainty by a delete-a-group jackknife over the fitting
//! blocks.

use super::bounds::verdict;
use super::candidates::{Fitted, extended, fit, fit_with_base};
use super::data::Data;
use crate::model::Model;
use crate::par::par_map;

/// `base` with every kept effect but `skip` added.
pub(crate) fn assemble(base: &Model, kept: &[Fitted], skip: Option<usize>) -> Option<Model> {
    let mut m = base.clone();
    for (i, k) in kept.iter().enumerate() {
        if Some(i) != skip {
            m = extended(&m, &k.extension)?;
        }
    }
    Some(m)
}

/// Sweeps of coordinate-wise refits: each kept effect is fitted again on the residual
/// of the model with all the others, and replaced when the new fit passes its checks
/// and fits the fitting blocks at least as well.
pub(crate) fn refit_together(base: &Model, kept: &mut [Fitted], data: &Data, sweeps: usize) {
    if kept.len() < 2 {
        return;
    }
    for _ in 0..sweeps {
        for i in 0..kept.len() {
            let Some(others) = assemble(base, kept, Some(i)) else {
                continue;
            };
            let Some(f) = fit(kept[i].candidate, &others, data) else {
                continue;
            };
            let fit_rmse = |x: &Fitted| {
                data.judged(&others, &x.extension)
                    .map_or(f64::INFINITY, |r| r.0)
            };
            if verdict(&f.checks).is_none() && fit_rmse(&f) <= fit_rmse(&kept[i]) {
                kept[i].extension = f.extension;
                kept[i].parameters = f.parameters;
                kept[i].band_hz = f.band_hz;
                kept[i].checks = f.checks;
            }
        }
    }
}

/// Held-out RMSE of `model`.
fn judged(data: &Data, model: &Model) -> f64 {
    data.residual(model)
        .map_or(f64::INFINITY, |e| data.rmse(&e, true))
}

/// Each kept effect's cut of the held-out RMSE when it is the last one added:
/// `1 − rmse(all)/rmse(all but it)`.
pub(crate) fn leave_one_out(base: &Model, kept: &[Fitted], data: &Data) -> Vec<f64> {
    let all = assemble(base, kept, None).map_or(f64::INFINITY, |m| judged(data, &m));
    let which: Vec<usize> = (0..kept.len()).collect();
    par_map(&which, |&i| {
        let without = assemble(base, kept, Some(i)).map_or(f64::INFINITY, |m| judged(data, &m));
        1.0 - all / without
    })
}

/// Drops, one at a time, the kept effect whose leave-one-out cut is below
/// `min_gain`, the smallest first; returns the dropped ones with their cuts.
pub(crate) fn eliminate(
    base: &Model,
    kept: &mut Vec<Fitted>,
    data: &Data,
    min_gain: f64,
) -> Vec<(Fitted, f64)> {
    let mut dropped = Vec::new();
    while !kept.is_empty() {
        let cuts = leave_one_out(base, kept, data);
        let Some((i, &cut)) = cuts.iter().enumerate().min_by(|a, b| a.1.total_cmp(b.1)) else {
            break;
        };
        if cut >= min_gain || cut.is_nan() {
            break;
        }
        dropped.push((kept.remove(i), cut));
    }
    dropped
}

/// Groups of fitting blocks the jackknife leaves out in turn.
const GROUPS: usize = 4;

/// The jackknife standard error of each parameter of `f`, refitted on `others` (the
/// model with the other kept effects) with each group of fitting blocks left out:
/// `√((G−1)/G · Σ (θ_g − θ̄)²)`. Empty when a refit fails.
pub(crate) fn spread(
    f: &Fitted,
    others: &Model,
    data: &Data,
    block: usize,
) -> Vec<(&'static str, f64)> {
    let groups: Vec<usize> = (0..GROUPS).collect();
    // The groups differ in which samples fit, not in the run: one run serves them all.
    let Some(base) = data.simulate(others) else {
        return Vec::new();
    };
    let refits: Vec<Fitted> = par_map(&groups, |&g| {
        fit_with_base(
            f.candidate,
            others,
            &data.without_group(block, g, GROUPS),
            &base,
        )
    })
    .into_iter()
    .flatten()
    .collect();
    if refits.len() < GROUPS {
        return Vec::new();
    }
    let g = GROUPS as f64;
    f.parameters
        .iter()
        .filter_map(|&(name, _)| {
            let v: Vec<f64> = refits
                .iter()
                .filter_map(|r| r.parameters.iter().find(|p| p.0 == name).map(|p| p.1))
                .collect();
            if v.len() < GROUPS {
                return None;
            }
            let mean = v.iter().sum::<f64>() / g;
            let ss: f64 = v.iter().map(|x| (x - mean).powi(2)).sum();
            Some((name, ((g - 1.0) / g * ss).sqrt()))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::diagnose::candidates::Candidate;
    use crate::model::ExtensionSpec;

    fn kept(candidate: Candidate, extension: ExtensionSpec) -> Fitted {
        Fitted {
            candidate,
            extension,
            parameters: Vec::new(),
            band_hz: None,
            checks: Vec::new(),
        }
    }

    #[test]
    fn backward_elimination_drops_an_effect_that_no_longer_earns_its_place() {
        let base = Model::from_json(include_str!("../../../examples/ming2018-stage.json")).unwrap();
        let creep = ExtensionSpec::Creep {
            tau_s: 2.0,
            gain: 0.03,
        };
        let truth = base
            .with_extra(&[
                creep.clone(),
                ExtensionSpec::SensorNoise {
                    rms: 0.001,
                    seed: 3,
                },
            ])
            .unwrap();
        let ts_s = 1.0 / base.sample_rate_hz();
        let u: Vec<f64> = (0..20_000)
            .map(|k| 5.0 + 4.0 * (2.0 * std::f64::consts::PI * 0.7 * k as f64 * ts_s).sin())
            .collect();
        let y = truth.simulate(&u).unwrap();
        let data = Data::new(&u, &y, &[], ts_s, 250);
        // The true creep, and a gain error of 0.05 % that a greedy pick might have kept.
        let mut list = vec![
            kept(
                Candidate::GainError,
                ExtensionSpec::GainError { factor: 1.0005 },
            ),
            kept(Candidate::Creep, creep),
        ];
        let dropped = eliminate(&base, &mut list, &data, 0.10);
        assert_eq!(dropped.len(), 1);
        assert_eq!(dropped[0].0.candidate, Candidate::GainError);
        assert!(dropped[0].1 < 0.10, "{}", dropped[0].1);
        assert_eq!(list.len(), 1);
        assert_eq!(list[0].candidate, Candidate::Creep);
    }
}
