"""Side-by-side benchmark of this project against Stable-Baselines3 and imitation.

Runs, on this machine, interleaved A B A B (ours, theirs, ours, theirs, ...) for --repeats
seeds:

1. `ppo`: PPO on Pendulum-v1's true reward, 1e5 steps. Ours: `trainer train` with its
   defaults (the settings of README's sweep). Theirs: SB3 PPO with rl-zoo's tuned settings
   (sb3_ppo.py).
2. `rlhf`: preference-based RL on Pendulum-v1, 1000 synthetic comparisons of 25-step
   fragments, one shared env-step budget (--rlhf-steps). Ours: `trainer train --reward learned`
   with docs/RLHF.md's command, its query and refit rates scaled to the budget. Theirs:
   imitation's PreferenceComparisons as its tutorial sets it up (imitation_pref.py).
   With --rest-gatherer a third side, `rest`: the same imitation set-up with its labels asked
   through this project's server (clients/python/examples/imitation_pendulum.py: a `server`
   on a free port, a `label-bot` answering as SyntheticGatherer does, Boltzmann-rational with
   β = 1, and rlhf_client.RestGatherer), which also reports how long training waited for them.

Each run is its own process, capped by --timeout. Measured per run: wall time of the
process (start-up, training and the final evaluation), the training time the run reports
itself, env steps and steps per training second, the final deterministic evaluation over 100
episodes (reset seeds 10000-10099, true reward), and peak memory (the process's max RSS from
wait4). The 1-minute load average is sampled every 5 s throughout.

Writes results.json and results.md to --out and prints the Markdown. Only the standard
library is used, so `--only ours` runs without the virtual environment (the test
trainer/tests/peers_ours.rs does that with --tiny budgets).
"""

import argparse
import datetime as dt
import json
import os
import platform
import shutil
import signal
import statistics
import subprocess
import sys
import threading
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parent.parent

TASKS = {
    "ppo": "PPO, true reward, Pendulum-v1",
    "rlhf": "preference-based RL, Pendulum-v1",
}
PEERS = {"ppo": "Stable-Baselines3 PPO (rl-zoo)", "rlhf": "imitation PreferenceComparisons"}
REST_EXAMPLE = REPO / "clients" / "python" / "examples" / "imitation_pendulum.py"


def budgets(args) -> dict:
    """The run sizes; --tiny shrinks every one (for the test of our side)."""
    if args.tiny:
        return dict(ppo_steps=2048, rlhf_steps=6144, queries=20, eval_episodes=3, iterations=2)
    return dict(
        ppo_steps=args.ppo_steps,
        rlhf_steps=args.rlhf_steps,
        queries=args.queries,
        eval_episodes=100,
        iterations=60,
    )


def ours_command(trainer: str, task: str, seed: int, out: Path, b: dict, seg: int) -> list:
    common = ["--env", "Pendulum-v1", "--seed", str(seed), "--out", str(out)]
    common += ["--eval-every", "0", "--checkpoint-every", "0"]
    common += ["--final-eval-episodes", str(b["eval_episodes"]), "--eval-seed", "10000"]
    if task == "ppo":
        return [trainer, "train", "--total-steps", str(b["ppo_steps"])] + common
    steps, queries = b["rlhf_steps"], b["queries"]
    # The learned-reward defaults, as a user runs them (docs/RLHF.md, "Defaults"): 20% of the
    # queries before PPO starts, the rest over the first half of the steps, the paper's
    # ensemble; only the budget and the segment length (imitation's fragment) are set.
    return [
        trainer, "train", "--reward", "learned", "--teacher", "oracle",
        "--total-steps", str(steps), "--max-queries", str(queries), "--segment-len", str(seg),
    ] + common  # fmt: skip


