"""The wire protocol v3 and the safety limits: sessions, replays, reflections, forgeries, keys.

Pure Python (no MuJoCo): part of ``make test-core``.
"""

from __future__ import annotations

import math
import random
import struct
import zlib

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from zoe_env import interface
from zoe_env.hardware.protocol import (
    HANDSHAKE_EPOCH,
    HEADER,
    MAX_COUNTER_GAP,
    Command,
    Direction,
    LinkEnd,
    MsgType,
    ProtocolError,
    State,
    encode,
    generate_key,
    load_key,
)
from zoe_env.hardware.safety import RATE_SLACK, CommandLimiter, Watchdog

pytestmark = pytest.mark.core

KEY = bytes.fromhex("7a6f652d746573742d6b65792d303132333435363738396162636465660a0b0c")
STATE = State(
    interface.RoverState(
        0.01, -0.02, 0.3, 0.1, 0.2, 0.3, (0.04, -0.05), 0.06, (1.0, 1.1, 1.2, 1.3), 0.001, 2.0, -1.0
    ),
    True,
    False,
)
GO = Command((1.0, 1.0, 1.0, 1.0), True)


def _open(host: LinkEnd, rover: LinkEnd, t: float = 0.0) -> None:
    """Run the handshake between two ends: HELLO, WELCOME; the rover's session is pending."""
    hello = rover.accept(host.hello(t), t)
    assert hello is not None and hello.type == MsgType.HELLO
    welcome = host.accept(rover.welcome(hello, t), t)
    assert welcome is not None and host.session is not None


def _pair(key: bytes | None = KEY) -> tuple[LinkEnd, LinkEnd]:
    host, rover = LinkEnd("host", key, max_age=1e9), LinkEnd("rover", key, max_age=1e9)
    _open(host, rover)
    return host, rover


def _refused(counts) -> int:
    return counts["received"] - counts["accepted"]


# -- protocol ------------------------------------------------------------------------


def test_round_trip_of_every_message_type_in_a_session():
    for key in (None, KEY):
        host, rover = _pair(key)
        for msg_type, body in (
            (MsgType.RESET, 42),
            (MsgType.COMMAND, GO),
            (MsgType.HOLD, None),
            (MsgType.STOP, None),
        ):
            msg = rover.accept(host.seal(msg_type, 1.0, body), 1.0)
            assert msg is not None and msg.type == msg_type and msg.body == body
        msg = host.accept(rover.seal(MsgType.STATE, 1.0, STATE), 1.0)
        assert msg is not None and msg.body == STATE and msg.session == host.session.id
        assert rover.session is not None and rover.session.id == host.session.id
        assert host.rejected() == rover.rejected() == 0


def test_nan_is_never_encoded_nor_accepted():
    host, rover = _pair(None)
    with pytest.raises(ProtocolError, match="non_finite"):
        host.seal(MsgType.COMMAND, 0.0, Command((math.nan, 0.0, 0.0, 0.0), True))
    good = bytearray(host.seal(MsgType.COMMAND, 0.0, GO))
    struct.pack_into("<d", good, HEADER.size, math.nan)  # a NaN written in, the CRC made right
    good[-4:] = struct.pack("<I", zlib.crc32(bytes(good[:-4])))
    assert rover.accept(bytes(good), 0.0) is None and rover.counts["malformed_non_finite"] == 1


def test_duplicates_out_of_order_and_stale_datagrams_are_refused_and_counted():
    host, rover = LinkEnd("host"), LinkEnd("rover", max_age=0.5)
    _open(host, rover, 10.0)
    first, second, third = (host.seal(MsgType.COMMAND, t, GO) for t in (10.0, 10.05, 10.1))
    assert rover.accept(first, 10.01) is not None
    assert rover.accept(first, 10.02) is None  # duplicate
    assert rover.accept(third, 10.11) is not None
    assert rover.accept(second, 10.12) is None  # out of order
    late = host.seal(MsgType.COMMAND, 10.2, GO)
    assert rover.accept(late, 11.5) is None  # 1.3 s late: stale
    assert rover.accept(host.seal(MsgType.COMMAND, 10.3, GO), 10.31) is not None
    c = rover.counts
    assert (c["duplicate"], c["out_of_order"], c["stale"]) == (1, 1, 1)
    assert c["accepted"] == 4 and rover.rejected() == 3 and c["received"] == 7  # with the HELLO


