//! Answers and their aggregation into μ, the seed's §2.2.1 distribution over {1, 2}.
//!
//! One label maps to μ by the seed's table: left (1, 0), right (0, 1), equal (0.5, 0.5);
//! incomparable is discarded. Several labels for one query are averaged over the ones that are
//! not incomparable; a query whose labels are all incomparable has no μ and is dropped from
//! the preference set.

use serde::{Deserialize, Serialize};

/// A labeller's answer to "which clip is better?".
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "lowercase")]
pub enum Choice {
    /// The left clip (σ¹) is better.
    Left,
    /// The right clip (σ²) is better.
    Right,
    /// Both are equally good.
    Equal,
    /// The labeller cannot tell; the label is discarded.
    Incomparable,
}

impl Choice {
    /// Every choice, in the order the counts list them.
    pub const ALL: [Choice; 4] = [
        Choice::Left,
        Choice::Right,
        Choice::Equal,
        Choice::Incomparable,
    ];

    /// The seed's table: μ over (left, right) for one label, `None` for incomparable.
    pub fn mu(self) -> Option<[f64; 2]> {
        match self {
            Choice::Left => Some([1.0, 0.0]),
            Choice::Right => Some([0.0, 1.0]),
            Choice::Equal => Some([0.5, 0.5]),
            Choice::Incomparable => None,
        }
    }

    /// The lowercase name used on the wire and in the database.
    pub fn as_str(self) -> &'static str {
        match self {
            Choice::Left => "left",
            Choice::Right => "right",
            Choice::Equal => "equal",
            Choice::Incomparable => "incomparable",
        }
    }

    /// The inverse of [`Choice::as_str`].
    pub fn parse(name: &str) -> Option<Choice> {
        Choice::ALL.into_iter().find(|c| c.as_str() == name)
    }

    /// The same judgement about the pair with its clips exchanged: left and right swap,
    /// equal and incomparable stay (the server shows a pair in either order and stores the
    /// answer about the pair as posted).
    pub fn mirrored(self) -> Choice {
        match self {
            Choice::Left => Choice::Right,
            Choice::Right => Choice::Left,
            other => other,
        }
    }
}

/// How many labels of each kind a query received.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct Counts {
    pub left: u32,
    pub right: u32,
    pub equal: u32,
    pub incomparable: u32,
}

impl Counts {
    /// Tally a set of labels that never went through the server (the trainer's synthetic
    /// teacher, tests). The server's counts are tallied once, in SQL, as each label is stored
    /// (the trigger `label_counted`, `migrations/20261213000002_lease_and_label_triggers.sql`).
    pub fn from_choices(choices: impl IntoIterator<Item = Choice>) -> Counts {
        let mut counts = Counts::default();
        for choice in choices {
            match choice {
                Choice::Left => counts.left += 1,
                Choice::Right => counts.right += 1,
                Choice::Equal => counts.equal += 1,
                Choice::Incomparable => counts.incomparable += 1,
            }
        }
        counts
    }

    /// All labels, incomparable ones included.
    pub fn total(&self) -> u32 {
        self.left + self.right + self.equal + self.incomparable
    }

    /// μ averaged over the labels that are not incomparable; `None` when there are none.
    pub fn mu(&self) -> Option<[f64; 2]> {
        let n = self.left + self.right + self.equal;
        if n == 0 {
            return None;
        }
        let n = f64::from(n);
        let half = 0.5 * f64::from(self.equal);
        Some([
            (f64::from(self.left) + half) / n,
            (f64::from(self.right) + half) / n,
        ])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_seed_table() {
        assert_eq!(Choice::Left.mu(), Some([1.0, 0.0]));
        assert_eq!(Choice::Right.mu(), Some([0.0, 1.0]));
        assert_eq!(Choice::Equal.mu(), Some([0.5, 0.5]));
        assert_eq!(Choice::Incomparable.mu(), None);
    }

    #[test]
    fn a_mirrored_choice_has_the_mirrored_mu() {
        for choice in Choice::ALL {
            let mirrored = choice.mirrored().mu().map(|[l, r]| [r, l]);
            assert_eq!(mirrored, choice.mu(), "{choice:?}");
            assert_eq!(choice.mirrored().mirrored(), choice);
        }
        assert_eq!(Choice::Left.mirrored(), Choice::Right);
    }

    #[test]
    fn one_label_aggregates_to_its_own_row_of_the_table() {
        for choice in Choice::ALL {
            assert_eq!(
                Counts::from_choices([choice]).mu(),
                choice.mu(),
                "{choice:?}"
            );
        }
    }

    #[test]
    fn several_labels_average_and_ignore_incomparable() {
        let counts = Counts::from_choices([
            Choice::Left,
            Choice::Left,
            Choice::Equal,
            Choice::Right,
            Choice::Incomparable,
        ]);
        assert_eq!(counts.total(), 5);
        // (1 + 1 + 0.5 + 0) / 4 and (0 + 0 + 0.5 + 1) / 4
        assert_eq!(counts.mu(), Some([0.625, 0.375]));
    }

    #[test]
    fn all_incomparable_is_discarded() {
        let counts = Counts::from_choices([Choice::Incomparable; 3]);
        assert_eq!(counts.mu(), None);
        assert_eq!(Counts::default().mu(), None);
    }

    #[test]
    fn mu_sums_to_one() {
        let counts = Counts {
            left: 3,
            right: 2,
            equal: 4,
            incomparable: 1,
        };
        let [l, r] = counts.mu().expect("has labels");
        assert!((l + r - 1.0).abs() < 1e-12);
    }

    #[test]
    fn choices_are_lowercase_on_the_wire() {
        for choice in Choice::ALL {
            let json = serde_json::to_string(&choice).expect("serialises");
            assert_eq!(json, format!("\"{}\"", choice.as_str()));
            assert_eq!(Choice::parse(choice.as_str()), Some(choice));
        }
        assert!(serde_json::from_str::<Choice>("\"Left\"").is_err());
        assert_eq!(Choice::parse("up"), None);
    }
}
