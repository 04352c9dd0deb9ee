"""Hardware-facing side of b14d: transports, the rFLEX codec and base driver, cameras, visual sonar,
and the B14 simulator (``drivers.sim``), which is reached through a transport URL like real hardware.

This package never imports ``b14d`` (the runtime); see ``../shared/DESIGN.md``.
"""
