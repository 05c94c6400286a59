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
    s.add_argument(
        "--result",
        metavar="FILE",
        action="append",
        default=[],
        help="also simulate the controller of a tuning result (result.json or its DIR)",
    )
    s.add_argument("--debug", action="store_true", help="show tracebacks")

    t = sub.add_parser("tune", help="tune a PID on a config's loop")
    t.add_argument("config", help="TOML config, e.g. configs/paper.toml")
    t.add_argument("--tuner", help="tuner name (see tuning list) or module:Class")
    t.add_argument("--objective", help="objective name (see tuning list) or module:function")
    t.add_argument("--scenario", help="closed-loop scenario to tune on")
    t.add_argument("--budget", type=int, help="evaluations allowed")
    t.add_argument("--seed", type=int, help="random seed")
    t.add_argument("--jobs", type=int, help="worker processes (default: all cores)")
    t.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a config value, e.g. --set tuners.ga.population=60",
    )
    t.add_argument("--out", type=Path, metavar="DIR", help="write result.json into DIR")
    t.add_argument("--json", action="store_true", help="print one JSON document")
    t.add_argument("--debug", action="store_true", help="show tracebacks")

    ls = sub.add_parser("list", help="list the tuners and objectives")
    ls.add_argument("--debug", action="store_true", help="show tracebacks")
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
    names = args.controller or (list(cfg.controllers) if not args.result else [])
    if not names and not args.result:
        raise ConfigError(f"{cfg.source} defines no controller; add e.g. [controllers.P] kc = 1e5")
    specs = [_result_spec(path) for path in args.result] + [cfg.controller(n) for n in names]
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


def _result_spec(path: str):
    from tuning.config import ControllerSpec
    from tuning.controllers import PID
    from tuning.result import load_gains

    tuner, gains, structure = load_gains(path)
    pid = PID(structure.get("derivative", "error"), structure.get("filter_n"))
    return ControllerSpec(f"tuned({tuner})", pid, gains, f"from {path}")


def _tune(args: argparse.Namespace) -> int:
    from tuning import report
    from tuning.config import load
    from tuning.progress import ProgressBar
    from tuning.run import problem_from_config, run_tuner
    from tuning.tuners import make_tuner

    cfg = load(args.config, args.set)
    spec = cfg.tuning
    name = args.tuner or spec.tuner
    tuner = make_tuner(name, spec.options.get(name, {}))
    problem = problem_from_config(
        cfg, scenario=args.scenario, objective=args.objective, budget=args.budget, jobs=args.jobs
    )
    bar = ProgressBar(problem.budget)
    problem.listeners.append(bar)
    seed = spec.seed if args.seed is None else args.seed
    try:
        result = run_tuner(tuner, problem, seed, config_digest=cfg.digest, name=name)
    finally:
        bar.close()
    scenario = problem.scenario
    tuned = _result_like_spec(result, problem.structure)
    results = {tuned.name: (tuned.gains, tuned.simulate(cfg.loop, scenario))}
    if args.out:
        path = result.write(args.out)
        print(f"wrote {path}", file=sys.stderr)
    if args.json:
        doc = {
            "tuner": result.tuner,
            "objective": result.objective,
            "scenario": result.scenario,
            "gains": result.gains.to_dict(),
            "cost": report._num(result.cost),
            "n_evals": result.n_evals,
            "n_penalised": result.n_penalised,
            "wall_time_s": result.wall_time_s,
            "seed": result.seed,
            "metrics": report.metrics(results[tuned.name][1]),
            **{k: v for k, v in result.info.items()},
        }
        print(json.dumps(doc, indent=2))
        return 0
    for n, c in cfg.controllers.items():
        results[n] = (c.gains, c.simulate(cfg.loop, scenario))
    g = result.gains
    rate = result.n_evals / max(result.wall_time_s, 1e-9)
    print(
        f"{result.tuner} on {result.objective} (scenario {result.scenario}, seed {result.seed}): "
        f"Kc = {g.kc:.6g} N/m, τI = {g.ti if g.ti is None else f'{g.ti:.6g}'} s, "
        f"τD = {g.td if g.td is None else f'{g.td:.6g}'} s"
    )
    extra = "".join(f", {k} = {v:.6g}" for k, v in result.info.items())
    print(
        f"cost {result.cost:.6g} after {result.n_evals} evaluations in {result.wall_time_s:.2f} s "
        f"({rate:,.0f}/s; {result.n_penalised} unstable candidates penalised){extra}\n"
    )
    print(report.closed_loop_tables(scenario, results))
    return 0


def _result_like_spec(result, structure):
    from tuning.config import ControllerSpec

    return ControllerSpec(f"tuned({result.tuner})", structure, result.gains)


def _list(args: argparse.Namespace) -> int:
    from tuning.objectives import OBJECTIVES
    from tuning.tuners import TUNERS
    from tuning.tuners._base import summary

    print("tuners:")
    for name, factory in TUNERS:
        print(f"  {name:<18} {summary(factory)}")
    print("objectives:")
    for name, obj in OBJECTIVES:
        print(f"  {name:<18} {obj.summary}")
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
        return {"simulate": _simulate, "tune": _tune, "list": _list}[args.command](args)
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
