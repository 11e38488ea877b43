//! The decision rule (`decide`), its checks, and the selection built on it: re-deciding,
//! the JSON form and the one text renderer.

mod common;

use common::Normal;
use knnmi::{
    decide, select, Decisions, KnnmiError, Matrix, SelectOptions, Selection, Tables, ThresholdMode,
    Thresholds,
};

const NAN: f64 = f64::NAN;
const INF: f64 = f64::INFINITY;

fn th(theta_a: f64, theta_b: f64, theta_c: f64, theta_d: f64) -> Thresholds {
    Thresholds {
        theta_a,
        theta_b,
        theta_c,
        theta_d,
    }
}

/// The worked example of the Python tests: four channels, one redundant, one that matters
/// only through its past.
fn by_hand() -> Tables {
    // delay_mi[lag][channel]
    let curves = [
        [0.5, 0.4, 0.35, 0.1, 0.0, 0.0],  // a: L = 3
        [0.4, 0.1, 0.0, 0.0, 0.0, 0.0],   // b: L = 1
        [0.01, 0.0, 0.0, 0.0, 0.32, 0.0], // c: past only, L = 5
        [0.3, 0.3, 0.0, 0.0, 0.0, 0.0],   // d: redundant with a
    ];
    let mut redundancy = vec![vec![0.1; 4]; 4];
    redundancy[0][3] = 0.9;
    redundancy[3][0] = 0.9;
    for (i, row) in redundancy.iter_mut().enumerate() {
        row[i] = NAN;
    }
    Tables {
        reference: 0,
        relevance: vec![0.5, 0.4, 0.05, 0.3],
        change_rate: vec![0.0, 0.2, -0.1, 0.05],
        delay_mi: (0..6)
            .map(|lag| curves.iter().map(|c| c[lag]).collect())
            .collect(),
        redundancy,
    }
}

/// Tables where every pair is redundant at θ_d ≤ 1, so that the visiting order shows.
fn all_redundant(relevance: Vec<f64>) -> Tables {
    let d = relevance.len();
    Tables {
        reference: 0,
        change_rate: vec![0.0; d],
        delay_mi: vec![vec![0.0; d]],
        redundancy: vec![vec![1.0; d]; d],
        relevance,
    }
}

#[test]
fn the_rule_by_hand() {
    let dec = decide(&by_hand(), &th(0.2, 0.1, 0.3, 0.8), None).unwrap();
    assert_eq!(
        dec,
        Decisions {
            history_lengths: vec![3, 1, 5, 0],
            key: vec![true, true, false, false],
            relevant: vec![true, true, false, true],
            related: vec![true, true, false, false],
            delayed: vec![true, true, true, true],
            redundant_with: vec![None, None, None, Some(0)],
        }
    );
    // a lower θ_c lengthens histories, a higher θ_d keeps d
    let lower_c = decide(&by_hand(), &th(0.2, 0.1, 0.05, 0.8), None).unwrap();
    assert_eq!(lower_c.history_lengths[1], 2);
    let higher_d = decide(&by_hand(), &th(0.2, 0.1, 0.3, 0.95), None).unwrap();
    assert_eq!(higher_d.history_lengths[3], 2);
    assert_eq!(higher_d.redundant_with[3], None);
    // tiers round lengths up, the last tier caps them; dropped stays 0
    let tiered = decide(&by_hand(), &th(0.2, 0.1, 0.3, 0.8), Some(&[1, 4])).unwrap();
    assert_eq!(tiered.history_lengths, vec![4, 1, 4, 0]);
    // θ_c above every delay MI: nobody is delayed, everybody keeps one step
    let none = decide(&by_hand(), &th(0.2, 0.1, 5.0, 0.8), None).unwrap();
    assert_eq!(none.delayed, vec![false; 4]);
    assert_eq!(none.history_lengths, vec![1, 1, 1, 0]);
    assert_eq!(none.key, vec![false; 4]);
}

