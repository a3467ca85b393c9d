"""Submissions, and the process that runs a submitted policy.

A submission is one of:

* a Python file (``path/to/entry.py``) or an importable module (``package.module``) that
  defines ``make_policy(observation_space, action_space)`` returning an object with
  stable-baselines3's ``predict(obs, state, episode_start, deterministic)``. A ``make_policy``
  that takes a ``control_period`` argument is given the env's control period (s) by keyword;
  one that does not assumes ``interface.CONTROL_PERIOD`` (20 Hz) and is refused on an env that
  runs at another rate. It may declare
  ``TRACKS`` (the tracks it runs on; default both) and ``FEEDFORWARD_FIELDS_ONLY = True`` (it reads
  only the feedforward track's fields, so its path-following episodes are its feedforward ones:
  they run once and are scored on both tracks);
* a stable-baselines3 model: ``sb3:ALGO:path/to/model.zip[:TRACK]`` (default path_following).

A submission is read, never imported, by the process that parses it: its declarations are read
from its source (``ast``), and a file without ``make_policy`` is refused there and then.

The policy runs in its own spawned process and sees only observations: never the simulator, the
seed or ``info``. :class:`PolicyProcess` enforces per-call time limits and turns an exception, a
hang, a NaN or a wrong shape into a :class:`PolicyFailure`.
"""

from __future__ import annotations

import ast
import contextlib
import functools
import hashlib
import importlib.util
import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from zoe_env.interface import TRACKS
from zoe_env.residual import NORMALIZATION_FILE

__all__ = [
    "PolicyFailure",
    "PolicyProcess",
    "Submission",
    "package_hash",
    "parse_submission",
    "result_modules",
]

TRACK_NAMES: tuple[str, ...] = TRACKS  # the observation tracks: interface.TRACKS


class PolicyFailure(RuntimeError):
    """The submitted policy raised, hung, or returned an invalid action."""


@dataclass(frozen=True)
class Submission:
    """A parsed submission: its display name, how to load it, the hash of its code, what it runs on.

    ``files`` are the submission's own files (the policy process may read them).
    """

    name: str
    spec: str
    code_hash: str
    tracks: tuple[str, ...] = TRACK_NAMES
    feedforward_only: bool = False
    files: tuple[str, ...] = ()

    def run_tracks(self, suite_tracks: tuple[str, ...]) -> tuple[str, ...]:
        """Return the tracks its episodes run on: one for a feedforward-only entry, else its tracks."""
        tracks = tuple(t for t in suite_tracks if t in self.tracks)
        if self.feedforward_only and tracks and "feedforward" in self.tracks:
            return ("feedforward",)  # its feedforward episodes are its episodes on every track
        return tracks

    def scored_tracks(self, suite_tracks: tuple[str, ...]) -> tuple[str, ...]:
        """Return the tracks it is scored on."""
        return tuple(t for t in suite_tracks if t in self.tracks)


# What an episode's numbers depend on, read from the package's import graph: every module the
# episode runner imports (transitively, the simulation, sensing, task, policy host and residual
# among them), every module a shipped baseline imports, and the module of the classes a saved
# residual agent is unpickled into (SB3 loads them by path, no import names them).
_RESULT_ROOTS = ("zoe_env.leaderboard.runner", "zoe_env.sb3_policies")


@functools.cache
def _package_imports() -> dict[str, set[str]]:
    """Return the package's import graph, read once a process (read only: shared by every caller)."""
    from zoe_env import imports

    return imports.import_graph()[0]


@functools.cache
def result_modules() -> tuple[str, ...]:
    """Return the package's modules whose code decides an episode's numbers (:func:`package_hash`)."""
    from zoe_env import imports
    from zoe_env.leaderboard.entries import ALL, baselines_dir

    roots = set(_RESULT_ROOTS)
    for name in ALL:
        roots |= imports.imported_modules(baselines_dir() / f"{name}.py")
    return tuple(sorted(imports.reachable(_package_imports(), roots)))


def _own_modules_hash(path: Path) -> bytes:
    """Return the bytes of the package's modules that the submission file ``path`` reaches beyond
    :func:`result_modules` (empty for a submission that imports none): its code hash covers them."""
    from zoe_env import imports

    reached = imports.reachable(_package_imports(), imports.imported_modules(path))
    extra = sorted(reached - set(result_modules()))
    files = imports.module_files()
    return b"".join(name.encode() + files[name].read_bytes() for name in extra)


