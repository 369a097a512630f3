// Worked examples for the labelling page's onboarding (issue 17, item 5): per env, two pairs
// with the answer a careful labeller gives and why, drawn by the env's own renderer. Clips
// are made here from a few numbers (the states a renderer reads), 25 steps like a trainer's
// segments, played at 15 fps (1.7 s, as --clip-seconds posts them). An env without examples
// gets its instruction and the four answers explained (label.js).
"use strict";
(function () {
  const STEPS = 25;
  const FPS = 15;

  // Pendulum-v1: θ (0 upright) from `theta0` by `step` a frame, a constant torque.
  function pendulum(theta0, step, torque) {
    const observations = [];
    for (let t = 0; t <= STEPS; t++) {
      const theta = theta0 + step * t;
      observations.push([Math.cos(theta), Math.sin(theta), step * 30]);
    }
    const actions = Array.from({ length: STEPS }, () => [torque]);
    return { env: "Pendulum-v1", fps: FPS, observations, actions };
  }

  // MountainCarContinuous-v0: the car from `x0` by `step` a frame, a constant force.
  function car(x0, step, force) {
    const observations = [];
    for (let t = 0; t <= STEPS; t++) observations.push([x0 + step * t, step]);
    const actions = Array.from({ length: STEPS }, () => [force]);
    return { env: "MountainCarContinuous-v0", fps: FPS, observations, actions };
  }

  window.RLHF_EXAMPLES = {
    "Pendulum-v1": [
      {
        left: pendulum(0.6, -0.02, -1.0),
        right: pendulum(2.9, 0.012, 0.0),
        answer: "left",
        why: "the left rod rises towards upright (the dashed line); the right one hangs down.",
      },
      {
        left: pendulum(0.05, 0.0, 1.8),
        right: pendulum(-0.05, 0.0, 0.2),
        answer: "right",
        why: "both stay upright, and the right one does it with less effort (a shorter orange torque arc).",
      },
    ],
    "MountainCarContinuous-v0": [
      {
        left: car(-0.5, 0.006, 1.0),
        right: car(-0.5, -0.004, -0.6),
        answer: "left",
        why: "the left car gets closer to the flag (the trail and the distance in the corner); the right one rolls away from it.",
      },
      {
        left: car(-0.55, 0.0015, 0.3),
        right: car(0.2, 0.008, 1.0),
        answer: "right",
        why: "the right car climbs the right hill almost to the flag; the left one barely moves in the valley.",
      },
    ],
  };
})();
