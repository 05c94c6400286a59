"""The ``tuning`` command line."""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

from tuning.errors import ConfigError

EXIT_BAD_INPUT = 2
#: the tuners `tuning compare` runs unless told (kept equal to tuning.session.DEFAULT_TUNERS
#: by a test; written out here so that --help imports nothing heavy)
DEFAULT_TUNERS = ("ziegler-nichols", "tyreus-luyben", "random", "ga", "de", "bayes")


class _Parser(argparse.ArgumentParser):
    """An argparse parser whose usage errors are one line and exit code 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        """Report a bad flag in one line."""
        self.exit(
            EXIT_BAD_INPUT,
            f"tuning: error: {message} (see {self.prog} --help)\n",
        )


def _directory(text: str) -> Path:
    """A directory argument: a non-empty path (``--out ""`` would mean the current one)."""
    if not text.strip():
        raise argparse.ArgumentTypeError("a directory must be a non-empty path")
    return Path(text)


def _backend_flags(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--backend", default="loky", help="loky (processes on this machine, default) or dask"
    )
    p.add_argument("--scheduler", metavar="ADDRESS", help="Dask scheduler, with --backend dask")


def _parser() -> argparse.ArgumentParser:
    p = _Parser(prog="tuning", description="Tune PID controllers by closed-loop optimisation.")
    p.add_argument("--debug", action="store_true", help="show tracebacks")
    sub = p.add_subparsers(dest="command", parser_class=_Parser)
    s = sub.add_parser("simulate", help="simulate the controllers of a config on a scenario")
    s.add_argument("config", help="TOML config, e.g. configs/paper.toml")
    s.add_argument(
        "--scenario",
        default=None,
        help="scenario name (default: [tuning] scenario, else the config's first)",
    )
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
    s.add_argument("--plot", metavar="DIR", type=_directory, help="write PNG figures into DIR")
    s.add_argument(
        "--tmax",
        type=float,
        metavar="SECONDS",
        help="with --plot: show 0 <= t <= SECONDS only (default: the whole horizon and a zoom "
        "on the early transient)",
    )
    s.add_argument(
        "--result",
        metavar="FILE",
        action="append",
        default=[],
        help="also simulate the controller of a tuning result (result.json or its DIR), "
        "beside the config's controllers (or those named by --controller)",
    )
    s.add_argument(
        "--pick",
        metavar="RULE",
        help="with --result of several objectives: replay the point of its Pareto front that "
        "RULE picks: knee, best:NAME, or best:NAME,OTHER<=BOUND (e.g. best:ise,max_force<=3000)",
    )
    s.add_argument("--debug", action="store_true", help="show tracebacks")

    t = sub.add_parser("tune", help="tune a PID on a config's loop")
    t.add_argument("config", nargs="?", help="TOML config, e.g. configs/paper.toml")
    t.add_argument("--tuner", help="tuner name (see tuning list) or module:Class")
    t.add_argument(
        "--objective",
        nargs="+",
        metavar="NAME",
        help="objective name (see tuning list) or module:function; 2 or 3 names (registered "
        "objectives or any criterion, e.g. ise max_force) tune a Pareto front",
    )
    t.add_argument(
        "--reference",
        nargs="+",
        type=float,
        metavar="X",
        help="with several objectives: the hypervolume's reference point, one number per "
        "objective in its unit (default: the front's nadir plus 10 %% of its range)",
    )
    t.add_argument(
        "--scenario",
        help="closed-loop scenario to tune on (default: [tuning] scenario, else the config's "
        "first closed-loop one)",
    )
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
    _constraint_flag(t)
    t.add_argument(
        "--out",
        type=_directory,
        metavar="DIR",
        help="checkpoint every batch and write result.json into DIR",
    )
    t.add_argument(
        "--resume", type=_directory, metavar="DIR", help="continue the run checkpointed in DIR"
    )
    t.add_argument(
        "--plugin",
        action="append",
        default=[],
        metavar="MODULE:NAME",
        help="with --resume: allow the run's module:name tuner or objective to be imported "
        "(a resumed run imports no code its directory alone names)",
    )
    _backend_flags(t)
    t.add_argument("--json", action="store_true", help="print one JSON document")
    t.add_argument("--debug", action="store_true", help="show tracebacks")

    c = sub.add_parser("compare", help="compare tuners over seeds, scenarios and objectives")
    c.add_argument(
        "config", nargs="?", help="TOML config, e.g. configs/paper.toml (not with --suite)"
    )
    c.add_argument(
        "--suite",
        type=_directory,
        metavar="DIR",
        help="compare on every *.toml of DIR (e.g. configs/suite/), each on its own [tuning] "
        "scenario and objective: per tuner the fraction of (plant, seed) runs within 1 %% of "
        "the plant's best cost, against evaluations",
    )
    c.add_argument(
        "--tuners",
        nargs="+",
        metavar="NAME",
        help=f"default: {' '.join(DEFAULT_TUNERS)}",
    )
    c.add_argument("--seeds", type=int, default=5, help="seeds per tuner (default 5)")
    c.add_argument("--budget", type=int, help="evaluations per run (default: the config's)")
    c.add_argument("--scenario", nargs="+", metavar="NAME", help="closed-loop scenarios")
    c.add_argument("--objective", nargs="+", metavar="NAME", help="objectives")
    c.add_argument("--jobs", type=int, help="cells run at once (default: all cores)")
    c.add_argument(
        "--set", action="append", default=[], metavar="KEY=VALUE", help="override a config value"
    )
    _constraint_flag(c)
    c.add_argument(
        "--out",
        type=_directory,
        metavar="DIR",
        help="write compare.json and figures; every finished run goes to DIR/cells.jsonl",
    )
    c.add_argument(
        "--resume",
        action="store_true",
        help="with --out DIR: skip the runs DIR/cells.jsonl already holds",
    )
    _backend_flags(c)
    c.add_argument("--json", action="store_true", help="print one JSON document")
    c.add_argument("--debug", action="store_true", help="show tracebacks")

    ls = sub.add_parser("list", help="list the tuners and objectives")
    ls.add_argument("--debug", action="store_true", help="show tracebacks")
    return p


def _simulate(args: argparse.Namespace) -> int:
    from tuning import _kernel, report
    from tuning.config import load

    if args.tmax is not None:
        if args.plot is None:
            raise ConfigError("--tmax sets the time axis of the figures; add --plot DIR")
        if not (math.isfinite(args.tmax) and args.tmax > 0):
            raise ConfigError(f"--tmax must be a time > 0, s, e.g. 10 (got {args.tmax})")
    cfg = load(args.config, args.set)
    name = args.scenario or cfg.default_scenario()
    scenario = cfg.scenario(name)
    from tuning.config import road_unfelt

    if (unfelt := road_unfelt(cfg.loop, scenario)) is not None:
        print(f"tuning: warning: {unfelt}", file=sys.stderr)
    traj = args.plot is not None
    if args.pick is not None and not args.result:
        raise ConfigError(
            f"--pick {args.pick!r} picks a point of a tuning result's Pareto front; add "
            "--result DIR"
        )
    specs = [_result_spec(path, args.pick) for path in args.result]
    specs += [cfg.controller(n) for n in args.controller or cfg.controllers]
    _kernel.prepare(cfg.loop, [(c.controller, c.gains) for c in specs])
    if scenario.open_loop or not specs:
        from tuning.simulation import simulate

        # an open-loop scenario, or a config without controllers: the plant alone, driven by
        # the scenario's force (or, in a closed-loop scenario, by u = the set-point signal)
        resp = simulate(cfg.loop, scenario, trajectories=traj, ride=True)
        if not scenario.open_loop:
            print(
                f"tuning: {cfg.source} has no controller: the plant in open loop, u = the "
                f"set-point of scenario {name!r} (add [controllers.NAME] or --result DIR)",
                file=sys.stderr,
            )
        if args.json:
            doc = {"scenario": name, "open_loop": report.open_loop_metrics(resp)}
            print(json.dumps(doc, indent=2))
        else:
            print(report.open_loop_table(scenario, resp, units=cfg.units))
        if traj:
            for f in report.plot_open_loop(
                args.plot, scenario, resp, units=cfg.units, tmax=args.tmax
            ):
                print(f"wrote {f}", file=sys.stderr)
        return 0
    results = {s.name: (s.gains, s.simulate(cfg.loop, scenario, traj)) for s in specs}
    structures = {s.name: s.controller for s in specs}
    robust = _robustness(cfg.loop, specs)
    if args.json:
        doc: dict[str, Any] = {"scenario": name, "loop": cfg.loop.describe(), "controllers": {}}
        for n, (g, resp) in results.items():
            doc["controllers"][n] = {
                "gains": report.gains_json(g),
                "structure": report.structure_json(structures[n]),
                **report.metrics(resp),
                "robustness": report.robustness_json(robust[n]),
            }
        print(json.dumps(doc, indent=2))
    else:
        print(
            report.closed_loop_tables(
                scenario,
                results,
                units=cfg.units,
                loop=cfg.loop,
                structures=structures,
                robustness=robust,
            )
        )
    if traj:
        for f in report.plot_closed_loop(
            args.plot, scenario, cfg.plot_groups, results, units=cfg.units, tmax=args.tmax
        ):
            print(f"wrote {f}", file=sys.stderr)
    return 0


def _robustness(loop, specs) -> dict[str, dict[str, Any] | None]:
    """Each controller's robustness (`tuning.robustness.of_controller`), by name.

    None, with a one-line warning, for a controller whose loop gain does not allow it (one
    that does not vanish at high frequency, dead time with poles on the imaginary axis).
    """
    from tuning.robustness import of_controller
    from tuning.simulation import is_baseline

    out: dict[str, dict[str, Any] | None] = {}
    for spec in specs:
        if is_baseline(spec.controller):  # state feedback: no loop gain through the sensor
            out[spec.name] = None
            continue
        try:
            out[spec.name] = of_controller(loop, spec.controller, spec.gains)
        except ConfigError as exc:
            print(f"tuning: warning: no robustness for {spec.name!r}: {exc}", file=sys.stderr)
            out[spec.name] = None
    return out


def _tuned_spec(tuner: str, gains, structure: dict, description: str = ""):
    """A controller spec ``tuned(TUNER)`` for tuned gains and their PID structure."""
    from tuning.config import ControllerSpec
    from tuning.controllers import PID

    return ControllerSpec(f"tuned({tuner})", PID.from_dict(structure), gains, description)


def _result_spec(path: str, pick: str | None = None):
    """The controller of a result file; with ``pick``, the point of its front it picks."""
    from tuning.result import Result

    r = Result.load(path)
    if pick is None:
        return _tuned_spec(r.tuner, r.gains, r.structure, f"from {path}")
    r = r.pick(pick)
    spec = _tuned_spec(r.tuner, r.gains, r.structure, f"{r.picked} of the front in {path}")
    return replace(spec, name=f"tuned({r.tuner}, {r.picked})")


def _objective_name(values: list[str] | None) -> str | list[str] | None:
    """``--objective`` as given: one name, or a list of several."""
    if values is None:
        return None
    return values[0] if len(values) == 1 else list(values)


def _controller_costs(cfg, scenario, objective, specs) -> dict[str, dict[str, float]]:
    """The costs of controllers in several objectives, from a simulation of ``scenario``.

    Robustness criteria come from `tuning.robustness.of_controller` where an objective reads
    them; a controller that cannot be scored (an objective that needs what its loop lacks) is
    left out with a one-line warning.
    """
    import numpy as np

    from tuning.robustness import of_controller
    from tuning.simulation import is_baseline

    out: dict[str, dict[str, float]] = {}
    for spec in specs:
        try:
            resp = spec.simulate(cfg.loop, scenario)
            if objective.robustness and not is_baseline(spec.controller):
                extra = of_controller(cfg.loop, spec.controller, spec.gains)
                resp.criteria.update({k: np.array([float(v)]) for k, v in extra.items()})
            costs = np.asarray(objective(resp), dtype=float)[0]
        except (ConfigError, KeyError) as exc:
            print(f"tuning: warning: controller {spec.name!r} not on the figure: {exc}",
                  file=sys.stderr)  # fmt: skip
            continue
        out[spec.name] = dict(zip(objective.names, costs.tolist(), strict=True))
    return out


def _constraint_flag(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--constraint",
        action="append",
        default=[],
        metavar="NAME<=BOUND",
        help="a bound the tuned PID must meet, e.g. --constraint ms<=1.4 --constraint gm>=2 "
        "(any criterion; as [constraints] in the config)",
    )


def constraint_overrides(texts: list[str]) -> list[str]:
    """``--constraint ms<=1.4`` as the config override ``constraints.ms="<= 1.4"``."""
    from tuning.constraints import Constraint

    out, seen = [], set()
    for text in texts:
        c = Constraint.parse(text)
        if c.name in seen:
            raise ConfigError(
                f"--constraint {c.name} given twice: one bound per criterion (a config's "
                "[constraints] table has one key per criterion too); keep one"
            )
        seen.add(c.name)
        out.append(f'constraints.{c.name}="{c.op} {c.bound!r}"')
    return out


def _tune(args: argparse.Namespace) -> int:
    import time

    from tuning import _kernel, report, session
    from tuning.config import load
    from tuning.problem import WorkerError

    flags = dict(progress=True, handle_sigterm=True, n_jobs=args.jobs)
    if args.plugin and not args.resume:
        raise ConfigError(
            "--plugin allows a resumed run's code; a new run takes --tuner/--objective "
            "MODULE:NAME directly"
        )
    if args.resume:
        given = [
            flag
            for flag, value in (
                ("CONFIG", args.config),
                ("--tuner", args.tuner),
                ("--objective", args.objective),
                ("--reference", args.reference),
                ("--scenario", args.scenario),
                ("--budget", args.budget),
                ("--seed", args.seed),
                ("--set", args.set or None),
                ("--constraint", args.constraint or None),
                ("--out", args.out),
            )
            if value is not None
        ]
        if given:
            raise ConfigError(
                f"--resume DIR takes the run from DIR/run.json; give no config or tuning flags "
                f"(got {', '.join(given)}; only --jobs, --json and --backend apply)"
            )
        cfg, ckpt, _ = session.load_run(args.resume, repair=False)
        meta = ckpt.meta
        tuner = ckpt.meta["tuner"]
        finished = session.finished_run(args.resume) is not None
        if finished:
            print(
                f"tuning: the run in {args.resume} is finished; its result as recorded "
                "(nothing run, nothing written)",
                file=sys.stderr,
            )
        out = args.resume

        def run():
            return session.resume(args.resume, plugins=args.plugin, **flags)

    else:
        if not args.config:
            raise ConfigError(
                "tuning tune needs a CONFIG (e.g. configs/paper.toml) or --resume DIR"
            )
        cfg = load(args.config, args.set + constraint_overrides(args.constraint))
        meta = session.plan(
            cfg,
            tuner=args.tuner,
            objective=_objective_name(args.objective),
            scenario=args.scenario,
            budget=args.budget,
            seed=args.seed,
            reference=args.reference,
        )
        out = args.out
        tuner = meta["tuner"]
        finished = False
        elsewhere = Path(f"tuning-interrupted-{time.strftime('%Y%m%d-%H%M%S')}")

        def run():
            return session.start(cfg, meta, out=out, interrupted_to=elsewhere, **flags)

    _kernel.prepare(
        cfg.loop,
        [] if args.json else [(c.controller, c.gains) for c in cfg.controllers.values()],
        tuned=cfg.tuning.structure,
        batch=1 if tuner in ("ziegler-nichols", "tyreus-luyben") else 16,
    )
    try:
        result = run()
    except session.RunInterrupted as exc:
        if exc.result is None:
            print("tuning: interrupted before any evaluation; nothing to save", file=sys.stderr)
            return exc.code
        how = (
            f"resume with: tuning tune --resume {out}"
            if out
            else "rerun with --out DIR to be able to resume"
        )
        print(
            f"tuning: interrupted after {exc.n_evals} of {exc.budget} evaluations; "
            f"best so far {exc.result.cost:.6g} written to {exc.path}; {how}",
            file=sys.stderr,
        )
        return exc.code
    except WorkerError as exc:
        print(f"tuning: error: {exc}", file=sys.stderr)
        return 1
    scenario = cfg.scenario(result.scenario)
    tuned = _tuned_spec(result.tuner, result.gains, result.structure)
    if result.objectives:  # several objectives: the result's gains are its front's knee
        tuned = replace(tuned, name=f"tuned({result.tuner}, {result.picked})")
    results = {tuned.name: (tuned.gains, tuned.simulate(cfg.loop, scenario))}
    if out is not None and not finished:
        print(f"wrote {out / 'result.json'}", file=sys.stderr)
        if result.objectives:
            from tuning.objectives import resolve

            points = _controller_costs(
                cfg, scenario, resolve(result.objectives), list(cfg.controllers.values())
            )
            fig = report.plot_front(out / "front.png", result, points, units=cfg.units)
            print(f"wrote {fig}", file=sys.stderr)
    if result.n_evals and result.n_penalised == result.n_evals:
        pen = ", ".join(f"{k}: {v}" for k, v in result.penalties.items())
        print(
            f"tuning: warning: every candidate was penalised ({pen}): no stable controller was "
            "found in the search box, and the costs shown are the penalty; move or widen "
            "[bounds] (docs/config.md)",
            file=sys.stderr,
        )
    if result.on_bound:
        print(
            f"tuning: warning: {', '.join(result.on_bound)} on the edge of the search box: the "
            "optimum may lie beyond it; widen [bounds] in the config (docs/config.md)",
            file=sys.stderr,
        )
    if result.constraints and not result.feasible:
        print(
            f"tuning: warning: no candidate met the constraints ({'; '.join(result.constraints)}"
            f"); the result is the least violating one, total relative violation "
            f"{report.sig(result.violation)} (widen the bounds, raise the budget, or relax them)",
            file=sys.stderr,
        )
    spread = None
    if cfg.spread is not None and finished:
        print(
            "tuning: (a finished run over a spread of plants: rerun it without --resume for the "
            "robust-vs-nominal table, which tunes the nominal plant too)",
            file=sys.stderr,
        )
    elif cfg.spread is not None:
        from tuning import spread as spread_report

        print(
            "tuning: tuning the nominal plant alone too (same tuner, budget and seed), to show "
            "the nominal optimum beside the robust one on every variant",
            file=sys.stderr,
        )
        nominal = spread_report.nominal_optimum(cfg, meta, flags.get("n_jobs"))
        spread = spread_report.report(cfg, meta, result, nominal)
    if args.json:
        (robust,) = _robustness(cfg.loop, [tuned]).values()
        doc = {
            "tuner": result.tuner,
            "objective": result.objective,
            "scenario": result.scenario,
            "gains": result.gains.to_dict(),
            "cost": report._num(result.cost),
            "n_evals": result.n_evals,
            "n_penalised": result.n_penalised,
            "penalties": result.penalties,
            "wall_time_s": result.wall_time_s,
            "seed": result.seed,
            "on_bound": result.on_bound,
            "constraints": result.constraints,
            "feasible": result.feasible,
            "violation": report._num(result.violation),
            "loop": cfg.loop.describe(),
            "structure": tuned.controller.to_dict(),
            "metrics": report.metrics(results[tuned.name][1]),
            "robustness": report.robustness_json(robust),
            **{k: v for k, v in result.info.items()},
        }
        if spread is not None:
            doc["spread"] = spread
        if result.objectives:
            doc.update(report.front_json(result))
        print(json.dumps(doc, indent=2))
        return 0
    skipped = []
    for n, c in cfg.controllers.items():
        try:  # the tuning is done and saved: a config controller that fails is only skipped
            results[n] = (c.gains, c.simulate(cfg.loop, scenario))
        except ConfigError as exc:
            skipped.append(f"tuning: warning: controller {n!r} not shown: {exc}")
    g = result.gains
    rate = result.n_evals / max(result.wall_time_s, 1e-9)
    kc_unit = f" {cfg.units.kc}" if cfg.units.kc else ""
    ti = "none" if g.ti is None else f"{report.sig(g.ti)} s"
    td = "none" if g.td is None else f"{report.sig(g.td)} s"
    print(
        f"{result.tuner} on {result.objective} (scenario {result.scenario}, seed {result.seed}): "
        f"Kc = {report.sig(g.kc)}{kc_unit}, τI = {ti}, τD = {td}"
    )
    units = {"ku": cfg.units.kc, "pu": "s"}
    extra = "".join(
        f", {k} = {report.sig(v)}" + (f" {units[k]}" if units.get(k) else "")
        for k, v in result.info.items()
    )
    cost_unit = report.cost_unit(result.objective, cfg.units)
    cost = report.sig(result.cost) + (f" {cost_unit}" if cost_unit else "")
    if result.objectives:  # several objectives: the knee's cost in each
        cost = "(the front's knee) " + ", ".join(
            f"{k} {report.sig(v)}"
            + (
                f" {report.objective_unit(k, cfg.units)}"
                if report.objective_unit(k, cfg.units)
                else ""
            )
            for k, v in result.costs.items()
        )
    pen = ", ".join(f"{k}: {v}" for k, v in result.penalties.items()) or "none"
    print(
        f"cost {cost} after {result.n_evals} evaluation{'s' if result.n_evals != 1 else ''} "
        f"in {result.wall_time_s:.2f} s "
        f"({rate:,.0f}/s){extra}\npenalised candidates: {result.n_penalised} ({pen})"
        + (
            f"\nconstraints: {'; '.join(result.constraints)}: "
            + ("met" if result.feasible else f"NOT met (violation {report.sig(result.violation)})")
            if result.constraints
            else ""
        )
        + "\n"
    )
    if result.objectives:
        print(report.front_table(result, units=cfg.units) + "\n")
    structures = {tuned.name: tuned.controller} | {
        n: c.controller for n, c in cfg.controllers.items() if n in results
    }
    shown = [tuned] + [c for n, c in cfg.controllers.items() if n in results]
    print(
        report.closed_loop_tables(
            scenario,
            results,
            units=cfg.units,
            loop=cfg.loop,
            structures=structures,
            robustness=_robustness(cfg.loop, shown),
        )
    )
    if spread is not None:
        from tuning import spread as spread_report

        print(
            f"{result.objective} on every plant variant ({spread['aggregate']} over "
            f"{len(spread['variants'])}): the robust PID and the nominal optimum (Kc = "
            f"{report.sig(spread['nominal_optimum']['gains']['kc'])})\n"
        )
        print(spread_report.table(spread))
    for line in skipped:
        print(line, file=sys.stderr)
    return 0


def _run_comparison(args: argparse.Namespace, run) -> dict[str, Any] | int:
    """Run a comparison of the session with the CLI's progress line and interrupt handling.

    ``run(**options)`` is `tuning.session.compare` or `compare_suite` with its own arguments
    bound; returns the comparison's document, or the exit code of an interrupted one.
    """
    import time

    from tuning import session

    tty = sys.stderr.isatty()

    def on_progress(done: int, total: int) -> None:
        if tty:
            sys.stderr.write(f"\r{done}/{total} runs")
            sys.stderr.flush()

    try:
        doc = run(
            tuners=args.tuners,
            seeds=args.seeds,
            budget=args.budget,
            n_jobs=args.jobs,
            out=args.out,
            resume=args.resume,
            handle_sigterm=True,
            interrupted_to=Path(f"tuning-interrupted-{time.strftime('%Y%m%d-%H%M%S')}"),
            on_progress=on_progress,
        )
    except session.CompareInterrupted as exc:
        how = (
            "resume with the same command and --resume"
            if args.out
            else "rerun with --out DIR to be able to resume"
        )
        print(
            f"\ntuning: interrupted after {exc.done} of {exc.total} runs; written to "
            f"{exc.path}; {how}",
            file=sys.stderr,
        )
        return exc.code
    if tty:
        sys.stderr.write("\n")
    return doc


def _compare(args: argparse.Namespace) -> int:

    from tuning import _kernel, report, session
    from tuning.config import load

    if args.suite is not None:
        return _compare_suite(args)
    if args.config is None:
        raise ConfigError("compare needs a CONFIG (e.g. configs/paper.toml) or --suite DIR")
    cfg = load(args.config, args.set + constraint_overrides(args.constraint))
    _kernel.prepare(cfg.loop, tuned=cfg.tuning.structure)
    doc = _run_comparison(
        args,
        lambda **kw: session.compare(cfg, scenarios=args.scenario, objectives=args.objective, **kw),
    )
    if isinstance(doc, int):
        return doc
    summary = doc["summary"]
    # a multi-objective group has fronts, not one best controller per tuner
    single = [g for g in summary if not g.get("objectives")]
    if args.out:
        cells = [c for c in doc["cells"] if "trace_costs" not in c]
        files = report.plot_convergence(args.out, cells, units=cfg.units) if cells else []
        for g in single:
            results = _best_controllers(cfg, g, trajectories=True)
            files += report.plot_closed_loop(
                args.out / f"responses-{g['scenario']}-{g['objective']}",
                cfg.scenario(g["scenario"]),
                [list(results)],
                results,
                units=cfg.units,
            )
        for f in [args.out / "compare.json", *files]:
            print(f"wrote {f}", file=sys.stderr)
    if args.json:
        print(json.dumps({k: v for k, v in doc.items() if k != "cells"}, indent=2))
        return 0
    best = {
        (g["scenario"], g["objective"]): _best_controllers(cfg, g, trajectories=False)
        for g in single
    }
    scenarios = {sc: cfg.scenario(sc) for sc in dict.fromkeys(g["scenario"] for g in summary)}
    config_results = {
        name: {n: (c.gains, c.simulate(cfg.loop, sc)) for n, c in cfg.controllers.items()}
        for name, sc in scenarios.items()
    }
    print(
        report.compare_report(summary, best, config_results, scenarios=scenarios, units=cfg.units)
    )
    return 0


def _compare_suite(args: argparse.Namespace) -> int:
    """``tuning compare --suite DIR``: tuners × plants × seeds, summarised as ECDFs."""
    from tuning import _kernel, session, suite

    if args.config is not None:
        raise ConfigError(
            f"--suite {str(args.suite)!r} takes no CONFIG (got {args.config!r}): the suite's "
            "configs are its plants; drop one of the two"
        )
    for flag, value in (("--scenario", args.scenario), ("--objective", args.objective)):
        if value:
            raise ConfigError(
                f"{flag} does not go with --suite: each plant is tuned on its own [tuning] "
                "scenario and objective"
            )
    configs = suite.load_suite(args.suite, args.set + constraint_overrides(args.constraint))
    for cfg in configs.values():
        _kernel.prepare(cfg.loop, tuned=cfg.tuning.structure)
    doc = _run_comparison(args, lambda **kw: session.compare_suite(configs, **kw))
    if isinstance(doc, int):
        return doc
    summary, budget = doc["summary"], doc["budget"]
    if args.out:
        title = "; ".join(doc["constraints"]) or "unconstrained"
        fig = suite.plot_ecdf(args.out / "ecdf.png", [(title, summary)], budget)
        for f in (args.out / "suite.json", fig):
            print(f"wrote {f}", file=sys.stderr)
    if args.json:
        print(json.dumps({k: v for k, v in doc.items() if k != "cells"}, indent=2))
        return 0
    print(suite.table(summary, budget))
    return 0


def _best_controllers(cfg, group, trajectories: bool):
    from tuning.controllers import Gains

    scenario = cfg.scenario(group["scenario"])
    results = {}
    for name, r in group["tuners"].items():
        g = r["best_gains"]
        spec = _tuned_spec(name, Gains(g["kc"], g["ti"], g["td"]), r["structure"])
        results[spec.name] = (spec.gains, spec.simulate(cfg.loop, scenario, trajectories))
    return results


def _list(args: argparse.Namespace) -> int:
    from tuning.listing import listing

    print(listing())
    return 0


def _cap_jobs(args: argparse.Namespace) -> None:
    """``--jobs`` on this machine: at least 1, at most its cores (more only slows it down)."""
    import os

    if args.jobs is None:
        return
    if args.jobs < 1:
        raise ConfigError(f"--jobs must be an integer >= 1 (got {args.jobs})")
    cores = os.cpu_count() or 1
    if args.backend == "loky" and args.jobs > cores:
        print(
            f"tuning: warning: --jobs {args.jobs} is more than this machine's {cores} cores; "
            f"using {cores}",
            file=sys.stderr,
        )
        args.jobs = cores


def _one_line_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """Warnings as one line on stderr (the full form with --debug)."""
    print(f"tuning: warning: {message}", file=sys.stderr)


def _one_blas_thread() -> None:
    """Give OpenBLAS one thread in this command's process (and the workers it forks).

    Every simulation already runs with one BLAS thread (`tuning.simulation._simulate_serial`)
    and the command's other linear algebra is on matrices of tens of rows, which threads do not
    speed up. A second OpenBLAS thread only competes: each limit or fork restarts OpenBLAS's
    threads, which then spin for a while (measured: two spinning threads in each of the two
    processes through the first batch of 1,024 candidates they scored, which took 0.51 s
    against 0.32 s with one thread). Only before NumPy is loaded (the variable is read then),
    and not over a value the environment already sets.
    """
    if "numpy" not in sys.modules:
        os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``tuning`` console script; returns the exit code."""
    _one_blas_thread()
    argv = sys.argv[1:] if argv is None else argv
    parser = _parser()
    args = parser.parse_args(argv)
    debug = getattr(args, "debug", False) or "--debug" in argv
    if not debug:
        import warnings

        warnings.showwarning = _one_line_warning
    if args.command is None:
        parser.print_help()
        return EXIT_BAD_INPUT
    try:
        commands = {"simulate": _simulate, "tune": _tune, "compare": _compare, "list": _list}
        if args.command in ("tune", "compare"):
            from tuning.backend import use_backend

            with use_backend(args.backend, args.scheduler) as threads:
                if threads and not args.jobs:
                    args.jobs = threads
                _cap_jobs(args)
                return commands[args.command](args)
        return commands[args.command](args)
    except ConfigError as exc:
        if debug:
            raise
        print(f"tuning: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("tuning: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the reader went away (`tuning simulate ... | head`): not an error
        try:  # stdout is gone: point it at /dev/null so that the exit does not flush into it
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        except (OSError, ValueError):
            pass
        return 141  # 128 + SIGPIPE, what a shell reports for a program killed by the pipe
    except Exception as exc:  # a bug, not bad input: still one line, and how to see more
        if debug:
            raise
        first = str(exc).splitlines()[0] if str(exc) else ""
        print(
            f"tuning: internal error: {type(exc).__name__}: {first} (rerun with --debug for "
            "the traceback, and please report it)",
            file=sys.stderr,
        )
        return 1


if __name__ == "__main__":
    sys.exit(main())
