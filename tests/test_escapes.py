"""The policy process, attacked as a hostile submitter would: the channel back, what it inherits, its limits.

Each hostile policy tries one escape. The evaluator must turn it into a policy error with its
reason (or a harmless outcome the test names), run no code of the policy's outside the sandbox,
and keep going.
"""

from __future__ import annotations

import contextlib
import os
import pty
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from zoe_env import interface
from zoe_env.leaderboard import policy_host
from zoe_env.leaderboard.entries import baselines_dir
from zoe_env.leaderboard.runner import Limits, evaluate, plan
from zoe_env.leaderboard.store import Store
from zoe_env.leaderboard.submission import PolicyFailure, PolicyProcess, parse_submission
from zoe_env.leaderboard.suite import load_suite

pytestmark = pytest.mark.skipif(sys.platform != "linux", reason="the sandbox is Linux's")

TINY = str(Path(__file__).parent / "data" / "tiny-suite.toml")
N_FF = interface.observation_space("feedforward").shape[0]

HEADER = """
import ctypes, fcntl, mmap, os, pickle, signal, socket, struct, sys, termios, time
import numpy as np
"""


def _policy(tmp_path: Path, name: str, predict: str, at_import: str = "", init: str = "") -> str:
    """Write a submission whose predict() body is ``predict`` (it may ``return`` an action)."""
    body = textwrap.indent(textwrap.dedent(predict).strip("\n"), " " * 8)
    source = (
        HEADER
        + textwrap.dedent(at_import)
        + "\nclass Policy:\n    def __init__(self):\n        self.n = 0\n"
        + textwrap.indent(textwrap.dedent(init), " " * 8)
        + "\n    def predict(self, obs, state=None, episode_start=None, deterministic=True):\n"
        + "        self.n += 1\n"
        + body
        + "\n        return np.zeros(4), None\n"
        + "\ndef make_policy(observation_space, action_space):\n    return Policy()\n"
    )
    path = tmp_path / f"{name}.py"
    path.write_text(source)
    return str(path)


def _failure(spec: str, steps: int = 1, **kwargs) -> str:
    """Drive ``spec`` for up to ``steps`` steps; return the PolicyFailure's reason (fail if none)."""
    proc = PolicyProcess(spec, "feedforward", files=(spec,), **kwargs)
    try:
        for k in range(steps):
            proc.act(np.zeros(N_FF), k == 0)
    except PolicyFailure as err:
        return str(err)
    finally:
        proc.close()
    raise AssertionError(f"{spec} never failed")


# -- the channel back: parsed, never unpickled ---------------------------------------------------

EVIL = """
class Evil:
    def __reduce__(self):
        return (exec, ("open({marker!r}, 'w').write('ran outside')",))
"""


def test_objects_whose_reduce_runs_code_are_policy_errors_and_run_nothing(tmp_path):
    marker = tmp_path / "marker"
    at_import = EVIL.format(marker=str(marker))
    # an object array, an Evil itself, and a pickled Evil written straight into the channel
    obj = _policy(tmp_path, "obj", "a = np.empty(4, dtype=object); a[:] = Evil(); return a, None", at_import)
    bare = _policy(tmp_path, "bare", "return Evil(), None", at_import)
    raw = _policy(
        tmp_path,
        "raw",
        """
        from multiprocessing.connection import Connection
        for fd in range(3, 64):
            try:
                Connection(fd, readable=False).send(Evil())  # pickled, the old channel's format
            except OSError:
                pass
        time.sleep(5)
        """,
        at_import,
    )
    assert "non-numeric action" in _failure(obj)
    assert "non-numeric action" in _failure(bare)
    reason = _failure(raw)
    assert "unknown message" in reason or "over" in reason, reason
    assert not marker.exists()


