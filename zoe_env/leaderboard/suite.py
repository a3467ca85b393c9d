"""The versioned scenario suite: strata of procedurally varied episodes and the rule that scores them.

Pure Python; no MuJoCo. A suite is TOML data shipped inside the package
(``suites/<name>.toml``), with two records beside it: ``<name>.screening.json``, the feasibility
screening of its candidate seeds (``zoe_env.leaderboard.screening``), and ``<name>.looks.jsonl``,
the test-set log of every look at its seeds. A stratum holds cases (an env id's kwargs and
candidate seeds); a candidate the screening found infeasible for every reference controller is
not scored but kept on the suite's stress list.

The version is the suite's name plus a hash of everything that decides a score: the scoring rule,
the tracks' observation fields, every case's fully resolved configuration on every track (each
config group after its preset and defaults), its seeds and the stress list. Descriptions are not
in it: a reworded description keeps the stored results.
"""

from __future__ import annotations

import hashlib
import json
import math
import tomllib
from dataclasses import dataclass, fields
from importlib import resources
from pathlib import Path
from typing import Any

__all__ = [
    "DEFAULT_SUITE",
    "SEED_RANGES",
    "Case",
    "Episode",
    "Rule",
    "Stratum",
    "Suite",
    "load_suite",
    "on_tuning_seeds",
    "resolved_config",
    "seed_purpose",
    "shipped_seeds",
    "shipped_suites",
]

DEFAULT_SUITE = "heading-v1"
# Disjoint seed ranges: training and tuning never touch the evaluation seeds.
SEED_RANGES: dict[str, range] = {
    "training": range(0, 100_000),
    "tuning": range(100_000, 200_000),
    "evaluation": range(1_000_000, 2_000_000),
}
# The fresh-seed audit draws here: evaluation seeds no published suite uses.
AUDIT_RANGE = range(1_500_000, 2_000_000)


def seed_purpose(seed: int) -> str | None:
    """Return which range (training, tuning, evaluation) ``seed`` belongs to, or None."""
    for name, r in SEED_RANGES.items():
        if seed in r:
            return name
    return None


@dataclass(frozen=True)
class Rule:
    """How rows become scores: every number of it is in the suite's version.

    A per-episode score is s(e) = clip(1 - log(e / floor) / log(cap / floor), 0, 1) of each error
    e, a failed episode scores ``failure_score``; an entry's score is 100 x the mean over strata of
    each stratum's mean episode score.
    """

    heading_floor_deg: float = 0.05
    heading_cap_deg: float = 10.0
    cross_track_floor_m: float = 0.02
    cross_track_cap_m: float = 1.0
    failure_score: float = 0.0
    confidence: float = 0.95
    bootstrap_resamples: int = 4000
    bootstrap_seed: int = 0

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
                raise ValueError(f"suite rule.{f.name} must be a finite number, got {value!r}")
        if not 0 < self.heading_floor_deg < self.heading_cap_deg:
            raise ValueError("suite rule: need 0 < heading_floor_deg < heading_cap_deg")
        if not 0 < self.cross_track_floor_m < self.cross_track_cap_m:
            raise ValueError("suite rule: need 0 < cross_track_floor_m < cross_track_cap_m")
        if not 0.5 < self.confidence < 1.0 or self.bootstrap_resamples < 100:
            raise ValueError("suite rule: need 0.5 < confidence < 1 and bootstrap_resamples >= 100")


@dataclass(frozen=True)
class Case:
    """One kind of episode of a stratum: an env id and its kwargs, and the seeds it runs."""

    name: str
    env_id: str
    kwargs: dict[str, Any]
    seeds: tuple[int, ...]  # the scored seeds (the candidates the screening kept)
    stress: tuple[int, ...]  # the candidates no reference controller completes


@dataclass(frozen=True)
class Stratum:
    """One stratum: equal weight in the score; its cases' episodes pooled."""

    name: str
    description: str
    cases: tuple[Case, ...]

    def episodes(self) -> list[tuple[Case, int]]:
        """Return the stratum's scored (case, seed) pairs."""
        return [(case, seed) for case in self.cases for seed in case.seeds]


@dataclass(frozen=True)
class Episode:
    """One scored episode of a suite: a stratum's case on one seed."""

    stratum: str
    case: str
    seed: int