def package_hash() -> str:
    """Return a hash of the zoe_env code and model that decide the results: :func:`result_modules`
    and the MJCF files. Editing any other module (the reports, the CLI, the hardware link) keeps it."""
    from zoe_env import assets, imports

    files = imports.module_files()
    h = hashlib.sha256()
    for name in result_modules():
        h.update(name.encode())
        h.update(files[name].read_bytes())
    for xml in sorted(assets.model_dir().glob("*.xml")):
        h.update(xml.name.encode())
        h.update(xml.read_bytes())
    return h.hexdigest()


def _declarations(source: str, where: str) -> tuple[tuple[str, ...], bool]:
    """Return (TRACKS, FEEDFORWARD_FIELDS_ONLY) declared in a submission's source; check make_policy."""
    try:
        tree = ast.parse(source, filename=where)
    except (SyntaxError, ValueError) as err:
        raise ValueError(f"submission {where} does not parse: {err}") from None
    except (RecursionError, MemoryError):
        raise ValueError(f"submission {where} does not parse: it nests too deeply") from None
    tracks: Any = TRACK_NAMES
    feedforward_only: Any = False
    has_factory = False
    for node in tree.body:
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef) and node.name == "make_policy":
            has_factory = True
        targets: list[Any] = []
        if isinstance(node, ast.Assign):
            targets = node.targets
        elif isinstance(node, ast.AnnAssign) and node.value is not None:
            targets = [node.target]
        for target in targets:
            if not isinstance(target, ast.Name) or target.id not in (
                "TRACKS",
                "FEEDFORWARD_FIELDS_ONLY",
                "make_policy",
            ):
                continue
            if target.id == "make_policy":
                has_factory = True
                continue
            assert isinstance(node, ast.Assign | ast.AnnAssign) and node.value is not None
            value = node.value
            try:
                literal = ast.literal_eval(value)
            except (ValueError, TypeError, SyntaxError, RecursionError, MemoryError):
                raise ValueError(f"submission {where}: {target.id} must be a literal") from None
            if target.id == "TRACKS":
                tracks = literal
            else:
                feedforward_only = literal
    if not has_factory:
        raise ValueError(f"submission {where} defines no make_policy(observation_space, action_space)")
    if isinstance(tracks, str):
        tracks = (tracks,)
    if not isinstance(tracks, list | tuple) or not tracks or any(t not in TRACK_NAMES for t in tracks):
        shown = repr(tracks)
        shown = shown if len(shown) <= 80 else shown[:77] + "..."
        raise ValueError(f"submission {where}: TRACKS must name some of {TRACK_NAMES}, got {shown}")
    if not isinstance(feedforward_only, bool):
        raise ValueError(f"submission {where}: FEEDFORWARD_FIELDS_ONLY must be True or False")
    return tuple(tracks), feedforward_only


_NAME = re.compile(r"[A-Za-z0-9_.:+-]{1,64}")


def _own_file(path: Path, what: str = "submission file") -> Path:
    """Return ``path`` resolved: one of a submission's own regular files, never a symbolic link.

    The policy may read its own files; a link would make that any file the link names.
    """
    if path.is_symlink():
        raise ValueError(f"{what} {path} is a symbolic link: give the file itself")
    if not path.is_file():
        raise ValueError(f"{what} not found: {path}")
    return path.resolve()


def _named(sub: Submission) -> Submission:
    if not _NAME.fullmatch(sub.name):
        raise ValueError(
            f"a submission's name (its file's stem, or folder) is up to 64 letters, digits and _ . : + -, "
            f"got {sub.name.encode('unicode_escape').decode()!r}"
        )
    return sub


def parse_submission(spec: str) -> Submission:
    """Return the :class:`Submission` for ``spec``; raise ValueError naming what is wrong."""
    return _named(_parse(spec))


