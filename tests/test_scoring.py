"""The leaderboard's scores and statistics, on fixtures, against scipy and rliable where they overlap."""

from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np
import pytest
from scipy import stats

from zoe_env.leaderboard import scoring
from zoe_env.leaderboard.suite import Rule

pytestmark = pytest.mark.core  # no MuJoCo, no SB3: make test-core

RULE = Rule(bootstrap_resamples=4000)


def test_a_failure_scores_zero_and_a_score_is_bounded_and_monotone():
    assert scoring.episode_score(RULE, "feedforward", None, None) == 0.0
    assert scoring.episode_score(RULE, "path_following", 0.01, None) == 0.0  # no cross-track measured
    errors = np.geomspace(1e-4, 100.0, 400)
    ff = [scoring.episode_score(RULE, "feedforward", e, None) for e in errors]
    assert all(0.0 <= s <= 1.0 for s in ff)
    assert all(a >= b for a, b in itertools.pairwise(ff))  # monotone: a larger error never scores more
    assert ff[0] == 1.0 and ff[-1] == 0.0  # at the floor 1, beyond the cap 0
    assert scoring.episode_score(RULE, "feedforward", RULE.heading_floor_deg, None) == 1.0
    assert scoring.episode_score(RULE, "feedforward", RULE.heading_cap_deg, None) == pytest.approx(0.0)
    mid = math.sqrt(RULE.heading_floor_deg * RULE.heading_cap_deg)  # log-linear: the geometric middle
    assert scoring.episode_score(RULE, "feedforward", mid, None) == pytest.approx(0.5)
    # the path-following score is monotone in each of its two errors
    pf = [
        [scoring.episode_score(RULE, "path_following", e, x) for x in (0.01, 0.1, 0.5, 2.0)]
        for e in (0.01, 1.0, 20.0)
    ]
    assert all(row == sorted(row, reverse=True) for row in pf)
    assert all(list(col) == sorted(col, reverse=True) for col in zip(*pf, strict=True))
    assert pf[0][0] == 1.0 and pf[-1][-1] == 0.0


def _summary(final_deg: float, rms: float = 0.2, completed: bool = True, failure: str | None = None) -> dict:
    return {
        "completed": completed,
        "failure": failure,
        "final_heading_error_deg": final_deg,
        "rms_cross_track_m": rms,
    }


def test_an_episode_is_scored_on_its_run_against_its_reference_and_each_failure_is_named():
    run, ref = _summary(-3.0, rms=0.4), _summary(1.5, rms=0.05)
    ff = scoring.score_episode(RULE, "feedforward", run, ref)
    assert ff.failure is None and ff.heading_error_deg == 4.5 and ff.rms_cross_track_m == 0.4
    assert ff.score == scoring.episode_score(RULE, "feedforward", 4.5, None)
    pf = scoring.score_episode(RULE, "path_following", run, ref)
    assert pf.score == scoring.episode_score(RULE, "path_following", 4.5, 0.4)
    worse = scoring.score_episode(
        RULE, "path_following", _summary(-3.0, rms=0.8), ref
    )  # the run's RMS counts
    assert worse.score < pf.score and worse.heading_error_deg == 4.5
    # the reference run's heading error is taken off: an error both runs share costs nothing
    assert scoring.score_episode(RULE, "feedforward", _summary(7.0), _summary(7.0)).score == 1.0
    assert scoring.score_episode(RULE, "feedforward", run, _summary(1.4)).score > ff.score
    cases = {
        "missing": (None, ref),
        "rollover": (_summary(0.0, completed=False, failure="rollover"), ref),
        "incomplete": (_summary(0.0, completed=False), ref),
        "reference_stuck": (run, _summary(0.0, completed=False, failure="stuck")),
        "reference_incomplete": (run, _summary(0.0, completed=False)),
        "non_finite": (_summary(math.nan), ref),
    }
    for failure, (a, b) in cases.items():
        for track in ("feedforward", "path_following"):
            scored = scoring.score_episode(RULE, track, a, b)
            assert scored.failure == failure and scored.heading_error_deg is None
            assert scored.score == RULE.failure_score
    assert scoring.score_episode(RULE, "feedforward", *cases["missing"][::-1]).failure == "missing"
    # a run that completed keeps its cross-track error even when its reference failed
    assert scoring.score_episode(RULE, "path_following", *cases["reference_stuck"]).rms_cross_track_m == 0.4


def _fixture(seed: int = 0) -> tuple[dict[str, np.ndarray], list[str]]:
    rng = np.random.default_rng(seed)
    strata = [s for s in ("ramp", "rough", "step", "arc") for _ in range(10)]
    good = np.clip(rng.normal(0.7, 0.15, 40), 0, 1)
    return {
        "good": good,
        "worse": np.clip(good - 0.15 + rng.normal(0, 0.05, 40), 0, 1),
        "noise": rng.uniform(0, 0.6, 40),
    }, strata


