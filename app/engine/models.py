"""Build one control group per airframe from the controller's airframe models (app/airframes)."""

from __future__ import annotations

from app.airframes.catalog import model_for
from app.control.estimator import FleetEstimator
from app.control.fleet import FleetController
from app.control.predictor import Predictor
from app.engine.group import ControlGroup
from protocol import Airframe


def build_groups(capacity: int) -> dict[Airframe, ControlGroup]:
    groups = {}
    for airframe in Airframe:
        model = model_for(airframe)
        groups[airframe] = ControlGroup(
            FleetController(model, 0), FleetEstimator(0), Predictor(model, 0, max_horizon_s=3.0), capacity
        )
    return groups
