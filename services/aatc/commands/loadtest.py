"""``aatc bench load`` (formerly ``aatc loadtest``; also ``python -m loadtest`` from the
repository root): the real-time load test of ``aatc.loadgen`` (``docs/loadtest.md``)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from aatc.commands.common import checkout_path
from aatc.commands.errors import (
    ErrorRule,
    UserError,
    map_errors,
)
from aatc.progress import Progress

__all__ = ["add_loadtest"]

#: The suite's scenarios, whose London zones the random missions avoid.
SUITE = "scenarios"

#: The load test's failures, said as the library says them.
_AS_BEFORE = tuple(
    ErrorRule(where)
    for where in (
        "aatc.loadgen.engine:LoadError",
        "aatc.loadgen.missions:MissionError",
        "aatc.client.core:ConnectError",
        "aatc.client.core:ServiceUnavailableError",
    )
)


def _add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--drones", "-n", type=int, default=1000, help="drones (ramp: the first step)")
    p.add_argument("--duration", type=float, default=60.0, help="seconds of flight (not ramp)")
    p.add_argument("--seed", type=int, default=1, help="seed of the random missions")
    p.add_argument(
        "--missions",
        metavar="SCENARIO",
        help="fly the drones of this scenario file (e.g. from `aatc scenario generate`); "
        "default: random London missions clear of the suite's no-fly zones",
    )
    p.add_argument(
        "--zones-from",
        metavar="DIR",
        help="scenarios whose London no-fly zones the random missions avoid (default: "
        f"{SUITE}/ of a checkout of the repository)",
    )
    p.add_argument("--box-km", type=float, default=16.0, help="side of the random missions' box")
    ramp = p.add_argument_group("ramp (raise N until the service falls behind)")
    ramp.add_argument("--ramp", action="store_true")
    ramp.add_argument("--ramp-step", type=int, default=2000, help="drones added per step")
    ramp.add_argument("--ramp-step-s", type=float, default=30.0, help="seconds per step")
    ramp.add_argument("--ramp-max", type=int, default=40_000, help="stop here")
    ramp.add_argument(
        "--ramp-within", type=float, default=0.999, help="a step passes with this share within 1 s"
    )
    p.add_argument(
        "--connect",
        action="append",
        metavar="ENDPOINT",
        help="a running service's router (repeat for every router); default: start a dev node",
    )
    p.add_argument("--config", help="Zenoh json5 config file (default: $ZENOH_CONFIG)")
    p.add_argument(
        "--keep-env",
        action="store_true",
        help="with --connect: do not load the missions' environment (the service keeps its own)",
    )
    p.add_argument(
        "--watch",
        action="append",
        default=[],
        metavar="NAME=PID",
        help="another process to measure in /proc (e.g. a router of the cluster)",
    )
    p.add_argument(
        "--watch-cluster",
        metavar="LOGS",
        help="watch every process of the cluster started with `aatc cluster up --logs LOGS` "
        "(its CPU is summed into the summary's cluster_cpu_us_per_drone_s)",
    )
    p.add_argument(
        "--rt-batch-s",
        type=float,
        default=None,
        help="the dev node's real-time batch period (default: the service's; 1 = the old "
        "one tick a second)",
    )
    p.add_argument(
        "--flood-hz",
        type=float,
        default=0.0,
        metavar="HZ",
        help="one more drone, registered, floods its own telemetry at HZ messages/s "
        "(e.g. 10000); the summary's latencies are the other drones'",
    )
    p.add_argument("--flood-uid", default=None, help="the flooding drone's uid")
    p.add_argument(
        "--zone-at",
        type=float,
        default=None,
        metavar="S",
        help="add a live no-fly zone S seconds into the flight (as the operator) and measure "
        "how fast the drones it concerns are steered round it",
    )
    p.add_argument(
        "--zone-km", type=float, default=2.0, help="side of that square zone (km; default 2)"
    )
    p.add_argument("--out", default="out/loadtest", help="directory for loadtest.json and .png")
    p.add_argument("--quiet", action="store_true", help="no live progress line")


def add_loadtest(p: argparse.ArgumentParser) -> None:
    _add_arguments(p)
    p.set_defaults(func=_cmd)


def _cmd(args: argparse.Namespace) -> int:
    from aatc.loadgen.engine import LoadConfig, run_load
    from aatc.loadgen.missions import RandomCityMissions, ScenarioMissions, suite_zones
    from aatc.loadgen.report import format_summary, write_json, write_plot
    from aatc.nodes.service import RT_BATCH_S

    if args.drones < 1:
        raise UserError("--drones must be at least 1")
    if args.duration <= 0:
        raise UserError("--duration must be positive")
    if args.flood_hz < 0 or args.flood_hz > 1e6:
        raise UserError("--flood-hz must be in 0..1000000 messages/s")
    if args.ramp:
        # A step is judged on the whole seconds after its settling time; the last
        # second is still open.  A shorter step would be judged on no report at all.
        shortest_s = LoadConfig.settle_s + 3.0
        if args.ramp_step_s < shortest_s:
            raise UserError(
                f"--ramp-step-s must be at least {shortest_s:g} s: a step's first "
                f"{LoadConfig.settle_s:g} s are left out of its verdict"
            )
        if args.ramp_step < 1:
            raise UserError("--ramp-step must be at least 1")
        if not 0.0 < args.ramp_within <= 1.0:
            raise UserError("--ramp-within must be a share in (0, 1]")
    if args.keep_env and not args.connect:
        raise UserError("--keep-env needs --connect (a dev node starts with no environment)")
    if args.rt_batch_s is not None and args.connect:
        raise UserError("--rt-batch-s sets the dev node's period; a --connect service has its own")
    watch = {}
    for item in args.watch:
        name, _, pid = item.partition("=")
        if not name or not pid.isdigit():
            raise UserError(f"--watch {item!r}: expected NAME=PID")
        watch[name] = int(pid)
    if args.watch_cluster:
        from aatc.loadgen.cpu import ClusterStateError, cluster_processes

        if not args.connect:
            raise UserError("--watch-cluster needs --connect (the cluster's routers)")
        try:
            watch.update(cluster_processes(args.watch_cluster))
        except ClusterStateError as exc:
            raise UserError(f"--watch-cluster: {exc}") from None
    with map_errors():
        if args.missions:
            source = ScenarioMissions(args.missions)
        else:
            zones = suite_zones(checkout_path(args.zones_from, SUITE, "--zones-from"))
            source = RandomCityMissions(zones, seed=args.seed, half_width_m=args.box_km * 500.0)
    quiet = args.quiet or not sys.stdout.isatty()
    live = _Live()
    cfg = LoadConfig(
        drones=args.drones,
        duration_s=args.duration,
        seed=args.seed,
        ramp=args.ramp,
        ramp_step=args.ramp_step,
        ramp_step_s=args.ramp_step_s,
        ramp_max=max(args.ramp_max, args.drones),
        ramp_within_1s=args.ramp_within,
        connect=args.connect,
        config_file=args.config,
        load_env=not args.keep_env,
        rt_batch_s=RT_BATCH_S if args.rt_batch_s is None else args.rt_batch_s,
        watch=watch,
        flood_hz=args.flood_hz,
        flood_uid=args.flood_uid,
        zone_at_s=args.zone_at,
        zone_side_m=1000.0 * args.zone_km,
        progress=None if args.quiet else (live.show if not quiet else print),
    )
    with map_errors(rules=_AS_BEFORE):
        result = run_load(cfg, source)
    live.bar.close()
    out = Path(args.out)
    j = write_json(result, out / "loadtest.json")
    png = write_plot(result, out / "loadtest.png")
    print(format_summary(result))
    print(f"json: {j}\nplot: {png}")
    s = result["summary"]
    return 0 if s["missed"] == 0 and s["losses_of_separation"] == 0 else 1


class _Live:
    """The load test's lines on a terminal: the per-second figures (``t=...``) redrawn in
    place on one line (``aatc.progress``), every other message on a line of its own."""

    def __init__(self) -> None:
        self.bar = Progress("", stream=sys.stdout)

    def show(self, line: str) -> None:
        if line.startswith("t="):
            self.bar.status(line)
        else:
            self.bar.print(line)
