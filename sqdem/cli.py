"""Command line: ``sqdem run | shape | render | plot | bench``.

Errors in the user's input (bad arguments, an invalid case file, a missing output
folder) print one line on stderr and exit with status 2, never a traceback.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence

from .health import EXIT_STATUS, HealthError


class _OneLineParser(argparse.ArgumentParser):
    def error(self, message: str):  # argparse prints usage + message; we print one line
        self.exit(2, f"sqdem: error: {message}\n")


def _shape_report(args: argparse.Namespace) -> dict:
    from .shape import Superquadric

    shape = Superquadric(semi_axes=tuple(args.semi_axes), blockiness=tuple(args.blockiness))
    inertia = shape.inertia(args.density)
    return {
        "semi_axes_m": list(shape.semi_axes),
        "blockiness": list(shape.blockiness),
        "density_kg_m3": args.density,
        "volume_m3": shape.volume,
        "mass_kg": shape.mass(args.density),
        "inertia_kg_m2": inertia.tolist(),
        "bounding_radius_m": shape.bounding_radius,
        "bounding_radius_seed_eq5_m": max(shape.semi_axes),
        "surface_area_m2": {
            "default": shape.surface_area(),
            "exact": shape.surface_area("exact"),
            "seed": shape.surface_area("seed"),
        },
    }


def _print_shape(rep: dict) -> None:
    area = rep["surface_area_m2"]
    rows = [
        ("semi-axes a b c", " ".join(f"{v:.6g}" for v in rep["semi_axes_m"]), "m"),
        ("blockiness e1 e2", " ".join(f"{v:.6g}" for v in rep["blockiness"]), ""),
        ("density", f"{rep['density_kg_m3']:.6g}", "kg/m^3"),
        ("volume", f"{rep['volume_m3']:.10g}", "m^3"),
        ("mass", f"{rep['mass_kg']:.10g}", "kg"),
        ("inertia Ixx Iyy Izz", " ".join(f"{v:.10g}" for v in rep["inertia_kg_m2"]), "kg m^2 (body)"),
        (
            "bounding radius",
            f"{rep['bounding_radius_m']:.10g}",
            f"m (seed eq. 5 gives {rep['bounding_radius_seed_eq5_m']:.6g})",
        ),
        ("surface area", f"{area['default']:.10g}", "m^2 (default, <= 0.3%)"),
        ("surface area exact", f"{area['exact']:.12g}", "m^2 (quadrature of eq. 16)"),
        (
            "surface area seed",
            f"{area['seed']:.10g}",
            f"m^2 (eq. 17, {100 * (area['seed'] / area['exact'] - 1):+.2f}% vs exact)",
        ),
    ]
    width = max(len(r[0]) for r in rows)
    for name, value, unit in rows:
        print(f"{name:<{width}}  {value}  {unit}".rstrip())


def main(argv: Sequence[str] | None = None) -> int:
    parser = _OneLineParser(prog="sqdem", description="Superquadric DEM.")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_OneLineParser)
    p_shape = sub.add_parser("shape", help="volume, mass, inertia, bounding radius and area of a superquadric")
    p_shape.add_argument("--semi-axes", type=float, nargs=3, required=True, metavar=("A", "B", "C"), help="m")
    p_shape.add_argument(
        "--blockiness",
        type=float,
        nargs=2,
        default=(2.0, 2.0),
        metavar=("E1", "E2"),
        help="each in [2, 100]; default 2 2 (ellipsoid)",
    )
    p_shape.add_argument("--density", type=float, default=1000.0, help="kg/m^3 (default 1000)")
    p_shape.add_argument("--json", action="store_true", help="print JSON instead of a table")

    p_run = sub.add_parser("run", help="run a TOML case file (docs/case-file.md) or a LIGGGHTS deck "
                           "(docs/liggghts.md)")  # fmt: skip
    p_run.add_argument("case", help="the case file (a deck: in.*, *.in, *.liggghts, or --format liggghts)")
    p_run.add_argument("--format", choices=("toml", "liggghts"), help="the case's format (default: by its name)")
    p_run.add_argument("--var", nargs=2, action="append", default=[], metavar=("NAME", "VALUE"),
                       help="a deck's index variable, as LIGGGHTS' -var (repeatable)")  # fmt: skip
    p_run.add_argument("--out", help="output folder (default: the case's [output] dir, else CASE_output)")
    p_run.add_argument("--steps", type=int, help="stop at step N counted from the case's start (default: its end)")
    p_run.add_argument("--resume", action="store_true", help="continue from the latest checkpoint in the folder")
    p_run.add_argument("--check", action="store_true", help="validate the case and build it, but do not run")
    p_run.add_argument("--quiet", action="store_true", help="no progress bar or thermo lines on the screen")

    p_convert = sub.add_parser("convert", help="convert a LIGGGHTS deck to a TOML case file (docs/liggghts.md)")
    p_convert.add_argument("deck", help="the LIGGGHTS input script")
    p_convert.add_argument("-o", "--output", required=True, help="the case file to write (.toml)")
    p_convert.add_argument("--var", nargs=2, action="append", default=[], metavar=("NAME", "VALUE"),
                           help="an index variable, as LIGGGHTS' -var (repeatable)")  # fmt: skip

    p_analyze = sub.add_parser("analyze", help="measure a run's packing: solid fraction profile, bed height, "
                               "coordination, order, angle of repose (docs/analysis.md)")  # fmt: skip
    p_analyze.add_argument("dir", help="output folder of `sqdem run`")
    p_analyze.add_argument("--step", type=int, help="the checkpoint's step (default: the latest)")
    p_analyze.add_argument("--what", nargs="+", default=None, metavar="GROUP",
                           help="profile, coordination, order, repose, flow (default: all)")  # fmt: skip
    p_analyze.add_argument("--series", action="store_true",
                           help="measure every frame of the output series instead: DIR/analysis/series.csv")

    p_render = sub.add_parser("render", help="render a frame of an output folder to PNG (offscreen)")
    p_render.add_argument("dir", help="output folder of `sqdem run`")
    p_render.add_argument("--step", type=int, help="step of the frame (default: the latest)")
    p_render.add_argument("-o", "--output", default="frame.png", help="PNG file (default frame.png)")

    p_plot = sub.add_parser("plot", help="plot the thermo curves of an output folder to PNG")
    p_plot.add_argument("dir", help="output folder of `sqdem run`")
    p_plot.add_argument("-o", "--output", help="PNG file (default DIR/thermo.png)")

    p_bench = sub.add_parser("bench", help="benchmarks (docs/performance.md)")
    bench_sub = p_bench.add_subparsers(dest="bench", required=True, parser_class=_OneLineParser)
    shape_help = "sphere, e2, e4, e8, ellipsoid, or E1,E2: a 1 mm rounded body of blockiness (E1, E2) (default e4)"

    def common(p, steps: int) -> None:
        p.add_argument("--shape", default="e4", help=shape_help)
        p.add_argument("--threads", type=int, help="Numba threads (default: all)")
        p.add_argument("--steps", type=int, default=steps, help=f"timed steps (default {steps})")
        p.add_argument("--json", action="store_true", help="print one JSON object")
        p.add_argument("--quiet", action="store_true", help="no progress on stderr")

    p_bed = bench_sub.add_parser("bed", help="a settled bed in an open box of plane walls, timed")
    common(p_bed, 2000)
    p_bed.add_argument("--side", type=int, default=32, help="lattice sites along x and y (default 32)")
    p_bed.add_argument("--layers", type=int, default=10, help="lattice layers (default 10)")
    p_bed.add_argument("--settle", type=int, default=12_000, help="settling steps before timing (default 12000)")
    p_bed.add_argument("--warmup", type=int, default=100, help="steps after settling, not timed (default 100)")
    p_bed.add_argument("--settled", metavar="FILE",
                       help="checkpoint of the settled bed: loaded if it exists (and matches), else written after "
                            "settling")  # fmt: skip
    p_bed.add_argument(
        "--tile",
        type=int,
        default=1,
        help="time TILE x TILE copies of the settled bed side by side (scaling runs; default 1)",
    )
    p_bed.add_argument("--no-second-process", action="store_true", help="skip timing a second process's start")
    p_bed.add_argument(
        "--contact-model",
        default="point",
        choices=("point", "patch"),
        help="the contact model timed (the bed settles with the point model; default point)",
    )
    p_drum = bench_sub.add_parser("drum", help="a horizontal drum turning at Froude number 0.1, timed in steady "
                                  "rotation")  # fmt: skip
    common(p_drum, 2000)
    p_drum.add_argument("--fill", type=int, default=20_000, help="fill and spin-up steps before timing (default "
                        "20000)")  # fmt: skip
    p_drum.add_argument("--warmup", type=int, default=100, help="steps after the fill, not timed (default 100)")
    p_drum.add_argument("--settled", metavar="FILE",
                        help="checkpoint of the filled, turning drum: loaded if it exists (and matches), else "
                             "written after the fill")  # fmt: skip
    p_fill = bench_sub.add_parser("fill", help="747 aligned rounded cubes poured into a cylinder (LIGGGHTS-PFM's "
                                  "fill_cylinder), the whole run timed")  # fmt: skip
    common(p_fill, 110_000)
    args = parser.parse_args(argv)

    try:
        if args.command == "shape":
            rep = _shape_report(args)
            if args.json:
                print(json.dumps(rep, indent=2))
            else:
                _print_shape(rep)
        elif args.command == "run":
            return _run(args)
        elif args.command == "bench":
            from .bench import main_bench

            return main_bench(args)
        elif args.command == "convert":
            return _convert(args)
        elif args.command == "analyze":
            from .io.analyze import WHAT, analyze, analyze_series

            if args.series:
                if args.step is not None or args.what:
                    raise ValueError("--series measures every frame: it takes neither --step nor --what")
                print(analyze_series(args.dir))
            else:
                print(analyze(args.dir, args.step, tuple(args.what or WHAT)))
        elif args.command == "render":
            from .io.render import render_frame

            print(render_frame(args.dir, args.output, step=args.step))
        elif args.command == "plot":
            from pathlib import Path

            from .io.plot import plot_thermo

            print(plot_thermo(args.dir, args.output or str(Path(args.dir) / "thermo.png")))
    except HealthError as exc:  # (every rank meets the same one: the checks are collective)
        from .mpi import launched_rank

        if launched_rank() == 0:
            print(f"sqdem: stopped: {exc} (the last good checkpoint is kept; the failing state is the last frame)",
                  file=sys.stderr)  # fmt: skip
        return EXIT_STATUS
    except (ValueError, ImportError) as exc:  # CaseError and InsertionError are ValueErrors
        from .mpi import fail_everywhere, launched_rank

        if launched_rank() == 0:  # under mpiexec every rank meets an input error: one line
            print(f"sqdem: error: {exc}", file=sys.stderr)
        fail_everywhere(f"sqdem: error: {exc}", 2)  # (one that only some ranks met stops them all)
        return 2
    except KeyboardInterrupt:
        print("sqdem: interrupted (the latest checkpoint is kept; continue with --resume)", file=sys.stderr)
        return 130
    return 0


def _run(args: argparse.Namespace) -> int:
    import logging

    from .io.case import build, load_case
    from .io.runner import Runner

    logging.basicConfig(level=logging.WARNING, format="sqdem: %(message)s")
    if args.format == "liggghts" or (args.format is None and _is_deck(args.case)):
        from .io.liggghts import deck_case
        from .mpi import launched_rank

        if launched_rank() == 0:  # (the deck's accepted commands: one line each, once)
            logging.getLogger("sqdem").setLevel(logging.INFO)
        case = deck_case(args.case, dict(args.var))
        logging.getLogger("sqdem").setLevel(logging.WARNING)
    else:
        if args.var:
            raise ValueError("--var applies to LIGGGHTS decks only (a TOML case has no variables)")
        case = load_case(args.case)
    if args.check:
        sim = build(case)
        n = sim.n_particles
        if sim.comm.rank == 0:
            print(f"{args.case}: valid; {n} particles inserted, {case.steps} steps of {sim.dt:g} s")
        return 0
    if args.steps is not None and args.steps < 0:
        raise ValueError(f"--steps = {args.steps} is out of range: it must be >= 0")
    progress = False if args.quiet else None  # None: a bar when attached to a terminal
    runner = Runner(case, args.out, resume=args.resume, stop_step=args.steps, progress=progress, quiet=args.quiet)
    runner.run()
    n = runner.sim.n_particles
    if runner.rank == 0:
        print(f"{runner.out_dir}: step {runner.sim.step} of {runner.end_step}, {n} particles")
    return 0


def _is_deck(path: str) -> bool:
    from .io.liggghts import is_deck

    return is_deck(path)


def _convert(args: argparse.Namespace) -> int:
    import logging
    from pathlib import Path

    from .io.atomic import atomic_file
    from .io.case import case_from_text
    from .io.liggghts import read_deck

    logging.basicConfig(level=logging.INFO, format="sqdem: %(message)s")
    out = Path(args.output)
    if out.suffix != ".toml":
        raise ValueError(f"--output = '{out}' must be a .toml file")
    deck = read_deck(args.deck, dict(args.var))
    text = deck.toml(out.resolve().parent)
    case_from_text(text, out)  # (validated as the written file will be)
    with atomic_file(out, "w") as f:
        f.write(text)
    print(f"{out}: written from {args.deck} ({deck.steps} steps)")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
