//! How good the labels are: per labeller its gold accuracy, its self-consistency on
//! deliberate repeats and its agreement with the other labellers of the same pairs; per run
//! Krippendorff's α between labellers (issue 17, item 4).
//!
//! α follows Krippendorff, "Computing Krippendorff's Alpha-Reliability" (2011), for nominal
//! data: the four choices are the categories, a query with at least two labels is a unit, and
//! α = 1 − D_o / D_e, observed over expected disagreement, from the coincidence matrix.
//! The test below reproduces the paper's worked example (α = 0.743).

use std::collections::HashMap;

use wire::{Agreement, Choice};

use crate::store::queries::QualityRow;

/// α over units given as their count of each category (at least two labels to count).
pub fn krippendorff_alpha<const C: usize>(units: impl IntoIterator<Item = [u64; C]>) -> Agreement {
    // n_c: how often each category is pairable; D_o's sum over units of
    // (m_u² − Σ_c n_uc²) / (m_u − 1), the off-diagonal mass of the coincidence matrix.
    let mut totals = [0u64; C];
    let mut observed = 0.0;
    let (mut queries, mut labels) = (0u64, 0u64);
    for unit in units {
        let m: u64 = unit.iter().sum();
        if m < 2 {
            continue;
        }
        let same: u64 = unit.iter().map(|n| n * n).sum();
        observed += (m * m - same) as f64 / (m - 1) as f64;
        for (total, n) in totals.iter_mut().zip(unit) {
            *total += n;
        }
        queries += 1;
        labels += m;
    }
    let n = labels as f64;
    let expected = n * n - totals.iter().map(|&t| (t * t) as f64).sum::<f64>();
    Agreement {
        // No disagreement to expect (every label the same choice, or none): α is undefined.
        alpha: (expected > 0.0).then(|| 1.0 - (n - 1.0) * observed / expected),
        queries,
        labels,
    }
}

/// The four choices as α's categories.
pub fn category(choice: Choice) -> usize {
    match choice {
        Choice::Left => 0,
        Choice::Right => 1,
        Choice::Equal => 2,
        Choice::Incomparable => 3,
    }
}

/// A choice with left and right exchanged (the same judgement of the clips shown swapped).
pub fn swap(choice: Choice) -> Choice {
    match choice {
        Choice::Left => Choice::Right,
        Choice::Right => Choice::Left,
        other => other,
    }
}

/// One labeller's quality figures: (how many, how many of them agreed) for each.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Figures {
    pub gold: (u64, u64),
    pub repeats: (u64, u64),
    pub pairs: (u64, u64),
}

/// A share, `None` of nothing.
pub fn share((n, agreed): (u64, u64)) -> Option<f64> {
    (n > 0).then(|| agreed as f64 / n as f64)
}

