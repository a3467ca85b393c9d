"""Where the MJCF of Zoë lives, and the names in it (one place for each MJCF string)."""

from __future__ import annotations

from pathlib import Path

__all__ = [
    "ACTUATORS",
    "AXLE_BODIES",
    "CHASSIS",
    "IMU_SITE",
    "TERRAIN_GEOM",
    "TERRAIN_HFIELD",
    "WHEEL_BODIES",
    "WHEEL_GEOMS",
    "WHEEL_JOINTS",
    "model_dir",
    "scene_path",
]

CHASSIS = "chassis"
IMU_SITE = "imu"
TRACK_CAMERA = "track"
TERRAIN_GEOM = "terrain"
TERRAIN_HFIELD = "terrain"
FRONT_STEER, REAR_STEER = "front_steer", "rear_steer"
FRONT_ROLL, REAR_ROLL = "front_roll", "rear_roll"
AXLE_BODIES = ("front_axle", "rear_axle")
# wheel order everywhere: FL, FR, RL, RR
WHEEL_BODIES = ("wheel_fl", "wheel_fr", "wheel_rl", "wheel_rr")
WHEEL_GEOMS = WHEEL_BODIES
WHEEL_JOINTS = WHEEL_BODIES
ACTUATORS = WHEEL_BODIES
SENSOR_QUAT, SENSOR_GYRO, SENSOR_ACCEL, SENSOR_POS = "imu_quat", "imu_gyro", "imu_accel", "imu_pos"
WHEEL_RATE_SENSORS = WHEEL_BODIES
WHEEL_ANGLE_SENSORS = tuple(f"{w}_angle" for w in WHEEL_BODIES)


def model_dir() -> Path:
    """Return the folder holding ``zoe.xml`` and ``scene.xml``.

    An installed wheel carries it as ``zoe_env/assets/zoe``; an editable install or a
    source checkout finds the top-level ``assets/zoe``.
    """
    here = Path(__file__).resolve().parent
    for candidate in (here / "assets" / "zoe", here.parent / "assets" / "zoe"):
        if (candidate / "scene.xml").is_file():
            return candidate
    raise FileNotFoundError(f"the Zoë MJCF (scene.xml) was not found next to {here}; reinstall zoe-env")


def scene_path() -> Path:
    """Return the path of the scene file (Zoë on a heightfield)."""
    return model_dir() / "scene.xml"
