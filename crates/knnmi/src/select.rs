//! `select`: the four conditions and their thresholds turned into a per-channel decision
//! and history length (docs/design.md "The four decision conditions").
//!
//! [`decide`] is the rule, the one place it is written: [`select`],
//! [`Selection::with_thresholds`] and the Python package all call it. Per channel i
//! (relevance a_i, change rate b_i, delay curve D_i(d), redundancy):
//! * (a) relevant when a_i ≥ θ_a; (b) related when b_i > θ_b (the reference is related);
//!   (c) delayed when some D_i(d) ≥ θ_c;
//! * history length L_i = 1 + the largest d with D_i(d) ≥ θ_c, or 1 when none reaches
//!   θ_c (the current value is always kept); optional tiers round L_i up to the next tier
//!   (the last tier caps it);
//! * (d) redundancy: channels are visited by decreasing relevance (ties and NaN: see
//!   [`decide`]); a channel whose MI with an already kept channel is ≥ θ_d is dropped
//!   (L = 0) as redundant with the first such kept channel;
//! * key channels are relevant, related and delayed, and not redundant.
//!
//! Automatic thresholds (`ThresholdMode::Auto`): θ_a, θ_b and θ_c are the (1 − α)
//! quantiles of the permutation null of the *largest* statistic of each family (all
//! channels for (a) and (b), all channels × delays for (c)), which controls the
//! family-wise error rate at α: a channel of pure noise is called key, or given history,
//! with probability at most α. Rewards are block-shuffled within episodes. θ_d stays as
//! given: redundancy is an effect size, not a significance question.

use std::cmp::Ordering;

use serde::{Deserialize, Serialize};

use crate::conditions::{
    argmax, change_rate_unchecked, check_delay, check_xr, delay_mi_targets, delayed_rows,
    redundancy_unchecked,
};
use crate::error::{KnnmiError, Result};
use crate::ksg::{Algorithm, MiOptions};
use crate::matrix::Matrix;
use crate::parallel;
use crate::permutation::{block_permutation, p_value, quantile, rng_for};

/// The selection format tag written into JSON.
pub const SELECTION_FORMAT: &str = "htssac.selection/1";

/// The four thresholds, in nats.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Thresholds {
    /// (a) relevance: key when I(X_i; R) ≥ θ_a.
    pub theta_a: f64,
    /// (b) change rate: related when ΔI_j > θ_b.
    pub theta_b: f64,
    /// (c) delay MI: history up to the largest d with D_i(d) ≥ θ_c (paper: 0.3).
    pub theta_c: f64,
    /// (d) redundancy: the less relevant of a pair with I(X_i; X_j) ≥ θ_d is dropped.
    pub theta_d: f64,
}

impl Default for Thresholds {
    fn default() -> Self {
        Thresholds {
            theta_a: 0.05,
            theta_b: 0.0,
            theta_c: 0.3,
            theta_d: 1.0,
        }
    }
}

impl Thresholds {
    fn validate(&self) -> Result<()> {
        for (name, v) in [
            ("theta_a", self.theta_a),
            ("theta_b", self.theta_b),
            ("theta_c", self.theta_c),
            ("theta_d", self.theta_d),
        ] {
            if !v.is_finite() {
                return Err(KnnmiError::BadThreshold {
                    name: name.into(),
                    value: v,
                });
            }
        }
        Ok(())
    }
}

/// Given thresholds, or thresholds from permutation tests.
#[derive(Debug, Clone, PartialEq)]
pub enum ThresholdMode {
    /// Use these thresholds.
    Manual(Thresholds),
    /// θ_a, θ_b, θ_c from max-statistic permutation nulls at level `alpha`.
    Auto {
        alpha: f64,
        permutations: usize,
        seed: u64,
        theta_d: f64,
    },
}

