"""The B14 simulator: a 2-D world, robot physics, sensors with the papers' failure modes, and an
emulation of the rFLEX firmware, reachable over a pseudo-terminal or in-process (``sim://``)."""