def _mutations(valid: bytes, rng: random.Random) -> bytes:
    kind = rng.randrange(5)
    if kind == 0:
        return valid[: rng.randrange(len(valid))]  # truncated
    if kind == 1:
        i = rng.randrange(len(valid))
        return valid[:i] + bytes([valid[i] ^ (1 << rng.randrange(8))]) + valid[i + 1 :]  # a flipped bit
    if kind == 2:
        return valid + bytes(rng.randrange(256) for _ in range(rng.randrange(1, 40)))  # trailing junk
    if kind == 3:
        return bytes(rng.randrange(256) for _ in range(rng.randrange(0, 120)))  # noise
    return b"ZO" + valid[2:6] + bytes(rng.randrange(256) for _ in range(30))  # plausible header


def test_ten_thousand_fuzzed_datagrams_no_crash_and_counters_add_up():
    rng = random.Random(0)
    host, rover = _pair(None)
    base = dict(rover.counts)
    sent_valid = sent_bad = 0
    for k in range(10_000):
        rates = tuple(rng.uniform(-4, 4) for _ in range(4))
        valid = host.seal(MsgType.COMMAND, float(k), Command(rates, True))  # type: ignore[arg-type]
        if rng.random() < 0.5:
            assert rover.accept(valid, float(k)) is not None
            sent_valid += 1
        else:
            assert rover.accept(_mutations(valid, rng), float(k)) is None
            sent_bad += 1
    malformed = sum(v for k, v in rover.counts.items() if k.startswith("malformed_"))
    assert rover.counts["accepted"] - base["accepted"] == sent_valid and malformed == sent_bad
    assert rover.counts["received"] - base["received"] == 10_000


@settings(max_examples=300, deadline=None)
@given(st.binary(min_size=0, max_size=600))
def test_arbitrary_bytes_never_crash_the_gate(data):
    rover = LinkEnd("rover", KEY)
    assert rover.accept(data, now=0.0) is None  # no session, no valid MAC: nothing passes
    assert rover.counts["received"] == 1


# -- attacks: replayed, reflected, forged -------------------------------------------------


def _recorded_session(key: bytes = KEY) -> tuple[LinkEnd, LinkEnd, list[bytes], list[bytes]]:
    """A session of 50 host datagrams and 50 rover states, every one of them recorded."""
    host, rover = _pair(key)
    to_rover, to_host = [], []
    for i in range(50):
        t = 1.0 + 0.05 * i
        data = host.seal(MsgType.COMMAND if i % 5 else MsgType.RESET, t, GO if i % 5 else i)
        to_rover.append(data)
        assert rover.accept(data, t) is not None
        state = rover.seal(MsgType.STATE, t, STATE)
        to_host.append(state)
        assert host.accept(state, t) is not None
    return host, rover, to_rover, to_host


def test_a_thousand_datagrams_of_an_old_session_never_act_in_the_new_one():
    old_host, rover, to_rover, to_host = _recorded_session()
    assert rover.accept(old_host.seal(MsgType.STOP, 4.0), 4.0) is not None  # the old session ends
    new_host = LinkEnd("host", KEY, max_age=1e9)  # a second host session against the same rover
    _open(new_host, rover, 4.5)
    assert rover.accept(new_host.seal(MsgType.RESET, 5.0, 7), 5.0) is not None  # the rover takes it
    rng = random.Random(2)
    before = dict(rover.counts)
    for _ in range(1000):
        assert rover.accept(rng.choice(to_rover), 6.0) is None
    assert rover.counts["session"] - before.get("session", 0) == 1000
    before_host = dict(new_host.counts)
    for _ in range(1000):  # the old session's states never reach the new host either
        assert new_host.accept(rng.choice(to_host), 6.0) is None
    assert new_host.counts["session"] - before_host.get("session", 0) == 1000
    # and the new session goes on
    assert rover.accept(new_host.seal(MsgType.COMMAND, 6.1, GO), 6.1) is not None


