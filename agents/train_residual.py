"""Train a residual agent (stable-baselines3) from an rl-baselines3-zoo hyperparameter file.

``zoe train [--conf sac] [--env ZoeRough-v1] --seed S --out DIR`` or ``python
agents/train_residual.py ...``; ``--conf`` takes a shipped file by name (``sac``,
``sac_path_following``: ``zoe train --print-conf NAME`` prints its path) or any path. The YAML is
the zoo's format, keyed by env id: the algorithm's hyperparameters, ``n_timesteps``, ``n_envs``,
``normalize``, ``env_kwargs`` and the ``env_wrapper`` that makes the env a residual one
(``zoe_env.residual.ResidualAction`` and its config); ``python -m rl_zoo3.train --algo sac
--gym-packages zoe_env --env ZoeRough-v1 --conf-file "$(zoe train --print-conf sac)"`` trains
from the same file.

``--env ZoeSuite-v1`` trains on the default suite's strata (``zoe_env.residual.SuiteMix``: every
episode one stratum's case, as the leaderboard runs it), from the file's ``ZoeSuite-v1`` key.

Seeds: every training episode's seed is drawn from the training range (0-99,999) by
``TrainingSeeds``, whatever ``--seed`` is; validation replays the same tuning seeds
(:data:`VALIDATION_SEEDS`) at every evaluation. The leaderboard's evaluation range is never met.
DIR receives the agent (``residual.toml``, ``model.zip``, ``vecnormalize.pkl``), SB3's
``evaluations.npz`` (the learning curve) and ``train.json`` (what ran, and how long).

Checkpoints: every ``--checkpoint-freq`` env steps SB3's ``CheckpointCallback`` writes the model,
its replay buffer and its normalisation statistics to ``DIR/checkpoints``, then a marker naming
them (a checkpoint without its marker was cut off mid-write and is never read); the last two are
kept. ``--resume`` continues a run stopped at any moment from its last complete checkpoint, to
``--timesteps`` (the same, or more to extend it); the learning curve keeps its points up to that
checkpoint. A resume repeats the run's command: a change of anything but ``--timesteps``,
``--threads``, ``--vec-env`` and the progress bar (its marker records the rest, the conf file's
text included) is refused, as are fewer steps than the checkpoint's and a run already finished.
A resumed run is not bitwise the uninterrupted one: the episode under way restarts, and the
training episodes and noise are drawn afresh from the run's seed and the checkpoint's step.
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import time
from pathlib import Path
from typing import Any

from zoe_env.leaderboard.suite import TUNING_BASES

HERE = Path(__file__).resolve().parent
SHIPPED_CONFS = {path.stem: path for path in sorted((HERE / "hyperparams").glob("*.yml"))}
# tuning seeds, replayed at every evaluation, so that the points of a learning curve compare
VALIDATION_SEEDS = tuple(range(TUNING_BASES["agents_validation"], TUNING_BASES["agents_validation"] + 8))
MAX_SEED = 2**31 - 1  # what numpy and torch accept as a seed


def _overrides(pairs: list[str]) -> dict[str, Any]:
    """Return ``KEY=VALUE`` pairs as a dict, each value read as YAML (numbers, true, [lists])."""
    import yaml

    out = {}
    for pair in pairs:
        key, sep, text = pair.partition("=")
        if not sep or not key:
            raise SystemExit(f"--set expects KEY=VALUE, got {pair!r}")
        out[key] = yaml.safe_load(text)
    return out


def load_hyperparams(conf: Path, env_id: str) -> dict[str, Any]:
    """Return the zoo hyperparameters of ``env_id`` in ``conf``; raise SystemExit naming what is missing."""
    import yaml

    table = yaml.safe_load(conf.read_text(encoding="utf-8"))
    if env_id not in table:
        raise SystemExit(f"{conf} has no entry for {env_id}; it has {sorted(table)}")
    return dict(table[env_id])


def residual_kwargs(hyper: dict[str, Any]) -> dict[str, Any]:
    """Return the ResidualAction kwargs of the zoo's ``env_wrapper`` entry."""
    wrappers = hyper.get("env_wrapper") or []
    for item in wrappers if isinstance(wrappers, list) else [wrappers]:
        if isinstance(item, dict) and "zoe_env.residual.ResidualAction" in item:
            return dict(item["zoe_env.residual.ResidualAction"] or {})
    raise SystemExit("the hyperparameters' env_wrapper must include zoe_env.residual.ResidualAction")


