"""``ZoeHardwareEnv``: the Gymnasium env of a real (or emulated) Zoë over the UDP link.

It is :class:`zoe_env.env.RoverEnv`, the simulator's own loop and task, over
:class:`LinkBackend`: the observation, the reward, the endings and the metrics come from the same
code as the simulator's; only the backend differs. The rover sends its own readings and estimates
(:data:`zoe_env.interface.STATE_FIELDS`); the task scores the rover's estimate, the only pose a
rover has.
"""

from __future__ import annotations

import atexit
import contextlib
import ipaddress
import logging
import signal
import socket
import time
from collections.abc import Callable
from typing import Any
from urllib.parse import urlparse

from zoe_env.config import CommandConfig, EpisodeConfig, config_group
from zoe_env.env import RoverEnv
from zoe_env.hardware.protocol import SESSION_IDLE, Command, LinkEnd, MsgType, Pacing, State
from zoe_env.hardware.safety import CommandLimiter
from zoe_env.interface import DEFAULT_TRACK
from zoe_env.task import BackendFault, DrivingTask, Reading

log = logging.getLogger(__name__)

__all__ = ["LinkBackend", "LinkLost", "ZoeHardwareEnv", "parse_address"]

_ZERO = (0.0, 0.0, 0.0, 0.0)
# Seconds the host waits for a session and for an episode's first state. Assumed: covers a rover
# freed by another host's silence (SESSION_IDLE) plus a few retransmissions at 500 ms round trips.
CONNECT_TIMEOUT = 5.0
# The most datagrams one realtime step reads to find the newest state (a flood cannot hold it).
MAX_DRAIN = 256


class LinkLost(BackendFault):
    """No valid state from the rover within the link timeout."""

    failure = "link_lost"


def parse_address(address: str) -> tuple[str, int]:
    """Return (host, port) of ``udp://HOST:PORT``; raise ValueError for anything else."""
    url = urlparse(address)
    if url.scheme != "udp" or not url.hostname or not url.port:
        raise ValueError(f"address must be udp://HOST:PORT, got {address!r}")
    return url.hostname, url.port


