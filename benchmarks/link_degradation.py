"""What the link costs, for ``docs/deploying.md``: a slow, lossy network, and faults and stalls in lockstep.

Run: ``python benchmarks/link_degradation.py [--json PATH]`` (about eight minutes on 2 cores).
Kinematic3D drives the paper's left ramp (``ZoeRamp-v1``, the rover's own sensing) through the UDP
link on loopback.

*Network* rows: a realtime emulator (the rover's own 50 ms clock, as a real rover runs) behind a
:class:`zoe_env.hardware.proxy.LinkProxy` that adds a round trip and drops datagrams each way.
Each row first opens ``SESSIONS`` sessions one after the other (a session counts as opened when
its first state came back), then drives one full crossing; it reports the steps the host
completed, the rover's watchdog trips, the ending, and the true final heading error's change
from the lockstep run without faults (the first row of the lockstep table): the cost of the
network. Rows run five at a time in their own processes (each uses a few percent of a core).

*Lockstep* rows: delay acts in simulated time (a command takes effect that much later), loss
drops datagrams both ways, and a stall is a run of HOLD ticks the host sends instead of
commands, from the 100th control step: past the watchdog's 250 ms the rover stops, and the next
command starts it again from rest. Under the rover's sensing the first row is already about
-1.7 deg: the steer encoders' calibration offsets turn an open-loop law (docs/sensing.md); the
paper's field method subtracts that with a reference run.
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing
import threading
import time
from typing import Any

import numpy as np

from zoe_env.controllers import Kinematic3D
from zoe_env.hardware import ZoeHardwareEnv
from zoe_env.hardware.emulator import Faults, RoverEmulator
from zoe_env.hardware.proxy import LinkProxy

ROWS = (  # (delay ms, loss, stall ticks)
    (0, 0.0, 0),
    (50, 0.0, 0),
    (0, 0.1, 0),
    (50, 0.1, 0),
    (100, 0.2, 0),
    (0, 0.0, 3),  # 150 ms: under the watchdog's timeout
    (0, 0.0, 10),  # 500 ms: past it
    (0, 0.0, 40),  # 2 s
    (50, 0.1, 10),
)
STALL_AT = 100  # control step at which the host stalls (5 s in: on the approach to the ramp)
NETWORK = [(rtt, loss) for rtt in (0, 60, 120, 250, 500) for loss in (0.0, 0.1, 0.3)]
SESSIONS = 5  # sessions opened one after another per network row


def _cross(env: ZoeHardwareEnv, stall: int = 0) -> tuple[int, int, float, dict[str, Any]]:
    """Drive one crossing with Kinematic3D (``stall`` HOLD ticks at :data:`STALL_AT`); return the
    steps, the holds, the seconds they took after the reset, and the last step's info."""
    policy = Kinematic3D.for_env(env)
    obs, _ = env.reset(seed=0)
    steps, holds, first, start = 0, 0, True, time.monotonic()
    while True:
        if steps == STALL_AT:
            for _ in range(stall):
                env.hold()
                holds += 1
        action, _ = policy.predict(obs, episode_start=np.array([first]))
        first = False
        obs, _, terminated, truncated, info = env.step(action)
        steps += 1
        if terminated or truncated:
            return steps, holds, time.monotonic() - start, info


def drive(delay_ms: float, loss: float, stall: int) -> dict[str, Any]:
    """Return the figures of one ramp crossing."""
    emu = RoverEmulator(env_id="ZoeRamp-v1", faults=Faults(delay_ms=delay_ms, loss=loss, seed=1))
    threading.Thread(target=emu.serve, kwargs={"duration": 900}, daemon=True).start()
    env = ZoeHardwareEnv(f"udp://127.0.0.1:{emu.address[1]}", link_timeout=2.0)
    steps, holds, _, info = _cross(env, stall)
    env.close()
    emu.shutdown()
    return {
        "delay_ms": delay_ms,
        "loss": loss,
        "stall_ticks": stall,
        "final_heading_error_deg": math.degrees(info["heading_error"]),
        "final_true_heading_error_deg": _true_heading_deg(emu),
        "failure": info["failure"],
        "steps": steps,
        "holds": holds,
        "watchdog_trips": emu.watchdog.trips,
        "refused_by_host": info["link"]["received"] - info["link"]["accepted"],
    }


