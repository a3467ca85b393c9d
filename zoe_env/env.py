"""``ZoeEnv``: Zoë driving a commanded straight line or arc over procedural terrain, in MuJoCo.

``RoverEnv`` is the loop both backends share (dm_control's Physics/Task seam): a backend, the
rover (:class:`zoe_env.sim.SimBackend` here, the UDP link in :mod:`zoe_env.hardware`), and one
:class:`zoe_env.task.DrivingTask`. ``ZoeEnv`` is ``RoverEnv`` over the simulator.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, Protocol, SupportsFloat

import gymnasium as gym
import numpy as np
from gymnasium.utils import EzPickle
from numpy.typing import NDArray

from zoe_env import interface
from zoe_env.config import CommandConfig, EnvConfig, EpisodeStreams, episode_streams, resolve
from zoe_env.geometry import ZOE
from zoe_env.task import BackendFault, DrivingTask, Reading
from zoe_env.terrain import TERRAIN_PRESETS

__all__ = ["TERRAIN_PRESETS", "Backend", "RoverEnv", "ZoeEnv"]

FloatArray = NDArray[np.float64]
# Gymnasium's own limit on nothing; the GL framebuffer's, beyond which a renderer cannot be made
# on common drivers (GL_MAX_RENDERBUFFER_SIZE is 16384 on the EGL drivers measured here).
MAX_FRAME_SIZE = 16384
_RESET_OPTIONS = frozenset(("reference",))


class Backend(Protocol):
    """What :class:`RoverEnv` drives: the simulator (:class:`zoe_env.sim.SimBackend`) or a rover
    over the link (:class:`zoe_env.hardware.env.LinkBackend`); mypy checks both against it."""

    dt: float  # s, the control period

    def reset(self, seed: int, streams: EpisodeStreams, reference: bool = False) -> Reading:
        """Start the episode of ``seed`` (its reference run on flat ground with ``reference``)."""
        ...

    def step(self, wheel_rates: FloatArray) -> Reading:
        """Command the four wheel rates (rad/s) for one control period; raise ``BackendFault``
        when the episode cannot go on."""
        ...

    def end_episode(self) -> None:
        """End the episode under way (the hardware backend stops the rover)."""
        ...

    def truth_info(self) -> dict[str, Any]:
        """Return the privileged info of the step (``info_truth``); empty where there is none."""
        ...

    def close(self) -> None:
        """Release what the backend holds."""
        ...


class RoverEnv(gym.Env[FloatArray, NDArray[np.float32]]):
    """A rover backend driven through the one driving task: the loop of every Zoë env.

    The backend has ``dt``, ``reset(seed, streams, reference) -> Reading``,
    ``step(wheel_rates) -> Reading`` (raising :class:`zoe_env.task.BackendFault` when it cannot go
    on), ``end_episode()``, ``truth_info()`` and ``close()``.
    """

    metadata = {"render_modes": [], "render_fps": 20}  # noqa: RUF012

    def __init__(
        self,
        backend: Backend,
        task: DrivingTask,
        command: CommandConfig,
        track: str,
        info_truth: bool = False,
        reject_invalid_actions: bool = False,
    ) -> None:
        super().__init__()
        self.backend = backend
        self.task = task
        self.command = command
        self.track = interface.check_track(track)
        self.info_truth = bool(info_truth)
        self.reject_invalid_actions = bool(reject_invalid_actions)
        self.observation_space = interface.observation_space(self.track)  # type: ignore[assignment]
        self.action_space = interface.action_space()  # type: ignore[assignment]
        self.speed = command.speed
        self.turn_radius = command.turn_radius
        self.episode_seed: int | None = None  # the seed of the episode under way (set by reset)
        self._needs_reset = True
        self._last_obs: FloatArray = np.zeros(interface.obs_size(self.track), dtype=np.float64)
        self._last_action = [0.0, 0.0, 0.0, 0.0]

    @property
    def dt(self) -> float:
        """Return the control period (s)."""
        return float(self.backend.dt)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[FloatArray, dict[str, Any]]:
        """Start an episode from ``seed``; ``options={"reference": True}`` removes the terrain.

        The episode's terrain, randomisation, sensing and command each draw from a stream of their
        own, spawned from ``numpy.random.SeedSequence(seed)`` (:func:`zoe_env.config.episode_streams`).
        """
        super().reset(seed=seed)
        options = dict(options or {})
        unknown = sorted(set(options) - _RESET_OPTIONS)
        if unknown:
            raise ValueError(f"reset options {unknown} are unknown; options are {sorted(_RESET_OPTIONS)}")
        episode_seed = int(seed) if seed is not None else int(self.np_random.integers(2**63))
        self.episode_seed = episode_seed  # what the episode's streams came from: its reference's seed
        streams = episode_streams(episode_seed)
        self.speed, self.turn_radius = self._draw_command(streams.command)
        reading = self.backend.reset(episode_seed, streams, reference=bool(options.get("reference", False)))
        outcome = self.task.reset(self.speed, self.turn_radius, reading.state, reading.truth)
        obs = interface.observation(reading.state, outcome.signals, self.track)
        self._last_obs = obs
        self._last_action = [0.0, 0.0, 0.0, 0.0]
        self._needs_reset = False
        info = outcome.info
        if self.info_truth:
            info.update(self.backend.truth_info())
        return obs.copy(), info

    def _draw_command(self, rng: np.random.Generator) -> tuple[float, float]:
        """Return (speed, turn radius) of this episode: drawn where the command has ranges."""
        c = self.command
        u = rng.random(3).tolist()  # a fixed number of draws: speed, curvature, direction
        speed = (
            c.speed
            if c.speed_range is None
            else c.speed_range[0] + (c.speed_range[1] - c.speed_range[0]) * u[0]
        )
        radius = c.turn_radius
        if c.curvature_range is not None:
            low, high = c.curvature_range
            curvature = low + (high - low) * u[1]
            radius = math.inf if curvature == 0.0 else 1.0 / curvature
        if c.both_ways and u[2] < 0.5:
            radius = -radius
        return speed, radius

    def step(self, action: Any) -> tuple[FloatArray, SupportsFloat, bool, bool, dict[str, Any]]:
        """Apply the scaled wheel rates for one control step; return the Gymnasium 5-tuple."""
        if self._needs_reset:
            raise RuntimeError("call reset() before step(): the episode has ended or never started")
        rejected = None
        try:
            scaled, clipped = interface.checked_action(action)  # the action in [-1, 1], once
        except ValueError as err:
            if not self.reject_invalid_actions or "shape" in str(err):
                raise
            rejected = str(err)
            clipped = False
            scaled = list(self._last_action)
        rates = np.array(scaled) * ZOE.wheel_rate_limit
        try:
            reading = self.backend.step(rates)
        except BackendFault as fault:
            self._needs_reset = True
            info = self.task.abort(fault.failure, str(fault))
            self.backend.end_episode()
            return self._last_obs.copy(), 0.0, False, True, info
        outcome = self.task.step(reading.state, reading.truth, scaled, clipped)
        obs = interface.observation(reading.state, outcome.signals, self.track)
        self._last_obs = obs
        self._last_action = scaled
        info = outcome.info
        if rejected is not None:
            info["action_rejected"] = rejected
        if self.info_truth:
            info.update(self.backend.truth_info())
        if outcome.terminated or outcome.truncated:
            self._needs_reset = True
            self.backend.end_episode()
        return obs.copy(), outcome.reward, outcome.terminated, outcome.truncated, info


class ZoeEnv(RoverEnv, EzPickle):
    """Zoë, a passively steered rover, following a commanded path over terrain, in MuJoCo.

    Observation: what Zoë's own sensors and estimators give, laid out by
    :data:`zoe_env.interface.OBS_FIELDS` for the chosen ``track`` (read it back by name with
    :func:`zoe_env.interface.read_observation`); under the default ``rover`` sensing it holds no
    truth (``docs/observation.md``). Action: four wheel rates FL, FR, RL, RR scaled to [-1, 1] of
    the wheel rate limit (4 rad/s). The reward terms, the path errors of the true pose, the
    episode's ending (``info["failure"]``) and at the end its metrics (``info["metrics"]``) are in
    ``info``; ``info_truth=True`` adds the privileged truth and each estimate's error.

    The episode truncates when the rover has driven ``episode.length`` metres along the path (the
    completed ending), when it is ``"stuck"`` (no 0.1 m of progress in 15 s) or at ``"timeout"``;
    it terminates on ``"rollover"`` (the chassis tilted beyond 60°) or ``"left_map"``. A MuJoCo
    warning (a diverging or NaN state) truncates it as ``"physics_error"``, naming the warning in
    ``info["physics_error"]``; MuJoCo has then reset its data, so :meth:`step` refuses to go on
    until :meth:`reset`.

    ## Arguments

    Each group is a frozen dataclass of :mod:`zoe_env.config` (or :mod:`zoe_env.sensors`), or a
    dict of its fields; a dict is merged over the registered id's preset, a dataclass replaces it.

    | group | field | default | meaning |
    |---|---|---|---|
    | `preset` | | `None` | the registered id's defaults: a name in `zoe_env.config.PRESETS` |
    | `terrain` | | `"rough"` | a name in `TERRAIN_PRESETS`, a `TerrainConfig`, a `VariedTerrain`, or a dict |
    | | | | (`preset` or `kind`, fields, and `vary`/`signs` to draw fields per episode) |
    | `command` | `speed` | `0.5` | commanded body-centre speed Ṽ, m/s (the paper: 0.5 rough, 0.15 ramp) |
    | | `turn_radius` | `inf` | commanded turn radius R̃, m; > 0 left, ±inf straight |
    | | `speed_range` | `None` | (low, high) m/s drawn per episode (replaces `speed`) |
    | | `curvature_range` | `None` | (low, high) 1/m drawn per episode (replaces `turn_radius`) |
    | | `both_ways` | `False` | a drawn arc turns left or right with equal chance |
    | `sensing` | | `"rover"` | a profile (`"rover"`, `"ideal"`), a `SensingConfig`, or a dict with |
    | | | | `profile` and overrides (fields and sources: `docs/sensing.md`) |
    | `randomisation` | `friction_range` | `None` | (low, high) scale of wheel/terrain friction |
    | | `mass_range` | `None` | (low, high) scale of the chassis mass and inertia |
    | | `latency_steps` | `0` | control steps the readings arrive late: an int or (low, high) |
    | | `sensor_noise_scale` | `None` | (low, high) factor on every sensing noise, bias and offset |
    | `episode` | `length` | `20.0` | metres along the path: the episode is then complete |
    | | `max_time` | `None` | seconds before `"timeout"`; None: 2 × length / speed + 10 s |
    | | `control_rate` | `20.0` | control steps per second (physics runs at 500 Hz) |
    | | `stuck_time` | `15.0` | seconds without `stuck_distance` of progress: `"stuck"` |
    | | `stuck_distance` | `0.1` | metres of progress that keep the episode going |
    | | `reward` | `RewardWeights()` | weights of the reward terms (a dict of its fields works too) |
    | `track` | | `"path_following"` | one of `interface.TRACKS` (each one's fields: `docs/observation.md`) |
    | `info_truth` | | `False` | add the privileged truth to `info`: pose, slip, contacts, terrain under |
    | | | | the wheels, wheel power, and each estimate's truth and error (`info["estimate"]`) |
    | `reject_invalid_actions` | | `False` | NaN/inf actions hold the last command, reported in |
    | | | | `info["action_rejected"]`, instead of raising `ValueError` |
    | `map_pose` | | `(0, 0, 0)` | the map's pose (x m, y m, yaw rad) in the world frame the absolute fixes |
    | | | | measure in; the physics runs in the map's own frame |
    | `render_mode` | | `None` | `"rgb_array"` or `"human"` |
    | `width`, `height` | | `640`, `480` | size of rendered frames, pixels (up to `MAX_FRAME_SIZE`) |
    | `model_edit` | | `None` | advanced: a function applied to the `mujoco.MjSpec` before it compiles |

    ``reset(seed=s, options={"reference": True})`` runs the episode's reference: the same seed,
    command and sensing draws on flat ground (the terrain removed).

    ## Version History

    * v1: the rover's own sensing (the `rover` profile by default), two observation tracks, named
      endings with a stuck rule, grouped configs, independent random streams per episode, reference
      runs, frames of any size.
    * v0: initial release (retired; see `CHANGELOG.md`).
    """

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": 20}  # noqa: RUF012

    def __init__(
        self,
        preset: str | None = None,
        *,
        terrain: Any = None,
        command: Any = None,
        sensing: Any = None,
        randomisation: Any = None,
        episode: Any = None,
        track: str = interface.DEFAULT_TRACK,
        info_truth: bool = False,
        reject_invalid_actions: bool = False,
        map_pose: tuple[float, float, float] = (0.0, 0.0, 0.0),
        render_mode: str | None = None,
        width: int = 640,
        height: int = 480,
        model_edit: Callable[[Any], None] | None = None,
    ) -> None:
        from zoe_env.sim import SimBackend

        self.config: EnvConfig = resolve(preset, terrain, command, sensing, randomisation, episode, track)
        cfg = self.config
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}"
            )
        self.width, self.height = _frame_size(width, height)
        backend = SimBackend(
            cfg.terrain, cfg.sensing, cfg.randomisation, cfg.episode.control_rate, map_pose, model_edit
        )
        super().__init__(
            backend,
            DrivingTask(cfg.episode, backend.dt),
            cfg.command,
            cfg.track,
            info_truth,
            reject_invalid_actions,
        )
        self.sim_backend = backend  # the backend, as the simulator it is
        # pickled as its constructor's arguments (a few hundred bytes), not its MuJoCo state:
        # unpickled, it is a fresh env of the same configuration, to be reset (after
        # RoverEnv.__init__, whose cooperative chain would call EzPickle.__init__ without them)
        EzPickle.__init__(
            self,
            preset,
            terrain=terrain,
            command=command,
            sensing=sensing,
            randomisation=randomisation,
            episode=episode,
            track=track,
            info_truth=info_truth,
            reject_invalid_actions=reject_invalid_actions,
            map_pose=map_pose,
            render_mode=render_mode,
            width=width,
            height=height,
            model_edit=model_edit,
        )
        self.render_mode = render_mode
        self.terrain_config = cfg.terrain
        self.frame_skip = self.sim.frame_skip
        self.metadata = {**self.metadata, "render_fps": round(1.0 / self.dt)}
        self._renderer: Any = None
        self._viewer: Any = None

    @property
    def sim(self) -> Any:
        """Return the :class:`zoe_env.sim.ZoeSim` of the episode under way (a reference run has its own)."""
        return self.sim_backend.sim

    @property
    def model(self) -> Any:
        """Return the MuJoCo model of the episode under way."""
        return self.sim_backend.sim.model

    @property
    def data(self) -> Any:
        """Return the MuJoCo data of the episode under way."""
        return self.sim_backend.sim.data

    def step(self, action: Any) -> tuple[FloatArray, SupportsFloat, bool, bool, dict[str, Any]]:
        """Apply the scaled wheel rates for one control step; return the Gymnasium 5-tuple."""
        out = super().step(action)
        if self.render_mode == "human":
            self.render()
        return out

    def render(self) -> NDArray[np.uint8] | None:
        """Return a ``height`` x ``width`` RGB frame (``rgb_array``), or draw into a viewer (``human``)."""
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array'")
            return None
        import mujoco

        if self.render_mode == "rgb_array":
            if self._renderer is not None and self._renderer.model is not self.model:
                self._renderer.close()  # a reference run's model: a renderer of its own
                self._renderer = None
            if self._renderer is None:
                # the offscreen buffer is the model's: made as large as the frames asked for
                vis = self.model.vis.global_
                vis.offwidth, vis.offheight = max(vis.offwidth, self.width), max(vis.offheight, self.height)
                try:
                    self._renderer = mujoco.Renderer(self.model, self.height, self.width)
                except Exception as err:  # the GL context could not hold the buffer
                    raise ValueError(f"cannot render {self.width}x{self.height} frames here: {err}") from None
                self.sim.register_renderer(self._renderer)
                mujoco.mjr_uploadHField(self.model, self._renderer._mjr_context, 0)
            self._renderer.update_scene(self.data, camera="track")
            frame: NDArray[np.uint8] = self._renderer.render()
            return frame
        if self._viewer is None:
            import mujoco.viewer

            self._viewer = mujoco.viewer.launch_passive(self.model, self.data)
        self._viewer.sync()
        return None

    def close(self) -> None:
        """Release the renderer and viewer; safe to call twice."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        if self._viewer is not None:
            self._viewer.close()
            self._viewer = None


def _frame_size(width: Any, height: Any) -> tuple[int, int]:
    """Return (width, height) as ints in [1, MAX_FRAME_SIZE]; raise ValueError naming a bad one."""
    out = []
    for name, value in (("width", width), ("height", height)):
        if (
            isinstance(value, bool)
            or not isinstance(value, int | np.integer)
            or not 1 <= value <= MAX_FRAME_SIZE
        ):
            raise ValueError(f"{name} must be an integer in [1, {MAX_FRAME_SIZE}] pixels, got {value!r}")
        out.append(int(value))
    return out[0], out[1]
