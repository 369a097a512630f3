// Ant-v5 from above, from its render rows (layout in docs/MUJOCO.md): [torso x, y], then per
// body but the world (13) its position and orientation [x, y, z, qw, qx, qy, qz], then the
// contact forces (not drawn). Bodies: 1 the torso, then per leg 2+3k the leg (at the torso's
// centre), 3+3k the hip, 4+3k the lower leg, whose foot is at its local (±0.4, ±0.4, 0)
// (the ankle capsule's `fromto` in ant.xml). The camera follows the torso; a grid every
// 0.5 m fixed to the ground and the torso's path so far show the motion; the torso's
// shade and the bar on the right show its height.
"use strict";
(function () {
  const VIEW = 4.0; // metres across the canvas
  const FEET = [[0.4, 0.4], [-0.4, 0.4], [-0.4, -0.4], [0.4, -0.4]];
  const LEGS = ["#1a73e8", "#137333", "#e8710a", "#9334e6"];
  const BODY_RADIUS = 0.25;
  const LIMB_RADIUS = 0.08;

  // Body b's position and quaternion in a row.
  function body(row, b) {
    const i = 2 + (b - 1) * 7;
    return { p: row.slice(i, i + 3), q: row.slice(i + 3, i + 7) };
  }

  // Rotates the local vector v by the unit quaternion q = [w, x, y, z].
  function rotate(q, v) {
    const [w, x, y, z] = q;
    const [a, b, c] = v;
    return [
      (1 - 2 * (y * y + z * z)) * a + 2 * (x * y - w * z) * b + 2 * (x * z + w * y) * c,
      2 * (x * y + w * z) * a + (1 - 2 * (x * x + z * z)) * b + 2 * (y * z - w * x) * c,
      2 * (x * z - w * y) * a + 2 * (y * z + w * x) * b + (1 - 2 * (x * x + y * y)) * c,
    ];
  }

  function draw(ctx, clip, t, w, h) {
    const rows = clip.render;
    if (!rows || rows.length !== clip.observations.length || rows[0].length < 2 + 13 * 7) {
      return window.RLHF_RENDER_TRACES(ctx, clip, t, w, h);
    }
    const row = rows[t];
    const scale = w / VIEW;
    const [cx, cy] = [row[0], row[1]];
    const px = (x) => w / 2 + (x - cx) * scale;
    const py = (y) => h / 2 - (y - cy) * scale;

    ctx.fillStyle = "#f4f7f1";
    ctx.fillRect(0, 0, w, h);
    ctx.strokeStyle = "#dde3d6";
    ctx.lineWidth = 1;
    ctx.beginPath();
    const half = VIEW / 2;
    for (let k = Math.ceil((cx - half) * 2); k <= Math.floor((cx + half) * 2); k++) {
      ctx.moveTo(px(k / 2), 0);
      ctx.lineTo(px(k / 2), h);
    }
    for (let k = Math.ceil((cy - half) * 2); k <= Math.floor((cy + half) * 2); k++) {
      ctx.moveTo(0, py(k / 2));
      ctx.lineTo(w, py(k / 2));
    }
    ctx.stroke();
    // The start (x = 0) as a stronger line: forward is to the right.
    ctx.strokeStyle = "#9aa0a6";
    ctx.beginPath();
    ctx.moveTo(px(0), 0);
    ctx.lineTo(px(0), h);
    ctx.stroke();

    // The torso's path so far.
    ctx.strokeStyle = "#5f6368";
    ctx.lineWidth = 2;
    ctx.beginPath();
    for (let i = 0; i <= t; i++) {
      if (i === 0) ctx.moveTo(px(rows[i][0]), py(rows[i][1]));
      else ctx.lineTo(px(rows[i][0]), py(rows[i][1]));
    }
    ctx.stroke();

    // Legs: leg body → hip → lower leg → foot.
    ctx.lineCap = "round";
    ctx.lineWidth = 2 * LIMB_RADIUS * scale;
    for (let k = 0; k < 4; k++) {
      const leg = body(row, 2 + 3 * k);
      const hip = body(row, 3 + 3 * k);
      const lower = body(row, 4 + 3 * k);
      const d = rotate(lower.q, [FEET[k][0], FEET[k][1], 0]);
      const foot = [lower.p[0] + d[0], lower.p[1] + d[1]];
      ctx.strokeStyle = LEGS[k];
      ctx.beginPath();
      ctx.moveTo(px(leg.p[0]), py(leg.p[1]));
      ctx.lineTo(px(hip.p[0]), py(hip.p[1]));
      ctx.lineTo(px(lower.p[0]), py(lower.p[1]));
      ctx.lineTo(px(foot[0]), py(foot[1]));
      ctx.stroke();
    }
    ctx.lineCap = "butt";

    // The torso, darker the lower it is (healthy between z 0.2 and 1.0).
    const torso = body(row, 1);
    const z = torso.p[2];
    const shade = Math.round(60 + 140 * Math.max(0, Math.min(1, (z - 0.2) / 0.8)));
    ctx.fillStyle = "rgb(" + shade + "," + Math.round(shade * 0.75) + ",40)";
    ctx.beginPath();
    ctx.arc(px(torso.p[0]), py(torso.p[1]), BODY_RADIUS * scale, 0, 2 * Math.PI);
    ctx.fill();
    // Its heading: the torso's local x axis.
    const fwd = rotate(torso.q, [BODY_RADIUS, 0, 0]);
    ctx.strokeStyle = "#ffffff";
    ctx.lineWidth = 3;
    ctx.beginPath();
    ctx.moveTo(px(torso.p[0]), py(torso.p[1]));
    ctx.lineTo(px(torso.p[0] + fwd[0]), py(torso.p[1] + fwd[1]));
    ctx.stroke();

    // Height bar (0 to 1.2 m), the healthy band marked.
    const bx = w - 18;
    const by = (v) => h - 20 - (v / 1.2) * (h - 60);
    ctx.fillStyle = "#e8eaed";
    ctx.fillRect(bx - 4, by(1.2), 8, by(0) - by(1.2));
    ctx.fillStyle = "#ceead6";
    ctx.fillRect(bx - 4, by(1.0), 8, by(0.2) - by(1.0));
    ctx.fillStyle = "#202124";
    ctx.fillRect(bx - 7, by(Math.max(0, Math.min(1.2, z))) - 2, 14, 4);

    ctx.fillStyle = "#202124";
    ctx.font = "14px system-ui, sans-serif";
    ctx.fillText(
      "x " + row[0].toFixed(2) + " m · z " + z.toFixed(2) + " m · t " + (t / clip.fps).toFixed(2) + " s",
      10,
      20,
    );
  }

  window.RLHF_RENDERERS = window.RLHF_RENDERERS || {};
  window.RLHF_RENDERERS["Ant-v5"] = draw;
})();
