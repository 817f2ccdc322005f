"""A subject's protocol (sec. 4.3) and its seeded, resumable plan.

A protocol file (``scenarios/park2005.yaml`` is the paper's) says what a session runs:
a practice block, then the experiments in file order, each running its models with its
situations ``repeats`` times in a seeded random order, with ``break_s`` of rest between
two experiments.  It is validated like the configs (:class:`Protocol`: unknown keys,
wrong types and out-of-range values are one :class:`~bbw_sim.errors.ConfigError` line),
and :func:`load_protocol` checks that every model and situation it names exists in the
run's config.

:func:`plan` turns a protocol and a session seed into the list of :class:`PlannedTrial`,
the same list for the same inputs on any machine (that is what makes ``--resume`` continue
the same order).  Seeding, from ``numpy.random.SeedSequence(session_seed)``:

* block ``b`` (0 practice, 1.. the experiments in file order) has its own child sequence,
  ``spawn_key=(b,)``; its order comes from the generator of ``spawn_key=(b, 0)``, so changing
  the size of one block does not reorder another;
* trial ``k`` of block ``b`` (its position in the block) has the seed
  ``SeedSequence(session_seed, spawn_key=(b, 1, k)).generate_state(1, uint64) >> 1``, an integer
  in [0, 2^63): neither the order nor the size of any block changes it.  (The seeds of a
  session are distinct; in the unlikely case of a repeat, ``spawn_key=(b, 1, k, j)`` for
  j = 1, 2, ... is taken until it is new.)

Breaks (:func:`breaks_after`): after the last trial of every experiment but the last, none
after practice.  The paper: "The practice sessions were followed by the three different
experiments described above.  Each experiment was conducted for about 10 minutes with
5-minute breaks between them." (sec. 4.3): the breaks are between the experiments, and a
real subject ends practice itself by pressing continue when it feels ready.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Literal

import numpy as np
from pydantic import Field, field_validator

from ..config import SCENARIO_SUBDIR, NonNeg, Pos, _Strict, default_path, read_yaml, validate
from ..errors import ConfigError, UserError
from ..trial.spec import SEED_LIMIT, TrialSpec
from .scoring import LEADS

if TYPE_CHECKING:
    from ..trial import SimConfig

#: The block name of the practice trials (an experiment may not take it).
PRACTICE = "practice"
#: The four situations of sec. 4.3 ("gentle braking on a dry road, gentle braking on a wet/icy
#: road, emergency braking on a dry road, and emergency braking on a wet/icy road"), as named
#: in scenarios/paper.yaml: the default of every block.
PAPER_SITUATIONS = ("gentle-dry", "gentle-wet", "emergency-dry", "emergency-wet")
#: Short names for the packaged protocols (``--protocol park2005``); any other value is a path.
PROTOCOL_NAMES = {"park2005": "park2005.yaml"}
#: The most repeats of one experiment.  Our choice: 100 repeats of 5 models x 4 situations are
#: 2000 trials, about 12 h at real speed; more is a typo, not a session.
MAX_REPEATS = 100
#: The most simulated practice trials.  Our choice: as above, 1000 trials are about 6 h.
MAX_PRACTICE_TRIALS = 1000

Slug = Annotated[str, Field(pattern=r"^[a-z0-9-]+$", min_length=1, max_length=64)]


def _distinct(v: list, what: str) -> list:
    if not v:
        raise ValueError(f"at least one {what} is needed")
    dup = sorted({x for x in v if v.count(x) > 1}, key=str)
    if dup:
        raise ValueError(f"each {what} once: {', '.join(map(str, dup))} appears more than once")
    return v


class _Block(_Strict):
    """What practice and the experiments share: the models and situations they run, each once."""

    models: list[int]
    situations: list[str] = Field(default_factory=lambda: list(PAPER_SITUATIONS))

    @field_validator("models")
    @classmethod
    def _models(cls, v: list[int]) -> list[int]:
        return _distinct(v, "model")

    @field_validator("situations")
    @classmethod
    def _situations(cls, v: list[str]) -> list[str]:
        return _distinct(v, "situation")


class Practice(_Block):
    """The practice block: a real subject repeats it until it presses continue; the simulated
    subject runs ``simulated_trials`` trials, cycling through models x situations."""

    simulated_trials: Annotated[int, Field(ge=0, le=MAX_PRACTICE_TRIALS)]
    ask_road: bool
    continue_prompt_s: Pos = 5.0  # s, after each practice trial a real subject may press Enter this long


class Experiment(_Block):
    """One experiment: each of ``models`` x ``situations`` ``repeats`` times, in a seeded random order."""

    name: Slug
    description: str = ""
    repeats: Annotated[int, Field(ge=1, le=MAX_REPEATS)]
    ask_road: bool  # whether the road-condition question follows each trial
    target_minutes: Pos  # min, the intended real-time length; only checked and printed

    @property
    def trials(self) -> int:
        return len(self.models) * len(self.situations) * self.repeats


class Estimate(_Strict):
    """The real time a trial takes beyond its simulated time, for estimates only (never for timing)."""

    rating_prompt_s: NonNeg  # s, answering the road-condition question (when asked)
    trial_setup_s: NonNeg  # s, between the end of one trial and the start of the next


class Protocol(_Strict):
    """A protocol file (``scenarios/park2005.yaml``)."""

    name: str
    description: str = ""
    break_s: NonNeg  # s, rest between two experiments
    end_screen_s: NonNeg = 5.0  # s, the end screen stays this long (real subject)
    # a rig fault aborts the trial (motor off); then the session stops (check the rig, --resume runs the
    # trial again) or goes on with the next trial (the aborted one logged, no scores)
    on_rig_fault: Literal["stop", "continue"] = "stop"
    practice: Practice
    experiments: list[Experiment]
    estimate: Estimate

    @field_validator("experiments")
    @classmethod
    def _names(cls, v: list[Experiment]) -> list[Experiment]:
        if not v:
            raise ValueError("at least one experiment is needed")
        names = [e.name for e in v]
        if PRACTICE in names:
            raise ValueError(f"'{PRACTICE}' is the practice block's name; name the experiment otherwise")
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"experiment names must differ: {', '.join(dup)} appears more than once")
        return v


# --------------------------------------------------------------------------- files
def packaged_protocol(name: str) -> Path:
    """The packaged protocol file of a short name (``park2005``)."""
    if name not in PROTOCOL_NAMES:
        raise UserError(
            f"no packaged protocol '{name}'; packaged: {', '.join(PROTOCOL_NAMES)} "
            f"(or give the path to a protocol file)"
        )
    return default_path(SCENARIO_SUBDIR, PROTOCOL_NAMES[name])


def resolve_protocol(text: str) -> Path:
    """``--protocol`` value: a packaged name (``park2005``) or the path to a protocol file."""
    s = str(text)
    if s in PROTOCOL_NAMES:
        return packaged_protocol(s)
    p = Path(s).expanduser()
    if not p.exists():
        raise UserError(
            f"protocol '{s}' is neither a packaged protocol ({', '.join(PROTOCOL_NAMES)}) nor an existing file"
        )
    return p


def _check_block(path: Path, key: str, what: str, models: list[int], situations: list[str], cfg: SimConfig) -> None:
    known_models = cfg.models.models
    known_situations = cfg.scenario.situations
    models_file = cfg.files.get("models", "models.yaml")
    scenario_file = cfg.files.get("scenario", "the scenario")
    for j, m in enumerate(models):
        if m not in known_models:
            raise ConfigError(
                path,
                f"{key}.models.{j}",
                m,
                f"{what} names an unknown model; models in {models_file}: {', '.join(map(str, sorted(known_models)))}",
            )
    for j, s in enumerate(situations):
        if s not in known_situations:
            raise ConfigError(
                path,
                f"{key}.situations.{j}",
                s,
                f"{what} names an unknown situation; situations in {scenario_file}: {', '.join(known_situations)}",
            )
        lead = known_situations[s].lead
        if lead not in LEADS:
            raise ConfigError(
                path,
                f"{key}.situations.{j}",
                s,
                f"{what}: situation '{s}' has lead behaviour '{lead}' in {scenario_file}, "
                f"which the situation-adaptation score cannot rate (it needs {' or '.join(LEADS)})",
            )


def check_protocol(protocol: Protocol, cfg: SimConfig, path: str | Path = "<protocol>") -> Protocol:
    """Check every model and situation ``protocol`` names against the run's config."""
    p = Path(path)
    _check_block(p, PRACTICE, "the practice block", protocol.practice.models, protocol.practice.situations, cfg)
    for i, e in enumerate(protocol.experiments):
        _check_block(p, f"experiments.{i}", f"experiment '{e.name}'", e.models, e.situations, cfg)
    return protocol


