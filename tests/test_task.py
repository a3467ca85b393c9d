"""The one driving task: its endings, metrics and reward, shared by the simulator and the hardware link."""

from __future__ import annotations

import math
import socket
import threading
import time

import numpy as np
import pytest

from zoe_env import interface, terrain
from zoe_env.config import CommandConfig, EpisodeConfig
from zoe_env.env import RoverEnv, ZoeEnv
from zoe_env.hardware.env import ZoeHardwareEnv
from zoe_env.hardware.protocol import LinkEnd, MsgType, State
from zoe_env.task import DrivingTask, Reading, rolled_over

DT = 0.05


def _state(x=0.0, y=0.0, yaw=0.0, roll=0.0, pitch=0.0) -> interface.RoverState:
    return interface.RoverState(roll, pitch, yaw, 0.0, 0.0, 0.0, (0.0, 0.0), 0.0, (0.0,) * 4, 0.0, x, y)


def _task(**episode) -> DrivingTask:
    task = DrivingTask(EpisodeConfig(**{"length": 2.0, **episode}), DT)
    task.reset(0.5, math.inf, _state(), None)
    return task


def test_the_one_rollover_rule_is_the_up_axis_beyond_sixty_degrees():
    assert not rolled_over(math.radians(59.9), 0.0) and rolled_over(math.radians(60.1), 0.0)
    assert not rolled_over(0.0, math.radians(59.9)) and rolled_over(0.0, math.radians(60.1))
    # roll and pitch together tilt the up axis further than either: cos 45° cos 45° = 0.5
    assert rolled_over(math.radians(46.0), math.radians(46.0))


def test_the_endings_in_order_and_their_names():
    task = _task()
    out = task.step(_state(x=0.5, roll=math.radians(70.0)), None, [0.0] * 4, False)
    assert out.terminated and out.info["failure"] == "rollover" and out.info["reward_fall"] < 0
    assert out.info["metrics"]["failure"] == "rollover" and not out.info["metrics"]["completed"]
    task = _task()
    out = task.step(_state(x=2.1), None, [0.0] * 4, False)
    assert out.truncated and not out.terminated and out.info["failure"] is None
    assert out.info["metrics"]["completed"] and out.info["metrics"]["progress"] == pytest.approx(2.1)


