"""Train a residual RL agent on top of the paper's 3-D controller (stable-baselines3).

Read top to bottom: the arguments, the environments (domain-randomised training envs on
training seeds, validation envs on tuning seeds, both disjoint from the leaderboard's), the
model, the callbacks (evaluation, checkpoints), then ``learn``. Run it as
``zoe train --algo sac --timesteps 60000`` or ``python agents/train_residual.py --help``.
"""

from __future__ import annotations

import argparse
import glob
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

HERE = Path(__file__).resolve().parent
ALGOS = ("sac", "ppo", "td3")
TRAINING_SEED_BASE = 0  # zoe_env.leaderboard.suite.SEED_RANGES["training"]: 0..99_999
VALIDATION_SEED_BASE = 100_000  # the tuning range: 100_000..199_999


@dataclass
class Args:
    """Training options (each one is a command-line flag)."""

    env_id: str = "ZoeRough-v0"  # the env to train on; its hyperparameters come from the YAML file
    algo: str = "sac"  # sac (default), ppo or td3
    timesteps: int | None = None  # total env steps; None: the YAML's n_timesteps
    seed: int = 0  # seeds the RL algorithm and offsets the training terrain seeds
    out: str = str(HERE / "runs")  # where logs, checkpoints and the final model go
    name: str | None = None  # run name; default: <algo>_<env>_s<seed>
    eval_freq: int = 5000  # env steps between evaluations on the validation seeds
    eval_episodes: int = 4  # validation episodes per evaluation
    checkpoint_freq: int = 10000  # env steps between checkpoints
    resume: bool = False  # continue from the run's latest checkpoint
    progress_bar: bool = True  # SB3's progress bar (needs tqdm and rich)
    hyperparams: dict[str, Any] = field(default_factory=dict)


def parse_args(argv: list[str] | None = None) -> Args:
    """Return the arguments parsed from the command line."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    d = Args()
    p.add_argument("--env-id", default=d.env_id)
    p.add_argument("--algo", default=d.algo, choices=ALGOS)
    p.add_argument("--timesteps", type=int, default=d.timesteps)
    p.add_argument("--seed", type=int, default=d.seed)
    p.add_argument("--out", default=d.out)
    p.add_argument("--name", default=d.name)
    p.add_argument("--eval-freq", type=int, default=d.eval_freq)
    p.add_argument("--eval-episodes", type=int, default=d.eval_episodes)
    p.add_argument("--checkpoint-freq", type=int, default=d.checkpoint_freq)
    p.add_argument("--resume", action="store_true")
    p.add_argument("--no-progress-bar", dest="progress_bar", action="store_false")
    ns = p.parse_args(argv)
    args = Args(**{k: v for k, v in vars(ns).items()})
    table = yaml.safe_load((HERE / "hyperparams" / f"{args.algo}.yml").read_text())
    if args.env_id not in table:
        raise SystemExit(f"agents/hyperparams/{args.algo}.yml has no entry for {args.env_id}")
    args.hyperparams = dict(table[args.env_id])
    return args


def make_env(env_id: str, env_kwargs: dict[str, Any], scale: float) -> Any:
    """Return one env: the registered id, randomised by ``env_kwargs``, a residual on Kinematic3D."""
    import gymnasium as gym

    import zoe_env  # noqa: F401
    from zoe_env.controllers import Kinematic3D
    from zoe_env.wrappers import ResidualAction

    kwargs = {k: tuple(v) if isinstance(v, list) else v for k, v in env_kwargs.items()}
    env = gym.make(env_id, **kwargs)
    return ResidualAction(env, Kinematic3D.for_env(env.unwrapped), scale=scale)


def main(argv: list[str] | None = None) -> str:
    """Train, save ``<out>/<name>/model.zip`` and return its path."""
    args = parse_args(argv)
    import stable_baselines3 as sb3
    from stable_baselines3.common.callbacks import CheckpointCallback, EvalCallback
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.monitor import Monitor

    hp = dict(args.hyperparams)
    total = args.timesteps or int(hp.pop("n_timesteps"))
    hp.pop("n_timesteps", None)
    n_envs = int(hp.pop("n_envs", 1))
    scale = float(hp.pop("residual_scale", 0.1))
    env_kwargs = dict(hp.pop("env_kwargs", {}))
    name = args.name or f"{args.algo}_{args.env_id}_s{args.seed}"
    run = Path(args.out) / name
    run.mkdir(parents=True, exist_ok=True)
    (run / "config.yml").write_text(
        yaml.safe_dump(
            {
                "env_id": args.env_id,
                "algo": args.algo,
                "seed": args.seed,
                "timesteps": total,
                "n_envs": n_envs,
                "residual_scale": scale,
                "env_kwargs": env_kwargs,
                "hyperparams": hp,
            }
        )
    )

    train_env = make_vec_env(
        lambda: make_env(args.env_id, env_kwargs, scale),
        n_envs=n_envs,
        seed=TRAINING_SEED_BASE + 1000 * args.seed,
        monitor_dir=str(run / "monitor"),
    )
    eval_env = make_vec_env(
        lambda: Monitor(make_env(args.env_id, env_kwargs, scale)),
        n_envs=1,
        seed=VALIDATION_SEED_BASE + args.seed,
    )

    cls = getattr(sb3, args.algo.upper())
    checkpoints = sorted(glob.glob(str(run / "checkpoints" / "*.zip")), key=os.path.getmtime)
    if args.resume and checkpoints:
        model = cls.load(checkpoints[-1], env=train_env, device="cpu")
        print(f"resuming from {checkpoints[-1]} at {model.num_timesteps} steps")
    else:
        model = cls(
            env=train_env,
            seed=args.seed,
            device="cpu",
            verbose=0,
            tensorboard_log=str(run / "tensorboard"),
            **hp,
        )
    callbacks = [
        EvalCallback(
            eval_env,
            n_eval_episodes=args.eval_episodes,
            eval_freq=max(1, args.eval_freq // n_envs),
            best_model_save_path=str(run / "best"),
            log_path=str(run / "eval"),
            deterministic=True,
        ),
        CheckpointCallback(
            save_freq=max(1, args.checkpoint_freq // n_envs), save_path=str(run / "checkpoints")
        ),
    ]
    model.learn(
        total_timesteps=total,
        callback=callbacks,
        progress_bar=args.progress_bar,
        reset_num_timesteps=not args.resume,
    )
    path = run / "model.zip"
    model.save(path)
    train_env.close()
    eval_env.close()
    print(f"saved {path}")
    return str(path)


if __name__ == "__main__":
    main()
