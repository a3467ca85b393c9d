"""Foxglove views of a rover session: an MCAP log, a live WebSocket view, or both, through the Foxglove SDK.

:class:`RoverView` publishes one session on channels of its own ``foxglove.Context``; every channel
has a schema that names its fields (the SDK's well-known protobuf schemas, or a JSON Schema
with one property per field), so Foxglove can list, plot and draw them:

=====================  ========================  ==================================================
topic                  schema                    what
=====================  ========================  ==================================================
``/zoe/pose``          ``foxglove.FrameTransform``  ``odom`` -> ``rover``: the rover's pose estimate
``/zoe/pose_true``     ``foxglove.FrameTransform``  ``map`` -> ``rover_true``: the true pose (``truth=True``)
``/zoe/odom``          ``foxglove.FrameTransform``  ``map`` -> ``odom``: the odometry frame (``truth=True``)
``/zoe/scene``         ``foxglove.SceneUpdate``  the commanded path (in ``odom``); the terrain (in ``map``,
                                                 simulation only: a rover has no map of it)
``/zoe/state``         JSON ``zoe_env.State``    the rover's readings and estimates, and its status
``/zoe/observation``   JSON ``zoe_env.Observation``  the observation by field name
``/zoe/command``       JSON ``zoe_env.Command``  wheel rates FL FR RL RR (rad/s) and the arm flag
``/zoe/step``          JSON ``zoe_env.Step``     time, progress, heading and cross-track error, reward
``/zoe/link``          JSON ``zoe_env.Link``     the link's counters and the rover's watchdog
=====================  ========================  ==================================================

:class:`FoxgloveRecorder` wraps a simulated env (``zoe run --log/--foxglove``); ``ZoeHardwareEnv``
(``log_path``, ``live_port``) and ``zoe emulate --foxglove`` use :class:`RoverView` directly.
:func:`read_log` and :func:`summarise` read the logs back (``zoe replay``). Needs the ``viz``
extra (``foxglove-sdk``, ``mcap-protobuf-support``).
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from zoe_env.hardware.protocol import REFUSALS
from zoe_env.interface import DEFAULT_TRACK, OBS_FIELDS, STATE_FIELDS, RoverState, read_observation

__all__ = [
    "LINK_COUNTERS",
    "FoxgloveRecorder",
    "OldLogError",
    "RoverView",
    "read_log",
    "summarise",
]

# the names of a field's parts, where it has several (steer, wheel_rates)
_PARTS = {"steer": ("front", "rear"), "wheel_rates": ("fl", "fr", "rl", "rr")}
# the counters of zoe_env.hardware.protocol.LinkEnd, each logged (0 when it never counted);
# "malformed" sums the malformed_<reason> counters
LINK_COUNTERS = ("received", "accepted", *REFUSALS, "malformed")
_TERRAIN_POINTS = 120  # the terrain mesh's most vertices along one side (a drawing, not the physics)


def _flat_names(fields: Sequence[Any]) -> list[tuple[str, str, str]]:
    """Return (name, unit, description) of every scalar of ``fields``, parts named."""
    out = []
    for f in fields:
        if f.size == 1:
            out.append((f.name, f.unit, f.doc))
        else:
            parts = _PARTS.get(f.name, tuple(str(i) for i in range(f.size)))
            out.extend((f"{f.name}_{p}", f.unit, f"{f.doc} ({p})") for p in parts)
    return out


def _schema(title: str, properties: dict[str, dict[str, Any]]) -> dict[str, Any]:
    return {
        "title": title,
        "type": "object",
        "properties": properties,
        "required": list(properties),
        "additionalProperties": False,
    }


def _numbers(names: Sequence[tuple[str, str, str]]) -> dict[str, dict[str, Any]]:
    return {n: {"type": "number", "description": f"{doc}, {unit}"} for n, unit, doc in names}


_STATE_NAMES = _flat_names(STATE_FIELDS)
STATE_SCHEMA = _schema(
    "zoe_env.State",
    {
        **_numbers(_STATE_NAMES),
        "armed": {"type": ["boolean", "null"], "description": "the rover is armed (None: not a link)"},
        "watchdog_tripped": {"type": ["boolean", "null"], "description": "the rover's watchdog has tripped"},
    },
)
COMMAND_SCHEMA = _schema(
    "zoe_env.Command",
    {
        **{
            f"wheel_rate_{w}": {"type": "number", "description": f"commanded {w.upper()} wheel rate, rad/s"}
            for w in _PARTS["wheel_rates"]
        },
        "arm": {"type": "boolean", "description": "the command arms the rover"},
    },
)
STEP_SCHEMA = _schema(
    "zoe_env.Step",
    {
        "time": {"type": "number", "description": "episode time, s"},
        "progress": {"type": "number", "description": "distance along the scored path, m"},
        "heading_error": {"type": "number", "description": "yaw minus the path's direction, rad"},
        "heading_error_deg": {"type": "number", "description": "the same, degrees"},
        "cross_track_error": {"type": "number", "description": "distance left of the path, m"},
        "reward": {"type": "number", "description": "the step's reward"},
    },
)
LINK_SCHEMA = _schema(
    "zoe_env.Link",
    {
        **{c: {"type": "integer", "description": f"datagrams counted as {c}"} for c in LINK_COUNTERS},
        "watchdog_tripped": {"type": "boolean", "description": "the rover's watchdog has tripped"},
    },
)


def observation_schema(track: str) -> dict[str, Any]:
    """Return the JSON Schema of ``track``'s observation, one property per scalar."""
    fields = [f for f in OBS_FIELDS if track in f.tracks]
    return _schema("zoe_env.Observation", _numbers(_flat_names(fields)))


