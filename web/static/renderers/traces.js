// The fallback for an env without a renderer: each observation dimension plotted over the
// clip (scaled to its own range), with a cursor at the current frame.
"use strict";
(function () {
  const COLOURS = ["#1a73e8", "#b3261e", "#137333", "#e8710a", "#9334e6", "#007b83", "#5f6368"];

  function draw(ctx, clip, t, w, h) {
    const rows = clip.observations;
    const dims = rows[0].length;
    const margin = 16;
    const sx = (i) => margin + (i / Math.max(1, rows.length - 1)) * (w - 2 * margin);

    ctx.fillStyle = "#ffffff";
    ctx.fillRect(0, 0, w, h);
    ctx.lineWidth = 2;
    for (let d = 0; d < dims; d++) {
      let lo = Infinity;
      let hi = -Infinity;
      for (const row of rows) {
        lo = Math.min(lo, row[d]);
        hi = Math.max(hi, row[d]);
      }
      const span = hi - lo || 1;
      const sy = (v) => h - margin - ((v - lo) / span) * (h - 2 * margin - 20);
      ctx.strokeStyle = COLOURS[d % COLOURS.length];
      ctx.beginPath();
      rows.forEach((row, i) => (i === 0 ? ctx.moveTo(sx(i), sy(row[d])) : ctx.lineTo(sx(i), sy(row[d]))));
      ctx.stroke();
    }
    ctx.strokeStyle = "#202124";
    ctx.lineWidth = 1;
    ctx.beginPath();
    ctx.moveTo(sx(t), margin);
    ctx.lineTo(sx(t), h - margin);
    ctx.stroke();
    ctx.fillStyle = "#5f6368";
    ctx.font = "13px system-ui, sans-serif";
    ctx.fillText(clip.env + ": " + dims + " observation traces", margin, 14);
  }

  window.RLHF_RENDER_TRACES = draw;
})();
