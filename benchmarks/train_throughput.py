"""The residual agents' training throughput: env steps per second end to end, side by side.

``python benchmarks/train_throughput.py [--steps 3000] [--json benchmarks/train_throughput.json]``
trains the shipped feedforward agent (``agents/hyperparams/sac.yml``: score reward, gSDE) for
``--steps`` env steps under each update schedule and vector env below, one after the other on
this machine, and prints each one's env steps per second over the whole run (warm-up included,
its ``learning_starts`` cut to a tenth of the run so that most of it updates) and the ratio to
today's schedule (sac.yml's: one SAC update per two env steps, both envs in this process).

What it does not measure is what a schedule costs in learning: fewer updates per step are
cheaper and may learn less per step; that is a training run's question.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
# (label, --vec-env, train_freq, gradient_steps): with 2 envs, a train_freq of 1 collects 2 steps
SCHEDULES = (
    ("today: 1 update per 2 env steps, envs in-process", "dummy", 1, 1),
    ("1 update per 2 env steps, envs in 2 processes", "subproc", 1, 1),
    ("1 update per env step, envs in 2 processes", "subproc", 1, 2),
    ("1 update per 4 env steps, envs in 2 processes", "subproc", 2, 1),
)


def measure(steps: int) -> list[dict[str, Any]]:
    """Return each schedule's wall seconds and env steps per second for ``steps`` env steps."""
    sys.path.insert(0, str(ROOT / "agents"))
    from train_residual import parse_args, train

    out = []
    for label, vec, freq, grads in SCHEDULES:
        with tempfile.TemporaryDirectory() as folder:
            args = parse_args(
                [
                    "--out", folder, "--timesteps", str(steps), "--eval-freq", str(10 * steps),
                    "--no-progress-bar", "--vec-env", vec,
                    "--set", f"train_freq={freq}", "--set", f"gradient_steps={grads}",
                    "--set", f"learning_starts={max(1, steps // 10)}",
                ]
            )  # fmt: skip
            train(args)
            record = json.loads((Path(folder) / "train.json").read_text())
        seconds = float(record["seconds"])
        out.append({"schedule": label, "vec_env": vec, "train_freq": freq, "gradient_steps": grads,
                    "seconds": seconds, "steps_per_s": steps / seconds})  # fmt: skip
    base = out[0]["steps_per_s"]
    for row in out:
        row["ratio"] = row["steps_per_s"] / base
    return out


def table(rows: list[dict[str, Any]], steps: int) -> str:
    """Return the rows as benchmarks/README.md shows them."""
    lines = [
        f"| schedule ({steps} env steps, sac.yml) | env steps/s | against today |",
        "|---|---:|---:|",
    ]
    lines += [f"| {r['schedule']} | {r['steps_per_s']:.0f} | {r['ratio']:.2f}x |" for r in rows]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=3000)
    p.add_argument("--json", metavar="PATH")
    args = p.parse_args(argv)
    rows = measure(args.steps)
    print(table(rows, args.steps))
    if args.json:
        Path(args.json).write_text(json.dumps({"steps": args.steps, "rows": rows}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
