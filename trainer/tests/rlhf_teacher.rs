//! Each synthetic teacher's statistics over many pairs of Pendulum-v1 clips whose true returns
//! are known by construction: a clip held still at angle θ with no torque earns −θ² per step.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use trainer::labels::teacher::{Teacher, TeacherKind};
use wire::{Choice, Clip};

/// T steps of the pendulum at the given angles (θ̇ = 0, u = 0): rewards −θ_t².
fn clip(angles: &[f64]) -> Clip {
    let mut observations: Vec<Vec<f64>> = angles
        .iter()
        .map(|th| vec![th.cos(), th.sin(), 0.0])
        .collect();
    observations.push(vec![1.0, 0.0, 0.0]);
    Clip {
        env: "Pendulum-v1".into(),
        fps: 30.0,
        observations,
        actions: vec![vec![0.0]; angles.len()],
        render: None,
    }
}

fn ret(angles: &[f64]) -> f64 {
    -angles.iter().map(|a| a * a).sum::<f64>()
}

fn teacher(kind: TeacherKind) -> Teacher {
    Teacher {
        kind,
        ..Teacher::oracle()
    }
}

/// Random pairs of 5-step clips, with their true returns.
fn random_pairs(n: usize, rng: &mut ChaCha8Rng) -> Vec<(Clip, Clip, f64, f64)> {
    (0..n)
        .map(|_| {
            let a: Vec<f64> = (0..5).map(|_| rng.random_range(-2.0..2.0)).collect();
            let b: Vec<f64> = (0..5).map(|_| rng.random_range(-2.0..2.0)).collect();
            (clip(&a), clip(&b), ret(&a), ret(&b))
        })
        .collect()
}

#[test]
fn oracle_prefers_the_higher_return_and_calls_exact_ties_equal() {
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let t = Teacher::oracle();
    for (l, r, rl, rr) in random_pairs(2000, &mut rng) {
        let want = if rl > rr { Choice::Left } else { Choice::Right };
        assert_eq!(t.judge(&l, &r, &mut rng).unwrap(), want, "{rl} vs {rr}");
    }
    let c = clip(&[0.3, -0.2]);
    assert_eq!(t.judge(&c, &c.clone(), &mut rng).unwrap(), Choice::Equal);
}

#[test]
fn mistake_flips_about_epsilon_of_the_answers() {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let t = Teacher {
        epsilon: 0.1,
        ..teacher(TeacherKind::Mistake)
    };
    let pairs = random_pairs(20_000, &mut rng);
    let flipped = pairs
        .iter()
        .filter(|(l, r, rl, rr)| (t.judge(l, r, &mut rng).unwrap() == Choice::Left) != (rl > rr))
        .count();
    let rate = flipped as f64 / pairs.len() as f64;
    // Binomial std at n = 20000, p = 0.1 is 0.0021.
    assert!((rate - 0.1).abs() < 0.01, "flip rate {rate}");
}

#[test]
fn stochastic_follows_bradley_terry_with_rationality_beta() {
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    // Returns −0.25 vs −1.0: R¹ − R² = 0.75.
    let (l, r) = (clip(&[0.5]), clip(&[1.0]));
    for beta in [0.5, 2.0] {
        let t = Teacher {
            beta,
            ..teacher(TeacherKind::Stochastic)
        };
        let n = 20_000;
        let left = (0..n)
            .filter(|_| t.judge(&l, &r, &mut rng).unwrap() == Choice::Left)
            .count() as f64
            / n as f64;
        let want = 1.0 / (1.0 + (-beta * 0.75f64).exp());
        assert!(
            (left - want).abs() < 0.012,
            "β {beta}: P(left) {left} vs {want}"
        );
    }
}

#[test]
fn myopic_weighs_the_end_of_the_segment_more() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    // Left: bad start, good end; right: the reverse. Same undiscounted return.
    let (l, r) = (clip(&[1.0, 1.0, 0.0, 0.0]), clip(&[0.0, 0.0, 1.0, 1.0]));
    assert_eq!(
        Teacher::oracle().judge(&l, &r, &mut rng).unwrap(),
        Choice::Equal
    );
    let t = Teacher {
        gamma: 0.9,
        ..teacher(TeacherKind::Myopic)
    };
    assert_eq!(t.judge(&l, &r, &mut rng).unwrap(), Choice::Left);
    assert_eq!(t.judge(&r, &l, &mut rng).unwrap(), Choice::Right);
    // γ = 1 is the oracle: over many random pairs they agree.
    let t1 = Teacher {
        gamma: 1.0,
        ..teacher(TeacherKind::Myopic)
    };
    for (a, b, ra, rb) in random_pairs(500, &mut rng) {
        assert_eq!(t1.judge(&a, &b, &mut rng).unwrap() == Choice::Left, ra > rb);
    }
}

#[test]
fn skip_answers_incomparable_exactly_when_both_returns_are_below_the_threshold() {
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let t = Teacher {
        skip_threshold: -6.0,
        ..teacher(TeacherKind::Skip)
    };
    let pairs = random_pairs(5000, &mut rng);
    let mut skipped = 0;
    for (l, r, rl, rr) in &pairs {
        let c = t.judge(l, r, &mut rng).unwrap();
        let both_bad = *rl < -6.0 && *rr < -6.0;
        assert_eq!(c == Choice::Incomparable, both_bad);
        if !both_bad {
            assert_eq!(c == Choice::Left, rl > rr);
        }
        skipped += both_bad as usize;
    }
    assert!(
        skipped > 500 && skipped < 4500,
        "the test should exercise both branches: {skipped}"
    );
}

#[test]
fn equal_answers_equal_when_returns_are_close() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let t = Teacher {
        equal_threshold: 1.0,
        ..teacher(TeacherKind::Equal)
    };
    let pairs = random_pairs(5000, &mut rng);
    let mut equal = 0;
    for (l, r, rl, rr) in &pairs {
        let c = t.judge(l, r, &mut rng).unwrap();
        let close = (rl - rr).abs() < 1.0;
        assert_eq!(c == Choice::Equal, close, "{rl} vs {rr}");
        equal += close as usize;
    }
    assert!(equal > 200, "{equal}");
}

#[test]
fn teachers_read_only_the_clip_and_refuse_unknown_envs() {
    let mut rng = ChaCha8Rng::seed_from_u64(6);
    let mut c = clip(&[0.1]);
    c.env = "Hopper-v5".into();
    assert!(Teacher::oracle().judge(&c, &c, &mut rng).is_err());
}
