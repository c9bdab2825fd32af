"""GPS vs direct policy search (thesis 4.3): iLQR per condition, MDGPS, PPO and SAC on the same
tasks, the same reset distributions and the same measures, in transitions and wall time.

Usage::

    python -m gpslab.scripts.compare                        # all tasks, seeds 0 1 2
    python -m gpslab.scripts.compare --tasks pendulum --seeds 0 1 2 --jobs 2
    python -m gpslab.scripts.compare --quick --work /tmp/cmp --table /tmp/cmp/results.md

MDGPS and PPO run through ``gps-train -m ... seed=0,1,2`` (a Hydra multirun: the joblib
launcher runs the seeds in parallel, ``--jobs`` at a time); each run writes ``summary.json``
and ``learning_curve.csv`` (the measure against transitions, with wall time). iLQR per
condition runs here, one solve per held-out start (no global policy: the lower bound on samples
and the upper bound on quality; deterministic, so one run stands for every seed). The results
go into one marked section of ``docs/results.md`` (one table per task: median and range over
seeds of the transitions to reach the bar, the final measure and the wall time; the exact
command of every row) and one figure per task (``docs/figures/compare/<task>.png``: the
measure against transitions, log x-axis). Beside them, :mod:`gpslab.reports.stats` (rliable):
per method the interquartile mean of the final scores with 95 % stratified-bootstrap intervals
(SUPERball scores each belt face: 3 seeds give 18 scores), the env steps to each threshold with
bootstrap intervals, the curves as IQM with shaded bands (``<task>_iqm.png``) and performance
profiles (``<task>_profile.png``). ``--quick`` runs tiny settings (a smoke test of the whole
pipeline; its numbers mean nothing); ``--collect`` runs nothing and tabulates the runs already
in ``--work`` (a long run continued with ``gps-train resume=<run dir>`` is collected the same).

Methods: ``mdgps``, ``ppo``, ``sac`` (from scratch) and the same-knowledge variants: on SUPERball
``*_gait`` (the gait-residual env, ``gpslab/SUPERball-gait-residual-v0``: a zero action is the
scripted gait MDGPS starts from) and ``*_bc`` (a behaviour-cloning warm start from 12 gait
episodes, counted); on the pendulum ``*_time`` (the time feature ``t / T`` in the observation).

Tasks
-----
``pendulum``     the MDGPS model-free swing-up (``experiment=pendulum_mdgps_modelfree``): 9
                 conditions, success on 20 held-out starts (0.1 rad, 0.5 rad/s), bar 90 %.
``superball``    ``experiment=superball``: mean speed along the heading from the 6 belt faces
                 (the learning curve: 20 s each; the final figure: 60 s each), flops.
``pendulum_v1``  Gymnasium's own ``Pendulum-v1`` through its adapter
                 (``experiment=pendulum_v1``): mean return of 20 held-out episodes.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["TASKS", "Task", "collect", "main", "markdown", "run_sweep"]

BEGIN, END = "<!-- compare:begin -->", "<!-- compare:end -->"


@dataclass(frozen=True)
class Task:
    """One task of the comparison: its experiment, the curve's measure (``metric``, higher is
    better), the final measure in ``summary.json`` (``final``), the bar (None: none), and the
    ``gps-train`` overrides of each method (full and ``--quick`` settings)."""

    experiment: str
    metric: str
    final: str
    label: str
    bar: float | None
    methods: dict[str, list[str]]
    quick: dict[str, list[str]] = field(default_factory=dict)
    bar_label: str = "bar"
    #: (value, label) thresholds whose env steps are reported (the bar among them)
    thresholds: tuple[tuple[float, str], ...] = ()
    #: summary keys scored per run (SUPERball: each belt face); empty: ``final`` alone
    score_keys: tuple[str, ...] = ()


#: the SUPERball settings of the SB3 baselines (20-s episodes from the belt faces; SAC's
#: networks 64 wide, see below) and the gait-residual env of the same-knowledge rows
SB3 = {"ppo": ["algo=ppo", "algo.horizon=200", "algo.eval_freq=30720", "algo.n_steps=512"],
       "sac": ["algo=sac", "algo.horizon=200", "algo.eval_freq=30000", "algo.net_arch=[64,64]"]}
GAIT = ["env.id=gpslab/SUPERball-gait-residual-v0"]

TASKS: dict[str, Task] = {
    "pendulum": Task(
        "pendulum_mdgps_modelfree", "success_rate", "held_out_success",
        "held-out success (20 starts)", 0.9,
        {"mdgps": [], "ppo": ["algo=ppo", "algo.total_timesteps=1000000", "algo.eval_freq=20480"],
         "ppo_time": ["algo=ppo", "algo.total_timesteps=1000000", "algo.eval_freq=20480",
                      "+env.kwargs.time_feature=true"],
         "sac": ["algo=sac", "algo.total_timesteps=1000000", "algo.eval_freq=20000"],
         "sac_time": ["algo=sac", "algo.total_timesteps=1000000", "algo.eval_freq=20000",
                      "+env.kwargs.time_feature=true"]},
        {"mdgps": ["algo.iterations=2", "algo.samples_per_condition=2"],
         "ppo": ["algo=ppo", "algo.total_timesteps=4096", "algo.eval_freq=2048",
                 "algo.n_envs=2", "algo.n_steps=1024"],
         "sac": ["algo=sac", "algo.total_timesteps=300", "algo.eval_freq=200",
                 "algo.net_arch=[16,16]", "algo.batch_size=32"]},
        "the bar (90 % of the held-out starts)", thresholds=((0.9, "90 % held-out"),)),
    "superball": Task(
        # the bar: the scripted gait's speed (0.293 m/s, measured by every MDGPS run's report)
        "superball", "eval_speed", "belt_speed_mean", "speed along heading (m/s)", 0.293,
        {"mdgps": ["rolling.video_seconds=0"],
         # PPO's budget: about the wall time of an MDGPS run (10-11 min on the busy reference
         # machine); 20-s episodes from the belt faces (PPO sees rolling states in them)
         "ppo": ["algo=ppo", "algo.horizon=200", "algo.total_timesteps=122880",
                 "algo.eval_freq=12288", "algo.n_steps=512", "rolling.video_seconds=0"],
         # the anchor budget of every variant: 300k env steps (a SAC gradient step of SB3's
         # 256-wide networks costs ~60 ms on the 2-core reference machine: 64-wide here)
         **{f"{m}{v}": [*SB3[m], *over, "algo.total_timesteps=300000",
                        "rolling.video_seconds=0"]
            for m in ("ppo", "sac") for v, over in (("_300k", []), ("_gait", GAIT),
                                                     ("_bc", ["algo.bc_episodes=12"]))},
         # stable-baselines3's own PPO defaults (one env, 2048-step rollouts, minibatch 64,
         # lr 3e-4, no gSDE, no reward normalisation): the check that gpslab's PPO settings
         # are no weaker than a plain SB3 setup at the anchor budget
         "ppo_plain": ["algo=ppo", "algo.horizon=200", "algo.eval_freq=30720", "algo.n_envs=1",
                       "algo.n_steps=2048", "algo.batch_size=64", "algo.learning_rate=0.0003",
                       "algo.use_sde=false", "algo.normalize_reward=false",
                       "algo.total_timesteps=300000", "rolling.video_seconds=0"],
         # the long runs from scratch: the curve's shape past the anchor budget
         "ppo_long": ["algo=ppo", "algo.horizon=200", "algo.eval_freq=49152", "algo.n_steps=512",
                      "algo.total_timesteps=1500000", "rolling.video_seconds=0"],
         "sac_long": [*SB3["sac"], "algo.total_timesteps=1500000", "rolling.video_seconds=0"]},
        {"mdgps": ["algo.iterations=1", "algo.samples_per_condition=2", "algo.horizon=10",
                   "algo.policy_iterations=50", "rolling.seconds=2", "rolling.curve_seconds=1",
                   "rolling.noisy_resets=0", "rolling.video_seconds=0", "rolling.baseline=false"],
         "ppo": ["algo=ppo", "algo.horizon=20", "algo.total_timesteps=2048", "algo.n_envs=2",
                 "algo.n_steps=512", "algo.eval_freq=1024", "rolling.seconds=2",
                 "rolling.curve_seconds=1", "rolling.noisy_resets=0", "rolling.video_seconds=0"],
         "sac_gait": ["algo=sac", "algo.horizon=20", "algo.total_timesteps=200",
                      "algo.eval_freq=100", "algo.net_arch=[16,16]", "algo.batch_size=32",
                      *GAIT, "rolling.seconds=2", "rolling.curve_seconds=1",
                      "rolling.noisy_resets=0", "rolling.video_seconds=0"]},
        "the scripted gait (0.293 m/s)",
        thresholds=((0.293, "the gait (0.293 m/s)"), (0.38, "0.38 m/s")),
        score_keys=tuple(f"speed_face{f}" for f in (0, 1, 2, 5, 6, 7))),
    "pendulum_v1": Task(
        "pendulum_v1", "return_mean", "held_out_return_mean", "mean return (20 held-out episodes)",
        None,
        {"mdgps": [], "ppo": ["algo=ppo", "algo.total_timesteps=100000", "algo.eval_freq=10240"],
         # rl-zoo's tuned SAC: -157 after 20k env steps (its Pendulum-v1 settings: lr 1e-3)
         "sac": ["algo=sac", "algo.total_timesteps=20000", "algo.eval_freq=2000"]},
        {"mdgps": ["algo.iterations=2", "algo.samples_per_condition=2"],
         "ppo": ["algo=ppo", "algo.total_timesteps=4096", "algo.eval_freq=2048",
                 "algo.n_envs=2", "algo.n_steps=1024"]},
        thresholds=((-200.0, "-200"), (-150.0, "-150"))),
}


def run_sweep(task: Task, method: str, seeds: list[int], work: Path, jobs: int,
              quick: bool, run: bool = True) -> tuple[Path, str]:
    """``gps-train -m`` of one method on one task over ``seeds`` (``run=False``: only the
    folder and the command, to collect a sweep that already ran); returns the sweep folder and
    the command (as a user would type it)."""
    over = (task.quick if quick else task.methods)[method]
    sweep = work / task.experiment / method
    args = [f"experiment={task.experiment}", *over, "seed=" + ",".join(str(s) for s in seeds)]
    cmd = [sys.executable, "-m", "gpslab.scripts.train", "-m", *args, "verbose=0",
           "progress_bar=false", f"hydra.sweep.dir={sweep}", f"hydra.launcher.n_jobs={jobs}"]
    if quick:
        cmd.append("output.video=false")
    if not run:
        return sweep, "gps-train -m " + " ".join(args)
    res = subprocess.run(cmd, capture_output=True, text=True)
    if res.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed:\n{res.stderr[-3000:]}")
    return sweep, "gps-train -m " + " ".join(args)


def _read_curve(path: Path) -> list[dict[str, float]]:
    if not path.is_file():
        return []
    with path.open() as fh:
        return [{k: float(v) for k, v in r.items() if v not in ("", None)}
                for r in csv.DictReader(fh)]


def collect(task: Task, sweep: Path) -> list[dict[str, Any]]:
    """One record per seed of a sweep: its summary, learning curve, transitions to the bar."""
    runs = []
    for summary in sorted(sweep.glob("*/summary.json")):
        s = json.loads(summary.read_text())
        curve = _read_curve(summary.parent / "learning_curve.csv")
        hit = None
        if task.bar is not None:
            hit = next((r["transitions"] for r in curve if r.get(task.metric, -np.inf)
                        >= task.bar), None)
        runs.append({"seed": s.get("seed"), "final": s.get(task.final),
                     "best": s.get(f"best_{task.final}"),
                     "transitions": s.get("transitions", s.get("env_steps")),
                     "sampled": s.get("sampled_transitions"), "to_bar": hit,
                     "rollouts": s.get("rollout_transitions"),
                     "planning": s.get("planning_transitions"),
                     "wall_s": s.get("train_wall_s", s.get("wall_time_s")), "curve": curve,
                     "flops": s.get("belt_flops_min"),
                     "scores": [s.get(k) for k in (task.score_keys or (task.final,))]})
    return runs


def unfinished(sweep: Path) -> list[dict[str, Any]]:
    """The runs of a sweep still training (a ``checkpoint.zip``, no ``summary.json`` yet: an
    SB3 baseline between checkpoints, or stopped to be continued with ``resume=``): seed, env
    steps so far and the learning curve the checkpoint holds (its JSON member only)."""
    import zipfile

    out = []
    for ckpt in sorted(sweep.glob("*/checkpoint.zip")):
        if (ckpt.parent / "summary.json").is_file():
            continue
        try:
            with zipfile.ZipFile(ckpt) as zf:
                meta = json.loads(zf.read("gpslab.json"))
        except (OSError, KeyError, ValueError, zipfile.BadZipFile):
            continue  # being written (the atomic rename has not happened) or not gpslab's
        curve = (meta.get("results") or {}).get("learning_curve") or []
        out.append({"seed": meta.get("seed"), "transitions": meta.get("num_timesteps"),
                    "curve": [{k: float(v) for k, v in r.items() if isinstance(v, (int, float))}
                              for r in curve]})
    return out


def _compose(task: Task, *overrides: str):
    """The composed ``gps-train`` config of ``task``'s experiment (Hydra's compose API)."""
    from hydra import compose, initialize_config_module

    with initialize_config_module("gpslab.configs", version_base="1.3"):
        return compose("train", overrides=[f"experiment={task.experiment}", *overrides])


def ilqr_pendulum(task: Task, quick: bool) -> dict[str, Any]:
    """iLQR (finite-difference derivatives, every transition counted) from each held-out start
    of the pendulum task, on the experiment's own env, executed through its feedback policy
    with the env's ``step``: success (as the GPS policies are scored) and transitions."""
    from omegaconf import OmegaConf

    from gpslab.algos import ILQR
    from gpslab.algos.config import make_env
    from gpslab.reports.episodes import Evaluation, held_out_starts, run_episode

    cfg = _compose(task, "algo=ilqr", "algo.horizon=180")
    ev = Evaluation.from_dict(OmegaConf.to_container(cfg.evaluation, resolve=True))
    starts = held_out_starts(ev)[: 2 if quick else None]
    ok, trans, t0 = [], [], time.perf_counter()
    for x0 in starts:
        env = make_env(cfg, start=[float(v) for v in x0])
        model = ILQR(env, horizon=180, derivatives="fd", max_iter=5 if quick else 100).learn()
        ep = run_episode(env, model, options={"state": x0})
        d = np.abs(env.unwrapped.state_difference(ep.x[-1], env.unwrapped.goal))
        ok.append(bool(d[0] < ev.angle_tol and d[1] < ev.speed_tol))
        trans.append(int(model.num_timesteps))
    return {"final": float(np.mean(ok)), "transitions": int(np.median(trans)),
            "transitions_total": int(np.sum(trans)), "wall_s": time.perf_counter() - t0,
            "starts": len(starts),
            "label": "iLQR per condition (FD derivatives, zero initial controls)",
            "command": "python -m gpslab.scripts.compare --tasks pendulum --methods ilqr"}


