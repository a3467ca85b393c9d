"""A rover emulator: the simulated rover behind the wire protocol, with the rover's own safety.

It sends what the simulated rover's sensing model gives (the env's ``rover`` profile by default:
its pose estimate, the roll-inferred Δh_robot, the encoders with their offsets), never the
simulator's truth. ``zoe emulate --port PORT`` binds to loopback by default.

In *lockstep* mode the simulation advances one control period per host tick: a COMMAND, or a
HOLD (a tick without a fresh command, which is how a host stalls in lockstep), and answers it with
a STATE. A tick is its counter: a retransmitted tick (the same counter, its answer lost) is
answered again without a second period, so whatever the faults, the rover simulates exactly one
period per host tick. Faults act in simulated time: ``delay_ms`` delays each command's effect,
``loss`` drops datagrams both ways, and the watchdog counts simulated seconds, so a run of HOLD
ticks longer than its timeout trips it. In *realtime* mode the simulation runs at its control rate
against the wall clock and sends a state every period; delay, loss, duplication, reordering and
corruption act there too, on the wall clock.

Every datagram is applied or refused with a counted reason: the link's own in ``gate.counts``
(:class:`zoe_env.hardware.protocol.LinkEnd`), the rover's in :attr:`RoverEmulator.refused`
(``no_episode``: a tick before the first RESET; ``bad_seed``: a negative seed; ``internal``: an
error the emulator did not foresee, which it survives).
"""

from __future__ import annotations

import collections
import logging
import math
import random
import socket
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from zoe_env.config import episode_streams
from zoe_env.hardware.protocol import Command, LinkEnd, Message, MsgType, Pacing, State
from zoe_env.hardware.safety import DEFAULT_WATCHDOG_TIMEOUT, CommandLimiter, Watchdog
from zoe_env.task import BackendFault

log = logging.getLogger(__name__)

__all__ = ["Faults", "RoverEmulator"]


@dataclass(frozen=True)
class Faults:
    """Link faults the emulator injects (probabilities per datagram; the delay in ms)."""

    delay_ms: float = 0.0
    loss: float = 0.0
    duplicate: float = 0.0
    reorder: float = 0.0
    corrupt: float = 0.0
    seed: int = 0


