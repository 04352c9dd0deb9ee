"""b14d — onboard runtime daemon for RWI B14-class mobile robots.

Composes ``drivers`` (base, cameras, simulator), ``behaviors`` and ``mapping`` into the on-robot
service, and holds fusion (``b14d.artmap``), datasets and evaluation, streaming and recording.
"""

__version__ = "0.1.0"
