"""The env over the hardware link: the emulator end to end, exit paths, stalls, logs, the live view.

The protocol and the safety limits alone are ``test_protocol.py``."""

from __future__ import annotations

import contextlib
import itertools
import logging
import math
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from zoe_env import interface
from zoe_env.controllers import Kinematic3D
from zoe_env.env import ZoeEnv
from zoe_env.hardware import ZoeHardwareEnv, load_key
from zoe_env.hardware.emulator import Faults, RoverEmulator
from zoe_env.hardware.env import LinkLost, parse_address
from zoe_env.hardware.protocol import HEADER, SESSION_IDLE, Command, LinkEnd, MsgType, State
from zoe_env.hardware.proxy import LinkProxy

KEY = bytes.fromhex("7a6f652d746573742d6b65792d303132333435363738396162636465660a0b0c")
GO = Command((1.0, 1.0, 1.0, 1.0), True)  # a command that arms and drives
STATE_BODY = State(interface.RoverState.from_values([0.0] * interface.STATE_SIZE), True, False)

# -- the env over the link --------------------------------------------------------------


def _serve(emu: RoverEmulator, duration: float = 300.0) -> threading.Thread:
    thread = threading.Thread(target=emu.serve, kwargs={"duration": duration}, daemon=True)
    thread.start()
    return thread


@pytest.fixture
def emulator():
    emu = RoverEmulator(env_id="ZoeRamp-v1", lockstep=True)
    _serve(emu)
    yield emu
    emu.shutdown()


def _address(emu: RoverEmulator) -> str:
    return f"udp://127.0.0.1:{emu.address[1]}"


def test_spaces_and_layout_equal_the_simulators():
    for track in interface.TRACKS:
        hw = ZoeHardwareEnv("udp://127.0.0.1:9", track=track)
        sim = ZoeEnv(terrain="flat", track=track)
        assert hw.observation_space == sim.observation_space and hw.action_space == sim.action_space
        hw.close()
    with pytest.raises(ValueError, match="udp://HOST:PORT"):
        parse_address("tcp://rover:1")


def test_the_hosts_observation_equals_the_simulators_rover_observation_bitwise(emulator):
    """Lockstep, the same seed, Kinematic3D's commands: the host sees what the simulator's env sees."""
    sim = ZoeEnv(preset="ramp")  # rover sensing, as the emulator
    hw = ZoeHardwareEnv(_address(emulator), link_timeout=2.0)
    try:
        for seed in (0, 5):
            a, _ = sim.reset(seed=seed)
            b, _ = hw.reset(seed=seed)
            assert a.tobytes() == b.tobytes()
            pa, pb = Kinematic3D.for_env(sim), Kinematic3D.for_env(hw)
            first, steps = True, 0
            while True:
                act_a, _ = pa.predict(a, episode_start=np.array([first]))
                act_b, _ = pb.predict(b, episode_start=np.array([first]))
                first = False
                assert act_a.tobytes() == act_b.tobytes()
                a, _, ta, ua, _ = sim.step(act_a)
                b, _, tb, ub, ib = hw.step(act_b)
                steps += 1
                assert a.tobytes() == b.tobytes(), (seed, steps)
                if ta or ua or tb or ub:
                    break
            # the simulator ends on its truth, the host on the estimate: a step apart at most
            assert steps > 100 and not (ta or tb)
            assert ib["link"]["accepted"] == ib["link"]["received"]
    finally:
        hw.close()


def test_zero_commands_until_armed_and_zero_last_on_close(emulator):
    env = ZoeHardwareEnv(_address(emulator), link_timeout=2.0)
    env.reset(seed=0)
    assert env.sent_commands == []  # nothing but HELLO and RESET before arming
    with pytest.raises(RuntimeError):
        ZoeHardwareEnv("udp://127.0.0.1:9").step(np.zeros(4))
    for _ in range(5):
        env.step(np.full(4, 0.5, dtype=np.float32))
    env.close()
    env.close()
    assert env.sent_commands[-1] == ((0.0, 0.0, 0.0, 0.0), False)
    assert any(rates != (0.0,) * 4 for rates, _ in env.sent_commands)


def test_zero_last_when_step_raises(emulator):
    env = ZoeHardwareEnv(_address(emulator), link_timeout=2.0)
    env.reset(seed=0)
    env.step(np.full(4, 0.5, dtype=np.float32))
    with pytest.raises(ValueError):
        env.step(np.zeros(3))
    assert env.sent_commands[-1] == ((0.0, 0.0, 0.0, 0.0), False)
    env.close()


def test_zero_last_on_sigterm_and_sigint():
    for sig in (signal.SIGTERM, signal.SIGINT):
        code = (
            "import threading, time, numpy as np\n"
            "from zoe_env.hardware.emulator import RoverEmulator\n"
            "from zoe_env.hardware import ZoeHardwareEnv\n"
            "emu = RoverEmulator(env_id='ZoeFlat-v1')\n"
            "threading.Thread(target=emu.serve, kwargs={'duration': 60}, daemon=True).start()\n"
            "env = ZoeHardwareEnv(f'udp://127.0.0.1:{emu.address[1]}', link_timeout=2.0)\n"
            "import atexit\n"
            "atexit.register(lambda: print('LAST', env.sent_commands[-1], flush=True))\n"
            "env.reset(seed=0)\n"
            "print('READY', flush=True)\n"
            "while True:\n"
            "    env.step(np.full(4, 0.5, dtype=np.float32))\n"
        )
        proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
        assert proc.stdout is not None
        assert proc.stdout.readline().strip() == "READY"
        time.sleep(0.3)
        proc.send_signal(sig)
        out, _ = proc.communicate(timeout=30)
        assert "LAST ((0.0, 0.0, 0.0, 0.0), False)" in out, (sig, out)


