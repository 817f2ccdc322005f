"""The simulated subject's answer to the road question.

After each braking situation the subject is asked whether the road was dry or wet/icy and
answers on the five-point scale of sec. 4.3 (1 definitely dry ... 5 definitely wet/icy).  The
simulated subject answers from what it *felt and saw* in that trial, never from the config:
:func:`trial_evidence` reads only the perceivable columns of the trial log
(``pedal_stroke_m``, ``pedal_velocity_m_s``, ``pad_force_n``, ``speed_m_s``, ``t_s``, ``phase``)
and :class:`RoadJudge` sees only the resulting :class:`Evidence`.  ``abs_active``,
``stiffness_scale``, ``vibration_n``, the model and the road are never read: Models 3 and 4
can be easier to read than Models 1, 2 and 5 only through what the pedal does to the foot.

The cues (one trial, while the subject follows, brakes or stands with the pedal pressed)
-----------------------------------------------------------------------------------------
* **Force at stroke** (the pedal's stiffness): in each stroke bin (``stroke_bin_edges_m``)
  the median pad force while the pedal is *held* (stroke rate below ``held_rate_m_s``, so the
  pedal's damping and the leg's inertia are out of it), where the pedal was held at least
  ``min_bin_time_s``.  Bins from ``end_stop_from_m`` on are left out: there the foot pushes on
  the end stop, not on the feel.  A softer pedal gives less force at the same stroke.  The
  foot feels ``pad_force_n``; a log without it (a rig without a force sensor) falls back to
  the rendered ``pedal_force_n``.
* **Deceleration at stroke** (what the car gave for the pedal): in the same bins, the median
  deceleration read from the speedometer, -dv/dt over ``decel_window_s``, while the pedal is
  held and the car moves faster than ``min_speed_m_s``; the last bin (the pedal at the floor)
  counts here.  A wet/icy road gives less once the tyre reaches its friction limit; in gentle
  braking below that limit both roads give the same deceleration, and nothing tells them apart.
* **Pulsation**: the pad force band-passed to ``pulsation_band_hz`` (the ABS cycle is 5-15 Hz,
  brake.yaml), its amplitude (2 sqrt 2 RMS, a sine's peak to peak) in windows of
  ``pulsation_window_s`` relative to the window's mean force; the cue is the level kept for at
  least ``pulsation_min_s`` (a single transient, such as Model 3's pedal yielding, is no pulsation).

The judge
---------
Perception noise follows Weber's law: a cue is perceived as ``c * exp(s * N(0, 1))`` with
``s = ln(1 + w)``, ``w`` the cue's Weber fraction (the JND as a fraction of the reference),
one draw per cue and trial.  The evidence of a cue is its log ratio to the learned reference in
JND units, ``ln(c / ref) / s`` (weighted over the bins by the time held in each), so one JND of
difference is one unit of evidence and the perception noise has an SD of one unit.
The force-at-stroke cue uses the *stiffness* Weber fraction (stiffness is judged from force and
displacement together and is discriminated worse than force alone: Jones & Hunter 1990).

Evidence for wet/icy, in JND units::

    E = -e_force - e_decel + pulsation_evidence_jnd * [pulsation perceived above force_weber_fraction]

(less force for the stroke: a softer pedal; less deceleration for the stroke: less grip; a
pulsation: ABS works, i.e. the wheels reached the road's limit, which happens on both roads in
an emergency: weak evidence).  The answer: ``|E| < maybe_jnd`` undeterminable (3); from
``maybe_jnd`` on "maybe" (2 or 4); from ``definitely_jnd`` on "definitely" (1 or 5), so the
certainty follows the strength of the evidence.

Learning (practice)
-------------------
A real subject gets no feedback on the road in practice (sec. 4.3).  :meth:`RoadJudge.learn`
takes the evidence of each practice trial, perceived with the same noise, and learns a
reference per cue and stroke bin over the practice trials that visited the bin:

* force: the *median*, the pedal as it usually is.  Practice mixes models and roads, but a pedal
  is softened in a minority of trials and never stiffened, so the median is the nominal pedal
  and only a softer one is a deviation.
* deceleration: the *midrange*, halfway in JND (the geometric mean) between the least and the
  most the car gave at that stroke.  Once the tyre reaches its limit the two roads give two
  levels of deceleration; the criterion sits between them whatever their mix in practice (a
  median would sit in whichever road happened to be the majority at that stroke: soft pedals on
  wet roads visit the deep strokes more often), so more than it reads dry and less reads wet.
  Where practice met one level only (gentle braking, below the limit), least and most agree
  and the cue gives no evidence.

A bin the practice never visited takes its reference by linear interpolation
between visited bins; deeper than any, the reference of the deepest visited bin (force and
deceleration only grow with the stroke, so less than that is surely less: a conservative
reference); shallower than any, none: the cue gives no evidence there.

What comes out (simulated drivers 1-8, two seeds, the four situations: 64 trials per model)
-------------------------------------------------------------------------------------------
Mean road score, after 5 mixed practice trials / after the protocol's 20: Model 1 0.55/0.59,
Model 2 0.60/0.64, Model 3 0.62/0.58, Model 4 1.03/0.94, Model 5 0.58/0.59.  Model 4 reads
better, chiefly in gentle braking on a wet road (the soft pedal: about 3 JND; the deceleration
says nothing there, both roads give what was asked).  In an emergency every model reads from
the deceleration.  Model 3 does not read better than Models 1, 2 and 5: its pedal softens when
ABS engages, which with these drivers happens on both roads at 9-10 cm of stroke, at the end
stop, where a held force cannot be compared (tests/session/test_subject.py prints the numbers).

All parameters, with their sources, are the ``road_judgement`` section of driver.yaml.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from ..phases import Phase

if TYPE_CHECKING:
    from ..config.schema import RoadJudgement

#: The phases in which the subject's pedal and car count as felt (it follows, brakes or stands).
FELT_PHASES = (int(Phase.FOLLOWING), int(Phase.BRAKING), int(Phase.STOPPED))


@dataclass(frozen=True)
class Evidence:
    """What one trial let the subject feel and see: perceivable cues only, no config.

    The bins are those of ``stroke_bin_edges_m``; ``nan`` where the pedal was not held there."""

    stroke_m: tuple[float, ...]  # m, centre of each stroke bin
    force_n: tuple[float, ...]  # N, median pad force while held in the bin (nan: no force cue there)
    force_s: tuple[float, ...]  # s, time the pedal was held in the bin (force cue)
    decel_m_s2: tuple[float, ...]  # m/s^2, median deceleration while held in the bin (nan: none)
    decel_s: tuple[float, ...]  # s, time the pedal was held in the bin with the car moving
    pulsation_ratio: float  # -, pulsation amplitude / pad force, the level kept for pulsation_min_s (0: none)


def _column(rows: Mapping[str, np.ndarray], name: str) -> np.ndarray:
    return np.asarray(rows[name], dtype=float)


def _binned(
    x: np.ndarray, y: np.ndarray, mask: np.ndarray, edges: np.ndarray, dt: float, min_s: float
) -> tuple[np.ndarray, np.ndarray]:
    """Median of ``y`` and time spent, per stroke bin, over the samples in ``mask``."""
    nb = len(edges) - 1
    med = np.full(nb, np.nan)
    idx = np.digitize(x, edges) - 1  # bin b holds edges[b] <= x < edges[b+1]
    keep = mask & (idx >= 0) & (idx < nb)
    bins = idx[keep]
    counts = np.bincount(bins, minlength=nb)[:nb]
    time = counts * dt
    order = np.argsort(bins, kind="stable")  # each bin's samples together, in time order
    groups = np.split(y[keep][order], np.cumsum(counts)[:-1])
    for b in np.flatnonzero(time >= min_s):
        med[b] = float(np.median(groups[b]))
    return med, time


@functools.lru_cache(maxsize=8)
def _band_filter(lo_hz: float, hi_hz: float, fs_hz: float) -> np.ndarray:
    """The pulsation band's 2nd-order Butterworth band-pass as second-order sections (designed once)."""
    from scipy import signal

    return signal.butter(2, [lo_hz, hi_hz], btype="bandpass", fs=fs_hz, output="sos")


