"""The scores of sec. 4.3 at their edges.

Road-condition estimate: +2 correct and certain, +1 correct and uncertain, 0 undeterminable,
-1 incorrect and uncertain ("maybe dry" on a wet road, the paper's example), -2 incorrect and
certain.  Situation adaptation: gentle 2 (1 - d/h) for d < h, else 0; emergency 2 without a
collision, 2 (1 - v / 48 km/h) for a collision at v < 48 km/h, else 0; our decisions: a
collision in a gentle situation and a trial that never stops score 0.
"""

from __future__ import annotations

import math

import pytest

from bbw_sim.session.scoring import (
    ADAPTATION_MAX_POINTS,
    COLLISION_SPEED_LIMIT_M_S,
    Response,
    adaptation_from_summary,
    adaptation_score,
    road_score,
)

H = 2.0 * 100 / 3.6  # m, the paper's initial headway: 2 s at 100 km/h
V48 = 48 / 3.6  # m/s, 48 km/h


# --------------------------------------------------------------------------- road-condition estimate
ROAD_TABLE = [  # (response, road wet/icy, points)
    (Response.DEFINITELY_DRY, False, +2),
    (Response.MAYBE_DRY, False, +1),
    (Response.UNDETERMINABLE, False, 0),
    (Response.MAYBE_WET, False, -1),
    (Response.DEFINITELY_WET, False, -2),
    (Response.DEFINITELY_DRY, True, -2),
    (Response.MAYBE_DRY, True, -1),  # the paper's example: "maybe dry" on a wet road is -1
    (Response.UNDETERMINABLE, True, 0),
    (Response.MAYBE_WET, True, +1),
    (Response.DEFINITELY_WET, True, +2),
]


@pytest.mark.parametrize(
    "response, wet, points", ROAD_TABLE, ids=[f"{r.name}-{'wet' if w else 'dry'}" for r, w, _ in ROAD_TABLE]
)
def test_road_score_table(response, wet, points):
    assert road_score(response, wet) == points
    assert road_score(int(response), wet) == points  # the display's key 1-5


def test_the_responses_are_the_display_keys():
    assert [r.value for r in Response] == [1, 2, 3, 4, 5]
    assert [r.name for r in Response] == [
        "DEFINITELY_DRY",
        "MAYBE_DRY",
        "UNDETERMINABLE",
        "MAYBE_WET",
        "DEFINITELY_WET",
    ]


@pytest.mark.parametrize("bad", [0, 6, -1, True, 2.0, "2", None])
def test_a_response_outside_1_to_5_is_refused(bad):
    with pytest.raises(ValueError):
        road_score(bad, True)


# --------------------------------------------------------------------------- situation adaptation: gentle
def gentle(d, stopped=True, collided=False, v=None):
    return adaptation_score("gentle", d, H, collided, v, stopped)


def emergency(v=None, collided=False, stopped=True, d=10.0):
    return adaptation_score("emergency", d, H, collided, v, stopped)


def test_gentle_stop_at_the_lead_car_scores_the_maximum():
    assert gentle(0.0) == 2.0 == ADAPTATION_MAX_POINTS


def test_gentle_formula_inside():
    assert gentle(H / 4) == pytest.approx(1.5)
    assert gentle(4.3) == pytest.approx(2 * (1 - 4.3 / H))


def test_gentle_stop_at_the_initial_headway_scores_zero():
    assert gentle(H) == 0.0
    assert gentle(H * (1 - 1e-9)) == pytest.approx(0.0, abs=1e-8)
    assert gentle(H * (1 - 1e-9)) > 0.0  # just inside: the formula, continuous at d = h


def test_gentle_stop_beyond_the_initial_headway_scores_zero():
    assert gentle(H + 0.1) == 0.0
    assert gentle(3 * H) == 0.0


def test_gentle_collision_scores_zero_whatever_the_speed():
    assert gentle(None, stopped=False, collided=True, v=0.5) == 0.0
    assert gentle(None, stopped=False, collided=True, v=20.0) == 0.0
    assert gentle(2.0, stopped=True, collided=True, v=0.3) == 0.0  # hit during the hold after the stop


