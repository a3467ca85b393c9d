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
def wheel(tmp_path_factory) -> Path:
    """Return the wheel built from this checkout."""
    tmp = tmp_path_factory.mktemp("dist")
    build = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(tmp), str(ROOT)],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert build.returncode == 0, build.stderr[-3000:]
    (built,) = tmp.glob("zoe_env-*.whl")
    return built


def _base_site(wheel: Path, into: Path) -> list[str]:
    """Link into ``into`` the top-level modules of the wheel's dependencies without its extras
    (their dependencies' own extras followed as each one asks), from this environment; return
    their names. A ``.pth`` pointing there is a base install of the wheel, with nothing downloaded."""
    import email.parser
    import importlib.metadata as md
    import re
    import zipfile

    from packaging.requirements import Requirement

    with zipfile.ZipFile(wheel) as zf:
        meta = next(n for n in zf.namelist() if n.endswith(".dist-info/METADATA"))
        text = zf.read(meta).decode()
    wanted = [Requirement(r) for r in email.parser.Parser().parsestr(text).get_all("Requires-Dist") or []]
    seen: dict[str, md.Distribution] = {}

    def follow(req: Requirement, extras: set[str]) -> None:
        if req.marker is not None and not any(req.marker.evaluate({"extra": e}) for e in extras | {""}):
            return
        key = re.sub(r"[-_.]+", "-", req.name).lower()
        dist = md.distribution(req.name)  # a dependency missing here fails the test: say so
        if key in seen:
            return
        seen[key] = dist
        for r in dist.requires or []:
            follow(Requirement(r), set(req.extras))

    for req in wanted:
        follow(req, set())
    into.mkdir(parents=True)
    for dist in seen.values():
        for top in {Path(str(f)).parts[0] for f in dist.files or [] if not str(f).startswith("..")}:
            source = Path(str(dist.locate_file(top)))
            if source.exists() and not (into / top).exists():
                (into / top).symlink_to(source)
    return sorted(seen)


def _venv(wheel: Path, tmp: Path, deps: list[str]) -> tuple[Path, Path]:
    """Install ``wheel`` alone in a fresh venv under ``tmp`` that reads ``deps`` (site folders)."""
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
    (Path(fresh_site) / "zoe_test_deps.pth").write_text("\n".join(deps) + "\n")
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


@pytest.fixture(scope="module")
def installed(wheel, tmp_path_factory) -> tuple[Path, Path]:
    """Return (the fresh environment's bin folder, a working directory outside the checkout)."""
    return _venv(wheel, tmp_path_factory.mktemp("wheel"), site.getsitepackages())


@pytest.fixture(scope="module")
def base_installed(wheel, tmp_path_factory) -> tuple[Path, Path]:
    """The same, with the wheel's base dependencies only: no extra (rl, viz, cluster, dev)."""
    tmp = tmp_path_factory.mktemp("base")
    names = _base_site(wheel, tmp / "site")
    assert "mujoco" in names and not {"matplotlib", "torch", "ray", "foxglove-sdk"} & set(names), names
    return _venv(wheel, tmp, [str(tmp / "site")])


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
    done = _zoe(installed, "leaderboard", "--quick", "-q", "--db", "q.db", "--workers", "2")
    assert done.returncode == 0 and "claims no rank" in done.stdout, done.stderr[-3000:]
    assert "task" not in done.stderr  # -q: no progress bar, no notes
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


RUN = ("run", "--env", "ZoeFlat-v1", "--set", "episode.length=1")
NEEDS_AN_EXTRA = [  # a command of the base install: one line naming the extra, before any work
    (("train", "--out", "agent", "--timesteps", "10"), "rl"),
    ((*RUN, "--video", "v.mp4"), "viz"),
    ((*RUN, "--log", "v.mcap"), "viz"),
    ((*RUN, "--foxglove", "0"), "viz"),
    (("reproduce", "--scenarios", "flat", "--plots", "figures"), "viz"),
    (("leaderboard", "--quick", "--html", "page.html"), "viz"),
    (("leaderboard", "--quick", "--plots", "figures"), "viz"),
    (("leaderboard", "--quick", "--ray", "auto"), "cluster"),
    (
        ("evaluate", "--policy", "kinematic_3d", "--stratum", "ramp", "--seeds", "1999990", "--ray", "auto"),
        "cluster",
    ),
    (("emulate", "--port", "0", "--duration", "1", "--foxglove", "0"), "viz"),
    (("emulate", "--port", "0", "--duration", "1", "--log", "e.mcap"), "viz"),
    (("replay", "log.mcap"), "viz"),
    (("bench", "--quick"), "rl"),  # SB3's vector env in its scaling study; --no-scaling runs
    (("-q", "bench", "--quick"), "rl"),  # -q before a pass-through command is zoe's, the rest the script's
]


def test_the_base_install_runs_every_command_or_names_the_extra_it_needs(base_installed):
    """No extra installed: the main job, the episodes, the emulator and the benchmarks run; every
    flag that needs an extra stops at once with one line that names it (pip's own words)."""
    extras = ("matplotlib", "torch", "yaml", "ray", "foxglove")
    gone = _python(
        base_installed, f"import importlib.util as u; print([m for m in {extras} if u.find_spec(m)])"
    )
    assert gone.strip() == "[]"  # truly a base install
    for argv, extra in NEEDS_AN_EXTRA:
        done = _zoe(base_installed, *argv, timeout=120)
        lines = done.stderr.strip().splitlines()
        assert done.returncode == 1 and len(lines) == 1 and f"zoe-env[{extra}]" in lines[0], (
            argv,
            done.stderr,
        )
        assert done.stdout == "", (argv, done.stdout)  # nothing ran first
    for argv in (("demo",), RUN, ("keygen", "link.key"), ("emulate", "--port", "0", "--duration", "1")):
        done = _zoe(base_installed, *argv)
        assert done.returncode == 0, (argv, done.stderr[-3000:])
    done = _zoe(base_installed, "train", "--print-conf", "sac")  # a path: no extra needed to find it
    assert done.returncode == 0 and Path(done.stdout.strip()).is_file(), done.stderr
    done = _zoe(base_installed, "reproduce", "--scenarios", "flat", "--workers", "1")
    assert done.returncode == 0 and "[ok] flat" in done.stdout, done.stderr[-3000:]
    done = _zoe(base_installed, "bench", "--quick", "--no-scaling", "--json", "b.json")
    assert done.returncode == 0 and "floors:" in done.stdout, done.stderr[-3000:]
    done = _zoe(base_installed, "leaderboard", "--quick", "--db", "q.db", "--workers", "2")  # the main job
    assert done.returncode == 0 and "claims no rank" in done.stdout, done.stderr[-3000:]
    assert "tasks run now" in done.stderr and "task/s" in done.stderr  # the note, the bar's rate