def ilqr_pendulum_v1(task: Task, quick: bool) -> dict[str, Any]:
    """Receding-horizon iLQR (MPC, :mod:`gpslab.scripts.mpc_returns`'s settings) from each
    held-out episode's reset of ``Pendulum-v1``: full-horizon iLQR from zero controls sticks in
    local optima there (docs/own_env.md), so the per-condition optimiser is MPC."""
    from omegaconf import OmegaConf

    from gpslab.adapters import make_adapter
    from gpslab.algos import MPC
    from gpslab.reports.returns import ReturnEvaluation
    from gpslab.scripts.mpc_returns import CONFIGS

    cfg = _compose(task)
    ev = ReturnEvaluation.from_dict(OmegaConf.to_container(cfg.returns, resolve=True))
    sim = make_adapter("Pendulum-v1")
    model = MPC(sim, **CONFIGS["Pendulum-v1"])
    from gpslab.reports.episodes import run_episode

    t0, rets = time.perf_counter(), []
    for i in range(2 if quick else ev.episodes):
        rets.append(run_episode(sim.env, model, seed=ev.seed + i,
                                max_steps=10 if quick else None).ret)
    n = 2 if quick else ev.episodes
    return {"final": float(np.mean(rets)), "transitions": int(model.num_timesteps) // n,
            "transitions_total": int(model.num_timesteps), "wall_s": time.perf_counter() - t0,
            "starts": n, "label": "receding-horizon iLQR (MPC) per episode",
            "command": "python -m gpslab.scripts.compare --tasks pendulum_v1 --methods ilqr"}


