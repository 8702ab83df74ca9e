"""The controller's model and gains of each airframe (quad-X, hexa-X, octo-X)."""

from app.airframes.catalog import default_gains, hexa_model, model_for, octo_model, quad_model
from app.airframes.gains import LOOP_NAMES, Gains, GainsError, LatencySchedule, Limits, LoopGains
from app.airframes.model import CCW, CW, AirframeError, ControllerModel, Motor, x_layout

__all__ = [
    "CCW",
    "CW",
    "LOOP_NAMES",
    "AirframeError",
    "ControllerModel",
    "Gains",
    "GainsError",
    "LatencySchedule",
    "Limits",
    "LoopGains",
    "Motor",
    "default_gains",
    "hexa_model",
    "model_for",
    "octo_model",
    "quad_model",
    "x_layout",
]