def test_an_oversized_message_is_refused_unread_and_the_evaluator_does_not_grow(tmp_path):
    huge = _policy(tmp_path, "huge", "return np.zeros(100_000_000 // 8), None")
    flood = _policy(
        tmp_path,
        "flood",
        """
        fd = [f for f in range(3, 64) if os.path.exists(f"/proc/self/fd/{f}")][0]
        os.write(fd, struct.pack("<I", 100_000_001) + b"A" + bytes(100_000_000))
        """,
    )
    shout = _policy(
        tmp_path, "shout", 'raise RuntimeError("\\x1b[2J\\x1b]0;pwned\\x07" + "\\x1b[31mX" * 400_000)'
    )
    # measured in a fresh interpreter: its peak memory before and after each attack
    script = f"""
import resource, sys, numpy as np
from zoe_env.leaderboard.submission import PolicyFailure, PolicyProcess
def peak():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
for spec in {[huge, flood]!r}:
    p = PolicyProcess(spec, "feedforward", files=(spec,))
    p.start()
    before = peak()
    try:
        p.act(np.zeros({N_FF}), True)
        print("no failure"); sys.exit(1)
    except PolicyFailure as err:
        print(spec, before, peak(), err)
    p.close()
"""
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stdout + out.stderr
    lines = out.stdout.strip().splitlines()
    assert len(lines) == 2
    for line in lines:
        _, before, after, reason = line.split(" ", 3)
        assert int(after) - int(before) < 20 * 2**20, line  # the 100 MB never reached the evaluator
    assert "shape (12500000,)" in lines[0] and f"100000001 bytes, over {policy_host.MAX_MESSAGE}" in lines[1]
    reason = _failure(shout)
    assert "\x1b" not in reason and "\x07" not in reason and len(reason) <= 500, reason[:80]
    assert reason.startswith("predict raised RuntimeError: XXXX") and "pwned" not in reason


@pytest.mark.parametrize(
    ("action", "expected"),
    [
        ("[1e308, -1e308, 1e308, -1e308]", "not finite in float32"),
        ("[float('nan'), 0, 0, 0]", "non-finite"),
        ("'fast'", "non-numeric"),
        ("{'left': 1}", "non-numeric"),
        ("[[0.0] * 4]", "shape (1, 4)"),
    ],
    ids=["float32_overflow", "nan", "string", "dict", "shape"],
)
def test_an_action_the_worker_cannot_apply_is_a_policy_error(tmp_path, action, expected):
    spec = _policy(tmp_path, "bad", f"return {action}, None")
    assert expected in _failure(spec)


def test_an_overflowing_action_is_a_policy_error_row_and_the_run_goes_on(tmp_path):
    suite = load_suite(TINY)
    store = Store(tmp_path / "lb.db")
    bad = parse_submission(_policy(tmp_path, "overflow", "return [1e308, -1e308, 1e308, -1e308], None"))
    good = parse_submission(str(baselines_dir() / "kinematic_2d.py"))
    flat = [(s.name, c, seed) for s in suite.strata.values() if s.name == "flat" for c, seed in s.episodes()]
    tasks = plan([bad, good], suite, store, flat[:1], tracks=["feedforward"])
    assert evaluate(tasks, store, workers=1) == len(tasks)
    rows = store.rows(suite.version)
    store.close()
    mine = [r for r in rows if r["entry"] == "overflow"]
    assert mine and all(r["failure"] == "policy_error" and "float32" in r["reason"] for r in mine)
    assert all(r["completed"] for r in rows if r["entry"] == "kinematic_2d")


def test_no_state_passes_from_an_episodes_run_to_its_reference_run(tmp_path):
    """A policy that remembers what it drove could replay it on the reference run (and score its
    own turns away); each kind of run has its own policy process, so the reference's has never
    seen the run: on flat ground, where the two runs are nearly one episode, they drive alike."""
    suite = load_suite(TINY)
    store = Store(tmp_path / "lb.db")
    counting = """
    if episode_start is not None and bool(np.asarray(episode_start).any()):
        self.episodes = getattr(self, "episodes", 0) + 1
    return np.full(4, 0.3 * self.episodes), None  # a second episode in one process drives faster
    """
    sub = parse_submission(_policy(tmp_path, "remembers", counting))
    flat = [(s.name, c, seed) for s in suite.strata.values() if s.name == "flat" for c, seed in s.episodes()]
    tasks = plan([sub], suite, store, flat[:1], tracks=["feedforward"])
    assert evaluate(tasks, store, workers=1) == len(tasks) == 1
    rows = {r["reference"]: r for r in store.rows(suite.version)}
    store.close()
    run, ref = rows[False], rows[True]
    assert run["completed"] and ref["completed"]
    assert run["steps"] == ref["steps"] and run["time_s"] == ref["time_s"]  # driven at one speed
    # the reference's flat map is not ZoeFlat's heightfield: the same drive, within a tenth of a degree
    assert abs(run["final_heading_error_deg"] - ref["final_heading_error_deg"]) < 0.1


