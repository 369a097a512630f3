// Pendulum-v1 from its state. Observation [cos θ, sin θ, θ̇], θ = 0 upright, angles
// counter-clockwise; action [torque] in [−2, 2]. Draws the rod from the pivot, the pivot,
// and an arc around the pivot whose length and direction show the torque; behind them a faint
// ghost of the rod where the clip started and the trail of its tip so far, so that where the
// pendulum came from stays in view.
"use strict";
(function () {
  const MAX_TORQUE = 2;

  function draw(ctx, clip, t, w, h) {
    const obs = clip.observations[t];
    const action = clip.actions[Math.min(t, clip.actions.length - 1)];
    const cos = obs[0];
    const sin = obs[1];
    const cx = w / 2;
    const cy = h / 2;
    const len = Math.min(w, h) * 0.36;

    ctx.fillStyle = "#ffffff";
    ctx.fillRect(0, 0, w, h);

    // The upright target, faint.
    ctx.strokeStyle = "#d0d7de";
    ctx.setLineDash([6, 6]);
    ctx.lineWidth = 2;
    ctx.beginPath();
    ctx.moveTo(cx, cy);
    ctx.lineTo(cx, cy - len);
    ctx.stroke();
    ctx.setLineDash([]);

    // The start, faint, and the tip's trail up to now.
    const tip = (o) => [cx - len * o[1], cy - len * o[0]];
    const [gx, gy] = tip(clip.observations[0]);
    ctx.strokeStyle = "rgba(179, 38, 30, 0.18)";
    ctx.lineCap = "round";
    ctx.lineWidth = 14;
    ctx.beginPath();
    ctx.moveTo(cx, cy);
    ctx.lineTo(gx, gy);
    ctx.stroke();
    ctx.strokeStyle = "rgba(179, 38, 30, 0.35)";
    ctx.lineWidth = 3;
    ctx.beginPath();
    for (let i = 0; i <= t; i++) {
      const [px, py] = tip(clip.observations[i]);
      if (i === 0) ctx.moveTo(px, py);
      else ctx.lineTo(px, py);
    }
    ctx.stroke();
    ctx.lineCap = "butt";

    // Torque arc: counter-clockwise for positive torque (as θ grows). Screen y points down,
    // so the world's counter-clockwise is the canvas's anticlockwise.
    const torque = Math.max(-MAX_TORQUE, Math.min(MAX_TORQUE, action ? action[0] : 0));
    const sweep = (Math.abs(torque) / MAX_TORQUE) * Math.PI * 1.2;
    if (sweep > 0.02) {
      const r = len * 0.35;
      const start = -Math.PI / 2 - Math.atan2(sin, cos); // the rod's direction on the canvas
      const end = torque > 0 ? start - sweep : start + sweep;
      ctx.strokeStyle = "#e8710a";
      ctx.lineWidth = 5;
      ctx.beginPath();
      ctx.arc(cx, cy, r, start, end, torque > 0);
      ctx.stroke();
      // Arrowhead at the end of the arc, pointing along it.
      const ex = cx + r * Math.cos(end);
      const ey = cy + r * Math.sin(end);
      const dir = end + (torque > 0 ? -Math.PI / 2 : Math.PI / 2);
      ctx.fillStyle = "#e8710a";
      ctx.beginPath();
      ctx.moveTo(ex + 12 * Math.cos(dir), ey + 12 * Math.sin(dir));
      ctx.lineTo(ex + 7 * Math.cos(dir + 2.3), ey + 7 * Math.sin(dir + 2.3));
      ctx.lineTo(ex + 7 * Math.cos(dir - 2.3), ey + 7 * Math.sin(dir - 2.3));
      ctx.closePath();
      ctx.fill();
    }

    // The rod: the tip is at (−sin θ, cos θ) in world coordinates (x right, y up), as
    // Gymnasium draws it.
    const tx = cx - len * sin;
    const ty = cy - len * cos;
    ctx.strokeStyle = "#b3261e";
    ctx.lineCap = "round";
    ctx.lineWidth = 14;
    ctx.beginPath();
    ctx.moveTo(cx, cy);
    ctx.lineTo(tx, ty);
    ctx.stroke();
    ctx.lineCap = "butt";

    // The pivot.
    ctx.fillStyle = "#202124";
    ctx.beginPath();
    ctx.arc(cx, cy, 7, 0, 2 * Math.PI);
    ctx.fill();

    ctx.fillStyle = "#5f6368";
    ctx.font = "14px system-ui, sans-serif";
    ctx.fillText("torque " + torque.toFixed(2), 10, h - 12);
  }

  window.RLHF_RENDERERS = window.RLHF_RENDERERS || {};
  window.RLHF_RENDERERS["Pendulum-v1"] = draw;
})();