/// Options of [`select`].
#[derive(Debug, Clone, PartialEq)]
pub struct SelectOptions {
    /// Largest delay of condition (c) (default 10).
    pub max_delay: usize,
    /// Thresholds (default: manual, [`Thresholds::default`]).
    pub mode: ThresholdMode,
    /// Estimator options.
    pub mi: MiOptions,
    /// Block length of the reward shuffles in auto mode (default 2 · (max_delay + 1)).
    pub block_length: Option<usize>,
    /// Optional history tiers (e.g. `[1, 5, 10]`): each length is rounded up to a tier,
    /// and one beyond the last tier is cut to it.
    pub tiers: Option<Vec<usize>>,
}

impl Default for SelectOptions {
    fn default() -> Self {
        SelectOptions {
            max_delay: 10,
            mode: ThresholdMode::Manual(Thresholds::default()),
            mi: MiOptions::default(),
            block_length: None,
            tiers: None,
        }
    }
}

/// Permutation details of an automatic selection.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AutoDetails {
    /// Family-wise error level.
    pub alpha: f64,
    /// Number of surrogates.
    pub permutations: usize,
    /// Shuffle seed.
    pub seed: u64,
    /// Reward block length.
    pub block_length: usize,
    /// Max-statistic adjusted p-values of the relevances.
    pub relevance_p: Vec<f64>,
    /// Adjusted p-values of the change rates (1 at the reference).
    pub change_rate_p: Vec<f64>,
    /// Adjusted p-values of the delay MI, (max_delay + 1) × d.
    pub delay_mi_p: Vec<Vec<f64>>,
}

/// The outcome of [`select`]: decisions and every MI table computed.
#[derive(Debug, Clone, PartialEq)]
pub struct Selection {
    /// Channel names, in column order.
    pub channel_names: Vec<String>,
    /// History length per channel (0 = dropped), in column order.
    pub history_lengths: Vec<usize>,
    /// Channels meeting (a), (b) and (c) and not redundant.
    pub key_channels: Vec<String>,
    /// Channels dropped as redundant.
    pub dropped_channels: Vec<String>,
    /// For each channel, the kept channel it was found redundant with.
    pub redundant_with: Vec<Option<String>>,
    /// The change-rate reference (the most relevant channel).
    pub reference: String,
    /// Thresholds used.
    pub thresholds: Thresholds,
    /// (a) I(X_i; R).
    pub relevance: Vec<f64>,
    /// (b) ΔI_j (0 at the reference).
    pub change_rate: Vec<f64>,
    /// (c) D_i(d): row d holds I(X_{t−d}; R_t) for every channel.
    pub delay_mi: Vec<Vec<f64>>,
    /// (d) I(X_i; X_j), symmetric, NaN diagonal.
    pub redundancy: Vec<Vec<f64>>,
    /// Neighbours used.
    pub k: usize,
    /// Estimator used.
    pub algorithm: Algorithm,
    /// Largest delay.
    pub max_delay: usize,
    /// Number of samples.
    pub n_samples: usize,
    /// History tiers, if used.
    pub tiers: Option<Vec<usize>>,
    /// Permutation details when thresholds were automatic.
    pub auto: Option<AutoDetails>,
}

#[derive(Serialize, Deserialize)]
struct Wire {
    format: String,
    channel_names: Vec<String>,
    history_lengths: serde_json::Map<String, serde_json::Value>,
    width: usize,
    key_channels: Vec<String>,
    dropped_channels: Vec<String>,
    redundant_with: serde_json::Map<String, serde_json::Value>,
    reference: String,
    thresholds: Thresholds,
    threshold_mode: String,
    k: usize,
    algorithm: u32,
    max_delay: usize,
    n_samples: usize,
    tiers: Option<Vec<usize>>,
    relevance: Vec<f64>,
    change_rate: Vec<f64>,
    delay_mi: Vec<Vec<f64>>,
    redundancy: Vec<Vec<Option<f64>>>,
    auto: Option<AutoDetails>,
}

impl Selection {
    /// Width of the flat history vector: the sum of the history lengths.
    pub fn width(&self) -> usize {
        self.history_lengths.iter().sum()
    }