ILQR = {"pendulum": ilqr_pendulum, "pendulum_v1": ilqr_pendulum_v1}


def _stat(values: list[Any], fmt: str) -> str:
    v = [x for x in values if x is not None]
    if not v:
        return "not reached"
    med = float(np.median(v))
    if len(v) == 1 or min(v) == max(v):
        return format(med, fmt) + (f", {len(v)} of {len(values)} seeds" if len(v) < len(values)
                                   else "")
    out = f"{format(med, fmt)} ({format(min(v), fmt)} - {format(max(v), fmt)})"
    return out + (f", {len(v)} of {len(values)} seeds" if len(v) < len(values) else "")


def markdown(name: str, task: Task, results: dict[str, Any], figure: str | None) -> str:
    """One task's table (and figure link) as Markdown. "kept best network": the network a run
    kept by its training-condition score (MDGPS on the pendulum; both on SUPERball)."""
    lines = [f"### {name}: {task.label}", "",
             "| method | seeds | transitions to the bar | final | kept best network | "
             "transitions (total) | wall (s) | command |", "|---|---|---|---|---|---|---|---|"]
    for method, res in results.items():
        if "starts" in res:  # a deterministic solver: one solve per start, no seeds
            lines.append(f"| {res.get('label', 'iLQR per condition')} | deterministic, one solve "
                         f"per start ({res['starts']}) | - | {res['final']:.3g} | - | "
                         f"{res['transitions_total']:,} ({res['transitions']:,} per start) | "
                         f"{res['wall_s']:.0f} | `{res['command']}` |")
            continue
        runs, cmd = res["runs"], res["command"]
        if not runs:  # a sweep not run (yet) in this work folder
            continue
        # MDGPS: every transition of the counted simulator, and beside it the rollouts of the
        # system and the planners' queries (runs that tell them apart), else the samples
        smp = [r.get("sampled") for r in runs]
        rollouts, planning = [r.get("rollouts") for r in runs], [r.get("planning") for r in runs]
        if all(p is not None for p in planning) and any(planning):
            sampled = f"; rollouts {_stat(rollouts, ',.0f')}, planning {_stat(planning, ',.0f')}"
        else:
            sampled = ("" if all(a is None or a == b for a, b in
                                     zip(smp, [r["transitions"] for r in runs]))
                       else f"; rollouts only {_stat(smp, ',.0f')}")
        to_bar = "-" if task.bar is None else _stat([r["to_bar"] for r in runs], ",.0f")
        bests = [r.get("best") for r in runs]
        best = _stat(bests, ".3g") if any(b is not None for b in bests) else "-"
        lines.append(f"| {method.upper()} | "
                     f"{len(runs)} | {to_bar} | "
                     f"{_stat([r['final'] for r in runs], '.3g')} | "
                     f"{best} | "
                     f"{_stat([r['transitions'] for r in runs], ',.0f')}{sampled} | "
                     f"{_stat([r['wall_s'] for r in runs], '.0f')} | `{cmd}` |")
    if figure:
        lines += ["", f"![{name}]({figure})"]
    return "\n".join(lines)