def _parse(spec: str) -> Submission:
    base = package_hash()
    if spec.startswith("sb3:"):
        parts = spec.split(":")
        if len(parts) not in (3, 4) or not parts[1] or not parts[2]:
            raise ValueError(f"an SB3 submission is sb3:ALGO:PATH.zip[:TRACK], got {spec!r}")
        path = _own_file(Path(parts[2]), "SB3 model file")
        track = parts[3] if len(parts) == 4 else "path_following"
        if track not in TRACK_NAMES:
            raise ValueError(f"an SB3 submission's TRACK must be one of {TRACK_NAMES}, got {track!r}")
        digest = hashlib.sha256(_model_bytes(path) + base.encode()).hexdigest()
        stats = path.with_name(NORMALIZATION_FILE)
        has_stats = stats.is_file() or stats.is_symlink()
        files = (str(path),) + ((str(_own_file(stats, "SB3 normalisation file")),) if has_stats else ())
        resolved = f"sb3:{parts[1]}:{path.resolve()}:{track}"
        return Submission(f"{parts[1].lower()}:{path.stem}", resolved, digest[:16], (track,), False, files)
    if spec.startswith("residual:"):
        return _parse_residual(spec, base)
    path = Path(spec)
    if path.suffix == ".py":
        origin = _own_file(path)
        name, loader = path.stem, str(origin)
    else:
        try:
            found = importlib.util.find_spec(spec)
        except (ImportError, ValueError):
            found = None
        if found is None or found.origin is None or not found.origin.endswith(".py"):
            raise ValueError(
                f"submission {spec!r} is neither a .py file, an importable module nor sb3:ALGO:PATH"
            )
        origin = Path(found.origin).resolve()
        name, loader = spec.rsplit(".", 1)[-1], spec
    source = origin.read_bytes()
    tracks, feedforward_only = _declarations(source.decode(), str(origin))
    # the code hash: its source, the package's results hash and any other module of the package it
    # reaches (a submission may drive code the episode runner does not)
    digest = hashlib.sha256(source + base.encode() + _own_modules_hash(origin)).hexdigest()
    return Submission(name, loader, digest[:16], tracks, feedforward_only, (str(origin),))


def _parse_residual(spec: str, base: str) -> Submission:
    """Return the submission of ``residual:NAME`` (a shipped agent) or ``residual:PATH`` (its folder)."""
    from zoe_env.leaderboard.entries import baselines_dir
    from zoe_env.residual import CONFIG_FILE, MODEL_FILE, ResidualConfig, find_agent

    folder = find_agent(spec.split(":", 1)[1])
    own = [_own_file(folder / CONFIG_FILE, "agent file"), _own_file(folder / MODEL_FILE, "agent file")]
    stats = folder / NORMALIZATION_FILE
    if stats.is_file() or stats.is_symlink():
        own.append(_own_file(stats, "agent file"))
    config = ResidualConfig.load(folder)
    base_source = baselines_dir() / f"{config.base}.py"  # the base is part of what the agent is
    digest = hashlib.sha256(b"".join(p.read_bytes() for p in [*own, base_source]) + base.encode())
    files = tuple(str(p.resolve()) for p in [*own, base_source])
    return Submission(
        folder.name, f"residual:{folder}", digest.hexdigest()[:16], (config.track,), False, files
    )


def _model_bytes(path: Path) -> bytes:
    """Return the bytes a model's results depend on: the .zip and its normalisation statistics."""
    stats = path.with_name(NORMALIZATION_FILE)
    return path.read_bytes() + (stats.read_bytes() if stats.is_file() else b"")


CGROUP_ROOTS = {"memory": Path("/sys/fs/cgroup/memory"), "pids": Path("/sys/fs/cgroup/pids")}
PRIVATE_FOLDER_BYTES = 256 * 2**20  # the policy's tmpfs private folder (counted in its memory too)
MAX_PROCESSES = 64  # tasks in the policy's pids cgroup: a fork bomb stops there
MAX_OBSERVATION = 64  # float64 values in one observation (the tracks have 18 at most)


def _cgroups(memory_bytes: int) -> list[Path]:
    """Make the policy's memory and pids cgroups (cgroup v1, as root); return those made."""
    made = []
    name = f"zoe-policy-{os.getpid()}-{uuid.uuid4().hex[:12]}"
    for kind, root in CGROUP_ROOTS.items():
        if not os.access(root, os.W_OK):
            continue
        path = root / name
        try:
            path.mkdir()
            if kind == "memory":
                (path / "memory.limit_in_bytes").write_text(str(memory_bytes))
                swap = path / "memory.memsw.limit_in_bytes"
                if swap.exists():
                    swap.write_text(str(memory_bytes))
            else:
                (path / "pids.max").write_text(str(MAX_PROCESSES))
        except OSError:
            with contextlib.suppress(OSError):
                path.rmdir()
            continue
        made.append(path)
    return made


def _out_of_memory(paths: list[Path]) -> bool:
    """Return whether the kernel's OOM killer killed a task of the policy's memory cgroup."""
    for path in paths:
        with contextlib.suppress(OSError, ValueError):
            for line in (path / "memory.oom_control").read_text().splitlines():
                if line.startswith("oom_kill ") and int(line.split()[1]) > 0:
                    return True
    return False


