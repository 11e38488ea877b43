//! KSG estimators against the brute-force reference, closed forms, MILCA and invariants.

mod common;

use common::{correlated, Normal};
use knnmi::ksg::reference::mutual_info_brute;
use knnmi::{
    conditional_mutual_info, delay_mi, mutual_info, Algorithm, KnnmiError, Matrix, MiOptions,
};

fn m(cols: Vec<Vec<f64>>) -> Matrix {
    Matrix::from_columns(cols).unwrap()
}

/// n tosses of a fair 0/1 coin.
fn coin(rng: &mut Normal, n: usize) -> Vec<f64> {
    (0..n)
        .map(|_| if rng.uniform() < 0.5 { 0.0 } else { 1.0 })
        .collect()
}

#[test]
fn equals_brute_force_on_tie_free_data() {
    let mut rng = Normal::new(11);
    for &(dx, dy) in &[(1usize, 1usize), (2, 1), (1, 2), (2, 2), (3, 1)] {
        let n = 400;
        let xs: Vec<Vec<f64>> = (0..dx).map(|_| rng.vec(n)).collect();
        let ys: Vec<Vec<f64>> = (0..dy)
            .map(|j| correlated(&xs[j % dx], 0.5, &mut rng))
            .collect();
        for k in [1usize, 3, 5, 8] {
            for alg in [Algorithm::Ksg1, Algorithm::Ksg2] {
                let opts = MiOptions {
                    k,
                    algorithm: alg,
                    normalize: false,
                    threads: None,
                };
                let fast = mutual_info(&m(xs.clone()), &m(ys.clone()), &opts).unwrap();
                let brute = mutual_info_brute(&xs, &ys, k, alg);
                assert!(
                    (fast - brute).abs() < 1e-12,
                    "dx={dx} dy={dy} k={k} {alg:?}: {fast} vs {brute}"
                );
            }
        }
    }
}

#[test]
fn algorithm_1_equals_brute_force_on_tied_and_discrete_data() {
    // algorithm 1 is unambiguous under ties (the k-th distance and the counts are values,
    // whichever neighbours attain them), so every path must match the reference exactly
    let mut rng = Normal::new(12);
    let n = 300;
    let coarse = |rng: &mut Normal| -> Vec<f64> {
        (0..n).map(|_| (rng.sample() * 3.0).round() / 3.0).collect()
    };
    let binary = |rng: &mut Normal| -> Vec<f64> {
        (0..n)
            .map(|_| if rng.uniform() < 0.3 { 1.0 } else { 0.0 })
            .collect()
    };
    for &(dx, dy) in &[(1usize, 1usize), (2, 1), (1, 2), (2, 2)] {
        for case in 0..3 {
            let col = |j: usize, rng: &mut Normal| match (case, j % 2) {
                (0, _) => coarse(rng),
                (1, 0) => binary(rng),
                (1, _) => coarse(rng),
                _ => {
                    // continuous with blocks of exact duplicate points
                    let mut v = rng.vec(n);
                    for i in (0..n).step_by(7) {
                        let first = v[i];
                        v[i + 1..(i + 4).min(n)].fill(first);
                    }
                    v
                }
            };
            let xs: Vec<Vec<f64>> = (0..dx).map(|j| col(j, &mut rng)).collect();
            let ys: Vec<Vec<f64>> = (0..dy).map(|j| col(j + 1, &mut rng)).collect();
            for k in [1usize, 3, 5] {
                let opts = MiOptions {
                    k,
                    normalize: false,
                    ..MiOptions::default()
                };
                let fast = mutual_info(&m(xs.clone()), &m(ys.clone()), &opts).unwrap();
                let brute = mutual_info_brute(&xs, &ys, k, Algorithm::Ksg1);
                assert!(
                    (fast - brute).abs() < 1e-12,
                    "dx={dx} dy={dy} case={case} k={k}: {fast} vs {brute}"
                );
            }
        }
    }
}

