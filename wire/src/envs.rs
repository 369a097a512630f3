//! The environments, registered once: every Gymnasium id a clip may name, with what the
//! labelling page needs to show it (the instruction above the clips, the renderer script that
//! draws them) and whether it is a MuJoCo task (which the trainer builds only with its `mujoco`
//! feature). The server accepts a clip's env from this table ([`crate::KNOWN_ENVS`]) and its
//! labelling page reads the instructions and the renderers' script tags from it. This is the
//! half of the registry that the server needs; the trainer's half, keyed by the same ids in the
//! same order (a test there fails when they differ), is `REGISTRY` in `trainer/src/env/mod.rs`:
//! how to build each environment (its spaces and time limit) and its reward from a clip.

/// One registered environment.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct EnvEntry {
    /// Gymnasium id, e.g. `Pendulum-v1`.
    pub id: &'static str,
    /// One of Gymnasium's MuJoCo v5 tasks (the trainer needs its `mujoco` feature for it).
    pub mujoco: bool,
    /// The script in `web/static/renderers/` (without `.js`) that draws its clips.
    pub renderer: &'static str,
    /// What the labelling page asks a person to prefer.
    pub instruction: &'static str,
    /// Values in each observation row (the trainer's `EnvSpec::obs_dim`).
    pub obs_width: usize,
    /// Values in each action row (`EnvSpec::act_dim`).
    pub act_width: usize,
    /// Values in each render row (the length of the trainer's `Env::render_state`, layouts in
    /// docs/MUJOCO.md: the head, then 5 per geom but the floor); `None`: its clips carry none.
    pub render_width: Option<usize>,
}

impl EnvEntry {
    /// Whether its clips can be shown only from their `render` rows: the MuJoCo tasks, whose
    /// renderers draw the bodies' positions (docs/MUJOCO.md), which the observations alone do
    /// not give. The server refuses such a clip without them (422 naming the env) instead of
    /// showing unlabelled traces nobody can judge.
    pub fn needs_render(&self) -> bool {
        self.mujoco
    }
}

/// A classic-control port: drawn from its observations, no render rows.
const fn classic(
    id: &'static str,
    renderer: &'static str,
    instruction: &'static str,
    (obs_width, act_width): (usize, usize),
) -> EnvEntry {
    EnvEntry {
        id,
        mujoco: false,
        renderer,
        instruction,
        obs_width,
        act_width,
        render_width: None,
    }
}

/// A MuJoCo task: drawn from its render rows of `render_width` values.
const fn mujoco(
    id: &'static str,
    renderer: &'static str,
    instruction: &'static str,
    (obs_width, act_width, render_width): (usize, usize, usize),
) -> EnvEntry {
    EnvEntry {
        id,
        mujoco: true,
        renderer,
        instruction,
        obs_width,
        act_width,
        render_width: Some(render_width),
    }
}

