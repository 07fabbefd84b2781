"""``aerolearn experiment uncertainty``'s command: its own options, then the report
(:mod:`aerolearn.experiments.uncertainty_report`) serially or as one Ray task per policy
(``--ray``, ``--ray-address``: :mod:`aerolearn.experiments.uncertainty_ray`)."""

from __future__ import annotations

import time
from pathlib import Path

from aerolearn.experiments import uncertainty_report as report


def main(argv: list[str]) -> int:
    """``aerolearn experiment uncertainty [options]`` (its own parser, as ``aerolearn sitl``)."""
    from aerolearn.core.argparsing import Parser, float_in, int_in

    p = Parser(prog="aerolearn experiment uncertainty", description=report.__doc__)
    p.add_argument("--data-dir", required=True,
                   help="a finished session's folder (dataset/ and policies/)")
    p.add_argument("--out", default="runs/uncertainty", help="output folder (default: %(default)s)")
    p.add_argument("--config", default="configs/sitl.toml",
                   help="the session's configuration (default: %(default)s)")
    p.add_argument("--n", type=int_in(2, 1_000_000), default=300,
                   help="starts per policy (default: %(default)s)")
    p.add_argument("--seed", type=int_in(0), default=1,
                   help="seed of the starts (default: %(default)s)")
    p.add_argument("--every", type=int_in(1, 1000), default=5,
                   help="score every k-th tick (default: %(default)s)")
    p.add_argument("--samples", type=int_in(2, 100_000), default=1000,
                   help="MC-dropout passes T (default: %(default)s)")
    p.add_argument("--members", type=int_in(2, 100), default=5,
                   help="ensemble members (default: %(default)s)")
    p.add_argument("--ensemble-epochs", type=int_in(0, 100_000), default=0,
                   help="epochs per training of each member, 0: the session's "
                        "(default: %(default)s)")
    p.add_argument("--ignore-before", type=float_in(0.0, 60.0), default=2.0,
                   help="seconds of start transient the _late cue rates ignore "
                        "(default: %(default)s)")
    p.add_argument("--cal-n", type=int_in(0, 1_000_000), default=100,
                   help="held-out calibration flights per policy, 0: none (default: %(default)s)")
    p.add_argument("--max-episode-s", type=float_in(0.0, 600.0), default=0.0,
                   help="episode time limit, 0: the config's (default: %(default)s)")
    p.add_argument("--ray", action="store_true",
                   help="one Ray task per policy (demo v1, R.A.I.) on a local Ray with this "
                        "machine's CPUs (needs the [ray] extra; default: serial)")
    p.add_argument("--ray-address", default=None, metavar="ADDR",
                   help="join the Ray cluster at ADDR (HOST:PORT of `ray start --head`, or "
                        "auto) instead of starting one (default: none)")
    try:
        args = p.parse_args(argv)
    except SystemExit as exc:
        return int(exc.code or 0)
    return run_command(args.data_dir, args.out, args.config, report.ReportConfig(
        n=args.n, seed=args.seed, every=args.every, samples=args.samples,
        members=args.members, ensemble_epochs=args.ensemble_epochs,
        ignore_before_s=args.ignore_before, max_episode_s=args.max_episode_s,
        cal_n=args.cal_n), use_ray=bool(args.ray or args.ray_address),
        ray_address=args.ray_address)


def run_command(data_dir: str, out: str, config: str, rc: report.ReportConfig, *,
                use_ray: bool = False, ray_address: str | None = None) -> int:
    """Check the options (one line each, before any work), run the report, print it."""
    from aerolearn.core.config import check_writable_dir
    from aerolearn.core.errors import AerolearnError
    from aerolearn.daemon.settings import load_settings

    root = Path(data_dir)
    if not (root / "dataset").is_dir() or not (root / "policies").is_dir():
        raise AerolearnError(f"--data-dir {data_dir}: needs dataset/ and policies/ "
                             "(a folder `aerolearn run --data-dir` wrote)")
    check_writable_dir("--out", Path(out))
    cfg = load_settings(config, key="--config")
    if use_ray:  # bad Ray flags fail here, one line
        from aerolearn.experiments.ray_engine import check_flags

        check_flags(ray_address)
    t0 = time.perf_counter()
    print(f"aerolearn experiment uncertainty: {data_dir}, {rc.n} starts per policy", flush=True)
    if use_ray:
        from aerolearn.experiments.uncertainty_ray import run_report_on_ray

        scored = run_report_on_ray(root, cfg, rc, ray_address)
    else:
        scored = report.run_report(root, cfg, rc)
    rows = report.write_report(scored, Path(out), cfg, rc, data_dir)
    print((Path(out) / "report.md").read_text())
    print(f"{len(rows)} rows in {time.perf_counter() - t0:.0f} s; outputs in {out}")
    return 0