def test_link_loss_truncates_with_link_lost(emulator, caplog):
    caplog.set_level(logging.INFO, logger="zoe_env")
    env = ZoeHardwareEnv(_address(emulator), link_timeout=0.3)
    env.reset(seed=0)
    emulator.shutdown()  # the rover goes silent
    _, reward, terminated, truncated, info = env.step(np.zeros(4, dtype=np.float32))
    assert truncated and not terminated and info["failure"] == "link_lost" and math.isfinite(reward)
    env.close()
    # the library says so through logging, under its own logger, for an application to route
    said = [(r.name, r.levelno, r.getMessage()) for r in caplog.records]
    assert ("zoe_env.hardware.env", logging.INFO) in {(n, lv) for n, lv, _ in said}  # the session opened
    lost = [m for n, lv, m in said if n == "zoe_env.hardware.env" and lv == logging.WARNING]
    assert lost and "link lost" in lost[0] and "0.3 s" in lost[0], said


def _drive(address: str, key=None, seed: int = 0, **kwargs) -> tuple[float, dict]:
    env = ZoeHardwareEnv(address, key=key, link_timeout=2.0, **kwargs)
    policy = Kinematic3D.for_env(env)
    obs, _ = env.reset(seed=seed)
    first = True
    while True:
        action, _ = policy.predict(obs, episode_start=np.array([first]))
        first = False
        obs, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            break
    env.close()
    return math.degrees(info["heading_error"]), dict(info, resent=env.link.gate.resent)


def test_two_successive_authenticated_host_sessions_against_one_running_emulator():
    emu = RoverEmulator(env_id="ZoeFlat-v1", key=KEY)
    _serve(emu)
    try:
        sent: list[bytes] = []
        resent = 0
        for _ in range(2):
            _, info = _drive(
                _address(emu), key=KEY, command={"speed": 0.5}, episode={"length": 1.0}, send_hook=sent.append
            )
            assert info["progress"] >= 1.0 and info["failure"] is None
            assert info["link"]["accepted"] == info["link"]["received"]
            resent += info["resent"]
        deadline = time.monotonic() + 10.0  # the emulator's thread reads the last datagrams later
        while emu.gate.counts["received"] < len(sent) and time.monotonic() < deadline:
            time.sleep(0.02)
        assert emu.gate.counts["received"] == len(sent)
        # the only refusals are the host's own copies: every stop (the episode's end, then close)
        # sends its STOP three times and it acts once; a command retransmitted under load (its
        # answer later than the retry interval) is a refused copy too, and the host counts it
        assert resent >= 8
        assert emu.episodes == 2 and emu.gate.rejected() == emu.gate.counts["duplicate"] == resent
    finally:
        emu.shutdown()


def test_a_restarted_emulator_refuses_a_recorded_session_over_udp():
    sent: list[bytes] = []
    emu = RoverEmulator(env_id="ZoeFlat-v1", key=KEY)
    port = emu.address[1]
    _serve(emu)
    env = ZoeHardwareEnv(
        f"udp://127.0.0.1:{port}", key=KEY, link_timeout=2.0, send_hook=sent.append, command={"speed": 0.5}
    )
    env.reset(seed=0)
    for _ in range(20):
        env.step(np.full(4, 0.4, dtype=np.float32))
    env.close()
    emu.shutdown()
    time.sleep(0.3)
    restarted = RoverEmulator(env_id="ZoeFlat-v1", key=KEY, port=port)
    _serve(restarted)
    import socket

    attacker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        replays = [d for d in sent if d[3] != MsgType.HELLO]
        for data in replays:
            attacker.sendto(data, ("127.0.0.1", port))
        deadline = time.monotonic() + 10.0
        while restarted.gate.counts["received"] < len(replays) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert restarted.gate.counts["received"] == len(replays) >= 20
        assert restarted.gate.counts["session"] == len(replays) and restarted.gate.counts["accepted"] == 0
        assert restarted.ticks == 0 and restarted.episodes == 0 and not restarted.armed
    finally:
        attacker.close()
        restarted.shutdown()


def test_a_host_stall_past_the_watchdog_stops_the_wheels_within_one_period_over_udp():
    """Lockstep: every HOLD tick advances one period without a fresh command; served by serve()."""
    emu = RoverEmulator(env_id="ZoeFlat-v1", watchdog_timeout=0.25)
    _serve(emu)
    env = ZoeHardwareEnv(_address(emu), link_timeout=2.0, command={"speed": 0.5})
    try:
        env.reset(seed=0)
        for _ in range(40):  # up to speed
            env.step(np.full(4, 0.5, dtype=np.float32))
        assert not env.link.last_state.watchdog_tripped
        moving = emu.applied[-1]
        assert min(moving) > 1.0
        dt = env.dt
        held = []
        for k in range(1, 12):
            state = env.hold()
            assert state is not None
            held.append((k * dt, emu.applied[-1], state.watchdog_tripped))
        stopped = [t for t, rates, tripped in held if rates == (0.0, 0.0, 0.0, 0.0)]
        assert stopped, held
        first_stop = stopped[0]
        # the last command is held until the timeout, and the wheels stop within one period of it
        assert all(rates == moving for t, rates, _ in held if t < first_stop)
        assert 0.25 - 1e-9 <= first_stop <= 0.25 + dt + 1e-9
        assert all(tripped == (t >= first_stop) for t, _, tripped in held)
        assert emu.watchdog.trips == 1
        # the encoders see the wheels stop: the rover reports near-zero wheel rates soon after
        assert max(abs(w) for w in env.link.last_state.rover.wheel_rates) < 0.5
        # a fresh command moves the rover again; the stalled one is never resumed
        env.step(np.full(4, 0.5, dtype=np.float32))
        assert emu.applied[-1] != (0.0, 0.0, 0.0, 0.0) and not env.link.last_state.watchdog_tripped
    finally:
        env.close()
        emu.shutdown()