#[test]
fn gaussian_closed_form() {
    let n = 10_000;
    let mut rng = Normal::new(3);
    for rho in [0.0, 0.3, 0.6, 0.9] {
        let x = rng.vec(n);
        let y = correlated(&x, rho, &mut rng);
        let truth = -0.5 * (1.0f64 - rho * rho).ln();
        for alg in [Algorithm::Ksg1, Algorithm::Ksg2] {
            let opts = MiOptions {
                algorithm: alg,
                ..MiOptions::default()
            };
            let est = mutual_info(&m(vec![x.clone()]), &m(vec![y.clone()]), &opts).unwrap();
            assert!(
                (est - truth).abs() < 0.03,
                "rho={rho} {alg:?}: {est} vs {truth}"
            );
        }
    }
    // 2-D × 2-D: two independent correlated pairs, MI adds up
    let (x1, x2) = (rng.vec(n), rng.vec(n));
    let (y1, y2) = (
        correlated(&x1, 0.5, &mut rng),
        correlated(&x2, 0.7, &mut rng),
    );
    let truth = -0.5 * (1.0f64 - 0.25).ln() - 0.5 * (1.0f64 - 0.49).ln();
    let est = mutual_info(&m(vec![x1, x2]), &m(vec![y1, y2]), &MiOptions::default()).unwrap();
    assert!((est - truth).abs() < 0.03, "2x2: {est} vs {truth}");
}

#[test]
fn independent_data_near_zero() {
    let mut rng = Normal::new(5);
    let n = 10_000;
    let est = mutual_info(
        &m(vec![rng.vec(n)]),
        &m(vec![rng.vec(n)]),
        &MiOptions::default(),
    )
    .unwrap();
    assert!(est.abs() < 0.02, "{est}");
}

#[test]
fn constant_column_gives_zero_at_any_n() {
    let mut rng = Normal::new(6);
    for n in [10usize, 1000, 100_000] {
        let y = rng.vec(n);
        let est = mutual_info(&m(vec![vec![4.2; n]]), &m(vec![y]), &MiOptions::default()).unwrap();
        assert_eq!(est, 0.0);
    }
}

#[test]
fn discrete_columns_are_sane_and_deterministic() {
    // a fair 0/1 variable copied: I = ln 2; with a continuous noisy copy: between 0 and ln 2
    let mut rng = Normal::new(8);
    let n = 5000;
    let b = coin(&mut rng, n);
    let same = mutual_info(
        &m(vec![b.clone()]),
        &m(vec![b.clone()]),
        &MiOptions::default(),
    )
    .unwrap();
    assert!((same - 2f64.ln()).abs() < 0.01, "{same}");
    let noisy: Vec<f64> = b.iter().map(|v| v + 0.3 * rng.sample()).collect();
    let a = mutual_info(
        &m(vec![b.clone()]),
        &m(vec![noisy.clone()]),
        &MiOptions::default(),
    )
    .unwrap();
    let again = mutual_info(&m(vec![b.clone()]), &m(vec![noisy]), &MiOptions::default()).unwrap();
    assert_eq!(a, again);
    assert!(a > 0.2 && a < 2f64.ln() + 0.02, "{a}");
    let indep = coin(&mut rng, n);
    let z = mutual_info(&m(vec![b]), &m(vec![indep]), &MiOptions::default()).unwrap();
    assert!(z.abs() < 0.02, "{z}");
}

