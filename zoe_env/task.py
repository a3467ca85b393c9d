"""The driving task: a commanded straight line or arc, its errors, reward, endings and metrics.

Pure Python; no MuJoCo. :class:`DrivingTask` is the one task of both backends (the simulator
and the hardware link): it turns each step's rover reading (and, where the backend has it, the
truth) into the observation's task signals, the reward and its terms, the episode's ending with
its name (``info["failure"]``) and, at the end, the episode's metrics (``info["metrics"]``).

Two paths, each starting at a pose at reset and tangent to its heading: the *observed* path,
anchored at the rover's pose estimate (the odometry frame), gives the heading and cross-track
errors of the observation; the *scored* path, anchored at the true pose where the backend knows
it (else at the estimate), gives the reward, the endings and the metrics: a benchmark scores
what the rover did, not what it believed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Protocol

from zoe_env.interface import RoverState, TaskSignals
from zoe_env.kinematics import into_frame, wrap_angle

__all__ = [
    "FAILURES",
    "ArcPath",
    "BackendFault",
    "DrivingTask",
    "EpisodeRules",
    "PathErrors",
    "Reading",
    "RewardWeights",
    "StepOutcome",
    "Truth",
    "reward_terms",
    "rolled_over",
]

# Every way an episode can end other than completing its path (info["failure"]).
FAILURES = ("rollover", "stuck", "timeout", "left_map", "physics_error", "link_lost")
# The one rollover rule: the chassis' up axis tilted beyond 60° from vertical (cos γ cos β is its
# z component for the paper's R = Rz(α) Rx(β) Ry(γ)). 60° is assumed: far beyond any terrain the
# suite drives (the rougher preset tilts Zoë by 30° at most, measured here) and short of the
# chassis lying on its side.
_ROLLOVER_UP_Z = math.cos(math.radians(60.0))


def rolled_over(roll: float, pitch: float) -> bool:
    """Return whether a chassis at ``roll`` and ``pitch`` (rad) has rolled over (the one rule)."""
    return math.cos(roll) * math.cos(pitch) < _ROLLOVER_UP_Z


@dataclass(frozen=True)
class PathErrors:
    """Where the rover stands against its path."""

    progress: float  # m travelled along the path
    cross_track: float  # m, > 0 = left of the path
    tangent_yaw: float  # rad, the path's direction here
    heading_error: float  # rad, yaw minus the tangent's direction, wrapped


class ArcPath:
    """A path of constant curvature 1/``turn_radius`` (±inf: a straight line) from (x0, y0) along +x.

    ``turn_radius`` > 0 turns left (the centre at y0 + R), as in the paper (R̃ > 0 CCW).
    Progress is unwrapped, so arcs longer than half a turn keep counting.
    """

    def __init__(self, x0: float, y0: float, turn_radius: float) -> None:
        if math.isnan(turn_radius) or turn_radius == 0.0:
            raise ValueError(f"turn_radius must be non-zero (±inf = straight), got {turn_radius!r}")
        self.x0, self.y0 = float(x0), float(y0)
        self.turn_radius = float(turn_radius)
        self.curvature = 0.0 if math.isinf(turn_radius) else 1.0 / turn_radius
        self.reset()

    def reset(self) -> None:
        """Forget the unwrapped progress (start of an episode)."""
        self._unwrapped = 0.0
        self._angle = -math.pi / 2 if self.turn_radius > 0 else math.pi / 2  # seen from the centre

    def errors(self, x: float, y: float, yaw: float) -> PathErrors:
        """Return progress, cross-track and heading error of a rover at (x, y) with ``yaw``."""
        if self.curvature == 0.0:
            return PathErrors(x - self.x0, y - self.y0, 0.0, wrap_angle(yaw))
        r = self.turn_radius
        cx, cy = self.x0, self.y0 + r
        angle = math.atan2(y - cy, x - cx)
        self._unwrapped += wrap_angle(angle - self._angle)
        self._angle = angle
        direction = 1.0 if r > 0 else -1.0
        distance = math.hypot(x - cx, y - cy)
        tangent = angle + direction * math.pi / 2
        progress = abs(r) * self._unwrapped * direction
        cross = direction * (abs(r) - distance)
        return PathErrors(progress, cross, wrap_angle(tangent), wrap_angle(yaw - tangent))


def _errors(path: ArcPath, origin: tuple[float, float, float], x: float, y: float, yaw: float) -> PathErrors:
    """Return ``path``'s errors of a pose, the path starting at ``origin`` (x, y, yaw) along its heading."""
    px, py = into_frame(origin, x, y)
    return path.errors(px, py, yaw - origin[2])