def _callbacks(names: Any) -> list[Any]:
    """Return the hyperparameter file's ``callback`` entries (dotted class names, as the zoo reads them)."""
    out = []
    for name in [names] if isinstance(names, str) else list(names or []):
        if not isinstance(name, str) or "." not in name:
            raise SystemExit(f"zoe train: a callback is a dotted class name (module.Class), got {name!r}")
        module, _, cls = name.rpartition(".")
        out.append(getattr(importlib.import_module(module), cls)())
    return out


def make_env(env_id: str, env_kwargs: dict[str, Any], wrapper: dict[str, Any], training: bool) -> Any:
    """Return one residual env: the zoo's env and its ResidualAction behind TrainingSeeds (training)
    or ValidationSeeds (validation)."""
    import gymnasium as gym

    import zoe_env  # noqa: F401
    from zoe_env.residual import ResidualAction, TrainingSeeds, ValidationSeeds

    env = gym.make(env_id, **env_kwargs)
    env = TrainingSeeds(env) if training else ValidationSeeds(env, VALIDATION_SEEDS)
    return ResidualAction(env, **wrapper)


def base_return(conf: str | Path, env_id: str = "ZoeRough-v1") -> float:
    """Return the base controller's mean return on the validation episodes: a zero correction
    in the same residual env, the level a learning curve must rise above."""
    import numpy as np

    hyper = load_hyperparams(conf_path(str(conf)), env_id)
    env = make_env(env_id, dict(hyper.get("env_kwargs") or {}), residual_kwargs(hyper), False)
    zero = np.zeros(env.action_space.shape, dtype=np.float32)
    returns = []
    env.reset(seed=0)  # restarts the validation seeds
    for k in range(len(VALIDATION_SEEDS)):
        if k:
            env.reset()
        total, done = 0.0, False
        while not done:
            _, reward, terminated, truncated, _ = env.step(zero)
            total += float(reward)
            done = terminated or truncated
        returns.append(total)
    return float(np.mean(returns))


CHECKPOINT_PREFIX = "rl_model"  # SB3's CheckpointCallback's default file names
KEPT_CHECKPOINTS = 2  # the latest complete ones; older ones are removed as new ones land


def _checkpoint_files(folder: Path, steps: int) -> dict[str, Path]:
    """Return the files of the checkpoint at ``steps`` (SB3's names) and its marker."""
    stem = f"{CHECKPOINT_PREFIX}_{{}}{steps}_steps"
    return {
        "model": folder / (stem.format("") + ".zip"),
        "replay_buffer": folder / (stem.format("replay_buffer_") + ".pkl"),
        "vecnormalize": folder / (stem.format("vecnormalize_") + ".pkl"),
        "marker": folder / (stem.format("") + ".json"),
    }


def _markers(folder: Path) -> list[dict[str, Any]]:
    """Return the markers in ``folder`` whose every listed file is there, by step (paths under "files")."""
    found = []
    for marker in folder.glob(f"{CHECKPOINT_PREFIX}_*_steps.json"):
        try:
            record = json.loads(marker.read_text(encoding="utf-8"))
            steps = int(record["num_timesteps"])
            listed = list(record["files"])
        except (ValueError, KeyError, TypeError, OSError):
            continue  # not one of ours
        files = _checkpoint_files(folder, steps)
        if files["marker"] != marker or not all(k in files and files[k].is_file() for k in listed):
            continue
        found.append({**record, "files": files})
    return sorted(found, key=lambda r: int(r["num_timesteps"]))


def latest_checkpoint(folder: Path) -> dict[str, Any] | None:
    """Return the marker of the last complete checkpoint in ``folder`` (its files under "files"), or None."""
    markers = _markers(folder) if folder.is_dir() else []
    return markers[-1] if markers else None


