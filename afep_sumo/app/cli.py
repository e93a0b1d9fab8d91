"""The ``afep-sumo`` command line: a thin layer over the library, config file first.

Exit codes: 0 success; 2 bad input (one line on stderr naming the file, the key and the problem;
nothing written), also an output directory that cannot be written; 1 a run or batch that failed,
also a failure of the operating system during it (disk full, say: one line with the path);
130 interrupted by Ctrl-C (SIGINT), 143 terminated by SIGTERM (what a cluster's time limit
sends). An interrupted or terminated run removes its staging directory, as on Ctrl-C.
"""

from __future__ import annotations

import argparse
import contextlib
import errno
import os
import signal
import sys
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import NoReturn

from afep_sumo import __version__
from afep_sumo.app import batch, bench_optimizers, plots
from afep_sumo.app.runner import run
from afep_sumo.control.registry import CONTROLLER_NAMES
from afep_sumo.errors import ConfigError, SimulationError, Terminated
from afep_sumo.report.files import check_run_dir, check_writable_dir, write_text_atomic
from afep_sumo.scenario.config import check_against_road, load_scenario, parse_outputs
from afep_sumo.scenario.randomize import PlacementError, sample_scenario
from afep_sumo.scenario.schema import json_schema_text, markdown_reference
from afep_sumo.sim import network
from afep_sumo.sim.nets import NETS_DIR
from afep_sumo.sim.road import load_road

#: Summary columns shown by ``run`` on the terminal, with their labels.
SHOWN = (
    ("controller", "controller"), ("lane_change_start_s", "lane change start [s]"),
    ("lane_change_end_s", "lane change end [s]"), ("n_lane_changes", "lane changes"),
    ("collisions", "collisions (own check)"), ("collisions_sumo", "collisions (SUMO)"),
    ("min_gap_m", "min gap [m]"), ("min_ttc_s", "min TTC [s]"),
    ("max_abs_lat_accel_mps2", "max |a_y| [m/s^2]"),
    ("max_abs_yaw_rate_radps", "max |yaw rate| [rad/s]"),
    ("max_abs_steer_manoeuvre_deg", "max |manoeuvre steer| [deg]"),
    ("limit_violations", "limit violations [steps]"), ("mean_speed_mps", "mean speed [m/s]"),
    ("n_plans", "plans"), ("n_fallbacks", "fallbacks"),
    ("plan_time_median_ms", "plan time median [ms]"),
    ("real_time_factor", "real-time factor"),
)


class _Parser(argparse.ArgumentParser):
    """argparse that reports a bad option as one line and exit code 2."""

    def error(self, message: str) -> NoReturn:
        print(f"{self.prog}: error: {message}", file=sys.stderr)
        raise SystemExit(2)