def _flatten(values: dict[str, Any]) -> dict[str, float]:
    out: dict[str, float] = {}
    for name, value in values.items():
        if isinstance(value, float | int):
            out[name] = float(value)
        else:
            parts = _PARTS.get(name, tuple(str(i) for i in range(len(value))))
            out.update({f"{name}_{p}": float(v) for p, v in zip(parts, value, strict=True)})
    return out


def _quaternion(matrix: Sequence[float]) -> tuple[float, float, float, float]:
    """Return (x, y, z, w) of a row-major rotation matrix."""
    import mujoco

    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.asarray(matrix, dtype=np.float64))
    w, x, y, z = quat.tolist()
    return x, y, z, w


def _attitude(roll: float, pitch: float, yaw: float) -> tuple[float, ...]:
    """Return the rotation (MuJoCo axes, row-major) of the paper's roll, pitch and yaw."""
    from zoe_env.sensors import level_attitude

    t = np.asarray(level_attitude(roll, pitch)).reshape(3, 3)
    c, s = math.cos(yaw), math.sin(yaw)
    rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return tuple((rz @ t).ravel().tolist())


def path_points(turn_radius: float, length: float, spacing: float = 0.1) -> list[tuple[float, float]]:
    """Return points of the commanded path in the odometry frame: ``length`` m from the origin along +x."""
    n = max(2, math.ceil(length / spacing) + 1)
    s = np.linspace(0.0, length, n)
    if math.isinf(turn_radius):
        return [(float(v), 0.0) for v in s]
    r = turn_radius
    angle = s / r
    return [(float(r * math.sin(a)), float(r * (1.0 - math.cos(a)))) for a in angle]


