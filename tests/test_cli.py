"""Tests of the ``zoe`` console script."""

from __future__ import annotations

import shutil
import subprocess
import sys
import time

import pytest

import zoe_env
from zoe_env.cli import main


def test_version_and_help(capsys):
    with pytest.raises(SystemExit) as info:
        main(["--version"])
    assert info.value.code == 0
    assert capsys.readouterr().out.strip() == f"zoe-env {zoe_env.__version__}"
    assert main([]) == 0
    assert "demo" in capsys.readouterr().out


def test_demo_prints_paper_ramp_commands(capsys):
    assert main(["demo"]) == 0
    out = capsys.readouterr().out
    # Algorithm 1 on the ramp pose of CONTROLLER.md §9
    assert "theta_comp = [+2.56, +4.13] deg" in out
    assert "alpha - psi = -4.11 deg" in out
    assert out.count("0.1500") == 4  # the 2-D law holds every wheel at the commanded 0.15 m/s


def test_console_script_installed():
    exe = shutil.which("zoe") or shutil.which(
        "zoe", path=str(__import__("pathlib").Path(sys.executable).parent)
    )
    assert exe is not None, "the `zoe` console script is not on PATH; install the package with pip"
    out = subprocess.run([exe, "--help"], capture_output=True, text=True, check=True).stdout
    assert "usage: zoe" in out


def test_python_dash_m_zoe_env_is_the_command_line(tmp_path):
    command = [sys.executable, "-m", "zoe_env", "--version"]
    out = subprocess.run(command, capture_output=True, text=True, cwd=tmp_path, timeout=60)
    assert out.returncode == 0 and out.stdout.strip() == f"zoe-env {zoe_env.__version__}", out.stderr


def test_run_prints_a_heading_error_summary(capsys):
    assert main(["run", "--env", "ZoeFlat-v1", "--policy", "kinematic_2d", "--set", "episode.length=2"]) == 0
    # any SPEC zoe evaluate takes: a baseline by its entry name, loaded here
    assert main(["run", "--env", "ZoeFlat-v1", "--policy", "heading_pi", "--set", "episode.length=1"]) == 0
    out = capsys.readouterr().out
    assert "final_heading_error_deg" in out and "failure                      None" in out
    progress = float(next(line.split()[-1] for line in out.splitlines() if "progress_m" in line))
    assert progress >= 2.0


def test_run_records_a_video(tmp_path, capsys):
    path = tmp_path / "flat.gif"
    args = ["run", "--env", "ZoeFlat-v1", "--kw", "episode.length=0.5", "--video", str(path), "--fps", "4"]
    assert main([*args, "--width", "64", "--height", "48"]) == 0
    import imageio.v2 as imageio

    frames = imageio.mimread(path)
    assert len(frames) >= 4 and frames[0].shape[:2] == (48, 64)


def test_run_rejects_unknown_policy_and_bad_kwargs():
    with pytest.raises(SystemExit, match="--policy 'telepathy'"):
        main(["run", "--policy", "telepathy"])
    with pytest.raises(SystemExit, match="the entry's name is kinematic_3d"):
        main(["run", "--policy", "kinematic3d"])
    with pytest.raises(SystemExit, match="KEY=VALUE"):
        main(["run", "--kw", "speed"])
    with pytest.raises(SystemExit, match=r"command\.speed"):
        main(["run", "--kw", "command.speed=fast"])
    with pytest.raises(SystemExit, match="friction_range"):
        main(["run", "--env", "ZoeFlat-v1", "--kw", "randomisation.friction_range=0.7,1.3"])


def test_kw_values_parse_into_the_config_groups():
    from zoe_env.config import parse_kwargs

    got = parse_kwargs(
        [
            "command.speed=0.3",
            "randomisation.friction_range=[0.7,1.3]",
            "sensing=ideal",
            "command.turn_radius=-inf",
        ]
    )
    assert got == {
        "command": {"speed": 0.3, "turn_radius": float("-inf")},
        "randomisation": {"friction_range": [0.7, 1.3]},
        "sensing": "ideal",
    }
    with pytest.raises(ValueError, match="already given a value"):
        parse_kwargs(["sensing=ideal", "sensing.gyro_bias=0"])


