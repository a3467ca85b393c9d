"""Scores and the statistics that tell entries apart: pure numpy and scipy, no MuJoCo.

Every entry of a track runs the same episodes, so the statistics are paired: one set of bootstrap
resamples (episodes drawn with replacement within each stratum) serves every entry, and a
pair's difference is taken resample by resample. What scipy and rliable do is theirs
(:func:`scipy.stats.mannwhitneyu` for the probability of improvement, as rliable defines it);
what they do not (resampling within strata, the same resamples for every entry, Holm's rank
groups) is written here and tested against them where they overlap.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from zoe_env.leaderboard.suite import Rule

__all__ = [
    "AUDIT_ALPHA",
    "AuditTest",
    "Comparison",
    "ScoredEpisode",
    "Scores",
    "audit_test",
    "compare",
    "episode_score",
    "holm_rank_groups",
    "log_score",
    "mean_over_strata",
    "min_detectable_difference",
    "performance_profile",
    "probability_of_improvement",
    "resample_indices",
    "score_episode",
]

FloatArray = NDArray[np.float64]
# The fresh-seed audit: the false-flag rate it allows an honest entry (one-sided, both of its tests
# together; 4 %, under the 5 % it must not pass, so that no simulation's noise carries it over),
# and the label permutations that give each test's p-value
AUDIT_ALPHA = 0.04
AUDIT_PERMUTATIONS = 1999
Z_POWER_80 = 0.8416212335729143  # the standard normal's 80th percentile: 80 % power


def log_score(error: float, floor: float, cap: float) -> float:
    """Return clip(1 - log(e / floor) / log(cap / floor), 0, 1) of an error ``e``: 1 at or under the floor."""
    if not math.isfinite(error):
        return 0.0
    e = abs(error)
    if e <= floor:
        return 1.0
    return min(max(1.0 - math.log(e / floor) / math.log(cap / floor), 0.0), 1.0)


def episode_score(
    rule: Rule, track: str, heading_error_deg: float | None, rms_cross_track_m: float | None
) -> float:
    """Return one episode's score in [0, 1]; an error of None (a failed run) scores the failure score.

    ``heading_error_deg`` is the final heading error against the reference run, on the truth.
    The feedforward track scores it alone; the path-following track the mean of its score and
    the RMS cross-track error's.
    """
    if heading_error_deg is None or (track == "path_following" and rms_cross_track_m is None):
        return rule.failure_score
    heading = log_score(heading_error_deg, rule.heading_floor_deg, rule.heading_cap_deg)
    if track == "feedforward":
        return heading
    assert rms_cross_track_m is not None
    cross = log_score(rms_cross_track_m, rule.cross_track_floor_m, rule.cross_track_cap_m)
    return 0.5 * (heading + cross)


@dataclass(frozen=True)
class ScoredEpisode:
    """One episode of a suite scored: its run paired with the same seed's reference run."""

    failure: str | None  # None; "missing"; the run's failure; or "reference_" and the reference run's
    heading_error_deg: float | None  # |the run's final heading error - the reference's|; None: a failure
    rms_cross_track_m: float | None  # the run's, whenever it completed
    score: float  # in [0, 1]: episode_score() of the two errors


def score_episode(
    rule: Rule, track: str, run: Mapping[str, Any] | None, reference: Mapping[str, Any] | None
) -> ScoredEpisode:
    """Pair a run with its reference run and score the episode on ``track``.

    ``run`` and ``reference`` hold :class:`zoe_env.rollout.EpisodeSummary`'s names (a store row
    does, and ``EpisodeSummary.as_dict()``): ``completed``, ``failure``,
    ``final_heading_error_deg``, ``rms_cross_track_m``; None is a run that is missing. Every
    score of the project (the board, ``zoe evaluate``, the training reward, the tuning and the
    studies) is this function's.
    """
    if run is None or reference is None:
        failure: str | None = "missing"
    elif not run["completed"]:
        failure = run["failure"] or "incomplete"
    elif not reference["completed"]:
        failure = f"reference_{reference['failure'] or 'incomplete'}"
    else:
        failure = None
    rms = float(run["rms_cross_track_m"]) if run is not None and run["completed"] else None
    error = None
    if failure is None:
        assert run is not None and reference is not None
        error = abs(float(run["final_heading_error_deg"]) - float(reference["final_heading_error_deg"]))
        if not math.isfinite(error):
            error, failure = None, "non_finite"
    return ScoredEpisode(failure, error, rms, episode_score(rule, track, error, rms))


