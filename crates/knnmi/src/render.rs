//! The text form of a selection: one row per channel (relevance, change rate, peak delay
//! MI and its lag, history length L, and with automatic thresholds the adjusted p-values of
//! (a) and (c)) and a summary line. `knnmi select` prints it and Python's
//! `Selection.summary()` returns it: there is one renderer.

use std::fmt::Write as _;

use crate::select::Selection;

impl Selection {
    /// The per-channel decision table and the summary line.
    pub fn render(&self) -> String {
        let d = self.channel_names.len();
        let auto = self.auto.is_some();
        let mut rows: Vec<Vec<String>> = Vec::with_capacity(d);
        for i in 0..d {
            let name = &self.channel_names[i];
            let (peak, lag) = self
                .delay_mi
                .iter()
                .enumerate()
                .filter_map(|(lag, row)| row.get(i).map(|&v| (v, lag)))
                .fold((f64::NEG_INFINITY, 0), |best, (v, lag)| {
                    if v > best.0 {
                        (v, lag)
                    } else {
                        best
                    }
                });
            let length = self.history_lengths.get(i).copied().unwrap_or(0);
            let decision = if self.key_channels.contains(name) {
                "key".to_string()
            } else if length == 0 {
                match self.redundant_with.get(i).and_then(Option::as_ref) {
                    Some(other) => format!("dropped (redundant with {other})"),
                    None => "dropped".to_string(),
                }
            } else {
                "kept".to_string()
            };
            let change = if *name == self.reference {
                "ref".to_string()
            } else {
                num(self.change_rate.get(i).copied())
            };
            let mut row = vec![
                name.clone(),
                num(self.relevance.get(i).copied()),
                change,
                num(peak.is_finite().then_some(peak)),
                if peak.is_finite() {
                    lag.to_string()
                } else {
                    "-".into()
                },
                length.to_string(),
            ];
            if let Some(details) = &self.auto {
                // Max-statistic adjusted p-values of (a) and of (c) at the peak lag.
                row.push(pval(details.relevance_p.get(i).copied()));
                row.push(pval(
                    details
                        .delay_mi_p
                        .get(lag)
                        .and_then(|r| r.get(i))
                        .copied()
                        .filter(|_| peak.is_finite()),
                ));
            }
            row.push(decision);
            rows.push(row);
        }
        let mut header = vec![
            "channel",
            "relevance",
            "change rate",
            "peak delay MI",
            "lag",
            "L",
        ];
        if auto {
            header.extend(["p(a)", "p(c)"]);
        }
        header.push("decision");
        let mut widths: Vec<usize> = header.iter().map(|h| h.chars().count()).collect();
        for row in &rows {
            for (w, cell) in widths.iter_mut().zip(row) {
                *w = (*w).max(cell.chars().count());
            }
        }
        let mut text = String::new();
        let line = |cells: &[&str], text: &mut String| {
            let mut l = String::new();
            for (j, cell) in cells.iter().enumerate() {
                let pad = widths[j].saturating_sub(cell.chars().count());
                if j > 0 {
                    l.push_str("  ");
                }
                // Names and decisions left-aligned, numbers right-aligned.
                if j == 0 || j == cells.len() - 1 {
                    l.push_str(cell);
                    l.extend(std::iter::repeat_n(' ', pad));
                } else {
                    l.extend(std::iter::repeat_n(' ', pad));
                    l.push_str(cell);
                }
            }
            text.push_str(l.trim_end());
            text.push('\n');
        };
        line(&header, &mut text);
        for row in &rows {
            let cells: Vec<&str> = row.iter().map(String::as_str).collect();
            line(&cells, &mut text);
        }
        let kept = self.history_lengths.iter().filter(|&&l| l > 0).count();
        let t = &self.thresholds;
        let _ = writeln!(
            text,
            "\nkept {kept} of {d} channels ({} key), dropped {}; input width {} \
             (uniform {}-step history: {}); thresholds ({}): theta_a={:.4} theta_b={:.4} \
             theta_c={:.4} theta_d={:.4}; reference channel: {}",
            self.key_channels.len(),
            d - kept,
            self.width(),
            self.max_delay + 1,
            d * (self.max_delay + 1),
            if auto { "auto, family-wise" } else { "manual" },
            t.theta_a,
            t.theta_b,
            t.theta_c,
            t.theta_d,
            self.reference
        );
        text
    }
}

fn pval(v: Option<f64>) -> String {
    match v {
        Some(p) if p.is_finite() => format!("{p:.3}"),
        _ => "-".into(),
    }
}

fn num(v: Option<f64>) -> String {
    match v {
        Some(x) if x.is_finite() => format!("{x:.4}"),
        Some(x) => x.to_string(),
        None => "-".into(),
    }
}
