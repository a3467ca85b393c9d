"""``zoe leaderboard`` and ``zoe evaluate``: score entries on a suite, print and write the report."""

from __future__ import annotations

import argparse
import dataclasses
import logging
from typing import Any

log = logging.getLogger(__name__)

__all__ = ["add_evaluate_arguments", "add_leaderboard_arguments", "evaluate_main", "leaderboard_main"]


def _add_common(p: argparse.ArgumentParser) -> None:
    from zoe_env.leaderboard.suite import DEFAULT_SUITE

    p.add_argument(
        "--suite", default=DEFAULT_SUITE, help=f"suite name or .toml path (default {DEFAULT_SUITE})"
    )
    p.add_argument("--db", help="SQLite store (default: the user's data directory, or $ZOE_ENV_DB)")
    p.add_argument("--workers", type=int, help="local worker processes (default: all cores)")
    p.add_argument("--ray", metavar="ADDRESS", help="run the episodes as tasks on this Ray cluster")
    p.add_argument("--json", metavar="PATH", help="write the report as JSON")
    p.add_argument("--step-timeout", type=float, default=2.0, help="seconds per predict() call")
    p.add_argument("--episode-timeout", type=float, default=900.0, help="seconds per episode")


def add_leaderboard_arguments(p: argparse.ArgumentParser) -> None:
    """Add ``zoe leaderboard``'s options to ``p``."""
    p.add_argument(
        "--entry",
        action="append",
        default=[],
        metavar="SPEC",
        help="an entry: a policy SPEC as zoe evaluate --policy takes (a baseline's name, file.py, module, "
        "sb3:ALGO:model.zip, residual:DIR), repeatable; default: the shipped entries",
    )
    p.add_argument("--all", action="store_true", help="add the ablations and the heading loop to the entries")
    p.add_argument(
        "--quick", action="store_true", help="a smoke run: one seed per stratum, 2-D and 3-D only; no ranking"
    )
    p.add_argument("--markdown", metavar="PATH", help="write the report as Markdown")
    p.add_argument(
        "--readme",
        metavar="PATH",
        help="rewrite the feedforward table between PATH's generated-block markers (the README's)",
    )
    p.add_argument("--plots", metavar="DIR", help="write the per-stratum scores and profiles as PNGs")
    p.add_argument("--html", metavar="PATH", help="write the report as one self-contained web page")
    p.add_argument(
        "--against",
        metavar="SPEC",
        help="decide the one --entry against this entry alone: rounds of one episode a stratum until "
        "a sequential paired test decides each track or the suite runs out (no ranking, no audit)",
    )
    _add_common(p)


def add_evaluate_arguments(p: argparse.ArgumentParser) -> None:
    """Add ``zoe evaluate``'s options to ``p``."""
    p.add_argument(
        "--policy",
        required=True,
        metavar="SPEC",
        help="a baseline's name (kinematic_3d), file.py, module, sb3:ALGO:model.zip or residual:DIR",
    )
    p.add_argument("--stratum", metavar="NAME", help="a stratum of the suite")
    p.add_argument("--scenario", dest="stratum_alias", help=argparse.SUPPRESS)  # heading-v0's word
    p.add_argument("--track", help="the track to score (default: every track the entry runs on)")
    p.add_argument("--seeds", required=True, metavar="A-B", help="seed range, inclusive (or one seed)")
    p.add_argument(
        "--allow-suite-seeds",
        action="store_true",
        help="let the seeds include the suite's own (a look at its test set: its rows are marked)",
    )
    _add_common(p)


def _header(suite: Any) -> str:
    from zoe_env.leaderboard.report import scoring_hash
    from zoe_env.leaderboard.runner import versions

    packages = ", ".join(f"{k} {v}" for k, v in sorted(versions().items()))
    return f"suite {suite.version}, scoring {scoring_hash(suite)}; {packages}"


def _quick(suite: Any) -> Any:
    """Return ``suite`` cut to its first scored seed per stratum (the same version: its rows count)."""
    strata = {}
    for name, stratum in suite.strata.items():
        case = next(c for c in stratum.cases if c.seeds)
        strata[name] = dataclasses.replace(
            stratum, cases=(dataclasses.replace(case, seeds=case.seeds[:1], stress=()),)
        )
    return dataclasses.replace(suite, strata=strata)


