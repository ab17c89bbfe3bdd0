//! Tests: the text forms of extra physics (inline and JSON array).

use control::model::ExtensionSpec;
use control::model::extra::{
    ParseExtraPhysicsError, extra_physics_from_json, extra_physics_to_json, format_extra_physics,
    parse_extra_physics,
};
use proptest::prelude::*;

#[test]
fn the_documented_inline_form_parses_to_the_json_entries() {
    let list = parse_extra_physics(
        "creep:tau_s=2,gain=0.05;sensor_noise:rms=0.01,seed=1;input_delay:samples=3",
    )
    .unwrap();
    let json = extra_physics_from_json(
        r#"[{"kind": "creep", "tau_s": 2, "gain": 0.05},
            {"kind": "sensor_noise", "rms": 0.01, "seed": 1},
            {"kind": "input_delay", "samples": 3}]"#,
    )
    .unwrap();
    assert_eq!(list, json);
    assert_eq!(
        list[0],
        ExtensionSpec::Creep {
            tau_s: 2.0,
            gain: 0.05
        }
    );
    // Spaces and empty items are allowed; an optional key takes its default.
    let spaced =
        parse_extra_physics(" sensor_drift : um_per_s = 0.5 ; ; gain_error:factor=2;").unwrap();
    assert_eq!(
        spaced,
        vec![
            ExtensionSpec::SensorDrift {
                um_per_s: 0.5,
                initial_um: 0.0
            },
            ExtensionSpec::GainError { factor: 2.0 }
        ]
    );
    assert_eq!(parse_extra_physics("").unwrap(), vec![]);
}

#[test]
fn every_kind_prints_and_parses_back() {
    let all = vec![
        ExtensionSpec::InputDelay { samples: 7 },
        ExtensionSpec::OutputOffset { value: -0.125 },
        ExtensionSpec::Creep {
            tau_s: 0.1,
            gain: 1.0 / 3.0,
        },
        ExtensionSpec::UnmodeledResonance {
            freq_hz: 1878.4,
            zeta: 0.04258,
            gain: 1e-7,
        },
        ExtensionSpec::InputSaturation {
            min: 0.0,
            max: 9.75,
        },
        ExtensionSpec::SlewRateLimit { v_per_s: 2.5e6 },
        ExtensionSpec::SensorDrift {
            um_per_s: -3e-3,
            initial_um: 0.1,
        },
        ExtensionSpec::SensorNoise {
            rms: 0.01,
            seed: u64::MAX,
        },
        ExtensionSpec::GainError {
            factor: 1.0 + 1e-15,
        },
        ExtensionSpec::RateDependentHysteresis { rate_s: 1e-3 },
        ExtensionSpec::AsymmetricHysteresis {
            centre_v: 5.0,
            quadratic: 0.01,
            cubic: -2e-3,
        },
        ExtensionSpec::InitialHysteresisState { rest_v: 2.5 },
        ExtensionSpec::StructuralMode {
            freq_hz: 900.0,
            zeta: 0.05,
            zero_freq_hz: 700.0,
            zero_zeta: -0.125,
        },
        ExtensionSpec::OutputAsymmetry {
            centre: 2.0,
            quadratic: 0.01,
            cubic: -1e-3,
        },
        ExtensionSpec::LogCreep {
            tau_min_s: 0.01,
            tau_max_s: 100.0,
            gains: vec![0.01, 1.0 / 3.0, 0.0],
        },
        ExtensionSpec::SensorNonlinearity {
            centre: 40.0,
            quadratic: -1e-4,
            cubic: 2e-6,
        },
        ExtensionSpec::CrossCoupling {
            channel: 2,
            num: vec![0.02, 1.0],
            den: vec![1e-3, 1.0 / 7.0, 1.0],
        },
    ];
    let text = format_extra_physics(&all);
    assert_eq!(parse_extra_physics(&text).unwrap(), all);
    assert!(text.starts_with("input_delay:samples=7;output_offset:value=-0.125;creep:tau_s=0.1,"));
    assert_eq!(
        extra_physics_from_json(&extra_physics_to_json(&all)).unwrap(),
        all
    );
    for e in &all {
        assert_eq!(&e.to_string().parse::<ExtensionSpec>().unwrap(), e);
    }
}

#[test]
fn bad_inline_text_names_the_item_the_key_and_what_is_allowed() {
    let cases = [
        ("creep", "item 0: `creep` has no kind"),
        (
            "input_delay:samples=1;thermal:k=1",
            "item 1: kind `thermal` is not allowed (allowed: input_delay, output_offset, creep",
        ),
        (
            "creep:tau_s=1,gain",
            "item 0 (`creep`): `gain` is not allowed (allowed: key=value)",
        ),
        (
            "creep:tau_s=1,gain=1,tau=2",
            "key `tau` is not allowed (allowed: tau_s, gain)",
        ),
        ("creep:tau_s=1,tau_s=2,gain=1", "key `tau_s` is given twice"),
        (
            "creep:tau_s=1",
            "item 0 (`creep`): key `gain` is missing (required: tau_s, gain)",
        ),
        (
            "sensor_noise:rms=0.1",
            "key `seed` is missing (required: rms, seed)",
        ),
        (
            "sensor_drift:initial_um=1",
            "key `um_per_s` is missing (required: um_per_s)",
        ),
        (
            "creep:tau_s=two,gain=1",
            "key `tau_s`: `two` is not allowed (allowed: a decimal number)",
        ),
        (
            "input_delay:samples=-3",
            "key `samples`: `-3` is not allowed (allowed: an integer 0..=20000)",
        ),
        (
            "sensor_noise:rms=1,seed=1.5",
            "key `seed`: `1.5` is not allowed (allowed: an integer 0..=18446744073709551615)",
        ),
    ];
    for (text, expect) in cases {
        let e = parse_extra_physics(text).unwrap_err().to_string();
        assert!(e.contains(expect), "{text}: expected `{expect}` in: {e}");
    }
    assert!(matches!(
        parse_extra_physics("gain_error:factor=1;creep:tau_s=1"),
        Err(ParseExtraPhysicsError::MissingKey {
            item: 1,
            kind: "creep",
            key: "gain",
            ..
        })
    ));
}

