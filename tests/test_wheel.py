"""The wheel: built from this checkout, installed into a fresh virtual environment, every command
run from a directory that is not the checkout.

The fresh environment gets the wheel alone (``--no-deps``) and reads its dependencies from the
test's own environment through a ``.pth`` file, so nothing is downloaded but the build backend;
what it tests is that the wheel carries everything the commands need (the baselines, the agents'
training, the benchmarks, the model, the suites).
"""

from __future__ import annotations

import os
import site
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow  # builds and installs the wheel: two minutes

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> tuple[Path, Path]:
    """Return (the fresh environment's bin folder, a working directory outside the checkout)."""
    tmp = tmp_path_factory.mktemp("wheel")
    build = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(tmp / "dist"), str(ROOT)],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert build.returncode == 0, build.stderr[-3000:]
    (wheel,) = (tmp / "dist").glob("zoe_env-*.whl")
    venv = tmp / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, timeout=300)
    python = venv / "bin" / "python"
    fresh_site = subprocess.run(
        [str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout.strip()
    # the dependencies, not zoe_env: an editable install's finder in there is a .pth of its own,
    # which a path listed in a .pth does not run
    (Path(fresh_site) / "zoe_test_deps.pth").write_text("\n".join(site.getsitepackages()) + "\n")
    install = subprocess.run(
        [str(python), "-m", "pip", "install", "--no-deps", "--no-index", "-q", str(wheel)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert install.returncode == 0, install.stderr[-3000:]
    work = tmp / "work"
    work.mkdir()
    return venv / "bin", work


def _zoe(installed: tuple[Path, Path], *args: str, timeout: float = 600) -> subprocess.CompletedProcess[str]:
    bin_dir, work = installed
    env = {**os.environ, "MUJOCO_GL": "egl", "PYTHONPATH": ""}
    return subprocess.run(
        [str(bin_dir / "zoe"), *args], cwd=work, capture_output=True, text=True, timeout=timeout, env=env
    )


def _python(installed: tuple[Path, Path], code: str) -> str:
    bin_dir, work = installed
    done = subprocess.run([str(bin_dir / "python"), "-c", code], cwd=work, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    return done.stdout


def test_the_installed_package_is_the_wheels_not_the_checkouts(installed):
    bin_dir, _ = installed
    where = _python(installed, "import zoe_env, zoe_env.leaderboard.entries as e; "
                    "print(zoe_env.__file__); print(e.baselines_dir())").split()  # fmt: skip
    assert all(str(bin_dir.parent) in path for path in where), where
    assert _zoe(installed, "--version").stdout.startswith("zoe-env ")


def test_every_command_runs_from_the_wheel(installed):
    _, work = installed
    done = _zoe(installed, "leaderboard", "--quick", "--db", "q.db", "--workers", "2")
    assert done.returncode == 0 and "claims no rank" in done.stdout, done.stderr[-3000:]
    baseline = _python(installed, "import zoe_env.leaderboard.entries as e; print(e.baselines_dir())").strip()
    done = _zoe(
        installed, "evaluate", "--policy", f"{baseline}/kinematic_3d.py", "--stratum", "ramp",
        "--seeds", "1999990", "--db", "q.db", "--json", "e.json",
    )  # fmt: skip
    assert done.returncode == 0 and (work / "e.json").is_file(), done.stderr[-3000:]
    assert str(installed[0].parent) in baseline  # the wheel's own baselines
    done = _zoe(
        installed, "train", "--out", "agent", "--timesteps", "200", "--eval-freq", "100",
        "--eval-episodes", "1", "--no-progress-bar",
    )  # fmt: skip
    assert done.returncode == 0 and (work / "agent" / "residual.toml").is_file(), done.stderr[-3000:]
    done = _zoe(installed, "train", "--print-conf", "sac_path_following")  # the wheel's own file
    assert done.returncode == 0 and str(installed[0].parent) in done.stdout, done.stderr
    assert Path(done.stdout.strip()).is_file()
    run = ("run", "--env", "ZoeFlat-v1", "--policy", "heading_pi", "--set", "episode.length=1")
    done = _zoe(installed, *run)  # a baseline by its entry name, from an empty folder
    assert done.returncode == 0, done.stderr[-3000:]
    done = _zoe(installed, "bench", "--quick", "--json", "b.json")
    assert done.returncode == 0 and "floors:" in done.stdout, done.stderr[-3000:]
    done = _zoe(installed, "reproduce", "--scenarios", "flat", "--workers", "1")
    assert done.returncode == 0 and "[ok] flat" in done.stdout, done.stderr[-3000:]
    done = _zoe(installed, "emulate", "--port", "0", "--duration", "1")
    assert done.returncode == 0 and "zoe emulate: ZoeRamp-v1 on udp://127.0.0.1:" in done.stdout, done.stderr
