"""The Zoë wire protocol, version 3: UDP datagrams bound to one link session (``docs/protocol.md``).

Pure Python (struct, zlib, hmac, secrets). Every datagram is::

    header   magic "ZO" | version u8 | type u8 | flags u8 | direction u8 | session u64 | counter u64 |
             stamp f64 | length u16                                                        (32 bytes)
    payload  ``length`` bytes, by type
    mac      only when flags bit 0 is set: HMAC-SHA256 (32 bytes) of header + payload
    crc      CRC-32 (zlib) u32 of everything before it

A session starts with a handshake: the host sends HELLO with a fresh nonce, the rover answers
WELCOME with the host's nonce and one of its own, derived from the host's and a secret of the
rover's boot (so every copy of one HELLO gets the same WELCOME), or BUSY while another host's
session is live. Both ends derive the session's id and, with a shared key, one key per direction
from the key and both nonces; every later datagram carries the session id, the sender's
direction and a counter that rises by one per datagram in that direction, all inside the MAC. A
datagram of another session, of the other direction, or with a counter not above the last one
accepted never acts; a HELLO whose nonce already opened a session opens nothing.
:class:`LinkEnd` is either end's gate: it makes and checks datagrams and counts every outcome.
"""

from __future__ import annotations

import base64
import binascii
import hashlib
import hmac
import math
import os
import secrets
import struct
import zlib
from collections import Counter, OrderedDict
from dataclasses import dataclass
from enum import IntEnum
from pathlib import Path

from zoe_env.interface import STATE_SIZE, RoverState

__all__ = [
    "HEADER",
    "MAGIC",
    "MAX_COUNTER_GAP",
    "REFUSALS",
    "SESSION_IDLE",
    "VERSION",
    "Command",
    "Direction",
    "LinkEnd",
    "Message",
    "MsgType",
    "Pacing",
    "ProtocolError",
    "State",
    "generate_key",
    "load_key",
]

MAGIC = b"ZO"
VERSION = 3
HEADER = struct.Struct("<2sBBBBQQdH")  # 32 bytes
MAC_SIZE = 32
CRC = struct.Struct("<I")
FLAG_SIGNED = 0x01
MAX_DATAGRAM = 512
NONCE_SIZE = 16
MIN_KEY_BYTES = 16
# A counter more than this far above the last one accepted is refused (``counter_jump``): 2**24
# datagrams is days of a 20 Hz link lost, and a counter near 2**64 would end the session (every
# later one would be ``out_of_order``).
MAX_COUNTER_GAP = 2**24
# The rover keeps one pending handshake (a HELLO answered, no datagram of it yet) per source
# address, at most this many in all, the oldest dropped first: a flood of HELLOs from one address
# replaces only that address's own.
MAX_PENDING = 64
# The rover's nonce for a HELLO follows from the nonce, a secret of its boot and the epoch of its
# clock (s): every copy of a HELLO within an epoch gets the same WELCOME, and a HELLO and first
# datagram recorded in an earlier epoch make another session than they did then. A pending
# handshake lives two epochs at most.
HANDSHAKE_EPOCH = 30.0
# A live session that sent nothing for this long (s, the rover's wall clock) no longer holds the
# rover: another host's HELLO is answered. Assumed: eight watchdog timeouts, so the wheels have
# long stopped (in realtime) and a host that only stalls for a second keeps its rover.
SESSION_IDLE = 2.0
# A sender whose datagrams arrive more than max_age earlier than its clock offset predicts is
# refused (``future``) until this many in a row do: then its offset is learned again. One datagram
# stamped far ahead acts on nothing; a path or clock that really changed (a first datagram held up
# by a radio waking, say) costs a few datagrams, not the session.
RELEARN_AFTER = 3


class MsgType(IntEnum):
    """Message types."""

    STATE = 1  # rover -> host: the rover's readings and estimates
    COMMAND = 2  # host -> rover: four wheel rates and the arm flag
    STOP = 3  # host -> rover: stop now and disarm
    RESET = 4  # host -> emulator: start a new episode (a real rover ignores the seed)
    HELLO = 5  # host -> rover: open a session (the host's nonce)
    WELCOME = 6  # rover -> host: the session (the host's nonce echoed, the rover's)
    HOLD = 7  # host -> rover: a control tick without a fresh command (the host stalls)
    BUSY = 8  # rover -> host: the answer to a HELLO while another host's session is live