def _pulsation_ratio(force: np.ndarray, pressed: np.ndarray, dt: float, p: RoadJudgement) -> float:
    from scipy import signal

    fs = 1.0 / dt
    lo, hi = p.pulsation_band_hz
    hi = min(hi, 0.45 * fs)
    n_win = max(1, int(round(p.pulsation_window_s / dt)))
    if len(force) < 4 * n_win or lo >= hi:
        return 0.0
    sos = _band_filter(float(lo), float(hi), fs)
    band = signal.sosfiltfilt(sos, np.where(np.isfinite(force), force, 0.0))
    m = len(force) // n_win  # whole windows, one per row
    held = pressed[: m * n_win].reshape(m, n_win).all(axis=1)
    means = force[: m * n_win].reshape(m, n_win)[held].mean(axis=1)
    power = (band[: m * n_win].reshape(m, n_win)[held] ** 2).mean(axis=1)
    ratios = [2.0 * math.sqrt(2.0) * math.sqrt(float(pw)) / float(mean) for mean, pw in zip(means, power) if mean > 0]
    k = int(math.ceil(p.pulsation_min_s / (n_win * dt)))
    if len(ratios) < k:
        return 0.0
    return float(np.sort(ratios)[-k])  # the level the pulsation kept in at least k windows


def trial_evidence(rows: Mapping[str, np.ndarray], params: RoadJudgement) -> Evidence:
    """The cues of one trial from its log rows (a dict of arrays, as :func:`bbw_sim.io.triallog.read_rows`
    gives, or the :class:`~bbw_sim.trial.LogRow` columns).  Reads only what the subject can perceive."""
    p = params
    t = _column(rows, "t_s")
    x = _column(rows, "pedal_stroke_m")
    rate = _column(rows, "pedal_velocity_m_s")
    v = _column(rows, "speed_m_s")
    phase = _column(rows, "phase")
    force = _column(rows, "pad_force_n")
    if not np.isfinite(force).any():  # no force sensor: the rendered feel is what the foot gets
        force = _column(rows, "pedal_force_n")
    edges = np.asarray(p.stroke_bin_edges_m, dtype=float)
    centres = tuple(float(c) for c in 0.5 * (edges[:-1] + edges[1:]))
    nb = len(centres)
    if len(t) < 2:
        empty = (math.nan,) * nb
        return Evidence(centres, empty, (0.0,) * nb, empty, (0.0,) * nb, 0.0)
    dt = float(np.median(np.diff(t)))
    felt = np.isin(phase, FELT_PHASES)
    pressed = felt & (x >= edges[0])
    held = pressed & (np.abs(rate) < p.held_rate_m_s) & np.isfinite(force)

    # force at stroke, below the end stop
    f_med, f_time = _binned(x, force, held & (x < p.end_stop_from_m), edges, dt, p.min_bin_time_s)

    # deceleration at stroke, from the speedometer over decel_window_s (centred difference)
    h = max(1, int(round(0.5 * p.decel_window_s / dt)))
    decel = np.full(len(v), np.nan)
    if len(v) > 2 * h:
        decel[h:-h] = -(v[2 * h :] - v[: -2 * h]) / (t[2 * h :] - t[: -2 * h])
    moving = held & (v > p.min_speed_m_s) & np.isfinite(decel)
    d_med, d_time = _binned(x, decel, moving, edges, dt, p.min_bin_time_s)

    puls = _pulsation_ratio(force, pressed, dt, p)
    return Evidence(
        centres,
        tuple(map(float, f_med)),
        tuple(map(float, f_time)),
        tuple(map(float, d_med)),
        tuple(map(float, d_time)),
        puls,
    )


