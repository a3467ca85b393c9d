"""The heading-error cost of link delay and loss (TESTPLAN 17), for the README.

Run: ``python benchmarks/link_degradation.py`` (about a minute). Kinematic3D drives the
paper's left ramp through the UDP link on loopback against the lockstep emulator; delay acts in
simulated time (a command takes effect that much later), loss drops datagrams both ways.
"""

from __future__ import annotations

import math
import threading

import numpy as np

from zoe_env.controllers import Kinematic3D
from zoe_env.hardware.emulator import Faults, RoverEmulator
from zoe_env.hardware.env import ZoeHardwareEnv


def drive(delay_ms: float, loss: float) -> tuple[float, int, int]:
    """Return (final heading error deg, control steps, watchdog trips) of one ramp crossing."""
    emu = RoverEmulator(env_id="ZoeRamp-v0", faults=Faults(delay_ms=delay_ms, loss=loss, seed=1))
    threading.Thread(target=emu.serve, kwargs={"duration": 600}, daemon=True).start()
    env = ZoeHardwareEnv(f"udp://127.0.0.1:{emu.address[1]}", link_timeout=2.0)
    policy = Kinematic3D(dt=0.05)
    obs, _ = env.reset(seed=0)
    steps, first = 0, True
    while True:
        action, _ = policy.predict(obs, episode_start=np.array([first]))
        first = False
        obs, _, terminated, truncated, info = env.step(action)
        steps += 1
        if terminated or truncated:
            break
    env.close()
    emu.shutdown()
    return math.degrees(info["heading_error"]), steps, emu.watchdog.trips


def main() -> None:
    print(f"{'delay (ms)':>10} {'loss':>6} {'final heading error (deg)':>26} {'steps':>6} {'trips':>6}")
    for delay, loss in ((0, 0.0), (50, 0.0), (0, 0.1), (50, 0.1), (100, 0.2)):
        final, steps, trips = drive(delay, loss)
        print(f"{delay:10.0f} {loss:6.0%} {final:+26.3f} {steps:6d} {trips:6d}")
    print("(2-D controller without faults: +2.40 deg; pure simulation of the 3-D controller: -0.01 deg)")


if __name__ == "__main__":
    main()
