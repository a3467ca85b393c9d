"""``ZoeHardwareEnv``: the Gymnasium env of a real (or emulated) Zoë over the UDP link.

Its observation and action spaces and its observation layout come from
:mod:`zoe_env.interface`, the same code the simulator uses, and the path, its errors and the
reward from :mod:`zoe_env.task`; nothing is rebuilt by hand for the robot.
"""

from __future__ import annotations

import atexit
import contextlib
import math
import signal
import socket
import time
from collections.abc import Callable
from typing import Any
from urllib.parse import urlparse

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

from zoe_env import interface
from zoe_env.geometry import ZOE
from zoe_env.hardware.mcap_log import EpisodeLog
from zoe_env.hardware.protocol import Command, MsgType, PacketFilter, State, encode
from zoe_env.hardware.safety import CommandLimiter
from zoe_env.task import ArcPath, RewardWeights, reward_terms

__all__ = ["ZoeHardwareEnv"]

_ROLLOVER = math.radians(60.0)
_ZERO = (0.0, 0.0, 0.0, 0.0)


def parse_address(address: str) -> tuple[str, int]:
    """Return (host, port) of ``udp://HOST:PORT``; raise ValueError for anything else."""
    url = urlparse(address)
    if url.scheme != "udp" or not url.hostname or not url.port:
        raise ValueError(f"address must be udp://HOST:PORT, got {address!r}")
    return url.hostname, url.port


