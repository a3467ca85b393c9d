"""Residual RL: a learned correction on top of a baseline controller, as one config and one policy.

* :class:`ResidualConfig` (frozen, validated): the base controller by name, the observation
  track, how a correction combines with the base action and what it costs in training.
* :class:`Residual`: the base policy and the combination; :class:`ResidualAction` (the Gymnasium
  wrapper an agent trains in) and :class:`ResidualPolicy` (a trained agent on the leaderboard or
  over the hardware link) both drive through it, so they act alike by construction.
* :class:`TrainingSeeds`: unseeded resets draw their episode seeds from one range (training).
* :class:`SuiteMix` (``ZoeSuite-v1``): every episode one stratum of a suite, so that training
  meets the distribution the leaderboard scores (on training seeds, never the suite's own).
* With ``critic_truth`` the training env's observation is a Dict: ``"observation"``, what the
  actor sees (the track's observation, the base's action, their history), and ``"truth"``, the
  simulator's privileged values of :data:`TRUTH_FIELDS` for the critic only
  (``zoe_env.sb3_policies.AsymmetricSACPolicy``); a trained agent is given zeros there.

An agent's folder holds ``residual.toml`` (the config), ``model.zip`` (SB3) and, when it
normalised observations, ``vecnormalize.pkl``; ``residual:NAME`` names a shipped agent (a folder
of :func:`agents_dir`) and ``residual:PATH`` any folder.
"""

from __future__ import annotations

import math
import tomllib
from collections import deque
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

from zoe_env import interface
from zoe_env.rollout import summarise

__all__ = [
    "BASES",
    "CONFIG_FILE",
    "MODES",
    "TRUTH_FIELDS",
    "TURN_PATTERN",
    "Residual",
    "ResidualAction",
    "ResidualConfig",
    "ResidualPolicy",
    "SuiteMix",
    "TerrainGate",
    "TrainingSeeds",
    "ValidationSeeds",
    "agents_dir",
    "combine",
    "find_agent",
    "start_at_base",
]

CONFIG_FILE = "residual.toml"
MODEL_FILE = "model.zip"
NORMALIZATION_FILE = "vecnormalize.pkl"
# the baselines a residual may sit on (zoe_env.leaderboard.entries' baselines, at their tuned gains)
BASES = ("kinematic_3d", "heading_pi", "pure_pursuit", "stanley")
# how a correction c combines with the base action b (each clipped to [-1, 1] after):
#   "add":  b + scale x c, four values, one per wheel FL FR RL RR
#   "turn": b x (1 + scale x u x (1, -1, -1, 1)), one value u: a pure turn whose authority
#           follows the base's speed (a positive u turns Zoë right)
MODES = ("add", "turn")
# the training reward: "env", the env's own terms; "score", the leaderboard's per-episode score as a
# potential (ScoreShaping): the undiscounted return is 100 x (score - 1) plus the correction costs,
# against the run's corrections replayed over the base on flat ground; "board", the same against the
# agent's own run on flat ground, as the board scores it: a training episode is the run and then,
# the agent still acting, the same seed's reference run
REWARDS = ("env", "score", "board")
TURN_PATTERN = (1.0, -1.0, -1.0, 1.0)  # FL FR RL RR of a "turn" correction
ALGOS = ("SAC", "TD3", "PPO")
# the keys of an observation with critic_truth: what the actor sees, what only the critic sees
ACTOR_KEY, TRUTH_KEY = "observation", "truth"
# the critic's privileged inputs (ResidualAction with critic_truth), from the simulator's truth
TRUTH_FIELDS = (
    "heading_deviation",  # rad: the true heading error minus the reference run's at equal progress
    "heading_error",  # rad: the true heading error against the commanded path
    "cross_track_error",  # m, true
    "path_left",  # share of the episode's length still to drive, 1 at the start, 0 at the end
    "score_so_far",  # the score the episode would get if it ended now (ScoreShaping's Phi)
    "dh_robot",  # m: the true rise of the robot origin over the last control step
    # what the actor's observation reports (the reading latency_steps old) minus the truth now
    "dh_robot_error",  # m
    "yaw_error",  # rad
    "roll_error",  # rad
    "pitch_error",  # rad
    "axle_roll_error",  # rad
    "steer_error_front",  # rad
    "steer_error_rear",  # rad
    # the episode's randomisation draws (the sensor noise's scale is not kept by the backend)
    "latency_steps",
    "friction_scale",
    "mass_scale",
    "reference_phase",  # 1 in the reference run of a "board" episode, else 0
)
_TURN = np.array(TURN_PATTERN, dtype=np.float32)


