"""Build one control group per airframe from the controller's airframe models (app/airframes)."""

from __future__ import annotations

from app.airframes.catalog import model_for
from app.control.estimator import FleetEstimator
from app.control.fleet import FleetController
from app.control.predictor import Predictor
from app.engine.group import ControlGroup
from protocol import Airframe

#: The longest latency compensated, and the command history that spans it (and the blend of the
#: previous reading's rates) at 50 commands a second, with room to spare.
MAX_HORIZON_S = 3.0
HISTORY = 192


def build_groups(capacity: int) -> dict[Airframe, ControlGroup]:
    groups = {}
    for airframe in Airframe:
        model = model_for(airframe)
        predictor = Predictor(model, 0, history=HISTORY, max_horizon_s=MAX_HORIZON_S)
        groups[airframe] = ControlGroup(FleetController(model, 0), FleetEstimator(0), predictor, capacity)
    return groups
