"""The policy process: a fresh interpreter that confines itself, loads one submission and answers.

The evaluator starts it with :func:`command` (``subprocess``, never ``multiprocessing``): no
controlling terminal (its own session), standard streams on ``/dev/null``, no file descriptor but
its channel, an environment of :data:`PASSED_ENV` alone. Before the submission's first line runs,
the process (trusted code so far)

1. joins the memory and pids cgroups the evaluator made for it (shared memory and tmpfs pages
   count there, unlike ``RLIMIT_DATA``);
2. enters new mount, PID, network, UTS and IPC namespaces and forks: the child is PID 1 of its
   namespace, so every process the submission forks dies with it, and the ``/proc`` mounted there
   shows no process outside; its private folder is a size-limited tmpfs;
3. enters :func:`zoe_env.leaderboard.sandbox.enter` (rlimits, every capability dropped, Landlock,
   seccomp), reports what applied, and only then imports the submission.

The channel is a Unix stream socket; each message is a frame (a u32 little-endian length, then
that many bytes) of the fixed binary format below; nothing is pickled in either direction. The
evaluator reads a frame whole within its deadline and only up to :data:`MAX_MESSAGE` bytes, sends
within its deadline too, and parses what it read with :func:`parse_reply`: an action answers the
observation of the same step number, or it is a protocol error.

=========  ==============================  ===========================================
direction  message                         bytes (little-endian)
=========  ==============================  ===========================================
to host    configuration                   ``C`` + UTF-8 JSON (from the evaluator only)
to host    observation                     ``O`` + u32 step + u8 episode start + n x float64
to host    stop                            ``S``
to parent  what the sandbox applied        ``T`` + UTF-8 JSON (before the submission loads)
to parent  loaded                          ``R``
to parent  action                          ``A`` + u32 step + 4 x float64: exactly 37 bytes
to parent  error                           ``E`` + UTF-8 reason, at most :data:`MAX_REASON`
=========  ==============================  ===========================================
"""

from __future__ import annotations

import contextlib
import ctypes
import json
import os
import re
import signal
import socket
import struct
import sys
import time
import traceback
import unicodedata
from collections.abc import Iterable
from typing import Any

import numpy as np

__all__ = [
    "MAX_MESSAGE",
    "MAX_REASON",
    "PASSED_ENV",
    "NormalizedModel",
    "ProtocolError",
    "clean_reason",
    "command",
    "encode_observation",
    "load_policy",
    "main",
    "parse_reply",
    "parse_status",
    "recv_frame",
    "remove_cgroups",
    "send_frame",
]

MAX_MESSAGE = 16 * 1024  # bytes: the largest frame the evaluator reads; a larger one is a policy error
MAX_REASON = 1024  # bytes of an error's reason (UTF-8), cut by the host; the parent cuts again
ACTION_SIZE = 4
CLEANUP_GRACE = 2.0  # s the intermediate leaves the cgroups to a living evaluator
MAX_FILES = 10_000  # inodes of the private folder: a million empty files would make cleaning it slow
# What the policy's environment holds, taken from the evaluator's where set: thread counts and the
# numerical libraries' processor settings (results can depend on them), the locale. Nothing else
# (no token, no path of the evaluator's) reaches a submission.
PASSED_ENV = (
    "OMP_NUM_THREADS",
    "MKL_NUM_THREADS",
    "OPENBLAS_NUM_THREADS",
    "OPENBLAS_CORETYPE",
    "OPENBLAS_L2_SIZE",
    "PYTHONHASHSEED",
    "LANG",
    "LC_ALL",
)

_ANSI = re.compile(r"\x1b(\[[0-?]*[ -/]*[@-~]|\][^\x07\x1b]*(\x07|\x1b\\)?|[@-Z\\-_])")


class ProtocolError(RuntimeError):
    """A frame from the policy process that is not one of the messages it may send."""


def clean_reason(raw: bytes | str, limit: int = 500) -> str:
    """Return ``raw`` as one printable line: escape sequences and control characters removed, cut."""
    text = raw.decode("utf-8", errors="replace") if isinstance(raw, bytes) else raw
    text = _ANSI.sub("", text)
    text = "".join(
        " " if ch in "\t\n\r" else ch for ch in text if ch in "\t\n\r" or unicodedata.category(ch)[0] != "C"
    )
    text = " ".join(text.split())
    return text if len(text) <= limit else text[: limit - 3] + "..."


_HEADER = struct.Struct("<I")
_STEP = struct.Struct("<I")


