"""The policy process's sandbox: in force before a submission is imported, inherited by its children.

Linux only; pure ctypes over the kernel's own interfaces, no library:

* **Landlock** (``landlock(7)``): the filesystem is read-only where the Python installation, the
  ``zoe_env`` package and the submission's own files are, and nowhere else (the store, the user's
  home beyond those, every other path: no access at all); writes go to one private temporary
  directory. From ABI 4 every TCP bind and connect is refused; from ABI 6 the process can reach no
  abstract Unix socket and signal no process outside its sandbox.
* **seccomp** (``seccomp(2)``): ``socket``, ``socketpair`` and ``io_uring_setup`` fail with
  EPERM, and so does every syscall of another architecture (a 32-bit ``socketcall``): the policy
  opens no socket of any kind (UDP, TCP, Unix) after it starts; it keeps only its pipe to the
  evaluator, opened before.
* **capabilities**: every one dropped (effective, permitted, inheritable, ambient and the bounding
  set), the securebits locked so that no exec regains them, ``PR_SET_NO_NEW_PRIVS``: a process
  running as root keeps uid 0 but none of root's powers (no ``sethostname``, no mount, no reading
  past a file's permissions).
* **rlimits**: CPU time (``RLIMIT_CPU``) and private memory (``RLIMIT_DATA``: an allocation past it
  is a ``MemoryError``, not a kill). ``RLIMIT_DATA`` does not count shared mappings: the memory
  cgroup that :mod:`zoe_env.leaderboard.policy_host` joins does; without one (not root, no cgroup
  v1), ``RLIMIT_AS`` stands in, which also counts address space reserved and never touched.

:func:`enter` applies what the kernel supports and returns what it applied; the leaderboard's
report prints it, so a kernel without a mechanism is stated, not hidden.
"""

from __future__ import annotations

import ctypes
import os
import platform
import resource
import struct
import sys
from collections.abc import Iterable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

__all__ = ["ETC_READ", "SandboxConfig", "enter", "probe", "read_paths", "seccomp_program"]

# What of /etc a policy may read: what the dynamic loader, the C library and Python's standard
# library read (chosen by hand; a residual agent, SB3 and torch, loads in the sandbox with it).
# Not /etc itself: shadow, ssh keys and the like stay unreadable even to a process of uid 0.
ETC_READ = (
    "ld.so.cache",
    "ld.so.conf",
    "ld.so.conf.d",
    "alternatives",
    "localtime",
    "timezone",
    "passwd",
    "group",
    "nsswitch.conf",
    "host.conf",
    "hosts",
    "os-release",
    "mime.types",
)