def theirs_command(python: str, task: str, side: str, seed: int, result: Path, b: dict,
                   args) -> list:  # fmt: skip
    common = ["--seed", str(seed), "--eval-episodes", str(b["eval_episodes"])]
    common += ["--eval-seed", "10000", "--threads", str(args.threads), "--result", str(result)]
    if task == "ppo":
        return [python, str(HERE / "sb3_ppo.py"), "--total-steps", str(b["ppo_steps"])] + common
    budget = ["--total-steps", str(b["rlhf_steps"]), "--comparisons", str(b["queries"]),
              "--fragment-len", str(args.segment_len), "--iterations", str(b["iterations"])]  # fmt: skip
    if side == "rest":
        # The label-bot's seed is the run's, so its Bernoulli draws differ from seed to seed.
        bot = f"--teacher stochastic --teacher-beta 1 --poll-seconds 0.1 --seed {seed}"
        return [python, str(REST_EXAMPLE), "--spawn-server", args.server_bin,
                "--label-bot", args.label_bot_bin, "--bot-args", bot] + budget + common  # fmt: skip
    return [python, str(HERE / "imitation_pref.py")] + budget + common


GNU_TIME = Path("/usr/bin/time")


def run_process(cmd: list, log: Path, timeout: float, threads: int) -> dict:
    """Runs cmd to completion (or kills its process group at the timeout).

    Peak memory is the command's own max RSS. A child forked from this (Python) process would
    inherit the driver's high-water mark across exec, so when GNU time is installed it is the
    launcher (`/usr/bin/time -f %M`, a small C program) and reports the command's max RSS;
    otherwise wait4's figure is used, which is at least the driver's own (~15 MiB).
    """
    env = dict(os.environ)
    for k in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        env[k] = str(threads)
    env.setdefault("RUST_LOG", "info")
    rss_file = log.with_suffix(".maxrss")
    launcher = ["/usr/bin/time", "-f", "%M", "-o", str(rss_file)] if GNU_TIME.exists() else []
    with open(log, "w") as f:
        f.write(" ".join(cmd) + "\n")
        f.flush()
        t0 = time.perf_counter()
        proc = subprocess.Popen(launcher + cmd, stdout=f, stderr=subprocess.STDOUT, env=env,
                                cwd=REPO, start_new_session=True)  # fmt: skip
        timed_out = False
        while True:
            pid, status, usage = os.wait4(proc.pid, os.WNOHANG)
            if pid:
                break
            if time.perf_counter() - t0 > timeout:
                os.killpg(proc.pid, signal.SIGKILL)
                timed_out = True
                pid, status, usage = os.wait4(proc.pid, 0)
                break
            time.sleep(0.05)
        wall = time.perf_counter() - t0
    proc.returncode = os.waitstatus_to_exitcode(status)
    rss_kib, source = usage.ru_maxrss, "wait4"  # Linux reports KiB
    try:
        rss_kib, source = int(rss_file.read_text().split()[-1]), "gnu-time"
    except (OSError, ValueError, IndexError):
        pass
    return {
        "wall_seconds": wall,
        "max_rss_mb": rss_kib / 1024.0,
        "max_rss_source": source,
        "exit_code": proc.returncode,
        "timed_out": timed_out,
    }


def parse_ours(out: Path) -> dict:
    """The fields the table needs from a `trainer train` run folder's summary.json."""
    s = json.loads((out / "summary.json").read_text())
    return {
        "train_seconds": s["wall_seconds"],
        "env_steps": s["global_step"],
        "episodes": s["episodes"],
        "mean_return": s["mean_return"],
        "std_return": s["std_return"],
        **({"queries": s["queries"]} if "queries" in s else {}),
    }


def parse_theirs(result: Path) -> dict:
    return json.loads(result.read_text())


class LoadSampler(threading.Thread):
    """Samples the 1-minute load average every `period` seconds until stopped."""

    def __init__(self, period: float = 5.0):
        super().__init__(daemon=True)
        self.period, self.samples, self.stop = period, [], threading.Event()

    def run(self):
        while not self.stop.is_set():
            self.samples.append(os.getloadavg()[0])
            self.stop.wait(self.period)


