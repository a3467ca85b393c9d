"""The env's configuration groups: frozen, self-validating dataclasses, each also accepted as a dict.

Pure Python; no MuJoCo. ``ZoeEnv`` takes one value per group: ``terrain``, ``command``,
``sensing`` (:class:`zoe_env.sensors.SensingConfig`, also a profile name), ``randomisation``,
``episode``, plus ``track``. A registered id names a :data:`PRESETS` entry; a dict given for a
group is merged over the preset's dict for that group, a dataclass replaces it.
:func:`resolve` returns the fully resolved configuration without building the simulator, so that a
suite can hash exactly what its strata run.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field, fields, is_dataclass
from typing import Any, TypeVar

import numpy as np

from zoe_env import terrain as terrain_mod
from zoe_env.geometry import ZOE
from zoe_env.interface import CONTROL_RATE, DEFAULT_TRACK, check_track
from zoe_env.sensors import SensingConfig, sensing_config
from zoe_env.task import RewardWeights

__all__ = [
    "PRESETS",
    "CommandConfig",
    "EnvConfig",
    "EpisodeConfig",
    "EpisodeStreams",
    "RandomisationConfig",
    "config_group",
    "episode_streams",
    "resolve",
]

T = TypeVar("T")


def _number(group: str, name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ValueError(f"{group}.{name} must be a number, got {value!r}")
    number = float(value)
    if not math.isfinite(number):
        raise ValueError(f"{group}.{name} must be finite, got {value!r}")
    return number


def _pair(
    group: str,
    name: str,
    value: Any,
    low_bound: float = 0.0,
    high_bound: float = math.inf,
    open_low: bool = True,
) -> tuple[float, float] | None:
    """Return ``value`` as a finite (low, high) pair with low_bound (<)<= low <= high <= high_bound."""
    if value is None:
        return None
    try:
        low, high = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ValueError(f"{group}.{name} must be a (low, high) pair, got {value!r}") from None
    above = low > low_bound if open_low else low >= low_bound
    if not (math.isfinite(low) and math.isfinite(high) and above and low <= high <= high_bound):
        lower = f"{low_bound:.3g} <" if open_low else f"{low_bound:.3g} <="
        upper = "" if math.isinf(high_bound) else f" <= {high_bound:.3g}"
        raise ValueError(f"{group}.{name} must satisfy {lower} low <= high{upper}, got {value!r}")
    return low, high


@dataclass(frozen=True)
class CommandConfig:
    """What the rover is commanded: a body-centre speed along a straight line or an arc.

    ``speed_range`` and ``curvature_range`` draw a command per episode (replacing ``speed`` and
    ``turn_radius``); ``both_ways`` turns a drawn arc left or right with equal chance.
    """

    speed: float = 0.5  # Ṽ, m/s (the paper: 0.5 on rough terrain, 0.15 on the ramp)
    turn_radius: float = math.inf  # R̃, m; > 0 left, ±inf straight
    speed_range: tuple[float, float] | None = None  # m/s
    curvature_range: tuple[float, float] | None = None  # 1/m
    both_ways: bool = False

    def __post_init__(self) -> None:
        speed = _number("command", "speed", self.speed)
        if abs(speed) > ZOE.wheel_speed_limit:
            raise ValueError(
                f"command.speed must be within ±{ZOE.wheel_speed_limit:.2f} m/s (the wheel limit), "
                f"got {self.speed!r}"
            )
        radius = self.turn_radius
        if isinstance(radius, bool) or not isinstance(radius, int | float):
            raise ValueError(f"command.turn_radius must be a number, got {radius!r}")
        if math.isnan(radius) or radius == 0.0 or abs(radius) < 0.5 * ZOE.length:
            raise ValueError(
                f"command.turn_radius must be ±inf or |R| >= L/2 = {0.5 * ZOE.length} m (the steer limit), "
                f"got {radius!r}"
            )
        object.__setattr__(self, "speed", speed)
        object.__setattr__(self, "turn_radius", float(radius))
        object.__setattr__(
            self, "speed_range", _pair("command", "speed_range", self.speed_range, 0.0, ZOE.wheel_speed_limit)
        )
        # |1/R̃| <= 2/L: the steer limit, as for turn_radius
        limit = 2.0 / ZOE.length
        object.__setattr__(
            self,
            "curvature_range",
            _pair("command", "curvature_range", self.curvature_range, -limit, limit, open_low=False),
        )
        if not isinstance(self.both_ways, bool):
            raise ValueError(f"command.both_ways must be true or false, got {self.both_ways!r}")


@dataclass(frozen=True)
class RandomisationConfig:
    """What is drawn per episode beside the terrain: physics, latency and the sensors' noise level.

    Each range is (low, high), drawn uniformly; ``latency_steps`` an int or an inclusive
    (low, high) of whole control steps by which the rover's readings arrive late;
    ``sensor_noise_scale`` multiplies every noise, bias, offset and drift of the sensing config.
    """

    friction_range: tuple[float, float] | None = None  # scale of wheel/terrain sliding friction
    mass_range: tuple[float, float] | None = None  # scale of the chassis mass and inertia
    latency_steps: tuple[int, int] = (0, 0)
    sensor_noise_scale: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        for name in ("friction_range", "mass_range"):
            object.__setattr__(self, name, _pair("randomisation", name, getattr(self, name)))
        object.__setattr__(
            self,
            "sensor_noise_scale",
            _pair("randomisation", "sensor_noise_scale", self.sensor_noise_scale, open_low=False),
        )
        lat: Any = self.latency_steps
        pair = (lat, lat) if isinstance(lat, int) and not isinstance(lat, bool) else lat
        low: Any
        high: Any
        try:
            low, high = pair
        except (TypeError, ValueError):
            raise ValueError(
                f"randomisation.latency_steps must be an int or a (low, high) pair, got {lat!r}"
            ) from None
        ok = all(
            (isinstance(v, int) and not isinstance(v, bool)) or (isinstance(v, float) and v.is_integer())
            for v in (low, high)
        )
        if not ok or not 0 <= int(low) <= int(high) <= 20:
            raise ValueError(
                f"randomisation.latency_steps must be whole control steps 0 <= low <= high <= 20, got {lat!r}"
            )
        object.__setattr__(self, "latency_steps", (int(low), int(high)))


@dataclass(frozen=True)
class EpisodeConfig:
    """How an episode runs and ends: its length, time limit, control rate, stuck rule and reward."""

    length: float = 20.0  # m along the path before the episode ends (truncated, completed)
    max_time: float | None = None  # s before it ends as "timeout"; None: 2 x length / |speed| + 10 s
    control_rate: float = CONTROL_RATE  # control steps per second (physics runs at 500 Hz)
    stuck_time: float = 15.0  # s without stuck_distance of progress: "stuck"
    stuck_distance: float = 0.1  # m
    reward: RewardWeights = field(default_factory=RewardWeights)

    def __post_init__(self) -> None:
        length = _number("episode", "length", self.length)
        if length <= 0.0:
            raise ValueError(f"episode.length must be > 0 m, got {self.length!r}")
        object.__setattr__(self, "length", length)
        if self.max_time is not None:
            max_time = _number("episode", "max_time", self.max_time)
            if max_time <= 0.0:
                raise ValueError(f"episode.max_time must be None or > 0 s, got {self.max_time!r}")
            object.__setattr__(self, "max_time", max_time)
        rate = _number("episode", "control_rate", self.control_rate)
        if not 1.0 <= rate <= 500.0:
            raise ValueError(f"episode.control_rate must be in [1, 500] Hz, got {self.control_rate!r}")
        object.__setattr__(self, "control_rate", rate)
        for name in ("stuck_time", "stuck_distance"):
            value = _number("episode", name, getattr(self, name))
            if value <= 0.0:
                raise ValueError(f"episode.{name} must be > 0, got {getattr(self, name)!r}")
            object.__setattr__(self, name, value)
        object.__setattr__(self, "reward", config_group(RewardWeights, self.reward, "episode.reward"))


def config_group(
    cls: type[T], value: T | Mapping[str, Any] | None, group: str, defaults: Mapping[str, Any] | None = None
) -> T:
    """Return ``value`` as a ``cls``: None gives ``defaults``, a dict is merged over them.

    A ``cls`` instance replaces the defaults. Raises ValueError naming the group, an unknown field
    and the fields it has.
    """
    if isinstance(value, cls):
        return value
    if value is None:
        value = dict(defaults or {})
    elif isinstance(value, Mapping):
        value = {**(defaults or {}), **value}
    if not isinstance(value, Mapping):
        raise ValueError(f"{group} must be a {cls.__name__} or a dict of its fields, got {value!r}")
    known = [f.name for f in fields(cls)]  # type: ignore[arg-type]
    unknown = sorted(set(value) - set(known))
    if unknown:
        raise ValueError(f"{group}: unknown field(s) {unknown}; fields are {known}")
    try:
        return cls(**value)
    except TypeError as err:
        raise ValueError(f"{group}: {err}") from None


# The registered ids' defaults, one preset per terrain kind (the paper's conditions).
PRESETS: dict[str, dict[str, Any]] = {
    # the paper's random rough terrain: σ = 0.15 m, ℓ = 0.75 m, 0.5 m/s, straight
    "rough": {"terrain": "rough", "command": {"speed": 0.5}, "episode": {"length": 20.0}},
    # the paper's ramp (1.71 m x 0.41 m, 36°) under the left wheels at 0.15 m/s, straight
    "ramp": {"terrain": "ramp_left", "command": {"speed": 0.15}, "episode": {"length": 9.0}},
    "flat": {"terrain": "flat", "command": {"speed": 0.5}, "episode": {"length": 20.0}},
    "step": {"terrain": "step", "command": {"speed": 0.3}, "episode": {"length": 9.0}},
    "cross_slope": {"terrain": "cross_slope", "command": {"speed": 0.5}, "episode": {"length": 14.0}},
}


@dataclass(frozen=True)
class EnvConfig:
    """Every group of one env, resolved: what the env runs, and what a suite hashes."""

    terrain: terrain_mod.TerrainConfig | terrain_mod.VariedTerrain
    command: CommandConfig
    sensing: SensingConfig
    randomisation: RandomisationConfig
    episode: EpisodeConfig
    track: str

    def as_dict(self) -> dict[str, Any]:
        """Return the resolved configuration as plain data (the terrain with its kind)."""
        out = {
            name: _plain(getattr(self, name)) for name in ("command", "sensing", "randomisation", "episode")
        }
        return {"terrain": terrain_mod.describe(self.terrain), **out, "track": self.track}


def _plain(value: Any) -> Any:
    if is_dataclass(value) and not isinstance(value, type):
        return {k: _plain(v) for k, v in asdict(value).items()}
    if isinstance(value, tuple | list):
        return [_plain(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return repr(value)  # JSON has no inf
    return value


def _merge(preset: Any, given: Any) -> Any:
    """Return ``given`` merged over ``preset``: dicts merge key by key, anything else replaces."""
    if isinstance(preset, Mapping) and isinstance(given, Mapping):
        return {**preset, **given}
    return preset if given is None else given


def resolve(
    preset: str | None = None,
    terrain: Any = None,
    command: Any = None,
    sensing: Any = None,
    randomisation: Any = None,
    episode: Any = None,
    track: str = DEFAULT_TRACK,
) -> EnvConfig:
    """Return the resolved :class:`EnvConfig` of ``preset`` with the groups given over it."""
    if preset is None:
        base: dict[str, Any] = {}
    else:
        try:
            base = PRESETS[preset]
        except KeyError:
            raise ValueError(f"preset must be one of {sorted(PRESETS)} or None, got {preset!r}") from None
    return EnvConfig(
        terrain=terrain_mod.terrain_config(_merge(base.get("terrain", "rough"), terrain)),
        command=config_group(CommandConfig, command, "command", base.get("command")),
        sensing=sensing_config(sensing),
        randomisation=config_group(RandomisationConfig, randomisation, "randomisation"),
        episode=config_group(EpisodeConfig, episode, "episode", base.get("episode")),
        track=check_track(track),
    )


@dataclass(frozen=True)
class EpisodeStreams:
    """One episode's independent random streams, each a generator of its own."""

    terrain: np.random.Generator  # the heightfield and any drawn terrain fields
    randomisation: np.random.Generator  # friction, mass, latency, noise level
    sensing: np.random.Generator  # the sensors' offsets, bias and noise
    command: np.random.Generator  # a drawn speed and curvature


