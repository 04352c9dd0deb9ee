"""The behaviour contract: one observation in, one velocity command and some events out.

A behaviour is a plain object stepped by the runtime at the control rate (10 Hz by default). It never
touches hardware, sockets or files, so it is tested by feeding it observations and checking what it
commands::

    out = behavior.step(observation)
    out.command   # VelocityCommand to send, or None for "leave the base alone" (the runtime stops it)
    out.events    # tuple of events (labelled samples, discarded runs, log lines) for the runtime

Exactly one behaviour is active at a time; the runtime switches between them by name.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

from drivers.types import Observation, VelocityCommand


@dataclass(frozen=True, slots=True)
class BehaviorEvent:
    """Base class of everything a behaviour reports."""


@dataclass(frozen=True, slots=True)
class LogEvent(BehaviorEvent):
    """Something a person watching the robot would want to read."""

    message: str


@dataclass(frozen=True, slots=True)
class BehaviorOutput:
    command: VelocityCommand | None
    events: tuple[BehaviorEvent, ...] = ()


@runtime_checkable
class Behavior(Protocol):
    """What the runtime runs. ``name`` is the one used by the ``behavior`` RPC command."""

    name: str

    def reset(self) -> None:
        """Forget all state (called when the behaviour becomes active)."""
        ...

    def step(self, obs: Observation) -> BehaviorOutput:
        """Decide the next command from the latest observation."""
        ...


class Idle:
    """Commands zero velocity: the robot stands still."""

    name = "idle"

    def reset(self) -> None:
        return None

    def step(self, obs: Observation) -> BehaviorOutput:
        return BehaviorOutput(VelocityCommand.zero())


class Teleop:
    """Passes through velocity requests from a remote operator (RPC ``velocity``), with a time-to-live.

    The runtime calls :meth:`request` when a ``velocity`` command arrives; a request older than its
    ``ttl_s`` decays to zero, so a silent operator cannot leave the robot driving.
    """

    name = "teleop"

    def __init__(self, default_ttl_s: float = 1.0) -> None:
        self._default_ttl_s = default_ttl_s
        self._command = VelocityCommand.zero()
        self._expires_s = float("-inf")

    def reset(self) -> None:
        self._command = VelocityCommand.zero()
        self._expires_s = float("-inf")

    def request(self, command: VelocityCommand, now_s: float, ttl_s: float | None = None) -> None:
        self._command = command
        self._expires_s = now_s + (self._default_ttl_s if ttl_s is None else ttl_s)

    def step(self, obs: Observation) -> BehaviorOutput:
        if obs.stamp_s > self._expires_s:
            return BehaviorOutput(VelocityCommand.zero())
        return BehaviorOutput(self._command)
