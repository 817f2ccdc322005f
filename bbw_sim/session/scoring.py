"""The two scores of section 4.3: the road-condition estimate and the situation adaptation.

Road-condition estimate (sec. 4.3)::

    "In the experiments, the driver was asked to estimate the road surface condition and
    decide whether it was dry or wet/icy.  The driver's estimates were rated on a
    five-point scale.  The driver could choose one of five different responses:
    definitely dry, maybe dry, undeterminable, maybe wet/icy, and definitely wet/icy.
    The driver's estimates were scored as follows.
      - Correct with certainty: +2 points
      - Correct but without certainty: +1 point
      - Indecisive: 0 point
      - Incorrect with no certainty: -1 point
      - Incorrect with no certainty: -2 point
    For example, if the driver chose "maybe dry" as his response, while the actual road
    condition was wet, the score for his estimation was -1."

The list prints "Incorrect with no certainty" twice.  The scale is symmetric and the
example fixes the reading: an *uncertain* wrong answer ("maybe dry" on a wet road) is -1,
so the -2 line is "incorrect with certainty" ("definitely dry" on a wet road).

Situation adaptation (sec. 4.3)::

    "In the emergency braking situation, the driver's task was to avoid rear-end
    collisions.  In the gentle braking situation, the driver's task was to stop the car
    as close to the lead car as possible without collision.  Either collision with the
    lead car or excessive braking in the gentle braking situation was considered to be
    a failure in situation adaptation.  The rating system for the situation adaptation
    experiment is as follows:
      - Gentle braking
        (1) Distance to lead car when stopped < Initial headway:
            Rate = 2 x (1 - Distance to lead car when stopped / Initial headway)
        (2) Distance to lead car when stopped > Initial headway: Rate = 0
      - Emergency braking
        (1) No collision occurred: Rate = 2
        (2) Speed at collision < 48 km/h: Rate = 2 x (1 - Speed at collision / 48 km/h)
        (3) Speed at collision > 48 km/h: Rate = 0"

Our decisions where the paper is silent (each also in :func:`adaptation_score`):

* **The boundaries** d = h and v = 48 km/h score 0: both formulas are 0 there, so the
  rating is continuous and the paper's strict "<" / ">" leave no gap.
* **A collision in a gentle situation scores 0**: the paper calls it "a failure in
  situation adaptation", the same word it uses for excessive braking, which scores 0.
* **A trial that never stops (a timeout, no collision) scores 0 in both situations**:
  the driver neither stopped behind the lead car (gentle: there is no "distance when
  stopped") nor resolved the emergency; the paper's "no collision occurred: 2" rates a
  driver who stopped without hitting the lead car, and a trial cut off by the
  scenario's ``max_trial_s`` is no such stop.  Scoring it 2 would reward creeping.
* **"Speed at collision" is the own car's speed over ground** (the trial summary's
  ``collision_speed_m_s``), not the speed relative to the lead car
  (``collision_relative_speed_m_s``): the paper says "speed at collision" of the
  driven car, and its 48 km/h is 30 mph, the speed of the frontal crash test into a
  fixed barrier (US FMVSS 208), i.e. the speed of the car itself.  In our emergency
  situations the lead car has usually stopped before a collision, so the two mostly agree.
* **A collision after the stop** (during the scenario's ``stopped_hold_s``) is a
  collision: the collision rule applies.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from enum import IntEnum
from typing import Any

#: points, a correct road-condition estimate given with certainty (sec. 4.3: "Correct with
#: certainty: +2 points"); an incorrect certain one scores minus this.
ROAD_CERTAIN_POINTS = 2
#: points, a correct estimate without certainty (sec. 4.3: "Correct but without certainty:
#: +1 point"); an incorrect uncertain one scores minus this ("maybe dry" on a wet road: -1).
ROAD_UNCERTAIN_POINTS = 1
#: points, the top situation-adaptation rate (sec. 4.3: "No collision occurred: Rate = 2",
#: and the factor 2 of both formulas).
ADAPTATION_MAX_POINTS = 2.0
#: km/h, the collision speed at and above which an emergency scores 0 (sec. 4.3: "Speed at
#: collision > 48 km/h: Rate = 0"; 48 km/h = 30 mph).
COLLISION_SPEED_LIMIT_KM_H = 48.0
#: m/s, the same limit in SI units (48 km/h / 3.6 = 13.33 m/s).
COLLISION_SPEED_LIMIT_M_S = COLLISION_SPEED_LIMIT_KM_H / 3.6
#: The lead-car behaviours the adaptation rating knows (the scenario's ``behaviours``).
GENTLE = "gentle"
EMERGENCY = "emergency"
LEADS = (GENTLE, EMERGENCY)


class Response(IntEnum):
    """The five responses of sec. 4.3, numbered as the display's keys 1-5."""

    DEFINITELY_DRY = 1
    MAYBE_DRY = 2
    UNDETERMINABLE = 3
    MAYBE_WET = 4
    DEFINITELY_WET = 5


