"""The ``zoe`` command line: ``zoe --help`` lists the subcommands."""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence

from zoe_env import __version__

WHEELS = ("FL", "FR", "RL", "RR")


def _demo(args: argparse.Namespace) -> int:
    """Print the 2-D and 3-D wheel commands for the paper's ramp pose."""
    from zoe_env import kinematics as kin

    # Quasi-static pose with the FL wheel on top of the 0.41 m ramp, the others
    # on the ground (CONTROLLER.md §9, derived from eqs. 4-7): φ = γ = 7.28°, β = 5.73°.
    phi, gamma, beta = (math.radians(a) for a in (7.28, 7.28, 5.73))
    speed = args.speed
    turn_radius = math.inf
    theta_f = theta_r = 0.0  # both axles held straight, as by the 2-D law
    # FL climbs the ramp's 36° face (paper); the others roll on flat ground.
    s_comp = [1.0 / math.cos(math.radians(36.0)), 1.0, 1.0, 1.0]
    v2 = kin.wheel_velocities_2d(speed, turn_radius, theta_f, theta_r)
    sol = kin.compensated_steer_angles(kin.nominal_steer_angle(turn_radius), phi, gamma, beta)
    v3 = kin.wheel_velocities_3d(speed, turn_radius, theta_f, theta_r, sol.front, sol.rear, s_comp)
    print(f"Zoë on the paper's ramp pose: phi = gamma = 7.28 deg, beta = 5.73 deg, V = {speed} m/s, straight")
    print(
        f"Algorithm 1: theta_comp = [{math.degrees(sol.front):+.2f}, {math.degrees(sol.rear):+.2f}] deg, "
        f"alpha - psi = {math.degrees(sol.alpha_minus_psi):+.2f} deg, {sol.iterations} Newton steps"
    )
    print(f"{'wheel':>5} {'2-D (m/s)':>10} {'3-D (m/s)':>10} {'s_comp':>7}")
    for name, a, b, s in zip(WHEELS, v2, v3, s_comp, strict=True):
        print(f"{name:>5} {a:10.4f} {b:10.4f} {s:7.3f}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    """Return the argument parser of the ``zoe`` command."""
    parser = argparse.ArgumentParser(prog="zoe", description="zoe_env: the Zoë passive-steering benchmark")
    parser.add_argument("--version", action="version", version=f"zoe-env {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    demo = sub.add_parser("demo", help="print the 2-D and 3-D commands for the paper's ramp pose")
    demo.add_argument("--speed", type=float, default=0.15, help="commanded speed, m/s (paper: 0.15)")
    demo.set_defaults(func=_demo)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``zoe`` command line and return its exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 0
    return int(args.func(args))


if __name__ == "__main__":
    sys.exit(main())
