//! The reward model's loss and gradient against hand-computed values and f64 finite
//! differences, the discarding of incomparable answers, and the output normalisation.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use trainer::labels::source::{Answered, Query};
use trainer::labels::{Teacher, TeacherSource};
use trainer::nn::Mlp;
use trainer::nn::normalize::RunningMeanStd;
use trainer::rlhf::fit::{FitConfig, RewardLearner};
use trainer::rlhf::reward_model::{Pair, RewardModel, TrainScratch, loss_and_grad, pair_loss};
use trainer::rlhf::{Rlhf, RlhfConfig};
use wire::Choice;

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol
}

#[test]
fn pair_loss_matches_hand_computed_values() {
    // S¹ − S² = 1: P̂ = sigmoid(1) = 0.7310585786300049.
    let l = pair_loss(1.0, 0.0, [1.0, 0.0], 0.0);
    assert!(
        close(l.loss, 0.3132616875182228, 1e-12) && close(l.d_s1, -0.2689414213699951, 1e-12),
        "{l:?}"
    );
    assert!(close(l.p_left, 0.7310585786300049, 1e-12));
    let l = pair_loss(1.0, 0.0, [0.0, 1.0], 0.0);
    assert!(
        close(l.loss, 1.3132616875182228, 1e-12) && close(l.d_s1, 0.7310585786300049, 1e-12),
        "{l:?}"
    );
    // Equal: μ = (0.5, 0.5) pulls the two sums together.
    let l = pair_loss(1.0, 0.0, [0.5, 0.5], 0.0);
    assert!(
        close(l.loss, 0.8132616875182228, 1e-12) && close(l.d_s1, 0.2310585786300049, 1e-12),
        "{l:?}"
    );
    assert!(close(pair_loss(0.3, 0.3, [0.5, 0.5], 0.0).d_s1, 0.0, 1e-15));
    // The random-labeller mix: P = 0.05 + 0.9·sigmoid(1) = 0.7079527207670044.
    let l = pair_loss(1.0, 0.0, [1.0, 0.0], 0.1);
    assert!(
        close(l.loss, 0.3453779660958831, 1e-12) && close(l.d_s1, -0.24994711472486905, 1e-12),
        "{l:?}"
    );
    let l = pair_loss(1.0, 0.0, [0.5, 0.5], 0.1);
    assert!(
        close(l.loss, 0.7881087703675475, 1e-12) && close(l.d_s1, 0.17797523295340031, 1e-12),
        "{l:?}"
    );
    // Stable far out: no NaN or infinity for a confident wrong prediction.
    let l = pair_loss(-800.0, 0.0, [1.0, 0.0], 0.0);
    assert!(
        close(l.loss, 800.0, 1e-9) && close(l.d_s1, -1.0, 1e-12),
        "{l:?}"
    );
    // The mix bounds the loss: at most −ln(0.05).
    assert!(pair_loss(-800.0, 0.0, [1.0, 0.0], 0.1).loss <= -(0.05f64.ln()) + 1e-9);
}

/// A linear "network" r̂(x) = w·x + b, so the batch loss and gradient can be done by hand.
#[test]
fn batch_loss_and_gradient_of_a_linear_model_by_hand() {
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let mut net = Mlp::new(&[2, 1], 1.0, 1.0, &mut rng);
    net.layers[0].weight = vec![0.5, -0.25];
    net.layers[0].bias = vec![0.1];
    // Pair A: σ¹ = [[1,0],[0,1]] (S¹ = 0.6 − 0.15 = 0.45), σ² = [[0,0],[0,0]] (S² = 0.2), σ¹ preferred.
    let a = Pair {
        left: vec![1.0, 0.0, 0.0, 1.0],
        right: vec![0.0; 4],
        mu: [1.0, 0.0],
    };
    // Pair B: σ¹ = [[2,0]] (S¹ = 1.1), σ² = [[0,0]] (S² = 0.1), judged equal.
    let b = Pair {
        left: vec![2.0, 0.0],
        right: vec![0.0, 0.0],
        mu: [0.5, 0.5],
    };
    let mut grads = net.zeros_like();
    let mut scratch = TrainScratch::default();
    let (l, raw) = loss_and_grad(
        &net,
        &RunningMeanStd::new(net.in_dim()),
        &[&a, &b],
        0.0,
        &mut grads,
        &mut scratch,
    );
    assert_eq!(raw.len(), 6, "one raw output per step");
    let sig = 1.0 / (1.0 + (-0.25f64).exp()); // sigmoid(S¹ − S²) of pair A
    let loss_a = (1.0 + (-0.25f64).exp()).ln();
    let (loss_b, d_b) = (0.8132616875182228, 0.2310585786300049);
    assert!(
        close(l.loss, (loss_a + loss_b) / 2.0, 1e-6),
        "{} vs {}",
        l.loss,
        (loss_a + loss_b) / 2.0
    );
    assert_eq!(
        (l.decided, l.correct),
        (1, 1),
        "equal pairs do not count towards accuracy"
    );
    // ∂/∂w = mean over pairs of ∂loss/∂S¹·(Σx¹ − Σx²); ∂/∂b = 0 (equal lengths cancel).
    let gw = [0.5 * ((sig - 1.0) + d_b * 2.0), 0.5 * (sig - 1.0)];
    for (g, want) in grads.layers[0].weight.iter().zip(gw) {
        assert!(close(*g as f64, want, 1e-6), "{g} vs {want}");
    }
    assert!(grads.layers[0].bias[0].abs() < 1e-6);
}