def test_a_restarted_rover_refuses_a_thousand_datagrams_of_the_session_before():
    host, _, to_rover, _ = _recorded_session()
    unsigned_hello = encode(MsgType.HELLO, Direction.HOST_TO_ROVER, 0, 0, 0.0, b"\x01" * 16, None)
    restarted = LinkEnd("rover", KEY, max_age=1e9)
    rng = random.Random(3)
    for _ in range(1000):
        assert restarted.accept(rng.choice(to_rover), 9.0) is None
    assert restarted.counts["session"] == 1000 and restarted.session is None
    # a recorded HELLO (here: the host's own, replayed) opens a pending session nobody can use
    hello = restarted.accept(host.hello(0.0), 9.0)
    assert hello is not None
    restarted.welcome(hello, 9.0)
    for _ in range(1000):
        assert restarted.accept(rng.choice(to_rover), 9.0) is None
    assert restarted.counts["session"] == 2000 and restarted.session is None
    assert restarted.accept(unsigned_hello, 9.0) is None and restarted.counts["auth"] == 1


def test_a_thousand_reflected_datagrams_are_refused_in_the_other_direction():
    host, rover, to_rover, to_host = _recorded_session()
    rng = random.Random(4)
    for _ in range(1000):
        assert rover.accept(rng.choice(to_host), 9.0) is None  # its own states sent back
        assert host.accept(rng.choice(to_rover), 9.0) is None  # its own commands sent back
    assert rover.counts["direction"] == 1000 and host.counts["direction"] == 1000
    # the direction byte rewritten (and the CRC made right): the type and the MAC still say no
    flipped = 0
    for data in to_rover[:20]:
        b = bytearray(data)
        b[5] = int(Direction.ROVER_TO_HOST)
        b[-4:] = struct.pack("<I", zlib.crc32(bytes(b[:-4])))
        flipped += host.accept(bytes(b), 9.0) is None
    assert flipped == 20 and host.counts["malformed_type"] + host.counts["auth"] == 20


def test_a_thousand_forged_datagrams_are_refused_as_unauthenticated():
    host, rover, _, _ = _recorded_session()
    assert host.session is not None and rover.session is not None
    sid = rover.session.id
    wrong_keys = [
        b"w" * 32,  # another key
        host.session.recv_key,  # the session's other direction's key
        hmac_of(KEY),  # the handshake key
        KEY,  # the shared key itself, not the session's
    ]
    kinds = {"wrong_key": 0, "unsigned": 0}
    for k in range(1000):
        counter = 1000 + k  # fresh counters: only the MAC can refuse them
        if k % 5 == 4:
            data = encode(MsgType.COMMAND, Direction.HOST_TO_ROVER, sid, counter, 9.0, GO, None)
            kinds["unsigned"] += 1
        else:
            key = wrong_keys[k % 4]
            data = encode(MsgType.COMMAND, Direction.HOST_TO_ROVER, sid, counter, 9.0, GO, key)
            kinds["wrong_key"] += 1
        assert rover.accept(data, 9.0) is None
    assert rover.counts["auth"] == 1000
    assert kinds == {"wrong_key": 800, "unsigned": 200}


def hmac_of(key: bytes) -> bytes:
    import hashlib
    import hmac

    return hmac.new(key, b"zoe-env handshake", hashlib.sha256).digest()


# -- the handshake under delay, replays and a second host ------------------------------------