def resample_indices(strata: Sequence[int] | NDArray[Any], resamples: int, seed: int) -> NDArray[np.int64]:
    """Return (resamples, n) episode indices, each row drawn with replacement within each stratum.

    ``strata[i]`` is episode i's stratum; a resample keeps every stratum's episode count.
    """
    labels = np.asarray(strata)
    rng = np.random.default_rng(seed)
    out = np.empty((resamples, labels.size), dtype=np.int64)
    for label in np.unique(labels):
        members = np.flatnonzero(labels == label)
        out[:, members] = members[rng.integers(0, members.size, size=(resamples, members.size))]
    return out


def mean_over_strata(scores: FloatArray, labels: Sequence[Any] | NDArray[Any]) -> FloatArray:
    """Return 100 x the mean over strata of each stratum's mean, over the last axis of ``scores``
    (``labels``: each episode's stratum): an entry's score, as the suite's rule defines it."""
    labels = np.asarray(labels)
    uniq = np.unique(labels)
    per = [scores[..., labels == label].mean(axis=-1) for label in uniq]
    return np.asarray(100.0 * np.mean(per, axis=0))


@dataclass(frozen=True)
class Scores:
    """One entry's episode scores on a track, in the suite's episode order, and its bootstrap."""

    scores: FloatArray  # (n,) in [0, 1]
    score: float  # points, 0..100
    ci: tuple[float, float]
    boot: FloatArray  # (resamples,) the score of each resample


@dataclass(frozen=True)
class Comparison:
    """Two entries on one track: the paired difference a - b (points), its CI and test."""

    a: str
    b: str
    diff: float
    ci: tuple[float, float]
    p: float  # two-sided, from the paired bootstrap
    se: float  # the bootstrap standard error of the difference
    poi: float  # rliable's probability of improvement of a over b
    significant: bool = False  # after Holm's correction over every pair of the track


def probability_of_improvement(a: FloatArray, b: FloatArray, labels: NDArray[Any]) -> float:
    """Return P(X > Y) + P(X = Y) / 2 of a's episodes over b's, averaged over strata (rliable's)."""
    from scipy.stats import mannwhitneyu

    values = []
    for label in np.unique(labels):
        x, y = a[labels == label], b[labels == label]
        u = mannwhitneyu(x, y, alternative="two-sided").statistic  # pairs x > y, ties counted half
        values.append(float(u) / (x.size * y.size))
    return float(np.mean(values))


def compare(
    entries: Mapping[str, FloatArray], strata: Sequence[Any], rule: Rule
) -> tuple[dict[str, Scores], list[Comparison]]:
    """Return every entry's score with its stratified bootstrap CI, and every pair's paired comparison.

    ``entries`` maps a name to its episode scores (all of one length, in the order ``strata``
    labels); one set of resamples serves every entry.
    """
    labels = np.asarray(strata)
    codes = np.unique(labels, return_inverse=True)[1]
    idx = resample_indices(codes, rule.bootstrap_resamples, rule.bootstrap_seed)
    tail = 100.0 * (1.0 - rule.confidence) / 2.0
    out: dict[str, Scores] = {}
    for name, raw in entries.items():
        s = np.asarray(raw, dtype=np.float64)
        if s.shape != labels.shape:
            raise ValueError(f"entry {name!r} has {s.size} episode scores, the track {labels.size}")
        boot = mean_over_strata(s[idx], codes)
        low, high = np.percentile(boot, [tail, 100.0 - tail])
        out[name] = Scores(s, float(mean_over_strata(s, codes)), (float(low), float(high)), boot)
    pairs = []
    names = list(out)
    for i, a in enumerate(names):
        for b in names[i + 1 :]:
            d = out[a].boot - out[b].boot
            diff = out[a].score - out[b].score
            low, high = np.percentile(d, [tail, 100.0 - tail])
            p = min(1.0, 2.0 * min(float(np.mean(d <= 0.0)), float(np.mean(d >= 0.0))))
            poi = probability_of_improvement(out[a].scores, out[b].scores, codes)
            pairs.append(Comparison(a, b, diff, (float(low), float(high)), p, float(np.std(d)), poi))
    return out, holm(pairs, 1.0 - rule.confidence)


