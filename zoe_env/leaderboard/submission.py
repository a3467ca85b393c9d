"""Submissions, and the sandboxed process that runs a submitted policy.

A submission is one of:

* a Python file (``path/to/entry.py``) or an importable module (``package.module``) that
  defines ``make_policy(observation_space, action_space)`` returning an object with
  stable-baselines3's ``predict(obs, state, episode_start, deterministic)``;
* a stable-baselines3 model: ``sb3:ALGO:path/to/model.zip`` (e.g. ``sb3:PPO:agents/ppo.zip``);
* a residual model on top of a named base controller:
  ``residual:kinematic3d:SAC:path/to/model.zip[:SCALE[:MODE[:DEADBAND[:GATE[:RELEASE]]]]]``
  (scale of the correction, default 0.1; MODE ``add`` (default), ``mul`` or ``turn``, as in
  :data:`zoe_env.wrappers.RESIDUAL_MODES`; DEADBAND in [0, 1), default 0, as in
  :func:`zoe_env.wrappers.dead_zone`; GATE the threshold in rad/s of a
  :class:`zoe_env.wrappers.TerrainGate`, default 0: no gate; RELEASE its release in
  [0, GATE], default GATE).

A model trained on normalised observations (SB3's ``VecNormalize``) carries its statistics in
a ``vecnormalize.pkl`` beside the ``.zip``; it is loaded with the model and part of its hash.

The policy runs in its own spawned process and sees only observations: never the
simulator, the seed or ``info``. :class:`PolicyProcess` enforces per-call time limits and
turns an exception, a hang, a NaN or a wrong shape into a :class:`PolicyFailure`.
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib
import importlib.util
import multiprocessing as mp
import traceback
from dataclasses import dataclass
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["PolicyFailure", "PolicyProcess", "Submission", "package_hash", "parse_submission"]

_PACKAGE_ROOT = Path(__file__).resolve().parents[1]


class PolicyFailure(RuntimeError):
    """The submitted policy raised, hung, or returned an invalid action."""


@dataclass(frozen=True)
class Submission:
    """A parsed submission spec: its display name, how to load it and the hash of its code."""

    name: str
    spec: str
    code_hash: str


# The code an episode's numbers depend on: the simulation, the task, the baselines' controllers
# and the metrics. Editing anything else (reports, the CLI, the hardware link) keeps results.
_RESULT_MODULES = (
    "geometry.py",
    "kinematics.py",
    "terrain.py",
    "interface.py",
    "sim.py",
    "task.py",
    "env.py",
    "controllers.py",
    "assets.py",
    "leaderboard/runner.py",
    # how a residual's correction joins its base and how a model sees its observation
    "wrappers.py",
    "leaderboard/submission.py",
)


def package_hash() -> str:
    """Return a hash of the zoe_env code and model that decide the results."""
    h = hashlib.sha256()
    for name in _RESULT_MODULES:
        h.update(name.encode())
        h.update((_PACKAGE_ROOT / name).read_bytes())
    from zoe_env import assets

    for xml in sorted(assets.model_dir().glob("*.xml")):
        h.update(xml.name.encode())
        h.update(xml.read_bytes())
    return h.hexdigest()


def parse_submission(spec: str) -> Submission:
    """Return the :class:`Submission` for ``spec``; raise ValueError naming what is wrong."""
    base = package_hash()
    if spec.startswith("residual:"):
        parts = spec.split(":")
        if len(parts) not in (4, 5, 6, 7, 8, 9) or parts[1] not in _BASES:
            raise ValueError(
                "a residual submission is "
                "residual:BASE:ALGO:PATH.zip[:SCALE[:MODE[:DEADBAND[:GATE[:RELEASE]]]]] "
                f"with BASE in {sorted(_BASES)}, got {spec!r}"
            )
        path = Path(parts[3])
        if not path.is_file():
            raise ValueError(f"SB3 model file not found: {path}")
        _residual_options(parts)  # scale, mode, deadband, gate and release must parse
        digest = hashlib.sha256(_model_bytes(path) + spec.encode() + base.encode()).hexdigest()
        return Submission(f"residual_{parts[1]}:{path.stem}", spec, digest[:16])
    if spec.startswith("sb3:"):
        parts = spec.split(":", 2)
        if len(parts) != 3 or not parts[1] or not parts[2]:
            raise ValueError(f"an SB3 submission is sb3:ALGO:PATH.zip, got {spec!r}")
        path = Path(parts[2])
        if not path.is_file():
            raise ValueError(f"SB3 model file not found: {path}")
        digest = hashlib.sha256(_model_bytes(path) + base.encode()).hexdigest()
        return Submission(f"{parts[1].lower()}:{path.stem}", spec, digest[:16])
    path = Path(spec)
    if path.suffix == ".py":
        if not path.is_file():
            raise ValueError(f"submission file not found: {path}")
        digest = hashlib.sha256(path.read_bytes() + base.encode()).hexdigest()
        return Submission(path.stem, str(path.resolve()), digest[:16])
    found = importlib.util.find_spec(spec)
    if found is None or found.origin is None:
        raise ValueError(f"submission {spec!r} is neither a .py file, an importable module nor sb3:ALGO:PATH")
    digest = hashlib.sha256(Path(found.origin).read_bytes() + base.encode()).hexdigest()
    return Submission(spec.rsplit(".", 1)[-1], spec, digest[:16])


_BASES = {"kinematic2d": "Kinematic2D", "kinematic3d": "Kinematic3D"}
NORMALIZATION_FILE = "vecnormalize.pkl"  # agents/train_residual.py saves it beside each model


def _residual_options(parts: list[str]) -> tuple[float, str, float, float, float | None]:
    """Return (scale, mode, deadband, gate, release) of a split residual spec.

    Raise ValueError naming a bad field.
    """
    from zoe_env.wrappers import RESIDUAL_MODES

    try:
        scale = float(parts[4]) if len(parts) >= 5 else 0.1
    except ValueError:
        raise ValueError(f"a residual submission's SCALE must be a number, got {parts[4]!r}") from None
    if not (np.isfinite(scale) and scale >= 0):  # 0: the base alone (a check that scores as its base)
        raise ValueError(f"a residual submission's SCALE must be a finite number >= 0, got {parts[4]!r}")
    mode = parts[5] if len(parts) >= 6 else "add"
    if mode not in RESIDUAL_MODES:
        raise ValueError(f"a residual submission's MODE must be one of {RESIDUAL_MODES}, got {mode!r}")
    try:
        deadband = float(parts[6]) if len(parts) >= 7 else 0.0
    except ValueError:
        raise ValueError(f"a residual submission's DEADBAND must be a number, got {parts[6]!r}") from None
    if not (np.isfinite(deadband) and 0.0 <= deadband < 1.0):
        raise ValueError(f"a residual submission's DEADBAND must be a number in [0, 1), got {parts[6]!r}")
    try:
        gate = float(parts[7]) if len(parts) >= 8 else 0.0
    except ValueError:
        raise ValueError(f"a residual submission's GATE must be a number (rad/s), got {parts[7]!r}") from None
    if not (np.isfinite(gate) and gate >= 0.0):
        raise ValueError(f"a residual submission's GATE must be a finite number >= 0, got {parts[7]!r}")
    try:
        release = float(parts[8]) if len(parts) == 9 else None
    except ValueError:
        raise ValueError(
            f"a residual submission's RELEASE must be a number (rad/s), got {parts[8]!r}"
        ) from None
    if release is not None and not (np.isfinite(release) and 0.0 <= release <= gate):
        raise ValueError(
            f"a residual submission's RELEASE must be a finite number in [0, GATE = {gate}], got {parts[8]!r}"
        )
    return scale, mode, deadband, gate, release


def _model_bytes(path: Path) -> bytes:
    """Return the bytes a model's results depend on: the .zip and its normalisation statistics."""
    stats = path.with_name(NORMALIZATION_FILE)
    return path.read_bytes() + (stats.read_bytes() if stats.is_file() else b"")


