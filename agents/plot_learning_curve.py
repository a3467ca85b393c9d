"""Plot a training run's learning curve from SB3's EvalCallback log (``<run>/eval/evaluations.npz``).

Run: ``python agents/plot_learning_curve.py RUN_DIR OUT.png``.
"""

from __future__ import annotations

import sys

import numpy as np


def main(run: str, out: str) -> None:
    from zoe_env._plotting import pyplot, save

    plt = pyplot()

    data = np.load(f"{run}/eval/evaluations.npz")
    steps, results = data["timesteps"], data["results"]
    mean, std = results.mean(axis=1), results.std(axis=1)
    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.plot(steps, mean, marker="o")
    ax.fill_between(steps, mean - std, mean + std, alpha=0.2)
    ax.set_xlabel("environment steps")
    ax.set_ylabel("validation return (tuning seeds)")
    ax.set_title(run.rstrip("/").split("/")[-1])
    ax.grid(alpha=0.3)
    save(fig, out, dpi=110)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