def _feasible(workers: int | None) -> Any:
    """Return the audit's screening of fresh episodes: the suite's own (completion only)."""
    from zoe_env.leaderboard.screening import screen

    def feasible(episodes: list[tuple[str, Any, int]]) -> list[bool]:
        candidates = [(st, case.name, case.env_id, case.kwargs, seed) for st, case, seed in episodes]
        stress = screen(candidates, workers=workers)["stress"]
        return [seed not in stress.get(f"{st}/{case.name}", []) for st, case, seed in episodes]

    return feasible


def _write(report: dict[str, Any], args: argparse.Namespace) -> None:
    from zoe_env.leaderboard import report as rep

    print(rep.to_table(report))
    if args.markdown:
        with open(args.markdown, "w") as fh:
            fh.write(rep.to_markdown(report))
    if args.json:
        with open(args.json, "w") as fh:
            fh.write(rep.to_json(report))
    if args.plots:
        rep.plot(report, args.plots)
    if getattr(args, "html", None):
        from zoe_env.leaderboard.html import write_html

        write_html(report, args.html)
    if getattr(args, "readme", None):  # last: its markers were checked before the run
        rep.write_readme_table(report, args.readme)


def audit_tasks(audits: list[Any], references: list[Any], suite: Any, store: Any) -> list[Any]:
    """Return the audits' tasks: each entry, and the honest references beside it, on its fresh episodes."""
    from zoe_env.leaderboard.runner import plan

    tasks = []
    for sub, _salt, fresh, _recorded in audits:
        tasks += plan([sub], suite, store, fresh, purpose="audit")
        on = sub.scored_tracks(suite.tracks)
        for ref in (r for r in references if r.name != sub.name):
            tasks += plan([ref], suite, store, fresh, purpose="audit", tracks=on)
    return tasks


def unique(tasks: list[Any]) -> list[Any]:
    """Return ``tasks`` without repeats: entries audited together share their fresh episodes."""
    return list({t.key(): t for t in tasks}.values())


def leaderboard_main(args: argparse.Namespace) -> int:
    """Score the entries on the suite's tracks and print the report."""
    from zoe_env._extras import require
    from zoe_env.leaderboard import report as rep
    from zoe_env.leaderboard import sandbox
    from zoe_env.leaderboard.audit import plan_audit
    from zoe_env.leaderboard.entries import default_specs, entry_spec, is_baseline
    from zoe_env.leaderboard.runner import Limits, evaluate, plan, progress_bar
    from zoe_env.leaderboard.store import Store
    from zoe_env.leaderboard.submission import parse_submission
    from zoe_env.leaderboard.suite import load_suite

    for flag in ("html", "plots"):  # before the episodes, not after them
        if getattr(args, flag):
            require("viz", f"--{flag}", "matplotlib")
    if args.ray:
        require("cluster", "--ray", "ray")
    if args.against is not None:
        return against_main(args)
    try:
        suite = load_suite(args.suite)
        specs = [entry_spec(s) for s in args.entry] or default_specs(args.all)
        if args.quick and not args.entry:
            specs = [s for s in specs if s.endswith(("kinematic_2d.py", "kinematic_3d.py"))]
        subs = [parse_submission(s) for s in specs]
        if args.readme:
            rep.readme_block(args.readme)  # a README without its markers fails now, not after the run
    except (ValueError, OSError) as err:
        raise SystemExit(f"zoe: {err}") from None
    references = [s for s in subs if is_baseline(s.spec)]  # the audit may pair an entry with these
    names = [s.name for s in subs]
    if len(set(names)) != len(names):
        raise SystemExit(f"zoe: two entries share a name: {sorted(n for n in names if names.count(n) > 1)}")
    scored = _quick(suite) if args.quick else suite
    print(_header(suite), flush=True)
    store = Store(args.db)
    limits = Limits(step=args.step_timeout, episode=args.episode_timeout)
    tasks = plan(
        subs, suite, store, [(s.name, c, seed) for s in scored.strata.values() for c, seed in s.episodes()]
    )
    audits: list[Any] = []
    if not args.quick:
        stress = [(ep.stratum, suite.case(ep.stratum, ep.case), ep.seed) for ep in suite.stress()]
        tasks += plan(subs, suite, store, stress, with_reference=False)
        audits = plan_audit(subs, suite, store, _feasible(args.workers))
        tasks = unique(tasks + audit_tasks(audits, references, suite, store))
    try:
        ran = evaluate(tasks, store, args.workers, limits, progress_bar("tasks"), args.ray)
    except ValueError as err:
        raise SystemExit(f"zoe: {err}") from None
    for sub, salt, fresh, recorded in audits:
        if not recorded and not plan([sub], suite, store, fresh, purpose="audit"):  # every fresh row stored
            episodes = [(st, c.name, seed) for st, c, seed in fresh]
            store.record_audit(sub.name, sub.code_hash, suite.version, salt, episodes)
    entries = {s.name: s.code_hash for s in subs}
    rows = store.rows(suite.version, entries, purpose="suite")
    audit_rows = store.rows(suite.version, entries, purpose="audit")
    store.close()
    stress_keys = {(ep.stratum, ep.case, ep.seed) for ep in suite.stress()}
    stress_rows = [r for r in rows if (r["stratum"], r["case_name"], r["seed"]) in stress_keys]
    fresh_of = {sub.name: [(st, c.name, seed) for st, c, seed in fresh] for sub, _, fresh, _ in audits}
    report = rep.build_report(
        scored,
        rows,
        subs,
        [] if args.quick else stress_rows,
        audit_rows,
        fresh_of,
        sandbox.probe(),
        [r.name for r in references],
    )
    log.info("%d tasks run now; every other episode taken from %s", ran, store.path)
    if args.quick:
        report = rep.smoke(report)  # every output says so, and none ranks
    _write(report, args)
    return 0


