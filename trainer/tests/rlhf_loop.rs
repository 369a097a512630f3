//! The RLHF loop end to end on Pendulum-v1, kept short: query counts follow the schedule,
//! `--sync-reward` runs are reproducible, the asynchronous refit publishes models the
//! wrappers pick up, and a brief run already learns a reward that tracks the true one. With
//! the `mujoco` feature: `absorbing_reward` reaches the policy's envs, with PPO's γ and the
//! env's time limit.

use std::time::{Duration, Instant};
use trainer::labels::TeacherSource;
use trainer::ppo::PpoConfig;
use trainer::rlhf::trainer::seeds;
use trainer::rlhf::{Rlhf, RlhfConfig};

fn small(sync: bool) -> (RlhfConfig, PpoConfig) {
    let cfg = RlhfConfig {
        steps_per_query: 100,
        reward_updates_every: 200,
        initial_queries: Some(10),
        initial_updates: Some(10),
        max_queries: 10_000,
        query_until: 0.0, // one query per steps_per_query
        sync_reward: sync,
        ..Default::default()
    };
    let ppo = PpoConfig {
        ent_coef: 0.01,
        ..Default::default()
    };
    (cfg, ppo)
}

fn make(cfg: RlhfConfig, ppo: PpoConfig, seed: u64, total: usize) -> Rlhf {
    let teacher = TeacherSource::new(cfg.teacher.clone(), seed ^ seeds::TEACHER);
    Rlhf::new(cfg, ppo, "Pendulum-v1", seed, total, Box::new(teacher)).unwrap()
}

#[test]
fn sync_runs_repeat_exactly_and_follow_the_schedule() {
    let run = || {
        let (cfg, ppo) = small(true);
        let mut r = make(cfg, ppo, 7, 8192);
        let initial = r.initial_queries().unwrap();
        assert_eq!(initial.len(), 10);
        let mut out = Vec::new();
        for _ in 0..4 {
            let m = r.iterate().unwrap();
            // 10 initial + one per 100 env steps, counted at the batch boundary.
            assert_eq!(m.queries.asked, 10 + r.ppo.global_step / 100);
            assert_eq!(m.queries.labelled + m.queries.discarded, m.queries.asked);
            assert_eq!(
                m.fit.updates,
                10 + r.ppo.global_step / 200,
                "one update per answered initial query, then one per 200 steps"
            );
            out.push(m.named());
        }
        r.finish();
        out
    };
    let (a, b) = (run(), run());
    for (x, y) in a.iter().zip(&b) {
        for ((k, v), (k2, w)) in x.iter().zip(y) {
            assert_eq!(k, k2);
            if !k.starts_with("time/") {
                assert!(v == w || (v.is_nan() && w.is_nan()), "{k}: {v} vs {w}");
            }
        }
    }
}

#[test]
fn initial_updates_are_one_per_label_unless_given() {
    for (given, want) in [(None, 20), (Some(7), 7)] {
        let (mut cfg, ppo) = small(true);
        cfg.initial_queries = Some(20);
        cfg.initial_updates = given;
        let mut r = make(cfg, ppo, 4, 8192);
        assert_eq!(r.initial_queries().unwrap().len(), 20);
        assert_eq!(r.snapshot().load().stats.updates, want, "{given:?}");
        r.finish();
    }
}

#[test]
fn async_refit_publishes_models_that_the_wrappers_use() {
    let (cfg, ppo) = small(false);
    let mut r = make(cfg, ppo, 3, 8192);
    r.initial_queries().unwrap();
    let mut last = 0;
    for _ in 0..3 {
        last = r.iterate().unwrap().model_version;
    }
    let deadline = Instant::now() + Duration::from_secs(20);
    while r.snapshot().version() == 0 && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(5));
    }
    assert!(
        r.snapshot().version() > 0,
        "the refit thread never published"
    );
    let m = r.iterate().unwrap();
    assert!(m.model_version >= last);
    let learner = r.finish();
    assert!(learner.stats.updates > 0);
    assert_eq!(learner.pairs().len(), m.queries.labelled);
}

