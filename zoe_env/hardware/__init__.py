"""The hardware link: wire protocol v3, safety, the rover-side emulator and ``ZoeHardwareEnv``.

``ZoeHardwareEnv`` drives a real (or emulated) Zoë with the simulator's observation and action;
``load_key`` reads the shared key file both ends use (``docs/deploying.md``).
"""

from zoe_env.hardware.env import LinkLost, ZoeHardwareEnv
from zoe_env.hardware.protocol import VERSION as PROTOCOL_VERSION
from zoe_env.hardware.protocol import generate_key, load_key

__all__ = ["PROTOCOL_VERSION", "LinkLost", "ZoeHardwareEnv", "generate_key", "load_key"]