def test_a_readme_without_its_markers_fails_before_anything_runs(tmp_path):
    page = tmp_path / "README.md"
    page.write_text("# a README with no generated block\n")
    db = tmp_path / "lb.db"
    with pytest.raises(SystemExit, match="generated block"):
        main(["leaderboard", "--quick", "--db", str(db), "--readme", str(page)])
    assert not db.exists()  # refused before the store was opened, so no episode ran
    assert page.read_text() == "# a README with no generated block\n"


def test_a_missing_extra_is_one_line_before_any_episode(tmp_path, monkeypatch):
    """Without matplotlib, --html and --plots are refused at once, naming the extra, before the
    run (once, they failed after every episode had run)."""
    import importlib.util

    from zoe_env.cli import main

    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda name, *a: None if name == "matplotlib" else real(name, *a)
    )
    db = tmp_path / "lb.db"
    for flag, value in (("--html", str(tmp_path / "p.html")), ("--plots", str(tmp_path / "plots"))):
        with pytest.raises(SystemExit) as err:
            main(["leaderboard", "--quick", "--db", str(db), flag, value])
        assert "needs matplotlib, of the viz extra: pip install 'zoe-env[viz]'" in str(err.value)
    assert not db.exists()  # refused before the store was opened


# one word, one meaning: every flag two subcommands share is the same flag
SAME_FLAG = {  # flag -> what it is everywhere (metavar, type name or None)
    "--db": (None, None),
    "--episode-timeout": (None, "float"),
    "--step-timeout": (None, "float"),
    "--foxglove": ("PORT", "int"),
    "--json": ("PATH", None),
    "--plots": ("DIR", None),
    "--set": ("KEY=VALUE", None),
    "--log": ("MCAP", None),
    "--policy": ("SPEC", None),
    "--ray": ("ADDRESS", None),
    "--seeds": ("A-B", None),
    "--suite": (None, None),
    "--workers": (None, "int"),
    "--env": (None, None),
    "--stratum": ("NAME", None),  # emulate also takes NAME/CASE: one case of the same stratum
    "-q": (None, None),  # a count everywhere: -q notes off, -qq warnings off
    "--quiet": (None, None),
    "-v": (None, None),
    "--verbose": (None, None),
}
ALSO = {("--stratum", "emulate"): ("NAME[/CASE]", None)}


def _flags() -> dict[str, list[tuple[str, object]]]:
    import argparse

    from zoe_env.cli import build_parser

    parser = build_parser()
    commands = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    out: dict[str, list[tuple[str, object]]] = {}
    for name, sub in commands.choices.items():
        for action in sub._actions:
            if action.help == argparse.SUPPRESS:
                continue  # an old name, refused or mapped with a message
            for flag in action.option_strings:
                out.setdefault(flag, []).append((name, action))
    return out


def test_every_flag_two_subcommands_share_means_the_same_in_both():
    """--seeds is a seed range wherever it appears, --policy a SPEC, --set a KEY=VALUE; no
    subcommand reuses a shared flag for something else."""
    for flag, uses in _flags().items():
        if flag in ("-h", "--help") or len(uses) < 2:
            continue
        assert flag in SAME_FLAG, f"{flag} is shared by {[n for n, _ in uses]}: say what it means"
        metavar, type_name = SAME_FLAG[flag]
        for name, action in uses:
            kind = getattr(action.type, "__name__", None)
            expected = ALSO.get((flag, name), (metavar, type_name))
            assert (action.metavar, kind) == expected, (flag, name, action.metavar, kind)
            assert action.choices is None, (flag, name)  # a SPEC everywhere, not a list here
    assert "--kw" not in _flags()  # the old name of --set: hidden, still read
    commands = {name for name, _ in _flags()["--help"]}
    assert {name for name, _ in _flags()["-q"]} == {name for name, _ in _flags()["-v"]} == commands