# landlock(7): syscall numbers (the same on every architecture) and access rights
_SYS_CREATE_RULESET, _SYS_ADD_RULE, _SYS_RESTRICT_SELF = 444, 445, 446
_CREATE_RULESET_VERSION = 1
_RULE_PATH_BENEATH = 1
_FS = {
    "execute": 1 << 0,
    "write_file": 1 << 1,
    "read_file": 1 << 2,
    "read_dir": 1 << 3,
    "remove_dir": 1 << 4,
    "remove_file": 1 << 5,
    "make_char": 1 << 6,
    "make_dir": 1 << 7,
    "make_reg": 1 << 8,
    "make_sock": 1 << 9,
    "make_fifo": 1 << 10,
    "make_block": 1 << 11,
    "make_sym": 1 << 12,
    "refer": 1 << 13,  # ABI 2
    "truncate": 1 << 14,  # ABI 3
    "ioctl_dev": 1 << 15,  # ABI 5
}
_FS_BY_ABI = {1: (1 << 13) - 1, 2: (1 << 14) - 1, 3: (1 << 15) - 1, 4: (1 << 15) - 1, 5: (1 << 16) - 1}
_READ = _FS["execute"] | _FS["read_file"] | _FS["read_dir"]
_FILE_RIGHTS = _FS["execute"] | _FS["write_file"] | _FS["read_file"] | _FS["truncate"] | _FS["ioctl_dev"]
_NET_BIND_TCP, _NET_CONNECT_TCP = 1 << 0, 1 << 1  # ABI 4
_SCOPE_ABSTRACT_UNIX, _SCOPE_SIGNAL = 1 << 0, 1 << 1  # ABI 6
_PR_SET_NO_NEW_PRIVS, _PR_SET_SECCOMP, _SECCOMP_MODE_FILTER = 38, 22, 2
# seccomp, per machine: the audit architecture and the syscalls refused with EPERM, by what they
# would reach that Landlock does not govern. socket making: any socket at all (the policy keeps
# only the channel it was given). metadata: a uid-0 process owns root's files, so without a
# capability it may still chmod, utime or set xattrs on any of them. keys: the kernel keyrings it
# shares with the evaluator. namespaces: new ones (and the powers inside them). watches: inotify
# and fanotify on folders it cannot read. Plus clone3 (ENOSYS, so the C library falls back to
# clone) and clone with a namespace flag (EPERM).
_SYSCALLS = {
    "x86_64": {
        "socket": (41, 53, 425, 426, 427),  # socket, socketpair, io_uring_setup/enter/register
        "metadata": (90, 91, 92, 93, 94, 132, 235, 260, 261, 268, 280, 452),  # chmod, chown, utime..
        "xattrs": (188, 189, 190, 197, 198, 199, 463, 466),  # set-, lset-, fset-, remove-..xattr(at)
        "keys": (248, 249, 250),  # add_key, request_key, keyctl
        "namespaces": (272, 308),  # unshare, setns
        "watches": (253, 254, 294, 300),  # inotify_init, inotify_add_watch, inotify_init1, fanotify_init
        "kernel": (298, 321, 323),  # perf_event_open, bpf, userfaultfd
    },
    "aarch64": {
        "socket": (198, 199, 425, 426, 427),
        "metadata": (52, 53, 54, 55, 88, 452),
        "xattrs": (5, 6, 7, 14, 15, 16, 463, 466),
        "keys": (217, 218, 219),
        "namespaces": (97, 268),
        "watches": (26, 27, 262),
        "kernel": (241, 280, 282),
    },
}
_ARCH = {"x86_64": (0xC000003E, 56, 435), "aarch64": (0xC00000B7, 220, 435)}  # audit arch, clone, clone3
# Calls refused by an argument's value (the low 32 bits of seccomp_data.args[k]): ioctl's inode
# flags, fsxattr, version, encryption and verity requests (Landlock governs ioctl on devices
# only, and uid 0 owns root's files), and fcntl's F_SETLEASE (a lease stalls other writers)
_FILE_IOCTLS = (0x40086602, 0x40046602, 0x401C5820, 0x40087602, 0x40047602, 0x800C6613, 0x40806685)
_BY_ARGUMENT = {
    "x86_64": {16: (1, _FILE_IOCTLS), 72: (1, (1024,))},  # ioctl, fcntl
    "aarch64": {29: (1, _FILE_IOCTLS), 25: (1, (1024,))},
}
_CLONE_NAMESPACES = 0x7E020080  # CLONE_NEWNS, NEWCGROUP, NEWUTS, NEWIPC, NEWUSER, NEWPID, NEWNET, NEWTIME
_X32_BIT = 0x40000000  # x86_64's x32 ABI: its numbers carry this bit


@dataclass(frozen=True)
class SandboxConfig:
    """What the policy process may read and write, and its limits."""

    read: tuple[str, ...]  # paths (files or folders) readable, with everything beneath them
    write_dir: str  # the one folder it may write in (its temporary directory)
    cpu_seconds: int = 3600  # RLIMIT_CPU: the process's CPU time over its whole life
    memory_bytes: int = 4 * 2**30  # RLIMIT_DATA, and the memory cgroup's limit
    cgroup_memory: bool = False  # a memory cgroup counts shared memory too (else RLIMIT_AS)
    enabled: bool = True


@dataclass
class SandboxStatus:
    """What :func:`enter` applied (or, where the kernel lacks it, did not)."""

    landlock_abi: int = 0
    filesystem: str = "not restricted"
    network: str = "not restricted"
    seccomp: str = "not applied"
    capabilities: str = "not dropped"
    abstract_unix_sockets: str = "not restricted"
    signals: str = "not restricted"
    limits: dict[str, Any] = field(default_factory=dict)
    problems: list[str] = field(default_factory=list)

    def as_dict(self) -> dict[str, Any]:
        """Return the status as plain data for the report."""
        return asdict(self)


def _libc() -> ctypes.CDLL:
    return ctypes.CDLL(None, use_errno=True)


def landlock_abi() -> int:
    """Return the kernel's Landlock ABI version (0: none)."""
    if sys.platform != "linux":
        return 0
    libc = _libc()
    libc.syscall.restype = ctypes.c_long
    abi = libc.syscall(
        ctypes.c_long(_SYS_CREATE_RULESET), None, ctypes.c_size_t(0), ctypes.c_uint32(_CREATE_RULESET_VERSION)
    )
    return max(int(abi), 0)


