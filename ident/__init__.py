"""quadid's identification side: flight logs, quadrotor models, rotor maps, PWA models.

Never imports :mod:`reach`.
"""

from .flightlog import FlightLog
from .readers import read_log

__all__ = ["FlightLog", "read_log"]
