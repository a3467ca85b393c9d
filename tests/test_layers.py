"""The package's layers: its import graph (imports inside functions included) has no cycle, and no
module reaches for another's private names."""

from __future__ import annotations

from graphlib import CycleError, TopologicalSorter

import pytest

from zoe_env.imports import PACKAGE, import_graph

pytestmark = pytest.mark.core  # reads source files only


def test_the_package_imports_form_no_cycle():
    edges, _ = import_graph()
    assert "zoe_env.leaderboard.runner" in edges and "zoe_env.kinematics" in edges["zoe_env.controllers"]
    try:
        order = list(TopologicalSorter(edges).static_order())
    except CycleError as err:
        pytest.fail(f"an import cycle: {' -> '.join(err.args[1])}")
    assert set(order) >= set(edges)


def test_no_module_uses_another_modules_private_names():
    _, private = import_graph()
    assert private == []


def test_pure_math_sits_below_everything_and_the_rover_limits_below_their_readers():
    edges, _ = import_graph()
    assert edges["zoe_env.geometry"] == set()
    assert edges["zoe_env.kinematics"] == {"zoe_env.geometry"}
    assert "zoe_env.sensors" not in edges["zoe_env.controllers"]  # the paper's equations: kinematics
    assert "zoe_env.controllers" not in edges["zoe_env.hardware.safety"]  # the rover's limit: geometry


def test_the_checker_finds_a_cycle_and_a_private_import_when_there_is_one(tmp_path):
    fake = tmp_path / "zoe_env"
    (fake / "sub").mkdir(parents=True)
    (fake / "__init__.py").write_text("")
    (fake / "a.py").write_text("def f():\n    from zoe_env.sub import b\n")
    (fake / "sub" / "__init__.py").write_text("")
    (fake / "sub" / "b.py").write_text("from ..a import f\nfrom zoe_env import a\nx = a._hidden\n")
    (fake / "c.py").write_text("from zoe_env.sub.b import _secret, __doc__\n")
    edges, private = import_graph(fake)
    assert edges["zoe_env.a"] == {"zoe_env.sub.b"} and edges["zoe_env.sub.b"] == {"zoe_env.a"}
    with pytest.raises(CycleError):
        list(TopologicalSorter(edges).static_order())
    assert sorted(private) == [
        "zoe_env.c:1: from zoe_env.sub.b import _secret",
        "zoe_env.sub.b:3: zoe_env.a._hidden",
    ]


def test_the_results_hash_covers_what_an_episode_reaches_and_not_the_reports():
    from zoe_env.leaderboard.submission import result_modules

    edges, _ = import_graph()
    modules = set(result_modules())
    assert {
        "zoe_env",  # the env ids and their presets
        "zoe_env.sim",
        "zoe_env.sensors",
        "zoe_env.task",
        "zoe_env.controllers",  # through the baselines, which the package never imports
        "zoe_env.sb3_policies",  # through a saved agent's pickled classes
        "zoe_env.residual",
        "zoe_env.leaderboard.policy_host",
    } <= modules
    assert not modules & {
        "zoe_env.cli",
        "zoe_env.docs",
        "zoe_env.foxglove_view",
        "zoe_env.leaderboard.report",
        "zoe_env.leaderboard.html",
        "zoe_env.hardware.protocol",
        "zoe_env.hardware.env",
    }
    assert all(edges[m] <= modules for m in modules)  # closed: whatever a result module imports is one


def test_a_module_imported_only_inside_a_function_is_reached(tmp_path):
    from zoe_env.imports import imported_modules, reachable

    fake = tmp_path / "zoe_env"
    fake.mkdir()
    (fake / "__init__.py").write_text("")
    (fake / "runner.py").write_text("import zoe_env.task\n")
    (fake / "task.py").write_text("def step():\n    from zoe_env import deep\n")
    (fake / "deep.py").write_text("")
    (fake / "report.py").write_text("from zoe_env import runner\n")
    edges, _ = import_graph(fake)
    assert reachable(edges, ["zoe_env.runner"]) == {"zoe_env.runner", "zoe_env.task", "zoe_env.deep"}
    outside = tmp_path / "baseline.py"
    outside.write_text("import numpy\nfrom zoe_env.deep import thing\nimport zoe_env.report as r\n")
    assert imported_modules(outside, fake) == {"zoe_env.deep", "zoe_env.report"}
    with pytest.raises(ValueError, match="not a module of the package"):
        reachable(edges, ["zoe_env.missing"])


def test_mypy_refuses_a_backend_without_step_and_a_policy_without_predicts_arguments(tmp_path):
    import subprocess
    import sys

    bad = tmp_path / "bad.py"
    bad.write_text(
        "from typing import Any\n"
        "from zoe_env.env import RoverEnv\n"
        "from zoe_env.rollout import run_episode\n\n\n"
        "class NoStep:\n"
        "    dt = 0.05\n\n"
        "    def reset(self, seed: int, streams: Any, reference: bool = False) -> Any:\n"
        "        return None\n\n"
        "    def end_episode(self) -> None:\n        pass\n\n"
        "    def truth_info(self) -> dict[str, Any]:\n        return {}\n\n"
        "    def close(self) -> None:\n        pass\n\n\n"
        "class NoState:\n"
        "    def predict(self, observation: Any) -> tuple[Any, Any]:\n        return None, None\n\n\n"
        "def drive(task: Any, command: Any) -> None:\n"
        "    RoverEnv(NoStep(), task, command, 'feedforward')\n"
        "    run_episode(None, NoState(), 0)\n"
    )
    done = subprocess.run(  # in the checkout: mypy's cache there is warm after make test's own run
        [sys.executable, "-m", "mypy", "--strict", str(bad)],
        capture_output=True,
        text=True,
        cwd=PACKAGE.parent,
        timeout=300,
    )
    errors = [line for line in done.stdout.splitlines() if ": error:" in line]
    assert len(errors) == 2, done.stdout
    assert 'incompatible type "NoStep"; expected "Backend"' in errors[0]
    assert 'incompatible type "NoState"; expected "Policy"' in errors[1]