class RoverEmulator:
    """The rover end of the link, simulated: sessions, watchdog, limits, readings out, commands in."""

    def __init__(
        self,
        env_kwargs: dict[str, Any] | None = None,
        env_id: str = "ZoeRamp-v1",
        host: str = "127.0.0.1",
        port: int = 0,
        key: bytes | None = None,
        lockstep: bool = True,
        faults: Faults | None = None,
        watchdog_timeout: float | None = None,
        on_step: Any = None,
    ) -> None:
        import gymnasium as gym

        import zoe_env  # noqa: F401  (registers the ids)

        # the host decides when an episode ends; the emulated rover is the env's backend alone
        env: Any = gym.make(env_id, **(env_kwargs or {})).unwrapped
        self.env = env
        self.backend = env.backend
        self.dt = float(env.dt)
        self.key = key
        self.lockstep = lockstep
        self.faults = faults or Faults()
        self._rng = random.Random(self.faults.seed)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((host, port))
        self.address = self.sock.getsockname()
        self.gate = LinkEnd("rover", key, pacing=Pacing.LOCKSTEP if lockstep else Pacing.REALTIME)
        self.refused: collections.Counter[str] = collections.Counter()
        self.watchdog = Watchdog(DEFAULT_WATCHDOG_TIMEOUT if watchdog_timeout is None else watchdog_timeout)
        self.limiter = CommandLimiter()
        self.armed = False
        self.sim_time = 0.0
        self.ticks = 0  # control periods simulated
        self._peer: tuple[str, int] | None = None
        self._ack = 0
        self._pending: collections.deque[tuple[float, Command]] = collections.deque()
        self._held: tuple[bytes, tuple[str, int]] | None = None  # a datagram held back to reorder
        self.send_errors = 0  # datagrams the socket would not send (an address it cannot reach)
        self._command = (0.0, 0.0, 0.0, 0.0)
        self.applied: list[tuple[float, float, float, float]] = []  # every wheel command applied
        self._reading: Any = None
        self.episode_start: Any = None  # the reading at the last RESET (the truth included)
        self._seed = 0
        self.episodes = 0
        self._running = False
        self._stop_requested = False
        self._on_step = on_step  # called with the backend after every simulated period (live views)

    # -- the link ----------------------------------------------------------------

    def _send_state(self) -> None:
        if self._peer is None or self._reading is None or self.gate.session is None:
            return
        state = State(self._reading.state, self.armed, self.watchdog.tripped, self._ack, self.watchdog.trips)
        self._transmit(self.gate.seal(MsgType.STATE, time.monotonic(), state))

    def _transmit(self, data: bytes, to: tuple[str, int] | None = None) -> None:
        """Send ``data`` to ``to`` (default: the live session's host) through the injected faults."""
        f = self.faults
        if self._rng.random() < f.loss:
            return
        if self._rng.random() < f.corrupt:
            i = self._rng.randrange(len(data))
            data = data[:i] + bytes([data[i] ^ 0xFF]) + data[i + 1 :]
        copies = 2 if self._rng.random() < f.duplicate else 1
        peer = to if to is not None else self._peer
        assert peer is not None
        if self._held is None and self._rng.random() < f.reorder:
            self._held = (data, peer)  # sent after the next one
            return
        for _ in range(copies):
            self._sendto(data, peer)
        if self._held is not None:
            self._sendto(*self._held)
            self._held = None

    def _sendto(self, data: bytes, peer: tuple[str, int]) -> None:
        """Send one datagram; an address the socket refuses (port 0, unreachable) is counted, not fatal."""
        if peer[1] == 0:
            self.send_errors += 1
            return
        try:
            self.sock.sendto(data, peer)
        except OSError:
            if self.sock.fileno() == -1:
                raise  # closed: serve() ends
            self.send_errors += 1

    # -- the rover -----------------------------------------------------------------

    def _apply(self, cmd: Command, arrived: float) -> None:
        if cmd.arm and not self.armed:
            self.armed = True
            self.limiter.reset()
        if not cmd.arm:
            self.armed = False
        self.watchdog.feed(arrived)
        self._pending.append((arrived + self.faults.delay_ms / 1000.0, cmd))

    def _advance(self) -> None:
        """Apply the command due now (watchdog and limits first) and step the simulation one period."""
        while self._pending and self._pending[0][0] <= self.sim_time + 1e-9:
            self._command = self._pending.popleft()[1].wheel_rates
        moving = self.armed and self.watchdog.check(self.sim_time)
        target = self._command if moving else (0.0, 0.0, 0.0, 0.0)
        rates = self.limiter(target, self.dt)
        if not moving:
            rates = (0.0, 0.0, 0.0, 0.0)  # the watchdog stops the wheels at once
            self.limiter.reset()
        self.applied.append(rates)
        try:
            self._reading = self.backend.step(np.asarray(rates, dtype=np.float64))
        except BackendFault:  # the simulated rover broke down: a fresh one, disarmed
            self._reset(self._seed)
            self.armed = False
        self.ticks += 1
        if self.lockstep:
            self.sim_time += self.dt
        if self._on_step is not None:
            self._on_step(self)

    def _reset(self, seed: int) -> None:
        self._seed = seed
        self._reading = self.backend.reset(seed, episode_streams(seed))
        self.episode_start = self._reading
        self.episodes += 1
        self.armed = False
        self.limiter.reset()
        self._pending.clear()
        self._command = (0.0, 0.0, 0.0, 0.0)
        self.watchdog = Watchdog(self.watchdog.timeout)

    def handle(self, data: bytes, addr: tuple[str, int], now: float) -> Message | None:
        """Process one datagram received at ``now`` (simulated time in lockstep, the wall clock otherwise).

        Returns the message when it was applied, None when it was lost or refused (counted).
        """
        if self._rng.random() < self.faults.loss:
            return None  # lost on the way in
        # staleness and idle sessions are judged on the wall clock (the sender stamps wall-clock times)
        msg = self.gate.accept(data, time.monotonic(), addr)
        if self.gate.reply is not None:  # a WELCOME or BUSY, to the HELLO's sender
            self._transmit(self.gate.reply, addr)
        if msg is None:
            if self.gate.last_refusal is not None:
                log.debug("refused a datagram from %s: %s", addr, self.gate.last_refusal)
            if self.gate.last_refusal == "duplicate" and self.lockstep:
                self._send_state()  # a tick sent again: its answer was lost; no second period
            return None
        if msg.type == MsgType.HELLO:
            return msg
        if addr != self._peer:
            log.info("a link session from %s is driving", addr)
        self._peer = addr  # an authenticated datagram of the live session: its host is here
        try:
            return self._apply_message(msg, now)
        except Exception:  # the rover outlives any datagram; the reason is counted
            self.refused["internal"] += 1
            log.exception("a %s datagram raised; refused, the rover goes on", msg.type.name)
            return None

    def _apply_message(self, msg: Message, now: float) -> Message | None:
        if msg.type == MsgType.RESET:
            assert isinstance(msg.body, int)
            if msg.body < 0:
                self.refused["bad_seed"] += 1
                return None
            self._ack = msg.counter
            self._reset(msg.body)
            self._send_state()
        elif msg.type == MsgType.STOP:
            self._ack = msg.counter
            self.armed = False
            self._pending.clear()
            self._command = (0.0, 0.0, 0.0, 0.0)
            if self.lockstep:
                self._send_state()
        elif msg.type in (MsgType.COMMAND, MsgType.HOLD):
            if self._reading is None:
                self.refused["no_episode"] += 1  # nothing to drive before the first RESET
                return None
            self._ack = msg.counter  # the states from now on answer this datagram
            if msg.type == MsgType.COMMAND:
                assert isinstance(msg.body, Command)
                self._apply(msg.body, now)
            if self.lockstep:  # a host tick: one control period, a fresh command or not
                self._advance()
                self._send_state()
        return msg

    def serve(self, duration: float = math.inf) -> None:
        """Serve until ``duration`` seconds of wall time have passed (Ctrl-C stops it too)."""
        start = time.monotonic()
        next_tick = start
        self.sock.settimeout(0.2 if self.lockstep else 0.002)
        self._running = not self._stop_requested
        try:
            while self._running and time.monotonic() - start < duration:
                try:
                    data, addr = self.sock.recvfrom(2048)
                    now = self.sim_time if self.lockstep else time.monotonic()
                    self.handle(data, addr, now)
                except TimeoutError:
                    pass
                except OSError:
                    if self.sock.fileno() == -1 or not self._running:
                        break  # the socket was closed: the rover went silent
                    self.send_errors += 1  # an error the kernel reported on this socket
                if (
                    self._running
                    and not self.lockstep
                    and time.monotonic() >= next_tick
                    and self._reading is not None
                ):
                    self.sim_time = time.monotonic()
                    self._advance()
                    try:
                        self._send_state()
                    except OSError:  # closed meanwhile by shutdown()
                        break
                    next_tick += self.dt
                    if next_tick <= time.monotonic():  # behind (idle before a RESET, or slow): skip
                        next_tick = time.monotonic() + self.dt
        except KeyboardInterrupt:
            pass
        finally:
            self.close()

    def stop_serving(self) -> None:
        """Make :meth:`serve` return within one socket timeout, or at once if it has not started
        (safe in a signal handler)."""
        self._stop_requested = True
        self._running = False

    def shutdown(self) -> None:
        """Stop serving (from another thread) and close the socket."""
        self._running = False
        self.close()

    def close(self) -> None:
        """Close the socket."""
        self.sock.close()
