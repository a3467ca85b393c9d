"""The versioned scenario suite, shipped as TOML data inside the package."""

from __future__ import annotations

import hashlib
import json
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

__all__ = ["DEFAULT_SUITE", "SEED_RANGES", "Scenario", "Suite", "load_suite", "seed_purpose"]

DEFAULT_SUITE = "heading-v0"
# Disjoint seed ranges: training and tuning never touch the evaluation seeds.
SEED_RANGES: dict[str, range] = {
    "training": range(0, 100_000),
    "tuning": range(100_000, 200_000),
    "evaluation": range(1_000_000, 2_000_000),
}


def seed_purpose(seed: int) -> str | None:
    """Return which range (training, tuning, evaluation) ``seed`` belongs to, or None."""
    for name, r in SEED_RANGES.items():
        if seed in r:
            return name
    return None


@dataclass(frozen=True)
class Scenario:
    """One scenario: a registered env id, its kwargs and the fixed evaluation seeds."""

    name: str
    description: str
    env_id: str
    kwargs: dict[str, Any]
    seeds: tuple[int, ...]


@dataclass(frozen=True)
class Suite:
    """A named, versioned list of scenarios; ``version`` changes with any scenario."""

    name: str
    description: str
    version: str
    scenarios: dict[str, Scenario]

    def episode_count(self) -> int:
        """Return the number of (scenario, seed) episodes in the suite."""
        return sum(len(s.seeds) for s in self.scenarios.values())


def _parse(data: dict[str, Any], source: str) -> Suite:
    try:
        name = str(data["name"])
        raw = data["scenarios"]
    except KeyError as err:
        raise ValueError(f"suite {source}: missing key {err}") from None
    scenarios = {}
    for key, body in raw.items():
        missing = {"env_id", "seeds"} - set(body)
        if missing:
            raise ValueError(f"suite {source}: scenario {key!r} lacks {sorted(missing)}")
        seeds = tuple(int(s) for s in body["seeds"])
        for seed in seeds:
            if seed_purpose(seed) != "evaluation":
                raise ValueError(
                    f"suite {source}: scenario {key!r} seed {seed} is outside the evaluation range "
                    f"{SEED_RANGES['evaluation'].start}..{SEED_RANGES['evaluation'].stop - 1}"
                )
        if len(set(seeds)) != len(seeds) or not seeds:
            raise ValueError(f"suite {source}: scenario {key!r} needs distinct seeds")
        kwargs = dict(body.get("kwargs", {}))
        for k, v in kwargs.items():
            if isinstance(v, list):
                kwargs[k] = tuple(v)
        scenarios[key] = Scenario(key, str(body.get("description", "")), str(body["env_id"]), kwargs, seeds)
    canonical = json.dumps({"name": name, "scenarios": raw}, sort_keys=True, default=str)
    digest = hashlib.sha256(canonical.encode()).hexdigest()[:12]
    return Suite(name, str(data.get("description", "")), f"{name}+{digest}", scenarios)


def load_suite(name_or_path: str = DEFAULT_SUITE) -> Suite:
    """Load a suite shipped with the package (by name) or from a TOML file path."""
    path = Path(name_or_path)
    if path.suffix == ".toml" and path.is_file():
        return _parse(tomllib.loads(path.read_text()), str(path))
    try:
        text = resources.files("zoe_env.leaderboard").joinpath("suites", f"{name_or_path}.toml").read_text()
    except FileNotFoundError:
        raise ValueError(f"no suite named {name_or_path!r} (nor a .toml file at that path)") from None
    return _parse(tomllib.loads(text), name_or_path)