    /// The same tables decided again under other thresholds (and tiers): no estimate is
    /// recomputed, so a threshold grid (the paper's Table 6) costs nothing. The result is
    /// a manual selection (no permutation details).
    pub fn with_thresholds(
        &self,
        thresholds: Thresholds,
        tiers: Option<Vec<usize>>,
    ) -> Result<Selection> {
        let decisions = decide(&self.tables()?, &thresholds, tiers.as_deref())?;
        Ok(Selection {
            thresholds,
            tiers,
            auto: None,
            ..self.clone()
        }
        .decided(decisions))
    }

    /// The four tables, with the reference as an index (checked: see [`Tables::check`]).
    pub fn tables(&self) -> Result<Tables> {
        let reference = self
            .channel_names
            .iter()
            .position(|n| *n == self.reference)
            .ok_or_else(|| KnnmiError::UnknownChannel(self.reference.clone()))?;
        let tables = Tables {
            reference,
            relevance: self.relevance.clone(),
            change_rate: self.change_rate.clone(),
            delay_mi: self.delay_mi.clone(),
            redundancy: self.redundancy.clone(),
        };
        tables.check()?;
        if tables.relevance.len() != self.channel_names.len() {
            return Err(KnnmiError::InvalidArgument(format!(
                "the tables have {} channels but the selection names {}",
                tables.relevance.len(),
                self.channel_names.len()
            )));
        }
        Ok(tables)
    }

    /// This selection with `decisions` (in column order) as its per-channel outcome.
    fn decided(mut self, decisions: Decisions) -> Selection {
        let names = &self.channel_names;
        let pick = |flags: &[bool]| -> Vec<String> {
            names
                .iter()
                .zip(flags)
                .filter(|(_, &f)| f)
                .map(|(n, _)| n.clone())
                .collect()
        };
        let dropped: Vec<bool> = decisions
            .redundant_with
            .iter()
            .map(Option::is_some)
            .collect();
        self.key_channels = pick(&decisions.key);
        self.dropped_channels = pick(&dropped);
        self.redundant_with = decisions
            .redundant_with
            .iter()
            .map(|w| w.map(|j| names[j].clone()))
            .collect();
        self.history_lengths = decisions.history_lengths;
        self
    }

    /// The JSON form (`format`, `channel_names`, `history_lengths` as an object in channel
    /// order, decisions, thresholds and every table; NaN as null).
    pub fn to_json(&self) -> String {
        let wire = Wire {
            format: SELECTION_FORMAT.into(),
            channel_names: self.channel_names.clone(),
            history_lengths: self
                .channel_names
                .iter()
                .zip(&self.history_lengths)
                .map(|(n, &l)| (n.clone(), serde_json::Value::from(l)))
                .collect(),
            width: self.width(),
            key_channels: self.key_channels.clone(),
            dropped_channels: self.dropped_channels.clone(),
            redundant_with: self
                .channel_names
                .iter()
                .zip(&self.redundant_with)
                .filter_map(|(n, w)| {
                    w.as_ref()
                        .map(|w| (n.clone(), serde_json::Value::from(w.clone())))
                })
                .collect(),
            reference: self.reference.clone(),
            thresholds: self.thresholds,
            threshold_mode: if self.auto.is_some() {
                "auto"
            } else {
                "manual"
            }
            .into(),
            k: self.k,
            algorithm: self.algorithm.number(),
            max_delay: self.max_delay,
            n_samples: self.n_samples,
            tiers: self.tiers.clone(),
            relevance: self.relevance.clone(),
            change_rate: self.change_rate.clone(),
            delay_mi: self.delay_mi.clone(),
            redundancy: self
                .redundancy
                .iter()
                .map(|row| {
                    row.iter()
                        .map(|&v| if v.is_finite() { Some(v) } else { None })
                        .collect()
                })
                .collect(),
            auto: self.auto.clone(),
        };
        serde_json::to_string_pretty(&wire).expect("selection serialises")
    }