def test_delay_and_loss_still_finish_and_beat_the_2d_law():
    """Ideal sensing isolates the link: 50 ms delay and 10 % loss both ways on the paper's ramp."""
    from zoe_env.controllers import Kinematic2D
    from zoe_env.rollout import run_episode

    sim = ZoeEnv(preset="ramp", sensing="ideal")
    two_d = run_episode(sim, Kinematic2D.for_env(sim), 0).final_heading_error_deg
    faults = Faults(delay_ms=50, loss=0.10, seed=3)
    emu = RoverEmulator({"sensing": "ideal"}, env_id="ZoeRamp-v1", faults=faults)
    _serve(emu)
    final, info = _drive(_address(emu))
    emu.shutdown()
    assert info["progress"] >= 9.0 and abs(final) < 0.5 * abs(two_d)


def test_realtime_emulator_runs_on_the_wall_clock_and_trips_its_watchdog():
    emu = RoverEmulator(env_id="ZoeFlat-v1", lockstep=False)
    _serve(emu, 60)
    try:
        env = ZoeHardwareEnv(_address(emu), link_timeout=2.0, command={"speed": 0.5})
        env.reset(seed=0)
        start = time.monotonic()
        for _ in range(20):
            _, _, _, _, info = env.step(np.full(4, 0.4, dtype=np.float32))
        elapsed = time.monotonic() - start
        assert 0.6 < elapsed < 3.0  # paced by the rover's 20 Hz, not by the host
        assert not info["watchdog_tripped"] and info["progress"] > 0.1
        time.sleep(0.6)  # the host goes quiet for more than the 250 ms timeout
        assert emu.watchdog.tripped and emu.watchdog.trips >= 1
        assert emu.applied[-1] == (0.0, 0.0, 0.0, 0.0)
        # the host's next step says so, though its command has fed the watchdog again since
        _, _, _, _, info = env.step(np.full(4, 0.4, dtype=np.float32))
        assert info["watchdog_tripped"] and info["watchdog_trips"] == emu.watchdog.trips == 1
        for _ in range(3):
            _, _, _, _, info = env.step(np.full(4, 0.4, dtype=np.float32))
        assert not info["watchdog_tripped"] and info["watchdog_trips"] == 1
        env.close()
    finally:
        emu.shutdown()


def test_realtime_delay_holds_back_each_command_on_the_wall_clock():
    emu = RoverEmulator(env_id="ZoeFlat-v1", lockstep=False, faults=Faults(delay_ms=300.0))
    _serve(emu, 60)
    try:
        env = ZoeHardwareEnv(_address(emu), link_timeout=2.0, command={"speed": 0.5})
        env.reset(seed=0)
        start = len(emu.applied)
        sent = time.monotonic()
        while time.monotonic() - sent < 1.0:
            env.step(np.full(4, 0.4, dtype=np.float32))
        applied = emu.applied[start:]
        first_moving = next(i for i, a in enumerate(applied) if a != (0.0, 0.0, 0.0, 0.0))
        # 300 ms at 20 Hz: about six periods of zero (the first command not yet due)
        assert 4 <= first_moving <= 9, first_moving
        env.close()
    finally:
        emu.shutdown()


def test_injected_duplicates_reordering_and_corruption_are_filtered():
    faults = Faults(duplicate=0.3, reorder=0.2, corrupt=0.2, seed=5)
    emu = RoverEmulator(env_id="ZoeFlat-v1", lockstep=True, faults=faults)
    _serve(emu, 120)
    try:
        env = ZoeHardwareEnv(_address(emu), link_timeout=2.0, command={"speed": 0.5}, episode={"length": 2.0})
        env.reset(seed=0)
        done = False
        while not done:
            _, _, terminated, truncated, info = env.step(np.full(4, 0.4, dtype=np.float32))
            done = terminated or truncated
        counts = info["link"]
        env.close()
    finally:
        emu.shutdown()
    assert truncated and info["progress"] >= 2.0
    assert counts["malformed_crc"] > 0 and counts["duplicate"] + counts["out_of_order"] > 0
    assert counts["received"] == counts["accepted"] + sum(
        v for k, v in counts.items() if k not in ("received", "accepted")
    )


# -- the link on a real network: a delaying, lossy proxy on loopback -----------------------------


@pytest.mark.parametrize("rtt_ms", [120, 300, 500])
def test_sessions_open_and_drive_through_a_slow_lossy_link(rtt_ms):
    """A realtime rover behind a proxy of ``rtt_ms`` round trip and 30 % loss each way: three
    hosts in turn each open a session and drive 20 steps (the rover's own 50 ms period)."""
    emu = RoverEmulator(env_id="ZoeFlat-v1", key=KEY, lockstep=False)
    _serve(emu, 120)
    with LinkProxy(emu.address, rtt_ms=rtt_ms, loss=0.3, seed=rtt_ms) as proxy:
        try:
            for _ in range(3):
                env = ZoeHardwareEnv(f"udp://127.0.0.1:{proxy.address[1]}", key=KEY, command={"speed": 0.5})
                env.reset(seed=0)
                for _ in range(20):
                    _, _, terminated, truncated, info = env.step(np.full(4, 0.4, dtype=np.float32))
                    assert not (terminated or truncated), info["failure"]
                assert info["progress"] > 0.02  # it moved: the commands reached the wheels
                env.close()
            assert emu.episodes == 3 and emu.refused["internal"] == 0
            assert proxy.counts["dropped_to_rover"] > 0 and proxy.counts["dropped_to_host"] > 0
        finally:
            emu.shutdown()


def test_lockstep_is_one_rover_period_per_host_tick_through_loss_delay_and_faults():
    """Lost commands, lost answers, duplicates, reordering, corruption and a 60 ms round trip:
    the rover simulates exactly one period per host tick (a COMMAND or HOLD counter)."""
    faults = Faults(loss=0.1, duplicate=0.1, reorder=0.1, corrupt=0.05, seed=7)
    emu = RoverEmulator(env_id="ZoeFlat-v1", faults=faults)
    _serve(emu, 120)
    with LinkProxy(emu.address, rtt_ms=60, loss=0.05, seed=8) as proxy:
        try:
            env = ZoeHardwareEnv(
                f"udp://127.0.0.1:{proxy.address[1]}", link_timeout=5.0, command={"speed": 0.5}
            )
            env.reset(seed=0)
            for k in range(30):
                env.step(np.full(4, 0.4, dtype=np.float32))
                if k % 10 == 9:
                    assert env.hold() is not None
            assert emu.ticks == 33, emu.ticks
            assert emu.gate.counts["duplicate"] > 0  # retransmitted ticks came, and acted once
            env.close()
        finally:
            emu.shutdown()