def read_paths(extra: Iterable[str] = ()) -> tuple[str, ...]:
    """Return what a policy may read: the Python installation, zoe_env, its data, and ``extra``.

    Only the package's own folders of a source checkout are readable, not the checkout itself
    (a store may live there).
    """
    import zoe_env
    from zoe_env import assets
    from zoe_env.leaderboard.entries import baselines_dir

    paths = {sys.prefix, sys.base_prefix, sys.exec_prefix, os.path.dirname(os.__file__)}
    for entry in sys.path:
        if entry and (
            "site-packages" in entry or "dist-packages" in entry or entry.startswith(sys.base_prefix)
        ):
            paths.add(entry)
    paths.add(str(Path(zoe_env.__file__).resolve().parent))
    paths.add(str(assets.model_dir()))
    paths.add(str(baselines_dir()))
    # the system's libraries and what they read (devices, CPU counts, locales), never /home or /root
    # of /sys, what CPU and memory counts are read from (not the cgroups, devices, network)
    paths.update(
        ("/usr", "/lib", "/lib64", "/bin", "/proc", "/sys/devices/system/cpu", "/sys/devices/system/node")
    )
    paths.update(f"/dev/{name}" for name in ("null", "urandom", "random", "zero"))
    paths.update(f"/etc/{name}" for name in ETC_READ)
    paths.update(extra)
    return tuple(sorted(p for p in paths if os.path.exists(p)))


def _landlock(config: SandboxConfig, abi: int, status: SandboxStatus) -> None:
    libc = _libc()
    libc.syscall.restype = ctypes.c_long
    fs = _FS_BY_ABI.get(abi, _FS_BY_ABI[5])
    net = (_NET_BIND_TCP | _NET_CONNECT_TCP) if abi >= 4 else 0
    scoped = (_SCOPE_ABSTRACT_UNIX | _SCOPE_SIGNAL) if abi >= 6 else 0
    attr = struct.pack("<QQQ", fs, net, scoped)[: 8 if abi < 4 else 16 if abi < 6 else 24]
    buf = ctypes.create_string_buffer(attr, len(attr))
    ruleset = libc.syscall(
        ctypes.c_long(_SYS_CREATE_RULESET), buf, ctypes.c_size_t(len(attr)), ctypes.c_uint32(0)
    )
    if ruleset < 0:
        raise OSError(ctypes.get_errno(), "landlock_create_ruleset failed")
    try:
        rules = [(p, _READ) for p in config.read] + [
            (config.write_dir, fs),
            ("/dev/null", _FS["write_file"] | _READ),
        ]
        for path, rights in rules:
            try:
                fd = os.open(path, os.O_PATH | os.O_CLOEXEC)
            except OSError:
                continue
            try:
                allowed = rights & fs
                if not os.path.isdir(path):
                    allowed &= _FILE_RIGHTS
                rule = ctypes.create_string_buffer(struct.pack("<Qi", allowed, fd), 12)
                if (
                    libc.syscall(
                        ctypes.c_long(_SYS_ADD_RULE),
                        ctypes.c_int(ruleset),
                        ctypes.c_int(_RULE_PATH_BENEATH),
                        rule,
                        ctypes.c_uint32(0),
                    )
                    < 0
                ):
                    status.problems.append(f"landlock rule on {path}: errno {ctypes.get_errno()}")
            finally:
                os.close(fd)
        if libc.prctl(_PR_SET_NO_NEW_PRIVS, 1, 0, 0, 0) != 0:
            raise OSError(ctypes.get_errno(), "prctl(PR_SET_NO_NEW_PRIVS) failed")
        if libc.syscall(ctypes.c_long(_SYS_RESTRICT_SELF), ctypes.c_int(ruleset), ctypes.c_uint32(0)) < 0:
            raise OSError(ctypes.get_errno(), "landlock_restrict_self failed")
    finally:
        os.close(ruleset)
    status.landlock_abi = abi
    status.filesystem = "landlock: read-only installation, package and submission; writes to a private folder"
    if abi >= 4:
        status.network = "landlock: every TCP bind and connect refused"
    if abi >= 6:
        status.abstract_unix_sockets = "landlock scope: none outside the sandbox"
        status.signals = "landlock scope: no process outside the sandbox"


