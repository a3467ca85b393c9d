"""Safety on both ends of the link: wheel-rate and acceleration limits, and the rover's watchdog.

Driven by an injected clock (a time in seconds passed in), so tests need no sleeps; the limits are
the rover's (zoe_env.geometry: one number, one place).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

from zoe_env.geometry import RIM_ACCEL_LIMIT, ZOE

__all__ = ["DEFAULT_WATCHDOG_TIMEOUT", "RATE_SLACK", "WHEEL_ACCEL_LIMIT", "CommandLimiter", "Watchdog"]

# 250 ms, like ros2_controllers' diff_drive_controller cmd_vel_timeout default halved for a
# 20 Hz loop: five missed commands stop the rover.
DEFAULT_WATCHDOG_TIMEOUT = 0.25
# The rover's rim acceleration limit (zoe_env.geometry.RIM_ACCEL_LIMIT, m/s², the controllers'
# default too) as a limit on each wheel's rate
WHEEL_ACCEL_LIMIT = RIM_ACCEL_LIMIT / ZOE.wheel_radius  # rad/s²
# A change within this much (rad/s) of the acceleration bound passes unchanged: actions travel as
# float32, whose rounding of a rate up to 4 rad/s is below 2.4e-7 rad/s, and a controller that
# keeps to the bound must reach the rover exactly as it computed it.
RATE_SLACK = 1e-6


@dataclass
class CommandLimiter:
    """Clip wheel rates to ±``rate_limit`` (rad/s) and their change to ``accel_limit`` (rad/s²).

    A change over the bound by no more than :data:`RATE_SLACK` passes unchanged.

    NaN or inf never passes: such a wheel is commanded toward zero and counted in ``rejected``.
    """

    rate_limit: float = ZOE.wheel_rate_limit
    accel_limit: float = WHEEL_ACCEL_LIMIT
    last: list[float] = field(default_factory=lambda: [0.0] * 4)
    rejected: int = 0

    def reset(self) -> None:
        """Forget the last command: the next one starts from rest."""
        self.last = [0.0] * 4

    def __call__(self, rates: Sequence[float], dt: float) -> tuple[float, float, float, float]:
        """Return the limited wheel rates for a command ``dt`` seconds after the last one."""
        if len(rates) != 4:
            raise ValueError(f"wheel rates must have 4 values (FL, FR, RL, RR), got {len(rates)}")
        step = self.accel_limit * max(dt, 0.0)
        out = []
        for i, r in enumerate(rates):
            r = float(r)
            if not math.isfinite(r):
                self.rejected += 1
                r = 0.0
            r = max(-self.rate_limit, min(self.rate_limit, r))
            prev = self.last[i]
            if r > prev + step + RATE_SLACK:
                r = prev + step
            elif r < prev - step - RATE_SLACK:
                r = prev - step
            out.append(r)
        self.last = out
        return out[0], out[1], out[2], out[3]


class Watchdog:
    """Stop the wheels when no valid command arrives for ``timeout`` seconds.

    After it trips, the rover stays stopped until a command newer than the trip arrives; the
    last command before the trip is never resumed.
    """

    def __init__(self, timeout: float = DEFAULT_WATCHDOG_TIMEOUT) -> None:
        if not timeout > 0:
            raise ValueError(f"timeout must be > 0 s, got {timeout!r}")
        self.timeout = timeout
        self._last_feed: float | None = None
        self.tripped = True  # stopped until the first command
        self.trips = 0

    def feed(self, now: float) -> None:
        """Note a valid command received at ``now``."""
        self._last_feed = now
        self.tripped = False

    def check(self, now: float) -> bool:
        """Return True when the wheels may move at ``now``; trips once the timeout has passed."""
        if self.tripped:
            return False
        if self._last_feed is None or now - self._last_feed > self.timeout:
            self.tripped = True
            self.trips += 1
            return False
        return True