def test_every_copy_of_one_hello_gets_the_same_welcome_and_one_pending_session():
    """A host resends its HELLO each period until a WELCOME comes back: over a link slower than
    a period the rover sees several copies, and the host takes whichever WELCOME comes first."""
    for key in (None, KEY):
        host, rover = LinkEnd("host", key), LinkEnd("rover", key)
        hello = host.hello(0.0)
        welcomes = []
        for k in range(8):
            msg = rover.accept(host.hello(0.05 * k), 0.1 + 0.05 * k)
            assert msg is not None and rover.reply is not None
            welcomes.append(rover.reply)
        assert rover.accept(hello, 0.5) is not None  # the first copy, late
        welcomes.append(rover.reply)
        bodies = {w[HEADER.size : HEADER.size + 33] for w in welcomes}
        ids = {HEADER.unpack_from(w)[5] for w in welcomes}
        assert len(bodies) == 1 and len(ids) == 1 and len(rover._pending) == 1
        assert host.accept(welcomes[-1], 0.6) is not None  # any copy opens the host's session
        assert all(host.accept(w, 0.6) is None for w in welcomes[:-1])  # the rest are late
        assert host.counts["session"] == 8
        assert rover.accept(host.seal(MsgType.RESET, 0.7, 1), 0.8) is not None
        assert rover.session is not None and rover.session.id == host.session.id == ids.pop()


def test_a_replayed_hello_opens_nothing_and_disturbs_no_session_pending_or_live():
    host, rover = LinkEnd("host", KEY, max_age=1e9), LinkEnd("rover", KEY, max_age=1e9)
    captured = host.hello(0.0)  # the session's HELLO, as an eavesdropper recorded it
    assert rover.accept(captured, 0.0) is not None and rover.reply is not None
    assert host.accept(rover.reply, 0.0) is not None
    assert rover.accept(host.seal(MsgType.RESET, 1.0, 3), 1.0) is not None  # the session is live
    other = LinkEnd("host", KEY, max_age=1e9)
    for k in range(1000):
        assert rover.accept(captured, 1.0 + k * 1e-3) is None and rover.reply is None
    assert rover.counts["replayed"] == 1000
    assert rover.accept(host.seal(MsgType.COMMAND, 2.0, GO), 2.0) is not None  # undisturbed
    assert rover.accept(host.seal(MsgType.STOP, 2.1), 2.1) is not None  # the session ends
    # a second host's handshake, pending, while the replay goes on: it opens all the same
    hello = rover.accept(other.hello(2.2), 2.2)
    assert hello is not None
    welcome = rover.reply
    for k in range(1000):
        assert rover.accept(captured, 2.3 + k * 1e-4) is None  # still refused after the STOP
    assert rover.counts["replayed"] == 2000 and welcome is not None
    assert other.accept(welcome, 2.4) is not None
    assert rover.accept(other.seal(MsgType.RESET, 2.5, 4), 2.5) is not None
    assert rover.session.id == other.session.id
    assert rover.accept(captured, 2.6) is None and rover.counts["replayed"] == 2001