    /// Parse the JSON form written by [`Selection::to_json`].
    pub fn from_json(text: &str) -> Result<Selection> {
        let w: Wire = serde_json::from_str(text)
            .map_err(|e| KnnmiError::Input(format!("not a knnmi selection JSON: {e}")))?;
        let d = w.channel_names.len();
        let mut history_lengths = Vec::with_capacity(d);
        for name in &w.channel_names {
            let l = w
                .history_lengths
                .get(name)
                .and_then(|v| v.as_u64())
                .ok_or_else(|| {
                    KnnmiError::Input(format!("history_lengths has no length for {name:?}"))
                })?;
            history_lengths.push(l as usize);
        }
        let sel = Selection {
            redundant_with: w
                .channel_names
                .iter()
                .map(|n| {
                    w.redundant_with
                        .get(n)
                        .and_then(|v| v.as_str())
                        .map(String::from)
                })
                .collect(),
            channel_names: w.channel_names,
            history_lengths,
            key_channels: w.key_channels,
            dropped_channels: w.dropped_channels,
            reference: w.reference,
            thresholds: w.thresholds,
            relevance: w.relevance,
            change_rate: w.change_rate,
            delay_mi: w.delay_mi,
            redundancy: w
                .redundancy
                .into_iter()
                .map(|row| row.into_iter().map(|v| v.unwrap_or(f64::NAN)).collect())
                .collect(),
            k: w.k,
            algorithm: Algorithm::from_number(w.algorithm)?,
            max_delay: w.max_delay,
            n_samples: w.n_samples,
            tiers: w.tiers,
            auto: w.auto,
        };
        let bad = |m: String| Err(KnnmiError::Input(format!("selection JSON: {m}")));
        if let Err(e) = sel.tables() {
            return bad(e.to_string());
        }
        if sel.delay_mi.len() != sel.max_delay + 1 {
            return bad(format!(
                "delay_mi has {} rows but max_delay is {} (one row per delay 0..={})",
                sel.delay_mi.len(),
                sel.max_delay,
                sel.max_delay
            ));
        }
        Ok(sel)
    }
}

/// The MI tables of the four conditions, before any threshold is applied.
#[derive(Debug, Clone, PartialEq)]
pub struct Tables {
    /// Index of the change-rate reference.
    pub reference: usize,
    /// (a), one entry per channel.
    pub relevance: Vec<f64>,
    /// (b), one entry per channel.
    pub change_rate: Vec<f64>,
    /// (c), (max_delay + 1) rows × d channels.
    pub delay_mi: Vec<Vec<f64>>,
    /// (d), d × d (the diagonal is not read; NaN there is the convention).
    pub redundancy: Vec<Vec<f64>>,
}

impl Tables {
    /// The number of channels.
    pub fn n_channels(&self) -> usize {
        self.relevance.len()
    }

    /// Checks that the tables agree in shape (d channels everywhere, at least one delay
    /// row) and that the reference is one of the channels. Values are not checked: NaN
    /// and ±inf are allowed and have the meaning given in [`decide`].
    pub fn check(&self) -> Result<()> {
        let d = self.n_channels();
        let bad = |m: String| Err(KnnmiError::InvalidArgument(m));
        if d == 0 {
            return bad("the tables have no channels (relevance is empty)".into());
        }
        if self.change_rate.len() != d {
            return bad(format!(
                "change_rate has {} entries but relevance has {d} (one per channel)",
                self.change_rate.len()
            ));
        }
        if self.delay_mi.is_empty() {
            return bad("delay_mi has no rows (it needs one per delay 0..=max_delay)".into());
        }
        if let Some((lag, row)) = self.delay_mi.iter().enumerate().find(|(_, r)| r.len() != d) {
            return bad(format!(
                "delay_mi row {lag} has {} entries but there are {d} channels",
                row.len()
            ));
        }
        if self.redundancy.len() != d {
            return bad(format!(
                "redundancy has {} rows but there are {d} channels (it is d × d)",
                self.redundancy.len()
            ));
        }
        if let Some((i, row)) = self
            .redundancy
            .iter()
            .enumerate()
            .find(|(_, r)| r.len() != d)
        {
            return bad(format!(
                "redundancy row {i} has {} entries but there are {d} channels (it is d × d)",
                row.len()
            ));
        }
        if self.reference >= d {
            return bad(format!(
                "reference index {} is out of range for {d} channels",
                self.reference
            ));
        }
        Ok(())
    }
}