#[test]
fn ties_keep_column_order_and_nan_relevance_goes_last() {
    let t = th(0.0, 0.0, 0.0, 0.5);
    let tied = decide(&all_redundant(vec![0.2, 0.3, 0.2]), &t, None).unwrap();
    assert_eq!(tied.redundant_with, vec![Some(1), None, Some(1)]);
    let tied = decide(&all_redundant(vec![0.2, 0.2]), &t, None).unwrap();
    assert_eq!(tied.redundant_with, vec![None, Some(0)]);
    // -0.0 and 0.0 are equal relevances
    let zeros = decide(&all_redundant(vec![-0.0, 0.0]), &t, None).unwrap();
    assert_eq!(zeros.redundant_with, vec![None, Some(0)]);
    let nan_first = decide(&all_redundant(vec![NAN, 0.1]), &t, None).unwrap();
    assert_eq!(nan_first.redundant_with, vec![Some(1), None]);
    let below_minus_inf = decide(&all_redundant(vec![NAN, -INF, NAN]), &t, None).unwrap();
    assert_eq!(below_minus_inf.redundant_with, vec![Some(1), None, Some(1)]);
}

#[test]
fn non_finite_entries_compare_as_numbers() {
    let mut t = by_hand();
    t.relevance[1] = NAN; // not relevant, visited last
    t.change_rate[2] = INF; // related
    t.delay_mi[5][2] = INF; // delayed up to the last lag
    t.delay_mi[0][0] = NAN;
    t.redundancy[3][0] = NAN; // not redundant
    let dec = decide(&t, &th(0.2, 0.1, 0.3, 0.8), None).unwrap();
    assert_eq!(dec.relevant, vec![true, false, false, true]);
    assert_eq!(dec.related, vec![true, true, true, false]);
    assert_eq!(dec.history_lengths, vec![3, 1, 6, 2]);
    assert_eq!(dec.redundant_with, vec![None; 4]);
    assert_eq!(dec.key, vec![true, false, false, false]);
    // the reference is related whatever its change rate says
    t.change_rate[0] = NAN;
    assert!(decide(&t, &th(0.2, 0.1, 0.3, 0.8), None).unwrap().related[0]);
}

/// A change that breaks the shape of the tables.
type Spoil = fn(&mut Tables);

fn invalid_message(tables: &Tables, t: &Thresholds, tiers: Option<&[usize]>) -> String {
    match decide(tables, t, tiers) {
        Err(e @ (KnnmiError::InvalidArgument(_) | KnnmiError::BadThreshold { .. })) => {
            e.to_string()
        }
        other => panic!("expected a clear error, got {other:?}"),
    }
}

#[test]
fn bad_thresholds_tiers_and_shapes_are_clear_errors() {
    let ok = th(0.2, 0.1, 0.3, 0.8);
    for (name, t) in [
        ("theta_a", th(NAN, 0.1, 0.3, 0.8)),
        ("theta_b", th(0.2, INF, 0.3, 0.8)),
        ("theta_c", th(0.2, 0.1, NAN, 0.8)),
        ("theta_d", th(0.2, 0.1, 0.3, -INF)),
    ] {
        let msg = invalid_message(&by_hand(), &t, None);
        assert!(msg.contains(name), "{msg}");
    }
    for tiers in [&[][..], &[0, 2][..], &[5, 1][..], &[2, 2][..]] {
        let msg = invalid_message(&by_hand(), &ok, Some(tiers));
        assert!(msg.contains("tiers"), "{msg}");
    }
    let cases: [(&str, Spoil); 7] = [
        ("no channels", |t| {
            t.relevance.clear();
        }),
        ("change_rate", |t| {
            t.change_rate.pop();
        }),
        ("delay_mi has no rows", |t| t.delay_mi.clear()),
        ("delay_mi row 2", |t| t.delay_mi[2].push(0.0)),
        ("redundancy has 3 rows", |t| {
            t.redundancy.pop();
        }),
        ("redundancy row 1", |t| {
            t.redundancy[1].pop();
        }),
        ("reference index 4", |t| t.reference = 4),
    ];
    for (what, spoil) in cases {
        let mut t = by_hand();
        spoil(&mut t);
        let msg = invalid_message(&t, &ok, None);
        assert!(msg.contains(what), "{what}: {msg}");
    }
}

