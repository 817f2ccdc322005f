"""Does the simulated driver behave like the paper's drivers?  Table 1 from simulated trials.

``python -m bbw_sim.bench.drivercheck [--drivers N] [--trials K] [--jobs J]`` runs, in
simulated time, K emergency trials per road for each of N simulated drivers and
Models 2, 3 and 4 (trial seeds differ per driver, trial and road; the same
seeds for every model), computes the three phase-plane characteristics of
Table 1 (:mod:`bbw_sim.analysis.phaseplane`) and prints, per model, the dry and
wet/icy means with their 95 % confidence intervals (Student t) and the
unpaired two-tailed Student t-test p of dry against wet/icy, as the paper
does, next to the paper's printed values.  Nothing here is tuned to them.
"""

from __future__ import annotations

import argparse
import sys
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass

import numpy as np

from ..analysis.phaseplane import trial_phase_plane
from ..analysis.table1 import PAPER_TABLE1, markdown, table1

MODELS = (2, 3, 4)
ROADS = ("dry", "wet")
#: the figure plots every this many rows (5 ms at 1 kHz)
FIGURE_DECIMATE = 5
#: the figure shows the first trial of this many drivers per model and road
FIGURE_DRIVERS = 6
#: the seed of trial k of driver d on a road: distinct for every (driver, trial, road)
SEED_BASE = 9_000_000


@dataclass(frozen=True)
class Job:
    model: int
    road: str
    driver: int
    trial: int
    lead: str = "emergency"

    @property
    def seed(self) -> int:
        return SEED_BASE + 1000 * self.driver + 2 * self.trial + ROADS.index(self.road)


def run_job(job: Job) -> dict:
    from ..config import load_config
    from ..timebase.simulated import run_trial
    from ..trial import TrialSpec

    cfg = load_config()
    t, x, phase = [], [], []
    r = run_trial(
        cfg,
        TrialSpec(job.model, f"{job.lead}-{job.road}", job.seed, job.driver),
        on_row=lambda row: (t.append(row.t_s), x.append(row.pedal_stroke_m), phase.append(row.phase)),
    )
    pp = trial_phase_plane({"t_s": np.asarray(t), "pedal_stroke_m": np.asarray(x), "phase": np.asarray(phase)})
    return {
        "model": job.model,
        "road": job.road,
        "lead": job.lead,
        "driver": job.driver,
        "trial": job.trial,
        "phase_plane_area_m2_s": pp.area_m2_s,
        "peak_stroke_m": pp.peak_depression_m,
        "peak_stroke_rate_m_s": pp.peak_speed_m_s,
        "emergency": r.summary.get("driver_emergency_t_s") is not None,
        # the reach came at the first look after the reaction time, not after some normal braking
        "reach_at_once": r.summary.get("driver_emergency_t_s") is not None
        and r.summary["driver_emergency_t_s"] - r.summary["driver_act_t_s"]
        < 1.5 * cfg.driver.decision.perception_period_s,
        "collided": r.summary["outcome"] == "collision",
        "x": pp.x_m[::FIGURE_DECIMATE],
        "v": pp.v_m_s[::FIGURE_DECIMATE],
    }


def table(results: list[dict]) -> str:
    """Table 1 as Markdown: ours (SI units) next to the paper's (its normalised units)."""
    return markdown(table1(results, models=MODELS), PAPER_TABLE1)


def figure(results: list[dict], png: str) -> None:
    """Fig. 12's layout: the phase planes of Models 2-4, dry (solid) against wet/icy (dotted)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(MODELS), figsize=(12, 3.8), sharex=True, sharey=True)
    for ax, model in zip(axes, MODELS):
        for road, style, colour in (("dry", "-", "tab:blue"), ("wet", ":", "tab:red")):
            sel = [
                r
                for r in results
                if r["model"] == model and r["road"] == road and r["trial"] == 0 and r["driver"] <= FIGURE_DRIVERS
            ]
            for i, r in enumerate(sel):
                ax.plot(
                    r["x"] * 1e3,
                    r["v"],
                    style,
                    color=colour,
                    lw=1.0,
                    label=("dry" if road == "dry" else "wet/icy") if i == 0 else None,
                )
        ax.axhline(0.0, color="0.6", lw=0.6)
        ax.set_title(f"Model {model}")
        ax.set_xlabel("pedal stroke (mm)")
    axes[0].set_ylabel("pedal depression speed (m/s)")
    axes[0].legend(loc="upper left")
    fig.suptitle(f"Simulated drivers 1-{FIGURE_DRIVERS}, emergency braking, brake onset to stop (cf. Fig. 12)")
    fig.tight_layout()
    fig.savefig(png, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bbw_sim.bench.drivercheck", description=__doc__.splitlines()[0])
    ap.add_argument("--drivers", type=int, default=10, help="simulated drivers, 1..N (default 10)")
    ap.add_argument(
        "--trials", type=int, default=4, help="emergency trials per driver and road (default 4, as the paper)"
    )
    ap.add_argument("--jobs", type=int, default=2, help="processes (default 2)")
    ap.add_argument("--figure", default=None, metavar="PNG", help="also draw the phase planes (Fig. 12) here")
    ap.add_argument(
        "--reach-at-once",
        action="store_true",
        help="also print the table of only the trials whose emergency reach came at the first look",
    )
    a = ap.parse_args(argv)
    drivers = range(1, a.drivers + 1)  # drawn drivers (driver 0 is the population mean)
    jobs = [Job(m, road, d, k) for m in MODELS for road in ROADS for d in drivers for k in range(a.trials)]
    # gentle stops too, to see how often a gentle lead car looks like an emergency (Model 2 only)
    jobs += [Job(2, road, d, k, "gentle") for road in ROADS for d in drivers for k in range(a.trials)]
    results = []
    with ProcessPoolExecutor(max_workers=a.jobs) as pool:
        for i, r in enumerate(pool.map(run_job, jobs, chunksize=4), 1):
            results.append(r)
            if i % 20 == 0 or i == len(jobs):
                print(f"  {i}/{len(jobs)} trials", file=sys.stderr, flush=True)
    print(f"{a.drivers} drivers x {a.trials} emergency trials per road and model (simulated time)\n")
    emergencies = [r for r in results if r["lead"] == "emergency"]
    print(table(emergencies))
    if a.reach_at_once:
        at_once = [r for r in emergencies if r["reach_at_once"]]
        print(f"\nOnly the {len(at_once)} trials whose reach came at the first look after the reaction time:\n")
        print(table(at_once))
    for model in MODELS:
        for road in ROADS:
            sel = [r for r in emergencies if r["model"] == model and r["road"] == road]
            print(
                f"\nModel {model} {road}: emergency reach in {sum(r['emergency'] for r in sel)}/{len(sel)} trials "
                f"({sum(r['reach_at_once'] for r in sel)} at once, the others after normal braking), "
                f"collisions {sum(r['collided'] for r in sel)}",
                end="",
            )
    for road in ROADS:
        sel = [r for r in results if r["lead"] == "gentle" and r["road"] == road]
        print(
            f"\nGentle {road} (Model 2): emergency reach in {sum(r['emergency'] for r in sel)}/{len(sel)} trials, "
            f"collisions {sum(r['collided'] for r in sel)}",
            end="",
        )
    print()
    if a.figure:
        figure(emergencies, a.figure)
        print(f"figure: {a.figure}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
