// The labelling page: fetch the next query (leased to this labeller), draw both clips from
// their states on canvases looping in sync, and send the answer chosen by button or key.
// The API calls authenticate by the HttpOnly sign-in cookie; every call sends the
// X-Requested-With header the server requires of cookie requests (its CSRF check).
// Data from the server only ever reaches the page through textContent.
//
// Answers are only those a person gave (docs/SERVER.md, "Answers that were given"): a held
// key's auto-repeat is ignored; with `watch_first` no answer is taken before both clips have
// played through once; an answer is held for `undo_ms` ("Recorded: Left — Undo") before it
// is sent; and one the server refuses for going too fast (429) is kept and sent again after
// its Retry-After.
//
// Progress is the server's (GET /api/v1/progress): "Answered 12 of 50" for the run being
// labelled, and once a run's quota is reached and nothing more is leased, its completion code.
//
// Onboarding (with `onboarding`, --onboarding): before a labeller's first pair the page shows
// the task's instruction, what the four answers mean and two worked example pairs
// (onboarding.js, drawn by the env's renderer), until the labeller starts or skips; the
// server remembers it for the labeller (POST /api/v1/onboarding), on any device.
"use strict";
(function () {
  const POLL_MS = 3000;
  const KEYS = { ArrowLeft: "left", ArrowRight: "right", ArrowUp: "equal", ArrowDown: "incomparable" };
  const NAMES = { left: "Left is better", right: "Right is better", equal: "Equally good", incomparable: "Can't tell" };

  const $ = (id) => document.getElementById(id);
  const el = {
    loading: $("loading"),
    error: $("error"),
    empty: $("empty"),
    finished: $("finished"),
    done: $("done"),
    doneCount: $("done-count"),
    completionCode: $("completion-code"),
    quota: $("quota"),
    query: $("query"),
    instruction: $("instruction"),
    answered: $("answered"),
    play: $("play"),
    replay: $("replay"),
    speed: $("speed"),
    clock: $("clock"),
    watchHint: $("watch-hint"),
    recorded: $("recorded"),
    recordedText: $("recorded-text"),
    announcer: $("announcer"),
    undo: $("undo"),
    canvases: [$("left"), $("right")],
    onboarding: $("onboarding"),
    onboardingTask: $("onboarding-task"),
    examples: $("examples"),
    noExamples: $("no-examples"),
    onboardingStart: $("onboarding-start"),
    onboardingSkip: $("onboarding-skip"),
  };
  // How answers are taken, from the server's flags (--watch-first, --undo-seconds).
  const RULES = JSON.parse(el.instruction.dataset.answerRules);
  // Each environment's instruction, from the registry (wire/src/envs.rs) through the page.
  const { instructions: INSTRUCTIONS, generic: GENERIC_INSTRUCTION } =
    JSON.parse(el.instruction.dataset.instructions);

  const state = {
    query: null, // the NextQuery being shown
    busy: false, // an answer is being sent
    answerError: false, // the error shown is about the last answer
    playing: true,
    speed: 1,
    elapsed: 0, // seconds of clip time played
    lastTick: null,
    frameRequest: null,
    pollTimer: null,
    watched: false, // both clips have played through once since the pair was shown
    held: null, // {choice, timer}: an answer waiting out its undo window
    done: null, // the RunProgress whose quota this labeller has reached, with its code
    onboarded: null, // the labeller has been through the onboarding (null: not known yet)
    exampleRequest: null, // the animation frame of the examples being shown
    announceTimer: null, // the announcement about to be made
  };

  function showError(message) {
    el.error.textContent = message;
    el.error.hidden = false;
  }

  function clearError() {
    el.error.hidden = true;
    el.error.textContent = "";
  }

  // Read an API error in our shape ({"error": {"code", "message"}}) into a sentence.
  async function describe(response) {
    let detail = "";
    try {
      const body = await response.json();
      if (body && body.error) detail = body.error.message + " (" + body.error.code + ").";
    } catch (_) {
      detail = response.statusText + ".";
    }
    if (response.status === 401) detail += " Your sign-in is no longer valid; open your sign-in link again.";
    return "The server answered " + response.status + ": " + detail;
  }

  // The code of an API error without consuming the response's body.
  async function errorCode(response) {
    try {
      const body = await response.clone().json();
      return body && body.error ? body.error.code : "";
    } catch (_) {
      return "";
    }
  }

  function api(path, options) {
    const init = Object.assign({ credentials: "same-origin", cache: "no-store" }, options || {});
    init.headers = Object.assign({ "X-Requested-With": "rlhf", Accept: "application/json" }, init.headers || {});
    return fetch(path, init);
  }

  // The server's count of this labeller's answers, for the run of the pair shown (else the
  // first run still going); remembers a run whose quota is reached (its completion code).
  async function refreshProgress() {
    let runs;
    try {
      const response = await api("/api/v1/progress");
      if (!response.ok) return;
      const progress = await response.json();
      runs = progress.runs || [];
      state.onboarded = progress.onboarded === true;
    } catch (_) {
      return; // the count waits for the next answer; fetchNext reports a lost server
    }
    const shown = state.query && runs.find((r) => r.run_id === state.query.run_id);
    const run = shown || runs.find((r) => r.status !== "finished") || runs[runs.length - 1];
    el.answered.textContent = String(run ? run.answered : 0);
    el.quota.textContent = run && run.quota ? " of " + run.quota : "";
    state.done = runs.find((r) => r.completion_code) || null;
  }

  // Nothing to show: the completion code if a quota was reached, else `which`.
  function showNothing(which) {
    if (state.done) {
      el.doneCount.textContent = String(state.done.quota);
      el.completionCode.textContent = state.done.completion_code;
      showEmpty(el.done);
    } else {
      showEmpty(which);
    }
  }

  function schedulePoll() {
    clearTimeout(state.pollTimer);
    state.pollTimer = setTimeout(fetchNext, POLL_MS);
  }

  // Show the next query (or the empty state). An error about the last answer stays shown
  // (state.answerError) until the next answer; other errors clear once the server answers.
  async function fetchNext() {
    const keepError = state.answerError;
    clearTimeout(state.pollTimer);
    let response;
    try {
      response = await api("/api/v1/queries/next");
    } catch (err) {
      showError("Cannot reach the server (" + err.message + "); trying again in a few seconds.");
      schedulePoll();
      return;
    }
    el.loading.hidden = true;
    if (response.status === 204) {
      if (!keepError) clearError();
      state.query = null;
      await refreshProgress();
      showNothing(el.empty);
      schedulePoll();
      return;
    }
    if (response.status === 410) {
      // Every run is finished: say so, not an error. Keep asking (a new run may start).
      clearError();
      state.query = null;
      await refreshProgress();
      showNothing(el.finished);
      schedulePoll();
      return;
    }
    if (!response.ok) {
      showError(await describe(response));
      if (response.status !== 401) schedulePoll();
      return;
    }
    let query;
    try {
      query = await response.json();
    } catch (err) {
      showError("The server sent a query this page cannot read: " + err.message);
      schedulePoll();
      return;
    }
    if (!keepError) clearError();
    if (RULES.onboarding && state.onboarded !== true) {
      if (state.onboarded === null) await refreshProgress();
      if (state.onboarded === false) {
        showOnboarding(query.left.env);
        return;
      }
    }
    showQuery(query);
    refreshProgress();
  }

  // The introduction before the first pair: the task, the answers, the env's worked examples.
  function showOnboarding(env) {
    el.empty.hidden = true;
    el.finished.hidden = true;
    el.done.hidden = true;
    el.query.hidden = true;
    el.onboardingTask.textContent = INSTRUCTIONS[env] || GENERIC_INSTRUCTION;
    const examples = (window.RLHF_EXAMPLES || {})[env] || [];
    el.examples.replaceChildren();
    examples.forEach((example, i) => {
      const figure = document.createElement("figure");
      figure.className = "example";
      const clips = document.createElement("div");
      clips.className = "clips";
      ["left", "right"].forEach((side) => {
        const canvas = document.createElement("canvas");
        canvas.width = 480;
        canvas.height = 360;
        canvas.setAttribute("aria-label", "example " + (i + 1) + ", " + side + " clip");
        canvas.dataset.side = side;
        clips.append(canvas);
      });
      const caption = document.createElement("figcaption");
      const answer = document.createElement("strong");
      answer.textContent = "Example " + (i + 1) + ": " + NAMES[example.answer] + ".";
      caption.append(answer, " Because " + example.why);
      figure.append(clips, caption);
      figure.example = example;
      el.examples.append(figure);
    });
    el.noExamples.hidden = examples.length > 0;
    el.onboarding.hidden = false;
    window.scrollTo(0, 0);
    const started = performance.now();
    const draw = (now) => {
      el.examples.querySelectorAll("figure").forEach((figure) => {
        figure.querySelectorAll("canvas").forEach((canvas) => {
          const clip = figure.example[canvas.dataset.side];
          // A frame's time can be a little before `started`.
          const t = Math.floor((Math.max(0, now - started) / 1000) * clip.fps) % frames(clip);
          const ctx = canvas.getContext("2d");
          rendererFor(clip.env)(ctx, clip, t, canvas.width, canvas.height);
          drawClipProgress(ctx, t, frames(clip), canvas.width, canvas.height);
        });
      });
      state.exampleRequest = el.onboarding.hidden ? null : requestAnimationFrame(drawOrSay);
    };
    const drawOrSay = (now) => {
      try {
        draw(now);
      } catch (err) {
        showError("Cannot draw the examples: " + err.message);
      }
    };
    cancelAnimationFrame(state.exampleRequest);
    state.exampleRequest = requestAnimationFrame(drawOrSay);
  }

  // Started or skipped: the server remembers it, and the first pair is shown.
  async function finishOnboarding() {
    state.onboarded = true;
    el.onboarding.hidden = true;
    cancelAnimationFrame(state.exampleRequest);
    state.exampleRequest = null;
    try {
      const response = await api("/api/v1/onboarding", { method: "POST" });
      if (!response.ok) showError(await describe(response));
    } catch (err) {
      showError("Cannot reach the server (" + err.message + "); the introduction may show again.");
    }
    await fetchNext();
  }

  // Show `which` of the two states without a pair (nothing waiting, or the run finished).
  function showEmpty(which) {
    stopPlayback();
    state.query = null;
    el.query.hidden = true;
    el.onboarding.hidden = true;
    el.empty.hidden = which !== el.empty;
    el.finished.hidden = which !== el.finished;
    el.done.hidden = which !== el.done;
  }

  function showQuery(query) {
    state.query = query;
    el.empty.hidden = true;
    el.finished.hidden = true;
    el.done.hidden = true;
    el.onboarding.hidden = true;
    el.query.hidden = false;
    // A new pair starts at the top of the page (on a phone the last one may be scrolled).
    window.scrollTo(0, 0);
    const env = query.left.env;
    el.instruction.textContent = INSTRUCTIONS[env] || GENERIC_INSTRUCTION;
    state.watched = !RULES.watch_first;
    el.watchHint.hidden = state.watched;
    el.recorded.hidden = true;
    setAnswerButtonsDisabled(!state.watched);
    state.elapsed = 0;
    state.playing = true;
    el.play.textContent = "Pause";
    drawFrame();
    startPlayback();
  }

  function rendererFor(env) {
    const renderers = window.RLHF_RENDERERS || {};
    return renderers[env] || window.RLHF_RENDER_TRACES;
  }

  // Frames of a clip and its duration in seconds.
  const frames = (clip) => clip.observations.length;
  const duration = (clip) => frames(clip) / clip.fps;

  // A thin bar along the bottom of a clip's canvas: how far through its own frames it is (the
  // shorter clip's bar is full while it holds its last frame).
  function drawClipProgress(ctx, t, n, w, h) {
    const done = n > 1 ? t / (n - 1) : 1;
    ctx.fillStyle = "#dadce0";
    ctx.fillRect(0, h - 5, w, 5);
    ctx.fillStyle = "#1a73e8";
    ctx.fillRect(0, h - 5, Math.round(w * done), 5);
  }

  // Both clips share one clock; the loop is as long as the longer clip, and the shorter one
  // holds its last frame until both start over together.
  function drawFrame() {
    const q = state.query;
    if (!q) return;
    const clips = [q.left, q.right];
    const period = Math.max(duration(q.left), duration(q.right));
    if (!state.watched && state.elapsed >= period) {
      // Both clips have played to their end once: answers are taken from now on.
      state.watched = true;
      el.watchHint.hidden = true;
      if (!state.held && !state.busy) setAnswerButtonsDisabled(false);
    }
    const time = state.elapsed % period;
    clips.forEach((clip, i) => {
      const canvas = el.canvases[i];
      const ctx = canvas.getContext("2d");
      const t = Math.min(frames(clip) - 1, Math.floor(time * clip.fps));
      try {
        rendererFor(clip.env)(ctx, clip, t, canvas.width, canvas.height);
        drawClipProgress(ctx, t, frames(clip), canvas.width, canvas.height);
      } catch (err) {
        showError("Cannot draw the " + (i === 0 ? "left" : "right") + " clip: " + err.message);
        stopPlayback();
      }
    });
    el.clock.textContent = time.toFixed(1) + " s / " + period.toFixed(1) + " s";
  }

  function tick(now) {
    state.frameRequest = null;
    if (!state.playing || !state.query) return;
    if (state.lastTick !== null) state.elapsed += ((now - state.lastTick) / 1000) * state.speed;
    state.lastTick = now;
    drawFrame();
    state.frameRequest = requestAnimationFrame(tick);
  }

  function startPlayback() {
    state.lastTick = null;
    if (state.frameRequest === null) state.frameRequest = requestAnimationFrame(tick);
  }

  function stopPlayback() {
    if (state.frameRequest !== null) cancelAnimationFrame(state.frameRequest);
    state.frameRequest = null;
  }

  function togglePlay() {
    if (!state.query) return;
    state.playing = !state.playing;
    el.play.textContent = state.playing ? "Pause" : "Play";
    if (state.playing) startPlayback();
    else stopPlayback();
  }

  function replay() {
    if (!state.query) return;
    state.elapsed = 0;
    drawFrame();
    if (!state.playing) togglePlay();
  }

  // Say `text` to screen readers through the page's live region. Cleared first, so that the
  // same answer twice in a row is announced twice.
  function announce(text) {
    el.announcer.textContent = "";
    clearTimeout(state.announceTimer);
    state.announceTimer = setTimeout(() => (el.announcer.textContent = text), 100);
  }

  function setAnswerButtonsDisabled(disabled) {
    document.querySelectorAll("[data-choice]").forEach((b) => (b.disabled = disabled));
  }

  // An answer by button or key: held for the undo window, then sent.
  function choose(choice) {
    if (!state.query || state.busy || state.held || !state.watched) return;
    setAnswerButtonsDisabled(true);
    el.recordedText.textContent = "Recorded: " + NAMES[choice] + ".";
    announce(el.recordedText.textContent);
    el.undo.hidden = RULES.undo_ms <= 0;
    el.recorded.hidden = false;
    if (RULES.undo_ms <= 0) {
      send(choice);
      return;
    }
    state.held = { choice: choice, timer: setTimeout(() => sendHeld(), RULES.undo_ms) };
  }

  function sendHeld() {
    const held = state.held;
    if (!held) return;
    clearTimeout(held.timer);
    state.held = null;
    el.undo.hidden = true;
    send(held.choice);
  }

  function undo() {
    if (!state.held) return;
    clearTimeout(state.held.timer);
    state.held = null;
    el.recorded.hidden = true;
    announce("Answer undone.");
    setAnswerButtonsDisabled(false);
  }

  async function send(choice) {
    const q = state.query;
    if (!q || state.busy) return;
    state.busy = true;
    state.answerError = false;
    setAnswerButtonsDisabled(true);
    try {
      const response = await api("/api/v1/queries/" + encodeURIComponent(q.query_id) + "/answer", {
        method: "POST",
        headers: { "Content-Type": "application/json" },
        body: JSON.stringify({ choice: choice }),
      });
      if (response.status === 409 && (await errorCode(response)) === "run_finished") {
        // The run ended while this pair was shown: nothing more is needed.
        clearError();
        state.query = null;
        await refreshProgress();
        showNothing(el.finished);
        schedulePoll();
        return;
      }
      if (response.status === 404 || response.status === 409) {
        // This pair can no longer take this answer (completed by others, lease lost, ...):
        // say why and move on to the next one.
        showError((await describe(response)) + " Showing the next pair.");
        state.answerError = true;
        await fetchNext();
        return;
      }
      if (response.status === 429) {
        // Faster than this study allows: the answer is kept and sent again when allowed.
        const wait = Math.max(1, Number(response.headers.get("Retry-After")) || 1);
        showError((await describe(response)) + " Your answer is kept and sent in " + wait + " s.");
        state.held = { choice: choice, timer: setTimeout(() => sendHeld(), wait * 1000) };
        return;
      }
      if (!response.ok) {
        showError(await describe(response));
        el.recorded.hidden = true;
        setAnswerButtonsDisabled(false);
        return;
      }
      clearError();
      await fetchNext();
    } catch (err) {
      showError("Cannot send the answer (" + err.message + "); try again.");
      el.recorded.hidden = true;
      setAnswerButtonsDisabled(false);
    } finally {
      state.busy = false;
    }
  }

  document.addEventListener("keydown", (event) => {
    if (event.altKey || event.ctrlKey || event.metaKey) return;
    if (event.target instanceof HTMLSelectElement) return; // arrows change the speed there
    const choice = KEYS[event.key];
    if (event.repeat) {
      // A held key repeats: only its first press counts, for answers and controls alike.
      if (choice || event.key === " ") event.preventDefault();
      return;
    }
    if (choice) {
      event.preventDefault();
      choose(choice);
    } else if (event.key === "Backspace" && state.held) {
      event.preventDefault();
      undo();
    } else if (event.key === " " && !(event.target instanceof HTMLButtonElement)) {
      event.preventDefault();
      togglePlay();
    } else if (event.key === "r" || event.key === "R") {
      replay();
    }
  });
  document.querySelectorAll("[data-choice]").forEach((button) =>
    button.addEventListener("click", () => choose(button.dataset.choice)),
  );
  el.undo.addEventListener("click", undo);
  el.onboardingStart.addEventListener("click", finishOnboarding);
  el.onboardingSkip.addEventListener("click", finishOnboarding);
  el.play.addEventListener("click", togglePlay);
  el.replay.addEventListener("click", replay);
  el.speed.addEventListener("change", () => {
    state.speed = Number(el.speed.value) || 1;
  });
  fetchNext();
})();
