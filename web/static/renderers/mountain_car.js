// MountainCarContinuous-v0 from its state. Observation [position, velocity]; the hill is
// y = sin(3x) over x ∈ [−1.2, 0.6]; the flag (the goal) stands at x = 0.45. Action [force] in
// [−1, 1], drawn as an arrow on the car. A clip moves the car only a little, so the clip's
// start is marked (a tick and a faint ghost of the car), the stretch of hill the car has
// covered so far is drawn as a trail, and the distance left to the flag is written out.
"use strict";
(function () {
  const MIN_X = -1.2;
  const MAX_X = 0.6;
  const GOAL_X = 0.45;

  function draw(ctx, clip, t, w, h) {
    const x = clip.observations[t][0];
    const action = clip.actions[Math.min(t, clip.actions.length - 1)];
    const force = Math.max(-1, Math.min(1, action ? action[0] : 0));
    const margin = 20;
    const sx = (v) => margin + ((v - MIN_X) / (MAX_X - MIN_X)) * (w - 2 * margin);
    const sy = (v) => h - margin - ((Math.sin(3 * v) + 1.2) / 2.4) * (h - 2 * margin - 30);

    ctx.fillStyle = "#ffffff";
    ctx.fillRect(0, 0, w, h);

    // The hill.
    ctx.fillStyle = "#e6f4ea";
    ctx.strokeStyle = "#137333";
    ctx.lineWidth = 3;
    ctx.beginPath();
    ctx.moveTo(sx(MIN_X), h);
    for (let i = 0; i <= 120; i++) {
      const v = MIN_X + ((MAX_X - MIN_X) * i) / 120;
      ctx.lineTo(sx(v), sy(v));
    }
    ctx.lineTo(sx(MAX_X), h);
    ctx.closePath();
    ctx.fill();
    ctx.beginPath();
    for (let i = 0; i <= 120; i++) {
      const v = MIN_X + ((MAX_X - MIN_X) * i) / 120;
      if (i === 0) ctx.moveTo(sx(v), sy(v));
      else ctx.lineTo(sx(v), sy(v));
    }
    ctx.stroke();

    // The flag.
    const fx = sx(GOAL_X);
    const fy = sy(GOAL_X);
    ctx.strokeStyle = "#202124";
    ctx.lineWidth = 2;
    ctx.beginPath();
    ctx.moveTo(fx, fy);
    ctx.lineTo(fx, fy - 40);
    ctx.stroke();
    ctx.fillStyle = "#f9ab00";
    ctx.beginPath();
    ctx.moveTo(fx, fy - 40);
    ctx.lineTo(fx + 22, fy - 33);
    ctx.lineTo(fx, fy - 26);
    ctx.closePath();
    ctx.fill();

    ctx.fillStyle = "#202124";
    ctx.font = "12px system-ui, sans-serif";
    ctx.textAlign = "center";
    ctx.fillText("goal", fx, fy - 46);

    const clampX = (v) => Math.max(MIN_X, Math.min(MAX_X, v));
    const slope = (v) => {
      const eps = 1e-3;
      return Math.atan2(sy(v + eps) - sy(v - eps), sx(v + eps) - sx(v - eps));
    };
    const car = (v, alpha) => {
      ctx.save();
      ctx.globalAlpha = alpha;
      ctx.translate(sx(v), sy(v));
      ctx.rotate(slope(v));
      ctx.fillStyle = "#1a73e8";
      ctx.fillRect(-20, -22, 40, 16);
      ctx.restore();
    };

    // The start: a tick on the hill and a ghost of the car where the clip began.
    const x0 = clampX(clip.observations[0][0]);
    car(x0, 0.2);
    ctx.strokeStyle = "#5f6368";
    ctx.lineWidth = 2;
    ctx.beginPath();
    ctx.moveTo(sx(x0), sy(x0) + 4);
    ctx.lineTo(sx(x0), sy(x0) + 16);
    ctx.stroke();
    ctx.fillStyle = "#3c4043";
    ctx.fillText("start", sx(x0), sy(x0) + 28);
    ctx.textAlign = "left";

    // The trail: every position so far, along the hill, in a translucent band.
    ctx.strokeStyle = "rgba(26, 115, 232, 0.35)";
    ctx.lineWidth = 8;
    ctx.lineCap = "round";
    ctx.beginPath();
    for (let i = 0; i <= t; i++) {
      const v = clampX(clip.observations[i][0]);
      if (i === 0) ctx.moveTo(sx(v), sy(v));
      else ctx.lineTo(sx(v), sy(v));
    }
    ctx.stroke();
    ctx.lineCap = "butt";

    // The car, tilted with the slope.
    const clamped = clampX(x);
    const px = sx(clamped);
    const py = sy(clamped);
    const angle = slope(clamped);
    ctx.save();
    ctx.translate(px, py);
    ctx.rotate(angle);
    ctx.fillStyle = "#1a73e8";
    ctx.fillRect(-20, -22, 40, 16);
    ctx.fillStyle = "#202124";
    for (const wx of [-12, 12]) {
      ctx.beginPath();
      ctx.arc(wx, -5, 5, 0, 2 * Math.PI);
      ctx.fill();
    }
    // The force, as an arrow along the car.
    if (Math.abs(force) > 0.02) {
      const len = 30 * force;
      ctx.strokeStyle = "#e8710a";
      ctx.fillStyle = "#e8710a";
      ctx.lineWidth = 4;
      ctx.beginPath();
      ctx.moveTo(0, -32);
      ctx.lineTo(len, -32);
      ctx.stroke();
      const s = Math.sign(len);
      ctx.beginPath();
      ctx.moveTo(len + 8 * s, -32);
      ctx.lineTo(len, -38);
      ctx.lineTo(len, -26);
      ctx.closePath();
      ctx.fill();
    }
    ctx.restore();

    ctx.fillStyle = "#5f6368";
    ctx.font = "14px system-ui, sans-serif";
    const left = Math.max(0, GOAL_X - x);
    ctx.fillText("position " + x.toFixed(2) + "  force " + force.toFixed(2) +
      "  " + (left > 0 ? left.toFixed(2) + " to the goal" : "at the goal"), 10, 20);
  }

  window.RLHF_RENDERERS = window.RLHF_RENDERERS || {};
  window.RLHF_RENDERERS["MountainCarContinuous-v0"] = draw;
})();