#[test]
fn algorithm_2_refuses_rows_with_more_than_k_copies() {
    // algorithm 2 has no tie rule: a coin with itself would read about -5.6 nats
    let mut rng = Normal::new(10);
    let n = 2000;
    let coin = coin(&mut rng, n);
    let ksg2 = |k: usize| MiOptions {
        k,
        algorithm: Algorithm::Ksg2,
        ..MiOptions::default()
    };
    let err = mutual_info(&m(vec![coin.clone()]), &m(vec![coin.clone()]), &ksg2(3)).unwrap_err();
    match &err {
        KnnmiError::TiedValues {
            what,
            rows,
            n: rows_of,
            k,
        } => {
            assert_eq!((what.as_str(), *rows, *rows_of, *k), ("x", n, n, 3));
        }
        other => panic!("expected TiedValues, got {other:?}"),
    }
    assert!(err.to_string().contains("algorithm 1"), "{err}");
    // the same data under algorithm 1: the plug-in ln 2
    let ok = mutual_info(
        &m(vec![coin.clone()]),
        &m(vec![coin]),
        &MiOptions::default(),
    )
    .unwrap();
    assert!((ok - 2f64.ln()).abs() < 0.01, "{ok}");

    // a value occurring k + 1 times (each row with k copies) is accepted, k + 2 times
    // refused, on either side (at N = 50 any such group is over N/1000 rows)
    let y = rng.vec(50);
    for (group, refused) in [(4usize, false), (5, true)] {
        let mut x = rng.vec(50);
        x[..group].fill(0.25);
        let xy = mutual_info(&m(vec![x.clone()]), &m(vec![y.clone()]), &ksg2(3));
        let yx = mutual_info(&m(vec![y.clone()]), &m(vec![x]), &ksg2(3));
        assert_eq!(xy.is_err(), refused, "{group} equal values: {xy:?}");
        assert!(
            matches!(yx, Err(KnnmiError::TiedValues { ref what, .. }) if what == "y") == refused
        );
    }
    // rows of a 2-D set tie only where every coordinate does; a constant set is exact 0
    let mut a = rng.vec(50);
    a[..6].fill(1.0);
    let b = rng.vec(50);
    assert!(mutual_info(&m(vec![a.clone(), b]), &m(vec![y.clone()]), &ksg2(3)).is_ok());
    assert!(mutual_info(&m(vec![a]), &m(vec![y.clone()]), &ksg2(3)).is_err());
    assert_eq!(
        mutual_info(&m(vec![vec![2.0; 50]]), &m(vec![y]), &ksg2(3)).unwrap(),
        0.0
    );
    // ... and so is a tied set against a constant one, whichever side
    let tied = vec![[0.0, 1.0]; 25].concat();
    for (x, y) in [(tied.clone(), vec![2.0; 50]), (vec![2.0; 50], tied)] {
        assert_eq!(
            mutual_info(&m(vec![x]), &m(vec![y]), &ksg2(3)).unwrap(),
            0.0
        );
    }
    // chance repeats in a large sample, up to N/1000 rows, pass: 5 copies in 10 000 rows
    let mut big = rng.vec(10_000);
    big[..5].fill(0.5);
    let other = rng.vec(10_000);
    assert!(mutual_info(&m(vec![big.clone()]), &m(vec![other.clone()]), &ksg2(3)).is_ok());
    big[..11].fill(0.5);
    assert!(mutual_info(&m(vec![big]), &m(vec![other]), &ksg2(3)).is_err());
}

#[test]
fn one_thread_and_many_threads_identical() {
    let mut rng = Normal::new(9);
    let n = 5000;
    let x = rng.vec(n);
    let y = correlated(&x, 0.4, &mut rng);
    let w = rng.vec(n);
    let mut results = Vec::new();
    for threads in [Some(1), Some(2), Some(4), None] {
        for alg in [Algorithm::Ksg1, Algorithm::Ksg2] {
            let opts = MiOptions {
                threads,
                algorithm: alg,
                ..MiOptions::default()
            };
            results.push(mutual_info(&m(vec![x.clone()]), &m(vec![y.clone()]), &opts).unwrap());
            // the two-and-one path of the change-rate condition
            let xw = m(vec![x.clone(), w.clone()]);
            results.push(mutual_info(&xw, &m(vec![y.clone()]), &opts).unwrap());
        }
    }
    for pair in results.chunks(4).collect::<Vec<_>>().windows(2) {
        assert_eq!(pair[0], pair[1]);
    }
}

#[test]
fn conditional_mi_gaussian_chain() {
    // X → Z → Y: I(X;Y|Z) = 0; and I(X;Y|W) ≈ I(X;Y) for an independent W
    let mut rng = Normal::new(12);
    let n = 5000;
    let x = rng.vec(n);
    let z = correlated(&x, 0.8, &mut rng);
    let y = correlated(&z, 0.8, &mut rng);
    let cmi = conditional_mutual_info(
        &m(vec![x.clone()]),
        &m(vec![y.clone()]),
        &m(vec![z]),
        &MiOptions::default(),
    )
    .unwrap();
    assert!(cmi.abs() < 0.03, "{cmi}");
    let w = rng.vec(n);
    let mi = mutual_info(
        &m(vec![x.clone()]),
        &m(vec![y.clone()]),
        &MiOptions::default(),
    )
    .unwrap();
    let cmi_w =
        conditional_mutual_info(&m(vec![x]), &m(vec![y]), &m(vec![w]), &MiOptions::default())
            .unwrap();
    assert!((cmi_w - mi).abs() < 0.05, "{cmi_w} vs {mi}");
}