class Pacing(IntEnum):
    """How the rover's time runs, told in its WELCOME; the host paces its steps by it."""

    LOCKSTEP = 1  # one control period per host tick (COMMAND or HOLD), one STATE in answer
    REALTIME = 2  # the rover's clock: a STATE every control period, whatever the host sends


class Direction(IntEnum):
    """Which way a datagram goes; it is inside the MAC, and each way has its own key."""

    HOST_TO_ROVER = 1
    ROVER_TO_HOST = 2


_TO_ROVER = {MsgType.COMMAND, MsgType.STOP, MsgType.RESET, MsgType.HELLO, MsgType.HOLD}
# STATE: the rover's sensor fields and pose estimate (zoe_env.interface.STATE_FIELDS, f64 each,
# paper frame, SI units), then armed u8, watchdog_tripped u8, watchdog trips u32 (this episode)
# and ack u64: the counter of the last host datagram the rover acted on, so that the host knows
# which state answers which tick
_STATE = struct.Struct(f"<{STATE_SIZE}dBBIQ")
_COMMAND = struct.Struct("<4dB")  # wheel rates FL FR RL RR (rad/s), arm u8
_RESET = struct.Struct("<q")  # seed
_PAYLOAD_SIZE = {
    MsgType.STATE: _STATE.size,
    MsgType.COMMAND: _COMMAND.size,
    MsgType.STOP: 0,
    MsgType.RESET: _RESET.size,
    MsgType.HELLO: NONCE_SIZE,
    MsgType.WELCOME: 2 * NONCE_SIZE + 1,  # host nonce, rover nonce, pacing u8
    MsgType.HOLD: 0,
    MsgType.BUSY: NONCE_SIZE,  # host nonce
}


class ProtocolError(ValueError):
    """A datagram that is not a valid message; ``reason`` is a short counter key."""

    def __init__(self, reason: str, detail: str = "") -> None:
        super().__init__(f"{reason}: {detail}" if detail else reason)
        self.reason = reason


_KEY_HELP = (
    f"a key file holds >= {MIN_KEY_BYTES} random bytes as hex (zoe keygen, xxd -p, openssl rand -hex 32) "
    "or base64 (openssl rand -base64 32, base64), line breaks allowed"
)


def load_key(path: str | Path) -> bytes:
    """Return the shared key of a key file: hex or base64 text of >= 16 random bytes.

    Whitespace anywhere is ignored, so ``xxd -p`` output and wrapped base64 read as one line, and
    so is a UTF-8 byte-order mark (an editor's). Both ends of a link read their key with this
    function (``zoe emulate --key-file``, ``ZoeHardwareEnv(key=load_key(...))``). Raises
    ValueError saying what the file holds instead and what was expected: binary data; a passphrase
    (letters only, or base64 text without both upper- and lower-case letters, which random base64
    of 16 bytes or more lacks with a probability below 1e-4); base64 that is not in its canonical
    form; a short key; a key that is not random (fewer distinct byte values than half its length,
    a repeated block, or bytes in arithmetic progression). A passphrase that happens to be
    canonical mixed-case base64 cannot be told from a key: make keys with ``zoe keygen``.
    """
    try:
        text = Path(path).read_bytes().removeprefix(b"\xef\xbb\xbf").decode("ascii")
    except UnicodeDecodeError:
        raise ValueError(f"key file {path}: not text; {_KEY_HELP}") from None
    compact = "".join(text.split())
    if not compact:
        raise ValueError(f"key file {path} is empty; {_KEY_HELP}")
    as_base64 = not (_is_hex(compact) and len(compact) % 2 == 0)
    if not as_base64:
        key = bytes.fromhex(compact)
    elif compact.isalpha():
        raise ValueError(f"key file {path}: letters only, a passphrase, not a key; {_KEY_HELP}")
    else:
        try:
            key = base64.b64decode(compact, validate=True)
        except (binascii.Error, ValueError):
            key = b""
        if not key or base64.b64encode(key).decode("ascii") != compact:
            raise ValueError(f"key file {path}: neither hex nor canonical base64 text; {_KEY_HELP}")
    if len(key) < MIN_KEY_BYTES:
        raise ValueError(
            f"key file {path}: a key of {len(key)} bytes is too short; at least {MIN_KEY_BYTES} are needed"
        )
    if len(set(key)) < len(key) // 2 or _patterned(key):
        raise ValueError(
            f"key file {path}: a key of {len(key)} bytes ({len(set(key))} distinct byte values) with a "
            f"pattern is not random (all zero, a repeated block, or a counting sequence); {_KEY_HELP}"
        )
    if as_base64 and not (any(c.isupper() for c in compact) and any(c.islower() for c in compact)):
        raise ValueError(
            f"key file {path}: base64 without both upper- and lower-case letters reads as a "
            f"passphrase, not a key; {_KEY_HELP}"
        )
    return key


