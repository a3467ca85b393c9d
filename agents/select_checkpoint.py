"""Pick a training run's checkpoint by mean |final heading error| on validation seeds.

SB3's EvalCallback keeps the model of the highest validation *return*, which mixes progress,
heading and cross-track terms; the leaderboard scores the final heading alone. This script
scores every checkpoint of a run (and its ``best/`` model) with the leaderboard's own runner
on the suite's scenarios, but on seeds of the **tuning** range (100,000+), never on the
evaluation seeds, and copies the winner with its normalisation statistics to ``--out``.

    python agents/select_checkpoint.py agents/runs/sac_ZoeRough-v0_s0 --out agents/residual_sac
"""

from __future__ import annotations

import argparse
import csv
import re
import shutil
import sys
import tempfile
from pathlib import Path

# train_residual.py beside this script, also when it is loaded by path (the tests)
sys.path.insert(0, str(Path(__file__).resolve().parent))
from train_residual import checkpoint_companion, numbered_checkpoints

# the suite's randomised scenario and its nominal rough scenario (the paper's), on tuning seeds
DEFAULT_SCENARIOS = ("rough_randomised", "rough")


def candidates(run: Path) -> dict[str, tuple[Path, Path | None]]:
    """Return {label: (model.zip, vecnormalize.pkl or None)} of a run's checkpoints and best model."""
    from zoe_env.leaderboard.submission import NORMALIZATION_FILE

    out: dict[str, tuple[Path, Path | None]] = {}
    for steps, zip_path in numbered_checkpoints(run / "checkpoints"):
        stats = checkpoint_companion(zip_path, "vecnormalize")
        out[f"{steps:>7d} steps"] = (zip_path, stats if stats.is_file() else None)
    best = run / "best" / "best_model.zip"
    if best.is_file():
        stats = best.with_name(NORMALIZATION_FILE)
        out["best (EvalCallback)"] = (best, stats if stats.is_file() else None)
    final = run / "model.zip"
    if final.is_file():
        stats = final.with_name(NORMALIZATION_FILE)
        out["final"] = (final, stats if stats.is_file() else None)
    return out


def main(argv: list[str] | None = None) -> int:
    """Score the checkpoints, print a table and copy the winner."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("run", type=Path, help="a training run folder (agents/runs/<name>)")
    p.add_argument("--algo", default="SAC")
    p.add_argument("--scale", type=float, default=0.1, help="the run's residual_scale")
    p.add_argument("--mode", default="add", help="the run's residual_mode (add, mul or turn)")
    p.add_argument("--deadband", type=float, default=0.0, help="the run's residual_deadband")
    p.add_argument("--gate", type=float, default=0.0, help="the run's residual_gate (rad/s)")
    p.add_argument(
        "--gate-release", type=float, default=None, help="the run's residual_gate_release (default: --gate)"
    )
    p.add_argument("--scenarios", nargs="+", default=list(DEFAULT_SCENARIOS))
    p.add_argument("--seeds", default="100000-100019", help="tuning-range seeds, A-B")
    p.add_argument(
        "--last", type=int, default=None, help="score only the last N checkpoints (and best, final)"
    )
    p.add_argument("--workers", type=int, default=None)
    p.add_argument("--out", type=Path, default=None, help="copy the winner here (model.zip + statistics)")
    args = p.parse_args(argv)

    from zoe_env.leaderboard.report import build_report
    from zoe_env.leaderboard.runner import evaluate
    from zoe_env.leaderboard.store import Store
    from zoe_env.leaderboard.submission import NORMALIZATION_FILE, parse_submission
    from zoe_env.leaderboard.suite import load_suite, seed_purpose

    lo, _, hi = args.seeds.partition("-")
    seeds = list(range(int(lo), int(hi or lo) + 1))
    if any(seed_purpose(s) != "tuning" for s in seeds):
        raise SystemExit("select_checkpoint: --seeds must lie in the tuning range (100000-199999)")
    suite = load_suite()
    found = candidates(args.run)
    if args.last is not None:
        steps = [k for k in found if k.endswith(" steps")]
        found = {k: v for k, v in found.items() if k not in steps[: -args.last]}
    if not found:
        raise SystemExit(f"select_checkpoint: no checkpoints under {args.run}")
    scores: dict[str, float] = {}
    per_scenario: dict[str, list[float]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        store = Store(str(Path(tmp) / "selection.db"))
        for label, (model, stats) in found.items():
            folder = Path(tmp) / re.sub(r"\W+", "_", label.strip())
            folder.mkdir()
            shutil.copy(model, folder / "model.zip")
            if stats is not None:
                shutil.copy(stats, folder / NORMALIZATION_FILE)
            spec = (
                f"residual:kinematic3d:{args.algo}:{folder / 'model.zip'}:{args.scale}:{args.mode}"
                f":{args.deadband}:{args.gate}"
                + ("" if args.gate_release is None else f":{args.gate_release}")
            )
            sub = parse_submission(spec)
            evaluate([sub], suite, store, args.scenarios, dict.fromkeys(args.scenarios, seeds), args.workers)
            # scored as the leaderboard scores, failed episodes included: the mean over scenarios of
            # each one's mean |final heading error|
            rows = store.rows(suite.version, {sub.name: sub.code_hash})
            (entry,) = build_report(suite, rows)["entries"]
            per = {sc: entry["scenarios"][sc]["mean_abs_final_heading_error_deg"] for sc in args.scenarios}
            scores[label] = entry["score_deg"]
            per_scenario[label] = list(per.values())
            cells = "  ".join(f"{sc} {v:.3f}" for sc, v in per.items())
            print(f"{label:<22} {scores[label]:.3f} deg  ({cells})", flush=True)
        store.close()
    # the selection beside the run, for agents/plot_learning_curve.py
    with (args.run / "selection.csv").open("w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(["candidate", "steps", "score_deg", *args.scenarios])
        for label, score in scores.items():
            steps = label.split()[0] if label.endswith(" steps") else ""
            writer.writerow(
                [label.strip(), steps, f"{score:.4f}", *(f"{v:.4f}" for v in per_scenario[label])]
            )
    winner = min(scores, key=scores.__getitem__)
    print(f"winner: {winner} ({scores[winner]:.3f} deg)")
    if args.out is not None:
        model, stats = found[winner]
        args.out.mkdir(parents=True, exist_ok=True)
        shutil.copy(model, args.out / "model.zip")
        if stats is not None:
            shutil.copy(stats, args.out / NORMALIZATION_FILE)
        for name in ("config.yml", "selection.csv"):  # how it was trained, how it was chosen
            if (args.run / name).is_file():
                shutil.copy(args.run / name, args.out / name)
        print(f"copied to {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
