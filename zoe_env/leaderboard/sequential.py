"""A sequential paired test: decide one entry against another on as few of a suite's episodes as it takes.

The suite's episodes are dealt into rounds, each holding one episode of every stratum (a
stratum's cases taken in turn), so that a round's mean over strata estimates the same difference
as the suite's score. After each round from :data:`FIRST_LOOK` on, a paired t statistic over the
rounds' differences is compared with a group-sequential boundary of Wang & Tsiatis's family
(shape :data:`BOUNDARY_SHAPE`: 0 is O'Brien & Fleming's, 0.5 Pocock's) over every look the tier
allows, placed by simulating the looks' t statistics on normal rounds: the chance of declaring a
difference that is not there is ``alpha`` for normal rounds however many looks are taken, and
the interval printed at any look is a repeated confidence interval (Jennison & Turnbull), valid
at whichever look the comparison stops. On the suite's own differences (bounded, skewed, not
normal) the rate is measured, not guaranteed: 4.8-7.1 % over heading-v1's pairs, the excess one
way on skewed pairs, as the fixed design's t test has it (``benchmarks/sequential_decision.py``).
The difference printed at an early stop is biased away from 0, as any stopped estimate is. The episodes
that do not fill a round (a stratum with more episodes than the smallest) are not used.

Nothing here runs an episode: :func:`decide` takes the rounds' differences, and
:func:`simulate` measures its error rate and its time to a decision on differences it is given.
"""

from __future__ import annotations

import functools
import math
from collections import defaultdict
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import stats

__all__ = [
    "BOUNDARY_SHAPE",
    "FIRST_LOOK",
    "SEQUENTIAL_ALPHA",
    "Decision",
    "boundaries",
    "decide",
    "rounds",
    "simulate",
]

SEQUENTIAL_ALPHA = 0.05  # two-sided, per track: the chance of a false decision, all looks together
FIRST_LOOK = 3  # rounds before the first look: a paired t needs a spread, and two rounds give one df
BOUNDARY_SHAPE = 0.0  # Wang-Tsiatis shape: chosen by benchmarks/sequential_decision.py on tuning seeds
_WALKS = 200_000  # simulated sequences of looks that place the boundary (its alpha to +-0.001)


@dataclass(frozen=True)
class Decision:
    """Where a sequential comparison stands after ``rounds_run`` of ``max_rounds`` rounds."""

    rounds_run: int
    max_rounds: int
    difference: float  # the mean of the rounds' differences (points: entry - against)
    low: float  # the simultaneous (1 - alpha) interval's ends; nan before the first look
    high: float
    verdict: str  # "better", "worse" (the entry against the other), "undecided" (so far)
    alpha: float

    @property
    def final(self) -> bool:
        """Whether the comparison is over: decided, or every round run."""
        return self.verdict != "undecided" or self.rounds_run >= self.max_rounds


def rounds(episodes: Sequence[Any]) -> list[list[Any]]:
    """Deal ``episodes`` (each with ``stratum`` and ``case``, in the suite's order) into rounds of
    one episode per stratum, each stratum's cases in proportion to their episodes; as many rounds
    as the smallest stratum fills (the others' last episodes are not used)."""
    by_stratum: dict[str, dict[str, list[Any]]] = defaultdict(lambda: defaultdict(list))
    for ep in episodes:
        by_stratum[ep.stratum][ep.case].append(ep)
    dealt: dict[str, list[Any]] = {}
    for stratum, cases in by_stratum.items():
        # each case's j-th episode at (j + 1/2) / its count: every prefix holds the cases in the
        # shares the stratum's mean gives them (to within one episode)
        keyed = [
            ((j + 0.5) / len(eps), k, ep) for k, eps in enumerate(cases.values()) for j, ep in enumerate(eps)
        ]
        dealt[stratum] = [ep for _, _, ep in sorted(keyed, key=lambda t: (t[0], t[1]))]
    if not dealt:
        return []
    count = min(len(order) for order in dealt.values())
    return [[dealt[s][r] for s in dealt] for r in range(count)]