def _response(value: int) -> Response:
    if isinstance(value, bool) or not isinstance(value, int):
        raise ValueError(f"a road-condition response is an integer 1-5, got {value!r}")
    try:
        return Response(value)
    except ValueError:
        raise ValueError(f"a road-condition response is an integer 1-5, got {value!r}") from None


def road_score(response: int, road_wet_icy: bool) -> int:
    """Points for one road-condition estimate (sec. 4.3): +2 correct and certain, +1 correct
    and uncertain, 0 undeterminable, -1 incorrect and uncertain, -2 incorrect and certain.

    ``response`` is a :class:`Response` (or its key, 1-5); ``road_wet_icy`` the truth (the
    road surface's ``wet_icy`` flag in vehicle.yaml).  Raises ``ValueError`` for any other response.
    """
    r = _response(response)
    if r is Response.UNDETERMINABLE:
        return 0
    says_wet = r in (Response.MAYBE_WET, Response.DEFINITELY_WET)
    certain = r in (Response.DEFINITELY_DRY, Response.DEFINITELY_WET)
    points = ROAD_CERTAIN_POINTS if certain else ROAD_UNCERTAIN_POINTS
    return points if says_wet == bool(road_wet_icy) else -points


def _finite(x: float | None) -> float | None:
    """``None`` for a missing value (``None`` or NaN, as the trial summary writes it)."""
    if x is None:
        return None
    x = float(x)
    return None if math.isnan(x) else x


def adaptation_score(
    lead: str,
    stop_gap_m: float | None,
    initial_headway_m: float,
    collided: bool,
    collision_speed_m_s: float | None,
    stopped: bool,
) -> float:
    """The situation-adaptation rate of one trial (sec. 4.3), from 0 to 2 points.

    * ``lead``: the lead car's behaviour, ``"gentle"`` or ``"emergency"``;
    * ``stop_gap_m``: d, the distance to the lead car when the own car stopped (m);
      ``None`` or NaN when it never stopped;
    * ``initial_headway_m``: h, the initial headway distance (m; 2 s x 100 km/h = 55.6 m);
    * ``collided``: whether the own car hit the lead car;
    * ``collision_speed_m_s``: the **own car's** speed over ground at the collision (m/s;
      the trial summary's ``collision_speed_m_s``, not its relative speed); ``None`` or
      NaN without a collision;
    * ``stopped``: whether the own car stopped (the trial's ``stop`` event).

    Gentle: 2 (1 - d/h) if d < h, else 0; a collision or no stop scores 0.
    Emergency: 2 with no collision, 2 (1 - v / 48 km/h) for a collision at v < 48 km/h,
    else 0; no collision and no stop (a timeout) scores 0.  (Reasons in the module's docstring.)
    Raises ``ValueError`` for an unknown ``lead`` and for inputs that contradict each other.
    """
    if lead not in LEADS:
        raise ValueError(f"lead behaviour '{lead}' has no adaptation rating; known: {', '.join(LEADS)}")
    h = float(initial_headway_m)
    if not (h > 0 and math.isfinite(h)):
        raise ValueError(f"the initial headway must be a positive distance in m, got {initial_headway_m!r}")
    if collided:
        v = _finite(collision_speed_m_s)
        if v is None or v < 0:
            raise ValueError(f"a collision needs its speed (m/s, >= 0), got {collision_speed_m_s!r}")
        if lead == GENTLE:
            return 0.0  # "collision with the lead car ... in the gentle braking situation ... a failure"
        if v >= COLLISION_SPEED_LIMIT_M_S:
            return 0.0
        return ADAPTATION_MAX_POINTS * (1.0 - v / COLLISION_SPEED_LIMIT_M_S)
    if not stopped:
        return 0.0  # a timeout: no stop, no resolved situation
    if lead == EMERGENCY:
        return ADAPTATION_MAX_POINTS
    d = _finite(stop_gap_m)
    if d is None or d < 0:
        raise ValueError(f"a stop without collision needs its distance to the lead car (m, >= 0), got {stop_gap_m!r}")
    if d >= h:
        return 0.0  # "excessive braking"
    return ADAPTATION_MAX_POINTS * (1.0 - d / h)


def adaptation_from_summary(lead: str, summary: Mapping[str, Any], initial_headway_m: float) -> float:
    """:func:`adaptation_score` of a trial summary (``outcome`` stopped / collision / timeout,
    ``stop_gap_m``, ``collision_speed_m_s``: the keys of ``SimCore.summary()``)."""
    outcome = summary.get("outcome")
    collided = outcome == "collision"
    stopped = outcome == "stopped" or (collided and _finite(summary.get("stop_gap_m")) is not None)
    return adaptation_score(
        lead, summary.get("stop_gap_m"), initial_headway_m, collided, summary.get("collision_speed_m_s"), stopped
    )