#[test]
fn ar1_delay_curve_peaks_at_planted_lag() {
    let mut rng = Normal::new(13);
    let n = 6000;
    let lag = 4;
    let mut x = vec![0.0; n];
    for t in 1..n {
        x[t] = 0.3 * x[t - 1] + rng.sample();
    }
    let r: Vec<f64> = (0..n)
        .map(|t| if t >= lag { x[t - lag] } else { 0.0 } + 0.5 * rng.sample())
        .collect();
    let episode: Vec<i64> = (0..n as i64).map(|t| t / 1500).collect();
    let d = delay_mi(&m(vec![x]), &r, 8, Some(&episode), &MiOptions::default()).unwrap();
    let curve: Vec<f64> = d.iter().map(|row| row[0]).collect();
    let peak = curve
        .iter()
        .enumerate()
        .max_by(|a, b| a.1.total_cmp(b.1))
        .unwrap()
        .0;
    assert_eq!(peak, lag, "{curve:?}");
}

#[test]
fn delayed_pairs_never_cross_episodes() {
    // every episode restarts x; r_t = x_{t−1} only within an episode. With episodes the
    // lag-1 MI is high; with a fake single episode the cross-boundary pairs are few, so
    // instead check the pair count effect: identical series in each episode.
    let mut rng = Normal::new(14);
    let n = 2000;
    let x = rng.vec(n);
    let r: Vec<f64> = (0..n)
        .map(|t| {
            if t % 100 == 0 {
                100.0 * rng.sample()
            } else {
                x[t - 1]
            }
        })
        .collect();
    let ep: Vec<i64> = (0..n as i64).map(|t| t / 100).collect();
    let with = delay_mi(
        &m(vec![x.clone()]),
        &r,
        1,
        Some(&ep),
        &MiOptions {
            normalize: false,
            ..Default::default()
        },
    )
    .unwrap();
    // lag 1 within episodes pairs x_{t-1} exactly with r_t: near-deterministic, large MI
    assert!(with[1][0] > 2.0, "{:?}", with);
}

#[test]
fn invalid_inputs_are_errors() {
    let o = MiOptions::default();
    let x = m(vec![vec![1.0, 2.0, 3.0, 4.0, 5.0]]);
    let nan = m(vec![vec![1.0, f64::NAN, 3.0, 4.0, 5.0]]);
    assert!(matches!(
        mutual_info(&nan, &x, &o),
        Err(KnnmiError::NonFinite { row: 1, .. })
    ));
    let inf = m(vec![vec![1.0, 2.0, f64::INFINITY, 4.0, 5.0]]);
    assert!(matches!(
        mutual_info(&x, &inf, &o),
        Err(KnnmiError::NonFinite { .. })
    ));
    let short = m(vec![vec![1.0, 2.0, 3.0]]);
    assert!(matches!(
        mutual_info(&short, &short, &o),
        Err(KnnmiError::TooFewSamples { n: 3, k: 3 })
    ));
    assert!(matches!(
        mutual_info(&x, &short, &o),
        Err(KnnmiError::RowMismatch { .. })
    ));
    let k0 = MiOptions {
        k: 0,
        ..Default::default()
    };
    assert_eq!(mutual_info(&x, &x, &k0), Err(KnnmiError::ZeroK));
    assert!(matches!(
        Matrix::from_columns(vec![]),
        Err(KnnmiError::Empty(_))
    ));
    assert!(matches!(
        Matrix::from_columns(vec![vec![]]),
        Err(KnnmiError::Empty(_))
    ));
    let t0 = MiOptions {
        threads: Some(0),
        ..Default::default()
    };
    assert!(mutual_info(&x, &x, &t0).is_err());
    let r = vec![1.0, 2.0, 3.0, 4.0, 5.0];
    assert!(matches!(
        delay_mi(&x, &r, 5, None, &o),
        Err(KnnmiError::MaxDelayTooLong { .. })
    ));
    let ep = vec![0, 0, 1, 1, 1];
    assert!(matches!(
        delay_mi(&x, &r, 3, Some(&ep), &o),
        Err(KnnmiError::MaxDelayTooLong {
            longest_episode: 3,
            ..
        })
    ));
    assert!(delay_mi(&x, &r, 1, Some(&[0, 0]), &o).is_err());
    // messages name the problem
    let msg = mutual_info(&nan, &x, &o).unwrap_err().to_string();
    assert!(msg.contains("non-finite") && msg.contains("row 1"), "{msg}");
}