class ResidualPolicy:
    """A base controller plus a scaled SB3 correction, combined by ``residual_action`` in ``mode``.

    When the model was trained on observations with the base action appended (its observation
    space is 4 wider), the base action is appended here too. ``gate`` > 0 puts a
    :class:`zoe_env.wrappers.TerrainGate` in front of the correction (with ``release``), as in
    training.
    """

    def __init__(
        self,
        base: Any,
        model: Any,
        scale: float,
        mode: str = "add",
        deadband: float = 0.0,
        gate: float = 0.0,
        release: float | None = None,
    ) -> None:
        self.base, self.model, self.scale, self.mode, self.deadband = base, model, scale, mode, deadband
        from zoe_env import interface
        from zoe_env.wrappers import TerrainGate

        self.append_base = model.observation_space.shape[0] == interface.OBS_SIZE + 4
        self.gate = TerrainGate(gate, base.dt, release=release) if gate > 0.0 else None

    def predict(
        self, obs: Any, state: Any = None, episode_start: Any = None, deterministic: bool = True
    ) -> Any:
        base, _ = self.base.predict(obs, episode_start=episode_start)
        if self.gate is not None and not self.gate.observe(obs, episode_start):
            return np.asarray(base, dtype=np.float32), None  # shut: the base action itself
        agent_obs = np.concatenate([obs, base], axis=-1) if self.append_base else obs
        correction, _ = self.model.predict(agent_obs, deterministic=True)
        from zoe_env.wrappers import residual_action

        return residual_action(base, correction, self.scale, self.mode, self.deadband), None