class ZoeHardwareEnv(gym.Env[NDArray[np.float64], NDArray[np.float32]]):
    """Drive Zoë over the wire protocol with the simulator's observation/action contract.

    ``reset()`` starts an episode (the emulator takes ``seed`` for its terrain; a rover ignores
    it), waits for fresh state and arms. ``step(action)`` limits and sends the wheel command,
    retransmitting each control period, and waits for the next state; no state for
    ``link_timeout`` seconds ends the episode with ``truncated=True`` and ``info["link_lost"]``.
    ``close()``, an exception in ``step`` and SIGINT/SIGTERM send a zero command last.

    | kwarg | default | meaning |
    |---|---|---|
    | `address` | — | `udp://HOST:PORT` of the rover (or `zoe emulate`) |
    | `key` | `None` | shared HMAC-SHA256 key (bytes); None: unauthenticated |
    | `control_hz` | `20.0` | control rate |
    | `speed`, `turn_radius`, `episode_length` | `0.15`, `inf`, `9.0` | the commanded path |
    | `link_timeout` | `0.5` | seconds without state before the link counts as lost |
    | `log_path` | `None` | write the session to this MCAP file (states, commands, link counters) |
    """

    metadata = {"render_modes": []}  # noqa: RUF012

    def __init__(
        self,
        address: str,
        key: bytes | None = None,
        control_hz: float = 20.0,
        speed: float = 0.15,
        turn_radius: float = math.inf,
        episode_length: float = 9.0,
        link_timeout: float = 0.5,
        reward_weights: RewardWeights | None = None,
        send_hook: Callable[[bytes], None] | None = None,
        log_path: str | None = None,
    ) -> None:
        super().__init__()
        self.remote = parse_address(address)
        if not (math.isfinite(control_hz) and control_hz > 0):
            raise ValueError(f"control_hz must be > 0, got {control_hz!r}")
        self.key = key
        self.dt = 1.0 / control_hz
        self.speed = float(speed)
        self.turn_radius = float(turn_radius)
        self.episode_length = float(episode_length)
        self.link_timeout = float(link_timeout)
        self.reward_weights = reward_weights or RewardWeights()
        self.observation_space = interface.observation_space()
        self.action_space = interface.action_space()
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1" if self.remote[0] in ("127.0.0.1", "localhost") else "0.0.0.0", 0))
        self.filter = PacketFilter(key)
        self.limiter = CommandLimiter()
        self.sent_commands: list[tuple[tuple[float, float, float, float], bool]] = []
        self._send_hook = send_hook
        self._seq = 0
        self._counter = 0
        self._armed = False
        self._closed = False
        self._path: ArcPath | None = None
        self._progress = 0.0
        self._last_action = np.zeros(4)
        self._prev_handlers: dict[int, Any] = {}
        self._log = EpisodeLog(log_path) if log_path else None
        self._install_handlers()
        atexit.register(self.close)

    # -- the link ---------------------------------------------------------------

    def _send(self, msg_type: MsgType, body: Any = None) -> None:
        self._seq += 1
        self._counter += 1
        data = encode(
            msg_type, self._seq, time.monotonic(), body, self.key, self._counter if self.key else None
        )
        if msg_type == MsgType.COMMAND:
            self.sent_commands.append((body.wheel_rates, body.arm))
            if self._log is not None:
                self._log.write("/zoe/command", {"wheel_rates": list(body.wheel_rates), "arm": body.arm})
        if self._send_hook is not None:
            self._send_hook(data)
        self.sock.sendto(data, self.remote)

    def _command(self, rates: tuple[float, float, float, float], arm: bool) -> None:
        self._send(MsgType.COMMAND, Command(rates, arm))

    def _wait_state(self, resend: Callable[[], None] | None) -> State | None:
        """Return the next valid state, resending every period; None when the link is lost."""
        deadline = time.monotonic() + self.link_timeout
        next_resend = time.monotonic() + self.dt
        while True:
            now = time.monotonic()
            if now >= deadline:
                return None
            self.sock.settimeout(max(1e-3, min(deadline, next_resend) - now))
            try:
                data, _ = self.sock.recvfrom(2048)
            except TimeoutError:
                if resend is not None and time.monotonic() >= next_resend:
                    resend()
                    next_resend += self.dt
                continue
            msg = self.filter.accept(data, time.monotonic())
            if msg is not None and msg.type == MsgType.STATE and isinstance(msg.body, State):
                if self._log is not None:
                    self._log.state(msg.body)
                return msg.body

    def stop(self) -> None:
        """Send a zero command and a STOP (disarm)."""
        if self._closed:
            return
        self.limiter.reset()
        self._command(_ZERO, False)
        self._send(MsgType.STOP)
        self._armed = False

    # -- exit paths ------------------------------------------------------------

    def _install_handlers(self) -> None:
        for sig in (signal.SIGINT, signal.SIGTERM):
            # outside the main thread this raises: close() and exceptions still stop the rover
            with contextlib.suppress(ValueError):
                self._prev_handlers[sig] = signal.signal(sig, self._on_signal)

    def _on_signal(self, signum: int, frame: Any) -> None:
        self.close()
        previous = self._prev_handlers.get(signum)
        if callable(previous):
            previous(signum, frame)
        elif signum == signal.SIGINT:
            raise KeyboardInterrupt
        else:
            raise SystemExit(128 + signum)

    # -- gymnasium API ---------------------------------------------------------

    def _observe(self, st: State) -> tuple[NDArray[np.float64], Any]:
        assert self._path is not None
        errors = self._path.errors(st.x, st.y, st.yaw)
        rover = interface.RoverState(
            st.roll,
            st.pitch,
            st.yaw,
            st.body_rates,
            st.steer_front,
            st.steer_rear,
            st.axle_roll,
            st.wheel_rates,
            st.dh_robot,
        )
        task = interface.TaskSignals(
            self.speed, self._path.curvature, errors.heading_error, errors.cross_track
        )
        return interface.observation(rover, task), errors

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        """Start an episode: reset (emulator), wait for fresh state, arm; return (obs, info)."""
        super().reset(seed=seed)
        if self._closed:
            raise RuntimeError("the env is closed")
        self.limiter.reset()
        self._send(MsgType.RESET, int(seed or 0))
        st = self._wait_state(lambda: self._send(MsgType.RESET, int(seed or 0)))
        if st is None:
            raise ConnectionError(f"no state from the rover at {self.remote} within {self.link_timeout} s")
        self._path = ArcPath(st.x, st.y, self.turn_radius)
        obs, errors = self._observe(st)
        self._progress = errors.progress
        self._armed = True
        self._last_action = np.zeros(4)
        return obs, {
            "progress": errors.progress,
            "heading_error": errors.heading_error,
            "link": dict(self.filter.counts),
        }

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        """Send the limited command, wait for the next state and return the Gymnasium 5-tuple."""
        if not self._armed:
            raise RuntimeError("call reset() before step()")
        try:
            rates, clipped = interface.action_to_wheel_rates(action)
            limited = self.limiter(rates.tolist(), self.dt)
            self._command(limited, True)
            st = self._wait_state(lambda: self._command(limited, True))
        except BaseException:
            self.stop()
            raise
        if st is None:
            self.stop()
            terms = reward_terms(self.reward_weights, 0.0, 0.0, 0.0, 0.0, False)
            return (
                np.zeros(interface.OBS_SIZE),
                0.0,
                False,
                True,
                {**terms, "link_lost": True, "link": dict(self.filter.counts)},
            )
        obs, errors = self._observe(st)
        delta = errors.progress - self._progress
        self._progress = errors.progress
        fell = abs(st.roll) > _ROLLOVER or abs(st.pitch) > _ROLLOVER
        scaled = np.asarray(limited) / ZOE.wheel_rate_limit
        change = float(np.sum((scaled - self._last_action) ** 2))
        self._last_action = scaled
        terms = reward_terms(
            self.reward_weights, delta, errors.heading_error, errors.cross_track, change, fell
        )
        truncated = errors.progress >= self.episode_length
        if self._log is not None:
            self._log.write(
                "/zoe/step",
                {
                    "progress": errors.progress,
                    "heading_error": errors.heading_error,
                    "cross_track_error": errors.cross_track,
                    "link": dict(self.filter.counts),
                },
            )
        if fell or truncated:
            self.stop()
        info = {
            **terms,
            "progress": errors.progress,
            "heading_error": errors.heading_error,
            "cross_track_error": errors.cross_track,
            "action_clipped": clipped,
            "watchdog_tripped": st.watchdog_tripped,
            "link": dict(self.filter.counts),
        }
        return obs, float(sum(terms.values())), fell, truncated, info

    def close(self) -> None:
        """Stop the rover (a zero command last) and close the socket; safe to call twice."""
        if self._closed:
            return
        try:
            self.stop()
        finally:
            self._closed = True
            self.sock.close()
            if self._log is not None:
                self._log.close()
            for sig, handler in self._prev_handlers.items():
                with contextlib.suppress(ValueError, TypeError):
                    signal.signal(sig, handler)
            self._prev_handlers = {}