def test_a_second_host_is_refused_as_busy_until_the_first_stops_or_falls_silent():
    from zoe_env.hardware.protocol import SESSION_IDLE

    first, rover = _pair(KEY)
    assert rover.accept(first.seal(MsgType.RESET, 1.0, 0), 1.0) is not None
    second = LinkEnd("host", KEY, max_age=1e9)
    assert rover.accept(second.hello(1.1), 1.1) is None and rover.counts["busy"] == 1
    busy = rover.reply
    assert busy is not None and HEADER.unpack_from(busy)[2] == MsgType.BUSY
    msg = second.accept(busy, 1.2)
    assert msg is not None and msg.type == MsgType.BUSY and second.session is None
    assert first.accept(busy, 1.2) is None  # a BUSY to another HELLO is nobody else's
    assert rover.accept(first.seal(MsgType.COMMAND, 1.3, GO), 1.3) is not None  # undisturbed
    # silence for SESSION_IDLE frees the rover; the first session still works until another opens
    t = 1.3 + SESSION_IDLE + 0.01
    assert rover.accept(second.hello(t), t) is not None and rover.reply is not None
    assert second.accept(rover.reply, t) is not None
    assert rover.accept(first.seal(MsgType.COMMAND, t, GO), t) is not None  # the first speaks again
    # so the second's first datagram is refused, and its handshake spent: the first holds the rover
    assert rover.accept(second.seal(MsgType.RESET, t, 1), t + 0.01) is None
    assert rover.counts["busy"] == 2 and rover.session.id == first.session.id
    assert rover.accept(first.seal(MsgType.STOP, t + 0.1), t + 0.1) is not None  # the first ends
    assert rover.accept(second.reseal(t + 0.2), t + 0.2) is None  # the spent handshake opens nothing
    second.restart()  # a new handshake does
    assert rover.accept(second.hello(t + 0.3), t + 0.3) is not None
    assert second.accept(rover.reply, t + 0.3) is not None
    assert rover.accept(second.seal(MsgType.RESET, t + 0.4, 1), t + 0.4) is not None
    assert rover.session.id == second.session.id
    assert rover.accept(first.seal(MsgType.COMMAND, t + 0.3, GO), t + 0.3) is None  # the first is out
    assert rover.last_refusal == "session"


def test_a_retransmission_has_the_same_counter_and_acts_once():
    host, rover = _pair(KEY)
    data = host.seal(MsgType.COMMAND, 1.0, GO)
    again = host.reseal(1.05)
    assert again != data and HEADER.unpack_from(again)[6] == HEADER.unpack_from(data)[6] == host.sent
    assert rover.accept(again, 1.06) is not None  # the first copy was lost
    assert rover.accept(data, 1.07) is None and rover.last_refusal == "duplicate"


def test_extreme_counters_and_stamps_are_refused_without_ending_the_session():
    """A key holder's datagram with counter 2**64 - 1 (or a stamp far ahead) is refused; the
    session goes on with the next honest counter."""
    host, rover = LinkEnd("host", KEY), LinkEnd("rover", KEY)
    _open(host, rover, 10.0)
    sid, key = rover._pending[next(iter(rover._pending))].session.id, None
    assert rover.accept(host.seal(MsgType.RESET, 10.0, 0), 10.0) is not None
    key = host.session.send_key
    for counter in (2**64 - 1, 2**63, host.sent + MAX_COUNTER_GAP + 1):
        data = encode(MsgType.COMMAND, Direction.HOST_TO_ROVER, sid, counter, 10.1, GO, key)
        assert rover.accept(data, 10.1) is None and rover.last_refusal == "counter_jump"
    for stamp in (1e300, 10.1 + 3600.0):
        data = encode(MsgType.COMMAND, Direction.HOST_TO_ROVER, sid, host.sent + 5, stamp, GO, key)
        assert rover.accept(data, 10.1) is None and rover.last_refusal == "future"
    data = encode(MsgType.COMMAND, Direction.HOST_TO_ROVER, sid, host.sent + 5, -1e300, GO, key)
    assert rover.accept(data, 10.1) is None and rover.last_refusal == "stale"
    assert rover.accept(host.seal(MsgType.COMMAND, 10.2, GO), 10.2) is not None
    assert rover.accept(host.seal(MsgType.COMMAND, 10.25, GO), 10.25) is not None
    c = rover.counts
    assert (c["counter_jump"], c["future"], c["stale"]) == (3, 2, 1)


def test_a_rover_on_another_clock_is_driven_all_the_same():
    """Two machines' monotonic clocks differ by anything: the rover stamps its answers with its own
    clock, and each end learns the other's offset from the handshake."""
    for skew in (3600.0, -3600.0, 1e6):
        host, rover = LinkEnd("host", KEY), LinkEnd("rover", KEY)
        t = 100.0
        assert rover.accept(host.hello(t), t + skew + 0.01) is not None
        assert host.accept(rover.reply, t + 0.02) is not None
        for _ in range(20):
            t += 0.05
            assert rover.accept(host.seal(MsgType.COMMAND, t, GO), t + skew + 0.01) is not None, skew
            assert host.accept(rover.seal(MsgType.STATE, t + skew + 0.02, STATE), t + 0.03) is not None, skew
        assert host.rejected() == rover.rejected() == 0


