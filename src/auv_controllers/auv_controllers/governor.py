"""Authority governor: shrink the feasible reference's plane budget while the plane saturates.

The feasible reference (:class:`~auv_controllers.reference.FeasibleReference`) is feasible
for the *design* model.  A vehicle with less plane authority than the model (M_δ 20 %
low, other coefficients off) cannot follow it: the command sits at the angle limit, and
a loop whose actuator saturates can fall into a large limit cycle (the SMC of the vehicle
profile does, on the ±20 % corners that need more than the plane limit).  The governor measures the share of recent time
the command was at the angle limit (exponential average, :data:`TIME_CONSTANT`) and

* above :data:`HIGH` lowers the budget g (the reference model's plane limit is
  g × its nominal limit) at :data:`DOWN_RATE` per second, down to :data:`MINIMUM`;
* below :data:`LOW` raises it back at :data:`UP_RATE` per second, up to 1;
* in between holds it,

so the reference becomes what the real vehicle can follow and the loop works in its
linear range again.  Per run of a batch; pure numpy.

Where it acts (``feedforward.authority_governor``): ``smc`` (the vehicle profile), ``always``
or ``off``.  The SMC needs it (it removes the limit cycles); the LQ servo does not limit-cycle
and in a sea state the governor would cost it, so the profile uses ``smc`` (figures and the
choice of the constants below: docs/vehicle.md).
"""

from __future__ import annotations

import numpy as np

TIME_CONSTANT = 20.0
"""s, of the saturated-time average: long enough that the wave groups of a sea state (the
plane at its limit for a few seconds) do not trigger it, short enough for a cage the vehicle
persistently cannot follow."""
HIGH = 0.2
"""Saturated share above which the budget shrinks (higher acts too late for the SMC; much lower
also shrinks it where the loop copes)."""
LOW = 0.05
"""Saturated share below which the budget recovers."""
DOWN_RATE = 0.05
"""Budget shrink rate, 1/s (1 → 0.5 in 10 s)."""
UP_RATE = 0.01
"""Budget recovery rate, 1/s (0.5 → 1 in 50 s)."""
MINIMUM = 0.6
"""Lowest budget (a much lower one lets the reference fall far behind the cage)."""


class AuthorityGovernor:
    """The plane budget g ∈ [:data:`MINIMUM`, 1] of each run."""

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        """Full budget, no saturation history."""
        self.budget = np.ones(())
        self.saturation = np.zeros(())

    @property
    def active(self) -> np.ndarray:
        """Runs whose budget is below 1 (bool, batch shape)."""
        return self.budget < 1.0

    def update(self, at_limit: np.ndarray, step: float) -> np.ndarray:
        """Advance by ``step`` s after a step whose command was (or not) ``at_limit``; returns g."""
        weight = min(1.0, step / TIME_CONSTANT)
        self.saturation = self.saturation + weight * (
            np.asarray(at_limit, float) - self.saturation
        )
        change = np.where(
            self.saturation > HIGH,
            -DOWN_RATE * step,
            np.where(self.saturation < LOW, UP_RATE * step, 0.0),
        )
        self.budget = np.clip(self.budget + change, MINIMUM, 1.0)
        return self.budget
