"""The study's subjects: each one's label, population index (its traits) and session seed.

Seeds.  ``SeedSequence(seed).spawn(N)[k]`` is subject k's: its two 64-bit words give the
session seed (the first, shifted right once: [0, 2^63)) and the simulated driver's index in
:mod:`bbw_sim.models.population` (the second, modulo 2^31 - 1, plus one: never the mean driver
0; a repeat within the study takes ``SeedSequence(seed, spawn_key=(k, j))``, j = 1, 2, ...).
Subject k's seeds do not depend on N, on the chunking or on the worker that runs it, so the
same seed gives byte-identical summary.csv files however the study runs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..models.population import MAX_DRIVER_INDEX

LABEL_MIN_DIGITS = 3  # sub-001 ... (more digits when the study has more subjects)
#: The most subjects of one study.  Our choice: 100 000 simulated drivers of the park2005 protocol are
#: some 30 TB of logs and months of CPU; more is a typo, not a study (the disk check, bbw_sim.study.disk,
#: refuses far less).
MAX_STUDY_SUBJECTS = 100_000


@dataclass(frozen=True)
class StudySubject:
    """One simulated subject of the study: its label, population index and session seed."""

    position: int  # 0.. in the study
    label: str  # the subject label: sub-<label>
    index: int  # bbw_sim.models.population: its traits
    seed: int  # its session's seed: trial order, trial seeds, perception noise


def subjects_of(seed: int, n: int) -> list[StudySubject]:
    """The study's subjects (see the module's docstring): the same for the same seed whatever N is."""
    width = max(LABEL_MIN_DIGITS, len(str(n)))
    out: list[StudySubject] = []
    used: set[int] = set()
    for k, child in enumerate(np.random.SeedSequence(seed).spawn(n)):
        j, words = 0, child.generate_state(2, np.uint64)
        while int(words[1]) % MAX_DRIVER_INDEX + 1 in used:
            j += 1
            words = np.random.SeedSequence(seed, spawn_key=(k, j)).generate_state(2, np.uint64)
        index = int(words[1]) % MAX_DRIVER_INDEX + 1
        used.add(index)
        out.append(StudySubject(k, f"{k + 1:0{width}d}", index, int(words[0]) >> 1))
    return out
