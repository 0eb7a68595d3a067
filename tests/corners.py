"""±20 % model-error corners shared by the internal-model and governor tests (no ROS)."""

from __future__ import annotations

import numpy as np
from conftest import CONFIG_DIR

from auv_dynamics.model import VehicleModel, load_vehicle

MODEL = load_vehicle(CONFIG_DIR / "vehicle.yaml")

SHORT_OF_AUTHORITY = (
    [1, 1, 1, -1, 1, -1, -1, -1, 1, -1],
    [1, -1, 1, 1, 1, 1, 1, -1, 1, -1],
    [1, 1, 1, -1, 1, -1, 1, 1, -1, -1],
)
"""±20 % corners that need 0.40–0.47 rad of plane for a 1 m / 8 s cage (limit 0.4)."""


def sign_truth(signs) -> VehicleModel:
    """The shipped vehicle with each entry scaled by 1 ± 20 % (signs: entries, then the input)."""
    signs = np.asarray(signs, float)
    return MODEL.scaled(1 + 0.2 * signs[:-1], input_factor=1 + 0.2 * signs[-1])