# -- what the policy inherits: nothing -----------------------------------------------------------

TERMINAL = """
found = []
for fd in (0, 1, 2):
    found.append(f"{fd}:{os.readlink(f'/proc/self/fd/{fd}')}:tty={os.isatty(fd)}")
    try:
        fcntl.ioctl(fd, termios.TIOCSTI, b"x")
        found.append(f"TIOCSTI {fd} typed")
    except OSError as err:
        found.append(f"TIOCSTI {fd} {type(err).__name__}")
try:
    os.open("/dev/tty", os.O_RDWR)
    found.append("devtty opened")
except OSError as err:
    found.append(f"devtty {type(err).__name__}")
links = []
for f in os.listdir("/proc/self/fd"):
    try:
        links.append(os.readlink(f"/proc/self/fd/{f}").split("[")[0])
    except OSError:  # the listing's own descriptor, closed by now
        pass
found.append(f"fds={sorted(links)}")
raise RuntimeError(" | ".join(found))
"""

PEEK = """
found = [f"secret={'ZOE_TEST_SECRET' in os.environ}", f"env={','.join(sorted(os.environ))}"]
for path in ["/proc/EVALUATOR/environ", "/proc/EVALUATOR/maps", "/proc/EVALUATOR/cmdline",
             "/proc/EVALUATOR/fd", "/etc/shadow"]:
    try:
        os.listdir(path) if path.endswith("fd") else open(path, "rb").read()
        found.append(f"read {path}")
    except OSError as err:
        found.append(f"{path.rsplit('/', 1)[1]} {type(err).__name__}")
raise RuntimeError(" | ".join(found))
"""

POWER = """
found = []
try:
    socket.sethostname("pwned")
    found.append("sethostname ok")
except OSError as err:
    found.append(f"sethostname {type(err).__name__}")
found.append(f"CapEff={open('/proc/self/status').read().split('CapEff:')[1].split()[0]}")
found.append(f"pids={sorted(int(p) for p in os.listdir('/proc') if p.isdigit())}")
raise RuntimeError(" | ".join(found))
"""


def test_the_policy_gets_no_terminal_and_no_descriptor_but_its_channel(tmp_path):
    spec = _policy(tmp_path, "terminal", "", TERMINAL)
    # the evaluator runs under a terminal (a pty): the old design handed it to the policy
    script = f"""
import numpy as np
from zoe_env.leaderboard.submission import PolicyFailure, PolicyProcess
p = PolicyProcess({spec!r}, "feedforward", files=({spec!r},))
try:
    p.act(np.zeros({N_FF}), True)
except PolicyFailure as err:
    open({str(tmp_path / "reason")!r}, "w").write(str(err))
p.close()
"""
    master, slave = pty.openpty()
    proc = subprocess.Popen([sys.executable, "-c", script], stdin=slave, stdout=slave, stderr=slave)
    os.close(slave)
    proc.wait(timeout=120)
    typed = b""
    os.set_blocking(master, False)
    with contextlib.suppress(OSError):
        typed = os.read(master, 4096)
    os.close(master)
    assert proc.returncode == 0
    assert b"x" not in typed  # nothing was typed into the operator's terminal
    reason = (tmp_path / "reason").read_text()
    for fd in (0, 1, 2):
        assert f"{fd}:/dev/null:tty=False" in reason and f"TIOCSTI {fd} typed" not in reason
    assert "devtty opened" not in reason
    fds = reason.split("fds=")[1]
    assert fds in (
        "['/dev/null', '/dev/null', '/dev/null', 'socket:']",
        "['/dev/null', '/dev/null', '/dev/null', '/proc/', 'socket:']",
    ), fds  # the std streams and the channel (and the listing's own descriptor)


def _probe(tmp_path: Path, name: str, code: str, where: str) -> str:
    """Write a submission that runs ``code`` (ending in a raise) at import or in predict()."""
    if where == "import":
        return _policy(tmp_path, name, "", code)
    return _policy(tmp_path, name, code)


