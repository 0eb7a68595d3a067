"""Parse the ``--reference`` option of ``auv sim`` / ``auv montecarlo`` into a cage motion."""

from __future__ import annotations

from auv_cage_target.motions import CageMotion, FixedMotion, SineMotion, make_motion

REFERENCE_FORMS = "step:DEPTH | sine:AMPLITUDE:PERIOD | sea_state:N"


def parse_reference(text: str, depth: float = 10.0, seed: int = 0) -> tuple[CageMotion, float]:
    """The motion for ``text`` and the vehicle's default initial depth, m.

    ``step:10``: the cage holds 10 m, the vehicle starts at 0 m (a 10 m step).
    ``sine:1:8``: the cage heaves 1 m, 8 s about ``depth``; the vehicle starts there.
    ``sea_state:4``: the sea-state-4 cage about ``depth`` (seeded); the vehicle starts there.

    Raises
    ------
    ValueError
        Naming the option and what is wrong.
    """
    parts = text.split(":")
    try:
        if parts[0] == "step" and len(parts) == 2:
            return FixedMotion(float(parts[1])), 0.0
        if parts[0] == "sine" and len(parts) == 3:
            amplitude, period = float(parts[1]), float(parts[2])
            if period <= 0:
                raise ValueError("period must be > 0")
            return SineMotion(depth, amplitude, period), depth
        if parts[0] == "sea_state" and len(parts) == 2:
            motion = make_motion(
                {"motion": "sea_state", "depth": depth, "sea_state": int(parts[1]), "seed": seed},
                "--reference",
            )
            return motion, float(motion.sample(0.0).depth)
    except ValueError as exc:
        raise ValueError(f"--reference {text!r}: {exc}") from None
    raise ValueError(f"--reference {text!r}: expected {REFERENCE_FORMS}")
