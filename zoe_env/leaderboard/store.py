"""The leaderboard's SQLite store: one row of raw measurements per episode.

A row is keyed by (entry, code hash, suite version, stratum, case, seed, track, reference,
purpose); scores are computed from the rows by the suite's rule, so a change of rule rescores
without re-running. WAL journal, one transaction per row: an interrupted run (Ctrl-C, kill -9)
keeps every finished episode, and a re-run skips them. Only the leaderboard's parent process
opens the store.

The store lives in the user's data directory (``platformdirs``), where cache cleaners do not
look; ``PRAGMA user_version`` holds its schema version. A store found at the old location
(``~/.cache/zoe_env/leaderboard.db``, schema 1, heading-v0's rows) is copied over once; its v0
table is kept as it was.
"""

from __future__ import annotations

import json
import os
import shutil
import sqlite3
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

__all__ = ["DEFAULT_DB", "PURPOSES", "SCHEMA_VERSION", "EpisodeRow", "Store", "default_db"]

SCHEMA_VERSION = 2
# suite: the suite's own episodes; audit: the fresh-seed audit; evaluate: `zoe evaluate` on any seeds
PURPOSES = ("suite", "audit", "evaluate")


def default_db() -> Path:
    """Return the store's default path: ``ZOE_ENV_DB``, else the user's data directory."""
    given = os.environ.get("ZOE_ENV_DB")
    if given:
        return Path(given)
    from platformdirs import user_data_dir

    return Path(user_data_dir("zoe_env", appauthor=False)) / "leaderboard.db"


def _old_db() -> Path:
    cache = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(cache) / "zoe_env" / "leaderboard.db"


DEFAULT_DB = default_db()

_SCHEMA = """
CREATE TABLE IF NOT EXISTS episodes_v1 (
    entry TEXT NOT NULL,
    code_hash TEXT NOT NULL,
    suite_version TEXT NOT NULL,
    stratum TEXT NOT NULL,
    case_name TEXT NOT NULL,
    seed INTEGER NOT NULL,
    track TEXT NOT NULL,
    reference INTEGER NOT NULL,
    purpose TEXT NOT NULL CHECK (purpose IN ('suite', 'audit', 'evaluate')),
    completed INTEGER NOT NULL,
    failure TEXT,
    reason TEXT,
    final_heading_error_deg REAL,
    mean_abs_heading_error_deg REAL,
    max_abs_heading_error_deg REAL,
    rms_cross_track_m REAL,
    max_cross_track_m REAL,
    progress_m REAL,
    time_s REAL,
    steps INTEGER NOT NULL,
    energy_per_metre_j REAL,
    action_smoothness REAL,
    wall_s REAL NOT NULL,
    trace TEXT NOT NULL,
    versions TEXT NOT NULL,
    created TEXT NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%SZ', 'now')),
    PRIMARY KEY (entry, code_hash, suite_version, stratum, case_name, seed, track, reference, purpose)
);
CREATE TABLE IF NOT EXISTS audits (
    entry TEXT NOT NULL,
    code_hash TEXT NOT NULL,
    suite_version TEXT NOT NULL,
    salt TEXT NOT NULL,
    episodes TEXT NOT NULL,
    created TEXT NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%SZ', 'now')),
    PRIMARY KEY (entry, code_hash, suite_version)
);
"""


@dataclass(frozen=True)
class EpisodeRow:
    """One evaluated episode: what it was and what it measured (on the truth)."""

    entry: str
    code_hash: str
    suite_version: str
    stratum: str
    case_name: str
    seed: int
    track: str  # the track the policy saw
    reference: bool  # the episode's reference run (the terrain removed)
    purpose: str  # one of PURPOSES
    completed: bool
    failure: str | None  # None, an env ending (zoe_env.task.FAILURES) or "policy_error"
    reason: str | None
    final_heading_error_deg: float | None
    mean_abs_heading_error_deg: float | None
    max_abs_heading_error_deg: float | None
    rms_cross_track_m: float | None
    max_cross_track_m: float | None
    progress_m: float | None
    time_s: float | None
    steps: int
    energy_per_metre_j: float | None
    action_smoothness: float | None
    wall_s: float
    trace: list[float]  # heading error (deg) sampled at 1 Hz of simulated time
    versions: dict[str, str]


_COLUMNS = [f.name for f in fields(EpisodeRow)]
_KEY = (
    "entry",
    "code_hash",
    "suite_version",
    "stratum",
    "case_name",
    "seed",
    "track",
    "reference",
    "purpose",
)