@dataclass(frozen=True)
class Suite:
    """A named, versioned set of strata, tracks and the rule that scores them."""

    name: str
    description: str
    version: str
    tracks: tuple[str, ...]
    rule: Rule
    strata: dict[str, Stratum]
    path: str

    def episodes(self) -> list[Episode]:
        """Return every scored episode, stratum by stratum."""
        return [Episode(s.name, c.name, seed) for s in self.strata.values() for c, seed in s.episodes()]

    def jobs(self) -> list[tuple[str, str, dict[str, Any], int]]:
        """Return every scored episode as (stratum, env id, kwargs, seed): what a worker process
        needs to build its env and run it."""
        out = []
        for ep in self.episodes():
            case = self.case(ep.stratum, ep.case)
            out.append((ep.stratum, case.env_id, dict(case.kwargs), ep.seed))
        return out

    def seeds(self) -> set[int]:
        """Return every seed of the suite, scored or on the stress list."""
        return {seed for s in self.strata.values() for c in s.cases for seed in (*c.seeds, *c.stress)}

    def case(self, stratum: str, case: str) -> Case:
        """Return the named case of the named stratum."""
        try:
            return next(c for c in self.strata[stratum].cases if c.name == case)
        except (KeyError, StopIteration):
            raise ValueError(f"suite {self.name} has no case {stratum}/{case}") from None

    def stress(self) -> list[Episode]:
        """Return the episodes on the stress list (infeasible for every reference controller)."""
        return [
            Episode(s.name, c.name, seed) for s in self.strata.values() for c in s.cases for seed in c.stress
        ]