def seccomp_program(machine: str) -> list[tuple[int, int, int, int]]:
    """Return the BPF program of the seccomp filter for ``machine`` (classic BPF instructions)."""
    arch, clone, clone3 = _ARCH[machine]
    denied = sorted({nr for group in _SYSCALLS[machine].values() for nr in group})
    eperm, enosys, allow = 0x00050000 | 1, 0x00050000 | 38, 0x7FFF0000  # SECCOMP_RET_ERRNO | errno
    ld, jeq, jge, jset, ret = 0x20, 0x15, 0x35, 0x45, 0x06  # LD|W|ABS, JMP|JEQ|K, JGE|K, JSET|K, RET|K
    # Assembled with labels: each jump names its target; offsets are resolved at the end.
    code: list[tuple[int, str | int, str | int, int] | str] = [
        (ld, 0, 0, 4),  # seccomp_data.arch
        (jeq, 0, "eperm", arch),  # another architecture's syscall: refused
        (ld, 0, 0, 0),  # seccomp_data.nr
        (jge, "eperm", 0, _X32_BIT),
        *[(jeq, "eperm", 0, nr) for nr in denied],
        (jeq, "enosys", 0, clone3),
        (jeq, "clone", 0, clone),
        *[(jeq, f"arg{nr}", 0, nr) for nr in _BY_ARGUMENT[machine]],
        (ret, 0, 0, allow),
        "clone",
        (ld, 0, 0, 16),  # the low 32 bits of clone's flags (seccomp_data.args[0])
        (jset, "eperm", "allow", _CLONE_NAMESPACES),
    ]
    for nr, (arg, values) in _BY_ARGUMENT[machine].items():
        code += [f"arg{nr}", (ld, 0, 0, 16 + 8 * arg)]
        code += [(jeq, "eperm", 0, value) for value in values]
        code.append((ret, 0, 0, allow))
    code += ["allow", (ret, 0, 0, allow), "eperm", (ret, 0, 0, eperm), "enosys", (ret, 0, 0, enosys)]
    labels: dict[str, int] = {}
    program: list[tuple[int, str | int, str | int, int]] = []
    for item in code:
        if isinstance(item, str):
            labels[item] = len(program)
        else:
            program.append(item)
    out = []
    for k, (op, jt, jf, value) in enumerate(program):
        offsets = [labels[j] - k - 1 if isinstance(j, str) else j for j in (jt, jf)]
        if not all(0 <= o < 256 for o in offsets):
            raise ValueError("seccomp program: a jump out of range")
        out.append((op, offsets[0], offsets[1], value))
    return out


def _seccomp(status: SandboxStatus) -> None:
    machine = platform.machine()
    if machine not in _ARCH:
        status.problems.append(f"seccomp: no filter for {machine}")
        return
    program = seccomp_program(machine)
    filters = b"".join(struct.pack("<HBBI", *insn) for insn in program)
    buf = ctypes.create_string_buffer(filters, len(filters))
    prog = struct.pack("<HxxxxxxQ", len(program), ctypes.addressof(buf))
    prog_buf = ctypes.create_string_buffer(prog, len(prog))
    libc = _libc()
    if libc.prctl(_PR_SET_NO_NEW_PRIVS, 1, 0, 0, 0) != 0:
        raise OSError(ctypes.get_errno(), "prctl(PR_SET_NO_NEW_PRIVS) failed")
    if libc.prctl(_PR_SET_SECCOMP, _SECCOMP_MODE_FILTER, prog_buf, 0, 0) != 0:
        raise OSError(ctypes.get_errno(), "prctl(PR_SET_SECCOMP) failed")
    status.seccomp = (
        "refused: making sockets, changing files' modes, owners, times, xattrs and inode flags, file "
        "leases, the kernel keyrings, new namespaces, inotify and fanotify, bpf, perf events, "
        "userfaultfd, foreign-architecture calls"
    )
    if status.network == "not restricted":
        status.network = "seccomp: no socket can be made"
    else:
        status.network += "; seccomp: no socket of any kind can be made"
    if status.abstract_unix_sockets == "not restricted":
        status.abstract_unix_sockets = "seccomp: no socket can be made"


_PR_CAPBSET_DROP, _PR_SET_SECUREBITS, _PR_CAP_AMBIENT, _PR_CAP_AMBIENT_CLEAR_ALL = 24, 28, 47, 4
# SECBIT_NOROOT, SECBIT_NO_SETUID_FIXUP, SECBIT_KEEP_CAPS off, SECBIT_NO_CAP_AMBIENT_RAISE, each locked
_SECUREBITS = 0x01 | 0x02 | 0x04 | 0x08 | 0x20 | 0x40 | 0x80
_CAPABILITY_VERSION_3 = 0x20080522


