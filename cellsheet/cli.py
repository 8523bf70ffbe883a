"""Command line: ``cellsheet COMMAND``; ``cellsheet --help`` lists every command with an example.

Every error a user can cause ends in one line on stderr and a non-zero exit; set
CELLSHEET_DEBUG=1 to see a traceback instead.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

from .errors import CellsheetError


DESCRIPTION = ("Stochastic particle-Voronoi simulations of a growing, migrating confluent\n"
               "cell sheet. Units: µm and hours.")

# One example per command, shown by ``cellsheet --help`` and ``cellsheet COMMAND --help``. A
# command added without one is still listed (its help line); give it one here.
EXAMPLES = {
    "run": "cellsheet run examples/hexanematic.toml -o out/run.h5 --steps 2000",
    "plugins": "cellsheet plugins",
    "check": "cellsheet check examples/hexanematic.toml --set run.dt=0.005",
    "ensemble": "cellsheet ensemble examples/hexanematic.toml --runs 10 "
                "--sweep rules.area_gate.R_d=4.8,5.2,5.6 -o out/ensembles/R_d",
    "figures": "cellsheet figures out/ensembles/R_d -o out/figures",
    "accuracy": "cellsheet accuracy examples/hexanematic.toml -o out/accuracy",
    "calibrate": "cellsheet calibrate examples/hexanematic.toml --targets "
                 "examples/targets/demo.toml --param rules.pair_potential.U0=100:400 "
                 "--trials 40 --runs 4 --horizon 20 -o out/cal",
    "score": "cellsheet score examples/hexanematic.toml --targets "
             "examples/targets/calibration.toml --runs 3 --horizon 50",
    "scenes": "cellsheet scenes show ablations/kappa0 > my_scene.toml",
    "export": "cellsheet export out/run.h5 --to vtk -o out/vtk     # ParaView opens run.pvd",
    "movie": "cellsheet movie out/run.h5 --color hexatic -o out/run.mp4",
    "view": "cellsheet view out/run.h5",
    "recover": "cellsheet recover out/killed.h5 -o out/clean.h5",
}


def _parser() -> argparse.ArgumentParser:
    from . import __version__

    p = argparse.ArgumentParser(prog="cellsheet", description=DESCRIPTION,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--version", action="version", version=f"cellsheet {__version__}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    run = sub.add_parser("run", help="run a scene")
    run.add_argument("scene", nargs="?", help="scene TOML file (not with --resume)")
    run.add_argument("--resume", metavar="OUT.h5",
                     help="continue the run stored in OUT.h5 from its last checkpoint")
    run.add_argument("-o", "--output", help="HDF5 output file (default: the scene's output.path)")
    run.add_argument("--seed", type=int, help="override run.seed")
    run.add_argument("--steps", type=int, help="override run.steps")
    run.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                     help="override any scene value, e.g. --set rules.propulsion.kappa=0")
    run.add_argument("--overwrite", action="store_true", help="replace an existing output file")
    run.add_argument("--no-figure", action="store_true", help="skip the final PNG")
    run.add_argument("--profile", action="store_true", help="print time per phase and per rule")
    run.add_argument("-q", "--quiet", action="store_true",
                     help="no progress bar, summary or stability warning")

    sub.add_parser("plugins", help="list the installed rules, their parameters and hooks")

    chk = sub.add_parser("check", help="a scene's regime: equilibrium area, fastest lattice "
                                       "mode, wall, and each integrator's stability limit")
    chk.add_argument("scene", help="scene TOML file")
    chk.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                     help="override any scene value, e.g. --set run.dt=0.005")

    ens = sub.add_parser("ensemble", help="run every (condition x seed) of a scene on Dask")
    ens.add_argument("scene", help="scene TOML file")
    ens.add_argument("--runs", type=int, default=10, help="runs (seeds) per condition (10)")
    ens.add_argument("--sweep", action="append", default=[], metavar="KEY=V1,V2,...",
                     help="one condition per value (several --sweep: every combination), "
                          "e.g. --sweep rules.area_gate.R_d=4.8,5.2,5.6")
    ens.add_argument("-o", "--output", metavar="DIR", help="ensemble directory")
    ens.add_argument("--scheduler", metavar="ADDRESS",
                     help="use the Dask scheduler at ADDRESS instead of a local cluster")
    ens.add_argument("--workers", type=int, help="worker processes of the local cluster "
                                                 "(default: one per core)")
    ens.add_argument("--steps", type=int, help="override run.steps")
    ens.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                     help="override a scene value for every condition")
    ens.add_argument("--overwrite", action="store_true", help="redo every run")
    ens.add_argument("--dry-run", action="store_true",
                     help="list the runs and what would be done, run nothing")
    ens.add_argument("-q", "--quiet", action="store_true", help="no progress bar or summary")

    fig = sub.add_parser("figures", help="draw the paper's figures from runs or ensembles")
    fig.add_argument("inputs", nargs="+", metavar="RUN.h5|DIR",
                     help="output files or ensemble directories (each is one figure family)")
    fig.add_argument("-o", "--output", metavar="FIGDIR", help="directory for the PNGs and GIFs")
    fig.add_argument("--times", metavar="T1,T2,...",
                     help="profile times in hr (default 20,40,60,80,100)")
    fig.add_argument("--map-times", metavar="T1,T2,...",
                     help="times of the tessellation, field and defect maps (default 20,60,100)")
    fig.add_argument("--movie-frames", type=int, default=60,
                     help="at most this many frames in each movie (0: no movie)")
    fig.add_argument("--compare", nargs=2, metavar=("FIGDIR2", "LABELS"),
                     help="also write results_table_compare.md: this table beside FIGDIR2's, "
                          "LABELS = 'this,other' (e.g. 'dt = 0.01 hr,dt = 0.005 hr')")
    fig.add_argument("--table-only", action="store_true",
                     help="write only the results table (results_table.md and .csv), no figure")
    fig.add_argument("-q", "--quiet", action="store_true", help="do not list the files written")

    acc = sub.add_parser("accuracy", help="error and cost (time) of every numerical knob "
                                          "(dt, integrator, boundary settings)")
    acc.add_argument("scene", help="scene TOML file")
    acc.add_argument("-o", "--output", metavar="DIR",
                     help="directory for accuracy.csv, accuracy.png and summary.json")
    acc.add_argument("--horizon", type=float, default=None, metavar="HR",
                     help="simulated time of every run, hr (default 1)")
    acc.add_argument("--runs", type=int, default=None,
                     help="seeds per setting for the weak errors (default 8)")
    acc.add_argument("--knobs", nargs="+", metavar="NAME[=V1,V2,...]",
                     help="knobs to measure (default: all, with their default values): dt, "
                          "integrator, boundary.ghost_spacing, boundary.alpha_radius, "
                          "boundary.r_offset, boundary.triangulator, boundary.tessellation")
    acc.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                     help="override a scene value for every run")
    acc.add_argument("-q", "--quiet", action="store_true", help="no progress or summary")

    cal = sub.add_parser("calibrate", help="find scene values whose ensembles match target "
                                           "observables (optuna TPE, trials on Dask)")
    cal.add_argument("scene", help="scene TOML file")
    cal.add_argument("--targets", required=True, metavar="TARGETS.toml",
                     help="the targets: observable, value and tolerance each")
    cal.add_argument("--param", action="append", required=True, metavar="KEY=LO:HI[:log]",
                     help="a scene value to calibrate and its range, e.g. "
                          "rules.pair_potential.U0=100:400 (repeat for more)")
    cal.add_argument("--trials", type=int, required=True, help="trials in the study, in all")
    cal.add_argument("--runs", type=int, required=True, help="seeds per trial and condition")
    cal.add_argument("--horizon", type=float, metavar="HR",
                     help="simulated time of every run, hr (default: the scene's run.steps)")
    cal.add_argument("-o", "--output", metavar="DIR", help="calibration directory")
    cal.add_argument("--scheduler", metavar="ADDRESS",
                     help="use the Dask scheduler at ADDRESS instead of a local cluster")
    cal.add_argument("--workers", type=int, help="worker processes of the local cluster "
                                                 "(default: one per core)")
    cal.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                     help="override a scene value for every run")
    cal.add_argument("--seed", type=int, default=0, help="seed of the sampler (0)")
    cal.add_argument("--in-flight", type=int, default=4, metavar="P",
                     help="trials running at once (4); part of the study, unlike --workers")
    cal.add_argument("--startup", type=int, default=10,
                     help="random trials before TPE takes over (10)")
    cal.add_argument("--keep-runs", action="store_true",
                     help="keep every run's HDF5 file (default: only its metrics)")
    cal.add_argument("-q", "--quiet", action="store_true", help="no progress bar or summary")

    sco = sub.add_parser("score", help="the loss of a scene as it is on a targets file (the "
                                       "runs and seeds of a calibration trial)")
    sco.add_argument("scene", help="scene TOML file")
    sco.add_argument("--targets", required=True, metavar="TARGETS.toml",
                     help="the targets: observable, value and tolerance each")
    sco.add_argument("--runs", type=int, required=True, help="seeds per condition")
    sco.add_argument("--horizon", type=float, metavar="HR",
                     help="simulated time of every run, hr (default: the scene's run.steps)")
    sco.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                     help="override a scene value for every run")
    sco.add_argument("--workers", type=int, help="worker processes (default: one per core)")

    _scenes_parser(sub)
    _add_output_commands(sub)
    _examples_epilog(p, sub)
    return p


def _scenes_parser(sub) -> None:
    """``cellsheet scenes`` (list the packaged scenes) and ``cellsheet scenes show NAME``."""
    scn = sub.add_parser("scenes", help="list the scenes packaged with cellsheet "
                                        "(extends = \"cellsheet:NAME\"), or print one")
    scn_sub = scn.add_subparsers(dest="scenes_command", metavar="show")
    show = scn_sub.add_parser("show", help="print a packaged scene, to copy and edit")
    show.add_argument("name", help="its name, e.g. hexanematic or ablations/kappa0")


def _examples_epilog(p: argparse.ArgumentParser, sub) -> None:
    """The main help's epilog: one example for every command of ``sub``, in the order the
    commands were added (a command added later appears by itself; without an entry in
    EXAMPLES it shows as ``cellsheet NAME --help``); each command's own help gets its
    example too."""
    lines = ["examples, one per command:"]
    for action in sub._choices_actions:  # one per command
        name = action.dest
        example = EXAMPLES.get(name)
        lines.append(_shell_lines(example or f"cellsheet {name} --help", "  "))
        if example:
            parser = sub.choices[name]
            parser.formatter_class = argparse.RawDescriptionHelpFormatter
            parser.epilog = "example:\n" + _shell_lines(example, "  ")
    lines += ["", "cellsheet COMMAND --help shows a command's options. An error is one line on",
              "stderr and a non-zero exit code; CELLSHEET_DEBUG=1 shows a traceback instead."]
    p.epilog = "\n".join(lines)


def _shell_lines(command: str, indent: str, width: int = 88) -> str:
    """A command line wrapped at spaces with shell continuations (``\\``)."""
    import textwrap

    parts = textwrap.wrap(command, width - len(indent) - 6, break_long_words=False,
                          break_on_hyphens=False)
    return " \\\n".join(indent + ("    " if i else "") + s for i, s in enumerate(parts))


def main(argv=None) -> int:
    code = _main(argv)
    try:  # what is still buffered: a full device shows here, not as Python's complaint at exit
        sys.stdout.flush()
    except OSError as exc:
        return _stdout_failed(exc)
    return code


def _stdout_failed(exc: OSError) -> int:
    """One line for standard output that cannot be written (``> /dev/full``)."""
    from .errors import OutputError

    print(f"cellsheet: error: cannot write to standard output: {exc.strerror or exc}",
          file=sys.stderr)
    sys.stdout = open(os.devnull, "w")  # nothing left to flush at exit
    return OutputError.exit_code


def _stdout_broken(exc: OSError) -> bool:
    """Whether ``exc`` came from writing standard output: raised by a line of this module
    (which writes nothing else), or stdout still fails to flush."""
    tb = exc.__traceback__
    while tb is not None and tb.tb_next is not None:
        tb = tb.tb_next
    if tb is not None and tb.tb_frame.f_code.co_filename == __file__:
        return True
    try:
        sys.stdout.flush()
    except OSError:
        return True
    return False


def _main(argv=None) -> int:
    args = _parser().parse_args(argv)
    try:
        if args.command == "run":
            return _run(args)
        if args.command == "plugins":
            return _plugins()
        if args.command == "scenes":
            return _scenes(args)
        if args.command == "check":
            return _check(args)
        if args.command == "ensemble":
            return _ensemble(args)
        if args.command == "figures":
            return _figures(args)
        if args.command == "accuracy":
            return _accuracy(args)
        if args.command == "calibrate":
            from .calibration import run_cli

            return run_cli(args)
        if args.command == "score":
            from .calibration import score_cli

            return score_cli(args)
        if args.command in OUTPUT_COMMANDS:
            return OUTPUT_COMMANDS[args.command](args)
    except CellsheetError as exc:
        print(f"cellsheet: error: {exc}", file=sys.stderr)
        if getattr(exc, "abandon_process", False):
            # a write to an HDF5 file failed: end now, without the library retrying it at exit
            sys.stdout.flush()
            sys.stderr.flush()
            os._exit(exc.exit_code)
        return exc.exit_code
    except BrokenPipeError:  # output piped into `head` and the like: not an error
        sys.stdout = open(os.devnull, "w")
        return 0
    except KeyboardInterrupt:
        print("cellsheet: interrupted; frames written so far are kept", file=sys.stderr)
        return 130
    except Exception as exc:  # a bug: still one line unless debugging
        if isinstance(exc, OSError) and _stdout_broken(exc):
            return _stdout_failed(exc)
        if os.environ.get("CELLSHEET_DEBUG"):
            raise
        print(f"cellsheet: internal error: {type(exc).__name__}: {exc} "
              "(set CELLSHEET_DEBUG=1 for a traceback)", file=sys.stderr)
        return 70
    return 0


def _run(args) -> int:
    import signal

    from .errors import SceneError
    from .runner import prepare_run, resume_run
    from .scene import load_scene

    if args.resume is not None:
        if args.scene or args.set or args.seed is not None or args.output is not None:
            raise SceneError("--resume takes the scene, seed and output from the file; "
                             "give only --resume OUT.h5 [--steps N]")
        run = resume_run(args.resume, steps=args.steps)
    else:
        if not args.scene:
            raise SceneError("give a scene file (or --resume OUT.h5)")
        if args.output is not None and not args.output.strip():
            raise SceneError("-o/--output is empty: give the HDF5 file to write")
        overrides = list(args.set)
        if args.steps is not None:
            if args.steps < 0:
                raise SceneError("--steps must be >= 0")
            overrides.append(f"run.steps={args.steps}")
        if args.seed is not None:
            if not 0 <= args.seed < 2**63:
                raise SceneError(f"--seed must be in [0, 2^63), got {args.seed}")
            overrides.append(f"run.seed={args.seed}")
        scene = load_scene(args.scene, overrides)
        from .stability import run_check

        warning = run_check(scene, quiet=args.quiet)  # "error" stops before any output
        run = prepare_run(scene, output=args.output or scene.output.path or False,
                          overwrite=args.overwrite)
        if warning:  # after the output checks, whose errors come alone
            print(f"cellsheet: warning: {warning}", file=sys.stderr)
    sim = run.sim
    sim.profiling = args.profile
    start = getattr(sim, "initial_run", None)  # initial.kind = "run": say what was restored
    if start is not None and not args.quiet and args.resume is None:
        print(f"cellsheet: starting from {start.note}", file=sys.stderr)

    def request_stop(signum, frame):
        sim.stop_requested = signal.Signals(signum).name

    previous = {sig: signal.signal(sig, request_stop) for sig in (signal.SIGINT, signal.SIGTERM)}
    progress = not args.quiet and sys.stderr.isatty()
    try:
        summary = run.execute(progress=progress, figure=None if not args.no_figure else False)
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    if not args.quiet:
        wall, steps = summary.seconds, summary.steps
        print(f"{steps} steps to t = {summary.time:.2f} hr, {summary.cells} cells, "
              f"{wall:.1f} s ({wall / max(steps, 1) * 1e3:.2f} ms/step)")
        if summary.output is not None:
            print(f"frames: {summary.output}")
        if summary.figure is not None:
            print(f"figure: {summary.figure}")
    if args.profile:
        print(sim.profile_report(summary.steps or None))
    return 0


def _ensemble(args) -> int:
    from .ensemble import plan_ensemble, run_ensemble
    from .errors import EnsembleError, SceneError

    if not args.output:
        raise SceneError("give the ensemble directory with -o DIR")
    if args.workers is not None and args.workers < 1:
        raise SceneError("--workers must be >= 1")
    if args.workers is not None and args.scheduler:
        raise SceneError("--workers sizes a local cluster; the cluster at --scheduler has its "
                         "own workers")
    plan = plan_ensemble(args.scene, args.output, runs=args.runs, sweeps=args.sweep,
                         overrides=args.set, steps=args.steps)
    if args.dry_run:
        from .ensemble import INDEX, inspect_run, read_index

        listed = set()
        if (plan.out / INDEX).exists():
            try:
                listed = {r["file"] for r in read_index(plan.out).get("runs", [])}
            except (CellsheetError, AttributeError, KeyError, TypeError):
                listed = set()
        for c in plan.conditions:
            print(f"condition {c.index}: {c.label}" + (f"  ({' '.join(c.set)})" if c.set else ""))
        for t in plan.tasks:
            state = "redo" if args.overwrite else inspect_run(plan, t, ours=t.file in listed)
            print(f"  {t.file}  condition {t.condition}  run {t.run}  seed {t.seed}  {state}")
        return 0
    import signal

    def stop(signum, frame):
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, stop)  # SIGTERM stops the cluster like Ctrl-C
    start = time.perf_counter()
    try:
        result = run_ensemble(plan, scheduler=args.scheduler, workers=args.workers,
                              overwrite=args.overwrite,
                              progress=not args.quiet and sys.stderr.isatty())
    except KeyboardInterrupt:
        print(f"cellsheet: interrupted; finished runs are kept, run the same command again to "
              f"continue ({plan.out})", file=sys.stderr)
        return 130
    finally:
        signal.signal(signal.SIGTERM, previous)
    failed = result.failed
    if failed:
        file, error = failed[0]
        raise EnsembleError(f"{len(failed)} of {len(plan.tasks)} runs failed (see "
                            f"{plan.out / 'index.json'}); first: {file}: {error}")
    if not args.quiet:
        nc, nr = len(plan.conditions), plan.n_runs
        print(f"{len(plan.tasks)} runs ({nc} condition{'s' * (nc != 1)} x {nr} "
              f"seed{'s' * (nr != 1)}) in {plan.out}: {len(result.ran)} ran now, "
              f"{len(result.skipped)} already finished ({time.perf_counter() - start:.1f} s)")
    return 0


def _times(text, default):
    from .errors import SceneError

    if text is None:
        return default
    try:
        return tuple(float(t) for t in text.split(",") if t.strip())
    except ValueError:
        raise SceneError(f"expected comma-separated times in hr, got {text!r}") from None


def _figures(args) -> int:
    from .errors import SceneError
    from .figures import MAP_TIMES, PROFILE_TIMES, make_figures

    if not args.output:
        raise SceneError("give the figure directory with -o FIGDIR")
    if args.movie_frames < 0:
        raise SceneError("--movie-frames must be >= 0")
    written = make_figures(args.inputs, args.output,
                           times=_times(args.times, PROFILE_TIMES),
                           map_times=_times(args.map_times, MAP_TIMES),
                           movie_frames=args.movie_frames, table_only=args.table_only)
    if args.compare:
        from .analysis.comparison import write_side_by_side

        other = Path(args.compare[0]) / "results_table.csv"
        if not other.is_file():
            raise SceneError(f"--compare: {other} does not exist (run cellsheet figures there "
                             "first)")
        labels = [s.strip() for s in args.compare[1].split(",")]
        if len(labels) != 2:
            raise SceneError("--compare LABELS: two labels separated by a comma")
        written.append(write_side_by_side(Path(args.output) / "results_table.csv", other,
                                          Path(args.output) / "results_table_compare.md",
                                          labels))
    if not args.quiet:
        for path in written:
            print(path)
    return 0


def _accuracy(args) -> int:
    from .accuracy import (DEFAULT_HORIZON, DEFAULT_RUNS, integrator_orders, parse_knobs,
                           plan_study, run_study, write_outputs)
    from .errors import SceneError

    if not args.output:
        raise SceneError("give the output directory with -o DIR")
    plan = plan_study(args.scene, overrides=args.set,
                      horizon=DEFAULT_HORIZON if args.horizon is None else args.horizon,
                      runs=DEFAULT_RUNS if args.runs is None else args.runs,
                      knobs=parse_knobs(args.knobs) if args.knobs else None)
    study = run_study(plan, quiet=args.quiet)
    integrators = list(integrator_orders())
    written = write_outputs(study, args.output)
    if not args.quiet:
        for name in integrators:
            o = study.orders.get(name)
            if o:
                print(f"{name}: fitted order {o['fitted']:.2f} (theory {o['theoretical']:g})")
        for name in integrators:
            rec = study.recommendation.get(f"dt, {name}")
            if rec:
                print(f"{name}: largest dt inside the ensemble spread {rec['dt']:g} hr, "
                      f"{rec['time_vs_scene_dt']:.2f} x the time per run of the scene's dt")
            elif any(r["knob"] == "dt" and r["integrator"] == name for r in study.table):
                print(f"{name}: no dt measured keeps every weak error inside the ensemble "
                      f"spread")
        tol = study.recommendation.get("tolerance")
        if tol and tol.get("tolerance") is not None:
            vs = (f", {tol['cpu_vs_cheapest_fixed']:.2f} x the CPU per run of the cheapest fixed "
                  f"step inside it ({tol['cheapest_fixed']})" if "cheapest_fixed" in tol else "")
            print(f"run.tolerance: loosest inside the ensemble spread {tol['tolerance']:g} µm "
                  f"({tol['integrator']}, {tol['attempts_run']:.0f} steps tried per run){vs}")
        elif tol:
            print(f"run.tolerance: {tol['note']}")
        print(f"{len(study.table)} rows in {study.seconds:.0f} s: "
              + ", ".join(str(p) for p in written))
    return 0


def _check(args) -> int:
    from .scene import load_scene
    from .stability import check_scene

    print(check_scene(load_scene(args.scene, args.set)))
    return 0


def _scenes(args) -> int:
    """``cellsheet scenes``: each packaged scene's name and first comment line;
    ``cellsheet scenes show NAME``: the file itself."""
    from .scene.packaged import PREFIX, packaged_names, packaged_path, summary

    if args.scenes_command == "show":
        sys.stdout.write(packaged_path(args.name).read_text(encoding="utf-8"))
        return 0
    names = packaged_names()
    width = max(len(PREFIX + n) for n in names)
    print(f"scenes packaged with cellsheet (extends = \"{PREFIX}NAME\"; cellsheet scenes show "
          "NAME prints one):")
    for name in names:
        print(f"  {PREFIX + name:<{width}}  {summary(name)}")
    return 0


def _paragraphs(doc: str | None, indent: str, width: int = 92) -> list[str]:
    """A docstring as whole paragraphs, each wrapped at ``width`` (RST double backticks
    dropped)."""
    import inspect
    import textwrap

    text = inspect.cleandoc(doc or "").replace("``", "")
    out = []
    for para in text.split("\n\n"):
        para = " ".join(para.split())
        if para:
            out += textwrap.wrap(para, width, initial_indent=indent, subsequent_indent=indent,
                                 break_long_words=False, break_on_hyphens=False)
    return out


def _plugins() -> int:
    from .hooks import hookspecs
    from .hooks.manager import ENTRY_POINT_GROUP, available_rules
    from .scene import describe_params

    print("hooks (in the order of a step):")
    for hook in [h for h in vars(hookspecs) if h.startswith("cellsheet_")]:
        fn = getattr(hookspecs, hook)
        kind = " [firstresult]" if fn.cellsheet_spec.get("firstresult") else ""
        print(f"  {hook}{kind}")
        for line in _paragraphs(fn.__doc__, "      "):
            print(line)
    print(f"\nrules (entry-point group '{ENTRY_POINT_GROUP}'):")
    listed = []  # a name several distributions publish: each of them, and how to choose
    for name, cls in sorted(available_rules().items()):
        choices = getattr(cls, "choices", None)
        listed += [(name, p.cls, f"; from {p.distribution}: choose it with provider = "
                                 f"\"{p.distribution}\"") for p in choices] if choices \
            else [(name, cls, "")]
    for name, cls, choice in listed:
        hooks = sorted(a for a in dir(cls) if a.startswith("cellsheet_"))
        print(f"{name}  ({cls.__module__}.{cls.__name__}{choice})")
        for line in _paragraphs(cls.__doc__, "    "):
            print(line)
        print(f"    hooks: {', '.join(hooks)}")
        if getattr(cls, "needs", None):
            print(f"    needs: {', '.join(sorted(cls.needs))}")
        reads = _default_reads(cls)
        if reads is None:
            print("    reads: not declared (may read anything, motility included)")
        elif reads:
            print(f"    reads: {', '.join(sorted(reads))}")
        params = getattr(cls, "Params", None)
        if params is not None:
            for row in describe_params(params):
                unit = f" {row['unit']}" if row["unit"] else ""
                print(f"    {row['name']} = {row['default']!r}{unit}  {row['doc']}")
    return 0


def _default_reads(cls) -> frozenset | None:
    """The tissue state a rule reads with its default parameters (``reads`` may depend on
    them, e.g. propulsion reads motility only when κ ≠ 0); None when it declares nothing."""
    reads = cls.__dict__.get("reads", getattr(cls, "reads", None))
    if isinstance(reads, property):
        try:
            reads = cls().reads
        except Exception:  # a third-party rule that needs arguments to be built
            return None
    return None if reads is None else frozenset(reads)


# -- export, movie, view, recover: reading an output file ------------------------------------
def _add_output_commands(sub) -> None:
    exp = sub.add_parser("export", help="write a run's frames as VTK (ParaView), CSV or Parquet")
    exp.add_argument("run", metavar="RUN.h5", help="output file of cellsheet run")
    exp.add_argument("--to", required=True, choices=["vtk", "csv", "parquet"],
                     help="vtk: one .vtu polygon mesh per frame and a .pvd series; csv, "
                          "parquet: one row per cell and frame")
    exp.add_argument("--frames", metavar="SPEC",
                     help="frames to write: 0:10, -1, 0,5,10 (default: all)")
    exp.add_argument("-o", "--output", required=True, metavar="DIR", help="directory to write")
    exp.add_argument("-q", "--quiet", action="store_true", help="do not list the files written")

    mov = sub.add_parser("movie", help="a run's tessellation over time as MP4 (ffmpeg) or GIF")
    mov.add_argument("run", metavar="RUN.h5", help="output file of cellsheet run")
    mov.add_argument("--color", "--colour", dest="color", default="area",
                     choices=["area", "hexatic", "speed", "defects", "polarity"],
                     help="what colours the cells (area)")
    mov.add_argument("--fps", type=int, default=8, help="frames per second (8)")
    mov.add_argument("--frames", metavar="SPEC",
                     help="frames to show: 0:10, ::5, 0,5,10 (default: all)")
    mov.add_argument("-o", "--output", metavar="FILE",
                     help="FILE.mp4 or FILE.gif (default: beside RUN.h5; MP4 needs ffmpeg)")

    vw = sub.add_parser("view", help="browse a run's frames in a window (slider, colours, "
                                     "the values of the cell under the mouse)")
    vw.add_argument("run", metavar="RUN.h5", help="output file of cellsheet run")
    vw.add_argument("--color", "--colour", dest="color", default="area",
                    choices=["area", "hexatic", "speed", "defects", "polarity"],
                    help="what colours the cells at first (area)")

    rec = sub.add_parser("recover", help="copy a file left open by a killed run into one "
                                         "every HDF5 tool opens (the original is not changed)")
    rec.add_argument("run", metavar="RUN.h5", help="output file of cellsheet run")
    rec.add_argument("-o", "--output", metavar="CLEAN.h5",
                     help="the copy to write (default: RUN.recovered.h5 beside it)")
    rec.add_argument("--overwrite", action="store_true", help="replace an existing copy")


def _note_left_open(path) -> None:
    """One line on stderr when ``path`` was left open by its writer (readable here, refused
    by other HDF5 tools)."""
    from .io.recover import left_open, recover_hint

    if left_open(path):
        print(f"cellsheet: note: {recover_hint(path)}", file=sys.stderr)


def _export(args) -> int:
    from .export import export_run

    written = export_run(args.run, args.to, args.output, frames=args.frames)
    _note_left_open(args.run)
    if not args.quiet:
        for path in written:
            print(path)
    return 0


def _movie(args) -> int:
    from .movie import write_movie

    movie = write_movie(args.run, args.output, colour=args.color, fps=args.fps,
                        frames=args.frames)
    _note_left_open(args.run)
    if movie.note:
        print(f"cellsheet: {movie.note}", file=sys.stderr)
    print(f"{movie.kind.upper()}, {movie.frames} frames: {movie.path}")
    return 0


def _view(args) -> int:
    from .viewer import check_display, view

    check_display(args.run)  # before anything else: without a window, that is the one line
    _note_left_open(args.run)
    view(args.run, colour=args.color)
    return 0


def _recover(args) -> int:
    from .io.recover import recover

    out = recover(args.run, args.output, overwrite=args.overwrite)
    print(f"clean copy: {out}")
    return 0


OUTPUT_COMMANDS = {"export": _export, "movie": _movie, "view": _view, "recover": _recover}


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
