"""Tests of the ``zoe`` console script."""

from __future__ import annotations

import shutil
import subprocess
import sys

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