/// The per-channel outcome of the four conditions under one threshold setting, in
/// column order.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Decisions {
    /// History length: 0 when dropped as redundant, otherwise at least 1 (after tiers).
    pub history_lengths: Vec<usize>,
    /// Key: relevant, related and delayed, and not redundant.
    pub key: Vec<bool>,
    /// (a) relevance ≥ θ_a.
    pub relevant: Vec<bool>,
    /// (b) change rate > θ_b; the reference is related.
    pub related: Vec<bool>,
    /// (c) some D_i(d) ≥ θ_c.
    pub delayed: Vec<bool>,
    /// (d) the more relevant kept channel this one is redundant with (it is then dropped).
    pub redundant_with: Vec<Option<usize>>,
}

/// The decision rule of docs/design.md on `tables` under `thresholds` and optional `tiers`
/// (see the module documentation); every caller of the rule goes through here.
///
/// Non-finite entries compare as IEEE numbers: NaN meets no threshold and is not
/// redundant with anything, +inf meets every threshold. For the redundancy order,
/// channels are sorted by decreasing relevance with NaN last; equal relevances (and
/// NaNs) keep column order, so the earlier channel counts as the more relevant.
///
/// Errors: a threshold that is not finite, tiers that are not increasing lengths ≥ 1,
/// tables whose shapes disagree, a reference out of range.
pub fn decide(
    tables: &Tables,
    thresholds: &Thresholds,
    tiers: Option<&[usize]>,
) -> Result<Decisions> {
    thresholds.validate()?;
    check_tiers(tiers)?;
    tables.check()?;
    let d = tables.n_channels();
    let lag_rows = &tables.delay_mi;
    let relevant: Vec<bool> = tables
        .relevance
        .iter()
        .map(|&v| v >= thresholds.theta_a)
        .collect();
    let related: Vec<bool> = (0..d)
        .map(|i| i == tables.reference || tables.change_rate[i] > thresholds.theta_b)
        .collect();
    // the largest delay at which D_i(d) reaches θ_c, if any
    let last_lag: Vec<Option<usize>> = (0..d)
        .map(|i| {
            (0..lag_rows.len())
                .rev()
                .find(|&lag| lag_rows[lag][i] >= thresholds.theta_c)
        })
        .collect();
    let delayed: Vec<bool> = last_lag.iter().map(Option::is_some).collect();

    let mut order: Vec<usize> = (0..d).collect();
    let rel = &tables.relevance;
    order.sort_by(|&a, &b| match (rel[a].is_nan(), rel[b].is_nan()) {
        (false, false) => rel[b].partial_cmp(&rel[a]).unwrap_or(Ordering::Equal),
        (nan_a, nan_b) => nan_a.cmp(&nan_b),
    });
    let mut kept: Vec<usize> = Vec::with_capacity(d);
    let mut redundant_with = vec![None; d];
    for &i in &order {
        match kept
            .iter()
            .find(|&&j| tables.redundancy[i][j] >= thresholds.theta_d)
        {
            Some(&j) => redundant_with[i] = Some(j),
            None => kept.push(i),
        }
    }

    let history_lengths = (0..d)
        .map(|i| {
            if redundant_with[i].is_some() {
                return 0;
            }
            let l = last_lag[i].map_or(1, |lag| lag + 1);
            match tiers {
                Some(t) => t
                    .iter()
                    .copied()
                    .find(|&v| v >= l)
                    .unwrap_or(t[t.len() - 1]),
                None => l,
            }
        })
        .collect();
    let key = (0..d)
        .map(|i| redundant_with[i].is_none() && relevant[i] && related[i] && delayed[i])
        .collect();
    Ok(Decisions {
        history_lengths,
        key,
        relevant,
        related,
        delayed,
        redundant_with,
    })
}