def _log_evidence(values: np.ndarray, weights: np.ndarray, stroke: np.ndarray, ref: np.ndarray) -> float | None:
    """Time-weighted mean of ln(value / reference) over the bins with a reference (interpolated
    linearly between visited bins, held at the deepest one beyond it, none below the shallowest);
    None when there is no such bin."""
    known = np.isfinite(ref) & (ref > 0)
    if not known.any():
        return None
    ks = stroke[known]
    r = np.interp(stroke, ks, ref[known], left=np.nan, right=ref[known][-1])
    use = np.isfinite(values) & (values > 0) & np.isfinite(r) & (weights > 0)
    if not use.any():
        return None
    return float(np.sum(weights[use] * np.log(values[use] / r[use])) / np.sum(weights[use]))


@dataclass
class RoadJudge:
    """The simulated subject's road judgement: :meth:`learn` in practice, :meth:`respond` after each trial.

    ``rng`` draws the perception noise (seed it from the session's seed)."""

    params: RoadJudgement
    rng: np.random.Generator
    _force: list[np.ndarray] = field(default_factory=list, repr=False)
    _decel: list[np.ndarray] = field(default_factory=list, repr=False)
    #: the references learned so far (cue name, bins -> reference), made once per practice set: every
    #: experiment trial reads the same ones (two nanmedians of the stack a trial, 0.6 ms, otherwise)
    _refs: dict[tuple[str, int], np.ndarray] = field(default_factory=dict, repr=False)

    def _sigma(self, weber: float) -> float:
        return math.log1p(weber)

    def _perceived(self, values: Sequence[float], weber: float) -> np.ndarray:
        return np.asarray(values, dtype=float) * math.exp(self._sigma(weber) * self.rng.standard_normal())

    def learn(self, evidence: Evidence) -> None:
        """Add one practice trial to the reference (no feedback on its road)."""
        p = self.params
        self._force.append(self._perceived(evidence.force_n, p.stiffness_weber_fraction))
        self._decel.append(self._perceived(evidence.decel_m_s2, p.decel_weber_fraction))
        self._refs.clear()

    @staticmethod
    def _reference(trials: list[np.ndarray], nb: int, rule: str) -> np.ndarray:
        """The learned reference per bin over the practice trials that visited it: ``median``
        (the usual value) or ``midrange`` (halfway in JND between the least and the most)."""
        if not trials:
            return np.full(nb, np.nan)
        stack = np.vstack(trials)
        out = np.full(nb, np.nan)
        seen = np.isfinite(stack).any(axis=0)
        if rule == "median":
            out[seen] = np.nanmedian(stack[:, seen], axis=0)
        else:
            out[seen] = np.sqrt(np.nanmin(stack[:, seen], axis=0) * np.nanmax(stack[:, seen], axis=0))
        return out

    def cue_evidence(self, evidence: Evidence) -> dict[str, float]:
        """Each cue's evidence in JND units (positive: more than usual), as perceived this time
        (draws the noise), and the pulsation as perceived (a fraction of the force)."""
        p = self.params
        stroke = np.asarray(evidence.stroke_m)
        nb = len(stroke)
        out: dict[str, float] = {}
        for name, trials, rule, values, weights, weber in (
            ("force", self._force, "median", evidence.force_n, evidence.force_s, p.stiffness_weber_fraction),
            ("decel", self._decel, "midrange", evidence.decel_m_s2, evidence.decel_s, p.decel_weber_fraction),
        ):
            ref = self._refs.get((name, nb))
            if ref is None:
                ref = self._refs[(name, nb)] = self._reference(trials, nb, rule)
            e = _log_evidence(np.asarray(values, float), np.asarray(weights, float), stroke, ref)
            out[name] = 0.0 if e is None else e / self._sigma(weber) + float(self.rng.standard_normal())
        out["pulsation"] = evidence.pulsation_ratio * math.exp(
            self._sigma(p.force_weber_fraction) * self.rng.standard_normal()
        )
        return out

    def wet_evidence(self, evidence: Evidence) -> float:
        """Evidence for a wet/icy road in JND units (negative: for dry)."""
        p = self.params
        c = self.cue_evidence(evidence)
        pulsation = p.pulsation_evidence_jnd if c["pulsation"] > p.force_weber_fraction else 0.0
        return -c["force"] - c["decel"] + pulsation

    def respond(self, evidence: Evidence) -> int:
        """The answer to the road question, 1 definitely dry ... 5 definitely wet/icy (sec. 4.3)."""
        p = self.params
        e = self.wet_evidence(evidence)
        if abs(e) < p.maybe_jnd:
            return 3
        certain = abs(e) >= p.definitely_jnd
        if e > 0:
            return 5 if certain else 4
        return 1 if certain else 2