def plot(name: str, task: Task, results: dict[str, Any], path: Path) -> Path:
    """The measure against transitions (log x), every seed of every method."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.2))
    colors = {m: f"C{i}" for i, m in enumerate(["mdgps", "ppo", "ilqr", *sorted(
        set(results) - {"mdgps", "ppo", "ilqr"})])}
    for method, res in results.items():
        if "starts" in res:  # a deterministic solver: one point
            ax.plot([res["transitions"]], [res["final"]], "*", ms=14, color=colors[method],
                    label="iLQR per condition (per start)")
            continue
        for i, r in enumerate(res["runs"]):
            # the untrained point (0 transitions) has no place on a log axis
            c = [row for row in r["curve"] if task.metric in row and row["transitions"] > 0]
            if c:
                ax.plot([row["transitions"] for row in c], [row[task.metric] for row in c],
                        "o-", ms=3, lw=1.2, color=colors[method], alpha=0.8,
                        label=method.upper() if i == 0 else None)
    if task.bar is not None:
        ax.axhline(task.bar, color="k", ls=":", lw=1, label=task.bar_label)
    ax.set_xscale("log")
    ax.set_xlabel("simulator transitions (log scale)")
    ax.set_ylabel(task.label)
    ax.set_title(f"{name}: GPS vs direct policy search, every seed")
    ax.grid(alpha=0.3)
    ax.legend(loc="best")
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_section(table: Path, body: str) -> Path:
    """Replace (or append) the marked comparison section of ``table``, keeping the rest."""
    text = table.read_text() if table.is_file() else "# Results\n"
    block = f"{BEGIN}\n{body}\n{END}"
    if BEGIN in text and END in text:
        head, rest = text.split(BEGIN, 1)
        text = head + block + rest.split(END, 1)[1]
    else:
        text = text.rstrip("\n") + "\n\n" + block + "\n"
    table.parent.mkdir(parents=True, exist_ok=True)
    table.write_text(text)
    return table


#: methods computed here per start (deterministic solvers), by task, rather than swept
DIRECT = {"ilqr": ILQR}

def main(argv: list[str] | None = None) -> int:
    from gpslab.reports import stats

    root = Path(__file__).resolve().parents[1]
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--tasks", nargs="+", choices=sorted(TASKS), default=list(TASKS))
    names = sorted({"ilqr", *(m for t in TASKS.values() for m in (*t.methods, *t.quick))})
    p.add_argument("--methods", nargs="+", choices=names, default=None,
                   help="default: every method of each task")
    p.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    p.add_argument("--jobs", type=int, default=2, help="parallel seeds (joblib launcher)")
    p.add_argument("--quick", action="store_true", help="tiny settings (a smoke test)")
    p.add_argument("--collect", action="store_true",
                   help="run nothing: tabulate the sweeps already in --work (iLQR reruns)")
    p.add_argument("--work", type=Path, default=Path("multirun/compare"))
    p.add_argument("--table", type=Path, default=root / "docs" / "results.md")
    p.add_argument("--figures", type=Path, default=None,
                   help="default: <table folder>/figures/compare")
    args = p.parse_args(argv)
    figures = args.figures or args.table.parent / "figures" / "compare"
    args.work.mkdir(parents=True, exist_ok=True)
    for name in args.tasks:
        task = TASKS[name]
        results: dict[str, Any] = {}
        own = task.quick if args.quick else task.methods
        for method in args.methods or ["ilqr", *own]:
            direct = DIRECT.get(method)  # computed here per start, not a gps-train sweep
            if direct is not None:
                if name in direct:
                    results[method] = direct[name](task, args.quick)
                continue
            if method not in own:  # not a method of this task
                continue
            sweep, cmd = run_sweep(task, method, args.seeds, args.work, args.jobs, args.quick,
                                   run=not args.collect)
            results[method] = {"runs": collect(task, sweep), "command": cmd,
                               "unfinished": unfinished(sweep)}
        path = args.work / f"{name}.json"  # merged with what an earlier call measured
        old = json.loads(path.read_text()) if path.is_file() else {}
        path.write_text(json.dumps({**old, **results}, indent=1, default=str))
        print(markdown(name, task, results, None), flush=True)
    # the section holds every task measured in this work folder (a call may run one task)
    sections = [
        "## GPS vs direct policy search (thesis 4.3)", "",
        "Regenerate: `python -m gpslab.scripts.compare" + (" --quick" if args.quick else "")
        + "` (every task; `--tasks` picks some). Transitions: every simulator transition a "
        "method used (MDGPS: the counted simulator, initial rollouts included; PPO: SB3's env "
        "steps; iLQR: line searches and finite differences). Final: the policy alone after "
        "training. Median (range) over seeds.", ""]
    for name, task in TASKS.items():
        path = args.work / f"{name}.json"
        if not path.is_file():
            continue
        results = json.loads(path.read_text())
        fig = plot(name, task, results, figures / f"{name}.png")
        rel = os.path.relpath(fig, args.table.parent)  # the table's links work where it lies
        sections += [markdown(name, task, results, rel), ""]
        sections += [stats.markdown(name, task, results, figures, args.table.parent), ""]
    write_section(args.table, "\n".join(sections).rstrip("\n"))
    print(f"wrote {args.table} and {figures}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
