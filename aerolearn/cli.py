"""``aerolearn`` command line: run the daemon, train, calibrate, inspect data, drive the SITL.

Errors the operator can fix (bad configuration, refused checkpoint, missing data) print one
clear line to stderr and exit with status 2 — never a traceback.
"""

from __future__ import annotations

import argparse
import asyncio
import logging
import sys
from collections.abc import Sequence
from pathlib import Path

from aerolearn.core.errors import AerolearnError

EXIT_USAGE = 2


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="aerolearn", description=__doc__)
    p.add_argument("-v", "--verbose", action="store_true", help="log at INFO level")
    sub = p.add_subparsers(dest="cmd", required=True)

    run = sub.add_parser("run", help="run the daemon (default config: the SITL session)")
    run.add_argument("--config", default="configs/sitl.toml")
    run.add_argument("--data-dir", default=None, help="override [run] data_dir")
    run.add_argument("--seed", type=int, default=None, help="override [run] seed")
    run.add_argument("--fresh", action="store_true", help="start from an empty data dir")

    tr = sub.add_parser("train", help="train a policy offline from a dataset folder")
    tr.add_argument("dataset", help="a dataset folder (…/dataset) written by the daemon")
    tr.add_argument("--out", required=True, help="policy store folder to write the new version to")
    tr.add_argument("--config", default="configs/sitl.toml")
    tr.add_argument("--epochs", type=int, default=None)

    cal = sub.add_parser("calibrate", help="cue thresholds from a policy's uncertainty on demos")
    cal.add_argument("dataset")
    cal.add_argument("--policies", required=True, help="policy store folder")
    cal.add_argument("--config", default="configs/sitl.toml")

    ds = sub.add_parser("dataset", help="inspect a recorded dataset")
    ds_sub = ds.add_subparsers(dest="ds_cmd", required=True)
    info = ds_sub.add_parser("info", help="episodes, samples, outcomes")
    info.add_argument("dataset")

    sitl = sub.add_parser(
        "sitl", help="the SITL: 'demo', or a vehicle endpoint: --mavlink URL --gcs URL | rosflight",
        description="aerolearn sitl demo | aerolearn sitl --mavlink udpout:127.0.0.1:14540 "
        "--gcs udpout:127.0.0.1:14550 [...] | aerolearn sitl rosflight [...] "
        "(see python -m sitl.endpoints.cli --help)")
    sitl.add_argument("what", nargs="?", default=None, help="'demo' for the pilot demo")

    exp = sub.add_parser("experiment", help="reproduce the paper in SITL")
    exp.add_argument("which", choices=["paper"])
    exp.add_argument("--seeds", type=int, default=5)
    exp.add_argument("--out", default="runs/paper")
    exp.add_argument("--config", default="configs/sitl.toml")
    exp.add_argument("--quick", action="store_true", help="reduced protocol (tests, smoke runs)")

    plot = sub.add_parser("plot", help="redraw an experiment's figures from its stored episodes")
    plot.add_argument("dir")
    rf = sub.add_parser("rosflight", help="'setup': set a ROSflight board's session parameters, "
                        "calibrate accel/baro, write (README: ROSflight board setup)")
    rf.add_argument("what", choices=["setup"])
    rf.add_argument("--config", default="configs/rosflight.toml")
    rf.add_argument("--set", action="append", default=[], metavar="NAME=VALUE")
    rf.add_argument("--no-calibrate", action="store_true")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["sitl"] and argv[1:2] not in (["demo"], ["-h"], ["--help"]):
        from sitl.endpoints.cli import main as endpoint_main  # its own option parser

        return int(endpoint_main(argv[1:]) or 0)
    args = _parser().parse_args(argv)
    logging.basicConfig(
        level=logging.INFO if args.verbose else logging.WARNING,
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
    )
    try:
        return _dispatch(args)
    except AerolearnError as exc:
        print(f"aerolearn: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("aerolearn: interrupted", file=sys.stderr)
        return 130


def _dispatch(args: argparse.Namespace) -> int:
    if args.cmd == "run":
        from aerolearn.commands import cmd_run

        return asyncio.run(cmd_run(args.config, args.data_dir, args.seed, args.fresh))
    if args.cmd == "train":
        from aerolearn.commands import cmd_train

        return asyncio.run(cmd_train(args.dataset, args.out, args.config, args.epochs))
    if args.cmd == "calibrate":
        from aerolearn.commands import cmd_calibrate

        return cmd_calibrate(args.dataset, args.policies, args.config)
    if args.cmd == "dataset":
        from aerolearn.data.dataset_info import dataset_info

        if not (Path(args.dataset) / "data").is_dir():
            raise AerolearnError(f"{args.dataset} is not a dataset folder (no data/ inside)")
        print(dataset_info(Path(args.dataset)))
        return 0
    if args.cmd == "sitl":
        from sitl.demo import run_demo

        run_demo()
        return 0
    if args.cmd == "experiment":
        from aerolearn.experiments.experiment import cmd_experiment

        return cmd_experiment(args.config, args.out, args.seeds, quick=args.quick)
    if args.cmd == "plot":
        from aerolearn.experiments.plots import cmd_plot

        return cmd_plot(args.dir)
    if args.cmd == "rosflight":
        from aerolearn.links.rosflight.setup import cmd_setup

        return cmd_setup(args.config, args.set, calibrate=not args.no_calibrate)
    raise AssertionError(args.cmd)


if __name__ == "__main__":
    raise SystemExit(main())
