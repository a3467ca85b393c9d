"""``zoe emulate``, ``zoe replay`` and ``zoe keygen``: the rover emulator, session logs, link keys."""

from __future__ import annotations

import argparse
import signal
from typing import TYPE_CHECKING, Any

from zoe_env.config import parse_kwargs
from zoe_env.drive import foxglove_argument, set_argument

if TYPE_CHECKING:
    from zoe_env.hardware.emulator import RoverEmulator

__all__ = [
    "add_emulate_arguments",
    "add_keygen_arguments",
    "add_replay_arguments",
    "emulate_main",
    "keygen_main",
    "replay_main",
]


def add_emulate_arguments(emu: argparse.ArgumentParser) -> None:
    """Add ``zoe emulate``'s options to ``emu``."""
    emu.add_argument("--port", type=int, default=47800, help="UDP port (default 47800)")
    emu.add_argument("--host", default="127.0.0.1", help="bind address (default loopback only)")
    emu.add_argument("--env", default="ZoeRamp-v1", help="env id of the emulated scenario")
    emu.add_argument(
        "--stratum",
        metavar="NAME[/CASE]",
        help="a stratum of the default suite (heading-v1): its first case's env id and kwargs, or CASE's",
    )
    set_argument(emu, "env kwarg (GROUP.FIELD=VALUE), repeatable")
    emu.add_argument("--realtime", action="store_true", help="run at the control rate (default: lockstep)")
    emu.add_argument(
        "--key-file", help="the shared key: hex or base64 text, >= 16 bytes (zoe keygen; enables HMAC)"
    )
    emu.add_argument("--duration", type=float, default=float("inf"), help="seconds to serve")
    emu.add_argument(
        "--watchdog", type=float, default=None, metavar="S", help="watchdog timeout, s (default 0.25)"
    )
    emu.add_argument("--log", metavar="MCAP", help="log the emulated rover (its truth too) to MCAP")
    foxglove_argument(emu, "the emulated rover")
    for name, text in (
        ("--delay-ms", "delay of each command, ms"),
        ("--loss", "datagram loss probability"),
        ("--duplicate", "duplication probability"),
        ("--reorder", "reordering probability"),
        ("--corrupt", "corruption probability"),
    ):
        emu.add_argument(name, type=float, default=0.0, help=text)


def add_replay_arguments(rp: argparse.ArgumentParser) -> None:
    """Add ``zoe replay``'s options to ``rp``."""
    rp.add_argument("file")
    rp.add_argument("--plot", metavar="PNG", help="write heading error against time")


def add_keygen_arguments(kg: argparse.ArgumentParser) -> None:
    """Add ``zoe keygen``'s options to ``kg``."""
    kg.add_argument("file")
    kg.add_argument("--bytes", type=int, default=32, help="key length in bytes (default 32, at least 16)")


def _emulated_scenario(args: argparse.Namespace) -> tuple[str, dict[str, Any]]:
    """Return the env id and kwargs of ``zoe emulate``'s --env/--stratum and --kw."""
    try:
        kwargs = parse_kwargs(args.kw)
    except ValueError as err:
        raise SystemExit(f"zoe emulate: {err}") from None
    if not args.stratum:
        return args.env, kwargs
    from zoe_env.leaderboard.suite import load_suite

    suite = load_suite()
    name, _, case_name = args.stratum.partition("/")
    if name not in suite.strata:
        raise SystemExit(f"zoe emulate: no stratum {name!r}; choose from {', '.join(suite.strata)}")
    cases = {c.name: c for c in suite.strata[name].cases}
    if case_name and case_name not in cases:
        raise SystemExit(f"zoe emulate: stratum {name} has no case {case_name!r}; it has {', '.join(cases)}")
    case = cases[case_name] if case_name else suite.strata[name].cases[0]
    return case.env_id, {**case.kwargs, **kwargs}