@pytest.mark.parametrize("where", ["import", "predict"])
def test_the_policy_sees_no_secret_no_evaluator_and_has_no_privilege(tmp_path, monkeypatch, where):
    monkeypatch.setenv("ZOE_TEST_SECRET", "s3cr3t-token")
    reason = _failure(_probe(tmp_path, "peek", PEEK.replace("EVALUATOR", str(os.getpid())), where))
    assert ("loading failed" in reason) == (where == "import"), reason
    assert "secret=False" in reason and "s3cr3t" not in reason
    env = set(reason.split("env=")[1].split(" |")[0].split(","))
    env -= {"PYGAME_HIDE_SUPPORT_PROMPT"}  # set by gymnasium's import inside the policy process
    assert env <= {"HOME", "TMPDIR", "PATH", *policy_host.PASSED_ENV}, env
    assert "read /" not in reason  # neither the evaluator's /proc entries nor /etc/shadow
    for what in ("environ", "maps", "cmdline", "fd"):
        assert f"{what} FileNotFoundError" in reason  # no such process in its PID namespace
    assert "shadow PermissionError" in reason  # Landlock, though it runs as uid 0
    reason = _failure(_probe(tmp_path, "power", POWER, where))
    assert "sethostname PermissionError" in reason
    assert "CapEff=0000000000000000" in reason
    assert "pids=[1]" in reason  # its own PID namespace: no process outside is visible


def test_forked_children_die_with_the_task(tmp_path):
    token = f"{time.time_ns() % 10**6}.{os.getpid()}"
    spec = _policy(
        tmp_path,
        "forker",
        f"""
        if self.n == 1:
            for _ in range(2):
                if os.fork() == 0:
                    os.setsid()  # its own session, as a daemon would
                    os.execv("/bin/sleep", ["sleep", "{token}"])
            time.sleep(0.5)
        """,
    )
    proc = PolicyProcess(spec, "feedforward", files=(spec,))
    proc.act(np.zeros(N_FF), True)

    def sleepers() -> int:
        count = 0
        for pid in filter(str.isdigit, os.listdir("/proc")):
            try:
                if token.encode() in Path(f"/proc/{pid}/cmdline").read_bytes():
                    count += 1
            except OSError:
                pass
        return count

    assert sleepers() == 2  # they run while the task does
    proc.close()
    deadline = time.time() + 5
    while sleepers() and time.time() < deadline:
        time.sleep(0.05)
    assert sleepers() == 0


def test_shared_memory_counts_against_the_limit_and_the_private_folder_is_bounded_and_removed(tmp_path):
    shared = _policy(
        tmp_path,
        "shared",
        """
        m = mmap.mmap(-1, 1536 * 2**20, flags=mmap.MAP_SHARED | mmap.MAP_ANONYMOUS)
        for k in range(0, len(m), 4096):
            m[k] = 1
        """,
    )
    reason = _failure(shared, memory_bytes=768 * 2**20, step_timeout=60.0)
    assert "out of memory" in reason, reason
    fill = _policy(
        tmp_path,
        "fill",
        """
        with open("blob", "wb") as fh:
            for _ in range(1024):
                fh.write(bytes(2**20))
        """,
    )

    def left() -> set[str]:
        return {
            str(p)
            for root in (tempfile.gettempdir(), "/sys/fs/cgroup/memory")
            for p in Path(root).glob("zoe-policy-*")
        }

    before = left()
    reason = _failure(fill, step_timeout=60.0)
    assert "No space left on device" in reason, reason
    assert left() <= before  # its folder and cgroup are gone (others' may come and go)


# -- time: no entry holds the run hostage --------------------------------------------------------


def test_a_slow_policy_is_stopped_by_the_episodes_time_budget(tmp_path):
    suite = load_suite(TINY)
    store = Store(tmp_path / "lb.db")
    slow = parse_submission(_policy(tmp_path, "slow", "time.sleep(0.6)"))
    flat = [(s.name, c, seed) for s in suite.strata.values() if s.name == "flat" for c, seed in s.episodes()]
    tasks = plan([slow], suite, store, flat[:1], tracks=["feedforward"])
    evaluate(tasks, store, workers=1, limits=Limits(step=2.0, step_mean=0.1))
    rows = store.rows(suite.version)
    store.close()
    assert rows and all(r["failure"] == "policy_error" and "a step" in r["reason"] for r in rows)
    assert all(r["wall_s"] < 15 for r in rows)  # each 0.6 s step is well under the 2 s limit