/// An f64 copy of an MLP (exact tanh), for finite differences.
fn forward_f64(layers: &[(Vec<f64>, Vec<f64>, usize, usize)], x: &[f64]) -> Vec<f64> {
    let batch = x.len() / layers[0].2;
    let mut cur = x.to_vec();
    for (l, (w, b, i, o)) in layers.iter().enumerate() {
        let mut next = vec![0.0; batch * o];
        for r in 0..batch {
            for j in 0..*o {
                let s = b[j] + (0..*i).map(|k| cur[r * i + k] * w[k * o + j]).sum::<f64>();
                next[r * o + j] = if l + 1 == layers.len() { s } else { s.tanh() };
            }
        }
        cur = next;
    }
    cur
}

fn loss_f64(layers: &[(Vec<f64>, Vec<f64>, usize, usize)], pairs: &[Pair], rho: f64) -> f64 {
    let sum = |rows: &[f32]| {
        forward_f64(layers, &rows.iter().map(|&v| v as f64).collect::<Vec<_>>())
            .iter()
            .sum::<f64>()
    };
    pairs
        .iter()
        .map(|p| pair_loss(sum(&p.left), sum(&p.right), p.mu, rho).loss)
        .sum::<f64>()
        / pairs.len() as f64
}

type Layers = Vec<(Vec<f64>, Vec<f64>, usize, usize)>;

fn param(ls: &mut Layers, li: usize, which: usize, k: usize) -> &mut f64 {
    if which == 0 {
        &mut ls[li].0[k]
    } else {
        &mut ls[li].1[k]
    }
}

#[test]
fn gradient_matches_f64_finite_differences() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let net = Mlp::new(&[4, 8, 8, 1], 2f32.sqrt(), 1.0, &mut rng);
    let mus = [[1.0, 0.0], [0.0, 1.0], [0.5, 0.5]];
    // Pairs of 3-step segments, with one of unequal lengths (the loss allows it).
    let pairs: Vec<Pair> = (0..9)
        .map(|i| {
            let tl = 3;
            let tr = if i == 4 { 2 } else { 3 };
            Pair {
                left: (0..tl * 4).map(|_| rng.random_range(-1.0..1.0)).collect(),
                right: (0..tr * 4).map(|_| rng.random_range(-1.0..1.0)).collect(),
                mu: mus[i % 3],
            }
        })
        .collect();
    let refs: Vec<&Pair> = pairs.iter().collect();
    for rho in [0.0, 0.1] {
        let mut grads = net.zeros_like();
        let mut scratch = TrainScratch::default();
        let (l, _) = loss_and_grad(
            &net,
            &RunningMeanStd::new(net.in_dim()),
            &refs,
            rho,
            &mut grads,
            &mut scratch,
        );
        let mut layers: Vec<_> = net
            .layers
            .iter()
            .map(|l| {
                (
                    l.weight.iter().map(|&v| v as f64).collect::<Vec<_>>(),
                    l.bias.iter().map(|&v| v as f64).collect::<Vec<_>>(),
                    l.in_dim,
                    l.out_dim,
                )
            })
            .collect();
        assert!(close(l.loss, loss_f64(&layers, &pairs, rho), 1e-5));
        let h = 1e-6;
        let mut worst = 0.0f64;
        for li in 0..layers.len() {
            for which in 0..2 {
                let n = if which == 0 {
                    layers[li].0.len()
                } else {
                    layers[li].1.len()
                };
                for k in 0..n {
                    let orig = *param(&mut layers, li, which, k);
                    *param(&mut layers, li, which, k) = orig + h;
                    let lp = loss_f64(&layers, &pairs, rho);
                    *param(&mut layers, li, which, k) = orig - h;
                    let lm = loss_f64(&layers, &pairs, rho);
                    *param(&mut layers, li, which, k) = orig;
                    let num = (lp - lm) / (2.0 * h);
                    let ana = if which == 0 {
                        grads.layers[li].weight[k]
                    } else {
                        grads.layers[li].bias[k]
                    } as f64;
                    worst = worst.max((num - ana).abs() / num.abs().max(ana.abs()).max(1e-2));
                }
            }
        }
        assert!(
            worst < 1e-3,
            "rho {rho}: worst relative gradient error {worst}"
        );
    }
}

