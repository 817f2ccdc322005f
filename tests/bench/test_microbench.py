"""bbw_sim.bench.micro: every figure is a number and named once (behaviour, never speed)."""

from __future__ import annotations

import math

from bbw_sim.bench.micro import measure, table_rows


def test_every_figure_is_a_finite_positive_number_with_a_unique_label():
    figures = measure()
    assert figures
    labels = [label for label, _, _ in figures]
    assert len(labels) == len(set(labels)), labels
    for label, value, unit in figures:
        assert isinstance(value, float) and math.isfinite(value) and value > 0, (label, value)
        assert label and unit, (label, unit)
    rows = table_rows(figures)
    assert [r[0] for r in rows] == labels and all(len(r) == 4 for r in rows)