#[test]
fn async_refit_never_falls_more_than_max_lag_updates_behind() {
    for lag in [0, 2] {
        let (mut cfg, ppo) = small(false);
        cfg.reward_max_lag = lag;
        // Eight Adam steps per update: the thread is slower than PPO's batches.
        cfg.reward_minibatches = 8;
        let mut r = make(cfg, ppo, 5, 8192);
        r.initial_queries().unwrap();
        assert!(
            r.snapshot().version() as usize + lag >= 10,
            "the 10 initial updates are done (but for {lag}) before PPO starts"
        );
        for _ in 0..4 {
            r.iterate().unwrap();
            let asked = 10 + r.ppo.global_step / 200;
            let done = r.snapshot().version() as usize;
            assert!(
                done + lag >= asked,
                "lag {lag}: {done} updates published of {asked} asked"
            );
        }
        r.finish();
    }
}

#[test]
fn reward_tail_stops_updates_after_the_last_label_and_resumes_with_new_ones() {
    let (mut cfg, ppo) = small(true);
    // 10 initial queries + 2 online ones (at 100 and 200 steps), then no more labels.
    cfg.max_queries = 12;
    cfg.reward_tail = 3;
    let mut r = make(cfg, ppo, 2, 6 * 1024);
    r.initial_queries().unwrap();
    let mut updates = Vec::new();
    while r.ppo.global_step < 6 * 1024 {
        let m = r.iterate().unwrap();
        assert_eq!(m.queries.asked, 12);
        updates.push(m.fit.updates);
    }
    r.finish();
    // Batch 1 (1024 steps) brings the 2 online labels and asks its 5 updates, of which the
    // tail allows 3; no label arrives afterwards, so no update either.
    assert_eq!(updates, vec![13; 6], "10 initial + the tail of 3");

    // Without a tail the schedule goes on: one update per 200 steps.
    let (mut cfg, ppo) = small(true);
    cfg.max_queries = 12;
    let mut r = make(cfg, ppo, 2, 2048);
    r.initial_queries().unwrap();
    r.iterate().unwrap();
    let m = r.iterate().unwrap();
    assert_eq!(m.fit.updates, 10 + 2048 / 200);
    r.finish();
}

#[test]
fn a_short_run_learns_a_reward_that_tracks_the_true_one() {
    let (cfg, ppo) = small(true);
    let mut r = make(cfg, ppo, 1, 40_960);
    r.initial_queries().unwrap();
    let mut sp = Vec::new();
    while r.ppo.global_step < 40_960 {
        sp.push(r.iterate().unwrap().spearman);
    }
    r.finish();
    let late: f64 = sp[sp.len() - 10..].iter().sum::<f64>() / 10.0;
    assert!(late > 0.5, "late Spearman {late} (all: {sp:?})");
}

/// On Hopper-v5, falling on purpose: the policy's envs leave r̂ to the loop, which adds it over
/// each rollout in one batched pass (`add_r_hat`), so a step pays nothing of its own; with
/// --absorbing-reward the falling step pays r̂ of the terminal state for each of the H − t
/// steps left, discounted by PPO's γ.
#[cfg(feature = "mujoco")]
#[test]
fn absorbing_reward_reaches_the_policys_envs() {
    let fall = |absorbing_reward: bool| {
        let cfg = RlhfConfig {
            absorbing_reward,
            ..Default::default()
        };
        let ppo = PpoConfig {
            num_envs: 2,
            ..Default::default()
        };
        let gamma = ppo.gamma;
        let teacher = TeacherSource::new(cfg.teacher.clone(), 3);
        let mut r = Rlhf::new(cfg, ppo, "Hopper-v5", 3, 1000, Box::new(teacher)).unwrap();
        let model = r.snapshot().load().model.clone();
        let a = [-1.0f32, 1.0, -1.0];
        let actions: Vec<f32> = a.iter().chain(&a).copied().collect();
        for t in 1..=1000usize {
            let s = r.envs.step(&actions);
            for i in 0..2 {
                if !s.terminated[i] {
                    assert_eq!(s.rewards[i], 0.0, "step {t}: r̂ is the loop's to add");
                    continue;
                }
                let terminal = s.final_obs[i].as_ref().unwrap();
                let tail: f64 = (1..=(1000 - t) as i32).map(|k| gamma.powi(k)).sum();
                return (t, s.rewards[i], model.predict(terminal, &a) * tail);
            }
        }
        panic!("Hopper did not fall");
    };
    let (t, reward, tail) = fall(true);
    assert!(tail.abs() > 1e-3, "a zero tail would hide the term");
    assert!(
        (reward - tail).abs() < 1e-9 * (1.0 + tail.abs()),
        "falling at step {t}: reward {reward}, tail {tail}"
    );
    let (_, reward, _) = fall(false);
    assert_eq!(reward, 0.0);
}