def test_gentle_without_a_stop_scores_zero():
    assert gentle(None, stopped=False) == 0.0
    assert gentle(math.nan, stopped=False) == 0.0  # the summary writes NaN for "never stopped"


# --------------------------------------------------------------------------- situation adaptation: emergency
def test_emergency_without_collision_scores_two():
    assert emergency() == 2.0
    assert emergency(d=50.0) == 2.0  # however far: only a collision costs points


def test_emergency_collision_formula():
    assert emergency(v=V48 / 2, collided=True, stopped=False) == pytest.approx(1.0)
    assert emergency(v=0.0, collided=True, stopped=False) == pytest.approx(2.0)
    assert emergency(v=8.9, collided=True, stopped=False) == pytest.approx(2 * (1 - 8.9 * 3.6 / 48))


def test_emergency_collision_at_48_km_h_scores_zero():
    assert COLLISION_SPEED_LIMIT_M_S == pytest.approx(13.3333, abs=1e-4)
    assert emergency(v=V48, collided=True, stopped=False) == 0.0


def test_emergency_collision_just_below_48_km_h_scores_just_above_zero():
    s = emergency(v=V48 - 1e-6, collided=True, stopped=False)
    assert 0.0 < s < 1e-6
    assert emergency(v=V48 - 0.1, collided=True, stopped=False) == pytest.approx(2 * 0.1 / V48)


def test_emergency_collision_above_48_km_h_scores_zero():
    assert emergency(v=V48 + 0.01, collided=True, stopped=False) == 0.0
    assert emergency(v=27.8, collided=True, stopped=False) == 0.0


def test_emergency_without_a_stop_scores_zero():
    assert emergency(stopped=False, d=None) == 0.0


# --------------------------------------------------------------------------- inputs
@pytest.mark.parametrize(
    "call",
    [
        lambda: adaptation_score("moderate", 5.0, H, False, None, True),
        lambda: adaptation_score("gentle", None, H, False, None, True),  # stopped without a distance
        lambda: adaptation_score("gentle", -1.0, H, False, None, True),
        lambda: adaptation_score("emergency", None, H, True, None, False),  # collision without a speed
        lambda: adaptation_score("emergency", None, H, True, math.nan, False),
        lambda: adaptation_score("gentle", 5.0, 0.0, False, None, True),
    ],
)
def test_contradicting_inputs_are_refused(call):
    with pytest.raises(ValueError):
        call()


def test_from_a_trial_summary():
    nan = math.nan
    stopped = {"outcome": "stopped", "stop_gap_m": H / 2, "collision_speed_m_s": nan}
    hit = {"outcome": "collision", "stop_gap_m": nan, "collision_speed_m_s": V48 / 4}
    timeout = {"outcome": "timeout", "stop_gap_m": nan, "collision_speed_m_s": nan}
    assert adaptation_from_summary("gentle", stopped, H) == pytest.approx(1.0)
    assert adaptation_from_summary("emergency", stopped, H) == 2.0
    assert adaptation_from_summary("emergency", hit, H) == pytest.approx(1.5)
    assert adaptation_from_summary("gentle", hit, H) == 0.0
    assert adaptation_from_summary("gentle", timeout, H) == 0.0
    assert adaptation_from_summary("emergency", timeout, H) == 0.0


def test_scores_of_simulated_trials(cfg):
    """The summary of a real trial scores inside [0, 2], by the own car's speed at a collision."""
    from bbw_sim.timebase.simulated import run_trial
    from bbw_sim.trial import TrialSpec

    r = run_trial(cfg, TrialSpec(1, "emergency-wet", 0))
    meta, summ = r.metadata, r.summary
    s = adaptation_from_summary(meta["lead_behaviour"], summ, meta["initial_gap_m"])
    if summ["outcome"] == "collision":
        assert s == pytest.approx(max(0.0, 2 * (1 - summ["collision_speed_m_s"] / V48)))
    assert 0.0 <= s <= 2.0