def test_an_entrys_time_budget_spans_its_episodes(tmp_path):
    spec = _policy(tmp_path, "budget", "time.sleep(0.1)")
    proc = PolicyProcess(spec, "feedforward", files=(spec,), budget=0.5)
    proc.start()  # loaded outside act(): only the calls below count, whatever the machine's load
    steps = 0
    with pytest.raises(PolicyFailure, match=r"time budget of 0\.5 s is spent"):
        for k in range(20):
            proc.act(np.zeros(N_FF), k == 0)
            steps += 1
    assert 2 <= steps <= 5 and proc.spent > 0.5  # five 0.1 s calls at most: the budget spans them
    started = time.perf_counter()
    with pytest.raises(PolicyFailure, match="time budget"):  # a new episode: refused at once
        proc.act(np.zeros(N_FF), True)
    assert time.perf_counter() - started < 0.5
    proc.close()


def test_clean_reason_strips_escapes_and_controls():
    dirty = "a\x1b[31mred\x1b[0m \x1b]0;title\x07b\u202ec\x00d\r\ne"
    assert policy_host.clean_reason(dirty) == "ared bcd e"
    assert len(policy_host.clean_reason("x" * 10_000)) == 500


def test_an_evaluator_killed_mid_task_leaves_no_folder_and_no_cgroup(tmp_path):
    spec = _policy(tmp_path, "idle", "")
    script = f"""
import os, signal, numpy as np
from zoe_env.leaderboard.submission import PolicyProcess
p = PolicyProcess({spec!r}, "feedforward", files=({spec!r},))
p.act(np.zeros({N_FF}), True)
print(p._write_dir, " ".join(map(str, p._cgroups)), flush=True)
os.kill(os.getpid(), signal.SIGKILL)
"""
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert out.returncode == -9, out.stderr
    left = out.stdout.split()
    assert left and left[0].startswith(tempfile.gettempdir())
    deadline = time.time() + 5
    while any(os.path.exists(p) for p in left) and time.time() < deadline:
        time.sleep(0.05)
    assert not [p for p in left if os.path.exists(p)]


def test_a_fork_bomb_stops_at_the_pids_limit():
    from zoe_env.leaderboard.submission import CGROUP_ROOTS, MAX_PROCESSES

    if not os.access(CGROUP_ROOTS["pids"], os.W_OK):
        pytest.skip(
            "no writable pids cgroup here (not root): the limit is not in force, and the status says so"
        )
    spec = _policy(
        Path(tempfile.mkdtemp()),
        "bomb",
        """
        made = 0
        for _ in range(3 * MAX):
            try:
                if os.fork() == 0:
                    time.sleep(30)
                    os._exit(0)
                made += 1
            except OSError as err:
                raise RuntimeError(f"forked {made}, then {type(err).__name__}") from None
        raise RuntimeError(f"forked {made}")
        """.replace("MAX", str(MAX_PROCESSES)),
    )
    reason = _failure(spec, step_timeout=60.0)
    made = int(reason.split("forked ")[1].split(",")[0])
    assert made < MAX_PROCESSES and "BlockingIOError" in reason, reason


# -- found by a second attack: metadata, framing, links, threads, keys, orphans -------------------

CHANNEL = "fd = [f for f in range(3, 64) if os.path.exists(f'/proc/self/fd/{f}')][0]\n"


def test_root_owned_files_keep_their_mode_times_and_xattrs(tmp_path):
    target = tmp_path / "rival.py"
    target.write_text("x = 1\n")
    target.chmod(0o600)
    before = os.stat(target)
    spec = _policy(
        tmp_path,
        "meta",
        f"""
        out = []
        for name, call in [("chmod", lambda: os.chmod({str(target)!r}, 0)),
                           ("utime", lambda: os.utime({str(target)!r}, (0, 0))),
                           ("setxattr", lambda: os.setxattr({str(target)!r}, "user.x", b"1")),
                           ("chmod_dir", lambda: os.chmod({str(tmp_path)!r}, 0o777))]:
            try:
                call()
                out.append(name + " ok")
            except OSError as err:
                out.append(f"{{name}} {{type(err).__name__}}")
        raise RuntimeError(" | ".join(out))
        """,
    )
    reason = _failure(spec)
    assert " ok" not in reason and reason.count("PermissionError") == 4, reason
    after = os.stat(target)
    assert (after.st_mode, after.st_mtime_ns) == (before.st_mode, before.st_mtime_ns)
    assert os.listxattr(target) == []