def test_identical_entries_differ_by_exactly_nothing():
    entries, strata = _fixture()
    _, pairs = scoring.compare({"a": entries["good"], "b": entries["good"].copy()}, strata, RULE)
    (pair,) = pairs
    assert pair.diff == 0.0 and pair.ci == (0.0, 0.0) and pair.poi == 0.5 and pair.p == 1.0
    assert not pair.significant
    assert scoring.holm_rank_groups(["a", "b"], pairs) == {"a": 1, "b": 1}


def test_the_score_is_the_mean_of_stratum_means_with_a_stratified_ci():
    entries, strata = _fixture()
    scores, _ = scoring.compare(entries, strata, RULE)
    g = entries["good"]
    per = [
        g[[i for i, s in enumerate(strata) if s == name]].mean() for name in ("arc", "ramp", "rough", "step")
    ]
    assert scores["good"].score == pytest.approx(100 * np.mean(per))
    low, high = scores["good"].ci
    assert low < scores["good"].score < high


def test_the_stratified_bootstrap_agrees_with_scipys_on_one_stratum():
    rng = np.random.default_rng(3)
    x = rng.uniform(0, 1, 30)
    ours = scoring.compare({"x": x}, ["only"] * 30, RULE)[0]["x"].ci
    theirs = stats.bootstrap(
        (x,),
        np.mean,
        n_resamples=RULE.bootstrap_resamples,
        method="percentile",
        random_state=np.random.default_rng(1),
    ).confidence_interval
    se = 100 * x.std(ddof=1) / math.sqrt(x.size)
    assert ours[0] == pytest.approx(100 * theirs.low, abs=0.25 * se)
    assert ours[1] == pytest.approx(100 * theirs.high, abs=0.25 * se)


def test_the_paired_bootstrap_agrees_with_scipys_paired_bootstrap_on_one_stratum():
    rng = np.random.default_rng(4)
    a = rng.uniform(0, 1, 30)
    b = np.clip(a - 0.05 + rng.normal(0, 0.1, 30), 0, 1)
    _, (pair,) = scoring.compare({"a": a, "b": b}, ["only"] * 30, RULE)
    theirs = stats.bootstrap(
        (a, b),
        lambda x, y, axis=-1: np.mean(x, axis=axis) - np.mean(y, axis=axis),
        paired=True,
        vectorized=True,
        n_resamples=RULE.bootstrap_resamples,
        method="percentile",
        random_state=np.random.default_rng(2),
    ).confidence_interval
    se = 100 * (a - b).std(ddof=1) / math.sqrt(a.size)
    assert pair.diff == pytest.approx(100 * (a - b).mean())
    assert pair.ci[0] == pytest.approx(100 * theirs.low, abs=0.25 * se)
    assert pair.ci[1] == pytest.approx(100 * theirs.high, abs=0.25 * se)
    # pairing matters: the unpaired spread of the same difference is far wider
    assert pair.se < 0.6 * 100 * math.sqrt(a.var(ddof=1) / a.size + b.var(ddof=1) / b.size)


def test_the_probability_of_improvement_is_rliables():
    from rliable import metrics

    entries, strata = _fixture(5)
    a, b = entries["good"], entries["noise"]
    codes = np.unique(strata, return_inverse=True)[1]
    ours = scoring.probability_of_improvement(a, b, codes)
    # rliable takes (runs, tasks) matrices: the strata as its tasks
    matrix = lambda v: np.stack([v[codes == k] for k in range(4)], axis=1)  # noqa: E731
    assert ours == pytest.approx(float(metrics.probability_of_improvement(matrix(a), matrix(b))), abs=1e-12)


def test_holm_ranks_a_clear_ordering_and_groups_what_it_cannot_separate():
    entries, strata = _fixture()
    entries["good_twin"] = np.clip(entries["good"] + np.random.default_rng(9).normal(0, 0.005, 40), 0, 1)
    _, pairs = scoring.compare(entries, strata, RULE)
    ranks = scoring.holm_rank_groups(list(entries), pairs)
    assert ranks["good"] == ranks["good_twin"] == 1  # not separable: one group, no tie broken
    assert ranks["worse"] == 3 and ranks["noise"] == 4  # three entries significantly better
    by_pair = {(c.a, c.b): c for c in pairs}
    assert by_pair[("good", "worse")].significant and not by_pair[("good", "good_twin")].significant
    mdd = scoring.min_detectable_difference(pairs, RULE.confidence)
    assert mdd is not None and 0.0 < mdd < 30.0


def test_holms_correction_is_stricter_than_each_test_alone():
    pairs = [
        scoring.Comparison("a", f"b{k}", 1.0, (0.1, 2.0), p, 0.5, 0.6)
        for k, p in enumerate((0.01, 0.02, 0.04))
    ]
    corrected = scoring.holm(pairs, 0.05)
    # 0.01 < 0.05/3, 0.02 < 0.05/2, then 0.04 < 0.05/1: all three
    assert [c.significant for c in corrected] == [True, True, True]
    # with 0.03, 0.02, 0.04 the smallest, 0.02, is not under 0.05/3: the step-down stops at once
    stopped = scoring.holm([dataclasses.replace(pairs[0], p=0.03), *pairs[1:]], 0.05)
    assert [c.significant for c in stopped] == [False, False, False]


