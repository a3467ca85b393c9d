"""The hardware link: wire protocol, safety, the rover-side emulator and ``ZoeHardwareEnv``."""
