"""``zoe demo`` and ``zoe run``: the paper's ramp pose by hand, one episode of any env and policy."""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

from zoe_env.config import parse_kwargs

if TYPE_CHECKING:
    from zoe_env.rollout import Policy

__all__ = ["POLICY_NAMES", "add_demo_arguments", "add_run_arguments", "demo_main", "make_policy", "run_main"]

WHEELS = ("FL", "FR", "RL", "RR")


def add_demo_arguments(p: argparse.ArgumentParser) -> None:
    """Add ``zoe demo``'s options to ``p``."""
    p.add_argument("--speed", type=float, default=0.15, help="commanded speed, m/s (paper: 0.15)")


def demo_main(args: argparse.Namespace) -> int:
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


# the controllers zoe run builds for the env's own control period; any other SPEC is loaded
POLICY_NAMES = ("kinematic_2d", "kinematic_3d", "zero")


def make_policy(spec: str, env: object) -> Policy:
    """Return the policy ``spec`` names for ``env``: a built-in controller (:data:`POLICY_NAMES`,
    for the env's control period), or any submission spec, as ``zoe evaluate --policy`` takes it,
    loaded in this process (``zoe run`` is the user's own run: no sandbox)."""
    from zoe_env.controllers import Kinematic2D, Kinematic3D

    policy: Policy
    if spec == "kinematic_2d":
        policy = Kinematic2D.for_env(env)
    elif spec == "kinematic_3d":
        policy = Kinematic3D.for_env(env)
    elif spec == "zero":
        policy = _ZeroPolicy()
    else:
        from zoe_env.leaderboard.entries import entry_spec
        from zoe_env.leaderboard.policy_host import load_policy
        from zoe_env.leaderboard.submission import parse_submission

        sub = parse_submission(entry_spec(spec))  # a clear ValueError for anything else
        period = float(getattr(env, "dt"))  # noqa: B009  (env is any env: its control period)
        policy = load_policy(sub.spec, getattr(env, "track", "path_following"), period)
    return policy


class _ZeroPolicy:
    """Stand still: every wheel commanded to 0 (a floor for any score)."""

    def predict(
        self,
        observation: object,
        state: object = None,
        episode_start: object = None,
        deterministic: bool = True,
    ) -> tuple[object, None]:
        import numpy as np

        return np.zeros(4, dtype=np.float32), None


def add_run_arguments(p: argparse.ArgumentParser) -> None:
    """Add ``zoe run``'s options to ``p``."""
    p.add_argument("--env", default="ZoeRamp-v1", help="a registered env id (default ZoeRamp-v1)")
    p.add_argument(
        "--policy",
        default="kinematic_3d",
        metavar="SPEC",
        help=f"{', '.join(POLICY_NAMES)} (default kinematic_3d), or any SPEC zoe evaluate --policy takes",
    )
    p.add_argument("--seed", type=int, default=0)
    set_argument(p, "env kwarg (GROUP.FIELD=VALUE), repeatable")
    p.add_argument("--video", metavar="PATH", help="render offscreen to PATH (.mp4 or .gif)")
    p.add_argument("--fps", type=float, default=10.0, help="video frames per second of sim time")
    p.add_argument("--width", type=int, default=480)
    p.add_argument("--height", type=int, default=360)
    p.add_argument("--log", metavar="MCAP", help="log the episode to an MCAP file (Foxglove)")
    foxglove_argument(p, "the episode, driven in real time")


def set_argument(parser: argparse.ArgumentParser, what: str) -> None:
    """Add ``--set KEY=VALUE`` (repeatable) to ``parser``; ``--kw``, its old name, still works."""
    parser.add_argument("--set", dest="kw", action="append", default=[], metavar="KEY=VALUE", help=what)
    parser.add_argument("--kw", dest="kw", action="append", help=argparse.SUPPRESS)


def foxglove_argument(parser: argparse.ArgumentParser, what: str) -> None:
    """Add ``--foxglove [PORT]`` (a live view of ``what``) to ``parser``."""
    parser.add_argument(
        "--foxglove",
        type=int,
        nargs="?",
        const=8765,
        metavar="PORT",
        help=f"serve a live Foxglove view of {what} on loopback (default port 8765; 0: any free port)",
    )


def run_main(args: argparse.Namespace) -> int:
    """Drive one episode and print its heading-error summary (optionally record a video)."""
    import gymnasium as gym

    import zoe_env  # noqa: F401  (registers the ids)
    from zoe_env._extras import require
    from zoe_env.rollout import run_episode

    try:
        kwargs = parse_kwargs(args.kw)
    except ValueError as err:
        raise SystemExit(f"zoe: {err}") from None
    if args.video:
        require(
            "viz", "--video", "imageio", *(("imageio_ffmpeg",) if not args.video.endswith(".gif") else ())
        )
        kwargs.update(render_mode="rgb_array", width=args.width, height=args.height)
    if args.log or args.foxglove is not None:
        require("viz", "--log" if args.log else "--foxglove", "foxglove")
    try:
        env: Any = gym.make(args.env, **kwargs)
    except (ValueError, TypeError, gym.error.Error) as err:
        raise SystemExit(f"zoe run: {err}") from None
    try:
        policy = make_policy(args.policy, env.unwrapped)
    except (ValueError, OSError) as err:
        hint = {"kinematic2d": "kinematic_2d", "kinematic3d": "kinematic_3d"}.get(args.policy)
        named = f" (the entry's name is {hint})" if hint else ""
        raise SystemExit(f"zoe run: --policy {args.policy!r}{named}: {err}") from None
    if args.log or args.foxglove is not None:
        from zoe_env.foxglove_view import FoxgloveRecorder

        try:
            env = FoxgloveRecorder(env, args.log, args.foxglove)
        except (ImportError, OSError) as err:  # the viz extra missing, or the port in use
            raise SystemExit(f"zoe run: {err}") from None
        if args.foxglove is not None:
            print(f"zoe run: live Foxglove view on ws://127.0.0.1:{env.view.port}", flush=True)
    frames: list[Any] = []
    dt = env.unwrapped.dt
    every = max(1, round(1.0 / (dt * args.fps))) if args.video else 0
    counter = [0]
    start = time.monotonic()

    def on_step(info: dict[str, object], obs: object, action: object) -> None:
        if args.video and counter[0] % every == 0:  # one frame per 1/fps of simulated time
            frames.append(env.render())
        counter[0] += 1
        if args.foxglove is not None:  # a live view in real time
            time.sleep(max(0.0, start + counter[0] * dt - time.monotonic()))

    live = args.video or args.foxglove is not None
    summary = run_episode(env, policy, args.seed, on_step=on_step if live else None)
    env.close()
    print(f"{args.env}  policy={args.policy}  seed={args.seed}")
    for key, value in summary.as_dict().items():
        print(f"  {key:<28} {value:.4f}" if isinstance(value, float) else f"  {key:<28} {value}")
    if args.video:
        _write_video(args.video, frames, args.fps)
        print(f"  video: {args.video} ({len(frames)} frames)")
    return 0 if summary.failure != "physics_error" else 1


def _write_video(path: str, frames: Sequence[Any], fps: float) -> None:
    import imageio.v2 as imageio  # checked by run_main before the episode

    if path.endswith(".gif"):
        imageio.mimsave(path, list(frames), duration=1.0 / fps, loop=0)
    else:
        imageio.mimsave(path, list(frames), fps=fps, macro_block_size=1)
