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
    """Commands nothing: the robot stands still (the runtime stops it when a behaviour becomes active, and the
    base keeps resending that zero), so an idle daemon adds no traffic of its own."""

    name = "idle"

    def reset(self) -> None:
        return None

    def step(self, obs: Observation) -> BehaviorOutput:
        return BehaviorOutput(None)


class Teleop:
    """Passes through velocity requests from a remote operator (RPC ``velocity``), each with a time-to-live.

    :meth:`command` sets the request; its ``ttl_s`` counts from the next control step (whose observation
    stamp gives the time, so the behaviour needs no clock of its own). A request older than its ttl decays
    to zero, so a silent operator cannot leave the robot driving.
    """

    name = "teleop"

    def __init__(self, default_ttl_s: float = 1.0) -> None:
        self._default_ttl_s = default_ttl_s
        self.reset()

    def reset(self) -> None:
        self._command = VelocityCommand.zero()
        self._ttl_s = 0.0
        self._expires_s: float | None = float("-inf")

    def command(self, command: VelocityCommand, ttl_s: float | None = None) -> None:
        """Drive ``command`` for ``ttl_s`` seconds (default ``default_ttl_s``) from the next step."""
        self._command = command
        self._ttl_s = self._default_ttl_s if ttl_s is None else ttl_s
        self._expires_s = None

    def step(self, obs: Observation) -> BehaviorOutput:
        if self._expires_s is None:
            self._expires_s = obs.stamp_s + self._ttl_s
        if obs.stamp_s > self._expires_s:
            return BehaviorOutput(VelocityCommand.zero())
        return BehaviorOutput(self._command)
