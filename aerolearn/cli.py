"""``aerolearn`` command line: run the daemon, train, calibrate, inspect data, drive the SITL.

Errors the operator can fix (bad configuration or option, refused checkpoint, missing or
unwritable data) print one clear line to stderr naming the key or option and exit with
status 2 — never a traceback.
"""

from __future__ import annotations

import argparse
import asyncio
import logging
import sys
from collections.abc import Sequence
from pathlib import Path

from aerolearn.core.argparsing import EXIT_USAGE, Parser, int_in, print_error
from aerolearn.core.errors import AerolearnError, ConfigError
from aerolearn.ops import cli_ops
from aerolearn.ops.logsetup import add_log_flags, configure_logging, level_from_args

log = logging.getLogger("aerolearn")
REPO = Path(__file__).resolve().parents[1]
DEFAULT_CONFIG = "configs/sitl.toml"
CONFIG_HELP = "daemon configuration (TOML; relative paths: cwd, then the repository)"


def _parser() -> Parser:
    p = Parser(prog="aerolearn", description=__doc__)
    p.add_argument("-v", "--verbose", action="store_true",
                   help="log at INFO level (default: WARNING)")
    sub = p.add_subparsers(dest="cmd", required=True, metavar="COMMAND", parser_class=Parser)

    run = sub.add_parser("run", help="run the daemon (default config: the SITL session)")
    run.add_argument("--config", default=DEFAULT_CONFIG, help=CONFIG_HELP)
    run.add_argument("--data-dir", default=None,
                     help="where the dataset and policies go (default: [run] data_dir)")
    run.add_argument("--seed", type=int_in(0), default=None,
                     help="session seed, >= 0 (default: [run] seed)")
    run.add_argument("--fresh", action="store_true",
                     help="delete the data dir first (default: continue it)")
    add_log_flags(run)

    fly = sub.add_parser(
        "fly", help="field mode: the daemon driven from the gamepad (README: Field mode)",
        description="Field mode: a long-running daemon; the operator starts demonstrations "
        "and autonomous episodes, aborts, keeps and discards them from the gamepad, and the "
        "background trainer retrains on each kept human episode. Stop with Ctrl-C/SIGTERM.")
    fly.add_argument("--config", default="configs/px4.toml",
                     help=f"{CONFIG_HELP} (default: %(default)s)")
    fly.add_argument("--data-dir", default=None,
                     help="where the dataset and policies go (default: [run] data_dir)")
    fly.add_argument("--seed", type=int_in(0), default=None,
                     help="seed of the episode noise, >= 0 (default: [run] seed)")
    add_log_flags(fly)

    tr = sub.add_parser("train", help="train a policy offline from a dataset folder")
    tr.add_argument("dataset", help="a dataset folder (…/dataset) written by the daemon")
    tr.add_argument("--out", required=True, help="policy store folder to write the new version to")
    tr.add_argument("--config", default=DEFAULT_CONFIG, help=CONFIG_HELP)
    tr.add_argument("--epochs", type=int_in(1, 100_000), default=None,
                    help="epochs, 1..100000 (default: [trainer] initial_epochs)")

    cal = sub.add_parser("calibrate", help="cue thresholds from a policy's uncertainty on demos")
    cal.add_argument("dataset", help="a dataset folder with demonstration episodes")
    cal.add_argument("--policies", required=True, help="policy store folder")
    cal.add_argument("--config", default=DEFAULT_CONFIG, help=CONFIG_HELP)

    ds = sub.add_parser("dataset", help="inspect a recorded dataset")
    ds_sub = ds.add_subparsers(dest="ds_cmd", required=True, metavar="ACTION",
                               parser_class=Parser)
    info = ds_sub.add_parser("info", help="episodes, samples, outcomes")
    info.add_argument("dataset", help="a dataset folder (…/dataset)")
    cli_ops.register_dataset_tools(ds_sub)
    cli_ops.register_service(sub)

    sitl = sub.add_parser(
        "sitl", help="the SITL: 'demo', or a vehicle endpoint (aerolearn sitl --help)",
        description="aerolearn sitl demo | aerolearn sitl [px4|rosflight] [options]: "
        "`aerolearn sitl --help` lists the endpoint's options")
    sitl.add_argument("what", choices=["demo"], help="the pilot demo (a pygame window)")

    exp = sub.add_parser("experiment", help="reproduce the paper in SITL")
    exp.add_argument("which", choices=["paper", "scenarios", "uncertainty"],
                     help="the experiment to run (scenarios: the paper's training, then a "
                     "scenario suite; uncertainty: its own options, see --help)")
    exp.add_argument("--seeds", type=int_in(1, 100), default=5,
                     help="number of seeds, 1..100 (seeds 0..N-1; finished ones are kept)")
    exp.add_argument("--out", default="runs/paper", help="output folder")
    exp.add_argument("--config", default=DEFAULT_CONFIG, help=CONFIG_HELP)
    exp.add_argument("--quick", action="store_true",
                     help="reduced protocol for tests and smoke runs (default: the full one)")
    exp.add_argument("--suite", default="default",
                     help="scenarios: a suite in configs/scenarios/ by name, or a TOML path "
                     "(default: %(default)s)")
    exp.add_argument("--ray", action="store_true",
                     help="one Ray task per seed (scenarios: then per seed and scenario) on a "
                     "local Ray with this machine's CPUs (needs the [ray] extra; default: "
                     "serial)")
    exp.add_argument("--ray-address", default=None, metavar="ADDR",
                     help="join the Ray cluster at ADDR (HOST:PORT of `ray start --head`, or "
                     "auto) instead of starting one (default: none)")

    plot = sub.add_parser("plot", help="redraw an experiment's figures from its stored episodes")
    plot.add_argument("dir", help="an experiment folder (seed_XXX/ with their datasets)")

    rp = sub.add_parser("replay", help="re-play a recorded episode through a stored policy",
                        description="Feeds a recorded episode's observations to a policy and "
                        "prints, per axis, the RMS difference from the recorded command (by "
                        "authority) and the uncertainty trace.")
    rp.add_argument("episode", type=int_in(0), help="episode index (see `dataset info`)")
    rp.add_argument("--config", default=DEFAULT_CONFIG, help=CONFIG_HELP)
    rp.add_argument("--data-dir", default=None,
                    help="folder with dataset/ and policies/ (default: [run] data_dir)")
    rp.add_argument("--policy", default=None, metavar="STORE",
                    help="policy store folder (default: DATA_DIR/policies)")
    rp.add_argument("--version", type=int_in(1), default=None,
                    help="policy version (default: the one live in the episode, else the "
                    "newest good one)")
    rp.add_argument("--mc-samples", type=int_in(0, 100_000), default=0,
                    help="MC-dropout passes for the mean and uncertainty; 0 = dropout off, "
                    "deterministic (default: %(default)s)")
    rp.add_argument("--plot", default=None, metavar="FILE.png",
                    help="also draw recorded vs replayed actions and the uncertainty "
                    "(default: no figure)")

    ev = sub.add_parser("evaluate", help="Monte-Carlo evaluation of a policy on the batched SITL")
    ev.add_argument("policies", help="policy store folder (the newest good version flies)")
    ev.add_argument("--config", default=DEFAULT_CONFIG, help=CONFIG_HELP)
    ev.add_argument("--n", type=int_in(1, 1_000_000), default=1000,
                    help="starts (default: %(default)s)")
    ev.add_argument("--seed", type=int, default=0, help="seed of the starts (default: 0)")
    ev.add_argument("--pad", choices=["static", "moving"], default=None,
                    help="pad motion (default: static; not with --scenario)")
    ev.add_argument("--scenario", default=None, metavar="NAME",
                    help="fly this scenario of --suite instead: its SITL config, pad, "
                    "payload, start ring and camera model (default: none)")
    ev.add_argument("--suite", default=None, metavar="NAME",
                    help="the suite of --scenario: a suite in configs/scenarios/ by name, or "
                    "a TOML path (default: default)")
    ev.add_argument("--baselines", default="",
                    help="also fly these, e.g. pid,lqr,mrac (default: none)")
    ev.add_argument("--serial", action="store_true",
                    help="one scalar SITL per start: the slow reference path, not with "
                    "--scenario (default: batched)")

    rf = sub.add_parser("rosflight", help="'setup': set a ROSflight board's session parameters, "
                        "calibrate accel/baro, write (README: ROSflight board setup)")
    rf.add_argument("what", choices=["setup"], help="the board action")
    rf.add_argument("--config", default="configs/rosflight.toml",
                    help="daemon configuration with the [link] board (default: %(default)s)")
    rf.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                    help="also set this parameter (repeatable; default: none)")
    rf.add_argument("--no-calibrate", action="store_true",
                    help="skip the accelerometer and baro calibration (default: calibrate)")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["sitl"] and argv[1:2] != ["demo"]:
        from sitl.endpoints.cli import main as endpoint_main  # its own option parser

        return int(endpoint_main(argv[1:]) or 0)
    if argv[:2] == ["experiment", "uncertainty"]:  # its own options: `... uncertainty --help`
        from aerolearn.experiments.uncertainty_cmd import main as uncertainty_main

        try:
            return uncertainty_main(argv[2:])
        except AerolearnError as exc:
            return print_error("aerolearn", exc)
        except KeyboardInterrupt:
            print("aerolearn: interrupted", file=sys.stderr)
            return 130
    try:
        args = _parser().parse_args(argv)
    except SystemExit as exc:  # --help (0) or a one-line parse error (2)
        return int(exc.code or 0)
    try:
        configure_logging(level_from_args(args), getattr(args, "log_file", None))
        return _dispatch(args)
    except AerolearnError as exc:
        return print_error("aerolearn", exc)
    except OSError as exc:  # the environment (permissions, read-only disk), not a bug
        log.info("OS error", exc_info=True)  # -v shows where
        where = f"{exc.filename}: " if exc.filename else ""
        return print_error("aerolearn", f"{where}{exc.strerror or exc}")
    except KeyboardInterrupt:
        print("aerolearn: interrupted", file=sys.stderr)
        return 130