class RoverView:
    """Publish one rover's session to an MCAP file (``mcap_path``), a live view (``live_port``), or both.

    ``live_port`` serves the Foxglove WebSocket protocol on ``host`` (loopback by default; 0 picks
    a free port, then :attr:`port` tells it). Every message is stamped with ``clock`` (ns): the
    wall clock by default, a simulation's own time for a simulated run; the log's ``zoe_env``
    metadata names which (``clock``: ``wall`` or ``simulated``).
    """

    def __init__(
        self,
        mcap_path: str | Path | None = None,
        live_port: int | None = None,
        host: str = "127.0.0.1",
        track: str = DEFAULT_TRACK,
        name: str = "zoe_env",
        clock: Callable[[], int] | None = None,
        truth: bool = False,
    ) -> None:
        try:
            import foxglove
            from foxglove import channels
        except ImportError:
            raise ImportError(
                "Foxglove logs and views need the foxglove-sdk package: pip install 'zoe-env[viz]'"
            ) from None
        if mcap_path is None and live_port is None:
            raise ValueError("a RoverView needs an mcap_path, a live_port or both")
        self._messages = foxglove.messages
        self.now_ns: Callable[[], int] = time.time_ns if clock is None else clock
        self.context = foxglove.Context()
        self.track = track
        ctx = self.context
        self.pose_channel = channels.FrameTransformChannel("/zoe/pose", context=ctx)
        # what only a simulation has: advertised only by a view of one (a rover has no truth)
        self.true_pose_channel = (
            channels.FrameTransformChannel("/zoe/pose_true", context=ctx) if truth else None
        )
        self.odom_channel = channels.FrameTransformChannel("/zoe/odom", context=ctx) if truth else None
        self.scene_channel = channels.SceneUpdateChannel("/zoe/scene", context=ctx)
        json_channel = foxglove.Channel
        self.state_channel = json_channel("/zoe/state", schema=STATE_SCHEMA, context=ctx)
        self.observation_channel = json_channel(
            "/zoe/observation", schema=observation_schema(track), context=ctx
        )
        self.command_channel = json_channel("/zoe/command", schema=COMMAND_SCHEMA, context=ctx)
        self.step_channel = json_channel("/zoe/step", schema=STEP_SCHEMA, context=ctx)
        self.link_channel = json_channel("/zoe/link", schema=LINK_SCHEMA, context=ctx)
        self.path: str | None = None
        self._writer: Any = None
        self.server: Any = None
        if mcap_path is not None:
            self.path = str(mcap_path)
            self._writer = foxglove.open_mcap(self.path, allow_overwrite=True, context=ctx)
            from zoe_env import __version__

            kind = "wall" if clock is None else "simulated"
            self._writer.write_metadata("zoe_env", {"version": __version__, "log_format": "2", "clock": kind})
        if live_port is not None:
            try:
                self.server = foxglove.start_server(name=name, host=host, port=live_port, context=ctx)
            except Exception as err:  # the SDK's FoxgloveError: most often a port in use
                if self._writer is not None:
                    self._writer.close()
                raise OSError(
                    f"cannot serve the live view on {host}:{live_port} ({err}): is another view on "
                    "that port? Choose another with --foxglove PORT (0: any free port)"
                ) from None
        self.port: int | None = None if self.server is None else int(self.server.port)
        self._closed = False

    # -- well-known schemas -----------------------------------------------------------

    def _transform(
        self, channel: Any, parent: str, child: str, xyz: Sequence[float], rotation: Sequence[float]
    ) -> None:
        m = self._messages
        x, y, z, w = _quaternion(rotation)
        channel.log(
            m.FrameTransform(
                timestamp=m.Timestamp.from_epoch_secs(self.now_ns() / 1e9),
                parent_frame_id=parent,
                child_frame_id=child,
                translation=m.Vector3(x=float(xyz[0]), y=float(xyz[1]), z=float(xyz[2])),
                rotation=m.Quaternion(x=x, y=y, z=z, w=w),
            ),
            log_time=self.now_ns(),
        )

    @staticmethod
    def _truth(channel: Any) -> Any:
        """Return a truth channel; a view made without ``truth=True`` (a rover's) has none."""
        if channel is None:
            raise RuntimeError("this view has no truth channels: RoverView(truth=True) is a simulation's")
        return channel

    def pose(self, state: RoverState) -> None:
        """Publish the rover's pose estimate (``odom`` -> ``rover``; the estimate has no height)."""
        self._transform(
            self.pose_channel,
            "odom",
            "rover",
            (state.x, state.y, 0.0),
            _attitude(state.roll, state.pitch, state.yaw),
        )

    def true_pose(self, position: Sequence[float], rotation: Sequence[float]) -> None:
        """Publish the true pose (``map`` -> ``rover_true``): the chassis origin and its rotation matrix."""
        self._transform(self._truth(self.true_pose_channel), "map", "rover_true", position, rotation)

    def odometry_frame(self, x: float, y: float, z: float, yaw: float) -> None:
        """Publish where the odometry frame lies in the map (``map`` -> ``odom``)."""
        self._transform(self._truth(self.odom_channel), "map", "odom", (x, y, z), _attitude(0.0, 0.0, yaw))

    def _entity(self, frame: str, entity_id: str, **primitives: Any) -> Any:
        m = self._messages
        return m.SceneEntity(
            timestamp=m.Timestamp.from_epoch_secs(self.now_ns() / 1e9),
            frame_id=frame,
            id=entity_id,
            frame_locked=True,
            **primitives,
        )

    def path_scene(self, turn_radius: float, length: float) -> None:
        """Publish the commanded path from the odometry frame's origin (entity ``path``)."""
        m = self._messages
        line = m.LinePrimitive(
            type=m.LinePrimitiveLineType.LineStrip,
            thickness=0.05,
            points=[m.Point3(x=x, y=y, z=0.0) for x, y in path_points(turn_radius, length)],
            color=m.Color(r=0.1, g=0.6, b=1.0, a=1.0),
        )
        scene = m.SceneUpdate(entities=[self._entity("odom", "path", lines=[line])])
        self.scene_channel.log(scene, log_time=self.now_ns())

    def terrain_scene(self, heights: np.ndarray, length: float, width: float) -> None:
        """Publish the terrain (entity ``terrain``): ``heights`` (rows along y, columns along x), map-centred.

        Drawn from at most 120 points along a side: a picture of the surface, not its physics.
        """
        m = self._messages
        nrow, ncol = heights.shape
        stride = max(1, math.ceil(max(nrow, ncol) / _TERRAIN_POINTS))
        rows, cols = np.arange(0, nrow, stride), np.arange(0, ncol, stride)
        rows = np.unique(np.append(rows, nrow - 1))
        cols = np.unique(np.append(cols, ncol - 1))
        xs = -0.5 * length + cols * (length / (ncol - 1))
        ys = -0.5 * width + rows * (width / (nrow - 1))
        grid = heights[np.ix_(rows, cols)]
        points = [
            m.Point3(x=float(x), y=float(y), z=float(grid[i, j]))
            for i, y in enumerate(ys)
            for j, x in enumerate(xs)
        ]
        nc = len(cols)
        indices: list[int] = []
        for i in range(len(rows) - 1):
            for j in range(nc - 1):
                a, b, c, d = i * nc + j, i * nc + j + 1, (i + 1) * nc + j, (i + 1) * nc + j + 1
                indices.extend((a, b, d, a, d, c))
        mesh = m.TriangleListPrimitive(
            points=points, color=m.Color(r=0.55, g=0.5, b=0.42, a=1.0), indices=indices
        )
        scene = m.SceneUpdate(entities=[self._entity("map", "terrain", triangles=[mesh])])
        self.scene_channel.log(scene, log_time=self.now_ns())

    # -- JSON with named fields -----------------------------------------------------------

    def state(
        self, state: RoverState, armed: bool | None = None, watchdog_tripped: bool | None = None
    ) -> None:
        """Publish the rover's reading (``/zoe/state``) and its pose estimate (``/zoe/pose``)."""
        values = dict(zip([n for n, _, _ in _STATE_NAMES], state.values(), strict=True))
        self.state_channel.log(
            {**values, "armed": armed, "watchdog_tripped": watchdog_tripped}, log_time=self.now_ns()
        )
        self.pose(state)

    def observation(self, obs: Any) -> None:
        """Publish an observation of this view's track by field name."""
        self.observation_channel.log(_flatten(read_observation(obs, self.track)), log_time=self.now_ns())

    def command(self, wheel_rates: Sequence[float], arm: bool) -> None:
        """Publish a wheel command (rad/s, FL FR RL RR)."""
        rates = [float(r) for r in wheel_rates]
        msg: dict[str, Any] = {
            f"wheel_rate_{w}": r for w, r in zip(_PARTS["wheel_rates"], rates, strict=True)
        }
        msg["arm"] = bool(arm)
        self.command_channel.log(msg, log_time=self.now_ns())

    def step(self, info: dict[str, Any], reward: float) -> None:
        """Publish a control step's errors (from the env's ``info``) and reward."""
        heading = float(info["heading_error"])
        self.step_channel.log(
            {
                "time": float(info.get("time", 0.0)),
                "progress": float(info["progress"]),
                "heading_error": heading,
                "heading_error_deg": math.degrees(heading),
                "cross_track_error": float(info["cross_track_error"]),
                "reward": float(reward),
            },
            log_time=self.now_ns(),
        )

    def link(self, counts: dict[str, int], watchdog_tripped: bool) -> None:
        """Publish the link's counters (``LinkEnd.counts``) and the watchdog."""
        msg: dict[str, Any] = {c: int(counts.get(c, 0)) for c in LINK_COUNTERS}
        msg["malformed"] = sum(int(v) for k, v in counts.items() if k.startswith("malformed_"))
        msg["watchdog_tripped"] = bool(watchdog_tripped)
        self.link_channel.log(msg, log_time=self.now_ns())

    def close(self) -> None:
        """Finish the MCAP file and stop the live view; safe to call twice."""
        if self._closed:
            return
        self._closed = True
        if self._writer is not None:
            self._writer.close()
        if self.server is not None:
            self.server.stop()


