"""Named states of the diving model, in the paper's order [q, theta, w, z].

Use ``State.Z`` etc. instead of bare indices: ``x[..., State.Z]`` is the depth.
"""

from __future__ import annotations

from enum import IntEnum


class State(IntEnum):
    """Index of each state in the state vector.

    Q : pitch rate (rad/s), body FRD, nose-up positive.
    THETA : pitch angle (rad), nose-up positive.
    W : heave velocity (m/s), body FRD, down positive.
    Z : depth (m), NED, down positive.
    """

    Q = 0
    THETA = 1
    W = 2
    Z = 3


STATE_NAMES: tuple[str, ...] = tuple(s.name.lower() for s in State)
"""``("q", "theta", "w", "z")``: names used in files, JSON and parameters."""

N_STATES: int = len(State)


def state_from_name(name: str) -> State:
    """Return the :class:`State` called ``name`` (``"q"``, ``"theta"``, ``"w"``, ``"z"``).

    Raises
    ------
    ValueError
        If ``name`` is not a state name.
    """
    try:
        return State[name.upper()]
    except KeyError:
        raise ValueError(f"unknown state {name!r}; expected one of {list(STATE_NAMES)}") from None