def emulate_main(args: argparse.Namespace) -> int:
    """Serve the emulated rover until --duration passes or Ctrl-C."""
    from zoe_env.hardware.emulator import Faults, RoverEmulator
    from zoe_env.hardware.protocol import load_key

    try:
        key = load_key(args.key_file) if args.key_file else None
    except (OSError, ValueError) as err:
        raise SystemExit(f"zoe emulate: {err}") from None
    faults = Faults(args.delay_ms, args.loss, args.duplicate, args.reorder, args.corrupt)
    env_id, kwargs = _emulated_scenario(args)
    emulator: list[RoverEmulator] = []
    stopped_by: list[str] = []

    def on_signal(signum: int, frame: Any) -> None:  # SIGTERM (timeout, systemd, docker stop) or SIGINT
        # no exception from here: one raised inside the log's constructor would lose the file
        stopped_by.append(signal.Signals(signum).name)
        if emulator:
            emulator[0].stop_serving()  # serve() returns within its socket timeout, or at once

    # the handlers come before the log opens and go after it closes: no signal leaves half a file
    previous = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGTERM, signal.SIGINT)}
    view = None
    try:
        hook = None
        if args.log or args.foxglove is not None:
            from zoe_env.foxglove_view import RoverView, emulator_publisher

            # a lockstep log is stamped with the emulator's simulated time
            clock = None if args.realtime else (lambda: round(emulator[0].sim_time * 1e9) if emulator else 0)
            try:
                view = RoverView(args.log, args.foxglove, name="zoe_env emulator", clock=clock, truth=True)
            except (ImportError, OSError) as err:
                raise SystemExit(f"zoe emulate: {err}") from None
            hook = emulator_publisher(view)
        try:
            emu = RoverEmulator(
                kwargs,
                env_id,
                args.host,
                args.port,
                key,
                not args.realtime,
                faults,
                watchdog_timeout=args.watchdog,
                on_step=hook,
            )
        except (ValueError, TypeError) as err:
            raise SystemExit(f"zoe emulate: {err}") from None
        except OSError as err:  # the UDP port: in use, or not ours to bind
            raise SystemExit(
                f"zoe emulate: cannot bind udp://{args.host}:{args.port} ({err.strerror}): is another "
                "emulator on that port? Choose another with --port"
            ) from None
        emulator.append(emu)
        if stopped_by:
            emu.stop_serving()  # stopped while starting
        mode = "realtime" if args.realtime else "lockstep"
        auth = "HMAC-SHA256" if key is not None else "unauthenticated"
        where = f"udp://{emu.address[0]}:{emu.address[1]}"
        print(f"zoe emulate: {env_id} on {where} ({mode}, {auth})", flush=True)
        if view is not None and view.port is not None:
            print(f"zoe emulate: live Foxglove view on ws://127.0.0.1:{view.port}", flush=True)
        emu.serve(args.duration)
    finally:
        if view is not None:
            view.close()  # a complete MCAP file, however serving ended
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    if stopped_by:
        print(f"zoe emulate: stopped by {stopped_by[0]}")
    print(
        f"link counters: {dict(emu.gate.counts)}; rover refusals: {dict(emu.refused)}; "
        f"watchdog trips: {emu.watchdog.trips}"
    )
    return 0


def replay_main(args: argparse.Namespace) -> int:
    """Print the summary of an MCAP log (and plot its heading error)."""
    from zoe_env._extras import require
    from zoe_env.foxglove_view import OldLogError, summarise

    require("viz", "reading an MCAP log", "mcap", "mcap_protobuf")
    if args.plot:
        require("viz", "--plot", "matplotlib")
    try:
        print(summarise(args.file, args.plot))
    except (OldLogError, OSError) as err:
        raise SystemExit(f"zoe replay: {err}") from None
    return 0


def keygen_main(args: argparse.Namespace) -> int:
    """Write a new random key file for both ends of a link."""
    from pathlib import Path

    from zoe_env.hardware.protocol import MIN_KEY_BYTES, generate_key

    if args.bytes < MIN_KEY_BYTES:
        raise SystemExit(f"zoe keygen: --bytes must be at least {MIN_KEY_BYTES}, got {args.bytes}")
    if Path(args.file).exists():
        raise SystemExit(f"zoe keygen: {args.file} exists; a key file is never overwritten")
    generate_key(args.file, args.bytes)
    print(f"zoe keygen: wrote a {args.bytes}-byte key to {args.file}; give both ends this file")
    return 0
