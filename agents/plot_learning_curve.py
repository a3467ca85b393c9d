"""Plot a training run's learning curve: validation return and, if scored, validation heading error.

The return comes from SB3's EvalCallback log (``<run>/eval/evaluations.npz``); the final heading
error per checkpoint from ``agents/select_checkpoint.py`` (``<run>/selection.csv``), both on
tuning seeds. Run: ``python agents/plot_learning_curve.py RUN_DIR OUT.png``.
"""

from __future__ import annotations

import csv
import sys
from pathlib import Path

import numpy as np


def main(run: str, out: str) -> None:
    """Write the learning curve of ``run`` to ``out``."""
    from zoe_env._plotting import pyplot, save

    plt = pyplot()
    data = np.load(f"{run}/eval/evaluations.npz")
    steps, results = data["timesteps"], data["results"]
    mean, std = results.mean(axis=1), results.std(axis=1)
    selection = Path(run) / "selection.csv"
    rows = []
    if selection.is_file():
        with selection.open() as fh:
            rows = [r for r in csv.DictReader(fh) if r["steps"]]
    fig, axes = plt.subplots(1, 2 if rows else 1, figsize=(11 if rows else 6, 3.5), squeeze=False)
    ax = axes[0, 0]
    ax.plot(steps, mean, marker="o")
    ax.fill_between(steps, mean - std, mean + std, alpha=0.2)
    ax.set_xlabel("environment steps")
    ax.set_ylabel("validation return (tuning seeds)")
    ax.set_title(Path(run).name)
    ax.grid(alpha=0.3)
    if rows:
        ax = axes[0, 1]
        x = [int(r["steps"]) for r in rows]
        scenarios = [k for k in rows[0] if k not in ("candidate", "steps", "score_deg")]
        for name in scenarios:
            ax.plot(x, [float(r[name]) for r in rows], marker="o", label=name)
        ax.plot(x, [float(r["score_deg"]) for r in rows], marker="s", color="k", label="mean")
        ax.set_xlabel("environment steps (checkpoints)")
        ax.set_ylabel("mean |final heading error| (deg)")
        ax.set_title("checkpoints on tuning seeds")
        ax.grid(alpha=0.3)
        ax.legend()
    save(fig, out, dpi=110)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