#[test]
fn bad_json_names_the_path() {
    let e = extra_physics_from_json(
        r#"[{"kind": "creep", "tau_s": 1, "gain": 1}, {"kind": "creep", "tau_s": "x", "gain": 1}]"#,
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("at `[1]`") && e.contains("invalid type: string"),
        "{e}"
    );
    let e = extra_physics_from_json(r#"{"kind": "creep"}"#)
        .unwrap_err()
        .to_string();
    assert!(e.contains("expected a sequence"), "{e}");
    let e = extra_physics_from_json(r#"[{"kind": "gain_error", "factor": 1, "extra": 2}]"#)
        .unwrap_err()
        .to_string();
    assert!(e.contains("unknown field `extra`"), "{e}");
}

fn any_extension() -> impl Strategy<Value = ExtensionSpec> {
    let num = prop_oneof![
        any::<f64>().prop_filter("finite", |v| v.is_finite()),
        -1e3..1e3f64
    ];
    prop_oneof![
        (0usize..30_000).prop_map(|samples| ExtensionSpec::InputDelay { samples }),
        num.clone()
            .prop_map(|value| ExtensionSpec::OutputOffset { value }),
        (num.clone(), num.clone()).prop_map(|(tau_s, gain)| ExtensionSpec::Creep { tau_s, gain }),
        (num.clone(), num.clone(), num.clone()).prop_map(|(freq_hz, zeta, gain)| {
            ExtensionSpec::UnmodeledResonance {
                freq_hz,
                zeta,
                gain,
            }
        }),
        (num.clone(), num.clone())
            .prop_map(|(min, max)| ExtensionSpec::InputSaturation { min, max }),
        num.clone()
            .prop_map(|v_per_s| ExtensionSpec::SlewRateLimit { v_per_s }),
        (num.clone(), num.clone()).prop_map(|(um_per_s, initial_um)| ExtensionSpec::SensorDrift {
            um_per_s,
            initial_um
        }),
        (num.clone(), any::<u64>())
            .prop_map(|(rms, seed)| ExtensionSpec::SensorNoise { rms, seed }),
        num.clone()
            .prop_map(|factor| ExtensionSpec::GainError { factor }),
        num.clone()
            .prop_map(|rate_s| ExtensionSpec::RateDependentHysteresis { rate_s }),
        (num.clone(), num.clone(), num.clone()).prop_map(|(centre_v, quadratic, cubic)| {
            ExtensionSpec::AsymmetricHysteresis {
                centre_v,
                quadratic,
                cubic,
            }
        }),
        num.clone()
            .prop_map(|rest_v| ExtensionSpec::InitialHysteresisState { rest_v }),
        (num.clone(), num.clone(), num.clone(), num.clone()).prop_map(
            |(freq_hz, zeta, zero_freq_hz, zero_zeta)| ExtensionSpec::StructuralMode {
                freq_hz,
                zeta,
                zero_freq_hz,
                zero_zeta,
            }
        ),
        (
            num.clone(),
            num.clone(),
            proptest::collection::vec(num.clone(), 0..5)
        )
            .prop_map(|(tau_min_s, tau_max_s, gains)| ExtensionSpec::LogCreep {
                tau_min_s,
                tau_max_s,
                gains
            }),
        (
            0usize..100,
            proptest::collection::vec(num.clone(), 0..4),
            proptest::collection::vec(num.clone(), 0..4)
        )
            .prop_map(|(channel, num, den)| ExtensionSpec::CrossCoupling {
                channel,
                num,
                den
            }),
        (num.clone(), num.clone(), num.clone()).prop_map(|(centre, quadratic, cubic)| {
            ExtensionSpec::SensorNonlinearity {
                centre,
                quadratic,
                cubic,
            }
        }),
        (num.clone(), num.clone(), num.clone()).prop_map(|(centre, quadratic, cubic)| {
            ExtensionSpec::OutputAsymmetry {
                centre,
                quadratic,
                cubic,
            }
        }),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(500))]

    /// Any list of finite values prints to text that parses back to the same list.
    #[test]
    fn printed_lists_parse_back(list in proptest::collection::vec(any_extension(), 0..6)) {
        let text = format_extra_physics(&list);
        prop_assert_eq!(parse_extra_physics(&text).unwrap(), list);
    }

    /// Any text: a list or an error, never a panic.
    #[test]
    fn arbitrary_text_never_panics(text in "[a-z_:=,;0-9.e-]{0,80}") {
        let _ = parse_extra_physics(&text);
    }
}
