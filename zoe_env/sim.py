"""The MuJoCo backend: loads ``assets/zoe``, writes terrain in place, steps, reads the truth.

:class:`ZoeSim` is the physics: the model, the terrain written into ``model.hfield_data`` in
place, and a readout of the exact quantities the rover's sensors sense
(:class:`zoe_env.sensors.RawReading`) and of the privileged truth for ``info``. :class:`SimBackend`
is the simulated rover the env drives: physics, the episode's terrain and randomisation draws, the
sensing model and the readings' latency.

Frames: MuJoCo's world is x forward, y left, z up; the paper's is x right, y forward. A
vector maps as ``p_paper = C @ p_mujoco`` with ``C`` below (a proper rotation, so steer and
roll angles keep their signs) and a rotation as ``R_paper = C R Cᵀ``; body roll, pitch and
yaw then follow eq. (7) (:func:`zoe_env.kinematics.body_angles_from_matrix`). The physics runs in
the map's frame; the world frame of the absolute sensors is the sensing model's (``map_pose``).
"""

from __future__ import annotations

import collections
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from zoe_env import assets, terrain
from zoe_env.config import RandomisationConfig
from zoe_env.geometry import ZOE, RoverGeometry
from zoe_env.interface import CONTROL_RATE, RoverState
from zoe_env.sensors import RawReading, SensingConfig, SensorModel
from zoe_env.task import BackendFault, Reading, Truth
from zoe_env.terrain import FlatConfig, Heightfield, TerrainConfig, VariedTerrain

__all__ = ["C_PAPER_FROM_MUJOCO", "PhysicsError", "RoverTruth", "SimBackend", "ZoeSim"]

FloatArray = NDArray[np.float64]

C_PAPER_FROM_MUJOCO = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
# Height (m) of the chassis origin above flat ground when every wheel touches: D + Rw
# of the MJCF (Table I). The rover is dropped from 2 mm above it and settled at reset.
_DROP_MARGIN = 0.002
# Below this rim speed (m/s) slip is undefined; info reports NaN-free 0.0 and a flag.
_SLIP_MIN_RIM_SPEED = 0.02
# Settled start states kept per sim (see ZoeSim.reset), and how far (m) beyond the steering
# joints' half-spacing the terrain is compared: MuJoCo's heightfield collision reads only the
# cells under each geom's bounding box, and a wheel (Rw 0.325 m, MJCF) reaches 1.28 m from the
# chassis origin, the rover moving by millimetres while it settles; 0.5 m adds a 10 cm cell
# and the rounding of the patch's edges to the grid.
_SETTLE_CACHE_SIZE = 4
_SETTLE_PATCH_MARGIN = 0.5


class PhysicsError(BackendFault):
    """MuJoCo raised a warning (e.g. a NaN or a diverging state) and reset its data."""

    failure = "physics_error"


@dataclass(frozen=True)
class RoverTruth:
    """Privileged ground truth for ``info``: never part of the observation."""

    position: FloatArray  # chassis origin, MuJoCo world (m)
    yaw: float  # rad, as the observation's yaw
    wheel_centres: FloatArray  # (4, 3), MuJoCo world (m)
    terrain_under_wheels: FloatArray  # (4,) m: terrain height below each wheel centre
    wheel_slip: FloatArray  # (4,) %, eq. (12) with the centre speed in the wheel's plane
    slip_valid: FloatArray  # (4,) bool: False where the wheel hardly turns
    contact_normal_force: FloatArray  # (4,) N per wheel
    body_contact: bool  # the chassis touches the terrain
    wheel_power: float  # W: sum over the wheels of |motor torque x wheel rate| at this instant


