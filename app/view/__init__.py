"""The live 3D fleet view (viser), drawn from the sensor reports the server receives."""

from app.view.fleetview import FleetView, view_url

__all__ = ["FleetView", "view_url"]
