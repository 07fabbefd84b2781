"""The operator's CLI commands: ``service install``, ``dataset export/delete/merge``
(export: ``--lerobot`` or ``--mcap``).

cli.py calls :func:`register_service` and :func:`register_dataset_tools` while it builds
its parser and hands these commands to :func:`dispatch`; the bodies import their modules
lazily so ``--help`` stays instant. Errors are :class:`AerolearnError` (one line, exit 2).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from aerolearn.core.errors import AerolearnError
from aerolearn.ops.logsetup import LEVELS

DATASET_TOOLS = ("export", "delete", "merge")


def register_service(sub: Any) -> None:
    """``aerolearn service install`` on the top-level subparsers."""
    svc = sub.add_parser("service", help="run the daemon as a systemd service")
    svc_sub = svc.add_subparsers(dest="svc_cmd", required=True)
    ins = svc_sub.add_parser(
        "install", help="write the systemd unit for this venv and config (or --print it)",
        description="Writes aerolearn.service (Type=notify, WatchdogSec, Restart=on-failure) "
        "for this Python interpreter and config; then: systemctl daemon-reload && "
        "systemctl enable --now aerolearn.")
    ins.add_argument("--config", default="configs/px4.toml",
                     help="daemon configuration the service runs (default: %(default)s)")
    ins.add_argument("--data-dir", default=None,
                     help="data dir on persistent storage (default: /var/lib/aerolearn, "
                     "with --user ~/.local/share/aerolearn)")
    ins.add_argument("--print", action="store_true", dest="print_only",
                     help="print the unit to stdout and write nothing (default: install it)")
    ins.add_argument("--user", action="store_true",
                     help="a unit for `systemctl --user` (~/.config/systemd/user; "
                     "default: a system unit)")
    ins.add_argument("--run-as", default=None, metavar="ACCOUNT",
                     help="system unit: run the daemon as this account (default: root)")
    ins.add_argument("--unit-dir", default=None,
                     help="write the unit here (default: /etc/systemd/system, with --user "
                     "~/.config/systemd/user)")
    ins.add_argument("--command", default="run",
                     help="aerolearn command the service runs (default: %(default)s)")
    ins.add_argument("--watchdog-s", type=float, default=10.0,
                     help="WatchdogSec: a tick loop stalled this long is restarted "
                     "(default: %(default)s)")
    ins.add_argument("--log-level", default="INFO", type=str.upper, choices=LEVELS,
                     help="the service's --log-level (default: %(default)s)")


def register_dataset_tools(ds_sub: Any) -> None:
    """``export``, ``delete`` and ``merge`` on the ``dataset`` subparsers."""
    ex = ds_sub.add_parser("export", help="export a dataset (--lerobot: LeRobotDataset v3; "
                           "--mcap: Foxglove flight logs)")
    fmt = ex.add_mutually_exclusive_group(required=True)
    fmt.add_argument("--lerobot", metavar="OUT",
                     help="write a LeRobotDataset v3.0 folder here (must not exist; "
                     "default: give this or --mcap)")
    fmt.add_argument("--mcap", metavar="DIR",
                     help="write one MCAP flight log per episode into DIR (created if missing; "
                     "default: give this or --lerobot)")
    ex.add_argument("--task", default="land on the pad",
                    help="task text of every episode (default: %(default)s)")
    ex.add_argument("dataset", help="a dataset folder written by the daemon")
    de = ds_sub.add_parser("delete", help="delete one episode from a dataset")
    de.add_argument("dataset", help="a dataset folder written by the daemon")
    de.add_argument("episode", type=int, help="episode index (see `dataset info`)")
    me = ds_sub.add_parser("merge", help="merge datasets A and B into a new dataset OUT")
    me.add_argument("out", help="new dataset folder (must not exist)")
    me.add_argument("a", help="first dataset (its episodes come first)")
    me.add_argument("b", help="second dataset (renumbered after A's)")


def handles(args: argparse.Namespace) -> bool:
    return args.cmd == "service" or (args.cmd == "dataset" and args.ds_cmd in DATASET_TOOLS)


def dispatch(args: argparse.Namespace) -> int:
    if args.cmd == "service":
        return _service_install(args)
    if args.ds_cmd == "export" and args.mcap is not None:
        from aerolearn.data.flightlog import export_flight_logs

        print(export_flight_logs(Path(args.dataset), Path(args.mcap)))
        return 0
    if args.ds_cmd == "export":
        from aerolearn.data.lerobot_export import export_lerobot

        rep = export_lerobot(Path(args.dataset), Path(args.lerobot), task=args.task)
        print(rep)
        return 0
    if args.ds_cmd == "delete":
        from aerolearn.data.dataset_tools import delete_episode

        print(delete_episode(Path(args.dataset), args.episode))
        return 0
    if args.ds_cmd == "merge":
        from aerolearn.data.dataset_tools import merge_datasets

        print(merge_datasets(Path(args.out), Path(args.a), Path(args.b)))
        return 0
    raise AssertionError(args)


def _service_install(args: argparse.Namespace) -> int:
    from aerolearn.ops.service_unit import (
        default_unit_dir,
        install,
        next_steps,
        render_unit,
        spec_for_here,
    )

    if args.user and args.run_as:
        raise AerolearnError("--run-as is for system units; a --user unit runs as you")
    spec = spec_for_here(args.config, args.data_dir, user_unit=args.user, user=args.run_as,
                         command=args.command, watchdog_s=args.watchdog_s,
                         log_level=args.log_level)
    if args.print_only:
        sys.stdout.write(render_unit(spec))
        return 0
    unit_dir = Path(args.unit_dir) if args.unit_dir else default_unit_dir(args.user)
    path = install(spec, unit_dir)
    print(f"wrote {path} (data in {spec.data_dir})")
    print(next_steps(spec))
    return 0
