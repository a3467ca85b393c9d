"""Zoë's dimensions, controller constants and limits, with the source of each.

Pure Python: no numpy, no MuJoCo. Other rovers are other ``RoverGeometry``
instances; every function of :mod:`zoe_env.kinematics` takes one.

Sources used below:

* [T1]   Seegmiller & Wettergreen, IROS 2011, Table I.
* [P]    the same paper's text (controller experiments).
* [URDF] ``PlanetaryRobotics/cmu_zoe2`` ``zoe2_description/urdf/zoe1`` (low
         confidence: the commit says it copies Zoë2's joint definitions).
* [WM]   the paper author's public Zoë model, ``nealseegmiller/wmrde``
         ``MATLAB/demo/model/zoe.m`` (198 kg total, 90 % in the body).
* [CMU]  frc.ri.cmu.edu/atacama/robotics.php (Life in the Atacama page).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["RIM_ACCEL_LIMIT", "ZOE", "RoverGeometry"]

# m/s² of rim acceleration per wheel: the controllers' default and the link's safety limit. The
# paper modelled acceleration limits without giving them; 0.5 is measured here (without it a step
# from rest spins the wheels: assets/zoe/README.md, "The controllers' acceleration limit").
RIM_ACCEL_LIMIT = 0.5


@dataclass(frozen=True)
class RoverGeometry:
    """Dimensions (m), gains and limits of a passively steered two-axle rover.

    Frames follow ``docs/controller.md`` §1: x right, y forward, z up.
    """

    axle_width: float = 1.64  # B, m: distance between left and right wheels [T1]
    wheel_radius: float = 0.325  # Rw, m [T1]
    length: float = 1.91  # L, m: distance between the two steering joints [T1]
    axle_drop: float = 0.119  # D, m: steering joints above the wheel centres [T1]
    kp: float = 2.0  # Kp, (m/s)/rad: steer feedback gain used in the experiments [P]
    s_comp_cap: float = 1.5  # upper bound on the feedforward scale s_comp [P]
    # Limits below are public but low-confidence values.
    steer_limit: float = math.pi / 4  # rad, |θ| [URDF]
    roll_limit: float = 0.5  # rad, |φ|, "set arbitrarily" in [URDF]
    wheel_rate_limit: float = 4.0  # rad/s per wheel (1.3 m/s rim speed) [URDF]
    top_speed: float = 1.0  # m/s [CMU]
    mass: float = 198.0  # kg in all [WM]
    body_mass_fraction: float = 0.9  # share of the mass in the body [WM]

    def __post_init__(self) -> None:
        for name in (
            "axle_width",
            "wheel_radius",
            "length",
            "kp",
            "s_comp_cap",
            "steer_limit",
            "roll_limit",
            "wheel_rate_limit",
            "top_speed",
            "mass",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"RoverGeometry.{name} must be finite and > 0, got {value!r}")
        if not (math.isfinite(self.axle_drop) and self.axle_drop >= 0.0):
            raise ValueError(f"RoverGeometry.axle_drop must be finite and >= 0, got {self.axle_drop!r}")
        if self.s_comp_cap < 1.0:
            raise ValueError(f"RoverGeometry.s_comp_cap must be >= 1, got {self.s_comp_cap!r}")
        if not 0.0 < self.body_mass_fraction <= 1.0:
            raise ValueError(
                f"RoverGeometry.body_mass_fraction must be in (0, 1], got {self.body_mass_fraction!r}"
            )

    @property
    def joint_to_contact(self) -> float:
        """Return D + Rw (m): the drop from a steering joint to its wheels' contact points."""
        return self.axle_drop + self.wheel_radius

    @property
    def wheel_speed_limit(self) -> float:
        """Return the rim-speed limit (m/s) that ``wheel_rate_limit`` implies."""
        return self.wheel_rate_limit * self.wheel_radius


ZOE = RoverGeometry()
"""Zoë as flown in the Atacama (Table I of the paper)."""