def against_main(args: argparse.Namespace) -> int:
    """Decide one entry against another on each shared track, round by round (``--against``)."""
    import json

    from zoe_env.leaderboard.entries import entry_spec
    from zoe_env.leaderboard.report import entry_track
    from zoe_env.leaderboard.runner import Limits, evaluate, plan, progress_bar
    from zoe_env.leaderboard.sequential import BOUNDARY_SHAPE, SEQUENTIAL_ALPHA, boundaries, decide, rounds
    from zoe_env.leaderboard.store import Store
    from zoe_env.leaderboard.submission import parse_submission
    from zoe_env.leaderboard.suite import load_suite

    unused = [f"--{f}" for f in ("markdown", "readme", "plots", "html", "all", "quick") if getattr(args, f)]
    if unused:
        raise SystemExit(f"zoe: --against decides one pair and writes no report: drop {' '.join(unused)}")
    if len(args.entry) != 1:
        raise SystemExit(f"zoe: --against needs exactly one --entry to decide, got {len(args.entry)}")
    try:
        suite = load_suite(args.suite)
        sub, other = (parse_submission(entry_spec(s)) for s in (args.entry[0], args.against))
    except (ValueError, OSError) as err:
        raise SystemExit(f"zoe: {err}") from None
    if sub.name == other.name:
        raise SystemExit(f"zoe: --entry and --against are both named {sub.name!r}")
    tracks = [t for t in sub.scored_tracks(suite.tracks) if t in other.scored_tracks(suite.tracks)]
    if not tracks:
        raise SystemExit(f"zoe: {sub.name} and {other.name} share no track of {suite.name}")
    dealt = rounds(suite.episodes())
    try:
        boundaries(len(dealt))  # a suite too small to decide anything is refused before it runs
    except ValueError as err:
        raise SystemExit(f"zoe: suite {suite.name}: {err}") from None
    print(_header(suite), flush=True)
    store = Store(args.db)
    limits = Limits(step=args.step_timeout, episode=args.episode_timeout)
    differences: dict[str, list[float]] = {t: [] for t in tracks}
    decisions: dict[str, Any] = {}
    ran = 0
    for k, batch in enumerate(dealt):
        open_tracks = [t for t in tracks if t not in decisions]
        if not open_tracks:
            break
        episodes = [(ep.stratum, suite.case(ep.stratum, ep.case), ep.seed) for ep in batch]
        tasks = plan([sub, other], suite, store, episodes, tracks=open_tracks)
        try:
            ran += evaluate(
                tasks, store, args.workers, limits, progress_bar(f"round {k + 1}/{len(dealt)}"), args.ray
            )
        except ValueError as err:
            raise SystemExit(f"zoe: {err}") from None
        rows = store.rows(
            suite.version, {sub.name: sub.code_hash, other.name: other.code_hash}, purpose="suite"
        )
        for track in open_tracks:
            scores = [
                entry_track(suite, track, s, [r for r in rows if r["entry"] == s.name], batch)
                for s in (sub, other)
            ]
            if scores[0] is None or scores[1] is None:
                raise SystemExit(
                    f"zoe: round {k + 1} on {track}: an episode's rows are missing from {store.path}"
                )
            differences[track].append(100.0 * float((scores[0]["scores"] - scores[1]["scores"]).mean()))
            decision = decide(differences[track], len(dealt))
            if decision.final:
                decisions[track] = decision
    store.close()
    out = {}
    for track in tracks:
        d = decisions[track]
        words = {
            "better": f"{sub.name} is better",
            "worse": f"{sub.name} is worse",
            "undecided": "undecided: the suite ran out before the test could tell them apart",
        }[d.verdict]
        print(
            f"{track}: {sub.name} - {other.name} = {d.difference:+.1f} points "
            f"[{d.low:+.1f}, {d.high:+.1f}] after {d.rounds_run} of {d.max_rounds} rounds "
            f"({d.rounds_run * len(dealt[0])} episodes): {words}"
        )
        out[track] = {
            "entry": sub.name,
            "against": other.name,
            "verdict": d.verdict,
            "difference": d.difference,
            "interval": [d.low, d.high],
            "rounds_run": d.rounds_run,
            "max_rounds": d.max_rounds,
            "differences": differences[track],
        }
    print(
        f"Sequential paired t test over rounds of one episode a stratum (O'Brien-Fleming-type boundary, "
        f"shape {BOUNDARY_SHAPE:g}), alpha {SEQUENTIAL_ALPHA} two-sided per track for normal rounds "
        "(4.8-7.1 % measured on the suite's pairs), the interval a repeated confidence interval; a "
        f"difference stopped early is biased away from 0. {ran} tasks run now, every other episode taken "
        f"from {store.path}."
    )
    if args.json:
        with open(args.json, "w") as fh:
            header = {
                "suite": suite.version,
                "alpha": SEQUENTIAL_ALPHA,
                "boundary_shape": BOUNDARY_SHAPE,
                "boundaries": list(boundaries(len(dealt))),
                "code_hashes": {sub.name: sub.code_hash, other.name: other.code_hash},
            }
            json.dump({**header, "tracks": out}, fh, indent=1)
            fh.write("\n")
    return 0