def test_a_replayed_hello_flood_opens_nothing_and_stops_no_session():
    """An attacker replays a captured HELLO 1,000 times a second while a host drives, and while a
    second host opens its session after the first stops: both drive undisturbed."""
    import socket

    emu = RoverEmulator(env_id="ZoeFlat-v1", key=KEY, lockstep=False)
    _serve(emu, 120)
    captured: list[bytes] = []
    attacker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    attacker.bind(("127.0.0.1", 0))
    attacker.settimeout(0.01)
    stop = threading.Event()
    sent = [0]

    def flood() -> None:
        while not stop.is_set():
            for _ in range(10):
                attacker.sendto(captured[0], emu.address)
            sent[0] += 10
            time.sleep(0.005)

    try:
        first = ZoeHardwareEnv(
            _address(emu), key=KEY, command={"speed": 0.5}, send_hook=lambda d: captured.append(d)
        )
        first.reset(seed=0)
        assert captured[0][3] == MsgType.HELLO
        threading.Thread(target=flood, daemon=True).start()
        for _ in range(40):
            _, _, terminated, truncated, _ = first.step(np.full(4, 0.4, dtype=np.float32))
            assert not (terminated or truncated)
        first.close()
        second = ZoeHardwareEnv(_address(emu), key=KEY, command={"speed": 0.5})
        second.reset(seed=1)
        for _ in range(20):
            _, _, terminated, truncated, info = second.step(np.full(4, 0.4, dtype=np.float32))
            assert not (terminated or truncated)
        second.close()
        stop.set()
        time.sleep(0.2)
        with pytest.raises(TimeoutError):  # the rover never answered a replay
            attacker.recvfrom(2048)
    finally:
        stop.set()
        attacker.close()
        emu.shutdown()
    assert sent[0] > 1000 and emu.gate.counts["replayed"] >= 0.9 * sent[0] and emu.episodes == 2
    assert info["link"]["received"] == info["link"]["accepted"]


def test_a_second_host_is_refused_busy_while_one_drives_and_gets_the_rover_after():
    emu = RoverEmulator(env_id="ZoeFlat-v1", key=KEY)
    _serve(emu, 120)
    try:
        first = ZoeHardwareEnv(_address(emu), key=KEY, command={"speed": 0.5})
        first.reset(seed=0)
        first.step(np.full(4, 0.4, dtype=np.float32))
        second = ZoeHardwareEnv(_address(emu), key=KEY, command={"speed": 0.5}, connect_timeout=0.5)
        with pytest.raises(ConnectionError, match="busy"):
            second.reset(seed=1)
        for _ in range(10):
            _, _, _, truncated, info = first.step(np.full(4, 0.4, dtype=np.float32))
            assert not truncated
        assert info["link"]["received"] == info["link"]["accepted"] and emu.gate.counts["busy"] > 0
        # the first host falls silent without a STOP (a crash): after SESSION_IDLE the rover is free
        waited = time.monotonic()
        second.link.connect_timeout = 5.0
        second.reset(seed=1)
        assert time.monotonic() - waited >= SESSION_IDLE - 0.2
        assert second.link.rtt is not None and second.link.rtt < 0.5  # not the wait for the rover
        second.step(np.full(4, 0.4, dtype=np.float32))
        second.close()
        with pytest.raises(LinkLost):  # the first host's session is over
            first.link.step([0.0] * 4)
        first.close()
    finally:
        emu.shutdown()


def test_a_rover_whose_clock_is_an_hour_off_is_driven_over_udp(monkeypatch):
    """Another machine's monotonic clock: the emulator's is shifted by an hour each way."""
    import types

    import zoe_env.hardware.emulator as emulator_module

    for skew in (3600.0, -3600.0):
        shifted = types.SimpleNamespace(monotonic=lambda skew=skew: time.monotonic() + skew)
        monkeypatch.setattr(emulator_module, "time", shifted)
        for lockstep in (True, False):
            emu = RoverEmulator(env_id="ZoeFlat-v1", key=KEY, lockstep=lockstep)
            _serve(emu, 60)
            try:
                env = ZoeHardwareEnv(_address(emu), key=KEY, command={"speed": 0.5})
                env.reset(seed=0)
                for _ in range(10):
                    _, _, _, truncated, info = env.step(GO.wheel_rates)
                    assert not truncated, (skew, lockstep, info["link"])
                env.close()
                assert info["link"]["received"] == info["link"]["accepted"]
            finally:
                emu.shutdown()


def test_a_reply_the_socket_cannot_send_ends_nothing():
    """A HELLO spoofed from port 0 (or an address the kernel refuses): the rover counts the reply
    it could not send and serves on; the host driving it notices nothing."""
    emu = RoverEmulator(env_id="ZoeFlat-v1", key=KEY)
    thread = _serve(emu, 60)
    try:
        env = ZoeHardwareEnv(_address(emu), key=KEY, command={"speed": 0.5})
        env.reset(seed=0)
        emu.handle(LinkEnd("host", KEY).hello(time.monotonic()), ("127.0.0.1", 0), emu.sim_time)
        emu._transmit(b"x", ("255.255.255.255", 9))  # EACCES: a broadcast without SO_BROADCAST
        assert emu.send_errors == 2 and thread.is_alive()
        for _ in range(5):
            _, _, _, truncated, _ = env.step(GO.wheel_rates)
            assert not truncated
        env.close()
    finally:
        emu.shutdown()