def _true_heading_deg(emu: RoverEmulator) -> float:
    yaw = emu.backend.last.truth.yaw - emu.episode_start.truth.yaw
    return math.degrees(math.atan2(math.sin(yaw), math.cos(yaw)))


def network(rtt_ms: float, loss: float) -> dict[str, Any]:
    """Return the figures of one network row: sessions opened, then one crossing in realtime."""
    emu = RoverEmulator(env_id="ZoeRamp-v1", lockstep=False)
    threading.Thread(target=emu.serve, kwargs={"duration": 900}, daemon=True).start()
    proxy = LinkProxy(emu.address, rtt_ms=rtt_ms, loss=loss, seed=int(rtt_ms * 10 + loss * 100))
    address = f"udp://127.0.0.1:{proxy.address[1]}"
    opened, open_s = 0, []
    for k in range(SESSIONS):
        env = ZoeHardwareEnv(address)
        start = time.monotonic()
        try:
            env.reset(seed=k)
            opened += 1
            open_s.append(time.monotonic() - start)
        except ConnectionError:
            pass
        env.close()
    env = ZoeHardwareEnv(address)
    steps, _, wall, info = _cross(env)
    true_deg = _true_heading_deg(emu)  # where the crossing ended, before the rover stops
    env.close()
    emu.shutdown()
    proxy.close()
    return {
        "rtt_ms": rtt_ms,
        "loss": loss,
        "sessions_opened": opened,
        "sessions_tried": SESSIONS,
        "mean_open_s": float(np.mean(open_s)) if open_s else None,
        "steps": steps,
        "host_rate_hz": steps / wall,
        "watchdog_trips": info["watchdog_trips"],
        "failure": info["failure"],
        "final_heading_error_deg": math.degrees(info["heading_error"]),
        "final_true_heading_error_deg": true_deg,
    }


def _network_row(args: tuple[float, float]) -> dict[str, Any]:
    return network(*args)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", help="also write the rows to this JSON file")
    args = parser.parse_args(argv)
    print(
        f"{'delay ms':>8} {'loss':>5} {'stall':>8} {'heading err (rover) deg':>24} "
        f"{'(true) deg':>10} {'cost deg':>8} {'steps':>6} {'trips':>5} {'ending':>9}"
    )
    rows: list[dict[str, Any]] = []
    for delay, loss, stall in ROWS:
        r = drive(delay, loss, stall)
        base = rows[0] if rows else r
        r["cost_deg"] = r["final_true_heading_error_deg"] - base["final_true_heading_error_deg"]
        rows.append(r)
        stall_text = f"{stall * 50} ms" if stall else "-"
        print(
            f"{delay:8.0f} {loss:5.0%} {stall_text:>8} {r['final_heading_error_deg']:+24.3f} "
            f"{r['final_true_heading_error_deg']:+10.3f} {r['cost_deg']:+8.3f} {r['steps']:6d} "
            f"{r['watchdog_trips']:5d} {r['failure'] or 'completed':>9}",
            flush=True,
        )
    base = rows[0]["final_true_heading_error_deg"]
    print(
        f"\n{'rtt ms':>6} {'loss':>5} {'opened':>7} {'open s':>6} {'steps':>6} {'host Hz':>7} "
        f"{'trips':>5} {'(true) deg':>10} {'cost deg':>8} {'ending':>9}"
    )
    with multiprocessing.get_context("spawn").Pool(5) as pool:
        net = pool.map(_network_row, NETWORK)
    for r in net:
        r["cost_deg"] = r["final_true_heading_error_deg"] - base
        opened = f"{r['sessions_opened']}/{r['sessions_tried']}"
        open_s = f"{r['mean_open_s']:.2f}" if r["mean_open_s"] is not None else "-"
        print(
            f"{r['rtt_ms']:6.0f} {r['loss']:5.0%} {opened:>7} {open_s:>6} {r['steps']:6d} "
            f"{r['host_rate_hz']:7.1f} {r['watchdog_trips']:5d} {r['final_true_heading_error_deg']:+10.3f} "
            f"{r['cost_deg']:+8.3f} {r['failure'] or 'completed':>9}",
            flush=True,
        )
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump({"lockstep": rows, "network": net}, fh, indent=1)


if __name__ == "__main__":
    main()