def send_frame(sock: socket.socket, payload: bytes, deadline: float | None = None) -> None:
    """Send one frame; by ``deadline`` (``time.monotonic()``) or raise TimeoutError."""
    _until(sock, deadline)
    sock.sendall(_HEADER.pack(len(payload)) + payload)


def recv_frame(sock: socket.socket, limit: int | None = None, deadline: float | None = None) -> bytes:
    """Return one whole frame; raise EOFError, TimeoutError, or ProtocolError if over ``limit`` bytes."""
    (size,) = _HEADER.unpack(_recv_exactly(sock, _HEADER.size, deadline))
    if limit is not None and size > limit:
        raise ProtocolError(f"a message of {size} bytes, over {limit}")
    return _recv_exactly(sock, size, deadline)


def _until(sock: socket.socket, deadline: float | None) -> None:
    if deadline is None:
        sock.settimeout(None)
        return
    left = deadline - time.monotonic()
    if left <= 0:
        raise TimeoutError
    sock.settimeout(left)


def _recv_exactly(sock: socket.socket, size: int, deadline: float | None) -> bytes:
    parts, got = [], 0
    while got < size:
        _until(sock, deadline)
        chunk = sock.recv(min(size - got, 1 << 16))
        if not chunk:
            raise EOFError("the channel closed" + (" inside a message" if got else ""))
        parts.append(chunk)
        got += len(chunk)
    return b"".join(parts)


def encode_observation(obs: np.ndarray, episode_start: bool, step: int) -> bytes:
    """Return the frame of one observation, numbered ``step``."""
    values = np.ascontiguousarray(obs, dtype="<f8").ravel()
    return b"O" + _STEP.pack(step) + struct.pack("<B", bool(episode_start)) + values.tobytes()


def parse_reply(frame: bytes, step: int | None = None) -> tuple[str, Any]:
    """Return (kind, payload) of a frame from the policy process; raise ProtocolError otherwise.

    ``action``: a float64 array of shape (4,), any values (the caller validates them), which must
    answer ``step``; ``error``: a cleaned reason; ``status``: the raw JSON bytes (see
    :func:`parse_status`); ``ready``: None.
    """
    if not frame:
        raise ProtocolError("an empty message")
    kind, body = frame[:1], frame[1:]
    if kind == b"A":
        if len(body) != _STEP.size + 8 * ACTION_SIZE:
            raise ProtocolError(f"an action message of {len(frame)} bytes, expected {1 + _STEP.size + 32}")
        (answered,) = _STEP.unpack(body[: _STEP.size])
        if step is not None and answered != step:
            raise ProtocolError(f"an action for step {answered} when step {step} was asked")
        return "action", np.frombuffer(body[_STEP.size :], dtype="<f8").astype(np.float64)
    if kind == b"E":
        return "error", clean_reason(body[: MAX_REASON + 4])
    if kind == b"R" and not body:
        return "ready", None
    if kind == b"T":
        return "status", body
    raise ProtocolError(f"an unknown message (kind byte {frame[:1]!r}, {len(frame)} bytes)")


def parse_status(body: bytes) -> dict[str, Any]:
    """Return the sandbox status of a ``T`` message; raise ProtocolError if it is not a JSON object."""
    try:
        status = json.loads(body.decode("utf-8"))
    except (UnicodeDecodeError, ValueError, RecursionError):
        raise ProtocolError("a sandbox status that is not JSON") from None
    if not isinstance(status, dict):
        raise ProtocolError("a sandbox status that is not an object")
    return status


def command(fd: int) -> list[str]:
    """Return the command line that starts the host on channel ``fd``."""
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    code = (
        f"import sys; sys.path.insert(0, {root!r}); "
        "from zoe_env.leaderboard.policy_host import main; main(int(sys.argv[1]))"
    )
    # -I: no PYTHONPATH, no user site, no current folder on the path; -S is not used, so the
    # installation's site-packages (and an editable install's finder) stay importable.
    return [sys.executable, "-I", "-c", code, str(fd)]


# -- the host side: trusted until the submission loads ------------------------------------------

_CLONE_NEWNS, _CLONE_NEWUTS, _CLONE_NEWIPC = 0x00020000, 0x04000000, 0x08000000
_CLONE_NEWUSER, _CLONE_NEWPID, _CLONE_NEWNET = 0x10000000, 0x20000000, 0x40000000
_MS_NOSUID, _MS_NODEV, _MS_NOEXEC, _MS_REC, _MS_PRIVATE = 2, 4, 8, 0x4000, 1 << 18
_PR_SET_PDEATHSIG = 1