def test_a_host_opens_a_new_session_after_the_rover_restarts():
    emu = RoverEmulator(env_id="ZoeFlat-v1", key=KEY)
    port = emu.address[1]
    _serve(emu, 60)
    env = ZoeHardwareEnv(f"udp://127.0.0.1:{port}", key=KEY, command={"speed": 0.5})
    try:
        env.reset(seed=0)
        env.step(GO.wheel_rates)
        emu.shutdown()  # the rover reboots: a new boot secret, no session
        time.sleep(0.3)
        emu = RoverEmulator(env_id="ZoeFlat-v1", key=KEY, port=port)
        _serve(emu, 60)
        _, _, _, truncated, info = env.step(GO.wheel_rates)
        assert truncated and info["failure"] == "link_lost"
        env.reset(seed=1)  # a new handshake, not a RESET into the dead session
        _, _, _, truncated, _ = env.step(GO.wheel_rates)
        assert not truncated and emu.episodes == 1
    finally:
        env.close()
        emu.shutdown()


def test_an_unknown_rover_name_is_a_connection_error():
    env = ZoeHardwareEnv("udp://no-such-rover.invalid:47800")
    with pytest.raises(ConnectionError, match=r"cannot resolve the rover's address 'no-such-rover\.invalid'"):
        env.reset(seed=0)
    env.close()


def test_injected_reordering_delivers_each_datagram_to_its_own_host():
    import socket

    emu = RoverEmulator(env_id="ZoeFlat-v1", key=KEY, faults=Faults(reorder=1.0))
    socks = []
    try:
        for _ in range(2):
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            sock.bind(("127.0.0.1", 0))
            sock.settimeout(0.2)
            socks.append(sock)
        hellos = [LinkEnd("host", KEY).hello(time.monotonic()) for _ in socks]
        for _ in range(2):  # every other datagram is held back and sent after the next one
            for hello, sock in zip(hellos, socks, strict=True):
                emu.handle(hello, sock.getsockname(), 0.0)
        for hello, sock in zip(hellos, socks, strict=True):
            got = []
            with contextlib.suppress(TimeoutError):
                while True:
                    got.append(sock.recv(2048))
            nonce = hello[HEADER.size : HEADER.size + 16]
            assert got and all(
                g[3] == MsgType.WELCOME and g[HEADER.size : HEADER.size + 16] == nonce for g in got
            )
    finally:
        for sock in socks:
            sock.close()
        emu.close()


class _Rig:
    """An unserved emulator driven datagram by datagram through ``handle``, its replies caught."""

    def __init__(self) -> None:
        import socket

        self.emu = RoverEmulator(env_id="ZoeFlat-v1", key=KEY)
        self.emu.sock.setblocking(False)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.addr = self.sock.getsockname()
        self.elsewhere = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # another host's address
        self.elsewhere.bind(("127.0.0.1", 0))
        self.host = LinkEnd("host", KEY)

    def send(self, data: bytes, source: tuple[str, int] | None = None) -> None:
        self.emu.handle(data, source or self.addr, self.emu.sim_time)

    def replies(self) -> list:
        out = []
        while True:
            try:
                data = self.sock.recv(2048)
            except BlockingIOError:
                return out
            msg = self.host.accept(data, time.monotonic())
            if msg is not None:
                out.append(msg)

    def seal(self, msg_type, body=None) -> bytes:
        return self.host.seal(msg_type, time.monotonic(), body)

    def open(self) -> None:
        self.host.restart()
        self.send(self.host.hello(time.monotonic()))
        assert [m.type for m in self.replies()] == [MsgType.WELCOME]

    def close(self) -> None:
        self.sock.close()
        self.elsewhere.close()
        self.emu.close()


def _sid(rig: _Rig) -> int:
    return rig.host.session.id if rig.host.session is not None else 12345


def _signed(rig: _Rig, msg_type, counter, stamp, body=None, direction=None) -> bytes:
    from zoe_env.hardware.protocol import Direction, encode

    key = rig.host.session.send_key if rig.host.session is not None else KEY
    way = Direction.HOST_TO_ROVER if direction is None else direction
    return encode(msg_type, way, _sid(rig), counter, stamp, body, key)


def _next(rig: _Rig) -> int:
    """Take the host's next counter for a datagram made by hand (1 without a session)."""
    if rig.host.session is None:
        return 1
    rig.host.seal(MsgType.HOLD, 0.0)  # sealed, never sent
    return rig.host.sent


def _raw_command(rig: _Rig, payload: bytes) -> bytes:
    """A COMMAND with any 33-byte payload (an arm byte of 255, say), signed as the session's."""
    import hashlib
    import hmac as _hmac
    import zlib

    from zoe_env.hardware.protocol import CRC, FLAG_SIGNED, HEADER, MAGIC, VERSION, Direction

    head = HEADER.pack(
        MAGIC,
        VERSION,
        int(MsgType.COMMAND),
        FLAG_SIGNED,
        int(Direction.HOST_TO_ROVER),
        _sid(rig),
        _next(rig),
        time.monotonic(),
        len(payload),
    )
    data = head + payload
    data += _hmac.new(rig.host.session.send_key, data, hashlib.sha256).digest()
    return data + CRC.pack(zlib.crc32(data))


