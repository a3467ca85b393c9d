"""Documents generated from the code: ``python -m zoe_env.docs > docs/observation.md``.

Kept apart from the modules an episode's numbers depend on, so that rewording a document keeps the
leaderboard's stored results.
"""

from __future__ import annotations

from zoe_env.interface import OBS_FIELDS, POSE_FIELDS, TRACKS, obs_size

__all__ = ["observation_markdown"]


def observation_markdown() -> str:
    """Return ``docs/observation.md``: each field, what it is on the rover and under ``ideal``, its tracks."""
    lines = [
        "# The observation, field by field",
        "",
        "Generated from `zoe_env.interface.OBS_FIELDS` (`python -m zoe_env.docs > docs/observation.md`;",
        "a test keeps this file in step). Under the `rover` sensing profile, the v1 ids' default, no field",
        "is the simulator's truth; under `ideal` (the paper's simulation) the sensors are exact, Δh_robot is",
        "the simulator's and the pose is the true one. The numbers behind `rover` are in `sensing.md`.",
        "",
        "| field | size | unit | bounds | what it is | on the rover (`rover`) | under `ideal` | tracks |",
        "|---|---:|---|---|---|---|---|---|",
    ]
    for f in OBS_FIELDS:
        tracks = ", ".join(f.tracks)
        bounds = f"[{f.low:.4g}, {f.high:.4g}]"
        lines.append(
            f"| `{f.name}` | {f.size} | {f.unit} | {bounds} | {f.doc} | {f.rover} | {f.ideal} | {tracks} |"
        )
    lines += [
        "",
        "Beside the observation, the rover reports its position estimate (the wire's STATE: the sensor",
        "fields above and these):",
        "",
        "| field | unit | what it is | on the rover | under `ideal` |",
        "|---|---|---|---|---|",
    ]
    for f in POSE_FIELDS:
        lines.append(f"| `{f.name}` | {f.unit} | {f.doc} | {f.rover} | {f.ideal} |")
    sizes = ", ".join(f"`{t}` {obs_size(t)}" for t in TRACKS)
    lines += [
        "",
        f"Sizes: {sizes} values; a policy tells the tracks apart by the size (`track_of`). The body rates",
        "on a tilted body carry a little of the world's yaw rate; the feedforward track keeps them, as the",
        "paper's controller reads roll and pitch. The truth (pose, slip, contacts, each estimate's error)",
        "is in `info` with `info_truth=True`, never in the observation: `tests/test_honesty.py` checks it by",
        "value, moving the map within the world and finding every observation unchanged.",
    ]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    print(observation_markdown(), end="")