#[test]
fn incomparable_answers_are_discarded_and_counted() {
    let cfg = RlhfConfig {
        sync_reward: true,
        ..Default::default()
    };
    let ppo = trainer::ppo::PpoConfig::default();
    let mut rlhf = Rlhf::new(
        cfg,
        ppo,
        "Pendulum-v1",
        0,
        10_000,
        Box::new(TeacherSource::new(Teacher::oracle(), 0)),
    )
    .unwrap();
    let clip = |th: f64| wire::Clip {
        env: "Pendulum-v1".into(),
        fps: 30.0,
        observations: vec![vec![th.cos(), th.sin(), 0.0]; 3],
        actions: vec![vec![0.0]; 2],
        render: None,
    };
    let q = |id| Query {
        id,
        left: clip(0.1),
        right: clip(0.2),
    };
    let answers = vec![
        Answered::single(q(1), Choice::Left),
        Answered::single(q(2), Choice::Incomparable),
        Answered::single(q(3), Choice::Equal),
        Answered::single(q(4), Choice::Right),
    ];
    let pairs = rlhf.pairs_from(&answers);
    assert_eq!(
        pairs.iter().map(|p| p.mu).collect::<Vec<_>>(),
        vec![[1.0, 0.0], [0.5, 0.5], [0.0, 1.0]]
    );
    assert_eq!((rlhf.queries.labelled, rlhf.queries.discarded), (3, 1));
    assert_eq!(pairs[0].left.len(), 2 * 4, "T rows of [o, a]");
    rlhf.finish();
}

#[test]
fn published_rewards_are_normalised_on_the_labelled_data() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let model = RewardModel::new(3, 1, 16, 2, &mut rng);
    let cfg = FitConfig {
        lr: 1e-7,
        batch_size: 64,
        minibatches: 1,
        l2: 0.0,
        adaptive_l2: false,
        random_rate: 0.0,
        normalize_inputs: true,
        estimate_random_rate: false,
        crop: 0,
        anneal: 0,
    };
    let mut learner = RewardLearner::new(model, cfg, 1);
    let seg = |rng: &mut ChaCha8Rng| -> Vec<f32> {
        (0..10 * 4).map(|_| rng.random_range(-3.0..3.0)).collect()
    };
    let pairs: Vec<Pair> = (0..300)
        .map(|_| Pair {
            left: seg(&mut rng),
            right: seg(&mut rng),
            mu: [1.0, 0.0],
        })
        .collect();
    learner.add(pairs.clone());
    // Before any training the members' outputs are raw (mean 0, var 1 assumed).
    for _ in 0..200 {
        learner.update();
    }
    let rows: Vec<f32> = pairs
        .iter()
        .flat_map(|p| p.left.iter().chain(&p.right).copied())
        .collect();
    let r = learner.model.predict_batch(&rows);
    let n = r.len() as f64;
    let mean = r.iter().sum::<f64>() / n;
    // Each member is normalised; their mean has std ≤ 1 (= 1 only if the members agree), so
    // check each member alone.
    assert!(mean.abs() < 0.1, "ensemble mean {mean}");
    for k in 0..2 {
        let single = RewardModel {
            members: vec![learner.model.members[k].clone()],
            ..learner.model.clone()
        };
        let r = single.predict_batch(&rows);
        let m = r.iter().sum::<f64>() / n;
        let s = (r.iter().map(|x| (x - m).powi(2)).sum::<f64>() / n).sqrt();
        assert!(
            m.abs() < 0.1 && (s - 1.0).abs() < 0.1,
            "member {k}: mean {m} std {s}"
        );
        // The one-step path gives the same numbers.
        let one = single.predict(&rows[..3], &rows[3..4]);
        assert!(close(one, r[0], 1e-5), "{one} vs {}", r[0]);
    }
}