/// A small selection problem: a driver, its near copy, noise and a lagged driver.
fn problem() -> (Matrix, Vec<f64>, Vec<i64>) {
    let n = 1200;
    let mut rng = Normal::new(5);
    let x0 = rng.vec(n);
    let copy: Vec<f64> = x0.iter().map(|v| v + 0.01 * rng.sample()).collect();
    let noise = rng.vec(n);
    let past = rng.vec(n);
    let r: Vec<f64> = (0..n)
        .map(|t| x0[t] + if t >= 2 { past[t - 2] } else { 0.0 } + 0.2 * rng.sample())
        .collect();
    let episode: Vec<i64> = (0..n as i64).map(|t| t / 300).collect();
    let x = Matrix::from_columns(vec![x0, copy, noise, past]).unwrap();
    (x, r, episode)
}

fn names() -> Vec<String> {
    ["signal", "copy", "noise", "past"]
        .map(String::from)
        .to_vec()
}

/// (kept, dropped) of the signal and its near copy: one is redundant with the other.
fn twins(sel: &Selection) -> (String, String) {
    let (s, c) = (&sel.history_lengths[0], &sel.history_lengths[1]);
    let (kept, dropped) = match (s, c) {
        (_, 0) => (0, 1),
        (0, _) => (1, 0),
        _ => panic!("neither twin dropped: {sel:?}"),
    };
    let names = names();
    assert_eq!(sel.redundant_with[dropped].as_ref(), Some(&names[kept]));
    (names[kept].clone(), names[dropped].clone())
}

fn manual(t: Thresholds) -> SelectOptions {
    SelectOptions {
        max_delay: 3,
        mode: ThresholdMode::Manual(t),
        ..SelectOptions::default()
    }
}

#[test]
fn algorithm_2_refuses_a_discrete_channel_by_name() {
    let (x, r, ep) = problem();
    let contact: Vec<f64> = (0..x.nrows()).map(|t| ((t / 7) % 2) as f64).collect();
    let mut cols = x.columns().to_vec();
    cols.push(contact);
    let x = Matrix::from_columns(cols).unwrap();
    let mut names = names();
    names.push("contact".into());
    let mut opts = manual(th(0.01, 0.0, 0.1, 0.5));
    opts.mi.algorithm = knnmi::Algorithm::Ksg2;
    let err = select(&x, &r, Some(names.clone()), Some(&ep), &opts).unwrap_err();
    assert!(
        matches!(&err, KnnmiError::TiedValues { what, .. } if what == "channel \"contact\""),
        "{err:?}"
    );
    // algorithm 1 takes the same channel
    opts.mi.algorithm = knnmi::Algorithm::Ksg1;
    let sel = select(&x, &r, Some(names), Some(&ep), &opts).unwrap();
    assert_eq!(sel.history_lengths.len(), 5);
}

#[test]
fn a_selection_is_its_tables_decided() {
    let (x, r, ep) = problem();
    let base = select(
        &x,
        &r,
        Some(names()),
        Some(&ep),
        &manual(Thresholds::default()),
    )
    .unwrap();
    let dec = decide(&base.tables().unwrap(), &base.thresholds, None).unwrap();
    assert_eq!(base.history_lengths, dec.history_lengths);
    let (kept, dropped) = twins(&base);
    assert_eq!(base.dropped_channels, vec![dropped.clone()]);
    assert!(base.key_channels.contains(&kept), "{base:?}");

    for t in [
        th(0.05, 0.0, 0.05, 1.0),
        th(0.05, 0.0, 0.3, 5.0),
        th(0.5, 0.0, 0.2, 1.0),
    ] {
        let fresh = select(&x, &r, Some(names()), Some(&ep), &manual(t)).unwrap();
        let again = base.with_thresholds(t, None).unwrap();
        assert_eq!(again.history_lengths, fresh.history_lengths);
        assert_eq!(again.key_channels, fresh.key_channels);
        assert_eq!(again.dropped_channels, fresh.dropped_channels);
        assert_eq!(again.redundant_with, fresh.redundant_with);
        assert_eq!(again.to_json(), fresh.to_json());
    }
    let tiered = base
        .with_thresholds(th(0.05, 0.0, 0.05, 1.0), Some(vec![1, 5]))
        .unwrap();
    assert!(tiered.history_lengths.iter().all(|l| [0, 1, 5].contains(l)));
    assert!(base
        .with_thresholds(Thresholds::default(), Some(vec![5, 1]))
        .is_err());
    assert!(base.with_thresholds(th(NAN, 0.0, 0.3, 1.0), None).is_err());
}