def holm(pairs: list[Comparison], alpha: float) -> list[Comparison]:
    """Return ``pairs`` with ``significant`` set by Holm's step-down correction at level ``alpha``."""
    order = sorted(range(len(pairs)), key=lambda k: pairs[k].p)
    significant = [False] * len(pairs)
    m = len(pairs)
    for rank, k in enumerate(order):
        if pairs[k].p > alpha / (m - rank):
            break
        significant[k] = True
    return [
        Comparison(c.a, c.b, c.diff, c.ci, c.p, c.se, c.poi, sig)
        for c, sig in zip(pairs, significant, strict=True)
    ]


def holm_rank_groups(names: Sequence[str], pairs: Sequence[Comparison]) -> dict[str, int]:
    """Return each entry's rank: 1 + the number of entries significantly better than it."""
    better = {name: 0 for name in names}
    for c in pairs:
        if c.significant:
            better[c.b if c.diff > 0 else c.a] += 1
    return {name: 1 + better[name] for name in names}


def min_detectable_difference(pairs: Sequence[Comparison], confidence: float) -> float | None:
    """Return what a paired test at ``confidence`` detects with 80 % power, from the median pair's spread."""
    if not pairs:
        return None
    from scipy.stats import norm

    z = float(norm.ppf(1.0 - (1.0 - confidence) / 2.0))
    return (z + Z_POWER_80) * float(np.median([c.se for c in pairs]))


def performance_profile(errors_deg: Sequence[float | None], taus: Sequence[float]) -> list[float]:
    """Return, per tolerance τ (deg), the fraction of episodes whose error is at most τ (a failure: never)."""
    e = np.array([math.inf if x is None else abs(x) for x in errors_deg], dtype=np.float64)
    if e.size == 0:
        return [0.0 for _ in taus]
    return [float(np.mean(e <= tau)) for tau in taus]


@dataclass(frozen=True)
class AuditTest:
    """The audit's verdict on one entry and track: does it score better on the seeds it could know?

    ``gap`` is the entry's own fixed - fresh score (points, mean over strata); the tests run on
    its paired difference from ``reference`` (an honest entry's score on the same episodes; None:
    its own scores), whose spread across episodes is smaller. ``p_mean`` tests the mean of that
    difference, ``p_rank`` its within-stratum ranks (which a bimodal, perfect-or-fail pattern
    cannot hide from); flagged when either is at most ``AUDIT_ALPHA / 2``.
    """

    gap: float
    reference: str | None
    p_mean: float
    p_rank: float
    flagged: bool
    fixed_episodes: int
    fresh_episodes: int