def _messages() -> dict:
    """Every host message, and others, with the extremes of their fields: name -> maker."""
    import struct

    from zoe_env.hardware.protocol import NONCE_SIZE, Command, Direction

    big = (1e308, -1e308, 1e308, -1e308)
    now = time.monotonic
    m = {
        "hello_new_host": lambda r: LinkEnd("host", KEY).hello(now()),
        "hello_unsigned": lambda r: LinkEnd("host").hello(now()),
        "state_wrong_way": lambda r: _signed(r, MsgType.STATE, _next(r), now(), STATE_BODY),
        "welcome_as_host": lambda r: _signed(
            r, MsgType.BUSY, 0, now(), b"\0" * NONCE_SIZE, Direction.ROVER_TO_HOST
        ),
        "empty": lambda r: b"",
        "oversized": lambda r: b"ZO" + b"\xff" * 600,
        "truncated_command": lambda r: _signed(r, MsgType.COMMAND, _next(r), now(), GO)[:-9],
    }
    for seed in (0, 2**63 - 1, -1, -(2**63)):
        m[f"reset_seed_{seed}"] = lambda r, seed=seed: _signed(r, MsgType.RESET, _next(r), now(), seed)
    for name, rates, arm in (
        ("go", (1.0,) * 4, True),
        ("disarm", (0.0,) * 4, False),
        ("huge", big, True),
        ("max_float", (1.7976931348623157e308,) * 4, True),
        ("subnormal", (5e-324,) * 4, True),
    ):
        m[f"command_{name}"] = lambda r, rates=rates, arm=arm: (
            r.seal(MsgType.COMMAND, Command(rates, arm))
            if r.host.session
            else _signed(r, MsgType.COMMAND, 1, now(), Command(rates, arm))
        )
    m["command_arm_255"] = lambda r: (
        _raw_command(r, struct.pack("<4dB", 1.0, 1.0, 1.0, 1.0, 255)) if r.host.session else b"ZO"
    )
    m["hold"] = lambda r: r.seal(MsgType.HOLD) if r.host.session else _signed(r, MsgType.HOLD, 1, now())
    m["stop"] = lambda r: r.seal(MsgType.STOP) if r.host.session else _signed(r, MsgType.STOP, 1, now())
    m["resent_last"] = lambda r: (
        r.host.reseal(now()) if r.host._sealed else _signed(r, MsgType.HOLD, _next(r), now())
    )
    for counter in (0, 2**63, 2**64 - 1):
        m[f"command_counter_{counter}"] = lambda r, c=counter: _signed(
            r, MsgType.COMMAND, c, now(), Command((1.0,) * 4, True)
        )
    for stamp in (0.0, 1e300, -1e300):
        m[f"command_stamp_{stamp:g}"] = lambda r, st=stamp: _signed(
            r, MsgType.COMMAND, _next(r), st, Command((1.0,) * 4, True)
        )
    return m


def _to_state(rig: _Rig, state: str) -> None:
    if state == "no_session":
        return
    rig.open()
    if state == "pending":
        return
    if state == "no_episode":
        rig.send(rig.seal(MsgType.STOP))
        return
    rig.send(rig.seal(MsgType.RESET, 0))
    for _ in range(3):
        rig.send(rig.seal(MsgType.COMMAND, GO))
    if state == "stopped":
        rig.send(rig.seal(MsgType.STOP))


def test_every_message_in_every_state_is_applied_or_refused_and_the_rover_runs_on():
    """(state x message x field extremes) against the emulator: each datagram is applied or
    refused with a counted reason, nothing escapes ``handle``, and the host can drive after it."""
    from zoe_env.geometry import ZOE

    messages = _messages()
    outcomes: dict = {}
    for state in ("no_session", "pending", "no_episode", "episode", "stopped"):
        for name, make in messages.items():
            rig = _Rig()
            try:
                _to_state(rig, state)
                rig.replies()
                gate, refused = dict(rig.emu.gate.counts), dict(rig.emu.refused)
                source = rig.elsewhere.getsockname() if name.startswith("hello_") else None
                rig.send(make(rig), source)  # never raises
                counts = rig.emu.gate.counts
                assert counts["received"] == gate.get("received", 0) + 1
                assert counts["received"] == sum(v for k, v in counts.items() if k != "received")
                assert rig.emu.refused["internal"] == 0, (state, name)
                if counts["accepted"] > gate.get("accepted", 0):  # applied, or refused by the rover
                    rose = [k for k, v in rig.emu.refused.items() if v > refused.get(k, 0)]
                    outcomes[state, name] = rose[0] if rose else "applied"
                else:
                    outcomes[state, name] = next(
                        k for k, v in counts.items() if v > gate.get(k, 0) and k != "received"
                    )
                # the rover runs on: this host opens a session if it has none, resets and drives a tick
                rig.replies()
                if rig.host.session is None:
                    rig.open()
                ticks = rig.emu.ticks
                reset = rig.seal(MsgType.RESET, 5)
                rig.send(reset)
                rig.send(rig.seal(MsgType.COMMAND, GO))
                states = [m for m in rig.replies() if m.type == MsgType.STATE]
                assert [m.body.ack for m in states] == [rig.host.sent - 1, rig.host.sent], (state, name)
                assert rig.emu.ticks == ticks + 1 and rig.emu.armed, (state, name)
                rates = [abs(r) for applied in rig.emu.applied for r in applied]
                assert all(r <= ZOE.wheel_rate_limit for r in rates), (state, name)  # NaN fails too
            finally:
                rig.close()
    # the rover's own refusals happened where they should
    assert outcomes["episode", "reset_seed_-1"] == "bad_seed"
    assert outcomes["no_episode", "hold"] == "no_episode" == outcomes["no_episode", "command_go"]
    assert outcomes["episode", "command_counter_18446744073709551615"] == "counter_jump"
    assert outcomes["episode", "command_stamp_1e+300"] == "future"
    assert outcomes["episode", "hello_new_host"] == "busy"
    assert outcomes["stopped", "hello_new_host"] == "applied"
    assert outcomes["episode", "resent_last"] == "duplicate"
    assert outcomes["episode", "command_huge"] == "applied"  # and limited, above
    assert outcomes["no_session", "command_go"] == "session"
    assert outcomes["episode", "hello_unsigned"] == "auth"
    assert outcomes["episode", "empty"] == "malformed_short"
    assert outcomes["episode", "state_wrong_way"] == "malformed_type"
    assert outcomes["episode", "welcome_as_host"] == "direction"


# -- the command line, the key file at both ends, logs and the live view ---------------------


