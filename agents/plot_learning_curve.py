"""Plot the learning curves of a configuration's training seeds on one PNG.

``python agents/plot_learning_curve.py OUT.png NAME=RUN[,RUN...] [NAME=...]``, one panel a
configuration (their rewards differ, so their returns do not share an axis). Each run's
validation return (SB3's ``evaluations.npz``: the same tuning episodes at every evaluation) is a
thin line; each configuration's mean over its seeds a thick one; a dashed line at the level of
the configuration's base (a zero correction on the same episodes).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np


def main(argv: list[str] | None = None) -> None:
    """Write the plot."""
    from zoe_env._plotting import pyplot, save

    args = sys.argv[1:] if argv is None else argv
    if len(args) < 2:
        raise SystemExit(__doc__)
    out, groups = args[0], args[1:]
    plt = pyplot()
    fig, axes = plt.subplots(1, len(groups), figsize=(6 * len(groups), 3.5), squeeze=False)
    for k, (group, ax) in enumerate(zip(groups, axes[0], strict=True)):
        name, _, runs = group.partition("=")
        curves = []
        for run in runs.split(","):
            data = np.load(Path(run) / "evaluations.npz")
            steps, ret = data["timesteps"], data["results"].mean(axis=1)
            ax.plot(steps, ret, color=f"C{k}", alpha=0.35, lw=1)
            curves.append((steps, ret))
        n = min(len(s) for s, _ in curves)
        mean = np.mean([r[:n] for _, r in curves], axis=0)
        ax.plot(curves[0][0][:n], mean, color=f"C{k}", lw=2.5, label=f"{name} ({len(curves)} seeds)")
        import json
        import runpy

        record = json.loads((Path(runs.split(",")[0]) / "train.json").read_text())
        trainer = runpy.run_path(str(Path(__file__).with_name("train_residual.py")))
        level = trainer["base_return"](record["conf"], record["env"])
        ax.axhline(level, color=f"C{k}", ls="--", lw=1.2, label=f"its base, zero correction ({level:.0f})")
        ax.set_title(f"{name}: {record['residual']['base']} + residual")
        ax.set_xlabel("environment steps")
        ax.set_ylabel("validation return (8 tuning episodes)")
        ax.grid(alpha=0.3)
        ax.legend()
    fig.tight_layout()
    save(fig, out, dpi=100)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