def _libc() -> ctypes.CDLL:
    return ctypes.CDLL(None, use_errno=True)


def _check(result: int, what: str) -> None:
    if result != 0:
        err = ctypes.get_errno()
        raise OSError(err, f"{what}: {os.strerror(err)}")


def _mount(source: str, target: str, fstype: str | None, flags: int, data: str | None = None) -> None:
    libc = _libc()
    _check(
        libc.mount(
            source.encode(),
            target.encode(),
            None if fstype is None else fstype.encode(),
            ctypes.c_ulong(flags),
            None if data is None else data.encode(),
        ),
        f"mount {fstype or source} on {target}",
    )


def _join_cgroups(paths: list[str]) -> str:
    for path in paths:
        with open(os.path.join(path, "cgroup.procs"), "w") as fh:
            fh.write(str(os.getpid()))
    return ", ".join(os.path.basename(os.path.dirname(p)) for p in paths)


def _unshare(status: dict[str, Any]) -> bool:
    """Enter new namespaces; return True if a PID namespace was made (then the caller forks)."""
    libc = _libc()
    flags = _CLONE_NEWNS | _CLONE_NEWPID | _CLONE_NEWNET | _CLONE_NEWUTS | _CLONE_NEWIPC
    if libc.unshare(ctypes.c_int(flags)) == 0:
        status["namespaces"] = "mount, pid, network, uts, ipc"
        return True
    first = ctypes.get_errno()
    uid, gid = os.getuid(), os.getgid()  # not root: an unprivileged user namespace, if allowed
    if libc.unshare(ctypes.c_int(flags | _CLONE_NEWUSER)) == 0:
        for name, text in (("setgroups", "deny"), ("uid_map", f"0 {uid} 1"), ("gid_map", f"0 {gid} 1")):
            with open(f"/proc/self/{name}", "w") as fh:
                fh.write(text)
        status["namespaces"] = "user, mount, pid, network, uts, ipc"
        return True
    status["namespaces"] = "none"
    status.setdefault("problems", []).append(f"namespaces: unshare refused ({os.strerror(first)})")
    return False


def _inside_namespaces(write_dir: str, tmpfs_bytes: int, status: dict[str, Any]) -> None:
    """As PID 1 of the new namespaces: private mounts, a /proc of its own, a tmpfs private folder."""
    _mount("none", "/", None, _MS_REC | _MS_PRIVATE)
    _mount("proc", "/proc", "proc", _MS_NOSUID | _MS_NODEV | _MS_NOEXEC)
    options = f"size={tmpfs_bytes},nr_inodes={MAX_FILES},mode=0700"
    _mount("tmpfs", write_dir, "tmpfs", _MS_NOSUID | _MS_NODEV, options)
    status["proc"] = "its own: no process outside the sandbox is visible"
    status["private_folder"] = f"tmpfs of {tmpfs_bytes} bytes and {MAX_FILES} files, gone with the process"


def _clean_up(config: dict[str, Any], evaluator: int) -> None:
    """Remove the private folder and, unless the evaluator does it first, the cgroups.

    A living evaluator removes the cgroups itself, after it has read why its policy died; one that
    is dying (its end closed the channel, which ended the policy) may still be our parent for a
    moment, so the cgroups wait for it up to :data:`CLEANUP_GRACE` seconds.
    """
    import shutil

    write_dir = config["sandbox"]["write_dir"]
    _libc().umount2(write_dir.encode(), ctypes.c_int(2))  # MNT_DETACH: the tmpfs goes
    shutil.rmtree(write_dir, ignore_errors=True)
    cgroups = list(config.get("cgroups") or ())
    deadline = time.monotonic() + CLEANUP_GRACE
    while os.getppid() == evaluator and any(map(os.path.isdir, cgroups)) and time.monotonic() < deadline:
        time.sleep(0.05)
    remove_cgroups(p for p in cgroups if os.path.isdir(p))


def remove_cgroups(paths: Iterable[str | os.PathLike[str]]) -> None:
    """Remove each cgroup folder, waiting up to a second for it to empty."""
    for path in paths:
        for _ in range(50):  # the kernel empties a cgroup a moment after its last task dies
            try:
                os.rmdir(path)
                break
            except FileNotFoundError:
                break
            except OSError:
                time.sleep(0.02)


def _leave_cgroups(config: dict[str, Any]) -> None:
    """Move the calling process back to the root of each hierarchy it joined."""
    for path in config.get("cgroups") or ():
        with (
            contextlib.suppress(OSError),
            open(os.path.join(os.path.dirname(path), "cgroup.procs"), "w") as fh,
        ):
            fh.write(str(os.getpid()))