class Store:
    """The SQLite store (created on first use, migrated from the old location once)."""

    def __init__(self, path: str | os.PathLike[str] | None = None) -> None:
        self.path = Path(path) if path is not None else default_db()
        self.path.parent.mkdir(parents=True, exist_ok=True)
        old = _old_db()
        if path is None and not self.path.exists() and old.is_file():
            shutil.copy2(old, self.path)  # heading-v0's rows come along in their own table
        self._db = sqlite3.connect(self.path, timeout=30.0, isolation_level=None)
        self._db.execute("PRAGMA journal_mode=WAL")
        self._db.execute("PRAGMA synchronous=FULL")
        version = int(self._db.execute("PRAGMA user_version").fetchone()[0])
        if version > SCHEMA_VERSION:
            raise ValueError(
                f"the store {self.path} has schema {version}, newer than this zoe_env's {SCHEMA_VERSION}: "
                "upgrade zoe_env or use another --db"
            )
        self._db.executescript(_SCHEMA)
        self._db.execute(f"PRAGMA user_version = {SCHEMA_VERSION}")

    def close(self) -> None:
        """Close the connection."""
        self._db.close()

    def done(self, entry: str, code_hash: str, suite_version: str, purpose: str) -> set[tuple[Any, ...]]:
        """Return the (stratum, case, seed, track, reference) of the stored rows of one entry version."""
        rows = self._db.execute(
            "SELECT stratum, case_name, seed, track, reference FROM episodes_v1 "
            "WHERE entry=? AND code_hash=? AND suite_version=? AND purpose=?",
            (entry, code_hash, suite_version, purpose),
        )
        return {(r[0], r[1], int(r[2]), r[3], bool(r[4])) for r in rows}

    def add(self, row: EpisodeRow) -> None:
        """Store one episode in its own transaction."""
        data = asdict(row)
        data["completed"] = int(row.completed)
        data["reference"] = int(row.reference)
        data["trace"] = json.dumps(row.trace)
        data["versions"] = json.dumps(row.versions, sort_keys=True)
        columns = ", ".join(data)
        marks = ", ".join(f":{k}" for k in data)
        with self._db:  # BEGIN ... COMMIT (or ROLLBACK on error)
            self._db.execute("BEGIN IMMEDIATE")
            self._db.execute(f"INSERT OR REPLACE INTO episodes_v1 ({columns}) VALUES ({marks})", data)

    def suite_versions(self, purpose: str | None = "suite") -> list[str]:
        """Return the suite versions the store holds episodes of (of ``purpose``; None: any)."""
        if purpose is None:
            cur = self._db.execute("SELECT DISTINCT suite_version FROM episodes_v1")
        else:
            cur = self._db.execute(
                "SELECT DISTINCT suite_version FROM episodes_v1 WHERE purpose=?", (purpose,)
            )
        return sorted(v for (v,) in cur)

    def rows(
        self, suite_version: str, entries: dict[str, str] | None = None, purpose: str | None = "suite"
    ) -> list[dict[str, Any]]:
        """Return the stored episodes of one suite version; ``entries`` maps entry to code hash."""
        query = "SELECT * FROM episodes_v1 WHERE suite_version=?"
        params: list[Any] = [suite_version]
        if purpose is not None:
            query += " AND purpose=?"
            params.append(purpose)
        cur = self._db.execute(query + " ORDER BY entry, stratum, case_name, seed, track, reference", params)
        names = [d[0] for d in cur.description]
        out = []
        for values in cur:
            row = dict(zip(names, values, strict=True))
            if entries is not None and entries.get(row["entry"]) != row["code_hash"]:
                continue
            row["trace"] = json.loads(row["trace"])
            row["versions"] = json.loads(row["versions"])
            row["completed"] = bool(row["completed"])
            row["reference"] = bool(row["reference"])
            out.append(row)
        return out

    def audit(
        self, entry: str, code_hash: str, suite_version: str
    ) -> tuple[str, list[tuple[str, str, int]]] | None:
        """Return (salt, fresh (stratum, case, seed) episodes) of an entry version's audit, or None."""
        row = self._db.execute(
            "SELECT salt, episodes FROM audits WHERE entry=? AND code_hash=? AND suite_version=?",
            (entry, code_hash, suite_version),
        ).fetchone()
        if row is None:
            return None
        return str(row[0]), [(str(a), str(b), int(c)) for a, b, c in json.loads(row[1])]

    def record_audit(
        self, entry: str, code_hash: str, suite_version: str, salt: str, episodes: list[tuple[str, str, int]]
    ) -> None:
        """Store an entry version's audit: its salt and fresh episodes, once their rows are stored."""
        with self._db:
            self._db.execute("BEGIN IMMEDIATE")
            self._db.execute(
                "INSERT OR REPLACE INTO audits (entry, code_hash, suite_version, salt, episodes) VALUES "
                "(?, ?, ?, ?, ?)",
                (entry, code_hash, suite_version, salt, json.dumps(episodes)),
            )