def test_hellos_replayed_from_one_address_never_push_out_another_addresss_handshake():
    """After a restart every HELLO recorded before is valid again: a flood of 1,000 of them from
    one address replaces only that address's own pending handshake."""
    recorded = [LinkEnd("host", KEY).hello(0.0) for _ in range(1000)]
    host, rover = LinkEnd("host", KEY), LinkEnd("rover", KEY)
    assert rover.accept(host.hello(1.0), 1.0, ("10.0.0.2", 5000)) is not None
    assert host.accept(rover.reply, 1.0) is not None
    for data in recorded:
        assert rover.accept(data, 1.1, ("10.0.0.66", 6666)) is not None  # answered, pending
    assert len(rover._pending) == 2
    assert rover.accept(host.seal(MsgType.RESET, 1.2, 0), 1.2, ("10.0.0.2", 5000)) is not None
    assert rover.session.id == host.session.id


def test_a_handshake_refused_busy_or_recorded_long_ago_opens_nothing_when_replayed():
    first, rover = _pair(KEY)
    assert rover.accept(first.seal(MsgType.STOP, 1.0), 1.0) is not None  # free
    late = LinkEnd("host", KEY, max_age=1e9)
    hello = late.hello(1.1)
    assert rover.accept(hello, 1.1) is not None and late.accept(rover.reply, 1.1) is not None
    assert rover.accept(first.seal(MsgType.RESET, 1.2, 0), 1.2) is not None  # the first is back
    reset = late.seal(MsgType.RESET, 1.3, 0)
    assert rover.accept(reset, 1.3) is None and rover.last_refusal == "busy"  # the race is lost
    busy = late.accept(rover.reply, 1.3)  # and the loser is told
    assert busy is not None and busy.type == MsgType.BUSY
    assert rover.accept(first.seal(MsgType.STOP, 1.4), 1.4) is not None  # free again
    assert rover.accept(hello, 1.5) is None and rover.last_refusal == "replayed"  # spent
    assert rover.accept(reset, 1.5) is None and rover.last_refusal == "session"
    # a handshake whose first datagram never reached the rover, replayed two epochs later
    gone = LinkEnd("host", KEY, max_age=1e9)
    hello = gone.hello(2.0)
    assert rover.accept(hello, 2.0) is not None and gone.accept(rover.reply, 2.0) is not None
    captured = gone.seal(MsgType.RESET, 2.1, 0)  # recorded on the way, lost before the rover
    later = 2.0 + 2 * HANDSHAKE_EPOCH + 1.0
    assert rover.accept(hello, later) is not None  # a new pending session, of another id
    assert rover.accept(captured, later) is None and rover.last_refusal == "session"
    assert rover.session.id == first.session.id


