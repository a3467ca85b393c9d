"""Print the flat-ground fidelity figures of the model (tests/test_fidelity.py asserts the floors).

Run: ``python benchmarks/physics_fidelity.py`` (about 10 s). The 2-D law drives arcs of
R = ±3, ±5, ±10 m and a 20 m straight line at 0.5 m/s; the table gives the measured radius,
the per-wheel median slip of eq. (12) over the steady phase and its 95th percentile.
"""

from __future__ import annotations

import math

from zoe_env.fidelity import drive_flat


def main() -> None:
    header = f"{'R (m)':>7} {'measured (m)':>12} {'error %':>8} {'median slip % FL FR RL RR':>30}"
    print(f"{header} {'p95 |slip| %':>12}")
    for radius in (3.0, -3.0, 5.0, -5.0, 10.0, -10.0, math.inf):
        r = drive_flat(radius)
        slips = " ".join(f"{v:+.2f}" for v in r.slip_median_pct)
        extra = f"   drift {r.drift_deg:+.4f} deg over {r.distance:.1f} m" if math.isinf(radius) else ""
        row = f"{radius:7.1f} {r.measured_radius:12.4f} {r.radius_error_pct:8.3f} {slips:>30}"
        print(f"{row} {r.slip_p95_pct:12.2f}{extra}")


if __name__ == "__main__":
    main()