class NormalizedModel:
    """An SB3 model that normalises each observation with its frozen ``VecNormalize`` statistics."""

    def __init__(self, model: Any, stats: Any) -> None:
        self.model, self.stats = model, stats
        self.observation_space = model.observation_space

    def predict(
        self, obs: Any, state: Any = None, episode_start: Any = None, deterministic: bool = True
    ) -> Any:
        normalized = self.stats.normalize_obs(np.asarray(obs, dtype=np.float64))
        return self.model.predict(normalized, state, episode_start, deterministic)


def _load_sb3(algo: str, path: str) -> Any:
    import pickle

    import stable_baselines3

    cls = getattr(stable_baselines3, algo, None)
    if cls is None:
        raise ValueError(f"stable_baselines3 has no algorithm {algo!r}")
    model = cls.load(path, device="cpu")
    stats_path = Path(path).with_name(NORMALIZATION_FILE)
    if not stats_path.is_file():
        return model
    with stats_path.open("rb") as f:
        stats = pickle.load(f)  # a VecNormalize without its env; SB3's own format (VecNormalize.save)
    if stats.obs_rms.mean.shape != model.observation_space.shape:
        raise ValueError(
            f"{stats_path} normalises observations of shape {stats.obs_rms.mean.shape}, "
            f"but the model {path} takes {model.observation_space.shape}"
        )
    stats.training = False
    return NormalizedModel(model, stats)


def _load_policy(spec: str) -> Any:
    from zoe_env import controllers, interface

    if spec.startswith("residual:"):
        parts = spec.split(":")
        base = getattr(controllers, _BASES[parts[1]])(dt=0.05)
        return ResidualPolicy(base, _load_sb3(parts[2], parts[3]), *_residual_options(parts))
    if spec.startswith("sb3:"):
        _, algo, path = spec.split(":", 2)
        return _load_sb3(algo, path)
    if spec.endswith(".py"):
        module_spec = importlib.util.spec_from_file_location("zoe_submission", spec)
        if module_spec is None or module_spec.loader is None:
            raise ValueError(f"cannot load {spec}")
        module = importlib.util.module_from_spec(module_spec)
        module_spec.loader.exec_module(module)
    else:
        module = importlib.import_module(spec)
    factory = getattr(module, "make_policy", None)
    if factory is None:
        raise ValueError(f"{spec} defines no make_policy(observation_space, action_space)")
    return factory(interface.observation_space(), interface.action_space())


