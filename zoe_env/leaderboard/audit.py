"""The fresh-seed audit: each entry version also drives seeds it cannot have known.

For an entry version (its code hash) without an audit, a secret salt is made at the run; from it,
:data:`FRESH_PER_STRATUM` fresh seeds per stratum are drawn from
:data:`~zoe_env.leaderboard.suite.AUDIT_RANGE` (outside every published suite's seeds), each on a
case of the stratum drawn the same way. A fresh seed must pass the suite's own feasibility
screening (a reference controller completes it); one that does not is replaced by the next draw.
The entry, and the run's honest reference entries beside it, drive the fresh episodes on every
track it is scored on; only once they are stored is the salt written to the store, so no policy
could read it meanwhile (and the sandbox keeps every policy out of the store). A second run finds
the salt and the episodes, and audits nothing again.

An honest entry's fresh episodes are draws from the same distribution as its fixed ones; an entry
that recognises the suite's public seeds (or has learned their terrains by heart) scores higher on
the fixed ones. :func:`zoe_env.leaderboard.scoring.audit_test` tests that.
"""

from __future__ import annotations

import hashlib
import secrets
from collections.abc import Callable, Sequence

from zoe_env.leaderboard.store import Store
from zoe_env.leaderboard.submission import Submission
from zoe_env.leaderboard.suite import AUDIT_RANGE, Case, Suite

__all__ = ["FRESH_PER_STRATUM", "choose", "fresh_episode", "make_salt", "plan_audit"]

# Fresh episodes per stratum: the fewest at which the audit's simulation
# (benchmarks/audit_power.py, docs/trust-model.md) flags the cheats it is sized for in >= 80 % of
# audits
FRESH_PER_STRATUM = 2
MAX_DRAWS = 8 * FRESH_PER_STRATUM  # fresh candidates tried per stratum before the audit gives up on it


def make_salt() -> str:
    """Return a new secret salt (128 bits)."""
    return secrets.token_hex(16)


def fresh_episode(suite: Suite, stratum: str, salt: str, draw: int) -> tuple[Case, int]:
    """Return the ``draw``-th fresh (case, seed) of ``stratum`` under ``salt``: outside the suite's seeds."""
    cases = suite.strata[stratum].cases
    taken = suite.seeds()
    k = 0
    while True:
        digest = hashlib.sha256(f"{salt}:{suite.version}:{stratum}:{draw}:{k}".encode()).digest()
        value = int.from_bytes(digest[:8], "little")
        seed = AUDIT_RANGE.start + value % len(AUDIT_RANGE)
        if seed not in taken:
            weights = [max(len(c.seeds), 1) for c in cases]  # a case as often as the suite scores it
            pick = int.from_bytes(digest[8:16], "little") % sum(weights)
            for case, w in zip(cases, weights, strict=True):
                if pick < w:
                    return case, seed
                pick -= w
        k += 1


def choose(
    suite: Suite,
    salt: str,
    feasible: Callable[[list[tuple[str, Case, int]]], list[bool]],
    per_stratum: int = FRESH_PER_STRATUM,
) -> list[tuple[str, Case, int]]:
    """Return ``per_stratum`` feasible fresh (stratum, case, seed) per stratum under ``salt``.

    ``feasible`` screens a batch of episodes (the suite's own screening: completion only); the
    draws of a stratum stop at :data:`MAX_DRAWS`, with fewer fresh episodes if too few passed.
    """
    chosen: dict[str, list[tuple[str, Case, int]]] = {s: [] for s in suite.strata}
    draws = dict.fromkeys(suite.strata, 0)
    while True:
        batch = []
        for stratum in suite.strata:
            for _ in range(per_stratum - len(chosen[stratum])):
                if draws[stratum] < MAX_DRAWS:
                    batch.append((stratum, *fresh_episode(suite, stratum, salt, draws[stratum])))
                    draws[stratum] += 1
        if not batch:
            break
        for episode, ok in zip(batch, feasible(batch), strict=True):
            if ok and len(chosen[episode[0]]) < per_stratum:
                chosen[episode[0]].append(episode)
    return [episode for s in suite.strata for episode in chosen[s]]


def plan_audit(
    submissions: Sequence[Submission],
    suite: Suite,
    store: Store,
    feasible: Callable[[list[tuple[str, Case, int]]], list[bool]],
    salt: str | None = None,
    per_stratum: int = FRESH_PER_STRATUM,
) -> list[tuple[Submission, str, list[tuple[str, Case, int]], bool]]:
    """Return each entry version's (submission, salt, fresh episodes, already recorded).

    An entry version with a recorded audit keeps its salt and episodes (nothing is screened
    again); the others share ``salt`` (default: a new secret) and its screened episodes.
    """
    new_salt = salt or make_salt()
    fresh: list[tuple[str, Case, int]] | None = None
    out = []
    for sub in submissions:
        recorded = store.audit(sub.name, sub.code_hash, suite.version)
        if recorded is not None:
            stored_salt, episodes = recorded
            out.append((sub, stored_salt, [(st, suite.case(st, c), seed) for st, c, seed in episodes], True))
            continue
        if fresh is None:
            fresh = choose(suite, new_salt, feasible, per_stratum)
        out.append((sub, new_salt, fresh, False))
    return out