def _is_hex(text: str) -> bool:
    return all(c in "0123456789abcdefABCDEF" for c in text)


def _patterned(key: bytes) -> bool:
    """Return True for a key that repeats a shorter block or whose bytes step by a constant."""
    n = len(key)
    if any(n % p == 0 and key == key[:p] * (n // p) for p in range(1, n // 2 + 1)):
        return True
    steps = {(key[i + 1] - key[i]) % 256 for i in range(n - 1)}
    return len(steps) == 1


def generate_key(path: str | Path, nbytes: int = 32) -> bytes:
    """Write a new random key to a new file ``path`` (mode 0600) as hex text and a newline; return it."""
    if nbytes < MIN_KEY_BYTES:
        raise ValueError(f"a key of {nbytes} bytes is too short; at least {MIN_KEY_BYTES} are needed")
    key = secrets.token_bytes(nbytes)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w", encoding="ascii") as fh:
        fh.write(key.hex() + "\n")
    return key


@dataclass(frozen=True)
class State:
    """The rover's reading (its sensors and estimates, as the observation needs them) and its status.

    ``ack`` is the counter of the last host datagram the rover acted on (0: none yet this session);
    ``watchdog_trips`` counts the watchdog's trips this episode, so a trip between two states is
    seen even when the watchdog was fed again before the next one.
    """

    rover: RoverState
    armed: bool
    watchdog_tripped: bool
    ack: int = 0
    watchdog_trips: int = 0

    def pack(self) -> bytes:
        """Return the payload bytes."""
        return _STATE.pack(
            *self.rover.values(), self.armed, self.watchdog_tripped, self.watchdog_trips, self.ack
        )

    @classmethod
    def unpack(cls, payload: bytes) -> State:
        """Return the state of a payload."""
        v = _STATE.unpack(payload)
        n = STATE_SIZE
        return cls(RoverState.from_values(v[:n]), bool(v[n]), bool(v[n + 1]), int(v[n + 3]), int(v[n + 2]))


@dataclass(frozen=True)
class Command:
    """Four wheel rates (rad/s) FL FR RL RR, and whether the rover is armed."""

    wheel_rates: tuple[float, float, float, float]
    arm: bool

    def pack(self) -> bytes:
        """Return the payload bytes."""
        return _COMMAND.pack(*self.wheel_rates, self.arm)

    @classmethod
    def unpack(cls, payload: bytes) -> Command:
        """Return the command of a payload."""
        v = _COMMAND.unpack(payload)
        return cls((v[0], v[1], v[2], v[3]), bool(v[4]))


Body = State | Command | int | bytes | None


@dataclass(frozen=True)
class Message:
    """A decoded, accepted datagram."""

    type: MsgType
    session: int
    counter: int
    stamp: float  # the sender's monotonic clock (s)
    body: Body  # int: the RESET seed; bytes: a handshake's nonces (and a WELCOME's pacing byte)


def _payload(msg_type: MsgType, body: Body) -> bytes:
    if msg_type == MsgType.STATE:
        assert isinstance(body, State)
        return body.pack()
    if msg_type == MsgType.COMMAND:
        assert isinstance(body, Command)
        if not all(math.isfinite(w) for w in body.wheel_rates):
            raise ProtocolError("non_finite", "a command with NaN or inf is never sent")
        return body.pack()
    if msg_type == MsgType.RESET:
        return _RESET.pack(body if isinstance(body, int) else 0)
    if msg_type in (MsgType.HELLO, MsgType.WELCOME, MsgType.BUSY):
        assert isinstance(body, bytes) and len(body) == _PAYLOAD_SIZE[msg_type]
        return body
    return b""


def encode(
    msg_type: MsgType,
    direction: Direction,
    session: int,
    counter: int,
    stamp: float,
    body: Body = None,
    key: bytes | None = None,
) -> bytes:
    """Return the datagram of one message; with ``key`` it carries an HMAC-SHA256 made with it."""
    payload = _payload(msg_type, body)
    flags = FLAG_SIGNED if key is not None else 0
    data = HEADER.pack(
        MAGIC, VERSION, int(msg_type), flags, int(direction), session, counter, stamp, len(payload)
    )
    data += payload
    if key is not None:
        data += hmac.new(key, data, hashlib.sha256).digest()
    return data + CRC.pack(zlib.crc32(data))


def _parse(data: bytes) -> tuple[MsgType, int, Direction, int, int, float, bytes, bytes, bytes]:
    """Check a datagram's frame; return its type, flags, direction, session, counter, stamp, signed part,
    payload and MAC."""
    if len(data) < HEADER.size + CRC.size:
        raise ProtocolError("short", f"{len(data)} bytes")
    if len(data) > MAX_DATAGRAM:
        raise ProtocolError("long", f"{len(data)} bytes")
    body, (crc,) = data[: -CRC.size], CRC.unpack(data[-CRC.size :])
    if zlib.crc32(body) != crc:
        raise ProtocolError("crc")
    magic, version, mtype, flags, direction, session, counter, stamp, length = HEADER.unpack_from(body)
    if magic != MAGIC:
        raise ProtocolError("magic")
    if version != VERSION:
        raise ProtocolError("version", f"{version}, expected {VERSION}")
    try:
        msg_type, way = MsgType(mtype), Direction(direction)
    except ValueError:
        raise ProtocolError("type", f"type {mtype}, direction {direction}") from None
    if (msg_type in _TO_ROVER) != (way == Direction.HOST_TO_ROVER):
        raise ProtocolError("type", f"a {msg_type.name} never goes {way.name}")
    mac_size = MAC_SIZE if flags & FLAG_SIGNED else 0
    if length != _PAYLOAD_SIZE[msg_type] or len(body) != HEADER.size + length + mac_size:
        raise ProtocolError("length", f"{len(body)} bytes for a {msg_type.name}")
    if not math.isfinite(stamp):
        raise ProtocolError("stamp")
    signed = body[: HEADER.size + length]
    return (
        msg_type,
        flags,
        way,
        session,
        counter,
        stamp,
        signed,
        body[HEADER.size : HEADER.size + length],
        body[HEADER.size + length :],
    )


def _body(msg_type: MsgType, payload: bytes) -> Body:
    if msg_type == MsgType.STATE:
        state = State.unpack(payload)
        if not all(math.isfinite(v) for v in state.rover.values()):
            raise ProtocolError("non_finite")
        return state
    if msg_type == MsgType.COMMAND:
        command = Command.unpack(payload)
        if not all(math.isfinite(w) for w in command.wheel_rates):
            raise ProtocolError("non_finite")
        return command
    if msg_type == MsgType.RESET:
        return int(_RESET.unpack(payload)[0])
    if msg_type in (MsgType.HELLO, MsgType.WELCOME, MsgType.BUSY):
        return bytes(payload)
    return None


@dataclass(frozen=True)
class _Session:
    """One link session: its id and each direction's key (None on a link without a key)."""

    id: int
    send_key: bytes | None
    recv_key: bytes | None


def _derive(key: bytes | None, host_nonce: bytes, rover_nonce: bytes, role: Direction) -> _Session:
    """Return the session both nonces make; ``role`` is the deriving end's own sending direction."""
    nonces = host_nonce + rover_nonce
    base = key if key is not None else b"zoe-env unauthenticated"
    sid = int.from_bytes(
        hmac.new(base, b"zoe-env session id" + nonces, hashlib.sha256).digest()[:8], "little"
    )
    if key is None:
        return _Session(sid, None, None)

    def k(way: Direction) -> bytes:  # an HMAC-based key derivation, one key per direction
        return hmac.new(key, b"zoe-env session key" + bytes([int(way)]) + nonces, hashlib.sha256).digest()

    other = Direction.ROVER_TO_HOST if role == Direction.HOST_TO_ROVER else Direction.HOST_TO_ROVER
    return _Session(sid, k(role), k(other))


@dataclass
class _Pending:
    """A handshake the rover answered: the session its WELCOME names, the HELLO's nonce, where
    it came from, when, and the clock offset of its first copy (the session's staleness starts
    from it)."""

    session: _Session
    nonce: bytes
    welcome: bytes  # the WELCOME's payload
    offset: float
    source: object
    created: float


# The reasons a well-formed datagram is refused (LinkEnd.accept), besides ``malformed_<reason>``
REFUSALS = (
    "session",
    "direction",
    "auth",
    "duplicate",
    "out_of_order",
    "counter_jump",
    "stale",
    "future",
    "replayed",
    "busy",
)


class LinkEnd:
    """One end of a link (``role``: "host" or "rover"): it makes and checks datagrams of its session.

    With ``key`` every datagram is signed and a datagram without a valid MAC is refused. The host
    opens a session with :meth:`hello` and :meth:`accept` of the rover's WELCOME. The rover
    answers each HELLO in :meth:`accept`, leaving the datagram to send back in :attr:`reply`: the
    same WELCOME for every copy of one HELLO (its session pending), or BUSY while another
    session holds the rover (live, not ended by STOP, and heard from within ``idle`` seconds). It
    takes a pending session at its first valid datagram, keeping the old one until then. A HELLO
    whose nonce already opened a session this boot is refused (``replayed``) and answered with
    nothing. ``counts`` holds every outcome of :meth:`accept`; ``counts["received"]`` equals the
    sum of the others; :attr:`last_refusal` is the reason of the last refused datagram.

    A datagram is refused as ``session`` (not of the session under way or a pending one, or no
    session yet), ``direction`` (going the other way: reflected), ``auth`` (a MAC that does not
    verify, or an unsigned datagram on a keyed link), ``duplicate`` (the counter already
    accepted), ``out_of_order`` (below it), ``counter_jump`` (more than :data:`MAX_COUNTER_GAP`
    above it), ``stale`` (more than ``max_age`` seconds later than the fastest of its sender),
    ``future`` (stamped more than ``max_age`` ahead of the sender's clock as learned),
    ``replayed``, ``busy``, or ``malformed_<reason>``.
    """

    def __init__(
        self,
        role: str,
        key: bytes | None = None,
        max_age: float = 0.5,
        pacing: Pacing = Pacing.LOCKSTEP,
        idle: float = SESSION_IDLE,
    ) -> None:
        if role not in ("host", "rover"):
            raise ValueError(f"role must be 'host' or 'rover', got {role!r}")
        if key is not None and len(key) < MIN_KEY_BYTES:
            raise ValueError(f"a key of {len(key)} bytes is too short; at least {MIN_KEY_BYTES} (load_key)")
        self.role = role
        self.key = key
        self.max_age = max_age
        self.pacing = Pacing(pacing)  # the rover's own; the host's is the rover's, from its WELCOME
        self.idle = idle
        self.sending = Direction.HOST_TO_ROVER if role == "host" else Direction.ROVER_TO_HOST
        self.receiving = Direction.ROVER_TO_HOST if role == "host" else Direction.HOST_TO_ROVER
        self.counts: Counter[str] = Counter()
        self.resent = 0  # datagrams sent again by reseal(), every session
        self.last_refusal: str | None = None
        self.reply: bytes | None = None  # the rover's answer to the last datagram, to its sender
        self._handshake_key = (
            None if key is None else hmac.new(key, b"zoe-env handshake", hashlib.sha256).digest()
        )
        self.session: _Session | None = None
        self.released = False  # the live session ended by STOP (rover)
        self._secret = secrets.token_bytes(32)  # this boot's: the rover's nonces follow from it
        self._pending: OrderedDict[int, _Pending] = OrderedDict()
        self._used: set[bytes] = set()  # host nonces whose sessions went live (rover)
        self._heard = -math.inf  # when the live session's last datagram was accepted (rover)
        self._hello_nonce: bytes | None = None
        self._session_nonce: bytes | None = None  # the HELLO nonce of the session under way (host)
        self._counter = 0
        self._sealed: tuple[MsgType, Body] | None = None
        self._last = -1
        self._offset: float | None = None
        self._ahead = 0  # datagrams in a row refused as ``future``

    # -- sessions ----------------------------------------------------------------

    def hello(self, stamp: float) -> bytes:
        """Return a HELLO that opens a new session (host only); resending it resends the same nonce."""
        if self.role != "host":
            raise RuntimeError("only the host opens a session")
        if self._hello_nonce is None:
            self._hello_nonce = secrets.token_bytes(NONCE_SIZE)
        return encode(MsgType.HELLO, self.sending, 0, 0, stamp, self._hello_nonce, self._handshake_key)

    def restart(self) -> None:
        """Forget the session under way: the next :meth:`hello` opens a new one (host only)."""
        self.session, self._hello_nonce, self._sealed, self._session_nonce = None, None, None, None

    def busy(self, now: float) -> bool:
        """Return True while a live session holds the rover at ``now`` (rover)."""
        return self.session is not None and not self.released and now - self._heard <= self.idle

    def welcome(self, hello: Message, stamp: float) -> bytes:
        """Return the WELCOME that answers an accepted HELLO (rover only): the same for every copy."""
        if self.role != "rover" or hello.type != MsgType.HELLO or not isinstance(hello.body, bytes):
            raise RuntimeError("the rover answers a HELLO")
        pending = next((p for p in reversed(self._pending.values()) if p.nonce == hello.body), None)
        if pending is None:
            raise RuntimeError("this HELLO has no pending session: it was refused, or its session opened")
        return encode(
            MsgType.WELCOME, self.sending, pending.session.id, 0, stamp, pending.welcome, self._handshake_key
        )

    def _busy_reply(self, nonce: bytes, now: float) -> None:
        self.reply = encode(MsgType.BUSY, self.sending, 0, 0, now, nonce, self._handshake_key)

    def _answer_hello(self, nonce: bytes, offset: float, now: float, source: object) -> None:
        """Answer a verified HELLO (rover): WELCOME (stamped with the rover's clock) or BUSY."""
        if nonce in self._used:
            raise ProtocolError("replayed", "this HELLO's session has opened before")
        if self.busy(now):
            self._busy_reply(nonce, now)
            raise ProtocolError("busy", "another host's session is live")
        for sid in [k for k, p in self._pending.items() if now - p.created > 2 * HANDSHAKE_EPOCH]:
            del self._pending[sid]
        epoch = int(now // HANDSHAKE_EPOCH).to_bytes(8, "little", signed=True)
        rover_nonce = hmac.new(self._secret, nonce + epoch, hashlib.sha256).digest()[:NONCE_SIZE]
        session = _derive(self.key, nonce, rover_nonce, self.sending)
        pending = self._pending.get(session.id)
        if pending is None:
            # one handshake per source address: a new one from there replaces the one before
            for sid in [k for k, p in self._pending.items() if p.source == source and p.nonce != nonce]:
                del self._pending[sid]
            body = nonce + rover_nonce + bytes([int(self.pacing)])
            pending = _Pending(session, nonce, body, offset, source, now)
            self._pending[session.id] = pending
            while len(self._pending) > MAX_PENDING:
                self._pending.popitem(last=False)
        else:
            # a copy that claims to be faster than the first by more than max_age is not believed
            if pending.offset - self.max_age <= offset < pending.offset:
                pending.offset = offset
            self._pending.move_to_end(session.id)
        self.reply = encode(
            MsgType.WELCOME, self.sending, session.id, 0, now, pending.welcome, self._handshake_key
        )

    def _switch(self, session: _Session, offset: float | None) -> None:
        self.session = session
        self._counter, self._last, self._offset, self._sealed = 0, -1, offset, None
        self._ahead = 0
        self.released = False

    # -- datagrams -------------------------------------------------------------------

    @property
    def sent(self) -> int:
        """Return the counter of the last datagram sealed in this session (0: none yet)."""
        return self._counter

    def seal(self, msg_type: MsgType, stamp: float, body: Body = None) -> bytes:
        """Return the datagram of a message of the session under way, with the next counter."""
        if self.session is None:
            raise RuntimeError("no session: the host opens one with hello()")
        self._counter += 1
        self._sealed = (msg_type, body)
        return encode(
            msg_type, self.sending, self.session.id, self._counter, stamp, body, self.session.send_key
        )

    def reseal(self, stamp: float) -> bytes:
        """Return the last sealed message again, same counter, stamped ``stamp``: a retransmission.

        The receiver acts on at most one datagram per counter (a second is a ``duplicate``).
        """
        if self.session is None or self._sealed is None:
            raise RuntimeError("nothing sealed in this session to send again")
        msg_type, body = self._sealed
        self.resent += 1
        return encode(
            msg_type, self.sending, self.session.id, self._counter, stamp, body, self.session.send_key
        )

    def accept(self, data: bytes, now: float, source: object = None) -> Message | None:
        """Return the message if ``data`` (received at local time ``now`` from ``source``, the
        sender's address) passes, else None (counted)."""
        self.counts["received"] += 1
        self.reply = None
        try:
            message = self._check(data, now, source)
        except ProtocolError as err:
            reason = err.reason
            reason = reason if reason in REFUSALS else f"malformed_{reason}"
            self.counts[reason] += 1
            self.last_refusal = reason
            return None
        self.counts["accepted"] += 1
        self.last_refusal = None
        return message

    def _check(self, data: bytes, now: float, source: object) -> Message:
        msg_type, flags, way, sid, counter, stamp, signed, payload, mac = _parse(data)
        if way != self.receiving:
            raise ProtocolError("direction")
        if self.key is not None and not flags & FLAG_SIGNED:
            raise ProtocolError("auth", "unsigned")
        if self.key is None and flags & FLAG_SIGNED:
            raise ProtocolError("signed", "this link has no key")
        body = _body(msg_type, payload)
        if msg_type == MsgType.HELLO:  # the rover's side: anyone with the key may ask for a session
            self._verify(self._handshake_key, signed, mac)
            assert isinstance(body, bytes)
            self._answer_hello(body, now - stamp, now, source)
            return Message(msg_type, sid, counter, stamp, body)
        if msg_type in (MsgType.WELCOME, MsgType.BUSY):  # the host's side: answers to its own HELLO
            self._verify(self._handshake_key, signed, mac)
            assert isinstance(body, bytes)
            if msg_type == MsgType.BUSY and body in (self._hello_nonce, self._session_nonce):
                return Message(msg_type, sid, counter, stamp, body)  # the rover is another host's
            if self._hello_nonce is None or body[:NONCE_SIZE] != self._hello_nonce:
                raise ProtocolError("session", f"a {msg_type.name} to another HELLO")
            try:
                pacing = Pacing(body[2 * NONCE_SIZE])
            except ValueError:
                raise ProtocolError("pacing", f"pacing {body[2 * NONCE_SIZE]}") from None
            session = _derive(self.key, body[:NONCE_SIZE], body[NONCE_SIZE : 2 * NONCE_SIZE], self.sending)
            if session.id != sid:
                raise ProtocolError("session", "the WELCOME's session id does not follow from its nonces")
            self._switch(session, now - stamp)
            self.pacing = pacing
            self._session_nonce, self._hello_nonce = self._hello_nonce, None
            return Message(msg_type, sid, counter, stamp, body)
        pending = self._pending.get(sid)
        if self.session is not None and self.session.id == sid:
            session, last, base = self.session, self._last, self._offset
        elif pending is not None:
            session, last, base = pending.session, -1, pending.offset
        else:
            raise ProtocolError("session")
        self._verify(session.recv_key, signed, mac)
        if counter == last:
            raise ProtocolError("duplicate")
        if counter < last:
            raise ProtocolError("out_of_order")
        if counter > max(last, 0) + MAX_COUNTER_GAP:
            raise ProtocolError("counter_jump", f"{counter} after {last}")
        offset = now - stamp
        if base is not None and offset < base - self.max_age:
            self._ahead += 1
            if self._ahead < RELEARN_AFTER:
                raise ProtocolError("future", f"{base - offset:.3f} s ahead of the sender's clock")
            base = None  # that many in a row: the sender's clock or path moved; learn it again
        self._ahead = 0
        if base is not None and offset - base > self.max_age:
            raise ProtocolError("stale")
        if session is not self.session:  # the first valid datagram of a pending session: take it
            assert pending is not None
            del self._pending[sid]
            self._used.add(pending.nonce)  # opened or refused, this handshake is spent
            if self.busy(now):
                self._busy_reply(pending.nonce, now)
                raise ProtocolError("busy", "another host's session is live")
            self._switch(session, base)
        self._last = counter
        if base is None or self._offset is None or offset < self._offset:
            self._offset = offset
        if self.role == "rover":
            self._heard = now
            self.released = msg_type == MsgType.STOP
        return Message(msg_type, sid, counter, stamp, body)

    def _verify(self, key: bytes | None, signed: bytes, mac: bytes) -> None:
        if key is None:
            return
        if not hmac.compare_digest(mac, hmac.new(key, signed, hashlib.sha256).digest()):
            raise ProtocolError("auth")

    def rejected(self) -> int:
        """Return how many datagrams were refused, for any reason."""
        return self.counts["received"] - self.counts["accepted"]
