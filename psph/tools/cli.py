"""The ``psph`` command line.

::

    psph run examples/dam_break.py [args...]   run a scene (same as python FILE)
    psph view FILE.hdf5                        what an output file holds
    psph plot FILE.hdf5 [--prop p] [-o out.png] scatter plot of the particles
                                               (3D: a section, x-z, through the middle)
    psph dump-xdmf DIR [--fname NAME]          (re)write the XDMF for ParaView
    psph cache list | clear | dir              the compiled-module cache

An error about a file (missing, damaged, foreign) is one line naming it;
``psph --traceback COMMAND ...`` shows the whole traceback instead.
"""

from __future__ import annotations

import argparse
import os
import runpy
import sys
import time
from typing import Sequence


def _cmd_run(args: argparse.Namespace) -> int:
    if not os.path.exists(args.script):
        hint = ""
        if not args.script.endswith(".py") and os.path.exists(args.script + ".py"):
            hint = f" (did you mean {args.script + '.py'!r}?)"
        elif os.sep not in args.script:
            hint = (" (psph run takes a script's path, e.g. examples/dam_break.py; "
                    "PySPH's `pysph run NAME` runs its examples by name)")
        print(f"psph run: no such file {args.script!r}{hint}", file=sys.stderr)
        return 2
    sys.argv = [args.script] + list(args.args)
    runpy.run_path(args.script, run_name="__main__")
    return 0


def _cmd_view(args: argparse.Namespace) -> int:
    from ..solver import io
    data = io.load(args.file)
    sd = data["solver_data"]
    print(f"{args.file}: t = {sd.get('t')}, dt = {sd.get('dt')}, "
          f"iteration = {sd.get('iteration')}, output count = {sd.get('output_count')}")
    for name, pa in data["arrays"].items():
        props = ", ".join(sorted(pa.properties))
        print(f"  {name}: {pa.get_number_of_particles()} particles; properties: {props}")
    if data.get("parameters"):
        print("  parameters: " + ", ".join(f"{k}={v}" for k, v in
                                           sorted(data["parameters"].items())))
    return 0


def _cmd_plot(args: argparse.Namespace) -> int:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from ..solver import io
    data = io.load(args.file)
    if args.prop and not any(args.prop in pa.properties for pa in data["arrays"].values()):
        have = sorted({p for pa in data["arrays"].values() for p in pa.properties})
        print(f"psph plot: no array of {args.file!r} has the property {args.prop!r} "
              f"(they have: {', '.join(have)})", file=sys.stderr)
        return 1
    vector = sorted(pa.name for pa in data["arrays"].values()
                    if args.prop in pa.properties and pa.stride.get(args.prop, 1) != 1)
    if args.prop and vector:
        print(f"psph plot: the property {args.prop!r} of {args.file!r} has several values "
              f"per particle (array {vector[0]!r}): colour by a scalar property",
              file=sys.stderr)
        return 1
    from .plot_view import PlotViewError, plot_view
    try:
        view = plot_view(data["arrays"], data.get("parameters") or {}, axes=args.axes,
                         section=args.section, thickness=args.thickness)
    except PlotViewError as exc:
        print(f"psph plot: {args.file!r}: {exc}", file=sys.stderr)
        return 1
    fig, ax = plt.subplots(figsize=(6, 5))
    sc = None
    projected = view.normal is not None and view.section is None
    # One colour scale for every array coloured, the colour bar's (each
    # scatter would scale its own values, and the bar tell the last one's).
    coloured = [data["arrays"][av.name].get(args.prop)[av.mask] for av in view.arrays
                if args.prop and args.prop in data["arrays"][av.name].properties]
    finite = np.concatenate([c[np.isfinite(c)] for c in coloured] or [np.zeros(0)])
    norm = None
    if len(finite):
        from matplotlib.colors import Normalize
        norm = Normalize(float(np.min(finite)), float(np.max(finite)))
    for av in view.arrays:
        pa = data["arrays"][av.name]
        # Walls under the moving arrays; faint where a projection would
        # otherwise lay them over the fluid.
        style = {"s": args.size, "label": av.name, "zorder": 1 if av.behind else 2}
        if av.behind and projected:
            style["alpha"] = 0.15
        if args.prop and args.prop in pa.properties:
            sc = ax.scatter(av.horizontal, av.vertical, c=pa.get(args.prop)[av.mask],
                            norm=norm, **style)
        else:
            ax.scatter(av.horizontal, av.vertical, **style)
    if sc is not None:
        fig.colorbar(sc, ax=ax, label=args.prop)
    ax.set_aspect("equal")
    ax.set_xlabel(view.axes[0])
    ax.set_ylabel(view.axes[1])
    title = f"t = {data['solver_data'].get('t', 0):.4g}"
    if view.describe():
        title += f"; {view.describe()}"
    ax.set_title(title)
    ax.legend(loc="best")
    out = args.output or os.path.splitext(args.file)[0] + ".png"
    fig.savefig(out, dpi=120)
    print(out)
    return 0


