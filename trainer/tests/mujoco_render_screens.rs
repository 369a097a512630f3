//! The browser renderers of the MuJoCo clips (`web/static/renderers/mujoco_planar.js`,
//! `mujoco_ant.js`) on real clips, in headless Chromium: a clip of each task is recorded
//! (seeded reset, seeded random actions, up to 60 steps or the episode's end, render rows from
//! `Env::render_state`), a page draws four of its frames with the renderer the labelling
//! page would pick, and Chromium saves a screenshot of it as
//! `target/tmp/mujoco_render/<env>.png` (look at them) and dumps the page, whose status line
//! says whether every frame was drawn by the env's own renderer, without an error, with
//! non-background pixels. Skipped (with a message) when no `chromium` is installed.
#![cfg(feature = "mujoco")]

use rand::{RngExt, SeedableRng};
use std::path::{Path, PathBuf};
use std::process::Command;
use trainer::env::make;
use trainer::env::mujoco::IDS;

fn record_clip(id: &str, steps: usize) -> wire::Clip {
    let mut env = make(id).unwrap();
    let spec = env.spec().clone();
    let widen = |x: &[f32]| x.iter().map(|&v| v as f64).collect::<Vec<_>>();
    let mut clip = wire::Clip {
        env: id.to_string(),
        fps: spec.fps,
        observations: vec![widen(&env.reset(Some(4)))],
        actions: vec![],
        render: Some(vec![env.render_state().unwrap()]),
    };
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
    for _ in 0..steps {
        let a: Vec<f32> = spec
            .action_low
            .iter()
            .zip(&spec.action_high)
            .map(|(&lo, &hi)| lo + (hi - lo) * rng.random::<f32>())
            .collect();
        let s = env.step(&a);
        clip.observations.push(widen(&s.obs));
        clip.actions.push(widen(&a));
        clip.render
            .as_mut()
            .unwrap()
            .push(env.render_state().unwrap());
        if s.terminated || s.truncated {
            break;
        }
    }
    clip.validate().unwrap();
    clip
}

/// A page that draws frames 0, ⅓, ⅔ and the last of the clip side by side, then writes a
/// status line.
fn page(clip: &wire::Clip, renderers: &Path) -> String {
    let scripts: String = ["traces.js", "mujoco_planar.js", "mujoco_ant.js"]
        .iter()
        .map(|f| {
            format!(
                "<script src=\"file://{}\"></script>\n",
                renderers.join(f).display()
            )
        })
        .collect();
    format!(
        r#"<!doctype html><html><head><meta charset="utf-8"><style>
body {{ margin: 0; font: 14px sans-serif; }} canvas {{ border: 1px solid #ccc; margin: 4px; }}
</style></head><body>
<div id="frames"></div><p id="status">not run</p>
{scripts}<script>
const clip = {clip};
const status = document.getElementById("status");
try {{
  const draw = (window.RLHF_RENDERERS || {{}})[clip.env];
  if (!draw) throw new Error("no renderer registered for " + clip.env);
  const last = clip.observations.length - 1;
  const frames = [0, Math.round(last / 3), Math.round((2 * last) / 3), last];
  let blank = 0;
  for (const t of frames) {{
    const c = document.createElement("canvas");
    c.width = 480; c.height = 360;
    document.getElementById("frames").appendChild(c);
    const ctx = c.getContext("2d");
    draw(ctx, clip, t, c.width, c.height);
    // Count pixels far from the background (white or the Ant's ground colour).
    const px = ctx.getImageData(0, 0, c.width, c.height).data;
    let ink = 0;
    for (let i = 0; i < px.length; i += 4) if (px[i] + px[i + 1] + px[i + 2] < 450) ink++;
    if (ink < 2000) blank++;
  }}
  status.textContent = blank === 0 ? "drawn:ok" : "drawn:blank " + blank;
}} catch (e) {{
  status.textContent = "drawn:error " + e.message;
}}
</script></body></html>"#,
        clip = serde_json::to_string(clip).unwrap()
    )
}

fn chromium(args: &[&str]) -> Option<std::process::Output> {
    Command::new("chromium")
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--allow-file-access-from-files",
        ])
        .args(args)
        .output()
        .ok()
}

#[test]
fn every_mujoco_task_is_drawn_by_its_renderer_in_chromium() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let renderers = root.join("web/static/renderers").canonicalize().unwrap();
    let out = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("mujoco_render");
    std::fs::create_dir_all(&out).unwrap();
    if chromium(&["--version"]).is_none() {
        eprintln!("no chromium: the renderer screenshots are skipped");
        return;
    }
    for &id in IDS {
        let clip = record_clip(id, 60);
        let html = out.join(format!("{id}.html"));
        std::fs::write(&html, page(&clip, &renderers)).unwrap();
        let url = format!("file://{}", html.display());
        let dom = chromium(&["--dump-dom", &url]).unwrap();
        let dom = String::from_utf8_lossy(&dom.stdout);
        assert!(
            dom.contains("drawn:ok"),
            "{id}: {}",
            dom.lines().find(|l| l.contains("drawn")).unwrap_or(&dom)
        );
        let png = out.join(format!("{id}.png"));
        let shot = format!("--screenshot={}", png.display());
        chromium(&[&shot, "--window-size=1980,380", "--hide-scrollbars", &url]).unwrap();
        assert!(png.exists(), "{id}: no screenshot");
        println!("{id}: {} steps, {}", clip.steps(), png.display());
    }
}