def machine() -> dict:
    model = ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    mem = ""
    try:
        mem = Path("/proc/meminfo").read_text().splitlines()[0].split(":", 1)[1].strip()
    except (OSError, IndexError):
        pass
    return {
        "nproc": os.cpu_count(),
        "cpu_model": model,
        "mem_total": mem,
        "kernel": platform.release(),
        "python": platform.python_version(),
    }


def git_rev() -> str:
    try:
        return subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], cwd=REPO, capture_output=True, text=True
        ).stdout.strip()
    except OSError:
        return ""


def mean(xs):
    xs = [x for x in xs if x is not None]
    return statistics.fmean(xs) if xs else None


def aggregate(runs: list) -> list:
    """One row per (task, metric): mean over the successful runs of each side, and the ratio."""
    rows = []
    for task in TASKS:
        ok = {s: [r for r in runs if r["task"] == task and r["side"] == s and r["ok"]]
              for s in ("ours", "theirs", "rest")}  # fmt: skip
        if not ok["ours"] and not ok["theirs"] and not ok["rest"]:
            continue
        for key, label in [
            ("wall_seconds", "wall time, whole process (s)"),
            ("train_seconds", "training time (s)"),
            ("env_steps", "env steps"),
            ("steps_per_second", "env steps / training second"),
            ("mean_return", "final eval mean return"),
            ("max_rss_mb", "peak memory, max RSS (MiB)"),
            ("label_wait_seconds", "training waited for labels (s)"),
        ]:
            o = mean(r.get(key) for r in ok["ours"])
            t = mean(r.get(key) for r in ok["theirs"])
            rest = mean(r.get(key) for r in ok["rest"])
            if o is None and t is None and rest is None:
                continue
            ratio = t / o if (o and t is not None and key != "mean_return") else None
            rows.append({"task": task, "metric": key, "label": label, "ours": o, "theirs": t,
                         "rest": rest, "ratio": ratio, "n_ours": len(ok["ours"]),
                         "n_theirs": len(ok["theirs"]), "n_rest": len(ok["rest"])})  # fmt: skip
    return rows


def fmt(x, key=""):
    if x is None:
        return "—"
    if key == "env_steps":
        return f"{x:,.0f}"
    if abs(x) >= 1000:
        return f"{x:,.0f}"
    if abs(x) >= 100:
        return f"{x:.1f}"
    return f"{x:.2f}"


def markdown(report: dict) -> str:
    lines = [
        f"Run {report['started_utc']} → {report['finished_utc']}, trainer built from commit "
        f"{report['trainer_commit']}, final eval over {report['settings']['eval_episodes']} "
        f"episodes, "
        f"{report['machine']['nproc']} cores ({report['machine']['cpu_model']}), 1-min load "
        f"average during the run: mean {fmt(report['load']['mean'])}, "
        f"max {fmt(report['load']['max'])}.",
        "",
    ]
    rest = any(r.get("rest") is not None for r in report["summary"])
    if rest:
        lines += [
            "| task | metric | ours | theirs | theirs / ours | imitation via our server (rest) |",
            "|---|---|---:|---:|---:|---:|",
        ]
    else:
        lines += ["| task | metric | ours | theirs | theirs / ours |", "|---|---|---:|---:|---:|"]
    for r in report["summary"]:
        if r["metric"] == "mean_return" and r["ours"] is not None and r["theirs"] is not None:
            ratio = f"Δ {r['theirs'] - r['ours']:+.1f}"
        else:
            ratio = "—" if r["ratio"] is None else f"{r['ratio']:.3g}×"
        row = (f"| {r['task']} | {r['label']} | {fmt(r['ours'], r['metric'])} | "
               f"{fmt(r['theirs'], r['metric'])} | {ratio} |")  # fmt: skip
        if rest:
            row += f" {fmt(r.get('rest'), r['metric'])} |"
        lines.append(row)
    lines += [
        "",
        "Every run (in the order they ran):",
        "",
        "| # | task | side | seed | wall (s) | train (s) | env steps | steps/s | "
        "eval mean ± std | max RSS (MiB) | load 1-min (start→end) |",
        "|---:|---|---|---:|---:|---:|---:|---:|---|---:|---|",
    ]
    for i, r in enumerate(report["runs"], 1):
        ev = (f"{r['mean_return']:.1f} ± {r['std_return']:.1f}" if r["ok"]
              else ("timeout" if r["timed_out"] else f"failed (exit {r['exit_code']})"))  # fmt: skip
        lines.append(
            f"| {i} | {r['task']} | {r['side']} | {r['seed']} | {fmt(r['wall_seconds'])} | "
            f"{fmt(r.get('train_seconds'))} | {fmt(r.get('env_steps'), 'env_steps')} | "
            f"{fmt(r.get('steps_per_second'))} | {ev} | {fmt(r['max_rss_mb'])} | "
            f"{r['load_start']:.2f} → {r['load_end']:.2f} |"
        )
    return "\n".join(lines) + "\n"