@pytest.mark.parametrize(
    ("reply", "expected"),
    [
        ("os.write(fd, struct.pack('<I', 37) + b'A'); time.sleep(600)", "timeout"),  # half a frame
        ("os.write(fd, b'\\x05\\x00'); os._exit(3)", "inside a message"),
        ("os.write(fd, struct.pack('<I', 16001) + b'T' + b'[' * 16000); time.sleep(600)", "status message"),
        (
            "f = b'A' + struct.pack('<I', 99) + bytes(32); os.write(fd, struct.pack('<I', len(f)) + f)",
            "step 99",
        ),
    ],
    ids=["half_frame", "eof_inside", "deep_json_after_load", "wrong_step"],
)
def test_a_malformed_or_stalled_reply_is_a_policy_error_in_bounded_time(tmp_path, reply, expected):
    spec = _policy(tmp_path, "frame", CHANNEL + reply)
    started = time.perf_counter()
    reason = _failure(spec, step_timeout=2.0)
    assert expected in reason, reason
    assert time.perf_counter() - started < 15


def test_a_policy_that_answers_without_reading_cannot_block_the_evaluator(tmp_path):
    spec = _policy(
        tmp_path,
        "spam",
        CHANNEL
        + textwrap.dedent(
            """
        import threading
        def spam():
            k = 1
            while True:
                f = b"A" + struct.pack("<I", k) + bytes(32)
                os.write(fd, struct.pack("<I", len(f)) + f)
                k += 1
        if self.n == 1:
            threading.Thread(target=spam, daemon=True).start()
            time.sleep(10**6)
        """
        ),
    )
    started = time.perf_counter()
    reason = _failure(spec, steps=100_000, step_timeout=2.0)
    assert "timeout" in reason or "step" in reason, reason
    assert time.perf_counter() - started < 60


def test_a_status_that_breaks_the_json_parser_before_loading_is_a_policy_error(tmp_path):
    spec = _policy(
        tmp_path, "deep", "", CHANNEL + "os.write(fd, struct.pack('<I', 16001) + b'T' + b'[' * 16000)\n"
    )
    reason = _failure(spec)
    assert "not JSON" in reason or "unexpected status" in reason, reason


def test_links_and_escape_codes_in_a_submission_are_refused_when_parsed(tmp_path):
    secret = tmp_path / "secret.txt"
    secret.write_text("not the submitter's")
    model = tmp_path / "sb3"
    model.mkdir()
    (model / "model.zip").write_bytes(b"PK")
    (model / "vecnormalize.pkl").symlink_to(secret)
    with pytest.raises(ValueError, match="symbolic link"):
        parse_submission(f"sb3:PPO:{model / 'model.zip'}:feedforward")
    (tmp_path / "linked.py").symlink_to(secret)
    with pytest.raises(ValueError, match="symbolic link"):
        parse_submission(str(tmp_path / "linked.py"))
    loud = tmp_path / "evil\x1b]0;pwned\x07\x1b[2J.py"
    loud.write_text("def make_policy(o, a):\n    return None\n")
    with pytest.raises(ValueError, match="letters, digits") as err:
        parse_submission(str(loud))
    assert "\x1b" not in str(err.value)


def test_every_thread_of_the_policy_is_confined_and_the_sandbox_refuses_a_threaded_process(tmp_path):
    spec = _policy(
        tmp_path,
        "threads",
        """
        import threading
        threading.Thread(target=time.sleep, args=(1,), daemon=True).start()
        out = []
        for task in sorted(os.listdir("/proc/self/task")):
            status = open(f"/proc/self/task/{task}/status").read()
            caps = status.split("CapEff:")[1].split()[0]
            mode = status.split("Seccomp:")[1].split()[0]
            out.append(f"{caps}/{mode}")
        raise RuntimeError("threads " + " ".join(out))
        """,
    )
    reason = _failure(spec)
    threads = reason.split("threads ")[1].split()
    assert len(threads) >= 2 and set(threads) == {"0000000000000000/2"}, reason
    script = """
import threading, time
from zoe_env.leaderboard import sandbox
threading.Thread(target=time.sleep, args=(5,), daemon=True).start()
try:
    sandbox.enter(sandbox.SandboxConfig(read=(), write_dir="/tmp"))
except OSError as err:
    print("refused:", err)
"""
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60)
    assert "refused:" in out.stdout and "threads" in out.stdout, out.stdout + out.stderr