/// Every labeller's figures from the labels of every run.
pub fn figures(rows: &[QualityRow]) -> HashMap<i64, Figures> {
    let mut by_labeller: HashMap<i64, Figures> = HashMap::new();
    // Preference labels by query, and each labeller's answer to each query.
    let mut by_query: HashMap<i64, Vec<(i64, Choice)>> = HashMap::new();
    for row in rows
        .iter()
        .filter(|r| r.gold.is_none() && r.repeat_of.is_none())
    {
        by_query
            .entry(row.query_id)
            .or_default()
            .push((row.labeller_id, row.choice));
    }
    for row in rows {
        let figures = by_labeller.entry(row.labeller_id).or_default();
        if let Some(gold) = row.gold {
            figures.gold.0 += 1;
            figures.gold.1 += u64::from(row.choice == gold);
        } else if let Some(original) = row.repeat_of {
            let first = by_query
                .get(&original)
                .and_then(|labels| labels.iter().find(|(l, _)| *l == row.labeller_id));
            if let Some(&(_, first)) = first {
                let again = if row.swapped {
                    swap(row.choice)
                } else {
                    row.choice
                };
                figures.repeats.0 += 1;
                figures.repeats.1 += u64::from(again == first);
            }
        }
    }
    for labels in by_query.values() {
        for &(a, choice_a) in labels {
            let figures = by_labeller.entry(a).or_default();
            for &(b, choice_b) in labels {
                if a != b {
                    figures.pairs.0 += 1;
                    figures.pairs.1 += u64::from(choice_a == choice_b);
                }
            }
        }
    }
    by_labeller
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Krippendorff (2011), §C: four observers, twelve units, values 1–5, some missing;
    /// nominal α = 0.743.
    #[test]
    fn alpha_matches_krippendorffs_worked_example() {
        let observers: [[u8; 12]; 4] = [
            [1, 2, 3, 3, 2, 1, 4, 1, 2, 0, 0, 0],
            [1, 2, 3, 3, 2, 2, 4, 1, 2, 5, 0, 3],
            [0, 3, 3, 3, 2, 3, 4, 2, 2, 5, 1, 0],
            [1, 2, 3, 3, 2, 4, 4, 1, 2, 5, 1, 0],
        ];
        let units = (0..12).map(|u| {
            let mut counts = [0u64; 5];
            for observer in &observers {
                if observer[u] > 0 {
                    counts[usize::from(observer[u] - 1)] += 1;
                }
            }
            counts
        });
        let agreement = krippendorff_alpha(units);
        let alpha = agreement.alpha.expect("defined");
        assert!((alpha - 0.743).abs() < 5e-4, "α = {alpha}");
        // Unit 12 has one value: not pairable.
        assert_eq!((agreement.queries, agreement.labels), (11, 40));
    }

    #[test]
    fn alpha_is_one_for_perfect_agreement_and_undefined_without_variety() {
        let agreement = krippendorff_alpha([[2, 0, 0, 0], [0, 3, 0, 0]]);
        assert_eq!(agreement.alpha, Some(1.0));
        assert_eq!(krippendorff_alpha([[2, 0, 0, 0], [3, 0, 0, 0]]).alpha, None);
        assert_eq!(krippendorff_alpha([[1, 0, 0, 0]]).alpha, None);
        // Two labellers who always disagree do worse than chance.
        let against = krippendorff_alpha([[1, 1, 0, 0], [1, 1, 0, 0]]);
        assert!(against.alpha.expect("defined") < 0.0);
    }

    fn row(query_id: i64, labeller_id: i64, choice: Choice) -> QualityRow {
        QualityRow {
            query_id,
            labeller_id,
            choice,
            gold: None,
            repeat_of: None,
            swapped: false,
        }
    }

    #[test]
    fn gold_repeats_and_pairs_per_labeller() {
        let rows = [
            row(1, 1, Choice::Left),
            row(1, 2, Choice::Left),
            row(1, 3, Choice::Right),
            QualityRow {
                gold: Some(Choice::Right),
                ..row(2, 1, Choice::Right)
            },
            QualityRow {
                gold: Some(Choice::Right),
                ..row(2, 2, Choice::Left)
            },
            // A repeat of query 1 with the clips swapped: "right" is labeller 1's "left".
            QualityRow {
                repeat_of: Some(1),
                swapped: true,
                ..row(3, 1, Choice::Right)
            },
            QualityRow {
                repeat_of: Some(1),
                swapped: true,
                ..row(3, 3, Choice::Right)
            },
        ];
        let f = figures(&rows);
        assert_eq!(f[&1].gold, (1, 1));
        assert_eq!(f[&2].gold, (1, 0));
        assert_eq!(f[&1].repeats, (1, 1));
        assert_eq!(f[&3].repeats, (1, 0));
        assert_eq!(f[&1].pairs, (2, 1));
        assert_eq!(f[&3].pairs, (2, 0));
        assert_eq!(share(f[&2].pairs), Some(0.5));
        assert_eq!(share((0, 0)), None);
    }
}