def main() -> int:
    p = argparse.ArgumentParser(description="Benchmark against Stable-Baselines3 and imitation.")
    p.add_argument("--trainer", default=None, help="trainer binary (default: release build)")
    p.add_argument("--python", default=str(HERE / ".venv" / "bin" / "python"))
    p.add_argument("--trainer-commit", default=None, help="commit the trainer was built from")
    p.add_argument("--repeats", type=int, default=2, help="seeds per task and side")
    p.add_argument("--seed", type=int, default=1, help="first seed; run k uses seed + k")
    p.add_argument("--tasks", default="ppo,rlhf")
    p.add_argument("--only", choices=["both", "ours", "theirs", "rest"], default="both",
                   help="one side (rest: only imitation through our server, --rest-gatherer implied)")  # fmt: skip
    p.add_argument("--ppo-steps", type=int, default=100_000)
    p.add_argument("--rlhf-steps", type=int, default=249_856, help="shared budget of agent steps (61 × 4096: imitation's 60 iterations + 1 initial round)")
    p.add_argument("--queries", type=int, default=1000)
    p.add_argument("--segment-len", type=int, default=25)
    p.add_argument("--threads", type=int, default=1, help="torch / BLAS threads of the peers")
    p.add_argument("--timeout", type=float, default=1800, help="seconds per run")
    p.add_argument("--tiny", action="store_true", help="tiny budgets (smoke test)")
    p.add_argument("--out", default=str(HERE / "results"))
    p.add_argument("--render", metavar="RESULTS_JSON", help="only re-print a run's Markdown")
    p.add_argument("--rest-gatherer", action="store_true",
                   help="rlhf: also run imitation with its labels through our server "
                        "(clients/python/examples/imitation_pendulum.py; side `rest`)")  # fmt: skip
    p.add_argument("--server-bin", help="`server` binary for --rest-gatherer (default: beside --trainer)")
    p.add_argument("--label-bot-bin", help="`label-bot` binary for --rest-gatherer (default: beside --trainer)")
    args = p.parse_args()
    args.rest_gatherer = args.rest_gatherer or args.only == "rest"
    if args.render:
        print(markdown(json.loads(Path(args.render).read_text())), end="")
        return 0

    trainer = args.trainer
    if trainer is None:
        target = Path(os.environ.get("CARGO_TARGET_DIR", REPO / "target"))
        trainer = str(target / "release" / "trainer")
    if args.only != "theirs" and not Path(trainer).exists():
        sys.exit(f"--trainer {trainer}: no such file (build it: cargo build --release -p trainer)")
    if args.only != "ours" and not Path(args.python).exists():
        sys.exit(f"--python {args.python}: no such file (bench/peers/run.sh creates the venv)")
    if args.rest_gatherer:
        args.server_bin = args.server_bin or str(Path(trainer).parent / "server")
        args.label_bot_bin = args.label_bot_bin or str(Path(trainer).parent / "label-bot")
        for flag, path in [("--server-bin", args.server_bin), ("--label-bot-bin", args.label_bot_bin)]:
            if not Path(path).exists():
                sys.exit(f"{flag} {path}: no such file (cargo build --release -p server -p trainer)")
    out = Path(args.out)
    work = out / "runs"
    if work.exists():
        shutil.rmtree(work)
    work.mkdir(parents=True)
    b = budgets(args)
    tasks = [t for t in args.tasks.split(",") if t]
    sides = ["ours", "theirs"] if args.only == "both" else [args.only]
    if args.rest_gatherer and args.only in ("both", "theirs"):
        sides.append("rest")

    sampler = LoadSampler()
    sampler.start()
    started = dt.datetime.now(dt.timezone.utc)
    runs = []
    for k in range(args.repeats):
        seed = args.seed + k
        for task in tasks:
            for side in sides:
                if side == "rest" and task != "rlhf":
                    continue
                name = f"{task}_{side}_s{seed}"
                folder, result = work / name, work / f"{name}.json"
                if side == "ours":
                    cmd = ours_command(trainer, task, seed, folder, b, args.segment_len)
                else:
                    cmd = theirs_command(args.python, task, side, seed, result, b, args)
                print(f"[{dt.datetime.now(dt.timezone.utc):%H:%M:%S}] {name} ...", flush=True)
                load_start = os.getloadavg()[0]
                proc = run_process(cmd, work / f"{name}.log", args.timeout, args.threads)
                rec = {"task": task, "side": side, "seed": seed, "command": cmd,
                       "load_start": load_start, "load_end": os.getloadavg()[0], **proc}  # fmt: skip
                rec["ok"] = proc["exit_code"] == 0 and not proc["timed_out"]
                if rec["ok"]:
                    rec.update(parse_ours(folder) if side == "ours" else parse_theirs(result))
                    rec["steps_per_second"] = rec["env_steps"] / rec["train_seconds"]
                    if "labels" in rec:
                        rec["label_wait_seconds"] = rec["labels"]["wait_seconds_total"]
                runs.append(rec)
                write_report(out, report_of(runs, sampler, started, versions_of(runs), b, args))
                status = (f"{rec['mean_return']:.1f}" if rec["ok"] else
                          "TIMEOUT" if rec["timed_out"] else f"exit {rec['exit_code']}")  # fmt: skip
                print(f"    {proc['wall_seconds']:.1f} s, eval {status}, "
                      f"{proc['max_rss_mb']:.0f} MiB", flush=True)  # fmt: skip
    sampler.stop.set()
    report = report_of(runs, sampler, started, versions_of(runs), b, args)
    md = write_report(out, report)
    print()
    print(md)
    return 0 if all(r["ok"] for r in runs) else 1


