"""The drone firmware: a sans-I/O loop (:mod:`sim.firmware.loop`) and its UDP shell."""

from sim.firmware.loop import Firmware, FirmwareConfig, FirmwareCounters, FirmwareMode
from sim.firmware.report import encode_report

__all__ = ["Firmware", "FirmwareConfig", "FirmwareCounters", "FirmwareMode", "encode_report"]