def load_protocol(path: str | Path, cfg: SimConfig) -> Protocol:
    """Read, validate and cross-check a protocol file; any problem is one ConfigError line."""
    p = Path(path)
    return check_protocol(validate(Protocol, read_yaml(p), p), cfg, p)


# --------------------------------------------------------------------------- the plan
@dataclass(frozen=True)
class PlannedTrial:
    """One trial of a session's plan."""

    index: int  # 0.. over the whole session
    block: str  # "practice" or the experiment's name
    experiment: int  # 0 for practice, 1.. for the experiments in file order
    model: int
    situation: str
    seed: int  # the trial's own seed, in [0, 2^63)
    practice: bool
    ask_road: bool  # whether the road-condition question follows this trial

    def spec(self, driver: int = 0) -> TrialSpec:
        """The :class:`~bbw_sim.trial.TrialSpec` of this trial (``driver``: the simulated driver's index)."""
        return TrialSpec(self.model, self.situation, self.seed, driver)


def _check_count(value: object, what: str, lo: int, hi: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not (lo <= int(value) < hi):
        raise UserError(f"bad {what} {value!r}: an integer from {lo} to {hi - 1}")
    return int(value)


def _order_rng(session_seed: int, block: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence(session_seed, spawn_key=(block, 0)))


def _trial_seed(session_seed: int, block: int, k: int, used: set[int]) -> int:
    key: tuple[int, ...] = (block, 1, k)
    j = 0
    while True:
        seed = int(np.random.SeedSequence(session_seed, spawn_key=key).generate_state(1, np.uint64)[0]) >> 1
        if seed not in used:
            used.add(seed)
            return seed
        j += 1
        key = (block, 1, k, j)


def plan(protocol: Protocol, session_seed: int, practice_trials: int | None = None) -> list[PlannedTrial]:
    """The session's trials in order: practice, then each experiment (see the module's docstring).

    Practice runs ``practice_trials`` trials (default ``protocol.practice.simulated_trials``),
    going through models x situations in a freshly shuffled order each round; the first k
    practice trials do not depend on ``practice_trials``, so a runner whose real subject ends
    practice early can plan again with the number it ran (and must record it to resume).
    Each experiment runs every model x situation exactly ``repeats`` times in a random order.
    """
    seed = _check_count(session_seed, "session seed", 0, SEED_LIMIT)
    pr = protocol.practice
    n_practice = (
        pr.simulated_trials
        if practice_trials is None
        else _check_count(practice_trials, "number of practice trials", 0, MAX_PRACTICE_TRIALS + 1)
    )
    used: set[int] = set()
    out: list[PlannedTrial] = []

    combos = [(m, s) for m in pr.models for s in pr.situations]
    rng = _order_rng(seed, 0)
    order: list[tuple[int, str]] = []
    while len(order) < n_practice:
        order.extend(combos[i] for i in rng.permutation(len(combos)))
    for k, (m, s) in enumerate(order[:n_practice]):
        out.append(PlannedTrial(len(out), PRACTICE, 0, m, s, _trial_seed(seed, 0, k, used), True, pr.ask_road))

    for b, e in enumerate(protocol.experiments, start=1):
        cells = [(m, s) for m in e.models for s in e.situations for _ in range(e.repeats)]
        perm = _order_rng(seed, b).permutation(len(cells))
        for k, i in enumerate(perm):
            m, s = cells[i]
            out.append(PlannedTrial(len(out), e.name, b, m, s, _trial_seed(seed, b, k, used), False, e.ask_road))
    return out


def breaks_after(trials: Sequence[PlannedTrial]) -> frozenset[int]:
    """The indices of the trials after which a break comes: the last trial of every experiment
    but the last one (none after practice, none at the end)."""
    last: dict[int, int] = {}
    for t in trials:
        if not t.practice:
            last[t.experiment] = max(t.index, last.get(t.experiment, t.index))
    ends = [last[e] for e in sorted(last)]
    return frozenset(ends[:-1])


def estimated_duration_s(
    trials: Sequence[PlannedTrial], trial_s: Callable[[PlannedTrial], float], estimate: Estimate
) -> float:
    """s, the real time ``trials`` take (breaks not counted): each trial's simulated time
    ``trial_s(trial)`` plus ``estimate.trial_setup_s`` and, where asked, ``estimate.rating_prompt_s``."""
    return sum(trial_s(t) + estimate.trial_setup_s + (estimate.rating_prompt_s if t.ask_road else 0.0) for t in trials)