/// Every environment, the classic-control ports first, then the MuJoCo tasks in the order of
/// the paper's table. The widths (observation, action[, render]) are Gymnasium 1.4's spaces
/// and the trainer's render layouts; the trainer's tests hold them to its envs
/// (`trainer/src/env/mod.rs`, and `env/mujoco/mod.rs` with its `mujoco` feature).
pub const ENVS: &[EnvEntry] = &[
    classic(
        "Pendulum-v1",
        "pendulum",
        "Prefer the clip where the pendulum is held upright with less effort.",
        (3, 1),
    ),
    classic(
        "MountainCarContinuous-v0",
        "mountain_car",
        "Prefer the clip where the car gets closer to the flag on the right hill.",
        (2, 1),
    ),
    mujoco(
        "InvertedPendulum-v5",
        "mujoco_planar",
        "Prefer the clip where the pole stays upright longer.",
        (4, 1, 2 + 3 * 5),
    ),
    mujoco(
        "InvertedDoublePendulum-v5",
        "mujoco_planar",
        "Prefer the clip where the two-link pole stays upright and tall.",
        (9, 1, 5 + 4 * 5),
    ),
    mujoco(
        "Reacher-v5",
        "mujoco_planar",
        "Prefer the clip where the arm's tip gets closer to the red dot.",
        (10, 2, 6 + 9 * 5),
    ),
    mujoco(
        "Swimmer-v5",
        "mujoco_planar",
        "Prefer the clip where the swimmer moves further to the right.",
        (8, 2, 2 + 3 * 5),
    ),
    mujoco(
        "HalfCheetah-v5",
        "mujoco_planar",
        "Prefer the clip where the cheetah runs further to the right.",
        (17, 6, 3 + 8 * 5),
    ),
    mujoco(
        "Hopper-v5",
        "mujoco_planar",
        "Prefer the clip where the hopper moves further to the right without falling.",
        (11, 3, 4 + 4 * 5),
    ),
    mujoco(
        "Walker2d-v5",
        "mujoco_planar",
        "Prefer the clip where the walker moves further to the right without falling.",
        (17, 6, 3 + 7 * 5),
    ),
    mujoco(
        "Ant-v5",
        "mujoco_ant",
        "Prefer the clip where the ant moves further to the right without flipping over.",
        (105, 8, 2 + 13 * 7 + 14 * 6),
    ),
];

/// What the labelling page asks for an environment it has no instruction for.
pub const GENERIC_INSTRUCTION: &str = "Prefer the clip where the agent does the task better.";

/// The renderer that draws any clip by plotting its observation traces (the fallback).
pub const TRACES_RENDERER: &str = "traces";

/// The registered environment `id`, if any.
pub fn env_entry(id: &str) -> Option<&'static EnvEntry> {
    ENVS.iter().find(|e| e.id == id)
}

/// The ids of [`ENVS`] whose `mujoco` is `mujoco`, in order (`N` of them).
pub const fn ids<const N: usize>(mujoco: Option<bool>) -> [&'static str; N] {
    let mut out = [""; N];
    let (mut i, mut n) = (0, 0);
    while i < ENVS.len() {
        let keep = match mujoco {
            None => true,
            Some(m) => ENVS[i].mujoco == m,
        };
        if keep {
            out[n] = ENVS[i].id;
            n += 1;
        }
        i += 1;
    }
    assert!(n == N, "N is the number of matching entries");
    out
}

/// How many entries of [`ENVS`] have `mujoco` (all with `None`).
pub const fn count(mujoco: Option<bool>) -> usize {
    let (mut i, mut n) = (0, 0);
    while i < ENVS.len() {
        match mujoco {
            None => n += 1,
            Some(m) => n += (ENVS[i].mujoco == m) as usize,
        }
        i += 1;
    }
    n
}

/// The renderer scripts the labelling page loads, each once, in the table's order, with the
/// traces fallback last.
pub fn renderers() -> Vec<&'static str> {
    let mut out: Vec<&'static str> = Vec::new();
    for e in ENVS {
        if !out.contains(&e.renderer) {
            out.push(e.renderer);
        }
    }
    out.push(TRACES_RENDERER);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ids_are_unique_and_every_entry_has_a_renderer_and_an_instruction() {
        for (i, e) in ENVS.iter().enumerate() {
            assert!(ENVS[..i].iter().all(|o| o.id != e.id), "{} twice", e.id);
            assert!(
                !e.renderer.is_empty() && !e.instruction.is_empty(),
                "{}",
                e.id
            );
            assert_eq!(env_entry(e.id), Some(e));
        }
        assert_eq!(env_entry("CartPole-v1"), None);
        assert_eq!(
            renderers(),
            [
                "pendulum",
                "mountain_car",
                "mujoco_planar",
                "mujoco_ant",
                "traces"
            ]
        );
    }

    #[test]
    fn every_renderer_is_a_script_of_the_web_folder() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../web/static/renderers");
        for r in renderers() {
            assert!(dir.join(format!("{r}.js")).is_file(), "{r}.js");
        }
    }
}