def test_performance_profiles_count_failures_as_never_within_tolerance():
    profile = scoring.performance_profile([0.1, 1.0, None, 5.0], [0.05, 0.1, 1.0, 10.0])
    assert profile == [0.0, 0.25, 0.5, 0.75]


# -- the fresh-seed audit's test -------------------------------------------------------------------


def _audit_draw(rng: np.random.Generator, shift: float = 0.0, fresh: int = 3, fixed: int = 10):
    """One synthetic audit: 8 strata, an entry and a correlated honest reference; fixed scores shifted."""
    level = rng.uniform(0.3, 0.8, 8)
    fl, rl = np.repeat(np.arange(8), fixed), np.repeat(np.arange(8), fresh)
    common = level[np.r_[fl, rl]] + rng.normal(0, 0.2, fl.size + rl.size)
    own = np.clip(common + rng.normal(0, 0.05, common.size), 0, 1)
    ref = np.clip(common + rng.normal(0, 0.05, common.size) - 0.1, 0, 1)
    own_fixed = np.minimum(own[: fl.size] + shift, 1.0)
    return own_fixed, fl, own[fl.size :], rl, {"ref": (ref[: fl.size], ref[fl.size :])}


def test_the_audit_flags_an_honest_entry_at_most_alpha_of_the_time_and_pairs_to_see_small_cheats():
    rng = np.random.default_rng(7)
    honest = [scoring.audit_test(*_audit_draw(rng), permutations=199, seed=k) for k in range(300)]
    rate = np.mean([t.flagged for t in honest])
    assert rate <= scoring.AUDIT_ALPHA + 0.02, rate  # 300 draws: about 1.3 points of noise
    assert all(t.reference == "ref" for t in honest)  # the paired difference spreads less
    cheats = [scoring.audit_test(*_audit_draw(rng, shift=0.05), permutations=199, seed=k) for k in range(100)]
    assert np.mean([t.flagged for t in cheats]) >= 0.8
    # unpaired, the same 5-point cheat hides in the episodes' spread
    alone = [
        scoring.audit_test(*_audit_draw(rng, shift=0.05)[:4], permutations=199, seed=k) for k in range(100)
    ]
    assert np.mean([t.flagged for t in alone]) < np.mean([t.flagged for t in cheats]) - 0.3


def test_the_audits_permutation_p_values_match_scipys_exact_tests_on_one_stratum():
    rng = np.random.default_rng(3)
    fixed, fresh = rng.normal(0.6, 0.2, 9), rng.normal(0.45, 0.2, 4)
    t = scoring.audit_test(fixed, ["s"] * 9, fresh, ["s"] * 4, permutations=19999, seed=1)
    exact_rank = stats.mannwhitneyu(fixed, fresh, alternative="greater", method="exact").pvalue
    exact_mean = stats.permutation_test(
        (fixed, fresh),
        lambda a, b: np.mean(a) - np.mean(b),
        permutation_type="independent",
        alternative="greater",
        n_resamples=np.inf,
    ).pvalue
    assert t.p_rank == pytest.approx(exact_rank, abs=0.01)
    assert t.p_mean == pytest.approx(exact_mean, abs=0.01)
    assert t.gap == pytest.approx(100 * (fixed.mean() - fresh.mean()))


def test_the_audits_choice_of_reference_cannot_depend_on_which_episodes_are_fresh():
    rng = np.random.default_rng(5)
    own_fixed, fl, own_fresh, rl, refs = _audit_draw(rng)
    chosen = scoring.audit_test(own_fixed, fl, own_fresh, rl, refs, permutations=99).reference
    # the same pooled episodes, labelled otherwise: stratum 0's first fixed and first fresh swapped
    i, j = int(np.flatnonzero(fl == 0)[0]), int(np.flatnonzero(rl == 0)[0])
    a, b = own_fixed.copy(), own_fresh.copy()
    a[i], b[j] = own_fresh[j], own_fixed[i]
    (rf, rr) = refs["ref"]
    rf2, rr2 = rf.copy(), rr.copy()
    rf2[i], rr2[j] = rr[j], rf[i]
    assert scoring.audit_test(a, fl, b, rl, {"ref": (rf2, rr2)}, permutations=99).reference == chosen
    with pytest.raises(ValueError, match="not scored the same episodes"):
        scoring.audit_test(own_fixed, fl, own_fresh, rl, {"ref": (rf[:-1], rr)})
    with pytest.raises(ValueError, match="no stratum has fresh"):
        scoring.audit_test(own_fixed, fl, own_fresh, rl + 100)