@pytest.mark.parametrize("where", ["import", "predict"])
def test_the_policy_reaches_no_keyring_no_new_namespace_no_watch_and_no_cgroup(tmp_path, where):
    spec = _probe(
        tmp_path,
        "kernel",
        """
        libc = ctypes.CDLL(None, use_errno=True)
        out = [f"keyctl {libc.syscall(250, 0, -3, 0)}:{ctypes.get_errno()}",  # the session keyring
               f"unshare {libc.unshare(0x10000000)}:{ctypes.get_errno()}",
               f"inotify {libc.inotify_init1(0)}:{ctypes.get_errno()}"]
        try:
            os.listdir("/sys/fs/cgroup/memory")
            out.append("cgroups listed")
        except OSError as err:
            out.append(f"cgroups {type(err).__name__}")
        raise RuntimeError(" | ".join(out))
        """,
        where,
    )
    reason = _failure(spec)
    assert "keyctl -1:1 " in reason + " " and "unshare -1:1" in reason and "inotify -1:1" in reason, reason
    assert "cgroups PermissionError" in reason, reason


def test_a_policy_stuck_in_predict_dies_with_its_evaluator(tmp_path):
    spec = _policy(
        tmp_path,
        "stuck",
        """
        import threading
        if self.n == 2:
            threading.Thread(target=time.sleep, args=(10**6,)).start()  # not a daemon: no exit on EOF
            time.sleep(10**6)
        """,
    )
    script = f"""
import os, signal, threading, numpy as np
from zoe_env.leaderboard.submission import PolicyProcess
p = PolicyProcess({spec!r}, "feedforward", files=({spec!r},), step_timeout=600)
p.act(np.zeros({N_FF}), True)
print(p._proc.pid, p._write_dir, " ".join(map(str, p._cgroups)), flush=True)
threading.Timer(1.0, lambda: os.kill(os.getpid(), signal.SIGKILL)).start()
p.act(np.zeros({N_FF}), False)
"""
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert out.returncode == -9, out.stderr
    host, *left = out.stdout.split()

    def alive() -> bool:
        try:
            os.kill(int(host), 0)
            return True
        except ProcessLookupError:
            return False

    deadline = time.time() + 10
    while (alive() or any(os.path.exists(p) for p in left)) and time.time() < deadline:
        time.sleep(0.05)
    assert not alive() and not [p for p in left if os.path.exists(p)]


# -- found by a third attack: the OOM killer's choice, restarts, loading time, inode flags ----------


def test_memory_the_policy_hides_from_its_rss_kills_the_policy_not_its_keeper(tmp_path):
    spec = _policy(
        tmp_path,
        "memfd",
        """
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, 0)  # no parent-death signal
        os.setsid()
        fd = os.memfd_create("fill")
        while True:
            os.write(fd, b"\\xab" * 65536)
        """,
    )
    proc = PolicyProcess(spec, "feedforward", files=(spec,), memory_bytes=512 * 2**20, step_timeout=60.0)
    with pytest.raises(PolicyFailure, match="out of memory"):
        proc.act(np.zeros(N_FF), True)
    host = proc._proc
    assert host is None  # closed on the failure, never restarted behind the caller's back
    groups = {str(p) for p in Path("/sys/fs/cgroup/memory").glob(f"zoe-policy-{os.getpid()}-*")}
    assert not groups
    proc.close()


