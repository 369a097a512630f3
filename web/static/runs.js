// The index page's live training curves: for each run section (data-run-id), fetch its
// metrics from GET /api/v1/runs/{id}/metrics and draw them on canvases — the true return of
// the training episodes and of the evaluations, and the Spearman and Pearson correlation of
// r̂ with r — then ask every few seconds for the points after the last step seen, one request
// per metric. Errors are shown in the run's section, and the curves already drawn stay.
// For the operator (signed in by /admin?token=…, an HttpOnly cookie) it also shows, from the
// admin API, each run's status, progress and counts as they change, its labels over time and
// agreement, an export link, and the labellers' table (GET /api/v1/labellers).
// Data from the server only ever reaches the page through textContent and the canvases.
"use strict";
(function () {
  const REFRESH_MS = 5000;
  // The operator's run list (status, progress, counts) is asked for more often: its counts
  // are read afresh from the store by whichever replica answers, so an answer given through
  // any replica shows here within about a second.
  const PROGRESS_MS = 1000;
  // A series kept longer than this in the page is thinned evenly to half of it.
  const MAX_KEPT_POINTS = 10000;
  const CHARTS = {
    return: {
      yLabel: "return",
      lines: [
        { name: "charts/episodic_return", label: "training return", color: "#1f6fb4" },
        { name: "eval/mean_return", label: "evaluation return", color: "#7c3aed" },
      ],
    },
    correlation: {
      yLabel: "correlation",
      range: [-1, 1],
      lines: [
        { name: "reward/spearman", label: "Spearman", color: "#c2410c" },
        { name: "reward/pearson", label: "Pearson", color: "#15803d" },
      ],
    },
  };
  // The operator's chart: x is the time since the run's first label, in seconds, minutes or
  // hours by the span (GET /api/v1/runs/{id}/stats).
  const LABELS_CHART = {
    yLabel: "labels",
    xLabel: "minutes since the first label",
    formatX: (v, step) => formatValue(v, step),
    lines: [{ name: "labels", label: "labels given", color: "#b45309" }],
  };
  const TIME_UNITS = [[120, 1, "seconds"], [7200, 60, "minutes"], [Infinity, 3600, "hours"]];
  const NAMES = Object.values(CHARTS).flatMap((chart) => chart.lines.map((line) => line.name));
  const LABELS = Object.fromEntries(
    Object.values(CHARTS).flatMap((chart) => chart.lines.map((line) => [line.name, line.label])),
  );

  const runs = Array.from(document.querySelectorAll("[data-run-id]")).map((section) => ({
    id: section.dataset.runId,
    section: section,
    error: section.querySelector("[data-part=error]"),
    status: section.querySelector("[data-part=status]"),
    charts: section.querySelector("[data-part=charts]"),
    canvases: Array.from(section.querySelectorAll("[data-part=charts] canvas[data-chart]")),
    series: Object.fromEntries(NAMES.map((name) => [name, []])), // name → [[step, value], …]
    loaded: false,
    operator: section.querySelector("[data-part=operator]"),
    labelsCanvas: section.querySelector("canvas[data-chart=labels]"),
    labels: null, // [[minutes, labels], …] once the operator's stats arrived
  }));
  const CSRF = { "X-Requested-With": "rlhf", Accept: "application/json" };
  let operator = null; // null: not known yet; false: not signed in; true: signed in

  // Read an API error in our shape ({"error": {"code", "message"}}) into a sentence.
  async function describe(response) {
    let detail = response.statusText;
    try {
      const body = await response.json();
      if (body && body.error) detail = body.error.message + " (" + body.error.code + ")";
    } catch (_) {
      // not our error shape: the status text says enough
    }
    return "The server answered " + response.status + ": " + detail + ".";
  }

  // The points of one metric after `after` (or all of them).
  async function fetchSeries(run, name, after) {
    let url = "/api/v1/runs/" + encodeURIComponent(run.id) + "/metrics?names=" + encodeURIComponent(name);
    if (after !== null) url += "&after=" + after;
    let response;
    try {
      response = await fetch(url, { cache: "no-store", headers: { Accept: "application/json" } });
    } catch (err) {
      throw new Error("Cannot reach the server (" + err.message + ").");
    }
    if (!response.ok) throw new Error(await describe(response));
    const body = await response.json();
    return (body.series && body.series[name]) || [];
  }

  function thin(points, keep) {
    const n = points.length;
    const out = [];
    for (let j = 0; j < keep; j++) out.push(points[Math.floor((j * (n - 1)) / (keep - 1))]);
    return out;
  }

  async function refresh(run) {
    try {
      const fetched = await Promise.all(
        NAMES.map((name) => {
          const points = run.series[name];
          return fetchSeries(run, name, points.length ? points[points.length - 1][0] : null);
        }),
      );
      NAMES.forEach((name, i) => {
        let points = run.series[name];
        const last = points.length ? points[points.length - 1][0] : -Infinity;
        for (const p of fetched[i]) if (p[0] > last) points.push(p);
        if (points.length > MAX_KEPT_POINTS) points = thin(points, MAX_KEPT_POINTS / 2);
        run.series[name] = points;
      });
      run.loaded = true;
      run.error.hidden = true;
      run.error.textContent = "";
    } catch (err) {
      run.error.textContent = "Cannot load this run's metrics: " + err.message +
        " Trying again in " + REFRESH_MS / 1000 + " s.";
      run.error.hidden = false;
    }
    show(run);
  }

  function show(run) {
    const total = NAMES.reduce((n, name) => n + run.series[name].length, 0);
    if (total === 0) {
      run.charts.hidden = true;
      run.status.textContent = run.loaded
        ? "No metrics yet: the trainer has not pushed any for this run. This page checks again every " +
          REFRESH_MS / 1000 + " s."
        : "";
      return;
    }
    run.charts.hidden = false;
    run.status.textContent = latest(run);
    run.canvases.forEach((canvas) => draw(canvas, CHARTS[canvas.dataset.chart], run.series));
  }

  // "step 123,456 · episodic return −160.2 · Spearman 0.71 · Pearson 0.65": each metric's last value.
  function latest(run) {
    const parts = [];
    let step = -Infinity;
    for (const name of NAMES) {
      const points = run.series[name];
      if (!points.length) continue;
      const [s, v] = points[points.length - 1];
      step = Math.max(step, s);
      parts.push(LABELS[name] + " " + formatValue(v, Math.abs(v) >= 100 ? 0.1 : 0.01));
    }
    return "Latest, at step " + Math.round(step).toLocaleString("en-US") + ": " + parts.join(" · ");
  }

  // Tick marks at multiples of 1, 2 or 5 × 10^k within [lo, hi], about `count` intervals.
  function ticks(lo, hi, count) {
    const raw = (hi - lo) / count;
    const magnitude = Math.pow(10, Math.floor(Math.log10(raw)));
    const distance = (s) => Math.abs(Math.log(s / raw));
    const step = [1, 2, 5, 10]
      .map((m) => m * magnitude)
      .reduce((best, s) => (distance(s) < distance(best) ? s : best));
    const out = [];
    for (let t = Math.ceil(lo / step) * step; t <= hi + step * 1e-9; t += step) out.push(t);
    return { values: out, step: step };
  }

  // 0, 500, 250k, 1.5M for steps.
  function formatStep(v) {
    const abs = Math.abs(v);
    const trim = (x) => String(Number(x.toFixed(2)));
    if (abs >= 1e6) return trim(v / 1e6) + "M";
    if (abs >= 1e4) return trim(v / 1e3) + "k";
    return trim(v);
  }

  // A value with as many decimals as `resolution` needs, with a real minus sign.
  function formatValue(v, resolution) {
    const decimals = Math.max(0, Math.min(6, -Math.floor(Math.log10(resolution) + 1e-9)));
    const text = Math.abs(v) < resolution / 2 ? (0).toFixed(decimals) : v.toFixed(decimals);
    return text.replace("-", "\u2212");
  }

  // [min, max] of coordinate `k` of the points.
  function extent(points, k) {
    let lo = Infinity;
    let hi = -Infinity;
    for (const p of points) {
      if (p[k] < lo) lo = p[k];
      if (p[k] > hi) hi = p[k];
    }
    return [lo, hi];
  }

  function draw(canvas, chart, series) {
    const lines = chart.lines.map((line) => ({ line: line, points: series[line.name] }));
    const width = canvas.clientWidth;
    const height = canvas.clientHeight;
    if (width === 0 || height === 0) return;
    const ratio = window.devicePixelRatio || 1;
    canvas.width = Math.round(width * ratio);
    canvas.height = Math.round(height * ratio);
    const ctx = canvas.getContext("2d");
    ctx.setTransform(ratio, 0, 0, ratio, 0, 0);
    ctx.fillStyle = "#fff";
    ctx.fillRect(0, 0, width, height);
    const font = "12px system-ui, sans-serif";
    ctx.font = font;

    const all = lines.flatMap((l) => l.points);
    canvas.dataset.points = String(all.length);
    if (!all.length) {
      ctx.fillStyle = "#666";
      ctx.textAlign = "center";
      ctx.textBaseline = "middle";
      ctx.fillText("no " + chart.yLabel + " metrics yet", width / 2, height / 2);
      return;
    }

    // Ranges: steps as they are, values padded by 5% (a fixed range for correlations).
    let [x0, x1] = extent(all, 0);
    if (x0 === x1) { x0 -= 1; x1 += 1; }
    let y0, y1;
    if (chart.range) {
      [y0, y1] = chart.range;
    } else {
      [y0, y1] = extent(all, 1);
      const pad = y1 > y0 ? 0.05 * (y1 - y0) : Math.max(1, Math.abs(y0) * 0.1);
      y0 -= pad;
      y1 += pad;
    }
    const yTicks = ticks(y0, y1, height < 180 ? 3 : 5);
    const yTexts = yTicks.values.map((v) => formatValue(v, yTicks.step));
    const left = 20 + Math.max(...yTexts.map((t) => ctx.measureText(t).width)) + 8;
    const plot = { left: left, right: width - 12, top: 26, bottom: height - 38 };
    const px = (x) => plot.left + ((x - x0) / (x1 - x0)) * (plot.right - plot.left);
    const py = (y) => plot.bottom - ((y - y0) / (y1 - y0)) * (plot.bottom - plot.top);

    // Grid and tick labels.
    ctx.strokeStyle = "#e3e3e3";
    ctx.lineWidth = 1;
    ctx.fillStyle = "#444";
    ctx.textAlign = "right";
    ctx.textBaseline = "middle";
    yTicks.values.forEach((v, i) => {
      const y = Math.round(py(v)) + 0.5;
      ctx.beginPath();
      ctx.moveTo(plot.left, y);
      ctx.lineTo(plot.right, y);
      ctx.stroke();
      ctx.fillText(yTexts[i], plot.left - 6, y);
    });
    const xTicks = ticks(x0, x1, Math.max(2, Math.floor((plot.right - plot.left) / 90)));
    ctx.textAlign = "center";
    ctx.textBaseline = "top";
    xTicks.values.forEach((v) => {
      const x = Math.round(px(v)) + 0.5;
      ctx.beginPath();
      ctx.moveTo(x, plot.top);
      ctx.lineTo(x, plot.bottom);
      ctx.stroke();
      // The last label may not fit past the right edge: keep it inside the canvas.
      const text = (chart.formatX || formatStep)(v, xTicks.step);
      const half = ctx.measureText(text).width / 2;
      ctx.fillText(text, Math.min(x, width - half - 2), plot.bottom + 5);
    });

    // Axes and their labels: step along x, the quantity up y.
    ctx.strokeStyle = "#555";
    ctx.beginPath();
    ctx.moveTo(plot.left + 0.5, plot.top);
    ctx.lineTo(plot.left + 0.5, plot.bottom + 0.5);
    ctx.lineTo(plot.right, plot.bottom + 0.5);
    ctx.stroke();
    ctx.fillStyle = "#222";
    ctx.textBaseline = "bottom";
    ctx.fillText(chart.xLabel || "step", (plot.left + plot.right) / 2, height - 2);
    ctx.save();
    ctx.translate(12, (plot.top + plot.bottom) / 2);
    ctx.rotate(-Math.PI / 2);
    ctx.textBaseline = "middle";
    ctx.fillText(chart.yLabel, 0, 0);
    ctx.restore();

    // The curves, clipped to the plot; a lone point as a dot.
    ctx.save();
    ctx.beginPath();
    ctx.rect(plot.left, plot.top - 2, plot.right - plot.left + 2, plot.bottom - plot.top + 4);
    ctx.clip();
    ctx.lineWidth = 2;
    ctx.lineJoin = "round";
    for (const { line, points } of lines) {
      ctx.strokeStyle = line.color;
      ctx.fillStyle = line.color;
      if (points.length === 1) {
        ctx.beginPath();
        ctx.arc(px(points[0][0]), py(points[0][1]), 3, 0, 2 * Math.PI);
        ctx.fill();
        continue;
      }
      ctx.beginPath();
      points.forEach((p, i) => (i ? ctx.lineTo(px(p[0]), py(p[1])) : ctx.moveTo(px(p[0]), py(p[1]))));
      ctx.stroke();
    }
    ctx.restore();

    // Legend above the plot: a swatch and a name per line (the ones without points greyed).
    ctx.textAlign = "left";
    ctx.textBaseline = "middle";
    let x = plot.left;
    for (const { line, points } of lines) {
      ctx.fillStyle = points.length ? line.color : "#aaa";
      ctx.fillRect(x, 11, 14, 3);
      ctx.fillStyle = points.length ? "#222" : "#888";
      const text = points.length ? line.label : line.label + " (none yet)";
      ctx.fillText(text, x + 19, 13);
      x += 19 + ctx.measureText(text).width + 16;
    }
  }

  // An admin API call with the sign-in cookie; null when the visitor is not the operator.
  async function adminGet(path) {
    let response;
    try {
      response = await fetch(path, { cache: "no-store", credentials: "same-origin", headers: CSRF });
    } catch (err) {
      throw new Error("Cannot reach the server (" + err.message + ").");
    }
    if (response.status === 401 || response.status === 403) return null;
    if (!response.ok) throw new Error(await describe(response));
    return response.json();
  }

  const percent = (x) => (x === null || x === undefined ? "—" : Math.round(100 * x) + "%");
  const seconds = (x) => (x === null || x === undefined ? "—" : x.toFixed(1) + " s");

  // "12 of 50 queries labelled (24%), the run's budget", as the server first rendered it.
  function progressText(run) {
    const c = run.counts;
    const posted = c.pending + c.leased + c.complete + c.discarded;
    const labelled = c.complete + c.discarded;
    const goal = run.budget || posted;
    const pct = goal ? Math.floor((100 * labelled) / goal) : 0;
    const ofWhat = run.budget ? "the run's budget" : "the queries posted so far (no budget given)";
    return { labelled: labelled, goal: goal, posted: posted,
             text: labelled + " of " + goal + " queries labelled (" + pct + "%), " + ofWhat };
  }

  function showRun(view, run) {
    const p = progressText(run);
    const bar = view.section.querySelector("progress");
    bar.max = Math.max(1, p.goal);
    bar.value = p.labelled;
    bar.textContent = p.labelled + " of " + p.goal;
    view.section.querySelector("[data-part=progress]").textContent = p.text;
    const status = view.section.querySelector("[data-part=run-status]");
    status.textContent = run.status;
    status.className = "status status-" + run.status;
    const dd = view.section.querySelectorAll(".counts dd");
    [p.posted, run.counts.pending, run.counts.leased, run.counts.complete, run.counts.discarded]
      .forEach((n, i) => { if (dd[i]) dd[i].textContent = String(n); });
  }

  function showStats(view, stats) {
    const points = stats.labels_over_time || [];
    const t0 = points.length ? points[0][0] : 0;
    const span = points.length ? points[points.length - 1][0] - t0 : 0;
    const [, unit, name] = TIME_UNITS.find(([below]) => span < below);
    view.labelsUnit = name + " since the first label";
    view.labels = points.map((p) => [(p[0] - t0) / unit, p[1]]);
    const a = stats.agreement || {};
    view.operator.querySelector("[data-part=agreement]").textContent =
      "Agreement between labellers (Krippendorff's α): " +
      (a.alpha === null || a.alpha === undefined ? "not yet measurable" : a.alpha.toFixed(2)) +
      " over " + (a.queries || 0) + " queries with two or more labels.";
    view.operator.hidden = false;
    drawLabels(view);
  }

  function drawLabels(view) {
    if (view.labels !== null && !view.operator.hidden) {
      draw(view.labelsCanvas, { ...LABELS_CHART, xLabel: view.labelsUnit }, { labels: view.labels });
    }
  }

  function showLabellers(list) {
    const table = document.getElementById("labellers-table");
    const status = document.getElementById("labellers-status");
    if (!table) return;
    const body = table.tBodies[0];
    body.replaceChildren();
    for (const l of list.labellers) {
      const row = body.insertRow();
      const state = l.disabled ? "disabled" : l.answers_excluded ? "answers excluded" : "active";
      const cells = [
        ["#", String(l.id)],
        ["Name", l.name],
        ["State", state],
        ["Answers", String(l.answers)],
        ["Median time", seconds(l.median_answer_seconds)],
        ["Gold accuracy", percent(l.gold_accuracy) + (l.gold_answers ? " of " + l.gold_answers : "")],
        ["Self-consistency", percent(l.self_consistency) + (l.repeat_answers ? " of " + l.repeat_answers : "")],
        ["Agreement", percent(l.agreement) + (l.agreement_pairs ? " of " + l.agreement_pairs : "")],
      ];
      for (const [label, text] of cells) {
        const cell = row.insertCell();
        cell.dataset.label = label;
        cell.textContent = text;
      }
    }
    status.textContent = list.labellers.length
      ? list.labellers.length + " labeller" + (list.labellers.length === 1 ? "" : "s") +
        ", figures over every run. Times are from handing out a pair to its answer."
      : "No labellers yet. An admin adds one with POST /api/v1/labellers.";
    table.hidden = list.labellers.length === 0;
  }

  // The operator's figures: runs (status, progress, counts), each run's stats, the labellers.
  async function refreshOperator() {
    if (operator === false) return;
    try {
      const labellers = await adminGet("/api/v1/labellers");
      if (labellers === null) {
        operator = false;
        return;
      }
      operator = true;
      showLabellers(labellers);
      await refreshProgress();
      await Promise.all(runs.map(async (view) => {
        const stats = await adminGet("/api/v1/runs/" + encodeURIComponent(view.id) + "/stats");
        if (stats) showStats(view, stats);
      }));
    } catch (err) {
      const status = document.getElementById("labellers-status");
      if (status) status.textContent = "Cannot load the operator's figures: " + err.message;
    }
  }

  // Each run's status, progress and counts (GET /api/v1/runs), for the operator.
  async function refreshProgress() {
    const list = await adminGet("/api/v1/runs");
    if (list === null) {
      operator = false;
      return;
    }
    const byId = new Map((list.runs || []).map((r) => [String(r.id), r]));
    for (const view of runs) {
      const run = byId.get(view.id);
      if (run) showRun(view, run);
    }
  }

  // Between the full refreshes, the run list alone every PROGRESS_MS, once the visitor is
  // known to be the operator; one request at a time, none while the tab is hidden.
  let progressTimer = null;
  let progressing = false;
  async function progressLoop() {
    clearTimeout(progressTimer);
    if (progressing) return;
    progressing = true;
    try {
      if (operator === true && !document.hidden && !refreshing) await refreshProgress();
    } catch (err) {
      const status = document.getElementById("labellers-status");
      if (status) status.textContent = "Cannot load the runs' progress: " + err.message;
    } finally {
      progressing = false;
      if (operator !== false) progressTimer = setTimeout(progressLoop, PROGRESS_MS);
    }
  }

  // The export link downloads with the cookie and the CSRF header (a plain link sends no header).
  document.addEventListener("click", async (event) => {
    const link = event.target.closest && event.target.closest("a[href$='/export']");
    if (!link || !operator) return;
    event.preventDefault();
    try {
      const response = await fetch(link.href, { credentials: "same-origin", headers: CSRF });
      if (!response.ok) throw new Error(await describe(response));
      const url = URL.createObjectURL(await response.blob());
      const save = document.createElement("a");
      save.href = url;
      save.download = "run-" + link.closest("[data-run-id]").dataset.runId + ".jsonl";
      document.body.appendChild(save);
      save.click();
      save.remove();
      setTimeout(() => URL.revokeObjectURL(url), 10000);
    } catch (err) {
      const status = document.getElementById("labellers-status");
      if (status) status.textContent = "Cannot export: " + err.message;
    }
  });

  // One refresh at a time, the next one REFRESH_MS after it ends; none while the tab is hidden.
  let timer = null;
  let refreshing = false;
  async function refreshAll() {
    clearTimeout(timer);
    if (refreshing) return; // the refresh under way schedules the next
    refreshing = true;
    try {
      if (!document.hidden) await Promise.all([...runs.map(refresh), refreshOperator()]);
    } finally {
      refreshing = false;
      // Even after an error in drawing: the next refresh is always scheduled.
      timer = setTimeout(refreshAll, REFRESH_MS);
    }
  }

  let redraw = null;
  window.addEventListener("resize", () => {
    if (redraw === null) redraw = requestAnimationFrame(() => {
      redraw = null;
      runs.forEach(show);
      runs.forEach(drawLabels);
    });
  });
  document.addEventListener("visibilitychange", () => {
    if (!document.hidden) refreshAll();
  });
  refreshAll();
  progressLoop();
})();