fn check_tiers(tiers: Option<&[usize]>) -> Result<()> {
    if let Some(t) = tiers {
        if t.is_empty() || t.contains(&0) || t.windows(2).any(|w| w[0] >= w[1]) {
            return Err(KnnmiError::InvalidArgument(
                "tiers must be increasing history lengths ≥ 1, e.g. [1, 5, 10]".into(),
            ));
        }
    }
    Ok(())
}

/// Compute the four conditions on X (N × d channels) and reward R (N), then decide.
/// `names` default to "x0", "x1", …; `episode` ids (N) keep delayed pairs inside episodes.
pub fn select(
    x: &Matrix,
    r: &[f64],
    names: Option<Vec<String>>,
    episode: Option<&[i64]>,
    opts: &SelectOptions,
) -> Result<Selection> {
    let mi = &opts.mi;
    let d = x.ncols();
    let names = match names {
        Some(n) => {
            if n.len() != d {
                return Err(KnnmiError::InvalidArgument(format!(
                    "{} channel names given for {d} columns",
                    n.len()
                )));
            }
            let mut seen = std::collections::HashSet::new();
            if let Some(dup) = n.iter().find(|v| !seen.insert(v.as_str())) {
                return Err(KnnmiError::InvalidArgument(format!(
                    "duplicate channel name {dup:?}"
                )));
            }
            n
        }
        None => (0..d).map(|i| format!("x{i}")).collect(),
    };
    check_xr(x, r, Some(&names), mi)?;
    let seg = check_delay(x.nrows(), opts.max_delay, episode, mi.k)?;
    check_tiers(opts.tiers.as_deref())?;
    let block = opts.block_length.unwrap_or(2 * (opts.max_delay + 1));
    if block == 0 {
        return Err(KnnmiError::InvalidArgument(
            "block_length must be at least 1".into(),
        ));
    }
    match &opts.mode {
        ThresholdMode::Manual(t) => t.validate()?,
        ThresholdMode::Auto {
            alpha,
            permutations,
            theta_d,
            ..
        } => {
            if !(*alpha > 0.0 && *alpha < 1.0) {
                return Err(KnnmiError::BadThreshold {
                    name: "alpha".into(),
                    value: *alpha,
                });
            }
            let needed = (1.0 / alpha).ceil() as usize - 1;
            crate::permutation::check_permutations(&seg, *permutations, block)?;
            if *permutations < needed.max(1) {
                return Err(KnnmiError::InvalidArgument(format!(
                    "{permutations} permutations cannot reach alpha = {alpha}: use at least {}",
                    needed.max(1)
                )));
            }
            if !theta_d.is_finite() {
                return Err(KnnmiError::BadThreshold {
                    name: "theta_d".into(),
                    value: *theta_d,
                });
            }
        }
    }
    let rows: Vec<Vec<usize>> = (0..=opts.max_delay)
        .map(|lag| delayed_rows(&seg, lag))
        .collect();
    parallel::install(mi.threads, || {
        let targets: Vec<Vec<f64>> = rows
            .iter()
            .map(|rw| rw.iter().map(|&t| r[t]).collect())
            .collect();
        let delay = delay_mi_targets(x, &rows, &targets, mi);
        // delay 0 pairs every row with its own reward: that is the relevance
        let relevance = delay[0].clone();
        let reference = argmax(&relevance);
        let change = change_rate_unchecked(x, r, reference, mi);
        let redundancy = redundancy_unchecked(x, mi);
        let tables = Tables {
            reference,
            relevance,
            change_rate: change,
            delay_mi: delay,
            redundancy,
        };
        let (thresholds, auto) = match &opts.mode {
            ThresholdMode::Manual(t) => (*t, None),
            ThresholdMode::Auto {
                alpha,
                permutations,
                seed,
                theta_d,
            } => auto_thresholds(
                x,
                r,
                &seg,
                &rows,
                &tables,
                *alpha,
                *permutations,
                *seed,
                *theta_d,
                block,
                mi,
            ),
        };
        let decisions = decide(&tables, &thresholds, opts.tiers.as_deref())?;
        Ok(Selection {
            key_channels: Vec::new(),
            dropped_channels: Vec::new(),
            redundant_with: Vec::new(),
            history_lengths: Vec::new(),
            reference: names[reference].clone(),
            channel_names: names,
            thresholds,
            relevance: tables.relevance,
            change_rate: tables.change_rate,
            delay_mi: tables.delay_mi,
            redundancy: tables.redundancy,
            k: mi.k,
            algorithm: mi.algorithm,
            max_delay: opts.max_delay,
            n_samples: x.nrows(),
            tiers: opts.tiers.clone(),
            auto,
        }
        .decided(decisions))
    })
}

