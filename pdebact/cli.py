"""The ``pdebact`` command line: ``run``, ``resume``, ``scenes``, ``sweep``, ``render``, ``bench``.

Exit status: 0 on success, 2 for a refused scene or bad arguments, 1 when sweep members failed,
3 for a diverged run, 130 when interrupted.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from .errors import DivergenceError, SceneError
from .runs.runner import RunInterrupted
from .runs.sweep import add_parser as _add_sweep_parser
from .runs.sweep import main as _sweep_main


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="pdebact",
        description="Spreading of non-motile bacteria: continuum and agent-based colony models.",
        epilog="Each command has its own help: pdebact COMMAND --help. Exit status: 0 success, "
        "1 sweep members failed, 2 refused scene or arguments, 3 diverged, 130 interrupted.",
    )
    p.add_argument("--debug", action="store_true", help="show tracebacks")
    sub = p.add_subparsers(dest="command", required=True)

    r = sub.add_parser("run", help="run a scene (a TOML file or a built-in name)")
    r.add_argument("scene", help="path of a scene file, or the name of a built-in scene")
    r.add_argument("--out", help="output folder (default: runs/NAME-YYYYmmdd-HHMMSS)")
    r.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a scene key, e.g. --set domain.nx=64 (repeatable); "
        "--set effects.noise=false removes an effect",
    )
    r.add_argument("--overwrite", action="store_true", help="replace a run already in --out")
    r.add_argument(
        "--solver",
        choices=("auto", "fipy", "spectral", "petsc"),
        help="solver layer (sets solver.backend); petsc: one grid over the ranks of "
        "mpiexec -n P, noise keyed by cell id (docs/scale-out.md)",
    )
    r.add_argument("--no-progress", action="store_true", help="no progress bar")
    r.add_argument("--debug", action="store_true", help=argparse.SUPPRESS)

    u = sub.add_parser("resume", help="continue a run from its checkpoint")
    u.add_argument("out", help="the output folder of the run")
    u.add_argument("--no-progress", action="store_true", help="no progress bar")
    u.add_argument("--debug", action="store_true", help=argparse.SUPPRESS)

    d = sub.add_parser("render", help="draw every frame of a run again (PNG, GIF or MP4)")
    d.add_argument("out", help="the output folder of the run")
    d.add_argument(
        "--format",
        choices=("png", "gif", "mp4"),
        default="png",
        help="PNG frames only, or also a GIF (Pillow) or an MP4 (needs ffmpeg) of them",
    )
    d.add_argument("--every", type=int, default=1, help="draw one frame in EVERY")
    d.add_argument("--to", help="folder for the frames (default OUT/render)")
    d.add_argument("--debug", action="store_true", help=argparse.SUPPRESS)

    b = sub.add_parser("bench", help="time a step per model, grid size and solver layer")
    from .runs.bench import add_arguments as _bench_arguments

    _bench_arguments(b)
    b.add_argument("--debug", action="store_true", help=argparse.SUPPRESS)

    s = sub.add_parser("scenes", help="list the built-in scenes")
    s.add_argument("--debug", action="store_true", help=argparse.SUPPRESS)
    _add_sweep_parser(sub)
    return p


def _cmd_scenes() -> int:
    from .scene.schema import builtin_scenes, load_scene

    for name in builtin_scenes():
        scene = load_scene(name, check_memory=False)
        d = scene.domain
        effects = ", ".join(scene.effects) or "no effects"
        size = f"{d.nx}x{d.ny}" if d.get("shape", "rectangle") == "rectangle" else (
            f"disk R={d.radius:g}"
        )  # fmt: skip
        print(f"{name:<16} {scene.kind:<10} {size}  t_end={scene.t_end:g}  [{effects}]")
        if scene.description:
            print(f"{'':<16} {scene.description}")
    return 0


def _summary(result) -> None:
    if result.rank != 0:
        return  # one line per run, not per MPI rank
    scene, obs = result.scene, result.observables
    head = f"{scene.name}: t = {scene.t_end:g} in {result.model.steps} steps, "
    if "radius_area" in obs:  # a radial colony (disk, or agents from a point)
        print(
            f"{head}{result.wall_time:.1f} s; radius {obs['radius_area'][-1]:.4g}, "
            f"radial speed {obs['radial_speed'][-1]:.4g}, roughness "
            f"{obs['radial_roughness'][-1]:.3g}, {int(obs['branches'][-1])} branches"
        )
    else:
        print(
            f"{head}{result.wall_time:.1f} s; front at {obs['front_position'][-1]:.4g}, "
            f"speed {obs['speed'][-1]:.4g}, roughness {obs['roughness'][-1]:.3g}"
        )
    print(f"wrote {result.out}/")


def _scene_for_run(args: argparse.Namespace):
    """The scene of ``pdebact run``: the file or name, ``--set`` overrides, then ``--solver``.

    ``--solver petsc`` also draws the noise from keyed streams (``effects.noise.generator =
    "keyed"``), which a run split over ranks needs.
    """
    from .scene.schema import load_scene

    overrides = list(args.overrides)
    if args.solver is not None:
        if args.solver == "petsc":  # read the noise of the scene as it is, then key it
            probe = [*overrides, 'solver.backend="fipy"']
            base = load_scene(args.scene, overrides=probe, check_memory=False)
            if "noise" in base.effects and base.effects.noise.generator != "keyed":
                overrides.append('effects.noise.generator="keyed"')
        overrides.append(f'solver.backend="{args.solver}"')
    return load_scene(args.scene, overrides=overrides)


def _refuse_unsplit_ranks(scene) -> None:
    """Under ``mpiexec -n P`` (P > 1) only a partitioned scene may run: any other would run
    whole on every rank, into the same files."""
    from .parallel.comm import launched_ranks

    ranks = launched_ranks()
    if ranks > 1 and scene.solver.backend != "petsc":
        raise SceneError(
            "solver.backend",
            f'this process is one of {ranks} MPI ranks, but only "petsc" splits a scene over '
            "ranks (pdebact run SCENE --solver petsc)",
        )


def _cmd_run(args: argparse.Namespace) -> int:
    from .runs.runner import run

    scene = _scene_for_run(args)
    _refuse_unsplit_ranks(scene)
    out = args.out
    if out is None:
        out = Path("runs") / f"{scene.name}-{time.strftime('%Y%m%d-%H%M%S')}"
        if scene.solver.backend == "petsc":  # one folder for all ranks: rank 0's clock
            from .parallel.ranks import ranks_for

            out = ranks_for("petsc").share(out)
    progress = False if args.no_progress else None
    _summary(run(scene, out=out, progress=progress, overwrite=args.overwrite))
    return 0


def _cmd_resume(args: argparse.Namespace) -> int:
    from .runs.runner import resume
    from .scene.schema import load_scene

    scene_file = Path(args.out) / "scene.toml"
    if scene_file.is_file():
        _refuse_unsplit_ranks(load_scene(scene_file, check_memory=False))

    _summary(resume(args.out, progress=False if args.no_progress else None))
    return 0


def _fail(code: int, message: str | None, exc: BaseException | None = None) -> int:
    """Report a failure and return its exit status. In a job of several MPI ranks, an error
    that every rank has (raised collectively, see `pdebact.runs.runner`) is printed by rank 0 only
    and ends every rank normally; any other ends the whole job with MPI_Abort, so that no rank
    is left waiting in a collective for one that has gone."""
    from .parallel.ranks import abort_job, job_rank, job_size

    collective = getattr(exc, "collective", False)
    if job_size() > 1 and collective and job_rank() != 0:
        return code
    if message is not None:
        print(message, file=sys.stderr)
    if not collective:
        abort_job(code)  # only in a job of several ranks
    return code


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``pdebact`` console script."""
    args = _parser().parse_args(argv)
    try:
        return _main(args)
    except Exception as exc:
        from .parallel.ranks import job_size

        if job_size() == 1:
            raise
        import traceback

        traceback.print_exc()
        return _fail(1, None, exc)


def _main(args: argparse.Namespace) -> int:
    try:
        if args.command == "scenes":
            return _cmd_scenes()
        if args.command == "resume":
            return _cmd_resume(args)
        if args.command == "bench":
            from .runs.bench import run_from_args

            run_from_args(args)
            return 0
        if args.command == "sweep":
            return _sweep_main(args)
        if args.command == "render":
            from .runs.render import render

            files = render(args.out, fmt=args.format, every=args.every, out=args.to)
            print(f"wrote {len(files)} files to {files[-1].parent}/" if files else "no frames")
            return 0
        return _cmd_run(args)
    except SceneError as exc:
        if args.debug:
            raise
        return _fail(2, f"pdebact: error: {exc}", exc)
    except DivergenceError as exc:
        if args.debug:
            raise
        kept = getattr(exc, "checkpoint_t", None)
        msg = f"pdebact: diverged: {exc} " + (
            "(no checkpoint had been written yet)"
            if kept is None
            else f"(the last good checkpoint, at t = {kept:.6g}, is kept)"
        )
        return _fail(3, msg, exc)
    except RunInterrupted as exc:
        return _fail(130, f"pdebact: {exc}", exc)
    except KeyboardInterrupt:
        return _fail(130, "pdebact: interrupted")


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