def _emulate(*args: str) -> tuple[subprocess.Popen[str], list[str]]:
    proc = subprocess.Popen(
        [sys.executable, "-m", "zoe_env.cli", "emulate", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    assert proc.stdout is not None
    lines = [proc.stdout.readline()]
    return proc, lines


def test_zoe_emulate_with_a_key_file_ending_in_a_newline_a_stratum_and_a_log(tmp_path):
    key_file = tmp_path / "link.key"
    key_file.write_text(KEY.hex() + "\n")  # what an editor or `echo` leaves
    port = 47911
    proc, lines = _emulate(
        "--stratum", "cross_slope", "--port", str(port), "--key-file", str(key_file), "--duration", "60"
    )
    try:
        assert "ZoeCrossSlope-v1 on udp://127.0.0.1:47911 (lockstep, HMAC-SHA256)" in lines[0], lines
        log = tmp_path / "session.mcap"
        env = ZoeHardwareEnv(
            f"udp://127.0.0.1:{port}",
            key=load_key(key_file),
            link_timeout=5.0,
            command={"speed": 0.5},
            episode={"length": 1.0},
            log_path=str(log),
        )
        env.reset(seed=0)
        done = False
        while not done:
            _, _, terminated, truncated, info = env.step(np.full(4, 0.4, dtype=np.float32))
            done = terminated or truncated
        env.close()
        assert info["link"]["accepted"] == info["link"]["received"] > 20
    finally:
        proc.terminate()
        proc.wait(timeout=30)
    _check_log(log, hardware=True)
    out = subprocess.run(
        [sys.executable, "-m", "zoe_env.cli", "replay", str(log), "--plot", str(tmp_path / "h.png")],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    assert "final heading error" in out and (tmp_path / "h.png").exists()


def test_zoe_emulate_refuses_a_short_key_and_an_unknown_stratum(tmp_path):
    short = tmp_path / "short.key"
    short.write_text("0011223344\n")
    for args, reason in (
        (["--key-file", str(short)], "5 bytes is too short; at least 16"),
        (["--stratum", "moon"], "no stratum 'moon'"),
        (["--stratum", "ramp/moon"], "stratum ramp has no case 'moon'"),
    ):
        done = subprocess.run(
            [sys.executable, "-m", "zoe_env.cli", "emulate", *args, "--duration", "1"],
            capture_output=True,
            text=True,
        )
        assert done.returncode != 0 and reason in done.stderr, (args, done.stderr)


def _check_log(path, hardware: bool) -> dict:
    """Every channel names its fields in its schema, and every message decodes through the mcap reader."""
    import json

    from mcap.reader import make_reader

    from zoe_env.foxglove_view import read_log

    with open(path, "rb") as fh:
        summary = make_reader(fh).get_summary()
    assert summary is not None
    for channel in summary.channels.values():
        schema = summary.schemas[channel.schema_id]
        if schema.encoding == "jsonschema":
            properties = json.loads(schema.data)["properties"]
            assert properties and all("description" in p for p in properties.values()), channel.topic
        else:
            assert schema.encoding == "protobuf" and schema.name.startswith("foxglove."), schema.name
    log = read_log(path)
    expected = {"/zoe/pose", "/zoe/scene", "/zoe/state", "/zoe/observation", "/zoe/command", "/zoe/step"}
    expected |= {"/zoe/link"} if hardware else {"/zoe/pose_true", "/zoe/odom"}
    assert expected <= set(log), set(log)
    for topic, messages in log.items():
        schema = summary.schemas[next(c.schema_id for c in summary.channels.values() if c.topic == topic)]
        if schema.encoding == "jsonschema":
            names = set(json.loads(schema.data)["properties"])
            for m in messages:
                assert set(m) - {"time_ns"} == names, topic
    pose = log["/zoe/pose"][-1]
    assert pose.parent_frame_id == "odom" and pose.child_frame_id == "rover"
    assert math.isfinite(pose.translation.x) and pose.translation.x > 0.3  # it drove forward
    entities = {e.id for u in log["/zoe/scene"] for e in u.entities}
    assert "path" in entities and (("terrain" in entities) != hardware)
    if hardware:  # the last command sent stops and disarms
        last = log["/zoe/command"][-1]
        assert last["arm"] is False and all(last[f"wheel_rate_{w}"] == 0.0 for w in ("fl", "fr", "rl", "rr"))
    return log


def _clock(path) -> str:
    from mcap.reader import make_reader

    with open(path, "rb") as fh:
        return next(m.metadata["clock"] for m in make_reader(fh).iter_metadata() if m.name == "zoe_env")


def test_a_simulated_run_logs_pose_truth_path_and_terrain_and_replay_reads_it(tmp_path):
    from zoe_env.cli import main

    log = tmp_path / "run.mcap"
    assert main(["run", "--env", "ZoeRamp-v1", "--kw", "episode.length=1.0", "--log", str(log)]) == 0
    messages = _check_log(log, hardware=False)
    assert messages["/zoe/command"][-1]["arm"] is True
    assert len(messages["/zoe/pose_true"]) == len(messages["/zoe/pose"])
    # stamped with simulated time, one control period a step, and the log says so
    times = [m["time_ns"] for m in messages["/zoe/step"]]
    assert times[0] < 10**9 and {b - a for a, b in itertools.pairwise(times)} == {50_000_000}
    assert _clock(log) == "simulated"


def test_a_signal_as_the_log_opens_still_leaves_a_complete_log(tmp_path):
    """SIGTERM the moment the emulator creates its log, before it serves."""
    from zoe_env.foxglove_view import read_log

    log = tmp_path / "early.mcap"
    proc = subprocess.Popen(
        [sys.executable, "-m", "zoe_env.cli", "emulate", "--port", "0", "--log", str(log)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + 30
        while not log.exists() and time.monotonic() < deadline:
            time.sleep(0.001)
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=30)
    finally:
        proc.kill()
    assert proc.returncode == 0, err
    assert "stopped by SIGTERM" in out
    read_log(log)  # a complete file: it has its summary and footer
    assert _clock(log) == "simulated"


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_zoe_emulate_stopped_by_a_signal_leaves_a_complete_log_in_simulated_time(tmp_path, sig):
    """What ``timeout``, systemd and ``docker stop`` send (SIGTERM), and Ctrl-C (SIGINT)."""
    from zoe_env.foxglove_view import read_log

    log, port = tmp_path / "rover.mcap", 47921 if sig == signal.SIGTERM else 47922
    proc, lines = _emulate("--env", "ZoeFlat-v1", "--port", str(port), "--log", str(log), "--duration", "60")
    try:
        assert "ZoeFlat-v1 on udp://127.0.0.1" in lines[0], lines
        env = ZoeHardwareEnv(f"udp://127.0.0.1:{port}", command={"speed": 0.5})
        env.reset(seed=0)
        for _ in range(10):
            env.step(np.full(4, 0.4, dtype=np.float32))
        env.close()
        time.sleep(0.5)  # the emulator handles the close's zero command before the signal
        proc.send_signal(sig)
        out, err = proc.communicate(timeout=30)
    finally:
        proc.kill()
    assert proc.returncode == 0, err
    assert f"stopped by {sig.name}" in out and "link counters" in out
    messages = read_log(log)  # a complete file: its summary and every message read back
    times = [m["time_ns"] for m in messages["/zoe/state"]]
    assert len(times) == 11  # ten steps and the zero command that stops it, one period each
    assert times == [50_000_000 * (k + 1) for k in range(11)]
    assert _clock(log) == "simulated"


def test_replay_says_clearly_that_a_log_of_zoe_env_0_is_not_read(tmp_path):
    import json

    from mcap.writer import Writer

    old = tmp_path / "v0.mcap"
    with open(old, "wb") as fh:
        w = Writer(fh)
        w.start(profile="", library="zoe_env")
        schema = w.register_schema("zoe_env.json", "jsonschema", json.dumps({"type": "object"}).encode())
        channel = w.register_channel("/zoe/state", "json", schema)
        w.add_message(channel, 1, b"{}", 1, 1)
        w.finish()
    done = subprocess.run(
        [sys.executable, "-m", "zoe_env.cli", "replay", str(old)], capture_output=True, text=True
    )
    assert done.returncode != 0 and "zoe_env 0.x" in done.stderr and "name no field" in done.stderr


def test_a_websocket_client_on_loopback_receives_the_live_pose_of_zoe_emulate():
    import base64
    import json

    from mcap.records import Schema
    from mcap_protobuf.decoder import DecoderFactory
    from websockets.sync.client import connect

    port = 47913
    proc, lines = _emulate("--env", "ZoeFlat-v1", "--port", str(port), "--foxglove", "0", "--duration", "60")
    try:
        assert proc.stdout is not None
        lines.append(proc.stdout.readline())
        live = lines[1].strip().rsplit("ws://", 1)[1]
        assert live.startswith("127.0.0.1:")  # loopback only
        env = ZoeHardwareEnv(f"udp://127.0.0.1:{port}", link_timeout=5.0, command={"speed": 0.5})
        env.reset(seed=0)
        with connect(f"ws://{live}", subprotocols=["foxglove.sdk.v1"], open_timeout=10) as ws:
            channels: dict[str, dict] = {}
            while "/zoe/pose_true" not in channels:
                m = ws.recv(timeout=10)
                if isinstance(m, str) and json.loads(m)["op"] == "advertise":
                    channels.update({c["topic"]: c for c in json.loads(m)["channels"]})
            channel = channels["/zoe/pose_true"]
            ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": 1, "channelId": channel["id"]}]}))
            received = []
            for _ in range(200):
                env.step(np.full(4, 0.5, dtype=np.float32))
                try:
                    m = ws.recv(timeout=0.05)
                except TimeoutError:
                    continue
                if isinstance(m, bytes) and m[0] == 1:  # message data: subscription, time, payload
                    received.append(m[13:])
                    if len(received) >= 5:
                        break
        env.close()
        schema = Schema(
            id=1,
            name=channel["schemaName"],
            encoding=channel["schemaEncoding"],
            data=base64.b64decode(channel["schema"]),
        )
        decode = DecoderFactory().decoder_for("protobuf", schema)
        poses = [decode(p) for p in received]
        assert len(poses) >= 5 and poses[-1].child_frame_id == "rover_true"
        assert poses[-1].translation.x > poses[0].translation.x  # the rover drives forward
    finally:
        proc.terminate()
        proc.wait(timeout=30)


def test_a_hardware_sessions_live_view_advertises_only_what_a_rover_publishes():
    import json

    from websockets.sync.client import connect

    env = ZoeHardwareEnv("udp://127.0.0.1:9", live_port=0)
    try:
        with connect(
            f"ws://127.0.0.1:{env.view.port}", subprotocols=["foxglove.sdk.v1"], open_timeout=10
        ) as ws:
            topics: set[str] = set()
            with contextlib.suppress(TimeoutError):
                while True:
                    m = ws.recv(timeout=0.5)
                    if isinstance(m, str) and json.loads(m)["op"] == "advertise":
                        topics |= {c["topic"] for c in json.loads(m)["channels"]}
    finally:
        env.close()
    assert {"/zoe/pose", "/zoe/state", "/zoe/link", "/zoe/command"} <= topics
    assert not topics & {"/zoe/pose_true", "/zoe/odom"}  # the truth a rover never has


def test_a_busy_port_is_one_line_naming_the_port_and_the_flag():
    import socket

    from zoe_env.cli import main

    udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    udp.bind(("127.0.0.1", 0))
    tcp = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    tcp.bind(("127.0.0.1", 0))
    tcp.listen()
    try:
        port = udp.getsockname()[1]
        with pytest.raises(SystemExit) as err:
            main(["emulate", "--env", "ZoeFlat-v1", "--port", str(port), "--duration", "1"])
        assert f"cannot bind udp://127.0.0.1:{port}" in str(err.value) and "--port" in str(err.value)
        busy = tcp.getsockname()[1]
        for argv in (
            ["emulate", "--env", "ZoeFlat-v1", "--port", "0", "--foxglove", str(busy), "--duration", "1"],
            ["run", "--env", "ZoeFlat-v1", "--foxglove", str(busy)],
        ):
            with pytest.raises(SystemExit) as err:
                main(argv)
            assert f"cannot serve the live view on 127.0.0.1:{busy}" in str(err.value), argv
            assert "--foxglove PORT" in str(err.value)
    finally:
        udp.close()
        tcp.close()