class ZoeSim:
    """Zoë in MuJoCo on a heightfield of ``terrain``'s grid.

    The heightfield's grid and height range are fixed when the model compiles (from
    ``terrain``); :meth:`set_terrain` rewrites the heights in place, without recompiling.
    """

    def __init__(
        self,
        terrain: TerrainConfig,
        control_rate: float = CONTROL_RATE,
        geometry: RoverGeometry = ZOE,
        model_edit: Callable[[mujoco.MjSpec], None] | None = None,
    ) -> None:
        if not (math.isfinite(control_rate) and control_rate > 0):
            raise ValueError(f"control_rate must be a finite rate > 0 Hz, got {control_rate!r}")
        self.geometry = geometry
        self.terrain_config = terrain
        spec = mujoco.MjSpec.from_file(str(assets.scene_path()))
        if model_edit is not None:
            model_edit(spec)  # experiments: e.g. another timestep or wheel geometry
        hfield = spec.hfields[0]
        nrow, ncol = terrain.shape
        hfield.nrow, hfield.ncol = nrow, ncol
        hfield.size = [
            0.5 * terrain.length,
            0.5 * terrain.width,
            terrain.max_height - terrain.min_height,
            0.5,
        ]
        hfield.userdata = np.zeros(nrow * ncol).tolist()
        ground = spec.geom(assets.TERRAIN_GEOM)
        # a heightfield's base lies at the map's lowest height; a plane (a model_edit may make the
        # ground one) is flat ground at height 0
        ground.pos = [0.0, 0.0, 0.0 if ground.type == mujoco.mjtGeom.mjGEOM_PLANE else terrain.min_height]
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        # physics steps per control step; the control period is rounded to whole steps
        self.frame_skip = max(1, round(1.0 / (control_rate * self.model.opt.timestep)))
        self.heightfield: Heightfield | None = None
        self._renderers: list[Any] = []
        m = self.model
        obj = mujoco.mjtObj
        self._hfield_id = mujoco.mj_name2id(m, obj.mjOBJ_HFIELD, assets.TERRAIN_HFIELD)
        self._chassis = mujoco.mj_name2id(m, obj.mjOBJ_BODY, assets.CHASSIS)
        self._chassis_geom = mujoco.mj_name2id(m, obj.mjOBJ_GEOM, assets.CHASSIS)
        self._terrain_geom = mujoco.mj_name2id(m, obj.mjOBJ_GEOM, assets.TERRAIN_GEOM)
        self._wheel_bodies = [mujoco.mj_name2id(m, obj.mjOBJ_BODY, n) for n in assets.WHEEL_BODIES]
        self._wheel_geoms = [mujoco.mj_name2id(m, obj.mjOBJ_GEOM, n) for n in assets.WHEEL_GEOMS]
        self._axles = [mujoco.mj_name2id(m, obj.mjOBJ_BODY, n) for n in assets.AXLE_BODIES]
        self._free_qpos = m.jnt_qposadr[mujoco.mj_name2id(m, obj.mjOBJ_JOINT, "root")]
        # actuator i drives wheel joint i (FL, FR, RL, RR): their velocity dofs, in actuator order
        self._wheel_dofs = np.array([m.jnt_dofadr[m.actuator_trnid[a, 0]] for a in range(m.nu)])
        self._wheel_angle_adr = [self._sensor_adr(n) for n in assets.WHEEL_ANGLE_SENSORS]
        self._adr = {
            n: self._sensor_adr(n)
            for n in (
                assets.SENSOR_QUAT,
                assets.SENSOR_GYRO,
                assets.SENSOR_POS,
                assets.FRONT_STEER,
                assets.REAR_STEER,
                assets.FRONT_ROLL,
            )
        }
        self.nominal_friction = m.geom_friction.copy()
        self.nominal_mass = m.body_mass.copy()
        self.friction_scale = self.mass_scale = 1.0  # the last set_friction_scale / set_mass_scale
        self.nominal_inertia = m.body_inertia.copy()
        self.ride_height = geometry.axle_drop + geometry.wheel_radius
        self._warnings = [0] * len(self.data.warning)  # MuJoCo's warning counters at the last check
        self._wheel_body_index = np.array(self._wheel_bodies)
        self._axle_of_wheel = np.array([self._axles[i // 2] for i in range(4)])
        # truth's bin of each geom's contacts: 1 + its wheel, 0 for a geom that is no wheel
        self._bin_of_geom = np.zeros(m.ngeom, dtype=np.int64)
        self._bin_of_geom[self._wheel_geoms] = np.arange(1, 5)
        self._wheel_dof_list = self._wheel_dofs.tolist()
        # every contact of the scene has condim 3: a pyramid of 4 rows in efc_force
        self._condim3 = bool(m.npair == 0 and (m.geom_condim == 3).all())
        self._prev_angles = [0.0] * 4
        self._rot = np.empty(9)  # _rotation's buffer
        self._prev_z = 0.0
        self.control_dt = m.opt.timestep * self.frame_skip
        self._settled: dict[bytes, Any] = {}  # what decides a settle -> the MjData after it
        self.settle_cache_hits = 0

    def _sensor_adr(self, name: str) -> int:
        sid = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SENSOR, name)
        if sid < 0:
            raise KeyError(f"sensor {name!r} missing from the Zoë MJCF")
        return int(self.model.sensor_adr[sid])

    # -- terrain --------------------------------------------------------------

    def set_terrain(self, heightfield: Heightfield) -> None:
        """Write ``heightfield`` into ``model.hfield_data`` in place (and into live renderers)."""
        if heightfield.config.shape != self.terrain_config.shape or (
            heightfield.config.min_height,
            heightfield.config.max_height,
            heightfield.config.length,
            heightfield.config.width,
        ) != (
            self.terrain_config.min_height,
            self.terrain_config.max_height,
            self.terrain_config.length,
            self.terrain_config.width,
        ):
            raise ValueError(
                "heightfield's grid or height range differs from the one this model was compiled for"
            )
        self.model.hfield_data[:] = heightfield.normalized().ravel()
        self.heightfield = heightfield
        for renderer in self._renderers:
            ctx = getattr(renderer, "_mjr_context", None)
            if ctx is not None:
                mujoco.mjr_uploadHField(self.model, ctx, self._hfield_id)

    def register_renderer(self, renderer: Any) -> None:
        """Keep ``renderer``'s copy of the heightfield up to date on every :meth:`set_terrain`."""
        self._renderers.append(renderer)

    # -- randomisation ---------------------------------------------------------

    def set_friction_scale(self, scale: float) -> None:
        """Scale the sliding friction of the wheels and the terrain from their nominal values."""
        geoms = [*self._wheel_geoms, self._terrain_geom]
        self.model.geom_friction[geoms, 0] = self.nominal_friction[geoms, 0] * scale
        self.friction_scale = float(scale)

    def set_mass_scale(self, scale: float) -> None:
        """Scale the chassis mass and inertia from their nominal values."""
        b = self._chassis
        self.model.body_mass[b] = self.nominal_mass[b] * scale
        self.model.body_inertia[b] = self.nominal_inertia[b] * scale
        self.mass_scale = float(scale)

    # -- state -----------------------------------------------------------------

    def reset(self, x: float, y: float, yaw: float = 0.0, settle_time: float = 0.5) -> None:
        """Place the rover at (x, y) (MuJoCo world, m) facing ``yaw`` (rad) and let it settle.

        A settle this sim has already run (the same start, friction, mass and terrain around the
        footprint) is copied back instead of stepped again: the same state, bit for bit. The key
        covers what :meth:`set_terrain`, :meth:`set_friction_scale` and :meth:`set_mass_scale`
        change; after editing ``self.model`` any other way, call :meth:`clear_settle_cache`.
        """
        if self.heightfield is None:
            raise RuntimeError("set_terrain() must be called before reset()")
        m, d = self.model, self.data
        n_settle = round(settle_time / m.opt.timestep)
        key = self._settle_key(x, y, yaw, n_settle)
        cached = self._settled.get(key)
        if cached is not None:
            # the same terrain under the rover, the same model and start: the same settle, bit
            # for bit (tests/test_env.py compares); 0.05 ms instead of 250 physics steps
            mujoco.mj_copyData(d, m, cached)
            self.settle_cache_hits += 1
        else:
            mujoco.mj_resetData(m, d)
            ground = max(
                self.heightfield.height_at(x + dx, y + dy)
                for dx in (-0.5 * self.geometry.length, 0.5 * self.geometry.length)
                for dy in (-0.5 * self.geometry.axle_width, 0.5 * self.geometry.axle_width)
            )
            a = self._free_qpos
            d.qpos[a : a + 3] = (x, y, ground + self.ride_height + _DROP_MARGIN)
            d.qpos[a + 3 : a + 7] = (math.cos(0.5 * yaw), 0.0, 0.0, math.sin(0.5 * yaw))
            mujoco.mj_forward(m, d)
            d.ctrl[:] = 0.0
            if n_settle:
                mujoco.mj_step(m, d, nstep=n_settle)
            # the oldest entry's MjData is overwritten rather than a new one allocated (0.4 ms):
            # randomised friction or mass make every reset a miss
            full = len(self._settled) >= _SETTLE_CACHE_SIZE
            settled = self._settled.pop(next(iter(self._settled))) if full else mujoco.MjData(m)
            mujoco.mj_copyData(settled, m, d)
            self._settled[key] = settled
        self._warnings = [0] * len(self._warnings)
        self._check_warnings()  # a start pose that already fails is a model bug: raise
        self.reset_references()

    def clear_settle_cache(self) -> None:
        """Forget the settled start states: the next :meth:`reset` steps its settle again."""
        self._settled.clear()

    def _settle_key(self, x: float, y: float, yaw: float, n_settle: int) -> bytes:
        """Return what decides the settle at (x, y, yaw): the start, the model's randomised
        parameters and the heightfield cells within ``_SETTLE_PATCH_MARGIN`` of the footprint."""
        cfg, m = self.terrain_config, self.model
        nrow, ncol = cfg.shape
        reach = 0.5 * max(self.geometry.length, self.geometry.axle_width) + _SETTLE_PATCH_MARGIN
        (u0, v0), (u1, v1) = cfg.cell_coords(x - reach, y - reach), cfg.cell_coords(x + reach, y + reach)
        j0, j1 = max(0, round(u0)), min(ncol, round(u1) + 1)
        i0, i1 = max(0, round(v0)), min(nrow, round(v1) + 1)
        patch = m.hfield_data.reshape(nrow, ncol)[i0:i1, j0:j1]
        return b"".join(
            (
                np.array([x, y, yaw, n_settle, i0, i1, j0, j1], dtype=np.float64).tobytes(),
                patch.tobytes(),
                m.geom_friction.tobytes(),
                m.body_mass.tobytes(),
                m.body_inertia.tobytes(),
            )
        )

    def reset_references(self) -> None:
        """Take the current state as the reference of the next step's rates, rotation and rise."""
        d = self.data
        self._prev_angles = [d.sensordata.item(i) for i in self._wheel_angle_adr]
        self._prev_z = float(d.sensordata[self._adr[assets.SENSOR_POS] + 2])
        self._prev_rot = self._rotation()
        self._prev_centres = self._wheel_centres()
        self._centre_velocity = np.zeros((4, 3))
        self._true_rates = [0.0, 0.0, 0.0, 0.0]

    def _rotation(self) -> tuple[float, ...]:
        """Return the chassis' rotation (MuJoCo world <- body), row-major, from the IMU's quaternion."""
        adr = self._adr[assets.SENSOR_QUAT]
        mujoco.mju_quat2Mat(self._rot, self.data.sensordata[adr : adr + 4])
        return tuple(self._rot.tolist())

    def rotation(self) -> tuple[float, ...]:
        """Return the chassis' rotation now (MuJoCo world <- body), row-major."""
        return self._rotation()

    def _wheel_centres(self) -> FloatArray:
        return np.asarray(self.data.xpos[self._wheel_body_index].copy())

    def _check_warnings(self) -> None:
        numbers = self.data.warning.number.tolist()  # plain ints: one call, not three, per step
        if numbers == self._warnings:
            return
        new = [i for i, (now, before) in enumerate(zip(numbers, self._warnings, strict=True)) if now > before]
        self._warnings = numbers
        if new:
            names = ", ".join(mujoco.mjtWarning(i).name for i in new)
            raise PhysicsError(f"MuJoCo warning {names} at t = {self.data.time:.3f} s")

    def step(self, wheel_rates: FloatArray) -> None:
        """Command the four wheel rates (rad/s) and advance one control step (frame_skip steps).

        Raises :class:`PhysicsError` if MuJoCo raised a warning meanwhile (it then has reset
        its data: the state is no longer the rover's).
        """
        self.data.ctrl[:] = wheel_rates
        mujoco.mj_step(self.model, self.data, nstep=self.frame_skip)
        self._check_warnings()

    def read(self, update: bool = True) -> RawReading:
        """Return what the sensors sense now, exactly; ``update`` advances the step's references."""
        # plain floats: on four wheels and a 3x3 rotation, numpy's per-call cost dominates the step
        d = self.data
        s = d.sensordata
        adr = self._adr
        r = self._rotation()
        # body_angles_from_matrix(C R Cᵀ), C = C_PAPER_FROM_MUJOCO, with the signed permutation
        # written out: (C R Cᵀ)[2,1] = R[6], [2,0] = -R[7], [2,2] = R[8], [0,1] = -R[3], [1,1] = R[0]
        beta = math.asin(max(-1.0, min(1.0, r[6])))
        gamma = math.atan2(r[7], r[8])
        alpha = math.atan2(r[3], r[0])
        p = self._prev_rot
        # R_prevᵀ R_now: the chassis' rotation over the step in its own axes
        step = tuple(
            p[i] * r[j] + p[3 + i] * r[3 + j] + p[6 + i] * r[6 + j] for i in range(3) for j in range(3)
        )
        g0, g1, g2 = s[adr[assets.SENSOR_GYRO] : adr[assets.SENSOR_GYRO] + 3].tolist()
        angles = [s.item(i) for i in self._wheel_angle_adr]
        z = s.item(adr[assets.SENSOR_POS] + 2)
        dh = z - self._prev_z
        x, y = d.xpos[self._chassis, :2].tolist()
        if update:
            dt = self.control_dt
            self._true_rates = [(a - b) / dt for a, b in zip(angles, self._prev_angles, strict=True)]
            self._prev_angles, self._prev_z, self._prev_rot = angles, z, r
            centres = self._wheel_centres()
            # mean wheel-centre velocity over the step: the same window as the encoder rates
            self._centre_velocity = (centres - self._prev_centres) / dt
            self._prev_centres = centres
        return RawReading(
            roll=gamma,
            pitch=beta,
            yaw=alpha,
            gyro=(-g1, g0, g2),  # C_PAPER_FROM_MUJOCO @ gyro: right, forward, up
            rotation_step=step,
            steer=(s.item(adr[assets.FRONT_STEER]), s.item(adr[assets.REAR_STEER])),
            axle_roll=s.item(adr[assets.FRONT_ROLL]),
            wheel_angles=(angles[0], angles[1], angles[2], angles[3]),
            dh_robot=dh,
            x=x,
            y=y,
        )

    def position(self) -> FloatArray:
        """Return the chassis origin (m), MuJoCo world."""
        return np.asarray(self.data.xpos[self._chassis].copy())

    def upright(self) -> float:
        """Return the z component of the chassis' up axis (1 upright, < 0 rolled over)."""
        return float(self.data.xmat[self._chassis][8])

    def power(self) -> float:
        """Return the wheels' mechanical power now (W): the sum of |motor torque x wheel rate|."""
        qvel = self.data.qvel
        return float(
            sum(
                abs(f * qvel.item(i))
                for f, i in zip(self.data.actuator_force.tolist(), self._wheel_dof_list, strict=True)
            )
        )

    def task_truth(self, raw: RawReading) -> Truth:
        """Return what the task ends on and scores, from the reading just taken."""
        return Truth(raw.x, raw.y, raw.yaw, raw.roll, raw.pitch, self.on_map(), self.power())

    def truth(self) -> RoverTruth:
        """Return privileged truth for ``info``: pose, terrain under the wheels, slip, contacts."""
        d = self.data
        centres = d.xpos[self._wheel_body_index]
        hf = self.heightfield
        half_x, half_y = 0.5 * self.terrain_config.length, 0.5 * self.terrain_config.width
        points = centres.tolist()
        under = np.array(  # scalar lookups: faster than numpy on four points
            [
                hf.height_at(x, y) if hf is not None and abs(x) <= half_x and abs(y) <= half_y else 0.0
                for x, y, _ in points
            ]
        )
        # speed of each wheel centre in its wheel's plane (normal to the spin axis, the axle's
        # y axis): climbing and descending count in full; the sign follows the axle's x axis
        frames = d.xmat[self._axle_of_wheel].tolist()
        rim_speeds = [w * self.geometry.wheel_radius for w in self._true_rates]
        slip, valid = np.zeros(4), np.zeros(4, dtype=bool)
        for k, ((vx, vy, vz), m, rim) in enumerate(
            zip(self._centre_velocity.tolist(), frames, rim_speeds, strict=True)
        ):
            # xmat is row-major: the axle's x axis is column 0 (m[0], m[3], m[6]), its y axis column 1
            along = vx * m[1] + vy * m[4] + vz * m[7]
            px, py, pz = vx - along * m[1], vy - along * m[4], vz - along * m[7]
            v_centre = math.copysign(
                math.sqrt(px * px + py * py + pz * pz), vx * m[0] + vy * m[3] + vz * m[6]
            )
            if abs(rim) >= _SLIP_MIN_RIM_SPEED:
                valid[k] = True
                slip[k] = (1.0 - v_centre / rim) * 100.0  # eq. (12), as kinematics.wheel_slip
        # normal contact force per wheel: with a pyramidal cone the normal force is the sum of
        # the pyramid's edge forces (MuJoCo's parameterisation), 2 (condim - 1) of them
        force = np.zeros(4)
        body_contact = False
        n = d.ncon
        if n:
            con = d.contact
            geoms, addr = con.geom, con.efc_address
            body_contact = self._chassis_geom in geoms
            first = addr.item(0)
            if self._condim3 and first >= 0 and addr.item(n - 1) == first + 4 * (n - 1):
                # every contact in the solver, in order: their pyramids are consecutive rows
                normal = d.efc_force[first : first + 4 * n].reshape(n, 4).sum(axis=1)
            else:
                normal = np.array(
                    [
                        d.efc_force[a : a + 2 * (k - 1)].sum() if a >= 0 else 0.0
                        for a, k in zip(addr.tolist(), con.dim.tolist(), strict=True)
                    ]
                )
            # bin 0 collects the contacts that touch no wheel
            binned = np.bincount(self._bin_of_geom[geoms].max(axis=1), weights=normal, minlength=5)
            force = np.asarray(binned[1:], dtype=np.float64)
        return RoverTruth(
            wheel_power=self.power(),
            position=self.position(),
            yaw=self.read(update=False).yaw,
            wheel_centres=centres,  # a copy: fancy indexing
            terrain_under_wheels=under,
            wheel_slip=slip,
            slip_valid=valid,
            contact_normal_force=force,
            body_contact=body_contact,
        )

    def on_map(self, margin: float = 0.5) -> bool:
        """Return whether every wheel centre is at least ``margin`` (m) inside the map."""
        cfg = self.terrain_config
        x_max, y_max = 0.5 * cfg.length - margin, 0.5 * cfg.width - margin
        return all(
            abs(x) <= x_max and abs(y) <= y_max for x, y, _ in self.data.xpos[self._wheel_body_index].tolist()
        )


# The ground of every reference run: flat, 40 m x 40 m (a 20 m path, or an R = 10 m quarter turn,
# from the start on its pad), in 0.5 m cells. Flat ground needs no finer grid: measured here, the
# 3-D controller's 20 m reference run under rover sensing ends within 0.013 deg (of its 5.7 deg
# calibration drift) of the same run on the rough preset's 12.5 cm grid made flat, at 2.7x the speed.
REFERENCE_GROUND = FlatConfig(length=40.0, width=40.0, resolution=0.5, pad_length=4.0, start_offset=2.0)


class SimBackend:
    """The simulated rover the env drives: physics, the episode's draws, its sensors and latency.

    ``terrain`` may be a :class:`~zoe_env.terrain.VariedTerrain` (its grid is compiled once);
    ``map_pose`` (x, y, yaw) places the map in the world frame the absolute sensors measure in.
    A reference run drives a second model on :data:`REFERENCE_GROUND`, made at its first use;
    ``sim`` is the model of the episode under way.
    """

    def __init__(
        self,
        terrain_config: TerrainConfig | VariedTerrain,
        sensing: SensingConfig,
        randomisation: RandomisationConfig,
        control_rate: float = CONTROL_RATE,
        map_pose: tuple[float, float, float] = (0.0, 0.0, 0.0),
        model_edit: Callable[[mujoco.MjSpec], None] | None = None,
    ) -> None:
        grid = terrain_config.grid if isinstance(terrain_config, VariedTerrain) else terrain_config
        self.terrain_config = terrain_config
        self.terrain_sim = ZoeSim(grid, control_rate, model_edit=model_edit)
        self.sim = self.terrain_sim
        self._reference_sim: ZoeSim | None = None
        self._control_rate, self._model_edit = control_rate, model_edit
        self.dt = float(self.sim.control_dt)
        self.sensing = sensing
        self.randomisation = randomisation
        self.map_pose = map_pose
        self.sensors = SensorModel(sensing, self.dt, self.sim.geometry, map_pose)
        self.latency = 0
        self._queue: collections.deque[RoverState] = collections.deque()
        self._raw: RawReading | None = None
        self.last: Reading | None = None  # the last reading returned, as the rover reported it

    def reset(self, seed: int, streams: Any, reference: bool = False) -> Reading:
        """Start an episode from ``streams`` (:class:`zoe_env.config.EpisodeStreams`, spawned from ``seed``).

        ``reference`` removes the terrain (flat ground of the same grid) and keeps every other
        draw: the episode's reference run, as the paper measured its field runs.
        """
        hf = terrain.generate(self.terrain_config, streams.terrain)  # drawn either way: same streams
        if reference:
            if self._reference_sim is None:
                self._reference_sim = ZoeSim(
                    REFERENCE_GROUND, self._control_rate, model_edit=self._model_edit
                )
                self._reference_sim.set_terrain(terrain.generate(REFERENCE_GROUND, streams.terrain))
            self.sim = self._reference_sim
        else:
            self.sim = self.terrain_sim
            self.sim.set_terrain(hf)
        rnd = self.randomisation
        u = streams.randomisation.random(
            4
        ).tolist()  # a fixed number of draws: friction, mass, latency, noise

        def pick(pair: tuple[float, float] | None, draw: float) -> float:
            return 1.0 if pair is None else pair[0] + (pair[1] - pair[0]) * draw

        self.sim.set_friction_scale(pick(rnd.friction_range, u[0]))
        self.sim.set_mass_scale(pick(rnd.mass_range, u[1]))
        low, high = rnd.latency_steps
        self.latency = low + min(int(u[2] * (high - low + 1)), high - low)
        if rnd.sensor_noise_scale is not None:
            scaled = self.sensing.scaled(pick(rnd.sensor_noise_scale, u[3]))
            self.sensors = SensorModel(scaled, self.dt, self.sim.geometry, self.map_pose)
        self.sim.reset(self.sim.terrain_config.start_x, 0.0, 0.0)
        raw = self._raw = self.sim.read()
        state = self.sensors.reset(raw, streams.sensing)
        self._queue = collections.deque([state] * (self.latency + 1), maxlen=self.latency + 1)
        self.last = Reading(self._queue[0], self.sim.task_truth(raw))
        return self.last

    def step(self, wheel_rates: Any) -> Reading:
        """Command the wheel rates (rad/s) for one control step; return the step's reading.

        Raises :class:`PhysicsError` when MuJoCo warned (it then has reset its data).
        """
        self.sim.step(wheel_rates)
        raw = self._raw = self.sim.read()
        self._queue.append(self.sensors.read(raw))
        self.last = Reading(self._queue[0], self.sim.task_truth(raw))
        return self.last

    def truth_info(self) -> dict[str, Any]:
        """Return the privileged truth of the last reading for ``info`` (``info_truth=True``)."""
        assert self._raw is not None
        t = self.sim.truth()
        return {
            "position": t.position,
            "yaw": t.yaw,
            "world_pose": self.sensors.world_pose(self._raw),
            "wheel_slip": t.wheel_slip,
            "slip_valid": t.slip_valid,
            "terrain_under_wheels": t.terrain_under_wheels,
            "wheel_centres": t.wheel_centres,
            "wheel_power": t.wheel_power,
            "contact_normal_force": t.contact_normal_force,
            "body_contact": t.body_contact,
            "estimate": self.sensors.truth(),
        }

    def end_episode(self) -> None:
        """Nothing to do when an episode ends: the simulated rover just waits for the next reset."""

    def close(self) -> None:
        """Nothing to release (the renderer is the env's)."""
