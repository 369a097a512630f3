// The planar MuJoCo v5 tasks from their render rows (layouts in docs/MUJOCO.md): each row
// starts with a few numbers (the "head"), then one segment per geom in model order,
// [ax, ay, bx, by, r] in the task's plane, drawn as a capsule of radius r. Side views (x–z:
// InvertedPendulum, InvertedDoublePendulum, HalfCheetah, Hopper, Walker2d) have a camera
// that follows the root's x and a ground line with ticks every 0.5 m, so forward motion
// shows; top views (x–y: Swimmer, Reacher) have a grid instead. Nothing here depends on the
// model files: only on the head's length and which of its numbers is the root's position.
"use strict";
(function () {
  // head: numbers before the segments; view: metres across the canvas; follow: the camera
  // follows the root (head[0], and head[1] for top views); centre: the fixed view centre
  // [u, v] of a view that does not follow (v is used by top views only).
  const TASKS = {
    "InvertedPendulum-v5": { head: 2, side: true, view: 2.6, follow: false, centre: [0, 0.25], ground: false },
    "InvertedDoublePendulum-v5": { head: 5, side: true, view: 2.8, follow: false, centre: [0, 0.55], ground: false },
    "HalfCheetah-v5": { head: 3, side: true, view: 4.0, follow: true, centre: [0, 0.6], ground: true },
    "Hopper-v5": { head: 4, side: true, view: 3.0, follow: true, centre: [0, 0.75], ground: true },
    "Walker2d-v5": { head: 3, side: true, view: 3.0, follow: true, centre: [0, 0.8], ground: true },
    "Swimmer-v5": { head: 2, side: false, view: 5.0, follow: true, centre: [0, 0], ground: false },
    "Reacher-v5": { head: 6, side: false, view: 1.0, follow: false, centre: [0, 0], ground: false, target: [3, 4], walls: 4 },
  };
  const BODY = "#1a73e8";
  const LIMB = "#0b4aa2";
  const TARGET = "#b3261e";
  const WALL = "#bdc1c6";

  // The middle of a row's geoms (a top view's camera follows it: the Swimmer's root is at
  // one end of its middle link, so the chain swings around it).
  function middle(row, head) {
    const n = Math.floor((row.length - head) / 5);
    let u = 0;
    let v = 0;
    for (let g = 0; g < n; g++) {
      const i = head + 5 * g;
      u += (row[i] + row[i + 2]) / 2;
      v += (row[i + 1] + row[i + 3]) / 2;
    }
    return [u / n, v / n];
  }

  function draw(ctx, clip, t, w, h) {
    const task = TASKS[clip.env];
    const rows = clip.render;
    if (!rows || rows.length !== clip.observations.length) {
      // No render rows: the observation traces.
      return window.RLHF_RENDER_TRACES(ctx, clip, t, w, h);
    }
    const row = rows[t];
    const scale = w / task.view; // pixels per metre
    const topFollow = task.follow && !task.side;
    const cu = topFollow ? middle(row, task.head)[0] : task.follow ? row[0] : task.centre[0];
    const cv = topFollow ? middle(row, task.head)[1] : task.centre[1];
    // World (u, v) to canvas: u right, v up; side views have z = 0 (the ground) at 80% of
    // the height, top views the view centre in the middle.
    const px = (u) => w / 2 + (u - cu) * scale;
    const py = (v) => (task.side ? h * 0.8 - v * scale : h / 2 - (v - cv) * scale);

    ctx.fillStyle = "#ffffff";
    ctx.fillRect(0, 0, w, h);

    const left = cu - w / 2 / scale;
    const right = cu + w / 2 / scale;
    if (task.ground) {
      // The ground, with ticks every 0.5 m and a label every metre.
      ctx.fillStyle = "#eef3ea";
      ctx.fillRect(0, py(0), w, h - py(0));
      ctx.strokeStyle = "#5f6368";
      ctx.lineWidth = 2;
      ctx.beginPath();
      ctx.moveTo(0, py(0));
      ctx.lineTo(w, py(0));
      ctx.stroke();
      ctx.fillStyle = "#5f6368";
      ctx.font = "12px system-ui, sans-serif";
      ctx.textAlign = "center";
      for (let k = Math.ceil(left * 2); k <= Math.floor(right * 2); k++) {
        const x = px(k / 2);
        const major = k % 2 === 0;
        ctx.beginPath();
        ctx.moveTo(x, py(0));
        ctx.lineTo(x, py(0) + (major ? 12 : 6));
        ctx.stroke();
        if (major) ctx.fillText(k / 2 + " m", x, py(0) + 26);
      }
      ctx.textAlign = "left";
    } else if (!task.side) {
      // A top view's grid every 0.5 m (0.1 m for the small Reacher arena), fixed to the world.
      const step = task.view <= 1 ? 0.1 : 0.5;
      const bottom = cv - h / 2 / scale;
      const top = cv + h / 2 / scale;
      ctx.strokeStyle = "#e8eaed";
      ctx.lineWidth = 1;
      ctx.beginPath();
      for (let k = Math.ceil(left / step); k <= Math.floor(right / step); k++) {
        ctx.moveTo(px(k * step), 0);
        ctx.lineTo(px(k * step), h);
      }
      for (let k = Math.ceil(bottom / step); k <= Math.floor(top / step); k++) {
        ctx.moveTo(0, py(k * step));
        ctx.lineTo(w, py(k * step));
      }
      ctx.stroke();
    }

    // The path of the body's middle so far (top views that move).
    if (topFollow) {
      ctx.strokeStyle = "#9aa0a6";
      ctx.lineWidth = 2;
      ctx.beginPath();
      for (let i = 0; i <= t; i++) {
        const m = middle(rows[i], task.head);
        const p = [px(m[0]), py(m[1])];
        if (i === 0) ctx.moveTo(p[0], p[1]);
        else ctx.lineTo(p[0], p[1]);
      }
      ctx.stroke();
    }

    // The geoms: capsules with round caps, the first (torso, cart, root) lighter, the
    // Reacher's arena walls grey.
    ctx.lineCap = "round";
    const n = Math.floor((row.length - task.head) / 5);
    for (let g = 0; g < n; g++) {
      const [ax, ay, bx, by, r] = row.slice(task.head + 5 * g, task.head + 5 * g + 5);
      ctx.strokeStyle = g < (task.walls || 0) ? WALL : g === (task.walls || 0) ? BODY : LIMB;
      ctx.lineWidth = Math.max(2, 2 * r * scale);
      ctx.beginPath();
      ctx.moveTo(px(ax), py(ay));
      ctx.lineTo(px(bx) + 0.01, py(by));
      ctx.stroke();
    }
    ctx.lineCap = "butt";

    if (task.target) {
      const [i, j] = task.target;
      ctx.fillStyle = TARGET;
      ctx.beginPath();
      ctx.arc(px(row[i]), py(row[j]), Math.max(5, 0.012 * scale), 0, 2 * Math.PI);
      ctx.fill();
    }

    ctx.fillStyle = "#5f6368";
    ctx.font = "14px system-ui, sans-serif";
    const label = task.target ? "" : "x " + row[0].toFixed(2) + " m · ";
    ctx.fillText(label + "t " + (t / clip.fps).toFixed(2) + " s", 10, task.side ? 20 : h - 10);
  }

  window.RLHF_RENDERERS = window.RLHF_RENDERERS || {};
  for (const id of Object.keys(TASKS)) window.RLHF_RENDERERS[id] = draw;
})();