def _audit_statistics(
    values: list[FloatArray], ranks: list[FloatArray], fresh: list[NDArray[np.bool_]]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Return the mean and rank statistics (fixed minus fresh, mean over strata) for each labelling.

    ``fresh[k]`` is a (labellings, n_k) mask of stratum k's fresh episodes.
    """
    mean_stat, rank_stat = 0.0, 0.0
    for x, r, mask in zip(values, ranks, fresh, strict=True):
        m = mask.sum(axis=1)
        n = mask.shape[1]
        fresh_x, fresh_r = (mask * x).sum(axis=1), (mask * r).sum(axis=1)
        mean_stat = mean_stat + (x.sum() - fresh_x) / (n - m) - fresh_x / m
        rank_stat = rank_stat + ((r.sum() - fresh_r) / (n - m) - fresh_r / m) / n
    k = len(values)
    return np.asarray(mean_stat) / k, np.asarray(rank_stat) / k


def audit_test(
    fixed: Sequence[float] | FloatArray,
    fixed_labels: Sequence[Any],
    fresh: Sequence[float] | FloatArray,
    fresh_labels: Sequence[Any],
    references: Mapping[str, tuple[Sequence[float] | FloatArray, Sequence[float] | FloatArray]] | None = None,
    permutations: int = AUDIT_PERMUTATIONS,
    seed: int = 0,
    alpha: float = AUDIT_ALPHA,
) -> AuditTest:
    """Test whether an entry scores higher on its fixed episodes than on its fresh ones.

    Per-episode scores in [0, 1]; ``references`` maps honest entries to their (fixed, fresh)
    scores on the same episodes. An honest entry's fixed and fresh episodes of a stratum are
    exchangeable (fresh seeds are drawn and screened as the suite's were), so permuting the
    fixed/fresh labels within each stratum gives each test's null distribution, whatever the
    scores' spread: an honest entry is flagged at most ``alpha`` of the time. The reference is
    chosen by the pooled within-stratum spread of the difference, which no labelling changes,
    so the choice keeps the test exact. Only strata with both kinds of episode count.
    """
    from scipy.stats import rankdata

    own_fixed, own_fresh = np.asarray(fixed, dtype=np.float64), np.asarray(fresh, dtype=np.float64)
    fl, rl = np.asarray(fixed_labels), np.asarray(fresh_labels)
    if own_fixed.shape != fl.shape or own_fresh.shape != rl.shape:
        raise ValueError("audit_test: each score needs its stratum label")
    strata = [s for s in dict.fromkeys(fixed_labels) if np.any(rl == s)]
    if not strata:
        raise ValueError("no stratum has fresh episodes")
    candidates: dict[str | None, tuple[FloatArray, FloatArray]] = {
        None: (np.zeros_like(own_fixed), np.zeros_like(own_fresh))
    }
    for name, (ref_fixed, ref_fresh) in (references or {}).items():
        a, b = np.asarray(ref_fixed, dtype=np.float64), np.asarray(ref_fresh, dtype=np.float64)
        if a.shape != own_fixed.shape or b.shape != own_fresh.shape:
            raise ValueError(f"audit_test: reference {name!r} has not scored the same episodes")
        candidates[name] = (a, b)

    def pooled(name: str | None) -> list[FloatArray]:
        ref_fixed, ref_fresh = candidates[name]
        return [
            np.concatenate([(own_fixed - ref_fixed)[fl == s], (own_fresh - ref_fresh)[rl == s]])
            for s in strata
        ]

    def spread(name: str | None) -> float:
        parts = pooled(name)
        dof = sum(len(x) - 1 for x in parts)
        return float(sum(((x - x.mean()) ** 2).sum() for x in parts) / max(dof, 1))

    reference = min(candidates, key=lambda n: (spread(n), n or ""))
    values = pooled(reference)
    ranks = [rankdata(x) for x in values]
    observed = [
        np.r_[np.zeros(int(np.sum(fl == s))), np.ones(int(np.sum(rl == s)))].astype(bool) for s in strata
    ]
    rng = np.random.default_rng(seed)
    shuffled = [rng.permuted(np.tile(mask, (permutations, 1)), axis=1) for mask in observed]
    mean_obs, rank_obs = _audit_statistics(values, ranks, [m[None, :] for m in observed])
    mean_null, rank_null = _audit_statistics(values, ranks, shuffled)
    tol = 1e-12  # ties of the statistic count against the entry
    p_mean = float((1 + np.sum(mean_null >= mean_obs[0] - tol)) / (permutations + 1))
    p_rank = float((1 + np.sum(rank_null >= rank_obs[0] - tol)) / (permutations + 1))
    gap = 100.0 * float(
        np.mean([own_fixed[fl == s].mean() for s in strata])
        - np.mean([own_fresh[rl == s].mean() for s in strata])
    )
    return AuditTest(
        gap=gap,
        reference=reference,
        p_mean=p_mean,
        p_rank=p_rank,
        flagged=min(p_mean, p_rank) <= alpha / 2.0,
        fixed_episodes=int(sum(np.sum(fl == s) for s in strata)),
        fresh_episodes=int(sum(np.sum(rl == s) for s in strata)),
    )
