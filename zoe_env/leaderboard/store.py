"""The leaderboard's SQLite store: one row per (entry, code hash, suite version, scenario, seed).

WAL journal, one transaction per episode: a run that is interrupted (Ctrl-C, kill -9) keeps
every finished episode, and a re-run skips them.
"""

from __future__ import annotations

import json
import os
import sqlite3
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

__all__ = ["DEFAULT_DB", "EpisodeRow", "Store"]


def _default_db() -> Path:
    cache = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(cache) / "zoe_env" / "leaderboard.db"


DEFAULT_DB = _default_db()

_SCHEMA = """
CREATE TABLE IF NOT EXISTS episodes (
    entry TEXT NOT NULL,
    code_hash TEXT NOT NULL,
    suite_version TEXT NOT NULL,
    scenario TEXT NOT NULL,
    seed INTEGER NOT NULL,
    status TEXT NOT NULL CHECK (status IN ('ok', 'failed')),
    reason TEXT,
    final_heading_error_deg REAL,
    rms_heading_error_deg REAL,
    max_cross_track_m REAL,
    completed INTEGER NOT NULL,
    energy_j REAL,
    steps INTEGER NOT NULL,
    wall_s REAL NOT NULL,
    trace TEXT NOT NULL,
    versions TEXT NOT NULL,
    created TEXT NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%SZ', 'now')),
    PRIMARY KEY (entry, code_hash, suite_version, scenario, seed)
)
"""


@dataclass(frozen=True)
class EpisodeRow:
    """One evaluated episode."""

    entry: str
    code_hash: str
    suite_version: str
    scenario: str
    seed: int
    status: str  # "ok" or "failed"
    reason: str | None  # why it failed
    final_heading_error_deg: float | None
    rms_heading_error_deg: float | None
    max_cross_track_m: float | None
    completed: bool
    energy_j: float | None
    steps: int
    wall_s: float
    trace: list[float]  # heading error (deg) sampled at 1 Hz of simulated time
    versions: dict[str, str]


class Store:
    """The SQLite store (created on first use)."""

    def __init__(self, path: str | os.PathLike[str] = DEFAULT_DB) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._db = sqlite3.connect(self.path, timeout=30.0, isolation_level=None)
        self._db.execute("PRAGMA journal_mode=WAL")
        self._db.execute("PRAGMA synchronous=FULL")
        self._db.execute(_SCHEMA)

    def close(self) -> None:
        """Close the connection."""
        self._db.close()

    def done(self, entry: str, code_hash: str, suite_version: str) -> set[tuple[str, int]]:
        """Return the (scenario, seed) pairs already stored for this entry, code and suite."""
        rows = self._db.execute(
            "SELECT scenario, seed FROM episodes WHERE entry=? AND code_hash=? AND suite_version=?",
            (entry, code_hash, suite_version),
        )
        return {(r[0], int(r[1])) for r in rows}

    def add(self, row: EpisodeRow) -> None:
        """Store one episode in its own transaction."""
        data = asdict(row)
        data["completed"] = int(row.completed)
        data["trace"] = json.dumps(row.trace)
        data["versions"] = json.dumps(row.versions, sort_keys=True)
        columns = ", ".join(data)
        marks = ", ".join(f":{k}" for k in data)
        with self._db:  # BEGIN ... COMMIT (or ROLLBACK on error)
            self._db.execute("BEGIN IMMEDIATE")
            self._db.execute(f"INSERT OR REPLACE INTO episodes ({columns}) VALUES ({marks})", data)

    def rows(self, suite_version: str, entries: dict[str, str] | None = None) -> list[dict[str, Any]]:
        """Return the stored episodes of one suite version; ``entries`` maps entry to code hash."""
        cur = self._db.execute(
            "SELECT * FROM episodes WHERE suite_version=? ORDER BY entry, scenario, seed", (suite_version,)
        )
        names = [d[0] for d in cur.description]
        out = []
        for values in cur:
            row = dict(zip(names, values, strict=True))
            if entries is not None and entries.get(row["entry"]) != row["code_hash"]:
                continue
            row["trace"] = json.loads(row["trace"])
            row["versions"] = json.loads(row["versions"])
            row["completed"] = bool(row["completed"])
            out.append(row)
        return out
