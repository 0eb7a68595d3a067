"""The sweep file of ``auv montecarlo --sweep``: named axes whose cross product is the study set.

A sweep file is YAML with one mapping, ``axes``, each key a list of values::

    axes:
      sea_state: [3, 4, 5]            # North Atlantic sea state of the cage's ship, 2..5
      wave_heading: [180.0, 135.0]    # deg, 180 head seas, 90 beam, 0 following
      ship_speed: [0.0, 2.0]          # m/s through the water, 0..15
      draw: [uniform, corners]        # the truths: N uniform draws, or the 1024 corners of ±u
      seed: [0, 1]                    # seed of the draw, the noise and the sea

Every point of the cross product (in ``itertools.product`` order of the axes as written) is one
study of ``auv montecarlo``'s other options, on the sea-state cage (``make_motion`` of the cage
node, so the same ranges and errors). Axes left out take the command's values (``--seed``,
``--draw``; a sea state needs ``sea_state`` or ``--reference sea_state:N``).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from auv_cage_target.motions import validate_parameters
from auv_dynamics.errors import ConfigError

MOTION_AXES = ("sea_state", "wave_heading", "ship_speed")
"""Axes that are parameters of the cage's sea-state motion (checked by its own validation)."""
AXES = (*MOTION_AXES, "draw", "seed")
DRAWS = ("uniform", "corners")


@dataclass(frozen=True)
class Sweep:
    """The axes of a sweep file.

    Attributes
    ----------
    source : str
        The file.
    axes : dict of str to tuple
        Axis name → its values, in the file's order.
    """

    source: str
    axes: dict[str, tuple[Any, ...]]

    def points(self) -> list[dict[str, Any]]:
        """Every combination of the axes' values (the last axis varies fastest)."""
        names = list(self.axes)
        return [dict(zip(names, values)) for values in itertools.product(*self.axes.values())]


def _check_value(source: str, name: str, index: int, value: Any) -> Any:
    key = f"axes.{name}[{index}]"
    if name in MOTION_AXES:
        try:
            values = validate_parameters({"motion": "sea_state", name: value}, source)
        except ConfigError as exc:
            raise ConfigError(source, key, f"{exc.problem} (got {value!r})") from None
        if name == "sea_state" and values[name] == 0:
            raise ConfigError(source, key, "a sweep needs a sea state 2..5, got 0")
        return values[name]
    if name == "draw":
        if value not in DRAWS:
            raise ConfigError(source, key, f"must be one of {list(DRAWS)}, got {value!r}")
        return value
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise ConfigError(source, key, f"must be an integer >= 0, got {value!r}")
    return value


def load_sweep(path: str | Path) -> Sweep:
    """Read and check a sweep file.

    Raises
    ------
    ConfigError
        Naming the file, the key (``axes.NAME[i]``) and the value that is wrong.
    """
    source = str(path)
    try:
        data = yaml.safe_load(Path(path).read_text())
    except OSError as exc:
        raise ConfigError(source, "-", f"cannot read the sweep file: {exc.strerror}") from None
    except yaml.YAMLError as exc:
        raise ConfigError(source, "-", f"not YAML: {exc}") from None
    if not isinstance(data, dict) or set(data) != {"axes"}:
        got = list(data) if isinstance(data, dict) else type(data).__name__
        raise ConfigError(source, "axes", f"the file must hold one mapping 'axes', got {got}")
    axes = data["axes"]
    if not isinstance(axes, dict) or not axes:
        raise ConfigError(source, "axes", f"must map axis names to lists, got {axes!r}")
    checked: dict[str, tuple[Any, ...]] = {}
    for name, values in axes.items():
        if name not in AXES:
            raise ConfigError(source, f"axes.{name}", f"unknown axis; the axes are {list(AXES)}")
        if not isinstance(values, list) or not values:
            raise ConfigError(source, f"axes.{name}", f"must be a non-empty list, got {values!r}")
        checked[name] = tuple(_check_value(source, name, i, v) for i, v in enumerate(values))
        if len(set(checked[name])) != len(checked[name]):
            raise ConfigError(source, f"axes.{name}", f"repeats a value: {values!r}")
    return Sweep(source, checked)