def _log_suite_seed_look(sub: Any, stratum: str, seeds: list[int], shipped: dict[int, str]) -> None:
    """Log a look at shipped suites' seeds in each suite's test-set log (or say it could not)."""
    from zoe_env.leaderboard.screening import code_version, log_look
    from zoe_env.leaderboard.suite import load_suite, looks_path

    for name in sorted({shipped[s] for s in seeds if s in shipped}):
        suite = load_suite(name)
        mine = [s for s in seeds if shipped.get(s) == name]
        what = f"zoe evaluate --allow-suite-seeds: {sub.name} ({sub.code_hash}) on {stratum}"
        try:
            log_look(suite.path, what, "asked for with --allow-suite-seeds", mine, code_version())
        except OSError as err:
            log.error(
                "could not log this look at %s's seeds in %s (%s); log it by hand beside the result",
                name, looks_path(suite), err.strerror,
            )  # fmt: skip


def _check_loads(sub: Any, track: str, limits: Any) -> None:
    """Load the submission once, sandboxed as its episodes will be; exit naming why if it cannot."""
    from zoe_env.leaderboard.submission import PolicyFailure, PolicyProcess

    probe = PolicyProcess(sub.spec, track, limits.load, limits.step, sub.files, limits.sandbox, limits.memory)
    try:
        probe.start()
    except PolicyFailure as err:
        raise SystemExit(f"zoe evaluate: {sub.name} cannot run: {err}") from None
    finally:
        probe.close()


def _seed_range(text: str) -> list[int]:
    first, _, last = text.partition("-")
    try:
        lo, hi = int(first), int(last or first)
    except ValueError:
        raise SystemExit(f"zoe: --seeds expects A-B or one seed, got {text!r}") from None
    if hi < lo:
        raise SystemExit(f"zoe: empty seed range {text!r}")
    return list(range(lo, hi + 1))