def test_no_tenth_of_a_metre_in_fifteen_seconds_is_stuck():
    task = _task(length=20.0)
    x, k = 0.0, 0
    while True:  # creeping 0.09 m, then nothing
        k += 1
        x = min(x + 0.01, 0.09)
        out = task.step(_state(x=x), None, [0.0] * 4, False)
        if out.truncated or out.terminated:
            break
    assert out.info["failure"] == "stuck" and k == round(15.0 / DT)
    task = _task(length=20.0)
    for k in range(1, 2000):  # 0.1 m every 10 s keeps it going until the time limit
        out = task.step(_state(x=0.1 * (k // 200)), None, [0.0] * 4, False)
        if out.truncated or out.terminated:
            break
    assert out.info["failure"] == "timeout" and out.info["time"] == pytest.approx(task.max_time)


def test_the_metrics_of_an_episode():
    task = _task(length=1.0)
    actions = [[0.1, 0.1, 0.1, 0.1], [0.3, 0.1, 0.1, 0.1], [0.3, 0.1, 0.1, 0.1]]
    ys, yaws = [0.02, -0.04, 0.0], [0.01, -0.02, 0.005]
    for k, (a, y, yaw) in enumerate(zip(actions, ys, yaws, strict=True)):
        out = task.step(_state(x=0.4 * (k + 1), y=y, yaw=yaw), None, a, False)
    m = out.info["metrics"]
    assert m["completed"] and m["steps"] == 3 and m["time"] == pytest.approx(0.15)
    assert m["final_heading_error"] == pytest.approx(0.005) and m["final_cross_track_error"] == pytest.approx(
        0.0
    )
    assert m["rms_cross_track_error"] == pytest.approx(math.sqrt((0.02**2 + 0.04**2) / 3))
    assert m["max_abs_heading_error"] == pytest.approx(0.02)
    # the squared step-to-step change of the scaled action, per step and wheel: 0.04 + 0.04 + 0
    assert m["action_smoothness"] == pytest.approx((4 * 0.01 + 0.04) / 12)
    assert m["energy"] is None  # no truth, no power: a rover does not report it


def test_a_backend_fault_ends_the_episode_with_its_name():
    task = _task()
    info = task.abort("link_lost", "no state for 0.5 s")
    assert info["failure"] == "link_lost" and info["link_lost"] == "no state for 0.5 s"
    with pytest.raises(ValueError, match="failure must be one of"):
        task.abort("bored", "")


class _Script:
    """A backend that replays recorded rover readings (no truth), one per step."""

    def __init__(self, states):
        self.states, self.dt, self.k = states, DT, 0

    def reset(self, seed, streams, reference=False):
        self.k = 0
        return Reading(self.states[0], None)

    def step(self, wheel_rates):
        self.k += 1
        return Reading(self.states[self.k], None)

    def end_episode(self):
        pass

    def truth_info(self):
        return {}


def _fake_rover(states):
    """A UDP rover on loopback: it opens the host's session, answers RESET and each COMMAND with the
    next recorded state."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(0.2)
    stop = threading.Event()

    def serve():
        k, gate = 0, LinkEnd("rover")
        while not stop.is_set():
            try:
                data, peer = sock.recvfrom(2048)
            except TimeoutError:
                continue
            except OSError:
                return
            msg = gate.accept(data, 0.0)
            if msg is None or msg.type == MsgType.STOP:
                continue
            if msg.type == MsgType.HELLO:
                sock.sendto(gate.welcome(msg, time.monotonic()), peer)
                continue
            k = 0 if msg.type == MsgType.RESET else min(k + 1, len(states) - 1)
            state = State(states[k], True, False, msg.counter)  # the answer to this datagram
            try:
                sock.sendto(gate.seal(MsgType.STATE, time.monotonic(), state), peer)
            except OSError:  # closed by the test meanwhile
                return

    threading.Thread(target=serve, daemon=True).start()
    return sock, stop


def test_one_sequence_of_rover_states_ends_the_same_in_the_simulator_and_on_the_link():
    """The simulated rover rolls over on a 40 deg side slope; its readings, replayed through the
    shared loop and through ZoeHardwareEnv over UDP, give identical reward terms, endings and info,
    and end on the same rollover as the simulator, which scores its truth."""
    slope = terrain.CrossSlopeConfig(angle_deg=40.0, width=6.0, min_height=-2.9, max_height=2.9)
    sim = ZoeEnv(terrain=slope, sensing="ideal", command={"speed": 0.15}, episode={"length": 9.0})
    sim.reset(seed=0)
    states = [sim.backend.last.state]
    action = np.full(4, 0.6, dtype=np.float32)
    sim_out = []
    while True:
        out = sim.step(action)
        states.append(sim.backend.last.state)
        sim_out.append(out)
        if out[2] or out[3]:
            break
    assert sim_out[-1][4]["failure"] == "rollover" and len(sim_out) > 50

    command, episode = CommandConfig(speed=0.15), EpisodeConfig(length=9.0)
    scripted = RoverEnv(_Script(states), DrivingTask(episode, DT), command, "path_following")
    sock, stop = _fake_rover(states)
    hardware = ZoeHardwareEnv(
        f"udp://127.0.0.1:{sock.getsockname()[1]}", command=command, episode=episode, link_timeout=2.0
    )
    try:
        a, _ = scripted.reset(seed=0)
        b, _ = hardware.reset(seed=0)
        assert a.tobytes() == b.tobytes()
        for k, expected in enumerate(sim_out):
            a, ra, ta, ua, ia = scripted.step(action)
            b, rb, tb, ub, ib = hardware.step(action)
            assert a.tobytes() == b.tobytes() and (ra, ta, ua) == (rb, tb, ub)
            assert ia == {key: ib[key] for key in ia}  # the hardware adds only its link counters
            assert set(ib) - set(ia) == {"link", "watchdog_tripped", "watchdog_trips"}
            # the simulator scored its truth; under ideal sensing the estimate is that truth
            assert (expected[2], expected[3], expected[4]["failure"]) == (ta, ua, ia["failure"]), k
            assert ra == pytest.approx(expected[1], abs=1e-9)
        assert ib["failure"] == "rollover" and ib["metrics"]["steps"] == len(sim_out)
    finally:
        hardware.close()
        stop.set()
        sock.close()