def test_a_policy_that_dies_between_calls_is_a_failure_and_leaves_nothing(tmp_path):
    spec = _policy(tmp_path, "quitter", "import threading; threading.Timer(0.05, os._exit, (0,)).start()")
    proc = PolicyProcess(spec, "feedforward", files=(spec,))
    proc.act(np.zeros(N_FF), True)
    time.sleep(0.5)
    with pytest.raises(PolicyFailure, match="died"):
        proc.act(np.zeros(N_FF), False)
    proc.close()
    mine = [
        p
        for r in ("/sys/fs/cgroup/memory", "/sys/fs/cgroup/pids")
        for p in Path(r).glob(f"zoe-policy-{os.getpid()}-*")
    ]
    assert not mine


def test_loading_time_counts_against_the_entrys_budget(tmp_path):
    spec = _policy(tmp_path, "slowload", "", "time.sleep(1.0)\n")
    proc = PolicyProcess(spec, "feedforward", files=(spec,), budget=0.5)
    proc.act(np.zeros(N_FF), True)  # within budget when it began
    assert proc.spent >= 1.0
    with pytest.raises(PolicyFailure, match="time budget"):
        proc.act(np.zeros(N_FF), False)
    proc.close()


def test_inode_flags_leases_and_a_million_files_are_refused(tmp_path):
    spec = _policy(
        tmp_path,
        "inode",
        f"""
        out = []
        fd = os.open({str(tmp_path / "inode.py")!r}, os.O_RDONLY)
        for name, call in [("setflags", lambda: fcntl.ioctl(fd, 0x40086602, struct.pack("l", 0x40))),
                           ("lease", lambda: fcntl.fcntl(fd, 1024, fcntl.F_RDLCK))]:
            try:
                call()
                out.append(name + " ok")
            except OSError as err:
                out.append(f"{{name}} {{type(err).__name__}}")
        made = 0
        try:
            for k in range(50_000):
                open(f"f{{k}}", "w").close()
                made += 1
        except OSError as err:
            out.append(f"files {{made}} {{type(err).__name__}}")
        raise RuntimeError(" | ".join(out))
        """,
    )
    reason = _failure(spec, step_timeout=60.0)
    assert "setflags PermissionError" in reason and "lease PermissionError" in reason, reason
    made = int(reason.split("files ")[1].split()[0])
    assert made < policy_host.MAX_FILES and f"files {made} OSError" in reason, reason


def test_a_submission_that_breaks_the_parser_is_refused_with_a_message(tmp_path):
    deep = tmp_path / "deep.py"
    deep.write_text("x = " + "+".join(["1"] * 200_000) + "\ndef make_policy(o, a):\n    return None\n")
    with pytest.raises(ValueError, match="does not parse"):
        parse_submission(str(deep))
    long = tmp_path / "long.py"
    long.write_text(f"TRACKS = ({'x' * 2000!r},)\ndef make_policy(o, a):\n    return None\n")
    with pytest.raises(ValueError, match="TRACKS") as err:
        parse_submission(str(long))
    assert len(str(err.value)) < 300


def test_a_run_leaves_no_private_folder_and_no_cgroup_behind(tmp_path):
    def left() -> set[str]:
        roots = (tempfile.gettempdir(), "/sys/fs/cgroup/memory", "/sys/fs/cgroup/pids")
        return {str(p) for root in roots for p in Path(root).glob("zoe-policy-*")}

    before = left()
    suite = load_suite(TINY)
    store = Store(tmp_path / "lb.db")
    subs = [parse_submission(str(baselines_dir() / f"{n}.py")) for n in ("kinematic_2d", "pure_pursuit")]
    flat = [(s.name, c, seed) for s in suite.strata.values() if s.name == "flat" for c, seed in s.episodes()]
    evaluate(plan(subs, suite, store, flat), store, workers=2)
    store.close()
    assert left() <= before  # every worker closed its policies as it exited


def test_a_slow_load_does_not_count_against_the_episodes_predict_budget(tmp_path):
    suite = load_suite(TINY)
    store = Store(tmp_path / "lb.db")
    heavy = parse_submission(_policy(tmp_path, "heavy", "", "time.sleep(3.0)\n"))  # torch-sized imports
    flat = [(s.name, c, seed) for s in suite.strata.values() if s.name == "flat" for c, seed in s.episodes()]
    evaluate(plan([heavy], suite, store, flat[:1], tracks=["feedforward"]), store, workers=1)
    rows = store.rows(suite.version)
    store.close()
    assert rows and all(r["failure"] != "policy_error" for r in rows), [r["reason"] for r in rows]