def _drop_capabilities(status: SandboxStatus) -> None:
    libc = _libc()
    try:
        last = int(Path("/proc/sys/kernel/cap_last_cap").read_text())
    except (OSError, ValueError):
        last = 63
    libc.prctl(_PR_CAP_AMBIENT, _PR_CAP_AMBIENT_CLEAR_ALL, 0, 0, 0)
    has_setpcap = libc.prctl(_PR_CAPBSET_DROP, 8, 0, 0, 0) == 0  # CAP_SETPCAP is 8: drop it last
    if has_setpcap:
        for cap in range(last + 1):
            libc.prctl(_PR_CAPBSET_DROP, cap, 0, 0, 0)
    libc.prctl(_PR_SET_SECUREBITS, _SECUREBITS, 0, 0, 0)  # fails without CAP_SETPCAP: nothing to lock
    header = struct.pack("<Ii", _CAPABILITY_VERSION_3, 0)
    data = bytes(24)  # two {effective, permitted, inheritable} sets of 32 bits: all empty
    if libc.capset(ctypes.c_char_p(header), ctypes.c_char_p(data)) != 0:
        raise OSError(ctypes.get_errno(), "capset failed")
    effective = Path("/proc/self/status").read_text().split("CapEff:")[1].split()[0]
    if int(effective, 16) != 0:
        raise OSError(0, f"capabilities remain after capset: {effective}")
    status.capabilities = "all dropped (bounding set too" + ("" if has_setpcap else ": already empty") + ")"


def enter(config: SandboxConfig) -> SandboxStatus:
    """Confine the calling process (and every process it starts) by ``config``; return what applied."""
    status = SandboxStatus()
    if not config.enabled:
        status.problems.append("sandbox disabled")
        return status
    os.makedirs(config.write_dir, exist_ok=True)
    os.environ["TMPDIR"] = config.write_dir
    os.chdir(config.write_dir)
    resource.setrlimit(resource.RLIMIT_CPU, (config.cpu_seconds, config.cpu_seconds))
    resource.setrlimit(resource.RLIMIT_DATA, (config.memory_bytes, config.memory_bytes))
    resource.setrlimit(resource.RLIMIT_CORE, (0, 0))
    mechanism = "RLIMIT_CPU, RLIMIT_DATA, " + ("memory cgroup" if config.cgroup_memory else "RLIMIT_AS")
    if not config.cgroup_memory:
        resource.setrlimit(resource.RLIMIT_AS, (config.memory_bytes, config.memory_bytes))
    status.limits = {
        "cpu_seconds": config.cpu_seconds,
        "memory_bytes": config.memory_bytes,
        "mechanism": mechanism,
    }
    if sys.platform != "linux":
        status.problems.append(f"{sys.platform}: no Landlock or seccomp; rlimits only")
        return status
    threads = int(Path("/proc/self/status").read_text().split("Threads:")[1].split()[0])
    if threads != 1:  # Landlock, the capability drop and this seccomp filter bind the calling thread
        raise OSError(0, f"the process has {threads} threads; the sandbox must be entered by its only one")
    _drop_capabilities(status)
    abi = landlock_abi()
    if abi > 0:
        _landlock(config, abi, status)
    else:
        status.problems.append("the kernel has no Landlock: the filesystem is not restricted")
    _seccomp(status)
    return status


def probe() -> dict[str, Any]:
    """Return what the sandbox would apply on this machine, without entering it (for the report)."""
    abi = landlock_abi() if sys.platform == "linux" else 0
    return {
        "landlock_abi": abi,
        "filesystem": "landlock" if abi > 0 else "not restricted",
        "network": ("landlock tcp + " if abi >= 4 else "")
        + ("seccomp" if platform.machine() in _ARCH else "not restricted"),
        "seccomp": platform.machine() in _ARCH and sys.platform == "linux",
        "abstract_unix_sockets": "landlock scope" if abi >= 6 else "seccomp",
        "signals": "landlock scope" if abi >= 6 else "not restricted",
        "capabilities": "all dropped" if sys.platform == "linux" else "not dropped",
        "namespaces": "mount, pid, network, uts, ipc"
        if sys.platform == "linux" and os.geteuid() == 0
        else "a user namespace where the kernel allows one",
        "limits": {
            "mechanism": "RLIMIT_CPU, RLIMIT_DATA, "
            + ("memory cgroup" if os.access("/sys/fs/cgroup/memory", os.W_OK) else "RLIMIT_AS"),
            "cpu_seconds": SandboxConfig((), "").cpu_seconds,
            "memory_bytes": SandboxConfig((), "").memory_bytes,
        },
    }