def versions_of(runs: list):
    return next((r["versions"] for r in runs if r["side"] != "ours" and r["ok"]), None)


def write_report(out: Path, report: dict) -> str:
    """results.json and results.md, rewritten after every run (a cut-short run keeps its part)."""
    (out / "results.json").write_text(json.dumps(report, indent=2) + "\n")
    md = markdown(report)
    (out / "results.md").write_text(md)
    return md


def report_of(runs: list, sampler, started, versions, b: dict, args) -> dict:
    samples = list(sampler.samples) or [os.getloadavg()[0]]
    return {
        "started_utc": f"{started:%Y-%m-%d %H:%M:%S} UTC",
        "finished_utc": f"{dt.datetime.now(dt.timezone.utc):%Y-%m-%d %H:%M:%S} UTC",
        "git": git_rev(),
        "trainer_commit": args.trainer_commit or git_rev(),
        "machine": machine(),
        "load": {"mean": statistics.fmean(samples), "max": max(samples),
                 "samples_every_5s": samples},  # fmt: skip
        "peer_versions": versions,
        "settings": {**b, "segment_len": args.segment_len, "threads": args.threads,
                     "repeats": args.repeats, "first_seed": args.seed,
                     "timeout_seconds": args.timeout, "tiny": args.tiny,
                     "rest_gatherer": args.rest_gatherer},  # fmt: skip
        "summary": aggregate(runs),
        "runs": runs,
    }


if __name__ == "__main__":
    sys.exit(main())