def _preflight(args: argparse.Namespace) -> None:
    """Checks that need no heavy import (torch): the --config file is a readable regular
    file (a FIFO would block), the output folders given as options are writable."""
    from aerolearn.core.config import check_writable_dir, read_regular_file, resolve_config_path

    if getattr(args, "config", None) is not None:
        read_regular_file(resolve_config_path(args.config, REPO), key="--config",
                          source=args.config)
    for cmd, flag, dest in (("run", "--data-dir", "data_dir"), ("fly", "--data-dir", "data_dir"),
                            ("experiment", "--out", "out")):
        value = getattr(args, dest, None) if args.cmd == cmd else None
        if value:
            check_writable_dir(flag, Path(value))


def _dispatch(args: argparse.Namespace) -> int:
    _preflight(args)
    if cli_ops.handles(args):
        return cli_ops.dispatch(args)
    if getattr(args, "config", None) is not None:  # the file itself: errors name --config
        from aerolearn.daemon.settings import load_settings

        load_settings(args.config, key="--config")
    if args.cmd == "run":
        from aerolearn.commands import cmd_run

        return asyncio.run(cmd_run(args.config, args.data_dir, args.seed, args.fresh))
    if args.cmd == "fly":
        from aerolearn.fly_command import cmd_fly

        return asyncio.run(cmd_fly(args.config, args.data_dir, args.seed))
    if args.cmd == "train":
        from aerolearn.commands import cmd_train

        return asyncio.run(cmd_train(args.dataset, args.out, args.config, args.epochs))
    if args.cmd == "calibrate":
        from aerolearn.commands import cmd_calibrate

        return cmd_calibrate(args.dataset, args.policies, args.config)
    if args.cmd == "dataset":
        from aerolearn.commands import cmd_dataset_info

        return cmd_dataset_info(args.dataset)
    if args.cmd == "sitl":
        from sitl.demo import run_demo

        run_demo()
        return 0
    if args.cmd == "experiment":
        if args.which == "scenarios":
            from aerolearn.experiments.scenario_run import cmd_scenarios

            use_ray = bool(args.ray or args.ray_address)
            if use_ray:  # bad Ray flags fail here, one line, before any work
                from aerolearn.experiments.ray_engine import RayEngine

                RayEngine.checked(args.ray_address)
            return cmd_scenarios(args.config, args.out, args.seeds, args.suite,
                                 quick=args.quick, use_ray=use_ray,
                                 ray_address=args.ray_address)
        from aerolearn.experiments.experiment import cmd_experiment, run_serial

        engine = run_serial
        if args.ray or args.ray_address:  # bad Ray flags fail here, one line, before any work
            from aerolearn.experiments.ray_engine import RayEngine

            engine = RayEngine.checked(args.ray_address)
        return cmd_experiment(args.config, args.out, args.seeds, quick=args.quick,
                              engine=engine)
    if args.cmd == "plot":
        from aerolearn.experiments.plots import cmd_plot

        return cmd_plot(args.dir)
    if args.cmd == "replay":
        from aerolearn.experiments.replay_cmd import cmd_replay

        return cmd_replay(args.episode, args.data_dir, args.config, args.policy, args.version,
                          args.mc_samples, args.plot)
    if args.cmd == "evaluate":
        return _evaluate(args)
    if args.cmd == "rosflight":
        from aerolearn.links.rosflight.setup import cmd_setup

        return cmd_setup(args.config, args.set, calibrate=not args.no_calibrate)
    raise AssertionError(args.cmd)


def _evaluate(args: argparse.Namespace) -> int:
    """``aerolearn evaluate``: the nominal path, or one scenario of a suite."""
    baselines = [b for b in args.baselines.split(",") if b]
    if args.scenario is None:
        if args.suite is not None:
            raise ConfigError("--suite", "names the suite of --scenario; give --scenario NAME")
        from aerolearn.experiments.evaluate import cmd_evaluate

        return cmd_evaluate(args.policies, args.config, n=args.n, seed=args.seed,
                            pad_motion=args.pad or "static", serial=args.serial,
                            baselines=baselines)
    if args.pad is not None:
        raise ConfigError("--pad", "not with --scenario: the scenario sets the pad (its "
                          "motion, speed and heading)")
    if args.serial:
        raise ConfigError("--serial", "not with --scenario: scenarios fly on the batched SITL "
                          "only (camera model, payload)")
    from aerolearn.experiments.scenario_run import cmd_evaluate_scenario

    return cmd_evaluate_scenario(args.policies, args.config, args.scenario,
                                 args.suite or "default", n=args.n, seed=args.seed,
                                 baselines=baselines)


if __name__ == "__main__":
    raise SystemExit(main())


__all__ = ["EXIT_USAGE", "main"]
