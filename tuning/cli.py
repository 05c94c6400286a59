"""The ``tuning`` command line."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from tuning.errors import ConfigError

EXIT_BAD_INPUT = 2


class _Parser(argparse.ArgumentParser):
    """An argparse parser whose usage errors are one line and exit code 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        """Report a bad flag in one line."""
        self.exit(
            EXIT_BAD_INPUT,
            f"tuning: error: {message} (see tuning {self.prog.split()[-1]} --help)\n",
        )


def _parser() -> argparse.ArgumentParser:
    p = _Parser(prog="tuning", description="Tune PID controllers by closed-loop optimisation.")
    p.add_argument("--debug", action="store_true", help="show tracebacks")
    sub = p.add_subparsers(dest="command", parser_class=_Parser)
    s = sub.add_parser("simulate", help="simulate the controllers of a config on a scenario")
    s.add_argument("config", help="TOML config, e.g. configs/paper.toml")
    s.add_argument("--scenario", default=None, help="scenario name (default: '1', else the first)")
    s.add_argument(
        "--controller",
        action="append",
        default=None,
        metavar="NAME",
        help="controller to simulate (repeatable; default: all)",
    )
    s.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a config value, e.g. --set plant.ms=2500",
    )
    s.add_argument("--json", action="store_true", help="print one JSON document")
    s.add_argument("--plot", metavar="DIR", type=Path, help="write PNG figures into DIR")
    s.add_argument("--debug", action="store_true", help="show tracebacks")
    return p


def _simulate(args: argparse.Namespace) -> int:
    from tuning import report
    from tuning.config import load

    cfg = load(args.config, args.set)
    if not cfg.scenarios:
        raise ConfigError(
            f"{cfg.source} defines no scenario; add e.g. [scenarios.1] setpoint = 0.05"
        )
    name = args.scenario or ("1" if "1" in cfg.scenarios else next(iter(cfg.scenarios)))
    scenario = cfg.scenario(name)
    traj = args.plot is not None
    if scenario.open_loop:
        from tuning.simulate import simulate

        resp = simulate(cfg.loop, scenario, trajectories=traj)
        if args.json:
            print(
                json.dumps(
                    {"scenario": name, "open_loop": report.open_loop_metrics(resp)}, indent=2
                )
            )
        else:
            print(report.open_loop_table(scenario, resp))
        if traj:
            for f in report.plot_open_loop(args.plot, scenario, resp):
                print(f"wrote {f}", file=sys.stderr)
        return 0
    names = args.controller or list(cfg.controllers)
    if not names:
        raise ConfigError(f"{cfg.source} defines no controller; add e.g. [controllers.P] kc = 1e5")
    specs = [cfg.controller(n) for n in names]
    results = {s.name: (s.gains, s.simulate(cfg.loop, scenario, traj)) for s in specs}
    if args.json:
        doc: dict[str, Any] = {"scenario": name, "controllers": {}}
        for n, (g, resp) in results.items():
            doc["controllers"][n] = {"gains": report.gains_json(g), **report.metrics(resp)}
        print(json.dumps(doc, indent=2))
    else:
        print(report.closed_loop_tables(scenario, results))
    if traj:
        for f in report.plot_closed_loop(args.plot, scenario, cfg.plot_groups, results):
            print(f"wrote {f}", file=sys.stderr)
    return 0


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``tuning`` console script; returns the exit code."""
    argv = sys.argv[1:] if argv is None else argv
    parser = _parser()
    args = parser.parse_args(argv)
    debug = getattr(args, "debug", False) or "--debug" in argv
    if args.command is None:
        parser.print_help()
        return EXIT_BAD_INPUT
    try:
        return {"simulate": _simulate}[args.command](args)
    except ConfigError as exc:
        if debug:
            raise
        print(f"tuning: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("tuning: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