def _parser() -> argparse.ArgumentParser:
    p = _Parser(prog="afep-sumo", description="The Adaptive Field Effect Planner (AFEP) driving "
                "an automated vehicle among SUMO's traffic on curved roads: runs, batches, the "
                "optimiser comparison and the paper's figures.")
    p.add_argument("--version", action="version", version=f"afep-sumo {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)

    r = sub.add_parser("run", help="run one scenario headless and write its reports")
    r.add_argument("scenario", type=Path, help="scenario TOML file")
    r.add_argument("--out", type=Path, help="run directory (default results/<scenario>)")
    r.add_argument("--seed", type=int, help="override the scenario's seed")
    r.add_argument("--controller", choices=CONTROLLER_NAMES, default=CONTROLLER_NAMES[0],
                   help="who drives the ego: the AFEP planner (default) or SUMO's own models")
    r.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario value, e.g. simulation.duration_s=5 (repeatable)")
    r.add_argument("--gui", action="store_true", help="watch in sumo-gui (through traci)")
    r.add_argument("--dump-config", action="store_true",
                   help="print the effective scenario as TOML and exit")
    r.add_argument("--outputs", default=None, metavar="LIST",
                   help="files to write: comma-separated trace, fcd, ssm, gz (compressed), "
                        "or none / all (default: the scenario's [output], else trace,ssm)")
    r.add_argument("--quiet", action="store_true", help="no progress and no summary table")

    sc = sub.add_parser("schema", help="print the scenario format as JSON Schema (or Markdown)")
    sc.add_argument("--format", choices=("json", "markdown"), default="json",
                    help="JSON Schema (default) or the Markdown reference of docs/scenarios.md")
    sc.add_argument("--out", type=Path, default=None,
                    help="write to this file (atomically) instead of stdout")

    b = sub.add_parser("build-net", help="regenerate the SUMO networks in sumo_nets/")
    b.add_argument("--out", type=Path, default=None, help="output directory (default sumo_nets/)")


    batch.add_arguments(sub.add_parser(
        "batch", help="run every scenario x seed x controller, in parallel, into one table"))
    bench_optimizers.add_arguments(sub.add_parser(
        "bench-optimizers", help="compare IPSO with PSO, a GA and SQP on captured problems"))
    plots.add_arguments(sub.add_parser(
        "plot", help="draw the figures of a run, batch or bench-optimizers directory"))
    return p


def main(argv: list[str] | None = None) -> int:
    parser = _parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version, or a bad option already reported in one line
        return int(exc.code or 0)
    if args.command is None:
        parser.print_help(sys.stderr)
        return 2
    with _sigterm_as_interrupt():
        try:
            return _dispatch(args, argv)
        except ConfigError as exc:
            print(f"afep-sumo: {exc}", file=sys.stderr)
            return 2
        except SimulationError as exc:
            print(f"afep-sumo: run failed: {exc}", file=sys.stderr)
            return 1
        except OSError as exc:
            print(f"afep-sumo: {os_error_line(exc)}", file=sys.stderr)
            return 1
        except Terminated as exc:
            print(f"afep-sumo: terminated by {signal.Signals(exc.signum).name}", file=sys.stderr)
            return 128 + exc.signum
        except KeyboardInterrupt:
            print("afep-sumo: interrupted", file=sys.stderr)
            return 130


def _dispatch(args: argparse.Namespace, argv: list[str] | None) -> int:
    if args.command == "run":
        return _run(args, argv)
    if args.command == "build-net":
        return _build_net(args)
    if args.command == "schema":
        return _schema(args)
    if args.command == "batch":
        return batch.command(args)
    if args.command == "bench-optimizers":
        return bench_optimizers.command(args)
    if args.command == "plot":
        return plots.command(args)
    raise AssertionError(args.command)


def os_error_line(exc: OSError) -> str:
    """One line for a failure of the operating system: the path(s), then what went wrong."""
    reason = exc.strerror or (errno.errorcode.get(exc.errno, "") if exc.errno else "") or str(exc)
    paths = [str(p) for p in (exc.filename, exc.filename2) if p is not None]
    return f"{' -> '.join(paths)}: {reason}" if paths else reason


@contextlib.contextmanager
def _sigterm_as_interrupt() -> Iterator[None]:
    """SIGTERM unwinds like Ctrl-C (staging directories removed, reports finished)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, frame: object) -> None:
        raise Terminated(signum)

    old = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


def _run(args: argparse.Namespace, argv: list[str] | None) -> int:

    if args.seed is not None and not 0 <= args.seed < 2**31:
        raise ConfigError("--seed", "", f"must be in [0, 2^31), got {args.seed}")

    outputs = parse_outputs(args.outputs) if args.outputs is not None else None
    scenario = load_scenario(args.scenario, args.overrides)
    if outputs is not None:
        scenario = scenario.with_output(outputs)
    if args.seed is not None:
        scenario = scenario.with_seed(args.seed)
    # what needs the road (lanes, start speeds, the [random] table's ranges), before a
    # --dump-config prints a scenario that would not run
    radii = load_road(scenario.network).lane_radii_m
    check_against_road(scenario, radii, args.overrides)
    if scenario.random and not args.dump_config:
        # a Monte Carlo scenario: this run is the draw of its seed (as in a batch)
        try:
            scenario = sample_scenario(scenario, scenario.simulation.seed, radii)
        except PlacementError as exc:
            raise ConfigError(scenario.source, "random", str(exc)) from None
    if args.dump_config:
        sys.stdout.write(scenario.to_toml())
        return 0
    if args.gui and sys.platform.startswith("linux") and not (
            os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        raise ConfigError("--gui", "", "sumo-gui needs a display (DISPLAY is not set)")
    out = args.out if args.out is not None else Path("results") / scenario.name
    check_run_dir("--out", out)


    command = ["afep-sumo", *(argv if argv is not None else sys.argv[1:])]
    result = run(scenario, out, controller=args.controller, gui=args.gui, command=command,
                 progress=not args.quiet)
    if not args.quiet:
        print(format_summary(result.summary, f"{scenario.name} (seed {scenario.simulation.seed})"))
        print(f"reports written to {out}/")
    return 0


def format_summary(summary: dict, title: str) -> str:
    rows = []
    for key, label in SHOWN:
        value = summary.get(key, "")
        if isinstance(value, float):
            value = f"{value:.3f}" if abs(value) < 1e5 else f"{value:.3g}"
        rows.append((label, str(value) if value != "" else "-"))
    width = max(len(label) for label, _ in rows)
    vwidth = max(len(v) for _, v in rows)
    line = "+" + "-" * (width + 2) + "+" + "-" * (vwidth + 2) + "+"
    out = [title, line]
    out += [f"| {label:<{width}} | {value:>{vwidth}} |" for label, value in rows]
    out.append(line)
    return "\n".join(out)


def _schema(args: argparse.Namespace) -> int:

    text = json_schema_text() if args.format == "json" else markdown_reference()
    if args.out is None:
        sys.stdout.write(text)
        return 0

    if Path(args.out).is_dir():
        raise ConfigError("--out", str(args.out), "is a directory; name the file to write")
    check_writable_dir("--out", Path(args.out).parent)
    write_text_atomic(Path(args.out), text)
    print(args.out)
    return 0


def _build_net(args: argparse.Namespace) -> int:

    out = Path(args.out) if args.out is not None else NETS_DIR
    check_writable_dir("--out", out)
    try:
        paths = network.build_all(out)
    except network.NetconvertError as exc:
        raise SimulationError(str(exc)) from exc
    for path in paths:
        print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