@dataclass(frozen=True)
class RewardWeights:
    """Weights of the reward terms (each term is reported in ``info``; they sum to the reward)."""

    progress: float = 10.0  # per m of progress along the path
    heading: float = 1.0  # per rad of |heading error|, per control step
    cross_track: float = 0.5  # per m of |cross-track error|, per control step
    action_rate: float = 0.05  # per unit² of the change of the scaled action, per control step
    fall: float = 10.0  # once, when the episode ends by rollover or leaving the map

    def __post_init__(self) -> None:
        for name in ("progress", "heading", "cross_track", "action_rate", "fall"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
                raise ValueError(f"episode.reward.{name} must be a finite number, got {value!r}")


def reward_terms(
    weights: RewardWeights,
    progress_delta: float,
    heading_error: float,
    cross_track: float,
    action_change_sq: float,
    fell: bool,
) -> dict[str, float]:
    """Return the reward terms of one control step; the reward is their sum."""
    return {
        "reward_progress": weights.progress * progress_delta,
        "reward_heading": -weights.heading * abs(heading_error),
        "reward_cross_track": -weights.cross_track * abs(cross_track),
        "reward_action_rate": -weights.action_rate * action_change_sq,
        "reward_fall": -weights.fall if fell else 0.0,
    }


@dataclass(frozen=True, slots=True)
class Truth:
    """What the simulator knows and a rover does not: the true pose and what the task ends on.

    ``x``, ``y``, ``yaw`` in the map frame (m, rad); ``power`` the wheels' mechanical power (W).
    """

    x: float
    y: float
    yaw: float
    roll: float
    pitch: float
    on_map: bool
    power: float


class BackendFault(RuntimeError):
    """A backend cannot go on with the episode; ``failure`` names the ending (one of :data:`FAILURES`)."""

    failure = "physics_error"


@dataclass(frozen=True, slots=True)
class Reading:
    """One control step of a backend: the rover's reading and, where the backend has it, the truth."""

    state: RoverState
    truth: Truth | None


@dataclass
class StepOutcome:
    """One step of the task: the observation's signals, the reward, the ending and ``info``."""

    signals: TaskSignals
    reward: float
    terminated: bool
    truncated: bool
    info: dict[str, Any]


@dataclass
class _Episode:
    """The running sums of one episode's metrics."""

    steps: int = 0
    best_progress: float = 0.0
    best_time: float = 0.0
    heading_abs_sum: float = 0.0
    heading_abs_max: float = 0.0
    cross_sq_sum: float = 0.0
    cross_abs_max: float = 0.0
    change_sq_sum: float = 0.0
    energy: float | None = 0.0
    last_action: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0, 0.0])
    errors: PathErrors | None = None


class EpisodeRules(Protocol):
    """What the task reads of an episode's configuration (:class:`zoe_env.config.EpisodeConfig`)."""

    @property
    def length(self) -> float: ...
    @property
    def max_time(self) -> float | None: ...
    @property
    def stuck_time(self) -> float: ...
    @property
    def stuck_distance(self) -> float: ...
    @property
    def reward(self) -> RewardWeights: ...


