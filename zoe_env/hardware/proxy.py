"""A UDP proxy on loopback that delays and drops datagrams: a radio link for tests and benchmarks.

The kernel here has no netem, so the network between a host and a rover is this proxy: each
datagram is held for half the round trip (plus an optional uniform jitter) and dropped with
probability ``loss``, each way, from a seeded generator. Each client gets its own upstream
socket, as behind a NAT, so several hosts can share one proxy and the rover sees them apart.
``captured`` keeps every datagram that passed (up to ``capture`` of them) for replay attacks.
"""

from __future__ import annotations

import heapq
import random
import selectors
import socket
import threading
import time
from collections import Counter

__all__ = ["LinkProxy"]


class LinkProxy:
    """Forward ``udp`` datagrams between clients and ``target``, delayed and lossy, in a thread.

    ``rtt_ms`` is the round trip the proxy adds (half each way); ``jitter_ms`` adds a uniform
    0..jitter to each datagram's delay (it can reorder them); ``loss`` is the probability that a
    datagram is dropped, each way. ``address`` is where clients send. ``counts`` holds the
    datagrams that came in each way (``to_rover``, ``to_host``) and those of them dropped
    (``dropped_to_rover``, ``dropped_to_host``).
    """

    def __init__(
        self,
        target: tuple[str, int],
        rtt_ms: float = 0.0,
        loss: float = 0.0,
        jitter_ms: float = 0.0,
        seed: int = 0,
        capture: int = 0,
    ) -> None:
        if not 0.0 <= loss < 1.0:
            raise ValueError(f"loss must be in [0, 1), got {loss!r}")
        if rtt_ms < 0 or jitter_ms < 0:
            raise ValueError(f"rtt_ms and jitter_ms must be >= 0, got {rtt_ms!r} and {jitter_ms!r}")
        self.target = target
        self.one_way = rtt_ms / 2000.0
        self.jitter = jitter_ms / 1000.0
        self.loss = loss
        self._rng = random.Random(seed)
        self.counts: Counter[str] = Counter()
        self.captured: list[tuple[str, bytes]] = []
        self._capture = capture
        self.front = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.front.bind(("127.0.0.1", 0))
        self.front.setblocking(False)
        self.address = self.front.getsockname()
        self._upstream: dict[tuple[str, int], socket.socket] = {}
        self._client_of: dict[socket.socket, tuple[str, int]] = {}
        self._queue: list[tuple[float, int, socket.socket, bytes, tuple[str, int]]] = []
        self._seq = 0
        self._selector = selectors.DefaultSelector()
        self._selector.register(self.front, selectors.EVENT_READ)
        self._running = True
        self._thread = threading.Thread(target=self._run, name="LinkProxy", daemon=True)
        self._thread.start()

    def _schedule(self, way: str, sock: socket.socket, data: bytes, to: tuple[str, int]) -> None:
        if self._rng.random() < self.loss:
            self.counts[f"dropped_{way}"] += 1
            return
        if len(self.captured) < self._capture:
            self.captured.append((way, data))
        delay = self.one_way + (self._rng.random() * self.jitter if self.jitter else 0.0)
        self._seq += 1
        heapq.heappush(self._queue, (time.monotonic() + delay, self._seq, sock, data, to))

    def _upstream_for(self, client: tuple[str, int]) -> socket.socket:
        sock = self._upstream.get(client)
        if sock is None:
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            sock.bind(("127.0.0.1", 0))
            sock.setblocking(False)
            self._upstream[client] = sock
            self._client_of[sock] = client
            self._selector.register(sock, selectors.EVENT_READ)
        return sock

    def _run(self) -> None:
        while self._running:
            now = time.monotonic()
            while self._queue and self._queue[0][0] <= now:
                _, _, sock, data, to = heapq.heappop(self._queue)
                try:
                    sock.sendto(data, to)
                except OSError:
                    self.counts["send_error"] += 1
            wait = min(0.01, self._queue[0][0] - now) if self._queue else 0.01
            for key, _ in self._selector.select(max(wait, 0.0)):
                ready = key.fileobj
                assert isinstance(ready, socket.socket)
                sock = ready
                while True:
                    try:
                        data, addr = sock.recvfrom(65536)
                    except (BlockingIOError, InterruptedError):
                        break
                    except OSError:
                        return
                    if sock is self.front:
                        self._schedule("to_rover", self._upstream_for(addr), data, self.target)
                        self.counts["to_rover"] += 1
                    else:
                        self._schedule("to_host", self.front, data, self._client_of[sock])
                        self.counts["to_host"] += 1

    def close(self) -> None:
        """Stop forwarding and close every socket; safe to call twice."""
        if not self._running:
            return
        self._running = False
        self._thread.join(timeout=2.0)
        self._selector.close()
        for sock in (self.front, *self._upstream.values()):
            sock.close()

    def __enter__(self) -> LinkProxy:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
