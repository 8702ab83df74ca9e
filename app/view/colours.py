"""Colours of the drones in the 3D view: one per flight mode, turning red as the battery runs out."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from app.fleet.modes import Mode

Rgb = tuple[int, int, int]

MODE_RGB: dict[Mode, Rgb] = {
    Mode.REGISTERED: (150, 160, 175),
    Mode.FLYING: (40, 190, 90),
    Mode.LANDING: (240, 170, 30),
    Mode.EMERGENCY: (230, 40, 40),
    Mode.LANDED: (70, 130, 220),
    Mode.LOST: (190, 60, 200),
    Mode.DISCONNECTED: (80, 80, 80),
}
MODE_ORDER: tuple[Mode, ...] = tuple(MODE_RGB)
MODE_INDEX: dict[Mode, int] = {mode: index for index, mode in enumerate(MODE_ORDER)}
LOW_BATTERY_RGB: Rgb = (230, 40, 40)
#: Below this charge the mode colour fades linearly into :data:`LOW_BATTERY_RGB` (fully red at 0 %).
FADE_BELOW_PCT = 50.0

_TABLE = np.array([MODE_RGB[mode] for mode in MODE_ORDER], dtype=np.float64)
_RED = np.array(LOW_BATTERY_RGB, dtype=np.float64)


def fleet_colours(mode_index: NDArray[np.intp], battery_pct: NDArray[np.float64]) -> NDArray[np.uint8]:
    """(n,) indices into :data:`MODE_ORDER` and (n,) battery percent (NaN = unknown) → (n, 3) RGB.

    A drone with an unknown battery keeps its mode colour."""
    base = _TABLE[np.asarray(mode_index, dtype=np.intp)]
    charge = np.nan_to_num(np.asarray(battery_pct, dtype=np.float64), nan=100.0)
    keep = np.clip(charge / FADE_BELOW_PCT, 0.0, 1.0)[:, None]
    mixed = base * keep + _RED * (1.0 - keep)
    return np.asarray(np.rint(mixed), dtype=np.uint8)


def mode_colour(mode: Mode, battery_pct: float | None) -> Rgb:
    """The colour of one drone (the same rule as :func:`fleet_colours`)."""
    battery = np.array([np.nan if battery_pct is None else battery_pct])
    rgb = fleet_colours(np.array([MODE_INDEX[mode]], dtype=np.intp), battery)[0]
    return (int(rgb[0]), int(rgb[1]), int(rgb[2]))