/// The rollout's batched r̂ (what the RLHF loop adds over a rollout) is the one-step r̂ of
/// each row, and its spread the members' spread there, for a trained, input-normalised model.
#[test]
fn batched_rows_predict_what_each_row_predicts_alone() {
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    let mut model = RewardModel::new(3, 1, 64, 3, &mut rng);
    let mut norm = RunningMeanStd::new(4);
    let data: Vec<f32> = (0..400).map(|_| rng.random_range(-4.0..4.0)).collect();
    norm.update(&data);
    model.input_norm = norm;
    let (obs, actions): (Vec<f32>, Vec<f32>) = (
        (0..3 * 1024).map(|_| rng.random_range(-8.0..8.0)).collect(),
        (0..1024).map(|_| rng.random_range(-2.0..2.0)).collect(),
    );
    let (r_hat, std) = model.predict_rows_with_std(&obs, &actions);
    assert_eq!((r_hat.len(), std.len()), (1024, 1024));
    let mut spread = 0.0;
    for k in 0..1024 {
        let (one, one_std) = model.predict_with_std(&obs[3 * k..3 * k + 3], &actions[k..k + 1]);
        assert!(close(r_hat[k], one, 1e-5), "row {k}: {} vs {one}", r_hat[k]);
        assert!(
            close(std[k], one_std, 1e-5),
            "row {k}: {} vs {one_std}",
            std[k]
        );
        spread += std[k];
    }
    assert!(spread / 1024.0 > 0.05, "three fresh members disagree");
}