class PolicyProcess:
    """A submitted policy in its own sandboxed process, with time limits on every call.

    ``track`` is the observation track the policy is made for and fed; ``files`` are the
    submission's own files, which it may read beside the Python installation and ``zoe_env``;
    ``sandbox=False`` runs it unconfined (trusted code only; the channel is the same).
    The process inherits nothing of the evaluator's (:mod:`zoe_env.leaderboard.policy_host`);
    every reply is parsed from its fixed format, never unpickled. ``budget`` caps the seconds
    its ``predict`` calls may take in all (the entry's time over every episode of this process).
    """

    def __init__(
        self,
        spec: str,
        track: str,
        load_timeout: float = 120.0,
        step_timeout: float = 2.0,
        files: tuple[str, ...] = (),
        sandbox: bool = True,
        memory_bytes: int = 4 * 2**30,
        budget: float = float("inf"),
        control_period: float | None = None,
    ) -> None:
        from zoe_env import interface

        self.spec = spec
        self.track = track
        self.control_period = interface.CONTROL_PERIOD if control_period is None else float(control_period)
        self.files = files
        self.sandbox = sandbox
        self.memory_bytes = memory_bytes
        self.sandbox_status: dict[str, Any] | None = None
        self.load_timeout = load_timeout
        self.step_timeout = step_timeout
        self.budget = budget
        self.spent = 0.0  # seconds its loads and predict() calls took, over every start
        self.predicting = 0.0  # of which its predict() calls
        self._proc: subprocess.Popen[bytes] | None = None
        self._sock: socket.socket | None = None
        self._steps = 0  # the step number of the last observation sent
        self._write_dir: str | None = None
        self._cgroups: list[Path] = []

    def start(self) -> None:
        """Start the process and wait until the submission has loaded."""
        from zoe_env import interface
        from zoe_env.leaderboard import policy_host, sandbox

        if self.spent > self.budget:
            raise PolicyFailure(f"timeout: the entry's time budget of {self.budget:g} s is spent")
        own = self.files or ((self.spec,) if self.spec.endswith(".py") else ())
        self._write_dir = tempfile.mkdtemp(prefix="zoe-policy-")
        confinement = sandbox.SandboxConfig(
            read=sandbox.read_paths(own),
            write_dir=self._write_dir,
            memory_bytes=self.memory_bytes,
            enabled=self.sandbox,
        )
        self._cgroups = _cgroups(self.memory_bytes) if self.sandbox else []
        config = {
            "spec": self.spec,
            "track": self.track,
            "control_period": self.control_period,
            "n_obs": int(interface.observation_space(self.track).shape[0]),
            "sandbox": {
                "read": list(confinement.read),
                "write_dir": confinement.write_dir,
                "cpu_seconds": confinement.cpu_seconds,
                "memory_bytes": confinement.memory_bytes,
                "cgroup_memory": any(p.parent == CGROUP_ROOTS["memory"] for p in self._cgroups),
                "enabled": confinement.enabled,
            },
            "cgroups": [str(p) for p in self._cgroups],
            "tmpfs_bytes": PRIVATE_FOLDER_BYTES,
            "sys_path": [os.path.abspath(p) for p in sys.path if p],
        }
        env = {k: os.environ[k] for k in policy_host.PASSED_ENV if k in os.environ}
        env.update(HOME=self._write_dir, TMPDIR=self._write_dir, PATH="/usr/bin:/bin")
        parent, child = socket.socketpair(socket.AF_UNIX, socket.SOCK_STREAM)
        self._sock = parent
        try:
            self._proc = subprocess.Popen(
                policy_host.command(child.fileno()),
                stdin=subprocess.DEVNULL,
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
                pass_fds=(child.fileno(),),
                close_fds=True,
                start_new_session=True,  # no controlling terminal; its own process group
                env=env,
                cwd=self._write_dir,
            )
        except OSError as err:  # no interpreter to start: nothing of it may stay behind
            self.close()
            raise PolicyFailure(f"the policy process could not start: {err}") from None
        finally:
            child.close()
        self._steps = 0
        deadline = time.monotonic() + self.load_timeout
        self._send(b"C" + json.dumps(config).encode("utf-8"), deadline, "loading")
        kind, payload = self._receive(deadline, "loading")
        if kind == "status":
            try:
                self.sandbox_status = policy_host.parse_status(payload)
            except policy_host.ProtocolError as err:
                self.close()
                raise PolicyFailure(f"sent {err}") from None
            kind, payload = self._receive(deadline, "loading")
        if kind != "ready":
            self.close()
            raise PolicyFailure(str(payload) if kind == "error" else f"loading: an unexpected {kind} message")

    def _died(self) -> PolicyFailure:
        code = None
        if self._proc is not None:
            with contextlib.suppress(subprocess.TimeoutExpired):
                code = self._proc.wait(timeout=1.0)
        oom = _out_of_memory(self._cgroups)
        self.close()
        if oom:
            return PolicyFailure(
                f"the policy process was killed: out of memory (its limit is {self.memory_bytes} bytes, "
                "shared memory and its private folder included)"
            )
        return PolicyFailure(f"the policy process died (exit code {code})")

    def _send(self, frame: bytes, deadline: float, what: str) -> None:
        from zoe_env.leaderboard.policy_host import send_frame

        assert self._sock is not None
        try:
            send_frame(self._sock, frame, deadline)
        except TimeoutError:  # it does not read what it is sent
            self.close()
            raise PolicyFailure(f"timeout: {what} took longer than allowed (it read nothing)") from None
        except OSError:
            raise self._died() from None

    def _receive(self, deadline: float, what: str, step: int | None = None) -> tuple[str, Any]:
        """Return the next message, read whole by ``deadline``; any fault is a PolicyFailure."""
        from zoe_env.leaderboard.policy_host import MAX_MESSAGE, ProtocolError, parse_reply, recv_frame

        assert self._sock is not None
        try:
            frame = recv_frame(self._sock, MAX_MESSAGE, deadline)
            return parse_reply(frame, step)
        except TimeoutError:
            limit = self.load_timeout if step is None else self.step_timeout
            self.close()
            raise PolicyFailure(f"timeout: {what} took longer than {limit:g} s") from None
        except EOFError as err:
            if "inside" in str(err):
                self.close()
                raise PolicyFailure("closed the channel inside a message") from None
            raise self._died() from None
        except ProtocolError as err:
            self.close()
            raise PolicyFailure(f"sent {err}") from None
        except OSError:
            raise self._died() from None

    def act(self, obs: np.ndarray, episode_start: bool) -> np.ndarray:
        """Return the policy's action for ``obs``, validated: shape (4,), finite as float32."""
        from zoe_env.leaderboard.policy_host import encode_observation

        if self.spent > self.budget:
            self.close()
            raise PolicyFailure(f"timeout: the entry's time budget of {self.budget:g} s is spent")
        if self._proc is not None and self._proc.poll() is not None:  # it died since its last reply
            raise self._died()
        if self._proc is None:
            started = time.perf_counter()
            try:
                self.start()
            finally:  # loading is the policy's time too
                self.spent += time.perf_counter() - started
        self._steps += 1
        started = time.perf_counter()
        deadline = time.monotonic() + self.step_timeout  # one for the call, sending and receiving
        try:
            what = "one predict() call"
            self._send(encode_observation(obs, episode_start, self._steps), deadline, what)
            kind, payload = self._receive(deadline, what, self._steps)
        finally:
            took = time.perf_counter() - started
            self.spent += took
            self.predicting += took
        if kind == "error":
            raise PolicyFailure(payload)
        if kind != "action":
            self.close()
            raise PolicyFailure(f"sent a {kind} message instead of an action")
        action: np.ndarray = payload
        if not np.all(np.isfinite(action)):
            raise PolicyFailure(f"returned a non-finite action {action.tolist()}")
        with np.errstate(over="ignore"):
            single = action.astype(np.float32)
        if not np.all(np.isfinite(single)):
            raise PolicyFailure(
                f"returned an action {action.tolist()} that is not finite in float32 "
                "(the wheel rates are float32, in [-1, 1])"
            )
        return action

    def close(self) -> None:
        """Stop the process and everything it started; remove its private folder and cgroups."""
        from zoe_env.leaderboard import policy_host

        if self._sock is not None:
            with contextlib.suppress(OSError):  # a stop it may never read: a short wait, then the kill
                policy_host.send_frame(self._sock, b"S", time.monotonic() + 0.2)
            self._sock.close()
            self._sock = None
        if self._proc is not None:
            with contextlib.suppress(subprocess.TimeoutExpired):
                self._proc.wait(timeout=1.0)
            for path in self._cgroups:  # every task of its cgroups, whatever session it made
                with contextlib.suppress(OSError):
                    for pid in (path / "cgroup.procs").read_text().split():
                        with contextlib.suppress(ProcessLookupError, PermissionError):
                            os.kill(int(pid), signal.SIGKILL)
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(self._proc.pid, signal.SIGKILL)  # and its process group
            self._proc.wait()
            self._proc = None
        policy_host.remove_cgroups(self._cgroups)
        self._cgroups = []
        if self._write_dir is not None:
            for _ in range(50):  # busy while the policy's mount namespace is still being torn down
                shutil.rmtree(self._write_dir, ignore_errors=True)
                if not os.path.exists(self._write_dir):
                    break
                time.sleep(0.02)
            self._write_dir = None