def _cmd_xdmf(args: argparse.Namespace) -> int:
    from ..solver import io
    try:
        files = io.get_files(args.directory, args.fname)
    except ValueError as exc:  # several runs in the directory: --fname chooses
        print(f"psph dump-xdmf: {exc}", file=sys.stderr)
        return 1
    if not files:
        print(f"psph dump-xdmf: no output files in {args.directory!r}", file=sys.stderr)
        return 1
    import h5py

    from ..solver.io.pysph_files import is_pysph_file
    with h5py.File(files[0], "r") as f:
        pysph = is_pysph_file(f)
    if pysph:
        print(f"psph dump-xdmf: {files[0]!r} is a PySPH output file: psph writes XDMF "
              "for its own output files only (PySPH's `pysph dump_xdmf` writes it for "
              "PySPH's; psph's load() reads them for post-processing)", file=sys.stderr)
        return 1
    fname = args.fname or os.path.basename(files[0]).rsplit("_", 1)[0]
    print(io.update_xdmf(args.directory, fname))
    return 0


def _cmd_cache(args: argparse.Namespace) -> int:
    from ..codegen.compiler import cache_dir, clear_cache, list_cache
    if args.action == "dir":
        print(cache_dir())
    elif args.action == "clear":
        n = clear_cache()
        print(f"removed {n} files from {cache_dir()}")
    else:
        entries = list_cache()
        total = 0
        for name, size, mtime in entries:
            total += size
            print(f"{time.strftime('%Y-%m-%d %H:%M', time.localtime(mtime))}  "
                  f"{size / 1024:9.1f} KiB  {name}")
        print(f"{len(entries)} files, {total / 1024 / 1024:.1f} MiB in {cache_dir()}")
    return 0


def make_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="psph", description="psph command-line tools")
    p.add_argument("--traceback", action="store_true",
                   help="show the whole traceback of an error, not its one-line message")
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run", help="run a scene script")
    r.add_argument("script")
    r.add_argument("args", nargs=argparse.REMAINDER)
    r.set_defaults(func=_cmd_run)
    v = sub.add_parser("view", help="summarise an output file")
    v.add_argument("file")
    v.set_defaults(func=_cmd_view)
    pl = sub.add_parser(
        "plot", help="scatter plot of an output file (3D: a section)",
        description="Scatter plot of the particles of an output file. A 2D file is drawn "
        "whole (x, y). A 3D file is cut: the plot shows the particles in a slab across "
        "the third axis, through the middle of the particles by default, in the plane of "
        "the two others (x horizontal, z up by default), so that the fluid inside a "
        "tank is seen, not the tank's walls; the title names the section. Arrays that do "
        "not move (walls) are drawn under those that do.")
    pl.add_argument("file")
    pl.add_argument("--axes", default=None,
                    help="the horizontal and vertical axes, e.g. xz (default xy in 2D, "
                    "xz in 3D)")
    pl.add_argument("--section", type=float, default=None,
                    help="3D: where the section crosses the third axis (default the "
                    "middle of the particles; not with --thickness inf)")
    pl.add_argument("--thickness", type=float, default=None,
                    help="3D: the section's width (default the largest smoothing length "
                    "h); inf draws every particle (walls faint, behind)")
    pl.add_argument("--prop", default=None, help="colour by this property")
    pl.add_argument("--size", type=float, default=2.0, help="marker size")
    pl.add_argument("-o", "--output", default=None, help="PNG file to write")
    pl.set_defaults(func=_cmd_plot)
    x = sub.add_parser("dump-xdmf", help="write the XDMF file for a run's output")
    x.add_argument("directory")
    x.add_argument("--fname", default=None)
    x.set_defaults(func=_cmd_xdmf)
    c = sub.add_parser("cache", help="list or clear compiled modules")
    c.add_argument("action", choices=["list", "clear", "dir"], nargs="?", default="list")
    c.set_defaults(func=_cmd_cache)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = make_parser().parse_args(argv)
    if args.command == "run":
        return int(args.func(args) or 0)  # the script's own errors are its own
    from ..solver.io import OutputFileError
    try:
        status = int(args.func(args) or 0)
        sys.stdout.flush()  # (a reader that went away is seen here, not at exit)
        return status
    except BrokenPipeError:
        # ``psph view FILE | head``: the reader has what it wanted. It said
        # "psph view: 'FILE': [Errno 32] Broken pipe", as if the file were bad.
        # Python's flush at exit must not fail again on the closed pipe.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141  # (128 + SIGPIPE, as a shell shows a tool that SIGPIPE ended)
    except (OSError, OutputFileError) as exc:
        # A missing, unreadable, damaged or foreign file (or one that cannot
        # be written): one line that names it, unless the traceback is
        # asked for. Any other error is a bug of the command: its traceback.
        if args.traceback:
            raise
        said = str(exc)
        named = [f for f in (getattr(exc, "filename", None), getattr(args, "file", None),
                             getattr(args, "directory", None)) if f]
        if named and not any(os.fspath(f) in said for f in named):
            said = f"{os.fspath(named[0])!r}: {said}"
        print(f"psph {args.command}: {said} (psph --traceback {args.command} ... shows "
              f"where)", file=sys.stderr)
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