def _isolate(config: dict[str, Any], sock: socket.socket, status: dict[str, Any]) -> None:
    """Join the cgroups, enter the namespaces and fork; the intermediate waits, cleans up and exits.

    The child (PID 1 of the new namespaces, where they could be made) is single-threaded, as fork
    leaves it: Landlock and the capability drop bind the calling thread only, and threads the
    libraries started before (OpenBLAS's) stay in the intermediate. The intermediate ends the
    child if the evaluator dies (its parent-death signal), and the child dies with the intermediate.
    """
    if config.get("cgroups"):
        status["cgroups"] = _join_cgroups(list(config["cgroups"]))
    namespaced = _unshare(status)
    evaluator = os.getppid()
    pid = os.fork()
    libc = _libc()
    if pid != 0:  # the intermediate: it keeps nothing of the submission's
        sock.close()
        _leave_cgroups(config)  # so that the policy's memory can never get it killed
        signal.signal(signal.SIGTERM, lambda *_: os.kill(pid, signal.SIGKILL))
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)
        if os.getppid() != evaluator:  # the evaluator died before the line above
            os.kill(pid, signal.SIGKILL)
        _, wait_status = os.waitpid(pid, 0)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)  # the evaluator's death may signal it now
        _clean_up(config, evaluator)
        os._exit(os.waitstatus_to_exitcode(wait_status) & 0xFF)
    libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)
    with open("/proc/self/oom_score_adj", "w") as fh:  # the policy, not a process outside, dies first
        fh.write("1000")
    if not namespaced:
        return
    try:
        _inside_namespaces(config["sandbox"]["write_dir"], int(config["tmpfs_bytes"]), status)
    except OSError as err:
        status.setdefault("problems", []).append(f"mounts: {err}")


class _BadAction(ValueError):
    """An action the evaluator could not apply: the policy's fault, with what was wrong."""


def _error_frame(reason: str) -> bytes:
    return b"E" + clean_reason(reason, MAX_REASON).encode("utf-8")[:MAX_REASON]


def _action_frame(action: Any, step: bytes) -> bytes:
    """Return the frame of a policy's action; raise _BadAction naming what is wrong with it."""
    try:
        values = np.asarray(action, dtype=np.float64)
    except (TypeError, ValueError, OverflowError) as err:
        raise _BadAction(f"returned a non-numeric action ({type(action).__name__}: {err})") from None
    if values.shape != (ACTION_SIZE,):
        raise _BadAction(f"returned an action of shape {values.shape}, expected ({ACTION_SIZE},)")
    return b"A" + step + values.astype("<f8").tobytes()


def _serve(sock: socket.socket, policy: Any, n_obs: int) -> None:
    state: Any = None
    expected = 1 + _STEP.size + 1 + 8 * n_obs
    while True:
        try:
            frame = recv_frame(sock)
        except (EOFError, OSError):
            return
        if frame[:1] != b"O" or len(frame) != expected:  # a stop, or nothing the evaluator sends
            return
        step = frame[1 : 1 + _STEP.size]
        episode_start = bool(frame[1 + _STEP.size])
        obs = np.frombuffer(frame[2 + _STEP.size :], dtype="<f8").astype(np.float64)
        try:
            if episode_start:
                state = None
            action, state = policy.predict(
                obs, state=state, episode_start=np.array([episode_start]), deterministic=True
            )
            reply = _action_frame(action, step)
        except _BadAction as err:
            reply = _error_frame(str(err))
        except BaseException as err:  # the policy's fault, whatever it raised
            reply = _error_frame("predict raised " + traceback.format_exception_only(type(err), err)[-1])
        send_frame(sock, reply)


class NormalizedModel:
    """An SB3 model that normalises each observation with its frozen ``VecNormalize`` statistics."""

    def __init__(self, model: Any, stats: Any) -> None:
        self.model, self.stats = model, stats
        self.observation_space = model.observation_space

    def predict(
        self, obs: Any, state: Any = None, episode_start: Any = None, deterministic: bool = True
    ) -> Any:
        normalized = self.stats.normalize_obs(np.asarray(obs, dtype=np.float64))
        return self.model.predict(normalized, state, episode_start, deterministic)


