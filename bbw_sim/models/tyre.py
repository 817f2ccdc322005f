"""Tyre-road friction: the paper's mu(lambda) of eq. 12, as a Burckhardt curve.

The paper models the friction force as F = mu(lambda) M g (eq. 12) with the
wheel slip ratio lambda of eq. 13, but gives no mu curve.  We use Burckhardt's
    mu(s) = c1 (1 - exp(-c2 s)) - c3 s,      0 <= s <= 1,
extended as an odd function to driving slip (s < 0).
"""

from __future__ import annotations

import math
from typing import NamedTuple

from ..config import Surface
from ..kernel import kernel


class Burckhardt(NamedTuple):
    c1: float
    c2: float
    c3: float

    @classmethod
    def from_config(cls, s: Surface) -> Burckhardt:
        return cls(s.c1, s.c2, s.c3)

    def mu(self, slip: float) -> float:
        """Friction coefficient at ``slip`` (signed; the sign of the result follows it)."""
        return tyre_mu(self, slip)

    def dmu_dslip(self, slip: float) -> float:
        """d mu / d slip (even in slip)."""
        return tyre_dmu_dslip(self, slip)

    @property
    def peak_slip(self) -> float:
        """Slip of maximum friction: d mu/ds = 0 at s* = ln(c1 c2 / c3) / c2 (1 if beyond)."""
        if self.c3 <= 0.0:
            return 1.0
        s = math.log(self.c1 * self.c2 / self.c3) / self.c2
        return min(max(s, 0.0), 1.0)

    @property
    def mu_peak(self) -> float:
        return self.mu(self.peak_slip)

    @property
    def mu_locked(self) -> float:
        """Friction of a locked wheel, mu(1)."""
        return self.mu(1.0)


@kernel
def tyre_mu(c: Burckhardt, slip: float) -> float:
    """Burckhardt's mu(slip), odd in slip."""
    return tyre_mu_slope(c, slip)[0]


@kernel
def tyre_dmu_dslip(c: Burckhardt, slip: float) -> float:
    """d mu / d slip (even in slip)."""
    return tyre_mu_slope(c, slip)[1]


@kernel
def tyre_mu_slope(c: Burckhardt, slip: float) -> tuple[float, float]:
    """(mu(slip), d mu / d slip) with one exp for both: the wheel's sub-step needs both at the same slip (a
    libm call in the 1 kHz tick costs more than the arithmetic around it)."""
    a = slip if slip >= 0.0 else -slip
    if a > 1.0:
        a = 1.0
    e = math.exp(-c.c2 * a)
    m = c.c1 * (1.0 - e) - c.c3 * a
    return (m if slip >= 0.0 else -m), c.c1 * c.c2 * e - c.c3
