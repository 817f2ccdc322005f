"""Figures of a trial log: what a person would rather look at than read.

:func:`plot_trial` draws one trial (pedal, brake, wheel and vehicle against
time, and the pedal's phase plane of the paper's Fig. 12); it reads only the
log files, so it works on any trial, simulated or from a rig.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..errors import LogError, UserError
from ..io.events import read_events
from ..io.triallog import read_rows, rows_file

if TYPE_CHECKING:
    import matplotlib.figure

MM_PER_M = 1000.0
KMH_PER_M_S = 3.6
MPA_PER_PA = 1e-6
FIGURE_SIZE_IN = (11.0, 8.0)
FIGURE_DPI = 110


def plot_trial(folder: str | Path, out: str | Path, stem: str = "trial") -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder = Path(folder)
    d = read_rows(rows_file(folder, stem))
    ev = read_events(folder / f"{stem}.jsonl")
    missing = [c for c in ("t_s", "pedal_stroke_m", "speed_m_s", "gap_m") if c not in d]
    if not ev or ev[0].get("event") != "trial" or missing or d["t_s"].size == 0:
        raise LogError(
            f"{folder} does not hold a readable trial log (corrupt or truncated: "
            f"{'missing columns ' + ', '.join(missing) if missing else 'no trial metadata or no rows'})"
        )
    meta, end = ev[0], ev[-1]
    t = d["t_s"]
    fig, ax = plt.subplots(3, 2, figsize=FIGURE_SIZE_IN, dpi=FIGURE_DPI, constrained_layout=True)
    title = (
        f"model {meta['model']} ({meta.get('model_description', '')}), {meta['situation']}, seed {meta['seed']}: "
        f"{end.get('outcome')}"
    )
    fig.suptitle(title, fontsize=10)
    a = ax[0, 0]
    a.plot(t, d["pedal_stroke_m"] * MM_PER_M, label="stroke")
    if np.isfinite(d["cns_command_m"]).any():
        a.plot(t, d["cns_command_m"] * MM_PER_M, "--", lw=0.8, label="CNS command x0")
    a.set_ylabel("mm")
    a.set_ylim(-70, 130)
    a.legend(loc="upper left", fontsize=8)
    a.set_title("pedal stroke", fontsize=9)
    a = ax[1, 0]
    a.plot(t, d["pedal_force_n"], label="rendered feel F(x, dx/dt)")
    if np.isfinite(d["pad_force_n"]).any():
        a.plot(t, d["pad_force_n"], lw=0.8, alpha=0.7, label="foot on pad")
    a.set_ylabel("N")
    a.legend(loc="upper left", fontsize=8)
    a.set_title("pedal force", fontsize=9)
    a = ax[2, 0]
    a.plot(t, d["brake_pressure_pa"] * MPA_PER_PA, label="wheel cylinder P")
    a.plot(t, d["master_pressure_pa"] * MPA_PER_PA, lw=0.8, label="master cylinder P*")
    on = d["abs_active"] > 0
    if on.any():
        a.fill_between(
            t,
            0,
            np.where(on, np.nanmax(d["master_pressure_pa"]) * MPA_PER_PA, 0),
            color="orange",
            alpha=0.2,
            step="mid",
            label="ABS active",
        )
    a.set_ylabel("MPa")
    a.set_xlabel("t (s)")
    a.legend(loc="upper left", fontsize=8)
    a.set_title("brake pressure (eq. 15)", fontsize=9)
    a = ax[0, 1]
    a.plot(t, d["speed_m_s"] * KMH_PER_M_S, label="own car")
    a.plot(t, d["lead_speed_m_s"] * KMH_PER_M_S, label="lead car")
    a.set_ylabel("km/h")
    a.legend(loc="lower left", fontsize=8)
    a.set_title("speed", fontsize=9)
    a = ax[1, 1]
    a.plot(t, d["gap_m"])
    a.axhline(0, color="k", lw=0.5)
    a.set_ylabel("m")
    a.set_title("gap to the lead car", fontsize=9)
    a = ax[2, 1]
    x = d["pedal_stroke_m"] * MM_PER_M
    v = d["pedal_velocity_m_s"]
    a.plot(x, v, lw=0.8)
    a.set_xlabel("stroke (mm)")
    a.set_ylabel("stroke rate (m/s)")
    a.set_title("phase plane (Fig. 12)", fontsize=9)
    for e in ev:
        if e["event"] in ("lead_brake", "stop", "collision"):
            for axis in (ax[0, 0], ax[1, 0], ax[2, 0], ax[0, 1], ax[1, 1]):
                axis.axvline(e["t_s"], color="grey", lw=0.6, ls=":")
    out = Path(out)
    try:
        _save_new(fig, out)
    finally:
        plt.close(fig)
    return out


def _save_new(fig: matplotlib.figure.Figure, out: Path) -> None:
    """Write ``fig`` to ``out``, which must not exist yet: a figure never overwrites a file."""
    fmt = out.suffix.lstrip(".").lower() or "png"
    if fmt not in fig.canvas.get_supported_filetypes():
        raise UserError(f"cannot write {out}: unknown figure format '.{fmt}'; use .png, .pdf or .svg")
    try:
        f = open(out, "xb")  # exclusive: refuses an existing file, even one made a moment ago
    except FileExistsError:
        raise UserError(f"{out} already exists; a figure is never overwritten: choose another path") from None
    except OSError as exc:
        raise UserError(f"cannot write {out}: {exc.strerror}") from None
    try:
        with f:
            fig.savefig(f, format=fmt)
    except OSError as exc:
        out.unlink(missing_ok=True)
        raise UserError(f"cannot write {out}: {exc.strerror}") from None
    except BaseException:
        out.unlink(missing_ok=True)
        raise


def plot_session(folder: str | Path, out: str | Path) -> Path:
    """One session at a glance, from its summary.csv: the road-condition score and the situation
    adaptation of every experiment trial by model (Figs. 13 and 14 of one subject), and the peak
    depression of the emergency trials by model and road (Table 1's middle column)."""
    import csv

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder, out = Path(folder), Path(out)
    try:
        with open(folder / "summary.csv", newline="", encoding="utf-8-sig") as f:  # with or without a byte-order mark
            rows = [r for r in csv.DictReader(f) if r["block"] != "practice"]
    except (OSError, UnicodeDecodeError, csv.Error, KeyError) as exc:
        raise UserError(f"cannot read {folder / 'summary.csv'}: {exc}") from None
    models = sorted({int(r["model"]) for r in rows})
    fig, axes = plt.subplots(1, 3, figsize=(FIGURE_SIZE_IN[0] * 1.2, FIGURE_SIZE_IN[1] * 0.45))

    def by_model(key: str, sel=lambda r: True) -> list[list[float]]:
        return [[float(r[key]) for r in rows if int(r["model"]) == m and r[key] != "" and sel(r)] for m in models]

    for ax, key, title, ylabel in (
        (axes[0], "road_score", "road-condition awareness (Fig. 13)", "score per trial"),
        (axes[1], "adaptation_score", "situation adaptation (Fig. 14)", "rate per trial"),
    ):
        data = by_model(key)
        means = [np.mean(d) if d else np.nan for d in data]
        ax.bar([str(m) for m in models], means, color="tab:blue", alpha=0.6)
        for i, d in enumerate(data):
            ax.plot([i] * len(d), d, "k.", alpha=0.4)
        ax.set_title(title)
        ax.set_xlabel("model")
        ax.set_ylabel(ylabel)
        ax.axhline(0.0, color="0.6", lw=0.6)
    ax = axes[2]
    width = 0.38
    for j, (road, colour) in enumerate((("dry", "tab:blue"), ("wet", "tab:red"))):
        data = by_model("peak_stroke_m", lambda r, road=road: r["lead_event"] == "emergency" and r["road"] == road)
        means = [np.mean(d) * MM_PER_M if d else np.nan for d in data]
        ax.bar(
            np.arange(len(models)) + (j - 0.5) * width,
            means,
            width,
            color=colour,
            alpha=0.6,
            label="wet/icy" if road == "wet" else road,
        )
    ax.set_xticks(range(len(models)), [str(m) for m in models])
    ax.set_title("emergencies: peak depression (Table 1)")
    ax.set_xlabel("model")
    ax.set_ylabel("mm")
    ax.legend(loc="lower right")
    fig.suptitle(f"{folder.parent.name} {folder.name}: {len(rows)} experiment trials")
    fig.tight_layout()
    try:
        _save_new(fig, out)
    finally:
        plt.close(fig)
    return out
