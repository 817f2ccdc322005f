"""System identification of pedal feel (sec. 2.1): least squares on (x, dx/dt, F) data.

* eq. 10 is linear in its parameters: ordinary least squares (numpy.linalg.lstsq).
* eq. 8 is non-linear in C2, C3, C5: trust-region least squares
  (scipy.optimize.least_squares).  Eq. 8 is unchanged when C1..C5 are all
  multiplied by the same factor, so C3 is not identifiable on its own: it is
  held at a given value (1 by default) and the other eight are estimated.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from ..models.pedal_feel import booster_force_array


@dataclass(frozen=True)
class Fit:
    params: np.ndarray
    rms_residual_n: float
    names: tuple[str, ...]

    def as_dict(self) -> dict[str, float]:
        return {n: float(v) for n, v in zip(self.names, self.params)}


def fit_linear_feel(x: np.ndarray, xd: np.ndarray, force: np.ndarray) -> Fit:
    """Eq. 10: F = C1 x + C2 dx/dt."""
    a = np.column_stack([x, xd])
    coef, *_ = np.linalg.lstsq(a, force, rcond=None)
    res = force - a @ coef
    return Fit(coef, float(np.sqrt(np.mean(res**2))), ("c1_n_per_m", "c2_n_s_per_m"))


def fit_booster_feel(x: np.ndarray, xd: np.ndarray, force: np.ndarray, c3: float = 1.0,
                     guess: np.ndarray | None = None) -> Fit:
    """Eq. 8 with C3 held fixed; returns all nine coefficients (C3 as given)."""
    x = np.asarray(x, float)
    xd = np.asarray(xd, float)
    force = np.asarray(force, float)
    xmax = float(np.max(x))
    xmin = float(np.min(x))
    if guess is None:
        # a gentle progressive start: poles well outside the data on either side
        guess = np.array([1.0, c3 * (0.5 * (xmax - xmin) + 0.01), 1.0, c3 * xmax * 1.2 + 0.01, 0.0,
                          (force.max() - force.min()) / max(xmax - xmin, 1e-6), 10.0, 1.0])

    def model(p: np.ndarray) -> np.ndarray:
        c1, c2, c4, c5, c6, c7, c8, c9 = p
        return booster_force_array((c1, c2, c3, c4, c5, c6, c7, c8, c9), x, xd)

    # the poles must stay outside the data: C2 + C3 x > 0 and C5 - C3 x > 0
    lo = np.array([-np.inf, -c3 * xmin + 1e-6, -np.inf, c3 * xmax + 1e-6, -np.inf, -np.inf, -np.inf, -np.inf])
    hi = np.full(8, np.inf)
    g = np.clip(guess, lo + 1e-9, hi)
    sol = least_squares(lambda p: model(p) - force, g, bounds=(lo, hi), x_scale="jac", max_nfev=20000,
                        xtol=1e-14, ftol=1e-14, gtol=1e-14)
    c1, c2, c4, c5, c6, c7, c8, c9 = sol.x
    params = np.array([c1, c2, c3, c4, c5, c6, c7, c8, c9])
    rms = float(np.sqrt(np.mean(sol.fun**2)))
    return Fit(params, rms, tuple(f"c{i}" for i in range(1, 10)))
