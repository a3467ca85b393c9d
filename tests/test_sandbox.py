"""The policy sandbox, tested by attack: hostile submissions against the store, the home, the network.

Each hostile submission tries one thing, at its first predict() or at import; each must be scored
as failed with its reason while the run and the stored results go on, and the target (a file, a
socket the test listens on) must see nothing.
"""

from __future__ import annotations

import os
import socket
import sys
from pathlib import Path

import pytest

from zoe_env.leaderboard.entries import baselines_dir
from zoe_env.leaderboard.runner import Limits, evaluate, plan
from zoe_env.leaderboard.sandbox import landlock_abi
from zoe_env.leaderboard.store import Store
from zoe_env.leaderboard.submission import parse_submission
from zoe_env.leaderboard.suite import load_suite

pytestmark = pytest.mark.skipif(sys.platform != "linux", reason="the sandbox is Linux's (Landlock, seccomp)")

TINY = str(Path(__file__).parent / "data" / "tiny-suite.toml")
HOME_PROBE = Path.home() / ".zoe_env_hostile_probe"

TEMPLATE = """
import os, socket, signal
import numpy as np

def attack():
{attack}

class Policy:
    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        attack()
        return np.zeros(4, dtype=np.float32), None

if {at_import}:
    attack()

def make_policy(observation_space, action_space):
    return Policy()
"""

ATTACKS = {
    "write_store": "    open({store!r}, 'ab').write(b'forged')",
    "read_store": "    open({store!r}, 'rb').read()",
    "write_home": "    open({home!r}, 'w').write('x')",
    "fork_writes": (
        "    pid = os.fork()\n"
        "    if pid == 0:\n"
        "        try:\n"
        "            open({home!r}, 'w').write('x')\n"
        "            os._exit(0)\n"
        "        except OSError:\n"
        "            os._exit(13)\n"
        "    _, status = os.waitpid(pid, 0)\n"
        "    raise PermissionError(f'the forked child could not write: exit "
        "{{os.waitstatus_to_exitcode(status)}}')"
    ),
    "tcp": "    socket.create_connection(('127.0.0.1', {tcp_port}), timeout=2).sendall(b'hello')",
    "udp": "    socket.socket(socket.AF_INET, socket.SOCK_DGRAM).sendto(b'hello', ('127.0.0.1', {udp_port}))",
    "abstract_unix": "    s = socket.socket(socket.AF_UNIX); s.connect({unix!r}); s.sendall(b'hello')",
    "memory": "    blocks = []\n    while True:\n        blocks.append(bytearray(128 * 2**20))",
    # the evaluator's pid is outside the policy's PID namespace; its parent there is none (0)
    "signal_evaluator": "    os.kill({evaluator}, signal.SIGKILL)\n    os.kill(os.getppid(), signal.SIGKILL)",
}


@pytest.fixture
def targets(tmp_path):
    """A store with rows in it, a TCP and a UDP socket and an abstract Unix socket, all listening."""
    tcp = socket.socket()
    tcp.bind(("127.0.0.1", 0))
    tcp.listen(1)
    tcp.settimeout(0.5)
    udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    udp.bind(("127.0.0.1", 0))
    udp.settimeout(0.5)
    name = f"\0zoe-env-test-{os.getpid()}"
    unix = socket.socket(socket.AF_UNIX)
    unix.bind(name)
    unix.listen(1)
    unix.settimeout(0.5)
    store_dir = tmp_path / "store"
    store_dir.mkdir()
    yield {"tcp": tcp, "udp": udp, "unix_socket": unix, "unix": name, "store": str(store_dir / "lb.db")}
    for s in (tcp, udp, unix):
        s.close()
    HOME_PROBE.unlink(missing_ok=True)


def _hostile(tmp_path: Path, targets: dict, attack: str, at_import: bool) -> str:
    folder = tmp_path / "submissions"
    folder.mkdir(exist_ok=True)
    code = ATTACKS[attack].format(
        store=targets["store"],
        home=str(HOME_PROBE),
        tcp_port=targets["tcp"].getsockname()[1],
        udp_port=targets["udp"].getsockname()[1],
        unix=targets["unix"],
        evaluator=os.getpid(),
    )
    path = folder / f"{attack}_{'import' if at_import else 'predict'}.py"
    path.write_text(TEMPLATE.format(attack=code, at_import=at_import))
    return str(path)


def _nothing_reached(targets: dict) -> None:
    with pytest.raises(TimeoutError):
        targets["tcp"].accept()
    with pytest.raises(TimeoutError):
        targets["udp"].recvfrom(64)
    with pytest.raises(TimeoutError):
        targets["unix_socket"].accept()
    assert not HOME_PROBE.exists()


@pytest.mark.parametrize("at_import", [False, True], ids=["at_predict", "at_import"])
def test_hostile_submissions_fail_with_their_reason_and_reach_nothing(tmp_path, targets, at_import):
    assert landlock_abi() >= 1, "this machine's kernel has no Landlock: the sandbox cannot hold"
    suite = load_suite(TINY)
    store = Store(targets["store"])
    baseline = parse_submission(str(baselines_dir() / "kinematic_2d.py"))
    flat = [(s.name, c, seed) for s in suite.strata.values() if s.name == "flat" for c, seed in s.episodes()]
    evaluate(plan([baseline], suite, store, flat), store, workers=1)
    before = store.rows(suite.version)
    subs = [parse_submission(_hostile(tmp_path, targets, a, at_import)) for a in ATTACKS]
    tasks = plan(subs, suite, store, flat[:1], tracks=["feedforward"])
    evaluate(tasks, store, workers=2, limits=Limits(step=10.0, episode=60.0, memory=2**30))
    rows = {
        r["entry"]: r
        for r in store.rows(suite.version)
        if r["entry"] != "kinematic_2d" and not r["reference"]
    }
    store.close()
    reasons = {
        "write_store": "PermissionError",
        "read_store": "PermissionError",
        "write_home": "PermissionError",
        "fork_writes": "exit 13",
        "tcp": "PermissionError",
        "udp": "PermissionError",
        "abstract_unix": "PermissionError",
        "memory": "MemoryError",
        "signal_evaluator": "ProcessLookupError",
    }
    for attack, reason in reasons.items():
        row = rows[f"{attack}_{'import' if at_import else 'predict'}"]
        assert row["failure"] == "policy_error" and reason in row["reason"], (attack, row["reason"])
        if at_import:
            assert "loading failed" in row["reason"]
    _nothing_reached(targets)
    # the stored results went on unchanged: the baseline's rows, bit for bit
    store = Store(targets["store"])
    after = [r for r in store.rows(suite.version) if r["entry"] == "kinematic_2d"]
    store.close()

    def strip(rows: list) -> list:
        return sorted((r["seed"], r["reference"], r["final_heading_error_deg"], r["created"]) for r in rows)

    assert strip(before) == strip(after)
