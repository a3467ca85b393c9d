"""The ``zoe`` command line: ``zoe --help`` lists the subcommands.

A thin dispatcher: each subcommand's module owns its arguments (``add_*_arguments``) and its
``*_main``; ``zoe train`` and ``zoe bench`` pass their arguments through to their scripts.
"""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Callable, Sequence
from importlib import import_module

from zoe_env import __version__

# name: (help, module, prefix): the module's add_<prefix>_arguments and <prefix>_main (no prefix:
# add_arguments and main)
COMMANDS: dict[str, tuple[str, str, str]] = {
    "demo": (
        "print the 2-D and 3-D commands for the paper's ramp pose",
        "zoe_env.drive",
        "demo",
    ),
    "run": (
        "drive one episode and print its heading-error summary",
        "zoe_env.drive",
        "run",
    ),
    "reproduce": (
        "reproduce the paper's experiments (ramp, rough, arcs, field)",
        "zoe_env.reproduce",
        "",
    ),
    "leaderboard": (
        "score the entries on the default suite's two tracks",
        "zoe_env.leaderboard.command",
        "leaderboard",
    ),
    "evaluate": (
        "score one submission on one stratum over any seeds",
        "zoe_env.leaderboard.command",
        "evaluate",
    ),
    "emulate": (
        "a rover emulator: the MuJoCo sim behind the UDP protocol",
        "zoe_env.hardware.command",
        "emulate",
    ),
    "replay": (
        "summarise an MCAP log (zoe run --log, ZoeHardwareEnv(log_path=...))",
        "zoe_env.hardware.command",
        "replay",
    ),
    "keygen": (
        "write a new random link key (hex text) to FILE",
        "zoe_env.hardware.command",
        "keygen",
    ),
}
PASSTHROUGH = {
    "train": "train a residual agent (agents/train_residual.py; zoe train --help)",
    "bench": "the speed benchmarks (benchmarks/runner.py; zoe bench --help)",
}


def _bench(argv: list[str]) -> int:
    """Run the speed benchmarks: the installed package's copy, or the source checkout's."""
    try:
        from zoe_env.benchmarks.runner import main as bench_main
    except ImportError:  # a source checkout: the repository's benchmarks/ package
        from pathlib import Path

        root = Path(__file__).resolve().parents[1]
        if not (root / "benchmarks" / "runner.py").is_file():
            raise SystemExit("zoe bench: the benchmarks are not installed; reinstall zoe-env") from None
        sys.path.insert(0, str(root))
        from benchmarks.runner import main as bench_main
    return int(bench_main(argv))


def _train(argv: list[str]) -> int:
    """Run the residual agents' training script (``agents/train_residual.py``, shipped in the package)."""
    import runpy

    from zoe_env.residual import agents_dir

    module = runpy.run_path(str(agents_dir() / "train_residual.py"))
    module["main"](argv)
    return 0


_VERBOSITY = {"-q": -1, "--quiet": -1, "-qq": -2, "-v": 1, "--verbose": 1, "-vv": 2}


def _verbosity() -> argparse.ArgumentParser:
    """Return the parent parser of ``-q``/``-v``, read before or after the subcommand."""
    p = argparse.ArgumentParser(add_help=False)
    # SUPPRESS: a subcommand's parser does not reset what was given before its name
    p.add_argument(
        "-q", "--quiet", action="count", default=argparse.SUPPRESS,
        help="say less: no progress bar or notes, only warnings and results (-qq: errors only)",
    )  # fmt: skip
    p.add_argument(
        "-v", "--verbose", action="count", default=argparse.SUPPRESS,
        help="say more: the library's debug messages, each with the module that logged it",
    )  # fmt: skip
    return p


def configure_logging(verbosity: int) -> None:
    """Send the ``zoe_env`` logger's records to stderr at the level ``verbosity`` names.

    0 is INFO (notes and the progress bar), -1 WARNING, -2 or less ERROR, 1 or more DEBUG. The
    library itself only logs (and adds a ``NullHandler``); the command line decides what shows.
    """
    logger = logging.getLogger("zoe_env")
    for handler in [h for h in logger.handlers if getattr(h, "zoe_cli", False)]:
        logger.removeHandler(handler)  # one handler however often main() runs in a process
    handler = logging.StreamHandler(sys.stderr)
    handler.zoe_cli = True  # type: ignore[attr-defined]
    fmt = "%(levelname)s %(name)s: %(message)s" if verbosity > 0 else "zoe: %(message)s"
    handler.setFormatter(logging.Formatter(fmt))
    logger.addHandler(handler)
    levels = {-2: logging.ERROR, -1: logging.WARNING, 0: logging.INFO}
    logger.setLevel(logging.DEBUG if verbosity > 0 else levels[max(-2, verbosity)])


def build_parser() -> argparse.ArgumentParser:
    """Return the argument parser of the ``zoe`` command."""
    common = _verbosity()
    parser = argparse.ArgumentParser(
        prog="zoe", description="zoe_env: the Zoë passive-steering benchmark", parents=[common]
    )
    parser.add_argument("--version", action="version", version=f"zoe-env {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (text, module_name, prefix) in COMMANDS.items():
        module = import_module(module_name)
        p = sub.add_parser(name, help=text, parents=[common])
        getattr(module, f"add_{prefix}_arguments" if prefix else "add_arguments")(p)
        p.set_defaults(func=getattr(module, f"{prefix}_main" if prefix else "main"))
    for name, text in PASSTHROUGH.items():
        sub.add_parser(name, help=text, add_help=False).set_defaults(func=None)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``zoe`` command line and return its exit status."""
    import os

    os.environ.setdefault("MUJOCO_GL", "egl")  # offscreen rendering on headless machines
    argv = list(sys.argv[1:] if argv is None else argv)
    passthrough: dict[str, Callable[[list[str]], int]] = {"train": _train, "bench": _bench}
    lead = 0  # -q/-v before a pass-through command's name: read here, the rest is its script's
    while lead < len(argv) and argv[lead] in _VERBOSITY:
        lead += 1
    if lead < len(argv) and argv[lead] in passthrough:
        configure_logging(sum(_VERBOSITY[a] for a in argv[:lead]))
        return passthrough[argv[lead]](argv[lead + 1 :])
    parser = build_parser()
    args = parser.parse_args(argv)
    configure_logging(getattr(args, "verbose", 0) - getattr(args, "quiet", 0))
    if args.command is None:
        parser.print_help()
        return 0
    return int(args.func(args))


if __name__ == "__main__":
    sys.exit(main())