def episode_streams(seed: int | np.random.SeedSequence) -> EpisodeStreams:
    """Return the four streams of an episode, spawned from ``numpy.random.SeedSequence(seed)``.

    One seed gives the same terrain under every sensing profile, track and command, and the same
    sensing draws with the terrain removed: the leaderboard's paired statistics and its
    reference runs depend on it.
    """
    sequence = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
    terrain_, randomisation, sensing, command = (np.random.default_rng(s) for s in sequence.spawn(4))
    return EpisodeStreams(terrain_, randomisation, sensing, command)


def parse_kwargs(pairs: Sequence[str]) -> dict[str, Any]:
    """Turn ``KEY=VALUE`` strings into env kwargs; a dotted key sets one field of a group.

    ``command.speed=0.3`` gives ``{"command": {"speed": 0.3}}``; a value is read as JSON where it
    is JSON (numbers, lists such as ``[0.7,1.3]``, ``true``), ``inf`` and ``-inf`` as floats, and
    as a string otherwise. Raises ValueError naming a malformed pair.
    """
    import json

    out: dict[str, Any] = {}
    for pair in pairs:
        key, sep, text = pair.partition("=")
        path = key.split(".")
        if not sep or not all(part.isidentifier() for part in path):
            raise ValueError(f"--kw expects KEY=VALUE or GROUP.FIELD=VALUE, got {pair!r}")
        value: object
        if text.strip().lower() in ("inf", "+inf", "-inf"):
            value = float(text)
        else:
            try:
                value = json.loads(text)
            except json.JSONDecodeError:
                value = text
        node = out
        for part in path[:-1]:
            child = node.setdefault(part, {})
            if not isinstance(child, dict):
                raise ValueError(f"--kw {pair!r}: {part!r} was already given a value, not fields")
            node = child
        node[path[-1]] = value
    return out