def test_a_stamp_far_ahead_is_refused_and_a_clock_that_really_moved_is_learned_again():
    """One datagram stamped far ahead acts on nothing; a sender whose datagrams keep arriving that
    much earlier than predicted (its clock, or its path, changed) is learned again after a few."""
    from zoe_env.hardware.protocol import RELEARN_AFTER

    host, rover = _pair_at(KEY, 10.0)
    sid, key = host.session.id, host.session.send_key

    def hold(counter: int, stamp: float) -> bytes:
        return encode(MsgType.HOLD, Direction.HOST_TO_ROVER, sid, counter, stamp, None, key)

    assert rover.accept(hold(2, 10.1 + 5.0), 10.1) is None and rover.last_refusal == "future"
    assert rover.accept(hold(3, 10.15), 10.15) is not None  # the honest clock goes on
    for k in range(RELEARN_AFTER - 1):  # the sender's clock jumps 5 s for good
        assert rover.accept(hold(4 + k, 10.2 + 5.0 + k * 0.05), 10.2 + k * 0.05) is None
        assert rover.last_refusal == "future"
    n = 4 + RELEARN_AFTER - 1
    assert rover.accept(hold(n, 10.3 + 5.0), 10.3) is not None  # learned again
    assert rover.accept(hold(n + 1, 10.35 + 5.0), 10.35) is not None
    assert rover.accept(hold(n + 2, 10.4), 10.4) is None and rover.last_refusal == "stale"  # the old clock
    # and a HELLO copy claiming a fast path does not move the handshake's clock either
    other, rover2 = LinkEnd("host", KEY), LinkEnd("rover", KEY)
    hello = other.hello(20.0)
    assert rover2.accept(hello, 20.0) is not None
    forged = encode(
        MsgType.HELLO, Direction.HOST_TO_ROVER, 0, 0, 1e9, hello[HEADER.size : HEADER.size + 16], hmac_of(KEY)
    )
    assert rover2.accept(forged, 20.0) is not None  # a copy stamped far ahead: answered, not believed
    assert other.accept(rover2.reply, 20.0) is not None
    assert rover2.accept(other.seal(MsgType.RESET, 20.1, 0), 20.1) is not None


def test_a_welcome_held_up_a_second_costs_a_few_states_not_the_session():
    """The host learns the rover's clock from the WELCOME; one held up a second (a radio waking)
    makes the fast states after it look early until the host learns again."""
    from zoe_env.hardware.protocol import RELEARN_AFTER

    host, rover = LinkEnd("host", KEY), LinkEnd("rover", KEY)
    assert rover.accept(host.hello(0.0), 0.0) is not None
    assert host.accept(rover.reply, 1.0) is not None  # sent at 0.0, received a second later
    assert rover.accept(host.seal(MsgType.RESET, 1.0, 0), 1.0) is not None
    got = [host.accept(rover.seal(MsgType.STATE, 1.0 + 0.05 * k, STATE), 1.0 + 0.05 * k) for k in range(10)]
    assert [m is None for m in got] == [True] * (RELEARN_AFTER - 1) + [False] * (11 - RELEARN_AFTER)
    assert host.counts["future"] == RELEARN_AFTER - 1


def _pair_at(key: bytes | None, t: float) -> tuple[LinkEnd, LinkEnd]:
    host, rover = LinkEnd("host", key), LinkEnd("rover", key)
    _open(host, rover, t)
    assert rover.accept(host.seal(MsgType.RESET, t, 0), t) is not None
    return host, rover


# -- keys ------------------------------------------------------------------------------


def test_one_key_loader_takes_hex_or_base64_text_with_whitespace_and_refuses_the_rest(tmp_path):
    import base64

    raw = KEY
    (tmp_path / "hex").write_text(raw.hex() + "\n")
    (tmp_path / "b64").write_text("  " + base64.b64encode(raw).decode() + "\r\n")
    assert load_key(tmp_path / "hex") == raw == load_key(tmp_path / "b64")
    (tmp_path / "short").write_text("00112233445566778899aabbccdd\n")  # 14 bytes
    with pytest.raises(ValueError, match="14 bytes is too short; at least 16"):
        load_key(tmp_path / "short")
    (tmp_path / "binary").write_bytes(b"\x80\x81" * 16)
    with pytest.raises(ValueError, match="not text"):
        load_key(tmp_path / "binary")
    (tmp_path / "junk").write_text("not a key at all!\n")
    with pytest.raises(ValueError, match="neither hex nor canonical base64"):
        load_key(tmp_path / "junk")
    (tmp_path / "empty").write_text("\n")
    with pytest.raises(ValueError, match="empty"):
        load_key(tmp_path / "empty")
    made = generate_key(tmp_path / "new")
    assert load_key(tmp_path / "new") == made and (tmp_path / "new").stat().st_mode & 0o077 == 0
    with pytest.raises(FileExistsError):
        generate_key(tmp_path / "new")
    with pytest.raises(ValueError, match="too short"):
        LinkEnd("host", b"short")


