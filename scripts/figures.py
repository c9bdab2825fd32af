"""Reproduce the README's pendulum figures and results table (thesis 3.5) with ``gps-train``.

Usage::

    python -m gpslab.scripts.figures                 # all experiments -> docs/figures/, docs/results.md
    python -m gpslab.scripts.figures --only track_state_final energy --out /tmp/figs

Each entry below is one ``gps-train`` command (printed in the table, so every number can be
rerun on its own). Runs go two at a time (the reference machine has 2 cores). The phase and
control plots of each run are copied to ``<out>/<tag>_phase.png`` / ``_controls.png`` and the
summaries gathered into ``<out>/../results.md`` (or ``--table``).
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

#: tag -> gps-train overrides
RUNS: dict[str, list[str]] = {
    "track_state": ["experiment=track_state"],
    "track_state_final": ["experiment=track_state_final"],
    "intermediate_N78": ["experiment=track_state_intermediate", "algo.horizon=78"],
    "intermediate_N179": ["experiment=track_state_intermediate", "algo.horizon=179"],
    "intermediate_N179_init-2": ["experiment=track_state_intermediate", "algo.horizon=179",
                                 "init=constant", "init.value=-2.0"],
    "time_varying": ["experiment=track_state_time_varying"],
    "energy": ["experiment=energy"],
    "custom_behavior": ["experiment=custom_behavior"],
    "custom_behavior_N185": ["experiment=custom_behavior", "algo.horizon=185"],
}

COLUMNS = [("horizon", "N"), ("initial_cost", "J init"), ("final_cost", "J final"),
           ("iterations", "iters"), ("final_angle_error", "angle err (rad)"),
           ("final_velocity_error", "speed err (rad/s)"), ("wall_time_s", "learn() s, fresh process")]


def _run(tag: str, overrides: list[str], work: Path) -> dict:
    run_dir = work / tag
    cmd = [sys.executable, "-m", "gpslab.scripts.train", *overrides, f"hydra.run.dir={run_dir}",
           "verbose=0"]
    res = subprocess.run(cmd, capture_output=True, text=True)
    if res.returncode != 0:
        raise RuntimeError(f"{tag}: gps-train failed:\n{res.stderr[-2000:]}")
    summary = json.loads((run_dir / "summary.json").read_text())
    summary["command"] = "gps-train " + " ".join(overrides)
    summary["run_dir"] = str(run_dir)
    return summary


def custom_behavior_sweep(out: Path, work: Path, horizons=range(180, 191)) -> Path:
    """Thesis figure 3.18(b): the custom-behaviour solutions for N = 180..190 in one phase plot.

    Runs ``gps-train -m experiment=custom_behavior algo.horizon=180,...,190`` (joblib launcher)
    and overlays the optimised trajectories read back from the saved policies.
    """
    import gymnasium
    import matplotlib.pyplot as plt

    import gpslab  # noqa: F401
    from gpslab.algos import ILQR
    from gpslab.plots import break_at_wrap

    sweep = work / "custom_behavior_sweep"
    hs = ",".join(str(h) for h in horizons)
    cmd = [sys.executable, "-m", "gpslab.scripts.train", "-m", "experiment=custom_behavior",
           f"algo.horizon={hs}", f"hydra.sweep.dir={sweep}", "verbose=0", "output.plots=false"]
    res = subprocess.run(cmd, capture_output=True, text=True)
    if res.returncode != 0:
        raise RuntimeError(f"custom-behaviour sweep failed:\n{res.stderr[-2000:]}")
    band, speed = gymnasium.make("gpslab/Pendulum-custom-behavior-v0").unwrapped.behavior_region()
    fig, ax = plt.subplots(figsize=(6.0, 4.5), layout="constrained")
    ax.plot([-band, band, band, -band, -band], [speed, speed, -speed, -speed, speed], "-",
            color="tab:green", lw=1.0, label="target behaviour")
    cmap = plt.get_cmap("viridis")
    for i, policy in enumerate(sorted(sweep.glob("*/policy.safetensors"),
                                      key=lambda p: int(p.parent.name))):
        model = ILQR.load(policy, env=gymnasium.make("gpslab/Pendulum-custom-behavior-v0"))
        n = model.u_bar.shape[0]
        ax.plot(*break_at_wrap(model.x_bar[:, 0], model.x_bar[:, 1]), "-", lw=1.0,
                color=cmap(i / max(1, len(horizons) - 1)), label=f"N = {n}" if i in (0, 10) else None)
    ax.plot(np.pi / 2, 0.0, "+", color="k", ms=14, mew=2, label="start")
    ax.set_xlim(-np.pi, np.pi)
    ax.set_xlabel(r"$\theta$ (rad, 0 = hanging)")
    ax.set_ylabel(r"$\dot\theta$ (rad/s)")
    ax.set_title(f"custom behaviour, N = {min(horizons)}..{max(horizons)}")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    path = out / "custom_behavior_sweep_phase.png"
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return "" if v is None else str(v)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("docs/figures"))
    parser.add_argument("--table", type=Path, default=None, help="default: <out>/../results.md")
    parser.add_argument("--only", nargs="*", default=None, choices=sorted(RUNS))
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--no-sweep", action="store_true",
                        help="skip the custom-behaviour horizon sweep figure (N = 180..190)")
    args = parser.parse_args(argv)
    tags = args.only or list(RUNS)
    args.out.mkdir(parents=True, exist_ok=True)
    table = args.table or args.out.parent / "results.md"
    with tempfile.TemporaryDirectory() as tmp, ThreadPoolExecutor(args.jobs) as pool:
        work = Path(tmp)
        summaries = dict(zip(tags, pool.map(lambda t: _run(t, RUNS[t], work), tags)))
        for tag, s in summaries.items():
            for kind in ("phase", "controls", "passive_phase"):
                src = Path(s["run_dir"]) / f"{kind}.png"
                if src.exists():
                    shutil.copy(src, args.out / f"{tag}_{kind}.png")
        if not args.no_sweep and args.only is None:
            print(f"sweep figure: {custom_behavior_sweep(args.out, work)}")
    lines = ["| run | " + " | ".join(h for _, h in COLUMNS) + " | command |",
             "|---" * (len(COLUMNS) + 2) + "|"]
    for tag, s in summaries.items():
        extra = ""
        if "in_band_fraction" in s:
            extra = f" (in band {s['in_band_fraction']:.2f}, speed err {s['speed_error']:.3f})"
        if "reaches_upright_within_period" in s:
            extra = (f" (energy err {s['final_energy_error']:.3g} J; passive: upright within "
                     f"{s['passive_min_angle_error']:.3g} rad after {s['passive_time_to_min_s']:.2f} s,"
                     f" period {s['orbit_period_s']:.2f} s)")
        cells = [_fmt(s.get(k)) for k, _ in COLUMNS]
        lines.append(f"| {tag}{extra} | " + " | ".join(cells) + f" | `{s['command']}` |")
    table.write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
