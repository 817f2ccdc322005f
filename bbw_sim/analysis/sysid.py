"""System identification of pedal feel (sec. 2.1): least squares on (x, dx/dt, F) data.

* eq. 10 is linear in its parameters: ordinary least squares (numpy.linalg.lstsq).
* eq. 8 is non-linear in C2, C3, C5: trust-region least squares
  (scipy.optimize.least_squares).  Eq. 8 is unchanged when C1..C5 are all
  multiplied by the same factor, so C3 is not identifiable on its own: it is
  held at a given value (1 by default) and the other eight are estimated.

Each :class:`Fit` carries what is needed to say how well the data determine it:
the covariance of the estimated parameters, ``s^2 (J^T J)^-1`` with ``J`` the
Jacobian of the residuals at the solution (the regressor matrix for eq. 10) and
``s^2 = SSR / (n - p)``, the number of rows ``n``, the coefficient of
determination R^2 = 1 - SSR / sum((F - mean F)^2), and the two-sided confidence
interval of each parameter from Student's t with ``n - p`` degrees of freedom.
The interval assumes independent, equal-variance residuals: consecutive 1 kHz
samples of a smooth pedal movement are correlated, so on a log it is a lower
bound of the uncertainty, not a guarantee.

A fit whose Jacobian is (numerically) rank deficient -- some combination of
parameters the data do not determine, e.g. no variation of dx/dt apart from x --
raises :class:`SingularFitError` naming the parameters involved.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import stats
from scipy.optimize import least_squares

from ..models.pedal_feel import booster_force_array

#: -, the default two-sided confidence level of the parameter intervals.
CONFIDENCE = 0.95
#: -, a fit is singular when the smallest singular value of the column-scaled Jacobian is below
#: this fraction of the largest: its covariance would carry no significant digit.
SINGULAR_RCOND = 1e-10
#: -, a parameter is named in a singular fit's message when its weight in the null direction
#: (the right singular vector of the smallest singular value, unit length) is at least this.
SINGULAR_NAME_WEIGHT = 0.3

LINEAR_NAMES = ("c1_n_per_m", "c2_n_s_per_m")
BOOSTER_NAMES = tuple(f"c{i}" for i in range(1, 10))
#: eq. 8's C3: 1 by default (it only sets the scale of C1..C5, see the module docstring).
BOOSTER_C3_DEFAULT = 1.0
#: m, how far inside the allowed side of a pole of eq. 8 its bound sits (the poles stay off the domain).
POLE_MARGIN_M = 1e-6
#: The trust-region solver's limits for eq. 8 (evaluations; relative tolerances on x, cost and gradient).
BOOSTER_MAX_NFEV = 20000
BOOSTER_TOL = 1e-14
#: The default start of eq. 8's search: the vacuum and apply chamber terms (N*m), the damping C8 (N*s/m)
#: and C9 (N*s^2/m^2): a gentle progressive feel, its poles well outside the data on either side.
GUESS_C1_N_M = 1.0
GUESS_C4_N_M = 1.0
GUESS_C8_N_S_M = 10.0
GUESS_C9_N_S2_M2 = 1.0
#: Where the start puts the poles: the vacuum pole this fraction of the data's stroke span below it,
#: the apply pole this factor beyond the largest stroke, each plus GUESS_POLE_OFFSET_M.
GUESS_VACUUM_POLE_SPAN = 0.5
GUESS_APPLY_POLE_FACTOR = 1.2
GUESS_POLE_OFFSET_M = 0.01
#: m, the smallest stroke span used for the start's slope (a span of zero would divide by zero).
GUESS_MIN_SPAN_M = 1e-6
#: The lower bound of the start lies this far inside the bounds.
GUESS_INSIDE = 1e-9


class FitError(ValueError):
    """The data cannot be fitted (too few rows for the parameters, or a singular problem)."""


class SingularFitError(FitError):
    """The data do not determine some combination of the parameters (``names``)."""

    def __init__(self, names: tuple[str, ...], rows: int) -> None:
        self.names = names
        self.rows = rows
        super().__init__(
            f"singular fit: the {rows} rows do not determine {', '.join(names)} "
            f"(the data never vary them independently)"
        )


@dataclass(frozen=True)
class Fit:
    """The estimated parameters of one feel, in the order of ``names`` (the config keys).

    ``free`` says which were estimated (eq. 8's C3 is held); ``covariance`` is over the free ones,
    in their order.  Built by hand (no ``covariance``) a Fit has no intervals."""

    params: np.ndarray
    rms_residual_n: float
    names: tuple[str, ...]
    free: tuple[bool, ...] = ()
    covariance: np.ndarray | None = None
    rows: int = 0
    r_squared: float = math.nan
    at_bound: tuple[str, ...] = ()  # free parameters the solver left on a bound (their interval means little)

    def as_dict(self) -> dict[str, float]:
        return {n: float(v) for n, v in zip(self.names, self.params)}

    @property
    def n_free(self) -> int:
        return int(sum(self.free)) if self.free else len(self.names)

    @property
    def dof(self) -> int:
        """Residual degrees of freedom, n - p."""
        return self.rows - self.n_free

    def std_errors(self) -> np.ndarray:
        """The standard error of every parameter (0 for a held one; nan without a covariance)."""
        out = np.zeros(len(self.names))
        if self.covariance is None:
            return np.full(len(self.names), math.nan)
        free = np.array(self.free if self.free else (True,) * len(self.names))
        out[free] = np.sqrt(np.clip(np.diag(self.covariance), 0.0, None))
        return out

    def half_widths(self, confidence: float = CONFIDENCE) -> np.ndarray:
        """The half-width of every parameter's two-sided ``confidence`` interval (t with n - p dof)."""
        if self.dof < 1:
            return np.full(len(self.names), math.nan)
        t = float(stats.t.ppf(0.5 + confidence / 2.0, self.dof))
        return t * self.std_errors()

    def intervals(self, confidence: float = CONFIDENCE) -> tuple[np.ndarray, np.ndarray]:
        """(low, high) of every parameter's two-sided ``confidence`` interval."""
        h = self.half_widths(confidence)
        return self.params - h, self.params + h


def fit_statistics(
    jac: np.ndarray, residuals: np.ndarray, force: np.ndarray, names: tuple[str, ...]
) -> tuple[np.ndarray, float]:
    """(covariance of the free parameters, R^2) from the Jacobian of the residuals at the solution.

    The Jacobian's columns are scaled to unit length before its SVD, so the singular test does not
    depend on the parameters' units; a rank-deficient one raises :class:`SingularFitError`."""
    n, p = jac.shape
    if n <= p:
        raise FitError(f"too few rows: {n} rows for {p} parameters")
    norms = np.linalg.norm(jac, axis=0)
    if not np.all(np.isfinite(jac)) or np.any(norms == 0.0):
        bad = tuple(nm for nm, v in zip(names, norms) if not (np.isfinite(v) and v > 0.0))
        raise SingularFitError(bad or names, n)
    _, s, vt = np.linalg.svd(jac / norms, full_matrices=False)
    if s[-1] < SINGULAR_RCOND * s[0]:
        null = np.abs(vt[-1])
        raise SingularFitError(tuple(nm for nm, w in zip(names, null) if w >= SINGULAR_NAME_WEIGHT), n)
    ssr = float(residuals @ residuals)
    s2 = ssr / (n - p)
    cov = (vt.T / s**2) @ vt / np.outer(norms, norms) * s2
    sst = float(np.sum((force - force.mean()) ** 2))
    r2 = 1.0 - ssr / sst if sst > 0.0 else math.nan
    return cov, r2


def fit_linear_feel(x: np.ndarray, xd: np.ndarray, force: np.ndarray) -> Fit:
    """Eq. 10: F = C1 x + C2 dx/dt."""
    x, xd, force = (np.asarray(a, float) for a in (x, xd, force))
    a = np.column_stack([x, xd])
    if x.size <= a.shape[1]:
        raise FitError(f"too few rows: {x.size} rows for {a.shape[1]} parameters")
    coef, *_ = np.linalg.lstsq(a, force, rcond=None)
    res = force - a @ coef
    cov, r2 = fit_statistics(a, res, force, LINEAR_NAMES)
    return Fit(coef, float(np.sqrt(np.mean(res**2))), LINEAR_NAMES, (True, True), cov, int(x.size), r2)


def fit_booster_feel(
    x: np.ndarray,
    xd: np.ndarray,
    force: np.ndarray,
    c3: float = BOOSTER_C3_DEFAULT,
    guess: np.ndarray | None = None,
    domain: tuple[float, float] | None = None,
) -> Fit:
    """Eq. 8 with C3 held fixed; returns all nine coefficients (C3 as given).

    ``domain`` (m, lowest and highest stroke) is where the fitted surface must stay finite: both
    poles, x = -C2/C3 and x = C5/C3, are kept outside it (default: the data's stroke range; pass
    the pedal's [0, max_stroke_m] when the feel is to be rendered)."""
    x = np.asarray(x, float)
    xd = np.asarray(xd, float)
    force = np.asarray(force, float)
    free_names = tuple(n for n in BOOSTER_NAMES if n != "c3")
    if x.size <= len(free_names):
        raise FitError(f"too few rows: {x.size} rows for {len(free_names)} parameters")
    xmax = float(np.max(x))
    xmin = float(np.min(x))
    lo_x, hi_x = (min(xmin, domain[0]), max(xmax, domain[1])) if domain is not None else (xmin, xmax)
    if guess is None:
        span = max(xmax - xmin, GUESS_MIN_SPAN_M)
        guess = np.array(
            [
                GUESS_C1_N_M,
                c3 * (GUESS_VACUUM_POLE_SPAN * (xmax - xmin) + GUESS_POLE_OFFSET_M) - c3 * lo_x,
                GUESS_C4_N_M,
                c3 * hi_x * GUESS_APPLY_POLE_FACTOR + GUESS_POLE_OFFSET_M,
                0.0,
                (force.max() - force.min()) / span,
                GUESS_C8_N_S_M,
                GUESS_C9_N_S2_M2,
            ]
        )

    def model(p: np.ndarray) -> np.ndarray:
        c1, c2, c4, c5, c6, c7, c8, c9 = p
        return booster_force_array((c1, c2, c3, c4, c5, c6, c7, c8, c9), x, xd)

    # the poles must stay outside the domain: C2 + C3 x > 0 and C5 - C3 x > 0 on it
    lo = np.array(
        [-np.inf, -c3 * lo_x + POLE_MARGIN_M, -np.inf, c3 * hi_x + POLE_MARGIN_M, -np.inf, -np.inf, -np.inf, -np.inf]
    )
    hi = np.full(len(free_names), np.inf)
    g = np.clip(guess, lo + GUESS_INSIDE, hi)
    sol = least_squares(
        lambda p: model(p) - force,
        g,
        bounds=(lo, hi),
        x_scale="jac",
        max_nfev=BOOSTER_MAX_NFEV,
        xtol=BOOSTER_TOL,
        ftol=BOOSTER_TOL,
        gtol=BOOSTER_TOL,
    )
    c1, c2, c4, c5, c6, c7, c8, c9 = sol.x
    params = np.array([c1, c2, c3, c4, c5, c6, c7, c8, c9])
    rms = float(np.sqrt(np.mean(sol.fun**2)))
    cov, r2 = fit_statistics(sol.jac, -sol.fun, force, free_names)
    at_bound = tuple(n for n, a in zip(free_names, sol.active_mask) if a != 0)
    free = tuple(n != "c3" for n in BOOSTER_NAMES)
    return Fit(params, rms, BOOSTER_NAMES, free, cov, int(x.size), r2, at_bound)
