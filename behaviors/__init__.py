"""Behaviours: observation in, velocity command and events out. Testable without the runtime.

Imports only ``drivers`` types (``../shared/DESIGN.md``)."""
