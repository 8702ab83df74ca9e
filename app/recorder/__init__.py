"""The flight recorder: every flight the server controls, per sensor report and control tick, in SQLite.

:class:`Recorder` writes (the engine's hot path, never blocking); :mod:`app.recorder.read` reads
back; :mod:`app.recorder.export_cli` is ``dumbdrone export``. The schema is in
:mod:`app.recorder.schema`.
"""

from app.recorder.read import FlightInfo, RecordingError, RecordNotFound, list_flights, telemetry_csv
from app.recorder.recorder import Recorder, RecorderError

__all__ = [
    "FlightInfo",
    "RecordNotFound",
    "Recorder",
    "RecorderError",
    "RecordingError",
    "list_flights",
    "telemetry_csv",
]
