"""Authority governor: shrink the feasible reference's plane budget while the plane saturates.

The feasible reference (:class:`~auv_controllers.reference.FeasibleReference`) is feasible
for the *design* model.  A vehicle with less plane authority than the model (M_δ 20 %
low, other coefficients off) cannot follow it: the command sits at the angle limit, and
a loop whose actuator saturates can fall into a large limit cycle (measured: the SMC of
the vehicle profile at 0.6–1.3 m RMS on a 1 m / 8 s cage in 20–49 of the 164 ±20 %
corners that need more than 0.4 rad).  The governor measures the share of recent time
the command was at the angle limit (exponential average, :data:`TIME_CONSTANT`) and

* above :data:`HIGH` lowers the budget g (the reference model's plane limit is
  g × its nominal limit) at :data:`DOWN_RATE` per second, down to :data:`MINIMUM`;
* below :data:`LOW` raises it back at :data:`UP_RATE` per second, up to 1;
* in between holds it,

so the reference becomes what the real vehicle can follow and the loop works in its
linear range again.  Per run of a batch; pure numpy.

Where it acts (``feedforward.authority_governor``): ``smc`` (the vehicle profile), ``always``
or ``off``.  Measured on the 164 corners short of authority for a 1 m / 8 s cage and on 200
uniform ±20 % truths in sea state 4: the SMC needs it (limit cycles 0.65 m → 0.063 m worst;
SS4 worst 0.47 → 0.44 m, nominal unchanged), the LQ servo does not (0.157 → 0.136 m worst
short of authority, but SS4 p95 0.134 → 0.195 m), so the profile uses ``smc``.
"""

from __future__ import annotations

import numpy as np

TIME_CONSTANT = 20.0
"""s, of the saturated-time average: long enough that the wave groups of a sea state (the
plane at its limit for a few seconds) do not trigger it (4 s did: the SMC's nominal SS4 RMS
went from 0.044 to 0.077 m), short enough for a cage the vehicle persistently cannot follow."""
HIGH = 0.2
"""Saturated share above which the budget shrinks (0.3 is too late for the SMC: 49 of the
164 corners still limit-cycle; 0.05 also shrinks it where the loop copes, doubling the LQ
servo's error there)."""
LOW = 0.05
"""Saturated share below which the budget recovers."""
DOWN_RATE = 0.05
"""Budget shrink rate, 1/s (1 → 0.5 in 10 s)."""
UP_RATE = 0.01
"""Budget recovery rate, 1/s (0.5 → 1 in 50 s)."""
MINIMUM = 0.6
"""Lowest budget (0.3 let the reference fall far behind the cage: 0.23 m median RMS where
the vehicle lacks authority, against 0.05–0.07 m with 0.6)."""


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
