"""Time the control-loop kinematics: µs per call, measured side by side in one run.

Run: ``python benchmarks/bench_kinematics.py``. Reports each function's median
over repeats and its ratio to Algorithm 1, plus the share of a 20 Hz control
period (50 ms) that Algorithm 1 takes. Ratios, not absolute times, are the
claim: the machines are shared and noisy.
"""

from __future__ import annotations

import argparse
import math
import statistics
import timeit

import numpy as np

from zoe_env import kinematics as kin


def _numpy_reference_points(tf: float, tr: float, phi: float, gamma: float, beta: float) -> np.ndarray:
    """Eqs. (4)-(7) as 4x4 homogeneous products: the plain numpy way, for comparison."""

    def rot(axis: str, a: float) -> np.ndarray:
        c, s = math.cos(a), math.sin(a)
        r = np.eye(4)
        i, j = {"x": (1, 2), "y": (2, 0), "z": (0, 1)}[axis]
        r[i, i], r[i, j], r[j, i], r[j, j] = c, -s, s, c
        return r

    world = rot("x", beta) @ rot("y", gamma)
    out = []
    for theta, roll, jy in ((tf, phi, 0.955), (tr, -phi, -0.955)):
        axle = rot("y", roll) @ rot("z", theta)
        axle[1, 3] = jy
        for sx in (-0.82, 0.82):
            out.append((world @ axle @ np.array([sx, 0.0, -0.444, 1.0]))[:3])
    return np.array(out)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--number", type=int, default=2000, help="calls per repeat")
    parser.add_argument("--repeat", type=int, default=7)
    args = parser.parse_args()
    pose = (0.2, 0.1, 0.05, 0.03)  # θ̃, φ, γ, β (rad): a typical rough-terrain pose
    scaler = kin.FeedforwardScaler()
    omega = np.full(4, 1.5)
    cases = {
        "compensated_steer_angles (Algorithm 1)": lambda: kin.compensated_steer_angles(*pose),
        "FeedforwardScaler.update (Algorithm 2)": lambda: scaler.update(
            0.2, -0.2, 0.1, 0.05, 0.03, 0.001, omega, 0.05
        ),
        "wheel_velocities_3d (eq. 3)": lambda: kin.wheel_velocities_3d(
            0.5, 5.0, 0.19, -0.19, 0.2, -0.2, omega
        ),
        "wheel_contact_points (eqs. 4-7)": lambda: kin.wheel_contact_points(0.2, -0.2, 0.1, 0.05, 0.03),
        "numpy 4x4 products of eqs. 4-7 (reference)": lambda: _numpy_reference_points(
            0.2, -0.2, 0.1, 0.05, 0.03
        ),
    }
    results = {}
    # interleave the cases per repeat so that machine noise hits all of them alike
    samples: dict[str, list[float]] = {name: [] for name in cases}
    for _ in range(args.repeat):
        for name, fn in cases.items():
            samples[name].append(timeit.timeit(fn, number=args.number) / args.number * 1e6)
    for name, values in samples.items():
        results[name] = statistics.median(values)
    base = results["compensated_steer_angles (Algorithm 1)"]
    print(f"{'function':<46} {'µs/call':>9} {'vs Alg. 1':>9}")
    for name, us in results.items():
        print(f"{name:<46} {us:9.2f} {us / base:9.3f}")
    iters = kin.compensated_steer_angles(*pose).iterations
    print(
        f"Algorithm 1 took {iters} Newton steps on this pose; "
        f"it uses {base / 50_000 * 100:.3f} % of a 50 ms control period"
    )


if __name__ == "__main__":
    main()