#[test]
fn json_round_trip_and_checked_tables() {
    let (x, r, ep) = problem();
    let sel = select(
        &x,
        &r,
        Some(names()),
        Some(&ep),
        &manual(Thresholds::default()),
    )
    .unwrap();
    let text = sel.to_json();
    let back = Selection::from_json(&text).unwrap();
    assert_eq!(back.render(), sel.render());
    assert_eq!(back.history_lengths, sel.history_lengths);
    assert_eq!(back.redundant_with, sel.redundant_with);
    assert_eq!(
        back.tables().unwrap().reference,
        sel.tables().unwrap().reference
    );
    // exact: serde_json's `float_roundtrip` feature reads back every f64 it wrote
    let same = |a: &[f64], b: &[f64]| {
        a.len() == b.len()
            && a.iter()
                .zip(b)
                .all(|(x, y)| (x.is_nan() && y.is_nan()) || x.to_bits() == y.to_bits())
    };
    assert!(same(&back.relevance, &sel.relevance));
    assert!(same(&back.change_rate, &sel.change_rate));
    for (a, b) in back.delay_mi.iter().zip(&sel.delay_mi) {
        assert!(same(a, b));
    }
    for (a, b) in back.redundancy.iter().zip(&sel.redundancy) {
        assert!(same(a, b));
    }

    let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
    v["change_rate"].as_array_mut().unwrap().pop();
    let err = Selection::from_json(&v.to_string())
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("selection JSON") && err.contains("change_rate"),
        "{err}"
    );
    let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
    v["max_delay"] = 7.into();
    let err = Selection::from_json(&v.to_string())
        .unwrap_err()
        .to_string();
    assert!(err.contains("max_delay"), "{err}");
    let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
    v["reference"] = "elsewhere".into();
    let err = Selection::from_json(&v.to_string())
        .unwrap_err()
        .to_string();
    assert!(err.contains("elsewhere"), "{err}");
}

#[test]
fn the_renderer_shows_every_decision() {
    let (x, r, ep) = problem();
    let sel = select(
        &x,
        &r,
        Some(names()),
        Some(&ep),
        &manual(th(0.05, 0.0, 0.1, 1.0)),
    )
    .unwrap();
    let text = sel.render();
    let header = text.lines().next().unwrap();
    for col in [
        "channel",
        "relevance",
        "change rate",
        "peak delay MI",
        "lag",
        "L",
    ] {
        assert!(header.contains(col), "{header}");
    }
    assert!(!header.contains("p(a)"), "{header}");
    let row = |name: &str| {
        text.lines()
            .find(|l| l.split_whitespace().next() == Some(name))
            .unwrap()
            .to_string()
    };
    let (kept, dropped) = twins(&sel);
    assert!(row(&kept).ends_with("key"), "{text}");
    assert!(
        row(&dropped).ends_with(&format!("dropped (redundant with {kept})")),
        "{text}"
    );
    assert!(row(&sel.reference).contains(" ref "), "{text}");
    assert!(text.contains("kept 3 of 4 channels"), "{text}");
    assert!(
        text.contains(&format!("reference channel: {}", sel.reference)),
        "{text}"
    );
    assert!(
        text.contains(&format!("input width {}", sel.width())),
        "{text}"
    );

    let auto = SelectOptions {
        max_delay: 3,
        mode: ThresholdMode::Auto {
            alpha: 0.1,
            permutations: 9,
            seed: 1,
            theta_d: 1.0,
        },
        ..SelectOptions::default()
    };
    let sel = select(&x, &r, Some(names()), Some(&ep), &auto).unwrap();
    let text = sel.render();
    assert!(text.lines().next().unwrap().contains("p(a)"), "{text}");
    assert!(text.contains("auto, family-wise"), "{text}");
}
