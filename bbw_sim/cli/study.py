"""``bbw-sim study``: a virtual replication: N simulated drivers through the protocol, then the analysis."""

from __future__ import annotations

import argparse

from . import _options as opt
from ._types import non_empty_path, non_empty_text, positive_int


def add_parser(subparsers) -> argparse.ArgumentParser:
    st = subparsers.add_parser(
        "study",
        help="a virtual replication: N simulated drivers through the protocol, then "
        "Table 1, Figs. 12-14 and the comparison with the paper",
    )
    st.add_argument("--drivers", type=positive_int, required=True, metavar="N", help="how many simulated drivers")
    opt.seed(st, "the study's seed (each driver's traits and session seed)")
    st.add_argument(
        "--out",
        type=non_empty_path,
        required=True,
        metavar="DIR",
        help="the study's folder (new or empty; the same command on it again resumes the study)",
    )
    opt.protocol(st, "protocol file, or park2005 (default)")
    st.add_argument(
        "--vary",
        type=non_empty_path,
        default=None,
        metavar="FILE",
        help="a YAML of config overrides (e.g. driver: {leg: {stiffness_n_per_m: {mean: 1500}}})",
    )
    st.add_argument(
        "--dask",
        type=non_empty_text,
        default=None,
        metavar="ADDRESS|local",
        help="run the chunks on Dask: local (a LocalCluster) or a scheduler, e.g. tcp://HOST:8786",
    )
    st.add_argument(
        "--workers",
        type=positive_int,
        default=None,
        help="worker processes (default: one per core; 1: in this process); with --dask local, its workers",
    )
    st.add_argument("--chunk-size", type=positive_int, default=1, metavar="M", help="drivers per chunk (default 1)")
    opt.log_format(
        st, "each trial's rows as trial.parquet (default: exact, small, fast) or trial.csv (text)", default="parquet"
    )
    opt.quiet(st)
    return st


def run(args: argparse.Namespace) -> int:
    from bbw_sim.config import load_config
    from bbw_sim.study.runner import run_study, start_workers

    start_workers(args.workers, args.dask)  # they warm up while the config and the protocol are read

    cfg = load_config(args.config_dir, args.scenario, None)
    return run_study(
        cfg,
        drivers=args.drivers,
        seed=args.seed,
        out=args.out,
        protocol=args.protocol,
        vary=args.vary,
        dask=args.dask,
        workers=args.workers,
        chunk_size=args.chunk_size,
        quiet=args.quiet,
        rows_name=opt.rows_name(args.log_format),
    )