def evaluate_main(args: argparse.Namespace) -> int:
    """Score one submission on one stratum over any seeds; print each episode and the stratum's score."""
    from zoe_env.leaderboard import scoring
    from zoe_env.leaderboard.entries import entry_spec
    from zoe_env.leaderboard.runner import Limits, evaluate, plan, progress_bar
    from zoe_env.leaderboard.store import Store
    from zoe_env.leaderboard.submission import parse_submission
    from zoe_env.leaderboard.suite import SEED_RANGES, load_suite, shipped_seeds

    stratum = args.stratum or args.stratum_alias
    if stratum is None:
        raise SystemExit("zoe evaluate: --stratum is required")
    if args.ray:
        from zoe_env._extras import require

        require("cluster", "--ray", "ray")
    try:
        suite = load_suite(args.suite)
        sub = parse_submission(entry_spec(args.policy))
    except ValueError as err:
        raise SystemExit(f"zoe: {err}") from None
    if stratum not in suite.strata:
        raise SystemExit(
            f"zoe: suite {suite.name} has no stratum {stratum!r}; it has {', '.join(suite.strata)}"
        )
    seeds = _seed_range(args.seeds)
    shipped = shipped_seeds()
    own = sorted(s for s in set(seeds) if s in suite.seeds() or s in shipped)
    if own and not args.allow_suite_seeds:
        shown = ", ".join(map(str, own[:5])) + (" ..." if len(own) > 5 else "")
        whose = sorted({shipped.get(s, suite.name) for s in own})
        raise SystemExit(
            f"zoe evaluate: seeds {shown} are the test set of {', '.join(whose)}; score other seeds "
            f"(tuning: {SEED_RANGES['tuning'].start}-{SEED_RANGES['tuning'].stop - 1}), or pass "
            "--allow-suite-seeds to look at it (the rows are marked and the look is logged)"
        )
    scored_on = sub.scored_tracks(suite.tracks)
    if args.track is not None and args.track not in scored_on:
        raise SystemExit(
            f"zoe evaluate: --track {args.track!r} is not a track {sub.name} is scored on in "
            f"{suite.name}; choose one of {', '.join(scored_on)}"
        )
    cases = suite.strata[stratum].cases
    episodes = [(stratum, cases[k % len(cases)], seed) for k, seed in enumerate(seeds)]
    tracks = [args.track] if args.track else None
    limits = Limits(step=args.step_timeout, episode=args.episode_timeout)
    _check_loads(sub, (tracks or list(sub.run_tracks(suite.tracks)))[0], limits)
    store = Store(args.db)
    tasks = plan([sub], suite, store, episodes, purpose="evaluate", tracks=tracks)
    try:
        evaluate(tasks, store, args.workers, limits, progress_bar(), args.ray)
    except ValueError as err:
        raise SystemExit(f"zoe: {err}") from None
    if own:  # the look happened: its episodes ran
        _log_suite_seed_look(sub, stratum, own, shipped)
    rows = [
        r
        for r in store.rows(suite.version, {sub.name: sub.code_hash}, purpose="evaluate")
        if r["stratum"] == stratum
    ]
    store.close()
    print(_header(suite))
    wanted = {(c.name, s) for _, c, s in episodes}
    report: dict[str, Any] = {
        "suite": suite.name,
        "version": suite.version,
        "entry": sub.name,
        "code_hash": sub.code_hash,
        "stratum": stratum,
        "tracks": {},
    }
    for track in tracks or sub.scored_tracks(suite.tracks):
        seen = "feedforward" if sub.feedforward_only else track
        by = {(r["case_name"], r["seed"], r["reference"]): r for r in rows if r["track"] == seen}
        scores = []
        listed: list[dict[str, Any]] = []
        print(f"== {sub.name} on {stratum}, {track} ==")
        for case, seed in sorted(wanted, key=lambda x: x[1]):
            run, ref = by.get((case, seed, False)), by.get((case, seed, True))
            scored = scoring.score_episode(suite.rule, track, run, ref)
            e, s, failure = scored.heading_error_deg, scored.score, scored.failure
            scores.append(s)
            shown = "-" if e is None else f"{e:.3f}"
            note = (f", {failure}" if failure else "") + (", a suite seed" if seed in own else "")
            print(f"  seed {seed} ({case}): |final heading error| {shown} deg, score {100 * s:.1f}{note}")
            listed.append(
                {
                    "seed": seed,
                    "case": case,
                    "abs_final_heading_error_deg": e,
                    "score": 100 * s,
                    "failure": failure,
                    "suite_seed": seed in own,
                }
            )
        score = 100 * sum(scores) / len(scores)
        print(f"  stratum score {score:.1f} over {len(scores)} episodes")
        report["tracks"][track] = {"score": score, "episodes": listed}
    if args.json:
        import json

        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(report, fh, indent=1)
    return 0
