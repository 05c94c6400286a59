"""The ``tuning`` command line."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from tuning.errors import ConfigError

EXIT_BAD_INPUT = 2
DEFAULT_TUNERS = ("ziegler-nichols", "tyreus-luyben", "random", "ga", "de", "bayes")


class _Parser(argparse.ArgumentParser):
    """An argparse parser whose usage errors are one line and exit code 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        """Report a bad flag in one line."""
        self.exit(
            EXIT_BAD_INPUT,
            f"tuning: error: {message} (see {self.prog} --help)\n",
        )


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
    t.add_argument("config", nargs="?", help="TOML config, e.g. configs/paper.toml")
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
    t.add_argument(
        "--out",
        type=Path,
        metavar="DIR",
        help="checkpoint every batch and write result.json into DIR",
    )
    t.add_argument(
        "--resume", type=Path, metavar="DIR", help="continue the run checkpointed in DIR"
    )
    _backend_flags(t)
    t.add_argument("--json", action="store_true", help="print one JSON document")
    t.add_argument("--debug", action="store_true", help="show tracebacks")

    c = sub.add_parser("compare", help="compare tuners over seeds, scenarios and objectives")
    c.add_argument("config", help="TOML config, e.g. configs/paper.toml")
    c.add_argument(
        "--tuners", nargs="+", metavar="NAME", help=f"default: {' '.join(DEFAULT_TUNERS)}"
    )
    c.add_argument("--seeds", type=int, default=5, help="seeds per tuner (default 5)")
    c.add_argument("--budget", type=int, help="evaluations per run (default: the config's)")
    c.add_argument("--scenario", nargs="+", metavar="NAME", help="closed-loop scenarios")
    c.add_argument("--objective", nargs="+", metavar="NAME", help="objectives")
    c.add_argument("--jobs", type=int, help="cells run at once (default: all cores)")
    c.add_argument(
        "--set", action="append", default=[], metavar="KEY=VALUE", help="override a config value"
    )
    c.add_argument(
        "--out",
        type=Path,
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


def _tuned_spec(tuner: str, gains, structure: dict, description: str = ""):
    """A controller spec ``tuned(TUNER)`` for tuned gains and their PID structure."""
    from tuning.config import ControllerSpec
    from tuning.controllers import PID

    pid = PID(structure.get("derivative", "error"), structure.get("filter_n"))
    return ControllerSpec(f"tuned({tuner})", pid, gains, description)


def _result_spec(path: str):
    from tuning.result import load_gains

    tuner, gains, structure = load_gains(path)
    return _tuned_spec(tuner, gains, structure, f"from {path}")


class SignalError(Exception):
    """Raised in the main thread by SIGTERM, so that a run can save what it has."""

    def __init__(self, code: int) -> None:
        super().__init__(f"terminated by signal, exit code {code}")
        self.code = code


def _on_sigterm(signum, frame) -> None:
    raise SignalError(128 + signum)


def _tune(args: argparse.Namespace) -> int:
    import signal
    import time

    from tuning import report
    from tuning.checkpoint import Checkpoint, replay_batches
    from tuning.config import build, load
    from tuning.problem import WorkerError
    from tuning.progress import ProgressBar
    from tuning.run import problem_from_config, run_tuner
    from tuning.tuners import make_tuner

    if args.resume:
        if args.config or args.tuner or args.objective or args.scenario or args.budget or args.set:
            raise ConfigError(
                "--resume DIR takes the run from DIR/run.json; give no config or tuning flags"
            )
        ckpt, batches = Checkpoint.open(args.resume)
        meta = ckpt.meta
        cfg = build(meta["config"], meta.get("source", str(args.resume)))
        out = args.resume
    else:
        if not args.config:
            raise ConfigError(
                "tuning tune needs a CONFIG (e.g. configs/paper.toml) or --resume DIR"
            )
        cfg = load(args.config, args.set)
        spec = cfg.tuning
        name = args.tuner or spec.tuner
        meta = {
            "config": cfg.data,
            "source": cfg.source,
            "tuner": name,
            "options": spec.options.get(name, {}),
            "objective": args.objective if args.objective is not None else spec.objective,
            "scenario": args.scenario or spec.scenario,
            "budget": args.budget if args.budget is not None else spec.budget,
            "seed": spec.seed if args.seed is None else args.seed,
        }
        out = args.out
        batches = []
        if name == "bayes" and out is not None and "storage" not in meta["options"]:
            # the study lives in DIR: Optuna's tools can read it, and --resume continues it
            meta["options"] = dict(
                meta["options"], storage=f"sqlite:///{(out / 'study.db').resolve()}"
            )
            (out / "study.db").unlink(missing_ok=True)
    name = meta["tuner"]
    tuner = make_tuner(name, meta["options"])
    problem = problem_from_config(
        cfg,
        scenario=meta["scenario"],
        objective=meta["objective"],
        budget=meta["budget"],
        jobs=args.jobs,
    )
    if getattr(tuner, "resumes_from_storage", False):
        problem.preload(replay_batches(batches))
    else:
        problem.replay.extend(replay_batches(batches))
    if out is not None:
        ckpt = ckpt if args.resume else Checkpoint.start(out, meta)
        problem.listeners.append(ckpt.append)
    bar = ProgressBar(problem.budget)
    problem.listeners.append(bar)
    seed = meta["seed"]
    previous = signal.signal(signal.SIGTERM, _on_sigterm)
    t0 = time.perf_counter()
    try:
        result = run_tuner(tuner, problem, seed, config_digest=cfg.digest, name=name)
    except (KeyboardInterrupt, SignalError) as exc:
        bar.close()
        code = exc.code if isinstance(exc, SignalError) else 130
        return _save_interrupted(
            problem, name, seed, cfg.digest, time.perf_counter() - t0, out, code
        )
    except WorkerError as exc:
        bar.close()
        where = f"; its checkpoint is intact: tuning tune --resume {out}" if out else ""
        print(f"tuning: error: {exc}{where}", file=sys.stderr)
        return 1
    finally:
        signal.signal(signal.SIGTERM, previous)
    bar.close()
    scenario = problem.scenario
    tuned = _tuned_spec(result.tuner, result.gains, result.structure)
    results = {tuned.name: (tuned.gains, tuned.simulate(cfg.loop, scenario))}
    if out is not None:
        path = result.write(out)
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
            "penalties": result.penalties,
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
    pen = ", ".join(f"{k}: {v}" for k, v in result.penalties.items()) or "none"
    print(
        f"cost {result.cost:.6g} after {result.n_evals} evaluations in {result.wall_time_s:.2f} s "
        f"({rate:,.0f}/s){extra}\npenalised candidates: {result.n_penalised} ({pen})\n"
    )
    print(report.closed_loop_tables(scenario, results))
    return 0


def _save_interrupted(problem, name, seed, digest, wall, out, code) -> int:
    """Write the best result so far and the history; say how to resume; return ``code``."""
    import time

    from tuning.run import result_from

    if problem.best_K is None:
        print("tuning: interrupted before any evaluation; nothing to save", file=sys.stderr)
        return code
    gains, cost = problem.best()
    result = result_from(problem, name, gains, cost, wall, seed, digest, interrupted=True)
    target = out or Path(f"tuning-interrupted-{time.strftime('%Y%m%d-%H%M%S')}")
    path = result.write(target)
    how = (
        f"resume with: tuning tune --resume {out}"
        if out
        else "rerun with --out DIR to be able to resume"
    )
    print(
        f"tuning: interrupted after {problem.n_evals} of {problem.budget} evaluations; "
        f"best so far {cost:.6g} written to {path}; {how}",
        file=sys.stderr,
    )
    return code


def _compare(args: argparse.Namespace) -> int:
    import os
    import signal
    import time

    from tuning import compare, report
    from tuning.config import load
    from tuning.run import default_jobs

    cfg = load(args.config, args.set)
    spec = cfg.tuning
    tuners = args.tuners or list(DEFAULT_TUNERS)
    scenarios = args.scenario or [spec.scenario]
    objectives = args.objective or [spec.objective]
    if any(not isinstance(o, str) for o in objectives):
        raise ConfigError("compare takes objectives by name; give --objective NAME ...")
    budget = args.budget if args.budget is not None else spec.budget
    if budget < 1:
        raise ConfigError(f"budget must be an integer >= 1 (got {budget})")
    jobs = args.jobs or spec.jobs or default_jobs()
    if jobs < 1:
        raise ConfigError(f"jobs must be an integer >= 1 (got {jobs})")
    cells = compare.plan(tuners, args.seeds, scenarios, objectives)
    tty = sys.stderr.isatty()
    log = args.out / "cells.jsonl" if args.out else None
    done_records: dict[tuple, dict] = {}
    if args.resume:
        if log is None or not log.exists():
            raise ConfigError(
                "--resume needs the --out DIR of an earlier compare (DIR/cells.jsonl)"
            )
        for line in log.read_text(encoding="utf-8").splitlines():
            try:
                rec = json.loads(line)
            except ValueError:
                continue  # torn by a crash: that cell runs again
            if rec.get("budget") == budget and rec.get("config_digest") == cfg.digest:
                done_records[compare.key(rec)] = rec
    elif log is not None:
        log.parent.mkdir(parents=True, exist_ok=True)
        log.write_text("")
    todo = [c for c in cells if compare.key(c) not in done_records]
    finished: list[dict] = []

    def on_done(done: int, total: int, rec: dict) -> None:
        finished.append(rec)
        if log is not None:
            with open(log, "a", encoding="utf-8") as f:
                f.write(json.dumps(dict(rec, budget=budget, config_digest=cfg.digest)) + "\n")
                f.flush()
                os.fsync(f.fileno())
        if tty:
            sys.stderr.write(f"\r{done + len(done_records)}/{len(cells)} runs")
            sys.stderr.flush()

    previous = signal.signal(signal.SIGTERM, _on_sigterm)
    try:
        compare.run(cfg.data, todo, budget, jobs, on_done)
    except (KeyboardInterrupt, SignalError) as exc:
        code = exc.code if isinstance(exc, SignalError) else 130
        target = args.out or Path(f"tuning-interrupted-{time.strftime('%Y%m%d-%H%M%S')}")
        partial = list(done_records.values()) + finished
        target.mkdir(parents=True, exist_ok=True)
        doc = {
            "budget": budget,
            "seeds": args.seeds,
            "interrupted": True,
            "summary": compare.summarise(partial) if partial else [],
            "cells": partial,
        }
        (target / "compare.json").write_text(json.dumps(doc, indent=1))
        how = (
            "resume with the same command and --resume"
            if args.out
            else "rerun with --out DIR to be able to resume"
        )
        print(
            f"\ntuning: interrupted after {len(partial)} of {len(cells)} runs; written to "
            f"{target / 'compare.json'}; {how}",
            file=sys.stderr,
        )
        return code
    finally:
        signal.signal(signal.SIGTERM, previous)
    if tty:
        sys.stderr.write("\n")
    by_key = {**done_records, **{compare.key(r): r for r in finished}}
    records = [by_key[compare.key(c)] for c in cells]
    summary = compare.summarise(records)
    doc = {"budget": budget, "seeds": args.seeds, "config_digest": cfg.digest, "summary": summary}
    if args.out:
        args.out.mkdir(parents=True, exist_ok=True)
        full = dict(doc, cells=records)
        (args.out / "compare.json").write_text(json.dumps(full, indent=1))
        files = report.plot_convergence(args.out, records)
        for g in summary:
            results = _best_controllers(cfg, g, trajectories=True)
            names = list(results)
            files += report.plot_closed_loop(
                args.out / f"responses-{g['scenario']}-{g['objective']}",
                cfg.scenario(g["scenario"]),
                [names],
                results,
            )
        for f in [args.out / "compare.json", *files]:
            print(f"wrote {f}", file=sys.stderr)
    if args.json:
        print(json.dumps(doc, indent=2))
        return 0
    print(report.compare_tables(summary))
    for g in summary:
        results = _best_controllers(cfg, g, trajectories=False)
        for n, c in cfg.controllers.items():
            results[n] = (c.gains, c.simulate(cfg.loop, cfg.scenario(g["scenario"])))
        print(f"best controller of each tuner ({g['objective']}) beside the config's controllers:")
        print(report.closed_loop_tables(cfg.scenario(g["scenario"]), results))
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


def _one_line_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """Warnings as one line on stderr (the full form with --debug)."""
    print(f"tuning: warning: {message}", file=sys.stderr)


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``tuning`` console script; returns the exit code."""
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


if __name__ == "__main__":
    sys.exit(main())