def _serve(spec: str, conn: Connection) -> None:
    """Run in the policy process: load the submission, then answer observations with actions."""
    try:
        policy = _load_policy(spec)
    except BaseException as err:  # report anything, including SystemExit from a submission
        conn.send(("error", f"loading failed: {type(err).__name__}: {err}"))
        return
    conn.send(("ready", None))
    state: Any = None
    while True:
        try:
            message = conn.recv()
        except EOFError:
            return
        if message[0] == "stop":
            return
        _, obs, episode_start = message
        try:
            if episode_start:
                state = None
            action, state = policy.predict(
                obs, state=state, episode_start=np.array([episode_start]), deterministic=True
            )
            conn.send(("action", np.asarray(action)))
        except BaseException as err:
            tb = traceback.format_exception_only(type(err), err)[-1].strip()
            conn.send(("error", f"predict raised {tb}"))


class PolicyProcess:
    """A submitted policy in its own spawned process, with time limits on every call."""

    def __init__(self, spec: str, load_timeout: float = 120.0, step_timeout: float = 2.0) -> None:
        self.spec = spec
        self.load_timeout = load_timeout
        self.step_timeout = step_timeout
        self._proc: Any = None
        self._conn: Connection | None = None

    def start(self) -> None:
        """Start the process and wait until the submission has loaded."""
        ctx = mp.get_context("spawn")  # a fresh interpreter: nothing of the evaluator is inherited
        parent, child = ctx.Pipe()
        self._proc = ctx.Process(target=_serve, args=(self.spec, child), daemon=True)
        self._proc.start()
        child.close()
        self._conn = parent
        kind, payload = self._receive(self.load_timeout, "loading")
        if kind != "ready":
            self.close()
            raise PolicyFailure(str(payload))

    def _receive(self, timeout: float, what: str) -> tuple[str, Any]:
        assert self._conn is not None
        if not self._conn.poll(timeout):
            self.close()
            raise PolicyFailure(f"timeout: {what} took longer than {timeout:g} s")
        try:
            message: tuple[str, Any] = self._conn.recv()
        except (EOFError, OSError):
            code = self._proc.exitcode if self._proc is not None else None
            self.close()
            raise PolicyFailure(f"the policy process died (exit code {code})") from None
        return message

    def act(self, obs: np.ndarray, episode_start: bool) -> np.ndarray:
        """Return the policy's action for ``obs``, validated: shape (4,), finite."""
        if self._proc is None or not self._proc.is_alive():
            self.start()
        assert self._conn is not None
        try:
            self._conn.send(("act", obs, bool(episode_start)))
        except (BrokenPipeError, OSError):
            self.close()
            raise PolicyFailure("the policy process died") from None
        kind, payload = self._receive(self.step_timeout, "one predict() call")
        if kind != "action":
            raise PolicyFailure(str(payload))
        try:
            action = np.asarray(payload, dtype=np.float64)
        except (TypeError, ValueError):
            raise PolicyFailure(f"returned a non-numeric action {payload!r}") from None
        if action.shape != (4,):
            raise PolicyFailure(f"returned an action of shape {action.shape}, expected (4,)")
        if not np.all(np.isfinite(action)):
            raise PolicyFailure(f"returned a non-finite action {action.tolist()}")
        return action

    def close(self) -> None:
        """Stop the process (kill it if it does not stop at once)."""
        if self._conn is not None:
            with contextlib.suppress(BrokenPipeError, OSError):
                self._conn.send(("stop",))
            self._conn.close()
            self._conn = None
        if self._proc is not None:
            self._proc.join(timeout=1.0)
            if self._proc.is_alive():
                self._proc.kill()
                self._proc.join()
            self._proc = None
