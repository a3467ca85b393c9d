"""Episode logs in MCAP (the format ROS 2 and Foxglove read): states, commands, link counters.

Topics, JSON-encoded: ``/zoe/state`` (the rover's readings), ``/zoe/command`` (wheel rates as
sent), ``/zoe/step`` (heading and cross-track error, progress, the link counters).
``zoe replay FILE`` summarises a log and plots its heading error.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any, BinaryIO

__all__ = ["EpisodeLog", "read_log", "summarise"]

_SCHEMA = {"type": "object"}  # free-form JSON objects


class EpisodeLog:
    """Write one hardware session to an MCAP file (needs the ``mcap`` package: the viz extra)."""

    def __init__(self, path: str | Path) -> None:
        try:
            from mcap.writer import Writer
        except ImportError:
            raise ImportError("logging to MCAP needs the mcap package: pip install 'zoe-env[viz]'") from None
        self.path = Path(path)
        self._fh: BinaryIO = open(self.path, "wb")  # noqa: SIM115  (closed by close())
        self._writer = Writer(self._fh)
        self._writer.start(profile="", library="zoe_env")
        schema = self._writer.register_schema("zoe_env.json", "jsonschema", json.dumps(_SCHEMA).encode())
        self._channels = {
            topic: self._writer.register_channel(topic, "json", schema)
            for topic in ("/zoe/state", "/zoe/command", "/zoe/step")
        }
        self._seq = 0

    def write(self, topic: str, payload: dict[str, Any]) -> None:
        """Append one JSON message to ``topic`` stamped with the wall clock."""
        now = time.time_ns()
        self._seq += 1
        self._writer.add_message(self._channels[topic], now, json.dumps(payload).encode(), now, self._seq)

    def state(self, st: Any) -> None:
        """Log a protocol ``State``."""
        self.write("/zoe/state", asdict(st))

    def close(self) -> None:
        """Finish the file."""
        if not self._fh.closed:
            self._writer.finish()
            self._fh.close()


def read_log(path: str | Path) -> dict[str, list[dict[str, Any]]]:
    """Return the messages of an MCAP log by topic, in order."""
    from mcap.reader import make_reader

    out: dict[str, list[dict[str, Any]]] = {}
    with open(path, "rb") as fh:
        for _, channel, message in make_reader(fh).iter_messages():
            out.setdefault(channel.topic, []).append(
                {"time_ns": message.log_time, **json.loads(message.data)}
            )
    return out


def summarise(path: str | Path, plot: str | None = None) -> str:
    """Return a text summary of a log; with ``plot`` write heading error against time as PNG."""
    log = read_log(path)
    steps = log.get("/zoe/step", [])
    lines = [
        f"{path}: {len(log.get('/zoe/state', []))} states, {len(log.get('/zoe/command', []))} commands, "
        f"{len(steps)} control steps"
    ]
    if steps:
        import math

        t0 = steps[0]["time_ns"]
        heading = [math.degrees(s["heading_error"]) for s in steps]
        lines.append(
            f"  final heading error {heading[-1]:+.3f} deg, max |heading error| "
            f"{max(abs(h) for h in heading):.3f} deg, progress {steps[-1]['progress']:.2f} m"
        )
        lines.append(f"  link counters at the end: {steps[-1].get('link', {})}")
        if plot:
            from zoe_env._plotting import pyplot, save

            plt = pyplot()

            fig, ax = plt.subplots(figsize=(6, 3))
            ax.plot([(s["time_ns"] - t0) * 1e-9 for s in steps], heading)
            ax.set_xlabel("wall time (s)")
            ax.set_ylabel("heading error (deg)")
            ax.grid(alpha=0.3)
            save(fig, plot, dpi=100)
            lines.append(f"  wrote {plot}")
    return "\n".join(lines)