def _listify(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _listify(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_listify(v) for v in value]
    return value


def resolved_config(env_id: str, kwargs: dict[str, Any], track: str) -> dict[str, Any]:
    """Return the fully resolved configuration a case runs on ``track`` (no MuJoCo built)."""
    import zoe_env
    from zoe_env.config import resolve

    try:
        registered = dict(zoe_env.ENV_IDS[env_id])
    except KeyError:
        raise ValueError(f"no env id {env_id!r}; ids are {sorted(zoe_env.ENV_IDS)}") from None
    merged = {**registered, **kwargs, "track": track}
    known = {"preset", "terrain", "command", "sensing", "randomisation", "episode", "track"}
    unknown = sorted(set(merged) - known)
    if unknown:
        raise ValueError(f"env kwargs {unknown} cannot be scored: a case may set {sorted(known)}")
    return resolve(**merged).as_dict()


def _parse(data: dict[str, Any], screening: dict[str, Any] | None, source: str) -> Suite:
    from zoe_env.interface import OBS_FIELDS, check_track

    try:
        name = str(data["name"])
        raw_strata = data["strata"]
    except KeyError as err:
        raise ValueError(f"suite {source}: missing key {err}") from None
    rule = Rule(**data.get("rule", {}))
    tracks = tuple(check_track(t) for t in data.get("tracks", ["feedforward", "path_following"]))
    stress_of = (screening or {}).get("stress", {})
    strata: dict[str, Stratum] = {}
    seen: set[int] = set()
    for sname, body in raw_strata.items():
        cases = []
        for cname, cbody in body.get("cases", {}).items():
            missing = {"env_id", "seeds"} - set(cbody)
            if missing:
                raise ValueError(f"suite {source}: case {sname}/{cname} lacks {sorted(missing)}")
            candidates = tuple(int(s) for s in cbody["seeds"])
            for seed in candidates:
                if seed_purpose(seed) != "evaluation" or seed in AUDIT_RANGE:
                    raise ValueError(
                        f"suite {source}: case {sname}/{cname} seed {seed} is outside the evaluation range "
                        f"{SEED_RANGES['evaluation'].start}..{AUDIT_RANGE.start - 1}"
                    )
                if seed in seen:
                    raise ValueError(f"suite {source}: seed {seed} appears twice")
                seen.add(seed)
            stress = tuple(int(s) for s in stress_of.get(f"{sname}/{cname}", []))
            if not set(stress) <= set(candidates):
                raise ValueError(
                    f"suite {source}: the screening of {sname}/{cname} names seeds it does not have"
                )
            scored = tuple(s for s in candidates if s not in stress)
            kwargs = _listify(dict(cbody.get("kwargs", {})))
            cases.append(Case(cname, str(cbody["env_id"]), kwargs, scored, stress))
        if not cases:
            raise ValueError(f"suite {source}: stratum {sname!r} has no cases")
        strata[sname] = Stratum(sname, str(body.get("description", "")), tuple(cases))
    canonical = {
        "name": name,
        "rule": {f.name: getattr(rule, f.name) for f in fields(rule)},
        "tracks": {t: [f.name for f in OBS_FIELDS if t in f.tracks] for t in tracks},
        "strata": {
            s.name: [
                {
                    "case": c.name,
                    "env_id": c.env_id,
                    "config": {t: resolved_config(c.env_id, c.kwargs, t) for t in tracks},
                    "seeds": list(c.seeds),
                    "stress": list(c.stress),
                }
                for c in s.cases
            ]
            for s in strata.values()
        },
    }
    digest = hashlib.sha256(json.dumps(canonical, sort_keys=True).encode()).hexdigest()[:12]
    return Suite(name, str(data.get("description", "")), f"{name}+{digest}", tracks, rule, strata, source)


def _read(name_or_path: str) -> tuple[str, str | None, str]:
    """Return (the suite's TOML text, its screening record's text or None, where it came from)."""
    path = Path(name_or_path)
    if path.suffix == ".toml" and path.is_file():
        screening = path.with_name(path.stem + ".screening.json")
        return path.read_text(), screening.read_text() if screening.is_file() else None, str(path)
    folder = resources.files("zoe_env.leaderboard").joinpath("suites")
    try:
        text = folder.joinpath(f"{name_or_path}.toml").read_text()
    except FileNotFoundError:
        raise ValueError(f"no suite named {name_or_path!r} (nor a .toml file at that path)") from None
    screening_file = folder.joinpath(f"{name_or_path}.screening.json")
    return (
        text,
        screening_file.read_text() if screening_file.is_file() else None,
        str(folder / f"{name_or_path}.toml"),
    )


def shipped_suites() -> list[str]:
    """Return the names of the suites shipped in the package."""
    folder = resources.files("zoe_env.leaderboard").joinpath("suites")
    return sorted(f.name[: -len(".toml")] for f in folder.iterdir() if f.name.endswith(".toml"))


def shipped_seeds() -> dict[int, str]:
    """Return every seed a shipped suite scores or keeps on its stress list, with the suite's name.

    These are test sets whatever suite file names them: a copy of a shipped suite with its seeds
    is refused as the suite itself is.
    """
    out: dict[int, str] = {}
    for name in shipped_suites():
        for seed in load_suite(name).seeds():
            out.setdefault(seed, name)
    return out


def load_suite(name_or_path: str = DEFAULT_SUITE) -> Suite:
    """Load a suite shipped with the package (by name) or from a TOML file path."""
    text, screening, source = _read(name_or_path)
    return _parse(tomllib.loads(text), json.loads(screening) if screening else None, source)


# Where each user of tuning seeds draws them, so that no two choices share episodes (each a
# stratum's block of 100 from its base: the k-th stratum at base + 100 k)
TUNING_BASES = {
    "agents_validation": 100_000,
    "agents": 110_000,
    "contact": 120_000,  # benchmarks/contact_model.py: cheaper wheel-terrain contact, checked
    "baselines": 150_000,
    "sensing": 160_000,
    "audit": 170_000,
    "reward_check": 180_000,  # agents/reward_vs_score.py: does a training return rank as the score?
    "sensing_headroom": 190_000,  # agents/sensing_headroom.py: what sensing costs kinematic_3d
}


def on_tuning_seeds(suite: Suite, base: int, per_stratum: int) -> Suite:
    """Return ``suite`` with each stratum on ``per_stratum`` tuning seeds from ``base`` + 100 k, dealt over
    its cases in turn: the suite's episodes, never its seeds, for choosing anything (no stress list)."""
    import dataclasses

    strata = {}
    for k, (name, stratum) in enumerate(suite.strata.items()):
        seeds = [base + 100 * k + j for j in range(per_stratum)]
        if not all(seed_purpose(s) == "tuning" for s in seeds) or per_stratum > 100:
            raise ValueError(f"tuning seeds from {base} for {per_stratum} a stratum leave the tuning range")
        cases = [
            dataclasses.replace(c, seeds=tuple(seeds[i :: len(stratum.cases)]), stress=())
            for i, c in enumerate(stratum.cases)
        ]
        strata[name] = dataclasses.replace(stratum, cases=tuple(c for c in cases if c.seeds))
    return dataclasses.replace(suite, strata=strata)


def looks_path(suite: Suite) -> Path:
    """Return the suite's test-set log: one JSON line per look at its seeds."""
    return Path(suite.path).with_name(Path(suite.path).stem + ".looks.jsonl")


def read_looks(suite: Suite) -> list[dict[str, Any]]:
    """Return every logged look at the suite's seeds, oldest first."""
    path = looks_path(suite)
    if not path.is_file():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
