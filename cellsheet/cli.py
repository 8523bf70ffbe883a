"""Command line: ``cellsheet run``, ``cellsheet plugins``.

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


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="cellsheet", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True)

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
    run.add_argument("-q", "--quiet", action="store_true", help="no progress bar or summary")

    sub.add_parser("plugins", help="list the installed rules, their parameters and hooks")
    return p


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    try:
        if args.command == "run":
            return _run(args)
        if args.command == "plugins":
            return _plugins()
    except CellsheetError as exc:
        print(f"cellsheet: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except BrokenPipeError:  # output piped into `head` and the like: not an error
        sys.stdout = open(os.devnull, "w")
        return 0
    except KeyboardInterrupt:
        print("cellsheet: interrupted; frames written so far are kept", file=sys.stderr)
        return 130
    except Exception as exc:  # a bug: still one line unless debugging
        if os.environ.get("CELLSHEET_DEBUG"):
            raise
        print(f"cellsheet: internal error: {type(exc).__name__}: {exc} "
              "(set CELLSHEET_DEBUG=1 for a traceback)", file=sys.stderr)
        return 70
    return 0


def _run(args) -> int:
    import signal

    from .errors import Interrupted, SceneError
    from .io import FrameWriter
    from .io.checkpoint import Checkpointer, resume
    from .scene import load_scene
    from .scheduler import Simulation

    if args.resume:
        if args.scene or args.set or args.seed is not None or args.output:
            raise SceneError("--resume takes the scene, seed and output from the file; "
                             "give only --resume OUT.h5 [--steps N]")
        sim, writer = resume(args.resume, steps=args.steps)
        scene, out = sim.scene, str(writer.path)
    else:
        if not args.scene:
            raise SceneError("give a scene file (or --resume OUT.h5)")
        overrides = list(args.set)
        if args.steps is not None:
            if args.steps < 0:
                raise SceneError("--steps must be >= 0")
            overrides.append(f"run.steps={args.steps}")
        if args.seed is not None:
            if args.seed < 0:
                raise SceneError("--seed must be >= 0")
            overrides.append(f"run.seed={args.seed}")
        scene = load_scene(args.scene, overrides)
        out = args.output or scene.output.path
        observers = []
        writer = None
        if out:
            writer = FrameWriter(out, scene.output.every, overwrite=args.overwrite,
                                 vertices=scene.output.vertices)
            observers += [writer, Checkpointer(writer, scene.output.checkpoint_every)]
        sim = Simulation(scene, observers=observers)
    sim.profiling = args.profile

    def request_stop(signum, frame):
        sim.stop_requested = signal.Signals(signum).name

    previous = {sig: signal.signal(sig, request_stop) for sig in (signal.SIGINT, signal.SIGTERM)}
    progress = not args.quiet and sys.stderr.isatty()
    first_step = sim.step_index
    start = time.perf_counter()
    try:
        with sim:
            try:
                sim.run(max(scene.run.steps - sim.step_index, 0), progress=progress)
            except Interrupted:
                if writer is not None and writer.checkpointer is not None:
                    writer.checkpointer.write(sim)
                    raise Interrupted(sim.stop_requested, sim.step_index).with_hint(
                        f"checkpoint written; continue with: cellsheet run --resume {out}")
                raise
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    wall = time.perf_counter() - start
    png = None
    if out and scene.output.figure and not args.no_figure:
        from .plotting import simulation_png

        png = simulation_png(sim, Path(out).with_suffix(".png"))
    if not args.quiet:
        steps = sim.step_index - first_step
        print(f"{steps} steps to t = {sim.time:.2f} hr, {len(sim.tissue)} cells, "
              f"{wall:.1f} s ({wall / max(steps, 1) * 1e3:.2f} ms/step)")
        if writer is not None:
            print(f"frames: {writer.path}")
        if png is not None:
            print(f"figure: {png}")
    if args.profile:
        total = sum(v for k, v in sim.profile.items() if not k.startswith("rule:"))
        print("phase            seconds   share")
        for k, v in sorted(sim.profile.items(), key=lambda kv: -kv[1]):
            share = f"{100 * v / total:5.1f}%" if total and not k.startswith("rule:") else ""
            print(f"{k:<16} {v:8.3f}  {share}")
    return 0


def _plugins() -> int:
    from .hooks import hookspecs
    from .hooks.manager import ENTRY_POINT_GROUP, available_rules
    from .scene import describe_params

    print("hooks (in the order of a step):")
    for hook in [h for h in vars(hookspecs) if h.startswith("cellsheet_")]:
        fn = getattr(hookspecs, hook)
        first = (fn.__doc__ or "").strip().splitlines()[0]
        kind = " [firstresult]" if fn.cellsheet_spec.get("firstresult") else ""
        print(f"  {hook}{kind}: {first}")
    print(f"\nrules (entry-point group '{ENTRY_POINT_GROUP}'):")
    for name, cls in sorted(available_rules().items()):
        hooks = sorted(a for a in dir(cls) if a.startswith("cellsheet_"))
        doc = (cls.__doc__ or "").strip().splitlines()[0] if cls.__doc__ else ""
        print(f"{name}  ({cls.__module__}.{cls.__name__})")
        if doc:
            print(f"    {doc}")
        print(f"    hooks: {', '.join(hooks)}")
        if getattr(cls, "needs", None):
            print(f"    needs: {', '.join(sorted(cls.needs))}")
        params = getattr(cls, "Params", None)
        if params is not None:
            for row in describe_params(params):
                unit = f" {row['unit']}" if row["unit"] else ""
                print(f"    {row['name']} = {row['default']!r}{unit}  {row['doc']}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