def publish_sim(view: RoverView, backend: Any, first: bool) -> None:
    """Publish a simulated rover's true pose, and at an episode's start its terrain and odometry frame."""
    sim = backend.sim
    if first:
        hf = sim.heightfield
        if hf is not None:
            view.terrain_scene(np.asarray(hf.heights), hf.config.length, hf.config.width)
        truth = backend.last.truth
        view.odometry_frame(truth.x, truth.y, float(sim.position()[2]), truth.yaw)
    view.true_pose(sim.position().tolist(), sim.rotation())


class FoxgloveRecorder(gym.Wrapper[Any, Any, Any, Any]):
    """Log a simulated env's episodes to MCAP and/or serve them live: ``zoe run --log/--foxglove``.

    Publishes every channel of :class:`RoverView`, the true pose and the terrain included (the
    simulator has them), stamped with simulated time: one control period per step, the episodes
    one after the other; ``close()`` finishes the file.
    """

    def __init__(
        self, env: gym.Env[Any, Any], mcap_path: str | Path | None = None, live_port: int | None = None
    ) -> None:
        super().__init__(env)
        base: Any = env.unwrapped
        self._dt_ns = round(float(base.dt) * 1e9)
        self._sim_ns = 0
        self.view = RoverView(
            mcap_path,
            live_port,
            track=getattr(base, "track", DEFAULT_TRACK),
            clock=lambda: self._sim_ns,
            truth=True,
        )
        self._backend = base.backend

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        self._sim_ns += self._dt_ns  # a new episode starts one period after the last one ended
        base: Any = self.env.unwrapped
        length = float(base.task.episode.length)
        self.view.path_scene(float(base.turn_radius), length)
        self.view.state(self._backend.last.state)
        self.view.observation(obs)
        publish_sim(self.view, self._backend, first=True)
        return obs, info

    def step(self, action: Any) -> tuple[Any, Any, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._sim_ns += self._dt_ns
        from zoe_env.geometry import ZOE

        rates = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0) * ZOE.wheel_rate_limit
        self.view.command(rates.tolist(), True)
        self.view.state(self._backend.last.state)
        self.view.observation(obs)
        self.view.step(info, float(reward))
        publish_sim(self.view, self._backend, first=False)
        return obs, reward, terminated, truncated, info

    def close(self) -> None:
        self.view.close()
        super().close()


