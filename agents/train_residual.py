"""Train a residual RL agent on top of the paper's 3-D controller (stable-baselines3).

Read top to bottom: the arguments, the environments (domain-randomised training envs on
training seeds, validation envs on tuning seeds, both disjoint from the leaderboard's), the
model, the callbacks (evaluation, checkpoints), then ``learn``. Run it as
``zoe train --algo sac --timesteps 60000`` or ``python agents/train_residual.py --help``.
"""

from __future__ import annotations

import argparse
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

HERE = Path(__file__).resolve().parent
ALGOS = ("sac", "ppo", "td3")
TRAINING_SEED_BASE = 0  # zoe_env.leaderboard.suite.SEED_RANGES["training"]: 0..99_999
VALIDATION_SEED_BASE = 100_000  # the tuning range: 100_000..199_999


def numbered_checkpoints(folder: Path) -> list[tuple[int, Path]]:
    """Return (steps, path) of SB3's checkpoints in ``folder`` (``rl_model_<steps>_steps.zip``), by steps."""
    numbered = []
    for path in folder.glob("rl_model_*_steps.zip"):
        steps = re.fullmatch(r"rl_model_(\d+)_steps\.zip", path.name)
        if steps is not None:
            numbered.append((int(steps.group(1)), path))
    return sorted(numbered)  # by step count, not by name (a copy resets mtimes)


def latest_checkpoint(folder: Path) -> Path | None:
    """Return the checkpoint of most steps in ``folder``, or None."""
    numbered = numbered_checkpoints(folder)
    return numbered[-1][1] if numbered else None


def checkpoint_companion(checkpoint: Path, kind: str) -> Path:
    """Return the file CheckpointCallback saves beside ``checkpoint``: ``kind`` is
    ``vecnormalize`` or ``replay_buffer`` (``rl_model_<kind>_<steps>_steps.pkl``)."""
    return checkpoint.with_name(checkpoint.name.replace("rl_model_", f"rl_model_{kind}_", 1)).with_suffix(
        ".pkl"
    )


def fixed_seed_eval(seed: int, *args: Any, **kwargs: Any) -> Any:
    """Return SB3's EvalCallback, reseeding its env before every evaluation.

    SB3 seeds the evaluation env once, so each evaluation would meet new episodes and the
    "best" model would be the luckiest; reseeded, every evaluation replays the same validation
    episodes and the best model is the best on them.
    """
    from stable_baselines3.common.callbacks import EvalCallback

    class _FixedSeedEval(EvalCallback):
        def _on_step(self) -> bool:
            if self.eval_freq > 0 and self.n_calls % self.eval_freq == 0:
                self.eval_env.seed(seed)
            return super()._on_step()

    return _FixedSeedEval(*args, **kwargs)


def save_normalization_callback(path: Path) -> Any:
    """Return an SB3 callback that saves the training env's VecNormalize statistics to ``path``."""
    from stable_baselines3.common.callbacks import BaseCallback

    class _Save(BaseCallback):
        def _on_step(self) -> bool:
            env = self.model.get_vec_normalize_env()
            if env is not None:
                path.parent.mkdir(parents=True, exist_ok=True)
                env.save(str(path))
            return True

    return _Save()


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


HEADING_REFERENCES = ("body", "axles")


def axle_heading_reward(env: Any) -> Any:
    """Wrap ``env`` so that its heading term penalises the axles' heading instead of the body's.

    The body's yaw swings by up to 4 deg while Zoë's axles steer over the paper's ramp
    (``Kinematic3D`` on ``ZoeRamp-v0``: heading error -4.0 deg mid-ramp, 0.014 deg once back on flat
    ground), and a per-step penalty on it teaches a residual to fight a swing that the 3-D
    controller undoes by itself. The heading of the axles' mean direction, yaw + (θ_front +
    θ_rear) / 2, swings by 0.9 deg there and equals the body's once the axles straighten (measured
    with ``Kinematic3D``: ramp 4.05 -> 0.92 deg, rough 6.6 -> 1.5 deg at most; the randomised drift,
    5.8 of 6.2 deg, stays). The true steer angles come from the simulator: a training reward may
    use privileged state, the policy never sees it.
    """
    import gymnasium as gym

    class _AxleHeading(gym.Wrapper):  # type: ignore[type-arg]
        def step(self, action: Any) -> Any:
            obs, reward, terminated, truncated, info = self.env.step(action)
            if "heading_error" in info and "reward_heading" in info:
                state = self.env.unwrapped.sim.read_state(update=False)
                axles = info["heading_error"] + 0.5 * (state.steer_front + state.steer_rear)
                term = -self.env.unwrapped.reward_weights.heading * abs(axles)
                reward = float(reward) - info["reward_heading"] + term
                info["reward_heading"] = term
            return obs, reward, terminated, truncated, info

    return _AxleHeading(env)


def make_env(
    env_id: str,
    env_kwargs: dict[str, Any],
    scale: float,
    correction_cost: float = 0.0,
    mode: str = "add",
    deadband: float = 0.0,
    heading_reference: str = "body",
    gate: float = 0.0,
    correction_rate_cost: float = 0.0,
    gate_release: float | None = None,
) -> Any:
    """Return one env: the registered id, randomised by ``env_kwargs``, a residual on Kinematic3D.

    ``heading_reference="axles"`` swaps the heading term of the reward (:func:`axle_heading_reward`).
    """
    import gymnasium as gym

    import zoe_env  # noqa: F401
    from zoe_env.controllers import Kinematic3D
    from zoe_env.wrappers import ResidualAction

    kwargs = {k: tuple(v) if isinstance(v, list) else v for k, v in env_kwargs.items()}
    if heading_reference not in HEADING_REFERENCES:
        raise ValueError(f"heading_reference must be one of {HEADING_REFERENCES}, got {heading_reference!r}")
    env = gym.make(env_id, **kwargs)
    if heading_reference == "axles":
        env = axle_heading_reward(env)
    return ResidualAction(
        env,
        Kinematic3D.for_env(env.unwrapped),
        scale=scale,
        correction_cost=correction_cost,
        mode=mode,
        deadband=deadband,
        gate=gate,
        correction_rate_cost=correction_rate_cost,
        gate_release=gate_release,
    )