#[allow(clippy::too_many_arguments)]
fn auto_thresholds(
    x: &Matrix,
    r: &[f64],
    seg: &[usize],
    rows: &[Vec<usize>],
    tables: &Tables,
    alpha: f64,
    permutations: usize,
    seed: u64,
    theta_d: f64,
    block: usize,
    mi: &MiOptions,
) -> (Thresholds, Option<AutoDetails>) {
    let max_excluding = |v: &[f64], skip: usize| {
        v.iter()
            .enumerate()
            .filter(|&(i, _)| i != skip)
            .map(|(_, &x)| x)
            .fold(f64::NEG_INFINITY, f64::max)
    };
    // one surrogate: the largest relevance, change rate and delay MI under shuffled rewards
    let nulls: Vec<(f64, f64, f64)> = parallel::map_range(permutations, |p| {
        let mut rng = rng_for(seed, p);
        let targets: Vec<Vec<f64>> = rows
            .iter()
            .map(|rw| {
                let sub_seg: Vec<usize> = rw.iter().map(|&t| seg[t]).collect();
                block_permutation(&sub_seg, block, &mut rng)
                    .into_iter()
                    .map(|m| r[rw[m]])
                    .collect()
            })
            .collect();
        let delay = delay_mi_targets(x, rows, &targets, mi);
        let max_a = delay[0].iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let max_c = delay
            .iter()
            .flatten()
            .copied()
            .fold(f64::NEG_INFINITY, f64::max);
        let change = change_rate_unchecked(x, &targets[0], tables.reference, mi);
        (max_a, max_excluding(&change, tables.reference), max_c)
    });
    let (na, nb, nc): (Vec<f64>, Vec<f64>, Vec<f64>) = nulls.iter().fold(
        (Vec::new(), Vec::new(), Vec::new()),
        |mut acc, &(a, b, c)| {
            acc.0.push(a);
            acc.1.push(b);
            acc.2.push(c);
            acc
        },
    );
    let q = 1.0 - alpha;
    let thresholds = Thresholds {
        theta_a: quantile(&na, q),
        theta_b: quantile(&nb, q),
        theta_c: quantile(&nc, q),
        theta_d,
    };
    let details = AutoDetails {
        alpha,
        permutations,
        seed,
        block_length: block,
        relevance_p: tables.relevance.iter().map(|&v| p_value(v, &na)).collect(),
        change_rate_p: tables
            .change_rate
            .iter()
            .enumerate()
            .map(|(i, &v)| {
                if i == tables.reference {
                    1.0
                } else {
                    p_value(v, &nb)
                }
            })
            .collect(),
        delay_mi_p: tables
            .delay_mi
            .iter()
            .map(|row| row.iter().map(|&v| p_value(v, &nc)).collect())
            .collect(),
    };
    (thresholds, Some(details))
}