# -- reading logs back ---------------------------------------------------------------------


class OldLogError(ValueError):
    """A log this version cannot read: written before its channels named their fields."""


def _decoders() -> list[Any]:
    from mcap.decoder import DecoderFactory

    class _Json(DecoderFactory):
        def decoder_for(self, message_encoding: str, schema: Any) -> Callable[[bytes], Any] | None:
            return json.loads if message_encoding == "json" else None

    try:
        from mcap_protobuf.decoder import DecoderFactory as ProtobufDecoderFactory
    except ImportError:
        raise ImportError("reading logs needs mcap-protobuf-support: pip install 'zoe-env[viz]'") from None
    return [ProtobufDecoderFactory(), _Json()]


def iter_messages(path: str | Path) -> Iterator[tuple[Any, Any, Any, Any]]:
    """Yield (schema, channel, message, decoded) of every message of a log, in log-time order.

    Raises :class:`OldLogError` for a log of zoe_env 0.x, whose channels name no field.
    """
    from mcap.reader import make_reader

    with open(path, "rb") as fh:
        reader = make_reader(fh, decoder_factories=_decoders())
        summary = reader.get_summary()
        schemas = summary.schemas.values() if summary is not None else []
        if any(s.name == "zoe_env.json" for s in schemas):
            raise OldLogError(
                f"{path} is a log of zoe_env 0.x (link protocol 1): its channels name no field, and "
                "this version reads the logs zoe_env 1 writes (docs/deploying.md). Read the old one "
                "with the mcap package: its messages are JSON objects on /zoe/state, /zoe/command "
                "and /zoe/step."
            )
        yield from reader.iter_decoded_messages(log_time_order=True)