@dataclass(frozen=True)
class ResidualConfig:
    """What a residual agent is, beside its weights. Every field is checked on construction.

    ``gate`` > 0 (rad/s) lets the correction act only while the terrain tilts the rover faster
    than that (a 5 s moving average of |Δ axle roll| + |Δ pitch| per second, the rover's own
    encoders and IMU); it shuts again below ``gate_release`` (default: ``gate``).
    """

    base: str = "kinematic_3d"
    track: str = "feedforward"
    algo: str = "SAC"  # the stable-baselines3 algorithm of the agent's model.zip
    mode: str = "add"
    scale: float = 0.1  # of the wheel rate limit (4 rad/s), per wheel
    correction_cost: float = 0.0  # per unit² of the scaled correction, per wheel and step
    correction_rate_cost: float = 0.0  # per unit² of its change from the last step
    gate: float = 0.0
    gate_release: float | None = None
    append_base_action: bool = True  # the agent sees the base action beside the observation
    reward: str = "env"  # one of REWARDS
    # the agent also sees what it saw history_every, 2 x history_every, ... history_frames x
    # history_every control steps ago (copies of the first at an episode's start)
    history_frames: int = 0
    history_every: int = 5
    critic_truth: bool = False  # a Dict observation with the critic's TRUTH_FIELDS (reward "score")

    def __post_init__(self) -> None:
        if self.base not in BASES:
            raise ValueError(f"residual base must be one of {BASES}, got {self.base!r}")
        interface.check_track(self.track)
        if self.algo not in ALGOS:
            raise ValueError(f"residual algo must be one of {ALGOS}, got {self.algo!r}")
        if self.mode not in MODES:
            raise ValueError(f"residual mode must be one of {MODES}, got {self.mode!r}")
        if self.reward not in REWARDS:
            raise ValueError(f"residual reward must be one of {REWARDS}, got {self.reward!r}")
        for name in ("scale", "correction_cost", "correction_rate_cost", "gate"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
                raise ValueError(f"residual {name} must be a finite number, got {value!r}")
            if value < 0 or (name == "scale" and value == 0):
                raise ValueError(
                    f"residual {name} must be {'> 0' if name == 'scale' else '>= 0'}, got {value}"
                )
        release = self.gate if self.gate_release is None else self.gate_release
        if not (isinstance(release, int | float) and 0.0 <= release <= self.gate):
            raise ValueError(f"residual gate_release must be in [0, gate = {self.gate}], got {release!r}")
        for name in ("append_base_action", "critic_truth"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"residual {name} must be true or false, got {getattr(self, name)!r}")
        for name, low in (("history_frames", 0), ("history_every", 1)):
            value = getattr(self, name)
            if isinstance(value, float) and value.is_integer():
                object.__setattr__(self, name, int(value))  # a TOML or YAML number written 5.0
                value = int(value)
            if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= 200:
                raise ValueError(f"residual {name} must be an integer in [{low}, 200], got {value!r}")
        if self.critic_truth and self.reward == "env":
            raise ValueError(
                "residual critic_truth needs reward='score' or 'board': its heading deviation is "
                "taken against the score reward's reference run"
            )

    @classmethod
    def from_dict(cls, values: dict[str, Any], where: str = "residual config") -> ResidualConfig:
        """Return the config of a dict (a TOML table, YAML wrapper kwargs); unknown keys are errors."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ValueError(f"{where}: unknown keys {unknown}; a residual config has {sorted(known)}")
        return cls(**values)

    @classmethod
    def load(cls, folder: str | Path) -> ResidualConfig:
        """Return the config in an agent's folder (``residual.toml``)."""
        path = Path(folder) / CONFIG_FILE
        try:
            table = tomllib.loads(path.read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise FileNotFoundError(f"{path}: an agent's folder holds its {CONFIG_FILE}") from None
        return cls.from_dict(table, str(path))

    def dump(self, folder: str | Path) -> Path:
        """Write the config to ``folder/residual.toml``; return the path."""
        lines = []
        for key, value in asdict(self).items():
            if value is None:
                continue
            if isinstance(value, bool):
                text = "true" if value else "false"
            elif isinstance(value, str):
                text = f'"{value}"'
            elif isinstance(value, int):
                text = str(value)
            else:
                text = repr(float(value))
            lines.append(f"{key} = {text}")
        path = Path(folder) / CONFIG_FILE
        path.write_text("\n".join(lines) + "\n", encoding="utf-8")
        return path

    @property
    def action_size(self) -> int:
        """Return how many values the agent's action has: 1 for "turn", 4 for "add"."""
        return 1 if self.mode == "turn" else 4


def combine(base: Any, wheels: Any, mode: str) -> NDArray[np.float32]:
    """Return ``base`` corrected by the scaled per-wheel ``wheels`` (``mode`` of :data:`MODES`), clipped.

    A zero correction returns the base action itself, bit for bit.
    """
    b = np.asarray(base, dtype=np.float32)
    w = np.asarray(wheels, dtype=np.float32)
    if not np.any(w != 0.0):
        return b.copy()
    combined = b + w if mode == "add" else b * (np.float32(1.0) + w)
    out: NDArray[np.float32] = np.clip(combined, -1.0, 1.0).astype(np.float32)
    return out


def make_base(name: str, track: str, control_period: float = interface.CONTROL_PERIOD) -> Any:
    """Return the named baseline's policy for ``track`` and ``control_period`` (s) (its tuned gains,
    from ``baselines/``)."""
    from zoe_env.leaderboard.entries import load_baseline

    module = load_baseline(name)
    tracks = getattr(module, "TRACKS", interface.TRACKS)
    if track not in tracks:
        raise ValueError(f"the {name} baseline runs on {tracks}, not on the {track} track")
    return module.make_policy(
        interface.observation_space(track), interface.action_space(), control_period=control_period
    )


class TerrainGate:
    """The terrain gate of :class:`ResidualConfig`: a Schmitt trigger on a moving average of how fast
    the terrain tilts the rover (|Δ axle roll| + |Δ pitch| per second, on the rover's own sensors).

    It opens when the level reaches ``threshold`` (rad/s) and shuts below ``release``; it starts
    every episode shut (:meth:`reset`).
    """

    TIME_CONSTANT = 5.0  # s; assumed: long against one obstacle (a ramp takes 11 s at 0.15 m/s)

    def __init__(self, threshold: float, release: float, dt: float, track: str) -> None:
        self.threshold, self.release, self.dt = threshold, release, dt
        self._roll = interface.field_slice("axle_roll", track).start
        self._pitch = interface.field_slice("pitch", track).start
        self.reset()

    def reset(self) -> None:
        """Shut the gate and forget the last observation (an episode's start)."""
        self.level, self.open = 0.0, False
        self._last: tuple[float, float] | None = None

    def update(self, obs: NDArray[np.float64]) -> bool:
        """Take the next observation (of this gate's track); return whether the gate is open."""
        now = (float(obs[self._roll]), float(obs[self._pitch]))
        if self._last is not None:
            rate = (abs(now[0] - self._last[0]) + abs(now[1] - self._last[1])) / self.dt
            self.level += (self.dt / self.TIME_CONSTANT) * (rate - self.level)
        self._last = now
        self.open = self.level >= (self.release if self.open else self.threshold)
        return self.open


class Residual:
    """A residual's base policy and its combination, stepped once per control step.

    :meth:`start` (at an episode's first observation) and :meth:`next` (at every later one)
    return what the agent sees; :meth:`act` turns the agent's correction into the env's action.
    A zero correction (or a shut gate) gives the base action itself, bit for bit.
    """

    def __init__(self, config: ResidualConfig, dt: float = interface.CONTROL_PERIOD) -> None:
        self.config = config
        self.authority = 1.0  # the factor on the correction's scale, in [0, 1]: ramped in training only
        self.base = make_base(config.base, config.track, dt)
        self.gate = (
            TerrainGate(
                config.gate,
                config.gate if config.gate_release is None else config.gate_release,
                dt,
                config.track,
            )
            if config.gate > 0.0
            else None
        )
        self.base_action = np.zeros(4, dtype=np.float32)
        self.last_wheels = np.zeros(4)
        self._past: deque[NDArray[np.float64]] = deque(maxlen=config.history_frames * config.history_every)

    def actor_space(self, inner: gym.spaces.Box) -> gym.spaces.Box:
        """Return what the agent's actor sees, for the env's ``inner`` observation space."""
        low, high = inner.low, inner.high
        if self.config.append_base_action:
            low, high = np.concatenate([low, -np.ones(4)]), np.concatenate([high, np.ones(4)])
        frames = 1 + self.config.history_frames
        return gym.spaces.Box(np.tile(low, frames), np.tile(high, frames), dtype=np.float64)

    def observation_space(self, inner: gym.spaces.Box) -> gym.spaces.Space[Any]:
        """Return the agent's observation space for the env's ``inner`` one (a Dict with
        ``critic_truth``: the actor's part and the critic's truth)."""
        actor = self.actor_space(inner)
        if not self.config.critic_truth:
            return actor
        truth = gym.spaces.Box(-np.inf, np.inf, shape=(len(TRUTH_FIELDS),), dtype=np.float64)
        return gym.spaces.Dict({ACTOR_KEY: actor, TRUTH_KEY: truth})

    def model_input(self, seen: NDArray[np.float64], truth: NDArray[np.float64] | None = None) -> Any:
        """Return the model's observation of what the actor sees: with ``critic_truth`` a Dict whose
        truth is ``truth`` (zeros when there is none, as for a trained agent: its actor ignores it)."""
        if not self.config.critic_truth:
            return seen
        return {ACTOR_KEY: seen, TRUTH_KEY: np.zeros(len(TRUTH_FIELDS)) if truth is None else truth}

    def _see(self, obs: Any, start: bool) -> NDArray[np.float64]:
        o = np.array(obs, dtype=np.float64).reshape(-1)  # a copy: the history keeps it
        action, _ = self.base.predict(o, episode_start=np.array([start]), deterministic=True)
        self.base_action = np.asarray(action, dtype=np.float32).reshape(4)
        if self.gate is not None:
            if start:
                self.gate.reset()
            self.gate.update(o)
        now = o
        if self.config.append_base_action:
            now = np.concatenate([o, self.base_action.astype(np.float64)])
        frames, every = self.config.history_frames, self.config.history_every
        if frames == 0:
            return now
        if start or not self._past:  # an episode's first step (or a caller that never said so)
            self._past.clear()
            self._past.extend([now] * (frames * every))
        past = list(self._past)  # the oldest first; its last is the step before this one
        out = np.concatenate([now, *(past[-every * k] for k in range(1, frames + 1))])
        self._past.append(now)
        return out

    def start(self, obs: Any) -> NDArray[np.float64]:
        """Take an episode's first observation; return the agent's."""
        self.last_wheels = np.zeros(4)
        return self._see(obs, True)

    def next(self, obs: Any) -> NDArray[np.float64]:
        """Take the next observation of the episode; return the agent's."""
        return self._see(obs, False)

    def wheels(self, correction: Any) -> NDArray[np.float32]:
        """Return the scaled correction on each wheel (zero while the gate is shut)."""
        c = np.asarray(correction, dtype=np.float32).reshape(-1)
        if c.shape != (self.config.action_size,):
            raise ValueError(
                f"the residual action must have shape ({self.config.action_size},), got {c.shape}"
            )
        if not np.all(np.isfinite(c)):
            raise ValueError(f"the residual action must be finite, got {c.tolist()}")
        if self.gate is not None and not self.gate.open:
            return np.zeros(4, dtype=np.float32)
        spread = c * _TURN if self.config.mode == "turn" else c
        scale = np.float32(self.config.scale * self.authority)
        out: NDArray[np.float32] = (scale * np.clip(spread, -1.0, 1.0)).astype(np.float32)
        return out

    def act(self, correction: Any) -> NDArray[np.float32]:
        """Return the env's action for the agent's ``correction`` in [-1, 1]."""
        return combine(self.base_action, self.wheels(correction), self.config.mode)

    def cost(self, correction: Any) -> tuple[float, float]:
        """Return (correction cost, correction-rate cost) of one step, both <= 0; remembers it."""
        w = self.wheels(correction).astype(np.float64)
        cfg = self.config
        magnitude = -cfg.correction_cost * float(np.sum(w**2))
        rate = -cfg.correction_rate_cost * float(np.sum((w - self.last_wheels) ** 2))
        self.last_wheels = w
        return magnitude, rate


class ScoreShaping:
    """The leaderboard's per-episode score as a training reward, by potential.

    Phi_t is the score (0..1, the suite's rule) the episode would get if it ended at step t: the
    heading error's deviation from the same seed's reference run at equal progress and, on the
    path-following track, the RMS cross-track error so far. Until the last step the reference is
    the base's own (driven at reset, in a copy of the env with the terrain removed). At the last
    step Phi is the leaderboard's score of the run against a reference in which the episode's
    corrections are replayed, step by step, over the base on the same flat ground (a failed run
    or reference: the failure score): the board's reference is the agent's own closed loop,
    which a training step cannot run, and a correction that would turn the rover as much on flat
    ground (a bias, noise) cancels there as it does on the board (the replay stops at the run's
    length; zero after it). The reward of a step is ``POINTS`` x (Phi_t - Phi_t-1), so an
    episode's undiscounted return is 100 x (that score - 1): the board's score exactly for the
    base, and near it for corrections that do not depend on what the agent sees.

    Not exact: a closed-loop agent's own reference run is not the replay (for trained agents the
    gap is large: ``agents/reference_gap.py``, results in ``agents/README.md``); the
    return an algorithm discounts (SAC's gamma 0.98: 2.5 s) weighs the interim Phi against the
    base's reference far more than the last step; and an episode cut by an outer wrapper (no
    ``info["metrics"]``) ends on the interim Phi.

    ``reward="board"`` (``paired``) makes the last step exact: the episode is the run and then
    the same seed's reference run, the agent acting in both as it does on the board. In the
    reference run Phi is taken against the agent's own run at equal progress, and its last step
    is the board's score of the pair; a run that fails ends the episode on the failure score.
    """

    POINTS = 100.0

    def __init__(self, env: gym.Env[Any, Any], config: ResidualConfig, dt: float) -> None:
        from zoe_env.leaderboard.suite import load_suite

        self.rule = load_suite().rule  # the default suite's: the score the board gives
        self.track = config.track
        self.paired = config.reward == "board"  # the agent drives the reference run itself
        self.in_reference = False  # in the reference run of a paired episode
        self._run: dict[str, Any] | None = None  # the paired episode's run, once it has ended
        self.residual = Residual(config, dt)  # its own base (and gate) for the reference runs
        self._references: dict[int, Any] = {}  # per simulated env: a fresh env of its configuration
        self.reference_env: Any = self._reference_env(simulated(env))
        self._seed = 0
        self._ref_progress = np.zeros(1)
        self._ref_heading = np.zeros(1)
        self._corrections: list[NDArray[np.float32]] = []
        self.phi = 1.0
        self._xte_sq, self._steps = 0.0, 0

    def _summary(self, metrics: dict[str, Any], reference: bool) -> dict[str, Any]:
        """Return the episode's summary (``rollout.summarise``) of a task's ``info["metrics"]``, as a dict."""
        return summarise(self._seed, metrics, 0.0, reference, None).as_dict()

    def replay(
        self, corrections: list[NDArray[np.float32]]
    ) -> tuple[list[float], list[float], dict[str, Any]]:
        """Drive the episode's reference run with ``corrections`` replayed over the base (then none):
        the ``reward="score"`` reference. Return its progress and heading error at each step and its
        summary (``rollout.summarise``, as a dict)."""
        env, r = self.reference_env, self.residual
        obs, info = env.reset(seed=self._seed, options={"reference": True})
        r.start(obs)
        zero = np.zeros(r.config.action_size, dtype=np.float32)
        progress, heading = [float(info["progress"])], [float(info["heading_error"])]
        k = 0
        while True:
            correction = corrections[k] if k < len(corrections) else zero
            obs, _, terminated, truncated, info = env.step(r.act(correction))
            r.next(obs)
            k += 1
            progress.append(float(info["progress"]))
            heading.append(float(info["heading_error"]))
            if terminated or truncated:
                break
        return progress, heading, self._summary(info["metrics"], True)

    def _reference_env(self, sim: Any) -> Any:
        import pickle

        if id(sim) not in self._references:  # ZoeEnv pickles as its constructor's arguments
            self._references[id(sim)] = pickle.loads(pickle.dumps(sim))
        return self._references[id(sim)]

    def start(self, episode_seed: int, sim: Any = None) -> None:
        """Drive the base through ``episode_seed``'s reference run (in a copy of ``sim``, the ZoeEnv
        of the episode, by default the first's); the next episode is that seed's."""
        if sim is not None:
            self.reference_env = self._reference_env(sim)
        self._seed = int(episode_seed)
        progress, heading, _ = self.replay([])
        self._ref_progress = np.maximum.accumulate(np.asarray(progress))
        self._ref_heading = np.asarray(heading)
        self._corrections = []
        self.phi, self._xte_sq, self._steps = 1.0, 0.0, 0
        self.in_reference, self._run = False, None
        self._run_progress: list[float] = []
        self._run_heading: list[float] = []

    def begin_run(self, info: dict[str, Any]) -> None:
        """Note the run's state at reset (its ``info``): the first point of its heading by progress."""
        self._run_progress, self._run_heading = [float(info["progress"])], [float(info["heading_error"])]

    def to_reference(self, metrics: dict[str, Any]) -> None:
        """End the run of a paired episode (its ``info["metrics"]``): from now on the steps are
        its reference run's, and each is taken against the run at equal progress."""
        self._run = self._summary(metrics, False)
        self._ref_progress = np.maximum.accumulate(np.asarray(self._run_progress))
        self._ref_heading = np.asarray(self._run_heading)
        self.in_reference = True

    def deviation(self, info: dict[str, Any]) -> float:
        """Return the step's true heading error minus the other run's at equal progress (rad): the
        base's reference run's, or in a paired episode's reference run the agent's own run's."""
        ref = float(np.interp(float(info["progress"]), self._ref_progress, self._ref_heading))
        return float(info["heading_error"]) - ref

    def _score(self, heading_error: float, rms: float) -> float:
        """Return the score of the episode were it to end here: the potential of a step's reward."""
        from zoe_env.leaderboard.scoring import episode_score

        return episode_score(self.rule, self.track, math.degrees(heading_error), rms)

    def reward(self, correction: Any, info: dict[str, Any], done: bool) -> float:
        """Return the reward of the step that applied ``correction`` and returned ``info``.

        In a paired episode the run's last step (``done``, the run completed) is not the episode's:
        its Phi is the interim one, and :meth:`to_reference` follows.
        """
        from zoe_env.leaderboard.scoring import score_episode

        if self.in_reference:  # a paired episode's reference run, against the agent's own run
            assert self._run is not None
            if done and "metrics" in info:
                phi = score_episode(
                    self.rule, self.track, self._run, self._summary(info["metrics"], True)
                ).score
            else:
                phi = self._score(abs(self.deviation(info)), float(self._run["rms_cross_track_m"]))
            reward = self.POINTS * (phi - self.phi)
            self.phi = phi
            return reward
        self._corrections.append(np.array(correction, dtype=np.float32).reshape(-1))
        self._xte_sq += float(info["cross_track_error"]) ** 2
        self._steps += 1
        if self.paired:
            self._run_progress.append(float(info["progress"]))
            self._run_heading.append(float(info["heading_error"]))
        if done and "metrics" in info and not (self.paired and info["metrics"]["completed"]):
            run = self._summary(info["metrics"], False)
            # paired, the run failed: the board scores the failure, whatever its reference
            reference = run if self.paired else self.replay(self._corrections)[2]
            phi = score_episode(self.rule, self.track, run, reference).score
        else:
            phi = self._score(abs(self.deviation(info)), math.sqrt(self._xte_sq / self._steps))
        reward = self.POINTS * (phi - self.phi)
        self.phi = phi
        return reward


class ResidualAction(
    gym.Wrapper[NDArray[np.float64], NDArray[np.float32], NDArray[np.float64], NDArray[np.float32]],
    gym.utils.RecordConstructorArgs,
):
    """The env an agent trains in: its action is a correction to ``base``'s (see :class:`ResidualConfig`).

    Keyword arguments are :class:`ResidualConfig`'s fields (``track`` is the env's own), so that
    rl-baselines3-zoo's ``env_wrapper`` can build it from YAML. The reward is the env's plus the
    correction costs (``info["reward_correction"]``, ``info["reward_correction_rate"]``);
    ``info["base_action"]`` is the base's action of the step. With ``reward="score"`` the env's
    reward is replaced by :class:`ScoreShaping`'s (the env's own is ``info["reward_env"]``).
    With ``critic_truth`` the observation is a Dict (:meth:`Residual.observation_space`) whose
    ``"truth"`` holds :data:`TRUTH_FIELDS` of the step, from the simulator.
    """

    def __init__(self, env: gym.Env[Any, Any], **config: Any) -> None:
        gym.utils.RecordConstructorArgs.__init__(self, **config)
        super().__init__(env)
        track = getattr(env.unwrapped, "track", interface.DEFAULT_TRACK)
        if config.get("track", track) != track:
            raise ValueError(f"the residual's track {config['track']!r} is not the env's ({track!r})")
        self.config = ResidualConfig.from_dict({**config, "track": track}, "ResidualAction")
        if self.config.reward == "board":
            _check_pass_through(env)
        if self.config.reward != "env":
            simulated(env)  # raises unless the episodes are simulated: it runs their reference runs
        self.residual = Residual(self.config, float(getattr(env.unwrapped, "dt", interface.CONTROL_PERIOD)))
        inner = env.observation_space
        assert isinstance(inner, gym.spaces.Box)
        self.observation_space = self.residual.observation_space(inner)
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(self.config.action_size,), dtype=np.float32)
        self.shaping = (
            ScoreShaping(env, self.config, float(getattr(env.unwrapped, "dt", interface.CONTROL_PERIOD)))
            if self.config.reward != "env"
            else None
        )

    def set_authority(self, authority: float) -> None:
        """Set the factor in [0, 1] on the correction's scale (``sb3_callbacks.AuthoritySchedule``)."""
        if (
            isinstance(authority, bool)
            or not isinstance(authority, int | float)
            or not 0.0 <= authority <= 1.0
        ):
            raise ValueError(f"the residual's authority must be a number in [0, 1], got {authority!r}")
        self.residual.authority = float(authority)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[NDArray[np.float64], dict[str, Any]]:
        obs, info = self.env.reset(seed=seed, options=options)
        if self.shaping is not None:
            if (options or {}).get("reference"):
                raise ValueError(
                    f"a residual env with reward={self.config.reward!r} runs its reference runs itself"
                )
            sim = simulated(self.env)
            self.shaping.start(int(sim.episode_seed), sim)
            if self.shaping.paired:
                self.shaping.begin_run(info)
        return self._observe(self.residual.start(obs), info), info

    def _observe(self, seen: NDArray[np.float64], info: dict[str, Any]) -> Any:
        """Return the agent's observation: what it sees and, with ``critic_truth``, the step's truth."""
        if not self.config.critic_truth:
            return seen
        return self.residual.model_input(seen, self.truth(info))

    def truth(self, info: dict[str, Any]) -> NDArray[np.float64]:
        """Return the critic's :data:`TRUTH_FIELDS` of the step that returned ``info``."""
        assert self.shaping is not None  # critic_truth needs the score reward (ResidualConfig)
        from zoe_env.kinematics import wrap_angle

        sim = simulated(self.env)
        backend = sim.backend
        true = backend.sensors.truth()  # the truth now (odometry frame); truth_info()'s "estimate"
        seen = backend.last.state  # what the observation reports: latency_steps readings old
        length = float(sim.config.episode.length)
        values = (
            self.shaping.deviation(info),
            float(info["heading_error"]),
            float(info["cross_track_error"]),
            min(1.0, max(0.0, 1.0 - float(info["progress"]) / length)),
            self.shaping.phi,
            true["dh_robot"],
            seen.dh_robot - true["dh_robot"],
            wrap_angle(seen.yaw - true["yaw"]),
            seen.roll - true["roll"],
            seen.pitch - true["pitch"],
            seen.axle_roll - true["axle_roll"],
            seen.steer[0] - true["steer"][0],
            seen.steer[1] - true["steer"][1],
            float(backend.latency),
            backend.sim.friction_scale,
            backend.sim.mass_scale,
            float(self.shaping.in_reference),
        )
        return np.array(values, dtype=np.float64)

    def step(
        self, action: NDArray[np.float32]
    ) -> tuple[NDArray[np.float64], SupportsFloat, bool, bool, dict[str, Any]]:
        combined = self.residual.act(action)
        base = self.residual.base_action.copy()
        magnitude, rate = self.residual.cost(action)
        obs, reward, terminated, truncated, info = self.env.step(combined)
        if self.shaping is not None:
            info["reward_env"] = float(reward)
            reward = self.shaping.reward(action, info, terminated or truncated)
        info["base_action"] = base
        info["reward_correction"], info["reward_correction_rate"] = magnitude, rate
        if self.residual.gate is not None:
            info["gate_open"] = self.residual.gate.open
        shaping = self.shaping
        if (
            shaping is not None
            and shaping.paired
            and not shaping.in_reference
            and (terminated or truncated)
            and info.get("metrics", {}).get("completed")
        ):
            # a paired episode goes on: the same seed's reference run, the agent still acting (the
            # simulated env itself is reset: the wrappers between would draw another seed)
            shaping.to_reference(info["metrics"])
            sim = simulated(self.env)
            obs, start = sim.reset(seed=int(sim.episode_seed), options={"reference": True})
            info["reference_run"] = start  # the reference run's reset info; the step is the run's last
            seen = self._observe(self.residual.start(obs), start)
            return seen, float(reward) + magnitude + rate, False, False, info
        seen = self._observe(self.residual.next(obs), info)
        return seen, float(reward) + magnitude + rate, terminated, truncated, info


def _check_pass_through(env: gym.Env[Any, Any]) -> None:
    """Refuse a wrapper under a reward="board" env that a reference run's reset would bypass."""
    from gymnasium.wrappers import OrderEnforcing, PassiveEnvChecker

    passing = (OrderEnforcing, PassiveEnvChecker, TrainingSeeds, ValidationSeeds)
    inner: Any = env
    while isinstance(inner, gym.Wrapper):
        if not isinstance(inner, passing):
            raise ValueError(
                f"reward='board' resets the simulated env itself for each reference run, which the "
                f"wrapper {type(inner).__name__} under it would not see: put it outside ResidualAction "
                f"(allowed under it: {', '.join(w.__name__ for w in passing)})"
            )
        inner = inner.env


def simulated(env: gym.Env[Any, Any]) -> Any:
    """Return the ZoeEnv that runs ``env``'s episode under way (a :class:`SuiteMix`'s active one)."""
    from zoe_env.env import ZoeEnv

    inner = env.unwrapped
    inner = getattr(inner, "active", inner) if isinstance(inner, SuiteMix) else inner
    if not isinstance(inner, ZoeEnv):
        raise ValueError(
            f"reward='score' and critic_truth need a simulated ZoeEnv (or ZoeSuite-v1), not "
            f"{type(inner).__name__}: they run the episode's reference runs and read its truth"
        )
    return inner


class SuiteMix(gym.Env[NDArray[np.float64], NDArray[np.float32]]):
    """Every episode one stratum of ``suite`` and one of its cases, on the episode seed given to
    :meth:`reset`, as the board weighs them: the stratum is the seed's remainder modulo the count
    of strata (equal weights; any run of consecutive seeds, such as the validation episodes, meets
    every stratum), the case is drawn from the seed in proportion to its scored seeds (the board
    pools a stratum's episodes). The env id and kwargs are those the leaderboard runs the case
    with. An unseeded reset draws its seed from the training range; ``TrainingSeeds`` does the
    same. ``active`` is the ZoeEnv of the episode under way; one is built per case, at its first
    episode. ``info["stratum"]`` and ``info["case"]`` name the draw.
    """

    metadata = {"render_modes": []}  # noqa: RUF012

    def __init__(self, track: str = interface.DEFAULT_TRACK, suite: str | None = None) -> None:
        from zoe_env.leaderboard.suite import load_suite

        interface.check_track(track)
        self.track = track
        self.suite = load_suite() if suite is None else load_suite(suite)
        self.strata = [[(st.name, case) for case in st.cases] for st in self.suite.strata.values()]
        self.weights = [
            np.array([len(case.seeds) for _, case in cases], dtype=float) for cases in self.strata
        ]
        self.observation_space = interface.observation_space(track)  # type: ignore[assignment]
        self.action_space = interface.action_space()  # type: ignore[assignment]
        self._envs: dict[tuple[str, str], Any] = {}
        self.active: Any = self._env(*self.strata[0][0])
        self.dt = float(self.active.dt)

    def _env(self, stratum: str, case: Any) -> Any:
        key = (stratum, case.name)
        if key not in self._envs:
            env: Any = gym.make(case.env_id, track=self.track, **case.kwargs).unwrapped
            if getattr(self, "dt", env.dt) != env.dt:
                raise ValueError(f"{stratum}/{case.name} runs at {1 / env.dt:g} Hz, not {1 / self.dt:g}")
            self._envs[key] = env
        return self._envs[key]

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[NDArray[np.float64], dict[str, Any]]:
        from zoe_env.leaderboard.suite import SEED_RANGES

        super().reset(seed=seed)
        training = SEED_RANGES["training"]
        episode = (
            int(seed) if seed is not None else int(self.np_random.integers(training.start, training.stop))
        )
        h = episode % len(self.strata)
        cases, weights = self.strata[h], self.weights[h]
        pick = np.random.default_rng([episode, 0x5EED]).choice(len(cases), p=weights / weights.sum())
        stratum, case = cases[int(pick)]
        self.active = self._env(stratum, case)
        obs, info = self.active.reset(seed=episode, options=options)
        return obs, {**info, "stratum": stratum, "case": case.name}

    def step(
        self, action: NDArray[np.float32]
    ) -> tuple[NDArray[np.float64], SupportsFloat, bool, bool, dict[str, Any]]:
        out: tuple[NDArray[np.float64], SupportsFloat, bool, bool, dict[str, Any]] = self.active.step(action)
        return out

    def close(self) -> None:
        for env in self._envs.values():
            env.close()


class TrainingSeeds(gym.Wrapper[Any, Any, Any, Any], gym.utils.RecordConstructorArgs):
    """Draw every unseeded reset's episode seed from ``[low, high]`` (the training range by default).

    A Gymnasium env drawing its own episode seeds could meet any seed, the leaderboard's included;
    behind this wrapper a training run meets only its range. A seed given to ``reset`` seeds the
    draw, so a vector env's ``seed`` still makes a run reproducible.
    """

    def __init__(self, env: gym.Env[Any, Any], low: int | None = None, high: int | None = None) -> None:
        from zoe_env.leaderboard.suite import SEED_RANGES, seed_purpose

        training = SEED_RANGES["training"]
        low = training.start if low is None else low
        high = training.stop - 1 if high is None else high
        gym.utils.RecordConstructorArgs.__init__(self, low=low, high=high)
        super().__init__(env)

        if not (0 <= low <= high) or seed_purpose(low) != seed_purpose(high):
            raise ValueError(f"[{low}, {high}] must be an ordered range within one seed purpose")
        self.low, self.high = int(low), int(high)
        self._rng = np.random.default_rng()

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> Any:
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        episode = int(self._rng.integers(self.low, self.high + 1))
        return self.env.reset(seed=episode, options=options)


class ValidationSeeds(gym.Wrapper[Any, Any, Any, Any], gym.utils.RecordConstructorArgs):
    """Take every reset's episode seed from ``seeds`` in turn; a seeded reset starts them over.

    So a vector env's auto-resets replay the same validation episodes at every evaluation.
    """

    def __init__(self, env: gym.Env[Any, Any], seeds: tuple[int, ...]) -> None:
        gym.utils.RecordConstructorArgs.__init__(self, seeds=tuple(seeds))
        super().__init__(env)
        if not seeds:
            raise ValueError("ValidationSeeds needs at least one seed")
        self.seeds = tuple(int(s) for s in seeds)
        self._next = 0

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> Any:
        if seed is not None:
            self._next = 0
        episode = self.seeds[self._next % len(self.seeds)]
        self._next += 1
        return self.env.reset(seed=episode, options=options)


class ResidualPolicy:
    """A trained residual agent as a policy (SB3's ``predict``): its base, its model, its statistics.

    The leaderboard and ``ZoeHardwareEnv`` run it as any policy; it drives through the same
    :class:`Residual` as training did.
    """

    def __init__(
        self, config: ResidualConfig, model: Any, stats: Any = None, dt: float = interface.CONTROL_PERIOD
    ) -> None:
        self.config, self.model, self.stats = config, model, stats
        self.residual = Residual(config, dt)
        # zeros in the truth's place, of the size the model was trained with (its actor ignores them)
        space = getattr(model, "observation_space", None)
        self._no_truth: NDArray[np.float64] | None = None
        if config.critic_truth and isinstance(space, gym.spaces.Dict):
            self._no_truth = np.zeros(int(np.prod(space[TRUTH_KEY].shape or (len(TRUTH_FIELDS),))))

    @classmethod
    def load(cls, folder: str | Path, dt: float = interface.CONTROL_PERIOD) -> ResidualPolicy:
        """Return the agent in ``folder`` (``residual.toml``, ``model.zip``, ``vecnormalize.pkl``)."""
        import pickle

        import stable_baselines3

        folder = Path(folder)
        config = ResidualConfig.load(folder)
        try:
            model = getattr(stable_baselines3, config.algo).load(str(folder / MODEL_FILE), device="cpu")
        except FileNotFoundError:
            raise FileNotFoundError(f"{folder / MODEL_FILE}: the agent's model is missing") from None
        if config.critic_truth:
            # zoe_env.sb3_policies.ActorView says which key it reads (that module sits above this one)
            extractor = getattr(model.policy.actor, "features_extractor", None)
            if getattr(extractor, "reads_only", None) != ACTOR_KEY:
                raise ValueError(
                    f"{folder}: a critic_truth agent's actor must read its observation only "
                    f"(zoe_env.sb3_policies.AsymmetricSACPolicy), not {type(model.policy).__name__}'s: "
                    "trained on the truth, it would act on zeros in its place"
                )
        stats = None
        stats_path = folder / NORMALIZATION_FILE
        if stats_path.is_file():
            with stats_path.open("rb") as fh:
                stats = pickle.load(fh)  # SB3's own format (VecNormalize.save), the agent's own file
            stats.training = False
        return cls(config, model, stats, dt)

    def predict(
        self, observation: Any, state: Any = None, episode_start: Any = None, deterministic: bool = True
    ) -> tuple[NDArray[np.float32], None]:
        start = episode_start is not None and bool(np.any(episode_start))
        seen = self.residual.start(observation) if start else self.residual.next(observation)
        x = self.residual.model_input(seen, self._no_truth)
        x = x if self.stats is None else self.stats.normalize_obs(x)
        correction, _ = self.model.predict(x, deterministic=deterministic)
        return self.residual.act(correction), None


def _last_linear(module: Any) -> Any:
    """Return the last ``torch.nn.Linear`` of ``module`` (itself, or the last of its children)."""
    import torch

    found = [m for m in module.modules() if isinstance(m, torch.nn.Linear)]
    if not found:
        raise ValueError(f"{type(module).__name__} has no linear layer to zero")
    return found[-1]


def start_at_base(model: Any) -> Any:
    """Zero the output layer of an SB3 model's actor, so that its deterministic correction is 0.

    An agent so initialised acts as its base, bit for bit (tanh(0) and the action space's
    unscaling both give exactly 0); training moves it off zero. Works for SAC and TD3 (the
    actor's mean head, and TD3's target actor) and PPO (the action net); returns ``model``.
    """
    import torch

    policy = model.policy
    heads = []
    if hasattr(policy, "actor"):  # SAC, TD3
        heads.append(_last_linear(policy.actor.mu))
    elif hasattr(policy, "action_net"):  # PPO, A2C
        heads.append(_last_linear(policy.action_net))
    else:
        raise ValueError(f"start_at_base: no actor head found in {type(policy).__name__}")
    with torch.no_grad():
        for head in heads:
            head.weight.zero_()
            head.bias.zero_()
    if getattr(policy, "actor_target", None) is not None:
        policy.actor_target.load_state_dict(policy.actor.state_dict())
    model.zoe_started_at_base = True  # saved with the model: a loaded agent is not zeroed again
    return model


def agents_dir() -> Path:
    """Return the folder of the shipped agents: inside the installed package, or the checkout's."""
    here = Path(__file__).resolve().parent
    for candidate in (here / "agents", here.parent / "agents"):
        if candidate.is_dir() and (candidate / "hyperparams").is_dir():
            return candidate
    raise FileNotFoundError(f"the shipped agents were not found next to {here}; reinstall zoe-env")


def find_agent(name_or_path: str) -> Path:
    """Return the folder of ``residual:NAME`` (a shipped agent) or ``residual:PATH`` (any folder)."""
    path = Path(name_or_path)
    if (path / CONFIG_FILE).is_file():
        return path.resolve()
    if "/" not in name_or_path and "\\" not in name_or_path:
        shipped = agents_dir() / name_or_path
        if (shipped / CONFIG_FILE).is_file():
            return shipped
        names = sorted(p.name for p in agents_dir().iterdir() if (p / CONFIG_FILE).is_file())
        raise ValueError(f"no shipped agent {name_or_path!r}; shipped: {names or 'none'}")
    raise ValueError(f"{name_or_path}: not an agent's folder (it holds no {CONFIG_FILE})")
