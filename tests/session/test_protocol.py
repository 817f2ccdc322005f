"""The protocol file and its plan.

* the packaged ``park2005`` loads against the packaged config; a bad protocol file is one
  ConfigError line naming the key (unknown key, wrong type, unknown model or situation);
* ``plan()`` is deterministic for a seed, different for another, keeps practice first, runs
  each model x situation exactly ``repeats`` times per experiment, gives distinct seeds, and
  changing one block's size reorders no other block;
* each experiment of park2005, timed with the simulated driver, lasts about its 10 minutes.
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import pytest
import yaml

from bbw_sim.config import default_path, load_config
from bbw_sim.errors import ConfigError, UserError
from bbw_sim.session.protocol import (
    PAPER_SITUATIONS,
    PRACTICE,
    PlannedTrial,
    Protocol,
    breaks_after,
    estimated_duration_s,
    load_protocol,
    packaged_protocol,
    plan,
    resolve_protocol,
)
from bbw_sim.trial.spec import SEED_LIMIT

PARK = default_path("scenarios", "park2005.yaml")


@pytest.fixture(scope="module")
def park() -> Protocol:
    return load_protocol(resolve_protocol("park2005"), load_config())


def small(**over) -> dict:
    """A small valid protocol as data."""
    d = {
        "name": "small",
        "break_s": 0.0,
        "estimate": {"rating_prompt_s": 4.0, "trial_setup_s": 1.0},
        "practice": {"models": [1, 2], "simulated_trials": 3, "ask_road": False},
        "experiments": [
            {
                "name": "one",
                "models": [2, 3],
                "situations": ["gentle-dry", "emergency-wet"],
                "repeats": 2,
                "ask_road": True,
                "target_minutes": 1.0,
            },
            {"name": "two", "models": [4], "repeats": 1, "ask_road": True, "target_minutes": 1.0},
        ],
    }
    d.update(over)
    return d


def write(tmp_path: Path, data, name="p.yaml") -> Path:
    p = tmp_path / name
    p.write_text(data if isinstance(data, str) else yaml.safe_dump(data, sort_keys=False))
    return p


def one_line(tmp_path, cfg, data) -> str:
    p = write(tmp_path, data)
    with pytest.raises(ConfigError) as e:
        load_protocol(p, cfg)
    msg = str(e.value)
    assert "\n" not in msg and str(p) in msg, msg
    return msg


# --------------------------------------------------------------------------- the file
def test_park2005_loads_against_the_packaged_config(park):
    assert park.name == "park2005" and park.break_s == 300.0
    assert [e.name for e in park.experiments] == ["phase-plane", "road-awareness", "situation-adaptation"]
    assert park.experiments[0].models == [2, 3, 4]  # Fig. 12, Table 1
    assert park.experiments[1].models == park.experiments[2].models == [1, 2, 3, 4, 5]
    for e in park.experiments:
        assert e.situations == list(PAPER_SITUATIONS) and e.ask_road and e.target_minutes == 10.0
    assert set(park.practice.models) == {1, 2, 3, 4, 5}


def test_protocol_names_and_paths_resolve(tmp_path):
    assert resolve_protocol("park2005") == packaged_protocol("park2005") == PARK
    p = write(tmp_path, small())
    assert resolve_protocol(str(p)) == p
    with pytest.raises(UserError, match="neither a packaged protocol"):
        resolve_protocol(str(tmp_path / "nope.yaml"))
    with pytest.raises(UserError, match="no packaged protocol"):
        packaged_protocol("park2004")


def test_a_small_file_loads_with_defaults(tmp_path, cfg):
    p = load_protocol(write(tmp_path, small()), cfg)
    assert p.practice.situations == list(PAPER_SITUATIONS) and p.experiments[1].situations == list(PAPER_SITUATIONS)
    assert p.experiments[0].trials == 8 and p.experiments[1].trials == 4


def test_an_unknown_key_is_one_line(tmp_path, cfg):
    d = small()
    d["experiments"][0]["repeat"] = 2
    msg = one_line(tmp_path, cfg, d)
    assert "key 'experiments.0.repeat'" in msg and "unknown key" in msg and "repeats" in msg
    msg = one_line(tmp_path, cfg, small(breaks_s=300))
    assert "key 'breaks_s'" in msg and "unknown key" in msg


@pytest.mark.parametrize(
    "where, key, value",
    [
        ("experiments.0", "repeats", "2"),
        ("experiments.0", "repeats", 2.0),
        ("experiments.0", "ask_road", "yes"),
        ("practice", "simulated_trials", True),
        ("", "break_s", "300"),
        ("experiments.1", "models", [4.0]),
        ("experiments.0", "name", "Phase Plane"),
        ("experiments.0", "repeats", 0),
        ("", "break_s", -1.0),
    ],
)
def test_a_wrong_type_or_value_is_one_line(tmp_path, cfg, where, key, value):
    d = small()
    target = d
    for part in filter(None, where.split(".")):
        target = target[int(part)] if part.isdigit() else target[part]
    target[key] = value
    full = f"{where}.{key}" if where else key
    msg = one_line(tmp_path, cfg, d)
    assert f"key '{full}" in msg, msg


def test_duplicate_and_reserved_names_are_refused(tmp_path, cfg):
    d = small()
    d["experiments"][1]["name"] = "one"
    msg = one_line(tmp_path, cfg, d)
    assert "key 'experiments'" in msg and "one appears more than once" in msg and len(msg) < 300
    d = small()
    d["experiments"][1]["name"] = PRACTICE
    assert "practice block's name" in one_line(tmp_path, cfg, d)
    d = small()
    d["experiments"][0]["models"] = [2, 2]
    assert "experiments.0.models" in one_line(tmp_path, cfg, d)
    msg = one_line(tmp_path, cfg, small(experiments=[]))
    assert "key 'experiments'" in msg and "at least one experiment" in msg


def test_an_unknown_model_names_the_experiment_and_what_exists(tmp_path, cfg):
    d = small()
    d["experiments"][1]["models"] = [4, 9]
    msg = one_line(tmp_path, cfg, d)
    assert "key 'experiments.1.models.1' = 9" in msg and "experiment 'two'" in msg
    assert "1, 2, 3, 4, 5" in msg and "models.yaml" in msg
    d = small()
    d["practice"]["models"] = [0]
    assert "key 'practice.models.0' = 0" in one_line(tmp_path, cfg, d)


def test_an_unknown_situation_names_the_experiment_and_what_exists(tmp_path, cfg):
    d = small()
    d["experiments"][0]["situations"] = ["gentle-dry", "gentle-mud"]
    msg = one_line(tmp_path, cfg, d)
    assert "key 'experiments.0.situations.1' = 'gentle-mud'" in msg and "experiment 'one'" in msg
    assert all(s in msg for s in PAPER_SITUATIONS) and "paper.yaml" in msg


def test_bad_yaml_is_one_line(tmp_path, cfg):
    assert "not valid YAML" in one_line(tmp_path, cfg, "name: [unclosed\n")
    assert "mapping" in one_line(tmp_path, cfg, "- just\n- a list\n")


# --------------------------------------------------------------------------- the plan
def test_plan_is_deterministic_and_seeded(park):
    a, b, c = plan(park, 7), plan(park, 7), plan(park, 8)
    assert a == b
    assert [(t.model, t.situation) for t in a] != [(t.model, t.situation) for t in c]
    assert {t.seed for t in a}.isdisjoint({t.seed for t in c})


def test_plan_shape(park):
    trials = plan(park, 11)
    n_practice = park.practice.simulated_trials
    assert [t.index for t in trials] == list(range(len(trials)))
    assert all(t.practice and t.block == PRACTICE and t.experiment == 0 for t in trials[:n_practice])
    assert not any(t.practice for t in trials[n_practice:])
    assert len(trials) == n_practice + sum(e.trials for e in park.experiments)
    # experiments in file order, each contiguous, each cell exactly `repeats` times
    blocks = [t.block for t in trials[n_practice:]]
    assert list(dict.fromkeys(blocks)) == [e.name for e in park.experiments]
    for k, e in enumerate(park.experiments, start=1):
        mine = [t for t in trials if t.experiment == k]
        assert all(t.block == e.name and t.ask_road == e.ask_road for t in mine)
        assert mine[-1].index - mine[0].index == len(mine) - 1
        assert Counter((t.model, t.situation) for t in mine) == {
            (m, s): e.repeats for m in e.models for s in e.situations
        }
    # practice cycles through models x situations: 20 trials are each cell once
    assert Counter((t.model, t.situation) for t in trials[:n_practice]) == {
        (m, s): 1 for m in park.practice.models for s in park.practice.situations
    }
    seeds = [t.seed for t in trials]
    assert len(set(seeds)) == len(seeds) and all(0 <= s < SEED_LIMIT for s in seeds)
    assert all(isinstance(t, PlannedTrial) and t.spec().seed == t.seed for t in trials)


def test_the_order_is_random_not_sorted(park):
    trials = [t for t in plan(park, 3) if t.experiment == 3]
    cells = [(t.model, t.situation) for t in trials]
    assert cells != sorted(cells) and len(set(cells)) == len(cells)


def test_one_blocks_size_does_not_change_another(tmp_path, cfg):
    base = load_protocol(write(tmp_path, small()), cfg)
    d = small()
    d["experiments"][0]["repeats"] = 5
    bigger = load_protocol(write(tmp_path, d, "q.yaml"), cfg)
    a, b = plan(base, 5), plan(bigger, 5)
    assert [t for t in a if t.experiment == 0] == [t for t in b if t.experiment == 0]
    strip = lambda ts: [(t.block, t.model, t.situation, t.seed, t.ask_road) for t in ts]  # noqa: E731
    assert strip(t for t in a if t.experiment == 2) == strip(t for t in b if t.experiment == 2)


def test_practice_length_keeps_its_prefix_and_the_experiments(park):
    short, default, long = plan(park, 9, practice_trials=5), plan(park, 9), plan(park, 9, practice_trials=47)
    key = lambda t: (t.model, t.situation, t.seed)  # noqa: E731
    assert [key(t) for t in short[:5]] == [key(t) for t in default[:5]] == [key(t) for t in long[:5]]
    assert sum(t.practice for t in long) == 47
    counts = Counter((t.model, t.situation) for t in long[:40])  # two whole rounds of the 20 cells
    assert set(counts.values()) == {2}
    exp = lambda ts: [(t.block, t.model, t.situation, t.seed) for t in ts if not t.practice]  # noqa: E731
    assert exp(short) == exp(default) == exp(long)
    assert not any(t.practice for t in plan(park, 9, practice_trials=0))


@pytest.mark.parametrize("bad", [-1, SEED_LIMIT, 1.5, True, "3"])
def test_a_bad_session_seed_is_refused(park, bad):
    with pytest.raises(UserError):
        plan(park, bad)


def test_breaks_come_between_experiments(park):
    trials = plan(park, 1)
    ends = {k: max(t.index for t in trials if t.experiment == k) for k in (1, 2, 3)}
    assert breaks_after(trials) == {ends[1], ends[2]}
    assert trials[-1].index not in breaks_after(trials)
    assert all(not trials[i].practice for i in breaks_after(trials))  # none after practice


# --------------------------------------------------------------------------- real-time length
def test_each_experiment_lasts_about_its_target(park, cfg):
    """Time one trial of every model x situation with the simulated driver, then estimate each
    experiment of park2005: within 6-14 min, and within 30 % of its target of 10 min."""
    from bbw_sim.timebase.simulated import run_trial
    from bbw_sim.trial import TrialSpec

    trials = plan(park, 2005)
    cells = sorted({(t.model, t.situation) for t in trials if not t.practice})
    sim_s = {(m, s): run_trial(cfg, TrialSpec(m, s, 1000 + i)).duration_s for i, (m, s) in enumerate(cells)}
    assert all(5.0 < v < cfg.scenario.max_trial_s for v in sim_s.values()), sim_s
    for k, e in enumerate(park.experiments, start=1):
        minutes = (
            estimated_duration_s(
                [t for t in trials if t.experiment == k], lambda t: sim_s[(t.model, t.situation)], park.estimate
            )
            / 60.0
        )
        assert 6.0 <= minutes <= 14.0 and abs(minutes - e.target_minutes) <= 0.3 * e.target_minutes, (
            f"{e.name}: about {minutes:.1f} min, target {e.target_minutes} min: change its repeats"
        )