def read_log(path: str | Path) -> dict[str, list[Any]]:
    """Return a log's decoded messages by topic, in order.

    JSON messages come as dicts with ``time_ns`` added; protobuf ones as their message objects.
    """
    out: dict[str, list[Any]] = {}
    for _, channel, message, decoded in iter_messages(path):
        item = {"time_ns": message.log_time, **decoded} if isinstance(decoded, dict) else decoded
        out.setdefault(channel.topic, []).append(item)
    return out


def summarise(path: str | Path, plot: str | None = None) -> str:
    """Return a text summary of a log; with ``plot`` write heading error against time as PNG."""
    log = read_log(path)
    steps = log.get("/zoe/step", [])
    lines = [
        f"{path}: {len(log.get('/zoe/state', []))} states, {len(log.get('/zoe/command', []))} commands, "
        f"{len(steps)} control steps, {len(log.get('/zoe/pose', []))} poses"
    ]
    if steps:
        heading = [s["heading_error_deg"] for s in steps]
        lines.append(
            f"  final heading error {heading[-1]:+.3f} deg, max |heading error| "
            f"{max(abs(h) for h in heading):.3f} deg, progress {steps[-1]['progress']:.2f} m"
        )
    links = log.get("/zoe/link", [])
    if links:
        last = {k: v for k, v in links[-1].items() if k != "time_ns"}
        lines.append(f"  link at the end: {last}")
    if steps and plot:
        from zoe_env._plotting import pyplot, save

        plt = pyplot()
        fig, ax = plt.subplots(figsize=(6, 3))
        ax.plot([s["time"] for s in steps], heading)
        ax.set_xlabel("episode time (s)")
        ax.set_ylabel("heading error (deg)")
        ax.grid(alpha=0.3)
        save(fig, plot, dpi=100)
        lines.append(f"  wrote {plot}")
    return "\n".join(lines)


def emulator_publisher(view: RoverView) -> Callable[[Any], None]:
    """Return an ``on_step`` hook of :class:`zoe_env.hardware.emulator.RoverEmulator` publishing to ``view``.

    Each simulated period: the readings the rover sends, the wheel rates it applied, its link
    counters and watchdog, its true pose; at each episode's start, the terrain too.
    """
    seen = [-1]

    def publish(emu: Any) -> None:
        first = emu.episodes != seen[0]
        seen[0] = emu.episodes
        view.state(emu.backend.last.state, emu.armed, emu.watchdog.tripped)
        view.command(emu.applied[-1], emu.armed)
        view.link(emu.gate.counts, emu.watchdog.tripped)
        publish_sim(view, emu.backend, first)

    return publish