def main(argv: list[str] | None = None) -> str:
    """Train, save ``<out>/<name>/model.zip`` and return its path."""
    args = parse_args(argv)
    import stable_baselines3 as sb3
    from stable_baselines3.common.callbacks import CheckpointCallback
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    from zoe_env.leaderboard.submission import NORMALIZATION_FILE  # where the loader looks

    hp = dict(args.hyperparams)
    total = args.timesteps or int(hp.pop("n_timesteps"))
    hp.pop("n_timesteps", None)
    n_envs = int(hp.pop("n_envs", 1))
    scale = float(hp.pop("residual_scale", 0.1))
    correction_cost = float(hp.pop("correction_cost", 0.0))  # ResidualAction's, per unit² of correction
    mode = str(hp.pop("residual_mode", "add"))  # zoe_env.wrappers.RESIDUAL_MODES
    deadband = float(hp.pop("residual_deadband", 0.0))  # zoe_env.wrappers.dead_zone
    heading_reference = str(hp.pop("heading_reference", "body"))  # axle_heading_reward
    gate = float(hp.pop("residual_gate", 0.0))  # zoe_env.wrappers.TerrainGate's threshold, rad/s
    release = hp.pop("residual_gate_release", None)  # and its release (None: the threshold)
    release = None if release is None else float(release)
    rate_cost = float(hp.pop("correction_rate_cost", 0.0))  # ResidualAction's, per unit² of change
    env_kwargs = dict(hp.pop("env_kwargs", {}))
    # env i of n_envs gets env_kwargs updated by variant i mod len(variants) (e.g. straight
    # paths on one terrain, arcs on another); the validation env runs each variant once
    variants = [dict(v) for v in hp.pop("env_variants", [{}])] or [{}]
    # observations span rad, m and rad/s with ranges 100x apart (a heading error of 0.03 rad next
    # to wheel rates of 5 rad/s): VecNormalize's running mean/std makes each input O(1)
    normalize = bool(hp.pop("normalize_obs", False))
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
                "correction_cost": correction_cost,
                "residual_mode": mode,
                "residual_deadband": deadband,
                "heading_reference": heading_reference,
                "residual_gate": gate,
                "residual_gate_release": release,
                "correction_rate_cost": rate_cost,
                "normalize_obs": normalize,
                "env_kwargs": env_kwargs,
                "env_variants": variants,
                "hyperparams": hp,
            }
        )
    )

    def env_fn(i: int, monitor: str | None) -> Any:
        kwargs = {**env_kwargs, **variants[i % len(variants)]}

        def make() -> Any:
            env = make_env(
                args.env_id,
                kwargs,
                scale,
                correction_cost,
                mode,
                deadband,
                heading_reference,
                gate,
                rate_cost,
                release,
            )
            return Monitor(env, filename=monitor and f"{monitor}/{i}")

        return make

    (run / "monitor").mkdir(exist_ok=True)
    train_env = DummyVecEnv([env_fn(i, str(run / "monitor")) for i in range(n_envs)])
    train_env.seed(TRAINING_SEED_BASE + 1000 * args.seed)  # env i resets first with seed + i
    eval_env = DummyVecEnv([env_fn(i, None) for i in range(len(variants))])
    validation_seed = VALIDATION_SEED_BASE + 1000 * args.seed  # reseeded before every evaluation

    cls = getattr(sb3, args.algo.upper())
    latest = latest_checkpoint(run / "checkpoints") if args.resume else None
    if normalize:
        stats = checkpoint_companion(latest, "vecnormalize") if latest is not None else None
        if stats is not None and stats.is_file():
            train_env = VecNormalize.load(str(stats), train_env)
        else:
            train_env = VecNormalize(train_env, norm_obs=True, norm_reward=False)
        eval_env = VecNormalize(eval_env, training=False, norm_obs=True, norm_reward=False)
    if latest is not None:
        model = cls.load(latest, env=train_env, device="cpu")
        buffer = checkpoint_companion(latest, "replay_buffer")
        if buffer.is_file() and hasattr(model, "load_replay_buffer"):
            model.load_replay_buffer(buffer)
        print(f"resuming from {latest} at {model.num_timesteps} steps")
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
        fixed_seed_eval(
            validation_seed,
            eval_env,
            n_eval_episodes=args.eval_episodes,
            eval_freq=max(1, args.eval_freq // n_envs),
            best_model_save_path=str(run / "best"),
            log_path=str(run / "eval"),
            deterministic=True,
            # the best model's normalisation statistics go beside it (EvalCallback syncs them
            # from the training env before every evaluation)
            callback_on_new_best=save_normalization_callback(run / "best" / NORMALIZATION_FILE)
            if normalize
            else None,
        ),
        CheckpointCallback(
            save_freq=max(1, args.checkpoint_freq // n_envs),
            save_path=str(run / "checkpoints"),
            save_replay_buffer=args.algo != "ppo",
            save_vecnormalize=normalize,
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
    if normalize:
        train_env.save(str(run / NORMALIZATION_FILE))
    train_env.close()
    eval_env.close()
    print(f"saved {path}")
    return str(path)


if __name__ == "__main__":
    main()