def test_keys_people_have_are_read_and_passphrases_and_patterns_refused(tmp_path):
    import base64
    import secrets

    raw = secrets.token_bytes(48)
    hexed = raw.hex()
    (tmp_path / "xxd").write_text(hexed[:60] + "\n" + hexed[60:] + "\n")  # `xxd -p`: 30 bytes a line
    wrapped = base64.b64encode(raw).decode()
    (tmp_path / "b64").write_text(wrapped[:40] + "\n" + wrapped[40:] + "\n")  # `base64 -w 40`
    (tmp_path / "upper").write_text(hexed.upper())
    (tmp_path / "spaced").write_text(" ".join(hexed[i : i + 4] for i in range(0, len(hexed), 4)))
    (tmp_path / "bom").write_bytes(b"\xef\xbb\xbf" + hexed.encode() + b"\r\n")  # Notepad's UTF-8
    for name in ("xxd", "b64", "upper", "spaced", "bom"):
        assert load_key(tmp_path / name) == raw, name
    refused = {
        "passphrase": ("correcthorsebatterystaplezoerover\n", "passphrase"),
        "words": ("correct horse battery staple zoe\n", "passphrase"),
        "zero": ("00" * 32 + "\n", "not random"),
        "pattern": ("deadbeef" * 8 + "\n", "not random"),
        "b64zero": (base64.b64encode(bytes(32)).decode(), "not random"),
        "unpadded": (base64.b64encode(raw[:32]).decode().rstrip("="), "neither hex nor canonical base64"),
        "digits": ("correcthorsebatterystaple2024zoe\n", "passphrase"),  # canonical base64 of 24 bytes
        "repeated": ("Password1234Password1234\n", "pattern"),
        "repeated_hex": ("0123456789abcdef" * 4 + "\n", "pattern"),
        "counting": (bytes(range(32)).hex() + "\n", "pattern"),
        "counting_by_17": ("00112233445566778899aabbccddeeff\n", "pattern"),
        "block_twice": (secrets.token_bytes(16).hex() * 2 + "\n", "pattern"),
    }
    for name, (text, reason) in refused.items():
        (tmp_path / name).write_text(text)
        with pytest.raises(ValueError, match=reason) as err:
            load_key(tmp_path / name)
        assert "zoe keygen" in str(err.value), name  # and it says what was expected


# -- safety --------------------------------------------------------------------------


def test_watchdog_with_an_injected_clock():
    w = Watchdog(timeout=0.25)
    assert not w.check(0.0)  # stopped until the first command
    w.feed(1.0)
    assert w.check(1.0 + 0.9 * 0.25)  # still moving at 0.9x the timeout
    assert not w.check(1.0 + 1.1 * 0.25)  # stopped at 1.1x
    assert not w.check(1.0 + 0.1)  # and stays stopped: the old command is never resumed
    w.feed(2.0)  # a fresh command
    assert w.check(2.01) and w.trips == 1


def test_hundred_thousand_random_commands_stay_within_limits():
    lim = CommandLimiter()
    rng = np.random.default_rng(0)
    prev = np.zeros(4)
    dt = 0.05
    for k in range(100_000):
        raw = rng.normal(0.0, 10.0, 4)
        if k % 97 == 0:
            raw[k % 4] = np.nan
        if k % 101 == 0:
            raw[(k + 1) % 4] = np.inf
        out = np.array(lim(raw.tolist(), dt))
        assert np.all(np.isfinite(out))
        assert np.all(np.abs(out) <= lim.rate_limit + 1e-12)
        assert np.all(np.abs(out - prev) <= lim.accel_limit * dt + RATE_SLACK)
        prev = out
    assert lim.rejected > 0