class LinkBackend:
    """The rover over the wire protocol: commands out (limited), readings in, a zero command last.

    The first :meth:`reset` opens the link session (the handshake of ``docs/protocol.md``),
    waiting up to ``connect_timeout`` seconds, through a rover that answers BUSY while another
    host drives it. ``step`` limits and sends the wheel command and waits for a state, as the
    rover's WELCOME says it runs: from a lockstep rover the state that answers this command
    (retransmitted, same counter, until it comes), from a realtime rover the newest state. No
    state for ``link_timeout`` seconds raises :class:`LinkLost`.
    """

    def __init__(
        self,
        address: str,
        key: bytes | None,
        dt: float,
        link_timeout: float = 0.5,
        send_hook: Callable[[bytes], None] | None = None,
        view: Any = None,
        connect_timeout: float = CONNECT_TIMEOUT,
    ) -> None:
        self.remote = parse_address(address)
        self._target: Any = None  # the resolved (family, sockaddr) of the rover, at connect()
        self.key = key
        self.dt = float(dt)
        self.link_timeout = float(link_timeout)
        self.connect_timeout = float(connect_timeout)
        self.sock: socket.socket | None = None  # opened at connect(), of the rover's address family
        self.gate = LinkEnd("host", key)
        self.limiter = CommandLimiter()
        self.sent_commands: list[tuple[tuple[float, float, float, float], bool]] = []
        self.last_state: State | None = None
        self.last: Reading | None = None  # the last reading, as the rover sent it
        self.rtt: float | None = None  # smoothed round trip (s), from answers not retransmitted
        self._send_hook = send_hook
        self._armed = False
        self._closed = False
        self._trips_seen = 0
        self._tripped = False
        self._lost = False  # the last episode lost the link: the next reset opens a new session
        self.busy = False  # the rover answered BUSY to this host's last HELLO
        self.view = view  # a zoe_env.foxglove_view.RoverView, or None

    # -- the link ---------------------------------------------------------------

    def _open_socket(self) -> socket.socket:
        """Resolve the rover's address (again: a name may move) and open a socket of its family."""
        try:
            infos = socket.getaddrinfo(self.remote[0], self.remote[1], type=socket.SOCK_DGRAM)
        except OSError as err:
            raise ConnectionError(f"cannot resolve the rover's address {self.remote[0]!r}: {err}") from None
        infos.sort(key=lambda info: info[0] != socket.AF_INET)  # IPv4 first, as the emulator binds
        family, _, _, _, sockaddr = infos[0]
        if self.sock is not None:
            self.sock.close()
        sock = socket.socket(family, socket.SOCK_DGRAM)
        loopback = ipaddress.ip_address(str(sockaddr[0]).split("%")[0]).is_loopback
        sock.bind(("::1" if family == socket.AF_INET6 else "127.0.0.1", 0) if loopback else ("", 0))
        self.sock, self._target = sock, sockaddr
        return sock

    def _emit(self, data: bytes) -> None:
        if self._send_hook is not None:
            self._send_hook(data)
        assert self.sock is not None
        try:
            self.sock.sendto(data, self._target)
        except OSError as err:  # the network went away (ENETUNREACH, EHOSTUNREACH, ...)
            raise LinkLost(f"cannot send to the rover at {self.remote}: {err}") from None

    def _send(self, msg_type: MsgType, body: Any = None) -> int:
        """Send one datagram; return its counter (0 for a HELLO)."""
        data = (
            self.gate.hello(time.monotonic())
            if msg_type == MsgType.HELLO
            else self.gate.seal(msg_type, time.monotonic(), body)
        )
        if msg_type == MsgType.COMMAND:
            self.sent_commands.append((body.wheel_rates, body.arm))
            if self.view is not None:
                self.view.command(body.wheel_rates, body.arm)
        self._emit(data)
        return 0 if msg_type == MsgType.HELLO else self.gate.sent

    def _resend(self) -> None:
        """Send the last datagram again, same counter: the rover acts on it at most once."""
        self._emit(self.gate.reseal(time.monotonic()))

    def _command(self, rates: tuple[float, float, float, float], arm: bool) -> int:
        return self._send(MsgType.COMMAND, Command(rates, arm))

    def _retry_interval(self) -> float:
        """Seconds before a datagram without an answer is sent again: 1.2 measured round trips,
        at least a period, at most half ``link_timeout`` (so a step retries before it gives up)."""
        if self.rtt is None:
            return self.dt
        return max(self.dt, min(1.2 * self.rtt, 0.5 * self.link_timeout))

    def _wait(
        self,
        resend: Callable[[], object] | None,
        want: MsgType = MsgType.STATE,
        after: int = 0,
        timeout: float | None = None,
    ) -> Any:
        """Return the body of the next accepted message of type ``want``, resending while it is due.

        A STATE counts only when it answers host datagram ``after`` or a later one (its ``ack``):
        a state sent before the rover acted on it is stale. A WELCOME wait notes BUSY answers in
        :attr:`busy` and goes on. Returns None when ``timeout`` (default ``link_timeout``) passes.
        """
        start = last_sent = time.monotonic()
        deadline = start + (self.link_timeout if timeout is None else timeout)
        next_resend = start + self._retry_interval()
        resent = False
        assert self.sock is not None
        while True:
            now = time.monotonic()
            if now >= deadline:
                return None
            if resend is not None and now >= next_resend:
                log.debug("no %s from the rover at %s yet: sending again", want.name, self.remote)
                resend()
                resent, last_sent = True, now
                next_resend = now + self._retry_interval()
            self.sock.settimeout(max(1e-3, min(deadline, next_resend) - now))
            try:
                data, _ = self.sock.recvfrom(2048)
            except TimeoutError:
                continue
            msg = self.gate.accept(data, time.monotonic())
            if msg is not None and msg.type == MsgType.BUSY:  # to our HELLO, or to our first datagram
                if not self.busy:
                    log.info("the rover at %s is busy with another host: waiting", self.remote)
                self.busy = True
                continue
            if msg is None or msg.type != want:
                continue
            if isinstance(msg.body, State) and msg.body.ack < after:
                continue
            if want == MsgType.WELCOME or after > 0:  # an answer to this very datagram
                # Karn's rule: only an answer to a datagram sent once times the link; a first
                # estimate may come from the last copy sent (short: it only retransmits sooner)
                if not resent:
                    sample = time.monotonic() - start
                    self.rtt = sample if self.rtt is None else 0.875 * self.rtt + 0.125 * sample
                elif self.rtt is None:
                    self.rtt = time.monotonic() - last_sent
            if want == MsgType.WELCOME:
                return msg.body
            assert isinstance(msg.body, State)
            return self._take(msg.body)

    def _take(self, state: State) -> State:
        if self.view is not None:
            self.view.state(state.rover, state.armed, state.watchdog_tripped)
        if state.watchdog_tripped or state.watchdog_trips > self._trips_seen:
            self._tripped = True
        self._trips_seen = state.watchdog_trips
        self.last_state = state
        self.last = Reading(state.rover, None)
        return state

    def _newest_state(self) -> State | None:
        """Return the newest state already received (a realtime rover streams them), or None.

        Reads at most :data:`MAX_DRAIN` datagrams, so a flood cannot hold the step.
        """
        newest = None
        assert self.sock is not None
        self.sock.setblocking(False)
        try:
            for _ in range(MAX_DRAIN):
                try:
                    data, _ = self.sock.recvfrom(2048)
                except (BlockingIOError, InterruptedError):
                    break
                msg = self.gate.accept(data, time.monotonic())
                if msg is not None and msg.type == MsgType.STATE:
                    assert isinstance(msg.body, State)
                    newest = msg.body
        finally:
            self.sock.setblocking(True)
        return None if newest is None else self._take(newest)

    def _wait_state(self, resend: Callable[[], object] | None, after: int) -> State | None:
        """Return the next state for datagram ``after``: its answer from a lockstep rover, the newest
        from a realtime one; None when the link is lost."""
        realtime = self.gate.pacing == Pacing.REALTIME
        state: State | None = self._newest_state() if realtime else None
        if state is None:
            state = self._wait(resend, MsgType.STATE, 0 if realtime else after)
        return state

    def connect(self) -> None:
        """Open the link session: HELLO (the same nonce each time) until the rover's WELCOME."""
        self._open_socket()
        self.gate.restart()
        self.busy, self._lost = False, False
        self._send(MsgType.HELLO)
        welcome = self._wait(lambda: self._send(MsgType.HELLO), MsgType.WELCOME, timeout=self.connect_timeout)
        if welcome is None:
            if self.busy:
                raise ConnectionError(
                    f"the rover at {self.remote} is busy: another host's session holds it (it frees "
                    f"after that host's STOP or {SESSION_IDLE:g} s of its silence)"
                )
            raise ConnectionError(
                f"no session with the rover at {self.remote} within {self.connect_timeout} s: is it "
                "running, and does it hold the same key (zoe_env.hardware.load_key)?"
            )
        log.info(
            "link session open with the rover at %s (%s pacing)", self.remote, self.gate.pacing.name.lower()
        )

    # -- the backend -------------------------------------------------------------

    def reset(self, seed: int, streams: Any, reference: bool = False) -> Reading:
        """Start an episode: reset (an emulator takes ``seed``; a rover ignores it), wait, arm."""
        if self._closed:
            raise RuntimeError("the env is closed")
        if reference:
            raise ValueError("a rover cannot remove its terrain: reference runs exist in simulation only")
        self.limiter.reset()
        seed = int(seed) % 2**63
        st = None
        for fresh in (False, True):
            # a new session when there is none, when the last one lost the link (the rover may
            # have restarted or served another host since), or when the old one gets no answer
            if fresh or self.gate.session is None or self._lost:
                if self.gate.session is not None:
                    log.info("opening a new link session with the rover at %s", self.remote)
                self.connect()
                fresh = True
            self.busy = False
            sent = self._send(MsgType.RESET, seed)
            # the rover builds its episode (an emulator its terrain): up to connect_timeout
            st = self._wait(self._resend, MsgType.STATE, sent, timeout=self.connect_timeout)
            if st is not None or fresh:
                break
        if st is None:
            if self.busy:
                raise ConnectionError(
                    f"the rover at {self.remote} is busy: another host's session took it first"
                )
            raise ConnectionError(f"no state from the rover at {self.remote} within {self.connect_timeout} s")
        self._trips_seen, self._tripped = st.watchdog_trips, False
        self._armed = True
        return Reading(st.rover, None)

    def step(self, wheel_rates: Any) -> Reading:
        """Send the limited command, wait for the next state; raise :class:`LinkLost` without one."""
        if not self._armed:
            raise RuntimeError("call reset() before step()")
        try:
            limited = self.limiter([float(r) for r in wheel_rates], self.dt)
            self._tripped = False
            sent = self._command(limited, True)
            st = self._wait_state(self._resend, sent)
        except BaseException:
            self.stop()
            raise
        if st is None:
            log.warning(
                "link lost: no state from the rover at %s within %g s", self.remote, self.link_timeout
            )
            self.stop()
            self._lost = True
            raise LinkLost(f"no state from the rover at {self.remote} within {self.link_timeout} s")
        return Reading(st.rover, None)

    def hold(self) -> State | None:
        """Send one control tick without a fresh command (HOLD) and return the next state, or None.

        A lockstep rover advances one control period per tick, so a run of holds is a host stall
        as the rover sees it: past the watchdog's timeout it stops its wheels.
        """
        if not self._armed:
            raise RuntimeError("call reset() before hold()")
        sent = self._send(MsgType.HOLD)
        return self._wait_state(self._resend, sent)

    def step_info(self) -> dict[str, Any]:
        """Return the link's counters and what the rover's watchdog did for ``info``.

        ``watchdog_tripped``: the watchdog was tripped, or tripped again, since the last step;
        ``watchdog_trips``: its trips this episode, as the rover counts them.
        """
        return {
            "link": dict(self.gate.counts),
            "watchdog_tripped": self._tripped,
            "watchdog_trips": self._trips_seen,
        }

    def end_episode(self) -> None:
        """Stop the rover when an episode ends."""
        self.stop()

    def truth_info(self) -> dict[str, Any]:
        """A rover has no truth to give."""
        return {}

    def stop(self) -> None:
        """Send a zero command and a STOP (disarm); the STOP three times, as loss may take one."""
        if self._closed or self.gate.session is None:
            return
        self.limiter.reset()
        self._armed = False
        try:
            self._command(_ZERO, False)
            self._send(MsgType.STOP)
            for _ in range(2):
                self._resend()
        except LinkLost:
            self._lost = True  # nothing reaches the rover; its watchdog stops the wheels

    def close(self) -> None:
        """Stop the rover (a zero command last) and close the socket; safe to call twice."""
        if self._closed:
            return
        try:
            self.stop()
        finally:
            self._closed = True
            if self.sock is not None:
                self.sock.close()
            if self.view is not None:
                self.view.close()