def _load_sb3(algo: str, path: str) -> Any:
    import pickle
    from pathlib import Path

    import stable_baselines3

    from zoe_env.residual import NORMALIZATION_FILE

    cls = getattr(stable_baselines3, algo, None)
    if cls is None:
        raise ValueError(f"stable_baselines3 has no algorithm {algo!r}")
    model = cls.load(path, device="cpu")
    stats_path = Path(path).with_name(NORMALIZATION_FILE)
    if not stats_path.is_file():
        return model
    with stats_path.open("rb") as f:
        # a VecNormalize without its env, SB3's own format: unpickled here, inside the sandbox,
        # by the submission's own process (it is the submission's code)
        stats = pickle.load(f)
    if stats.obs_rms.mean.shape != model.observation_space.shape:
        raise ValueError(
            f"{stats_path} normalises observations of shape {stats.obs_rms.mean.shape}, "
            f"but the model {path} takes {model.observation_space.shape}"
        )
    stats.training = False
    return NormalizedModel(model, stats)


def load_policy(spec: str, track: str, control_period: float | None = None) -> Any:
    """Load the policy of a parsed submission's ``spec`` for ``track``, called once every
    ``control_period`` seconds (default ``interface.CONTROL_PERIOD``) (in the sandbox: untrusted).

    A ``make_policy`` that takes a ``control_period`` argument is given it; one that does not
    assumes the default period, and is refused for any other.
    """
    import importlib
    import importlib.util
    import inspect
    import math

    from zoe_env import interface

    period = interface.CONTROL_PERIOD if control_period is None else float(control_period)

    if spec.startswith("sb3:"):
        _, algo, path, _track = spec.split(":")
        return _load_sb3(algo, path)
    if spec.startswith("residual:"):
        from zoe_env.residual import ResidualPolicy

        return ResidualPolicy.load(spec.split(":", 1)[1], dt=period)
    if spec.endswith(".py"):
        module_spec = importlib.util.spec_from_file_location("zoe_submission", spec)
        if module_spec is None or module_spec.loader is None:
            raise ValueError(f"cannot load {spec}")
        module = importlib.util.module_from_spec(module_spec)
        module_spec.loader.exec_module(module)
    else:
        module = importlib.import_module(spec)
    factory = getattr(module, "make_policy", None)
    if factory is None:
        raise ValueError(f"{spec} defines no make_policy(observation_space, action_space)")
    spaces = interface.observation_space(track), interface.action_space()
    try:
        parameters = inspect.signature(factory).parameters.values()
    except (TypeError, ValueError):  # a callable without a signature to read
        parameters = []  # type: ignore[assignment]
    takes_period = any(p.name == "control_period" or p.kind is p.VAR_KEYWORD for p in parameters)
    if takes_period:
        return factory(*spaces, control_period=period)
    if not math.isclose(period, interface.CONTROL_PERIOD, rel_tol=1e-9):
        raise ValueError(
            f"{spec}: make_policy takes no control_period, so it assumes {interface.CONTROL_RATE:g} Hz, "
            f"but this env runs at {1.0 / period:g} Hz (a control period of {period:g} s): give "
            "make_policy(observation_space, action_space, control_period) and use it"
        )
    return factory(*spaces)


def main(fd: int) -> None:
    """Run the policy process on channel ``fd``: confine, report, load, then answer observations."""
    from zoe_env.leaderboard import sandbox

    sock = socket.socket(fileno=fd)
    frame = recv_frame(sock, 1 << 20)
    if frame[:1] != b"C":
        raise SystemExit("policy host: the first message must be the configuration")
    config = json.loads(frame[1:].decode("utf-8"))
    sys.path[:] = [p for p in config["sys_path"] if p] + [p for p in sys.path if p not in config["sys_path"]]
    status: dict[str, Any] = {}
    confinement = sandbox.SandboxConfig(**config["sandbox"])
    try:
        if confinement.enabled:
            _isolate(config, sock, status)
        applied = sandbox.enter(confinement).as_dict()
    except BaseException as err:  # a sandbox that cannot be entered: nothing of the submission runs
        send_frame(sock, _error_frame(f"the sandbox could not be entered: {type(err).__name__}: {err}"))
        return
    applied["problems"] = status.pop("problems", []) + applied.get("problems", [])
    applied.update(status)
    send_frame(sock, b"T" + json.dumps(applied, sort_keys=True).encode("utf-8"))
    try:
        policy = load_policy(config["spec"], config["track"], float(config["control_period"]))
    except BaseException as err:  # anything, including SystemExit from a submission
        send_frame(sock, _error_frame(f"loading failed: {type(err).__name__}: {err}"))
        return
    send_frame(sock, b"R")
    _serve(sock, policy, int(config["n_obs"]))