def _run_identity(
    args: argparse.Namespace,
    hyper: dict[str, Any],
    wrapper: dict[str, Any],
    env_kwargs: dict[str, Any],
    n_envs: int,
    normalize: Any,
) -> dict[str, Any]:
    """Return what a resumed run must share with the run it continues (all but --timesteps and the
    machine's --threads, --vec-env and progress bar), JSON-comparable."""
    identity: dict[str, Any] = json.loads(
        json.dumps(
            {
                "env": args.env,
                "algo": args.algo,
                "seed": args.seed,
                "conf": conf_path(args.conf).read_text(encoding="utf-8"),
                "overrides": list(args.set),
                "hyperparameters": {k: v for k, v in hyper.items() if k != "policy_kwargs"},
                "residual": wrapper,
                "env_kwargs": env_kwargs,
                "n_envs": n_envs,
                "normalize": bool(normalize),
                "eval_freq": args.eval_freq,
                "eval_episodes": args.eval_episodes,
                "checkpoint_freq": args.checkpoint_freq,
            },
            sort_keys=True,
            default=str,
        )
    )
    return identity


def train(args: argparse.Namespace) -> Path:
    """Train one agent (or continue one from its last checkpoint: ``args.resume``); return its folder."""
    import numpy as np
    from stable_baselines3 import PPO, SAC, TD3
    from stable_baselines3.common.callbacks import EvalCallback
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecNormalize

    from zoe_env.residual import ResidualConfig, start_at_base

    if not 0 <= args.seed <= MAX_SEED:
        raise SystemExit(f"--seed must be in [0, {MAX_SEED}], got {args.seed}")
    if args.threads:
        import torch

        torch.set_num_threads(args.threads)
    hyper = load_hyperparams(conf_path(args.conf), args.env)
    overrides = _overrides(args.set)
    algo: Any = {"sac": SAC, "td3": TD3, "ppo": PPO}[args.algo]
    n_timesteps = int(args.timesteps if args.timesteps is not None else hyper.pop("n_timesteps"))
    hyper.pop("n_timesteps", None)
    n_envs = int(hyper.pop("n_envs", 1))
    normalize = hyper.pop("normalize", False)
    env_kwargs = dict(hyper.pop("env_kwargs", {}) or {})
    wrapper = residual_kwargs(hyper)
    hyper.pop("env_wrapper", None)
    callbacks = _callbacks(hyper.pop("callback", None))
    for key, value in overrides.items():
        group, _, name = key.rpartition(".")
        if group == "residual":
            wrapper[name] = value
        elif group == "":
            hyper[name] = value
        else:
            raise SystemExit(f"--set {key}: a key is NAME (a hyperparameter) or residual.NAME")
    for key in ("policy_kwargs",):
        if isinstance(hyper.get(key), str):
            hyper[key] = eval(hyper[key])  # the zoo writes dicts as strings; the file is the project's
    policy = hyper.get("policy", "MlpPolicy")
    if isinstance(policy, str) and "." in policy:  # a class by its dotted path, as the callbacks are
        module, _, name = policy.rpartition(".")
        try:
            hyper["policy"] = getattr(importlib.import_module(module), name)
        except (ImportError, AttributeError) as err:
            raise SystemExit(f"zoe train: policy {policy!r} cannot be imported: {err}") from None
    from zoe_env.sb3_policies import AsymmetricSACPolicy, CriticFirstSAC

    # the correction's authority ramped from 0 over the first authority_ramp env steps
    ramp = hyper.pop("authority_ramp", None)
    if ramp is not None:
        from zoe_env.sb3_callbacks import AuthoritySchedule

        try:
            callbacks.append(AuthoritySchedule(ramp))
        except ValueError as err:
            raise SystemExit(f"zoe train: --set authority_ramp: {err}") from None
    # the critics alone for actor_delay gradient steps, then the actor at actor_lr_scale of their rate
    for key in ("actor_delay", "actor_lr_scale"):
        if key in hyper:
            if algo not in (SAC, CriticFirstSAC):
                raise SystemExit(f"zoe train: {key} is SAC's (CriticFirstSAC), not --algo {args.algo}'s")
            algo = CriticFirstSAC

    chosen = hyper.get("policy")
    asymmetric = isinstance(chosen, type) and issubclass(chosen, AsymmetricSACPolicy)
    if (wrapper.get("critic_truth", False) is True) != asymmetric or (
        asymmetric and not issubclass(algo, SAC)
    ):
        raise SystemExit(
            "zoe train: residual critic_truth and policy zoe_env.sb3_policies.AsymmetricSACPolicy go "
            f"together, with --algo sac (got critic_truth {wrapper.get('critic_truth', False)!r}, "
            f"policy {policy}, --algo {args.algo}): any other policy would let the actor see the "
            "truth, or find none"
        )
    if algo is not PPO:  # an off-policy warm-up: SB3's default learning_starts when the file has none
        import inspect

        parent = SAC if issubclass(algo, SAC) else algo  # CriticFirstSAC takes SAC's arguments
        default = inspect.signature(parent.__init__).parameters["learning_starts"].default
        warm_up = int(hyper.get("learning_starts", default))
        if warm_up and not (hyper.get("use_sde") and hyper.get("use_sde_at_warmup")):
            raise SystemExit(
                f"zoe train: learning_starts {warm_up} would drive uniform random corrections first; "
                "set learning_starts: 0, or (SAC) use_sde: true and use_sde_at_warmup: true"
            )
    out = Path(args.out)
    checkpoints = out / "checkpoints"
    resumed = latest_checkpoint(checkpoints)
    if args.resume and resumed is None:
        raise SystemExit(f"zoe train: --resume: no complete checkpoint in {checkpoints}")
    if not args.resume and resumed is not None:
        raise SystemExit(
            f"zoe train: {out} holds a run checkpointed at step {resumed['num_timesteps']}: "
            "--resume continues it; another --out starts a new one"
        )
    identity = _run_identity(args, hyper, wrapper, env_kwargs, n_envs, normalize)
    if resumed is not None:
        before = resumed.get("run", {})
        changed = sorted(k for k in set(before) | set(identity) if before.get(k) != identity.get(k))
        if changed:
            was = {k: before.get(k) for k in changed if k != "conf"}
            raise SystemExit(
                f"zoe train: --resume: the run in {out} differs in {', '.join(changed)} "
                f"(it was {was}{'; its --conf file changed' if 'conf' in changed else ''}): "
                "a resumed run continues the same run; another --out starts a new one"
            )
        if n_timesteps < int(resumed["num_timesteps"]):
            raise SystemExit(
                f"zoe train: --resume: --timesteps {n_timesteps} is below the checkpoint's step "
                f"{resumed['num_timesteps']}"
            )
        if (out / "train.json").is_file():
            done = json.loads((out / "train.json").read_text(encoding="utf-8"))
            if int(done.get("timesteps", 0)) >= n_timesteps:
                raise SystemExit(
                    f"zoe train: --resume: the run in {out} already finished its {n_timesteps} steps"
                )
    out.mkdir(parents=True, exist_ok=True)
    # the validation env first, in this process: a bad residual config raises here, not in a worker
    eval_env = DummyVecEnv([lambda: Monitor(make_env(args.env, env_kwargs, wrapper, False))])
    factories = [lambda: Monitor(make_env(args.env, env_kwargs, wrapper, True)) for _ in range(n_envs)]
    # one process per env (the zoo's --vec-env subproc): the envs step in parallel, on both cores;
    # fork: the factories close over this script's functions (Linux, as the project's physics)
    subproc = args.vec_env == "subproc" and n_envs > 1
    train_env: Any = SubprocVecEnv(factories, start_method="fork") if subproc else DummyVecEnv(factories)
    done_before = 0 if resumed is None else int(resumed["num_timesteps"])
    train_env.seed(args.seed)
    if normalize:
        if resumed is not None:
            train_env = VecNormalize.load(str(resumed["files"]["vecnormalize"]), train_env)
        else:
            train_env = VecNormalize(train_env, norm_obs=True, norm_reward=False)
        eval_env = VecNormalize(eval_env, norm_obs=True, norm_reward=False, training=False)

    class _SameValidationEpisodes(EvalCallback):
        """SB3's EvalCallback, replaying the same tuning seeds at every evaluation."""

        def _on_step(self) -> bool:
            if self.eval_freq > 0 and self.n_calls % self.eval_freq == 0:
                self.eval_env.seed(0)  # a seeded reset restarts ValidationSeeds' cycle
            return super()._on_step()

    evaluations = _SameValidationEpisodes(
        eval_env,
        n_eval_episodes=args.eval_episodes,
        eval_freq=max(1, args.eval_freq // n_envs),
        log_path=str(out),
        deterministic=True,
        verbose=0,
    )
    callbacks.append(evaluations)
    if resumed is None:
        # the untrained agent is its base, bit for bit: a zero correction until training moves it
        # (the file's StartAtBase callback does it again at the start of learn, as under the zoo)
        model = start_at_base(algo(env=train_env, seed=args.seed, verbose=0, device="cpu", **hyper))
        seconds_before = 0.0
    else:
        files = resumed["files"]
        model = algo.load(str(files["model"]), env=train_env, device="cpu")
        # a resumed run draws new training episodes and noise, not the run's first ones again (the
        # load reseeded everything with the run's seed)
        model.set_random_seed(int(np.random.SeedSequence([args.seed, done_before]).generate_state(1)[0]))
        if hasattr(model, "load_replay_buffer"):
            model.load_replay_buffer(str(files["replay_buffer"]))
        seconds_before = float(resumed["seconds"])
        _keep_curve_until(evaluations, out / "evaluations.npz", done_before)
    if args.checkpoint_freq:
        callbacks.append(
            _checkpoint_callback(
                args.checkpoint_freq, n_envs, checkpoints, identity, normalize, seconds_before
            )
        )
    start = time.monotonic()
    if n_timesteps > done_before:
        model.learn(
            n_timesteps - done_before,
            callback=callbacks,
            progress_bar=args.progress_bar,
            reset_num_timesteps=resumed is None,
        )
    seconds = seconds_before + time.monotonic() - start
    model.save(str(out / "model.zip"))
    if normalize:
        train_env.save(str(out / "vecnormalize.pkl"))  # type: ignore[union-attr]
    track = env_kwargs.get("track", "path_following")
    name = "SAC" if issubclass(algo, SAC) else algo.__name__  # how the agent loads (CriticFirstSAC is SAC)
    ResidualConfig.from_dict({**wrapper, "track": track, "algo": name}).dump(out)
    record = {
        "env": args.env,
        "conf": args.conf,  # a shipped file's name, or the path as given
        "algo": algo.__name__,
        "seed": args.seed,
        "timesteps": n_timesteps,
        "n_envs": n_envs,
        "vec_env": "subproc" if subproc else "dummy",
        "seconds": round(seconds, 1),
        "resumed_at": done_before or None,
        "threads": args.threads,
        "validation_seeds": list(VALIDATION_SEEDS),
        "hyperparameters": {k: v for k, v in hyper.items() if k != "policy_kwargs"},
        "env_kwargs": env_kwargs,
        "residual": wrapper,
        "overrides": overrides,
    }
    (out / "train.json").write_text(json.dumps(record, indent=1, default=str) + "\n", encoding="utf-8")
    train_env.close()
    eval_env.close()
    return out


def _checkpoint_callback(
    every: int, n_envs: int, folder: Path, identity: dict[str, Any], normalize: bool, seconds: float
) -> Any:
    """Return SB3's CheckpointCallback writing a marker after its files (see the module's doc): it
    lists them and the run's ``identity``; ``seconds``: the training time before this process."""
    from stable_baselines3.common.callbacks import CheckpointCallback

    started = time.monotonic()

    class Marked(CheckpointCallback):
        def _on_step(self) -> bool:
            if self.n_calls % self.save_freq:
                return True
            super()._on_step()  # the model, its replay buffer, its VecNormalize
            steps = self.num_timesteps
            files = _checkpoint_files(folder, steps)
            listed = ["model", "replay_buffer", *(["vecnormalize"] if normalize else [])]
            for name in listed:  # on disk before the marker says they are
                with open(files[name], "rb") as fh:
                    os.fsync(fh.fileno())
            record = {
                "num_timesteps": steps,
                "seed": identity["seed"],
                "seconds": round(seconds + time.monotonic() - started, 1),
                "files": listed,
                "run": identity,
            }
            temporary = files["marker"].with_name(files["marker"].name + ".tmp")
            temporary.write_text(json.dumps(record) + "\n", encoding="utf-8")
            temporary.replace(files["marker"])  # atomic: a marker is whole or absent
            _prune(folder)
            return True

    return Marked(
        save_freq=max(1, every // n_envs),
        save_path=str(folder),
        name_prefix=CHECKPOINT_PREFIX,
        save_replay_buffer=True,
        save_vecnormalize=normalize,
    )


def _prune(folder: Path) -> None:
    """Remove all but the last KEPT_CHECKPOINTS complete checkpoints, and every file of a checkpoint
    below the oldest kept one (a cut-off one's included)."""
    markers = _markers(folder)
    if len(markers) <= KEPT_CHECKPOINTS:
        return
    oldest_kept = int(markers[-KEPT_CHECKPOINTS]["num_timesteps"])
    for path in folder.glob(f"{CHECKPOINT_PREFIX}_*_steps.*"):
        step = path.name.split("_steps.")[0].rsplit("_", 1)[-1]
        if step.isdigit() and int(step) < oldest_kept:
            path.unlink(missing_ok=True)


def _keep_curve_until(evaluations: Any, path: Path, steps: int) -> None:
    """Start ``evaluations`` (SB3's EvalCallback) from the learning curve in ``path`` up to ``steps``."""
    import numpy as np

    if not path.is_file():
        return
    with np.load(path) as curve:
        keep = curve["timesteps"] <= steps
        kept = {key: curve[key][keep] for key in ("timesteps", "results", "ep_lengths")}
    np.savez(path, **kept)  # the file too: a run cut off again before its next evaluation shows no lost point
    evaluations.evaluations_timesteps = [int(t) for t in kept["timesteps"]]
    evaluations.evaluations_results = [list(r) for r in kept["results"]]
    evaluations.evaluations_length = [list(n) for n in kept["ep_lengths"]]


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """Return the command line's arguments."""
    p = argparse.ArgumentParser(prog="zoe train", description=__doc__.splitlines()[0])
    names = ", ".join(SHIPPED_CONFS)
    p.add_argument(
        "--conf", default="sac", help=f"zoo hyperparameter file: a shipped one by name ({names}) or a path"
    )
    p.add_argument(
        "--print-conf", metavar="NAME", help="print the path of a shipped hyperparameter file and exit"
    )
    p.add_argument("--env", default="ZoeRough-v1", help="its env id key (default ZoeRough-v1)")
    p.add_argument("--algo", default="sac", choices=("sac", "td3", "ppo"))
    p.add_argument("--seed", type=int, default=0, help=f"the run's seed, 0 to {MAX_SEED}")
    p.add_argument(
        "--timesteps", type=int, help="env steps (default: the file's n_timesteps; 0: the untrained agent)"
    )
    p.add_argument("--out", help="the agent's folder (required to train)")
    p.add_argument("--eval-freq", type=int, default=5000, help="env steps between validations")
    p.add_argument("--eval-episodes", type=int, default=len(VALIDATION_SEEDS))
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a hyperparameter (use_sde=false) or the residual's config (residual.mode=add)",
    )
    p.add_argument("--threads", type=int, help="torch threads (default: torch's; 1: one core a run)")
    p.add_argument(
        "--vec-env", choices=("subproc", "dummy"), default="subproc",
        help="the training envs in processes of their own (default) or in this one",
    )  # fmt: skip
    p.add_argument(
        "--checkpoint-freq", type=int, default=10_000,
        help="env steps between checkpoints in DIR/checkpoints (default 10000; 0: none)",
    )  # fmt: skip
    p.add_argument(
        "--resume", action="store_true",
        help="continue the run in --out from its last complete checkpoint, to --timesteps",
    )  # fmt: skip
    p.add_argument("--no-progress-bar", dest="progress_bar", action="store_false")
    args = p.parse_args(argv)
    if args.checkpoint_freq < 0:
        p.error(f"--checkpoint-freq must be >= 0 env steps, got {args.checkpoint_freq}")
    return args


def conf_path(conf: str) -> Path:
    """Return the hyperparameter file ``conf`` names: a shipped one by name, or a path."""
    if conf in SHIPPED_CONFS:
        return SHIPPED_CONFS[conf]
    path = Path(conf)
    if not path.is_file():
        raise SystemExit(
            f"zoe train: --conf {conf!r} is neither a shipped file ({', '.join(SHIPPED_CONFS)}) nor a file"
        )
    return path


def main(argv: list[str] | None = None) -> None:
    """Train and print where the agent went (or, with --print-conf, a shipped file's path)."""
    args = parse_args(argv)
    if args.print_conf is not None:
        if args.print_conf not in SHIPPED_CONFS:
            names = ", ".join(SHIPPED_CONFS)
            raise SystemExit(f"zoe train: no shipped file {args.print_conf!r}; they are {names}")
        print(SHIPPED_CONFS[args.print_conf])
        return
    if args.out is None:
        raise SystemExit("zoe train: --out DIR is required: the folder the agent goes to")
    from zoe_env._extras import require

    require("rl", "zoe train", "yaml", "stable_baselines3", "torch")
    conf_path(args.conf)  # a bad --conf is refused before anything is built
    out = train(args)
    print(f"zoe train: the agent is in {out}")


if __name__ == "__main__":
    main()