class ZoeHardwareEnv(RoverEnv):
    """Drive Zoë over the wire protocol with the simulator's observation/action contract and task.

    ``reset()`` starts an episode (the emulator takes ``seed`` for its terrain; a rover ignores
    it), waits for fresh state and arms. ``step(action)`` limits and sends the wheel command and
    waits for the next state; no state for ``link_timeout`` seconds ends the episode with
    ``truncated=True`` and ``info["failure"] == "link_lost"``. ``close()``, an exception in
    ``step`` and SIGINT/SIGTERM send a zero command last.

    | kwarg | default | meaning |
    |---|---|---|
    | `address` | — | `udp://HOST:PORT` of the rover (or `zoe emulate`) |
    | `key` | `None` | shared HMAC-SHA256 key (bytes); None: unauthenticated |
    | `command` | `CommandConfig(speed=0.15)` | the commanded path (a dict of its fields works too) |
    | `episode` | `EpisodeConfig(length=9.0)` | length, limits, control rate, stuck rule, reward |
    | `track` | `"path_following"` | the observation track |
    | `link_timeout` | `0.5` | seconds without state before the link counts as lost |
    | `connect_timeout` | `5.0` | seconds for the session and for each episode's first state |
    | `log_path` | `None` | write the session to this MCAP file (``zoe_env.foxglove_view``) |
    | `live_port` | `None` | serve the session as a live Foxglove view on loopback (0: a free port) |

    ``gate`` (:class:`zoe_env.hardware.protocol.LinkEnd`) counts every datagram received;
    ``view`` is the Foxglove log or view, when one was asked for.
    """

    metadata = {"render_modes": []}  # noqa: RUF012

    def __init__(
        self,
        address: str,
        key: bytes | None = None,
        command: Any = None,
        episode: Any = None,
        track: str = DEFAULT_TRACK,
        link_timeout: float = 0.5,
        send_hook: Callable[[bytes], None] | None = None,
        log_path: str | None = None,
        live_port: int | None = None,
        connect_timeout: float = CONNECT_TIMEOUT,
    ) -> None:
        # the paper's ramp run by default: 0.15 m/s over 9 m
        command_cfg = config_group(CommandConfig, command, "command", {"speed": 0.15})
        episode_cfg = config_group(EpisodeConfig, episode, "episode", {"length": 9.0})
        dt = 1.0 / episode_cfg.control_rate
        view = None
        if log_path is not None or live_port is not None:
            from zoe_env.foxglove_view import RoverView

            view = RoverView(log_path, live_port, track=track, name="zoe_env hardware")
        backend = LinkBackend(address, key, dt, link_timeout, send_hook, view, connect_timeout)
        super().__init__(backend, DrivingTask(episode_cfg, dt), command_cfg, track)
        self.link = backend
        self.gate = backend.gate
        self.view = view
        self._prev_handlers: dict[int, Any] = {}
        self._closed = False
        self._install_handlers()
        atexit.register(self.close)

    @property
    def sent_commands(self) -> list[tuple[tuple[float, float, float, float], bool]]:
        """Return every command sent, with its arm flag, in order."""
        return self.link.sent_commands

    def hold(self) -> State | None:
        """Send one control tick without a fresh command: a host stall, as the rover sees it in lockstep."""
        return self.link.hold()

    def step(self, action: Any) -> tuple[Any, Any, bool, bool, dict[str, Any]]:
        """Send the limited command, wait for the next state and return the Gymnasium 5-tuple.

        Any exception (a bad action included) stops the rover before it propagates.
        """
        try:
            obs, reward, terminated, truncated, info = super().step(action)
        except BaseException:
            self.link.stop()
            raise
        info.update(self.link.step_info())
        if self.view is not None:
            self.view.observation(obs)
            self.view.step(info, float(reward))
            self.view.link(info["link"], info["watchdog_tripped"])
        return obs, reward, terminated, truncated, info

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        """Start an episode (see the class); the rover's path goes to the view, when there is one."""
        obs, info = super().reset(seed=seed, options=options)
        if self.view is not None:
            self.view.path_scene(float(self.turn_radius), float(self.task.episode.length))
            self.view.observation(obs)
        return obs, info

    def stop(self) -> None:
        """Send a zero command and a STOP (disarm)."""
        self.link.stop()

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

    def close(self) -> None:
        """Stop the rover (a zero command last) and close the socket; safe to call twice."""
        if self._closed:
            return
        self._closed = True
        try:
            self.link.close()
        finally:
            for sig, handler in self._prev_handlers.items():
                with contextlib.suppress(ValueError, TypeError):
                    signal.signal(sig, handler)
            self._prev_handlers = {}