class DrivingTask:
    """The task of one rover: reset it with the command, then step it with each reading.

    ``dt`` (s) is the control period. The endings, checked in this order each step:
    ``"rollover"`` (terminated; the one rule, :func:`rolled_over`), ``"left_map"`` (terminated; only
    a backend with a map reports it), completion (truncated, no failure: ``episode.length``
    metres along the path), ``"stuck"`` (truncated: no ``episode.stuck_distance`` of progress in
    ``episode.stuck_time`` seconds) and ``"timeout"`` (truncated: ``max_time`` seconds). The
    backends' own endings, ``"physics_error"`` and ``"link_lost"``, come through :meth:`abort`.
    """

    def __init__(self, episode: EpisodeRules, dt: float) -> None:
        if not (math.isfinite(dt) and dt > 0.0):
            raise ValueError(f"dt must be a finite control period > 0 s, got {dt!r}")
        self.episode = episode
        self.weights = episode.reward
        self.dt = float(dt)
        self.speed = 0.0
        self.curvature = 0.0
        self.max_time = math.inf
        self._observed: ArcPath | None = None
        self._scored: ArcPath | None = None
        self._origin = (0.0, 0.0, 0.0)
        self._run = _Episode()

    def reset(self, speed: float, turn_radius: float, state: RoverState, truth: Truth | None) -> StepOutcome:
        """Start an episode commanding ``speed`` (m/s) along ``turn_radius`` (m) from this reading."""
        self.speed = float(speed)
        self._observed = ArcPath(0.0, 0.0, turn_radius)
        self._scored = ArcPath(0.0, 0.0, turn_radius)
        self.curvature = self._observed.curvature
        self._observed_origin = (state.x, state.y, state.yaw)
        self._origin = (truth.x, truth.y, truth.yaw) if truth is not None else self._observed_origin
        given = self.episode.max_time
        self.max_time = (
            2.0 * self.episode.length / max(abs(self.speed), 0.05) + 10.0 if given is None else given
        )
        self._run = _Episode(energy=0.0 if truth is not None else None)
        observed = _errors(self._observed, self._observed_origin, state.x, state.y, state.yaw)
        scored = self._score(state, truth)
        self._run.errors = scored
        self._run.best_progress = scored.progress
        signals = TaskSignals(self.speed, self.curvature, observed.heading_error, observed.cross_track)
        info = self._info(scored, {}, clipped=False, failure=None)
        return StepOutcome(signals, 0.0, False, False, info)

    def _score(self, state: RoverState, truth: Truth | None) -> PathErrors:
        """Return the scored path's errors: of the truth where there is one, else of the estimate."""
        assert self._scored is not None
        if truth is None:
            return _errors(self._scored, self._origin, state.x, state.y, state.yaw)
        return _errors(self._scored, self._origin, truth.x, truth.y, truth.yaw)

    def step(
        self, state: RoverState, truth: Truth | None, scaled_action: list[float], clipped: bool
    ) -> StepOutcome:
        """Advance the task by one control step ending at this reading, after ``scaled_action``."""
        assert self._observed is not None, "DrivingTask.step() before reset()"
        run, ep = self._run, self.episode
        observed = _errors(self._observed, self._observed_origin, state.x, state.y, state.yaw)
        scored = self._score(state, truth)
        previous = run.errors
        assert previous is not None
        run.errors = scored
        run.steps += 1
        time = run.steps * self.dt
        change = sum((a - b) ** 2 for a, b in zip(scaled_action, run.last_action, strict=True))
        run.last_action = list(scaled_action)
        run.change_sq_sum += change
        heading, cross = abs(scored.heading_error), abs(scored.cross_track)
        run.heading_abs_sum += heading
        run.heading_abs_max = max(run.heading_abs_max, heading)
        run.cross_sq_sum += cross * cross
        run.cross_abs_max = max(run.cross_abs_max, cross)
        if truth is not None and run.energy is not None:
            run.energy += truth.power * self.dt
        roll, pitch = (truth.roll, truth.pitch) if truth is not None else (state.roll, state.pitch)
        failure: str | None = None
        terminated = truncated = False
        if rolled_over(roll, pitch):
            failure, terminated = "rollover", True
        elif truth is not None and not truth.on_map:
            failure, terminated = "left_map", True
        elif scored.progress >= ep.length:
            truncated = True
        else:
            if scored.progress >= run.best_progress + ep.stuck_distance:
                run.best_progress, run.best_time = scored.progress, time
            if time - run.best_time >= ep.stuck_time - 1e-9:
                failure, truncated = "stuck", True
            elif time >= self.max_time - 1e-9:
                failure, truncated = "timeout", True
        terms = reward_terms(
            self.weights,
            scored.progress - previous.progress,
            scored.heading_error,
            scored.cross_track,
            change,
            terminated,
        )
        reward = sum(terms.values())
        info = self._info(scored, terms, clipped, failure)
        if terminated or truncated:
            info["metrics"] = self.metrics(failure)
        signals = TaskSignals(self.speed, self.curvature, observed.heading_error, observed.cross_track)
        return StepOutcome(signals, reward, terminated, truncated, info)

    def abort(self, failure: str, reason: str) -> dict[str, Any]:
        """End the episode by a backend's fault (``"physics_error"``, ``"link_lost"``); return ``info``."""
        if failure not in FAILURES:
            raise ValueError(f"failure must be one of {FAILURES}, got {failure!r}")
        terms = reward_terms(self.weights, 0.0, 0.0, 0.0, 0.0, fell=False)
        errors = self._run.errors or PathErrors(0.0, 0.0, 0.0, 0.0)
        info = self._info(errors, terms, clipped=False, failure=failure)
        info[failure] = reason
        info["metrics"] = self.metrics(failure)
        return info

    def _info(
        self, errors: PathErrors, terms: dict[str, float], clipped: bool, failure: str | None
    ) -> dict[str, Any]:
        return {
            **terms,
            "progress": errors.progress,
            "heading_error": errors.heading_error,
            "cross_track_error": errors.cross_track,
            "time": self._run.steps * self.dt,
            "action_clipped": clipped,
            "failure": failure,
        }

    def metrics(self, failure: str | None) -> dict[str, Any]:
        """Return the episode's metrics so far, on the scored path (angles in rad, lengths in m)."""
        run = self._run
        errors = run.errors or PathErrors(0.0, 0.0, 0.0, 0.0)
        n = max(run.steps, 1)
        time = run.steps * self.dt
        progress = errors.progress
        return {
            "completed": failure is None and progress >= self.episode.length,
            "failure": failure,
            "final_heading_error": errors.heading_error,
            "final_cross_track_error": errors.cross_track,
            "mean_abs_heading_error": run.heading_abs_sum / n,
            "max_abs_heading_error": run.heading_abs_max,
            "rms_cross_track_error": math.sqrt(run.cross_sq_sum / n),
            "max_abs_cross_track_error": run.cross_abs_max,
            "progress": progress,
            "time": time,
            "steps": run.steps,
            "mean_speed": progress / time if time > 0.0 else 0.0,
            "energy": run.energy,
            "energy_per_metre": run.energy / progress if run.energy is not None and progress > 0.1 else None,
            # the mean over steps and wheels of the squared change of the scaled action
            "action_smoothness": run.change_sq_sum / (4.0 * n),
        }
