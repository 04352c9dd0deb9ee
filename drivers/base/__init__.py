"""The host side of an rFLEX base: sans-IO protocol (:mod:`.protocol`), typed config (:mod:`.config`) and
the async :class:`BaseDriver` (:mod:`.driver`) that owns the link. ``from drivers.base import BaseDriver,
BaseConfig``."""

from drivers.base.config import BaseConfig
from drivers.base.driver import STATES, BaseDriver
from drivers.base.protocol import BaseEvent, BaseProtocol, BatteryReading

__all__ = ["STATES", "BaseConfig", "BaseDriver", "BaseEvent", "BaseProtocol", "BatteryReading"]