#[test]
fn reward_model_save_load_round_trip() {
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let mut m = RewardModel::new(3, 1, 8, 3, &mut rng);
    m.members[1].mean = 0.5;
    m.members[1].var = 2.0;
    m.members[1].stats_seen = true;
    let dir = std::env::temp_dir().join(format!("rlhf-model-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join("rm.safetensors");
    m.save(&p, Default::default()).unwrap();
    assert_eq!(RewardModel::load(&p).unwrap(), m);
}

#[test]
fn disagreement_picks_the_pairs_the_members_disagree_on_most() {
    use trainer::rlhf::select::disagreement_pairs;
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let mut model = RewardModel::new(3, 1, 8, 2, &mut rng);
    // Member 1 is member 0 negated: P̂₀ = sigmoid(d), P̂₁ = sigmoid(−d), so the variance of
    // P̂ across members grows with |d| = |S¹ − S²| under member 0.
    let mut neg = model.members[0].clone();
    for w in neg.net.layers.last_mut().unwrap().weight.iter_mut() {
        *w = -*w;
    }
    model.members[1] = neg;
    let pool: Vec<Vec<f32>> = (0..6)
        .map(|_| (0..5 * 4).map(|_| rng.random_range(-2.0..2.0)).collect())
        .collect();
    let refs: Vec<&[f32]> = pool.iter().map(|s| s.as_slice()).collect();
    let sums = model.raw_sums(0, &refs);
    let best = (0..6)
        .flat_map(|i| (0..6).map(move |j| (i, j)))
        .filter(|(i, j)| i != j)
        .map(|(i, j)| (sums[i] - sums[j]).abs())
        .fold(0.0, f64::max);
    let picked = disagreement_pairs(&pool, 1, 200, &model, &mut rng);
    assert_eq!(picked.len(), 1);
    let d = (sums[picked[0].left] - sums[picked[0].right]).abs();
    assert!((d - best).abs() < 1e-9, "picked |d| = {d}, best {best}");
}

#[test]
fn entropy_picks_the_pair_the_members_find_closest() {
    use trainer::rlhf::select::entropy_pairs;
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let model = RewardModel::new(3, 1, 8, 3, &mut rng);
    let pool: Vec<Vec<f32>> = (0..6)
        .map(|_| (0..5 * 4).map(|_| rng.random_range(-2.0..2.0)).collect())
        .collect();
    let refs: Vec<&[f32]> = pool.iter().map(|s| s.as_slice()).collect();
    let sums: Vec<Vec<f64>> = (0..3).map(|k| model.raw_sums(k, &refs)).collect();
    // The pair of distinct segments with the largest mean entropy, found by brute force.
    let h = |i: usize, j: usize| -> f64 {
        sums.iter()
            .map(|s| {
                let q = 1.0 / (1.0 + (s[j] - s[i]).exp());
                -(q * q.ln() + (1.0 - q) * (1.0 - q).ln())
            })
            .sum::<f64>()
            / 3.0
    };
    let best = (0..6)
        .flat_map(|i| (0..6).map(move |j| (i, j)))
        .filter(|(i, j)| i != j)
        .map(|(i, j)| h(i, j))
        .fold(0.0, f64::max);
    let picked = entropy_pairs(&pool, 1, 200, &model, &mut rng);
    assert_eq!(picked.len(), 1);
    let got = h(picked[0].left, picked[0].right);
    assert!(
        (got - best).abs() < 1e-12,
        "picked entropy {got}, best {best}"
    );
}

/// A segment of 5 steps of 2-wide rows, every row `[x, y]`.
fn flat_segment(x: f32, y: f32) -> Vec<f32> {
    (0..5).flat_map(|_| [x, y]).collect()
}

#[test]
fn coverage_asks_first_where_no_pair_was_asked_before() {
    use trainer::rlhf::select::coverage_pairs;
    // Segments 0–2 sit near the origin, where every earlier pair was asked; 3 and 4 far off.
    let pool = vec![
        flat_segment(0.0, 0.0),
        flat_segment(0.1, 0.0),
        flat_segment(0.0, 0.1),
        flat_segment(5.0, 5.0),
        flat_segment(-5.0, 5.0),
    ];
    let asked: Vec<Vec<f32>> = [(0, 1), (1, 2), (0, 2)]
        .iter()
        .map(|&(a, b): &(usize, usize)| [pool[a].clone(), pool[b].clone()].concat())
        .collect();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let picked = coverage_pairs(&pool, &asked, 2, 2, 100, &mut rng);
    assert_eq!(picked.len(), 2);
    // The farthest pair from the asked ones joins the two far segments; the second pick
    // goes elsewhere than the first (k-center spreads its picks).
    let far = |i: usize| i >= 3;
    assert!(far(picked[0].left) && far(picked[0].right), "{picked:?}");
    let (a, b) = (
        picked[1].left.min(picked[1].right),
        picked[1].left.max(picked[1].right),
    );
    let first = (
        picked[0].left.min(picked[0].right),
        picked[0].left.max(picked[0].right),
    );
    assert_ne!((a, b), first, "{picked:?}");
    assert!(
        far(a) || far(b),
        "the second pick stays near the asked pairs: {picked:?}"
    );
}

#[test]
fn coverage_treats_a_pair_and_its_mirror_as_the_same_query() {
    use trainer::rlhf::select::coverage_pairs;
    let pool = vec![
        flat_segment(0.0, 0.0),
        flat_segment(4.0, 4.0),
        flat_segment(0.5, 0.5),
    ];
    // (1, 0) was asked. Read in order, (0, 1) would be the farthest candidate from it; as its
    // mirror it is nothing new, and so are (1, 2) and (2, 1) near it: the pick is 0 with 2.
    let asked = vec![[pool[1].clone(), pool[0].clone()].concat()];
    for seed in 0..20 {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let picked = coverage_pairs(&pool, &asked, 2, 1, 50, &mut rng);
        let p = (
            picked[0].left.min(picked[0].right),
            picked[0].left.max(picked[0].right),
        );
        assert_eq!(p, (0, 2), "seed {seed}: {picked:?}");
    }
}

#[test]
fn a_pair_drawn_twice_is_asked_once() {
    use trainer::rlhf::select::{disagreement_pairs, entropy_pairs};
    let mut rng = ChaCha8Rng::seed_from_u64(6);
    let model = RewardModel::new(3, 1, 8, 3, &mut rng);
    let pool: Vec<Vec<f32>> = (0..3)
        .map(|_| (0..5 * 4).map(|_| rng.random_range(-2.0..2.0)).collect())
        .collect();
    // 30 candidates over 3 distinct pairs: every one is drawn, most several times.
    for pick in [entropy_pairs, disagreement_pairs] {
        let picked = pick(&pool, 3, 10, &model, &mut rng);
        let mut keys: Vec<_> = picked
            .iter()
            .map(|p| (p.left.min(p.right), p.left.max(p.right)))
            .collect();
        keys.sort();
        assert_eq!(keys, vec![(0, 1), (0, 2), (1, 2)], "{picked:?}");
        // Asked for more than there are, the rest repeat.
        assert_eq!(pick(&pool, 5, 10, &model, &mut rng).len(), 5);
    }
}