@functools.lru_cache(maxsize=32)
def boundaries(
    max_rounds: int, alpha: float = SEQUENTIAL_ALPHA, shape: float = BOUNDARY_SHAPE
) -> tuple[float, ...]:
    """Return the critical |t| at each look, after rounds ``FIRST_LOOK`` to ``max_rounds``.

    Each look's boundary is the t quantile (at its n - 1 degrees of freedom) of the tail of the
    normal boundary z_n = C (n / max_rounds)^(shape - 1/2); C is such that the paired t statistics
    of normal rounds (each look's mean over its own estimated spread, correlated as the looks
    share their rounds) cross it at some look with probability ``alpha``. A fixed seed gives the
    same boundary on every machine.
    """
    if not 0.0 < alpha < 1.0:
        raise ValueError(f"alpha must be in (0, 1), got {alpha!r}")
    if max_rounds < FIRST_LOOK:
        raise ValueError(
            f"a sequential comparison needs at least {FIRST_LOOK} rounds, the tier has {max_rounds}"
        )
    n = np.arange(FIRST_LOOK, max_rounds + 1)
    steps = np.random.default_rng(0).standard_normal((_WALKS, max_rounds))
    total = np.cumsum(steps, axis=1)[:, n - 1]
    squares = np.cumsum(steps**2, axis=1)[:, n - 1]
    mean = total / n
    sd = np.sqrt(np.maximum(squares - n * mean**2, 0.0) / (n - 1))  # rounding never below 0
    t = np.abs(mean) / (sd / np.sqrt(n))
    z = stats.norm.isf(stats.t.sf(t, n - 1))  # each look's t as the normal deviate of equal tail
    profile = (n / max_rounds) ** (shape - 0.5)
    c = float(np.quantile(np.max(z / profile, axis=1), 1.0 - alpha))
    return tuple(float(x) for x in stats.t.isf(stats.norm.sf(c * profile), n - 1))


def decide(
    differences: Sequence[float],
    max_rounds: int,
    alpha: float = SEQUENTIAL_ALPHA,
    shape: float = BOUNDARY_SHAPE,
) -> Decision:
    """Return the decision after the rounds' ``differences`` (points, entry - against), of ``max_rounds``."""
    n = len(differences)
    if max_rounds < FIRST_LOOK:
        raise ValueError(
            f"a sequential comparison needs at least {FIRST_LOOK} rounds, the tier has {max_rounds}"
        )
    if not 0 < n <= max_rounds:
        raise ValueError(f"{n} rounds' differences for a comparison of {max_rounds} rounds")
    values = np.asarray(differences, dtype=float)
    if not np.all(np.isfinite(values)):
        raise ValueError(f"a round's difference is not finite: {differences!r}")
    mean = float(values.mean())
    if n < FIRST_LOOK:
        return Decision(n, max_rounds, mean, math.nan, math.nan, "undecided", alpha)
    half = boundaries(max_rounds, alpha, shape)[n - FIRST_LOOK] * float(values.std(ddof=1)) / math.sqrt(n)
    low, high = mean - half, mean + half
    verdict = "better" if low > 0 else "worse" if high < 0 else "undecided"
    return Decision(n, max_rounds, mean, low, high, verdict, alpha)


def simulate(
    draw: Callable[[np.random.Generator, tuple[int, int]], np.ndarray],
    max_rounds: int,
    trials: int,
    seed: int,
    alpha: float = SEQUENTIAL_ALPHA,
    shape: float = BOUNDARY_SHAPE,
    fixed: bool = False,
) -> dict[str, float]:
    """Run the sequential test on ``trials`` comparisons whose rounds' differences ``draw(rng, (trials,
    max_rounds))`` gives; return the shares decided each way and the mean rounds run (what
    :func:`decide` would conclude look by look, vectorised). ``fixed``: the fixed design instead,
    one paired t test at ``alpha`` after the last round, to compare with."""
    values = np.asarray(draw(np.random.default_rng(seed), (trials, max_rounds)), dtype=float)
    if values.shape != (trials, max_rounds):
        raise ValueError(f"draw gave shape {values.shape}, not {(trials, max_rounds)}")
    if fixed:
        looks = {max_rounds: float(stats.t.ppf(1.0 - alpha / 2.0, max_rounds - 1))}
    else:
        looks = dict(
            zip(range(FIRST_LOOK, max_rounds + 1), boundaries(max_rounds, alpha, shape), strict=True)
        )
    verdict = np.zeros(trials, dtype=int)  # +1 better, -1 worse, 0 undecided
    spent = np.full(trials, max_rounds)
    for n, crit in looks.items():
        head = values[:, :n]
        mean = head.mean(axis=1)
        half = crit * head.std(axis=1, ddof=1) / math.sqrt(n)
        now = (verdict == 0) & ((mean - half > 0) | (mean + half < 0))
        verdict[now] = np.where(mean[now] > 0, 1, -1)
        spent[now] = n
    return {
        "better": float(np.mean(verdict == 1)),
        "worse": float(np.mean(verdict == -1)),
        "mean_rounds": float(spent.mean()),
    }