def test_the_old_names_say_their_new_ones():
    with pytest.raises(SystemExit, match="--num-seeds N"):
        main(["reproduce", "--seeds", "3"])
    # --kw, the old name of --set, is still read
    assert main(["run", "--env", "ZoeFlat-v1", "--policy", "zero", "--kw", "episode.length=0.2"]) == 0


def test_the_library_logs_and_only_the_command_line_shows_it():
    """Importing zoe_env configures no logging; ``zoe`` routes the ``zoe_env`` logger to stderr at
    the level -q/-v name, and the same flags read before or after the subcommand."""
    import logging

    code = (
        "import logging, zoe_env, zoe_env.leaderboard.runner, zoe_env.hardware.env\n"
        "print([type(h).__name__ for h in logging.getLogger('zoe_env').handlers],"
        " logging.getLogger().handlers)"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert done.stdout.split("] ")[0] + "]" == "['NullHandler']" and done.stdout.strip().endswith("[]")
    logger = logging.getLogger("zoe_env")
    try:
        for argv, level in (
            (["demo"], logging.INFO),
            (["-q", "demo"], logging.WARNING),
            (["demo", "-qq"], logging.ERROR),
            (["demo", "-v"], logging.DEBUG),
        ):
            assert main(argv) == 0
            cli_handlers = [h for h in logger.handlers if getattr(h, "zoe_cli", False)]
            assert logger.level == level and len(cli_handlers) == 1, (argv, logger.level)
    finally:
        for h in [h for h in logger.handlers if getattr(h, "zoe_cli", False)]:
            logger.removeHandler(h)
        logger.setLevel(logging.NOTSET)


def test_q_and_v_before_a_pass_through_command_are_read_and_the_rest_is_the_scripts(capsys):
    import logging

    logger = logging.getLogger("zoe_env")
    try:
        assert main(["-q", "train", "--print-conf", "sac"]) == 0
        assert capsys.readouterr().out.strip().endswith("sac.yml") and logger.level == logging.WARNING
    finally:
        for h in [h for h in logger.handlers if getattr(h, "zoe_cli", False)]:
            logger.removeHandler(h)
        logger.setLevel(logging.NOTSET)


def test_a_failed_episode_shows_above_the_bar_whoever_configured_logging(capsys):
    """A library caller's bar (no logging configured, or zoe -q) still says which episode failed."""
    import dataclasses

    from zoe_env.leaderboard.runner import progress_bar
    from zoe_env.leaderboard.store import EpisodeRow

    blank = dict.fromkeys(f.name for f in dataclasses.fields(EpisodeRow))
    row = EpisodeRow(**{**blank, "entry": "entry", "stratum": "rough", "seed": 123, "reference": False,
                        "failure": "rollover", "reason": "it rolled"})  # fmt: skip
    show = progress_bar()
    show(0, 1, [])
    show(1, 1, [row])
    assert "entry rough seed 123 episode: rollover it rolled" in capsys.readouterr().err


def _bar_run(capsys, steps: int, pause: float) -> str:
    from zoe_env.leaderboard.runner import progress_bar

    show = progress_bar("tasks")
    show(0, steps, [])  # what evaluate() calls before its first task starts
    for done in range(1, steps + 1):
        time.sleep(pause)
        show(done, steps, [])
    return capsys.readouterr().err


def test_the_progress_bar_rate_is_the_tasks_run_over_the_time_they_took(capsys):
    """The bar's clock starts with the run, so its rate is tasks over seconds (once it started at
    the first finished task and showed thousands of tasks a second)."""
    import re

    err = _bar_run(capsys, 3, 0.25)
    rates = [float(r) for r in re.findall(r"([0-9.]+)task/s", err)]
    assert rates and max(rates) <= 4.5, err  # 3 tasks in 0.75 s: 4 a second at most
    assert "3/3" in err


def test_zoe_q_hides_the_progress_bar(capsys):
    import logging

    logger = logging.getLogger("zoe_env")
    try:
        logger.setLevel(logging.WARNING)  # what zoe -q sets
        assert "task" not in _bar_run(capsys, 2, 0.01)
    finally:
        logger.setLevel(logging.NOTSET)
    assert "2/2" in _bar_run(capsys, 2, 0.01)
