"""The `morphjax` command: solve or check a case file, run the validation cases, run the ATR 42 winglet study.

Exit status: 0 done (a converged solve), 1 a solve that did not converge (the partial result is still
written) or a multi-process sweep that lost a process (or jaxlib aborts it: 134), 2 an invalid case or
command line (a message naming the key, before anything is solved).

The command (`run`) leaves its process with `os._exit` once `main` has returned and its output is flushed:
Python's teardown would otherwise free JAX's compiled programs and the interpreter's objects one by one,
0.3-0.4 s of a 2.2-2.9 s repeated `morphjax solve` of the HALE wing (measured 2026-12-22 02:05 UTC, five
alternating pairs of fresh processes; `benchmarks/bench_startup.py`). Its results are written (atomically,
`morphjax.io`) and JAX's compilation cache stored before `main` returns. A process of a multi-process sweep
(`jax.distributed`) exits normally, so that JAX's exit handler shuts the distributed service down."""

import argparse
import contextlib
import os
import sys
from pathlib import Path

import numpy as np

from morphjax import compiler

__all__ = ["main", "run"]  # the command (`run` is `main` as a process); its subcommands are the *_command functions


def _summary(result):
    tip, root = result["tip"], result["root"]
    residual = "not finite" if result["residual_norm"] is None else f"{result['residual_norm']:.2e}"
    f = lambda v: "(" + ", ".join(f"{x:.6g}" for x in v) + ")"  # noqa: E731
    return "\n".join([
        f"{result.get('title') or 'case'}: {'converged' if result['converged'] else 'NOT converged'} "
        f"(load level {result['load_level']:.4g}, {result['steps']} steps, {result['iterations']} Newton "
        f"iterations, residual {residual})",
        f"  tip position      {f(tip['position'])} m",
        f"  tip displacement  {f(tip['displacement'])} m",
        f"  tip rotation      {f(np.degrees(result['nodes']['rotation'][-1]))} deg (rotation vector), "
        f"twist {tip['twist']:.6g} deg",
        f"  root force        {f(root['force'])} N",
        f"  root moment       {f(root['moment'])} N m (bending moment {root['bending_moment']:.6g} N m)",
    ] + ([
        f"  alpha             {result['alpha']:.6g} deg{' (trimmed)' if result['trimmed'] else ''}",
        f"  lift, drag        {result['aero']['lift']:.6g} N, {result['aero']['drag']:.6g} N "
        f"(CL {result['aero']['CL']:.5f}, CDi {result['aero']['CDi']:.6f}, CDv {result['aero']['CDv']:.6f}, "
        f"CD {result['aero']['CD']:.6f}, area {result['aero']['area']:.4g} m^2)",
    ] if "aero" in result else []))


def _refuse(exc):
    """The one-line message of an invalid case or command line, on stderr (control characters escaped)."""
    message = str(exc).encode("unicode_escape").decode("ascii") if not str(exc).isprintable() else str(exc)
    print(f"morphjax: {message}", file=sys.stderr)


def _output_path(path, option="-o"):
    """Refuse an output path that cannot be written before anything is solved (a CaseError naming the option)."""
    from morphjax.case import CaseError

    if path is not None:
        p = Path(path)
        if p.is_dir():
            raise CaseError(f"{option} {path}: is a directory; give a file name")
        if not p.parent.is_dir():
            raise CaseError(f"{option} {path}: the folder {p.parent} does not exist")


FILES = (("plot", "--plot", "the deformed wing and its spanwise lift, twist and bending moment (PNG)"),
         ("vtk", "--vtk", "the deformed beam and lattice panels with their loads for ParaView (VTK .vtu)"),
         ("csv", "--csv", "one row per node: position, displacement, rotation, section loads, twist"),
         ("panels_csv", "--panels-csv", "one row per panel: centre, chord, cl, lift, drag, circulation"))


def _write_files(args, case, result):
    """The --plot, --vtk, --csv and --panels-csv files of a converged result (matplotlib and meshio imported
    only when asked for: they take longer to import than a repeated solve takes to run)."""
    for name, option, _ in FILES:
        path = getattr(args, name)
        if path is not None:
            if name == "plot":
                from morphjax.plot import wing as write
            else:
                from morphjax import export

                write = {"vtk": export.write_vtk, "csv": export.nodes_csv, "panels_csv": export.panels_csv}[name]
            write(path, case, result)
            print(f"  {option[2:]:17s} {path}")


def check_case(source):
    """Everything that can be checked of a case without solving it: the schema (`load_case`), the mesh and
    its indices (`build_model`, traced abstractly: its checks are on the case's structure, so nothing
    compiles or runs) and the flight condition (Mach from ISA). Returns the `Case`."""
    import jax

    from morphjax.case import load_case
    from morphjax.model import build_model
    from morphjax.problem import check_flight, flight_condition, problem_params

    case = load_case(source)
    jax.eval_shape(lambda: problem_params(case, build_model(case)))  # topology and config check nothing more
    if case.flight is not None:
        check_flight(flight_condition(case))
    return case


def _warn(result):
    for w in result.get("warnings", []):
        print(f"morphjax: warning: {w}", file=sys.stderr)


def solve_command(args):
    from morphjax.api import failure_message, solve_case
    from morphjax.case import CaseError
    from morphjax.io import write_json

    if args.sensitivities and not args.outputs:
        print("morphjax: --sensitivities IN... needs the outputs after --, e.g. "
              "--sensitivities flight.speed -- aero.CD root.bending_moment", file=sys.stderr)
        return 2
    try:
        for name, option, _ in (("output", "-o", ""), *FILES):
            _output_path(getattr(args, name), option)
        case = check_case(args.case)
        if args.panels_csv is not None and case.flight is None:
            raise CaseError(f"--panels-csv {args.panels_csv}: a structural case has no panels ([flight] is missing)")
        if args.sensitivities:  # refuse unknown inputs and outputs before solving
            from morphjax.sensitivity import case_function

            case_function(case, args.sensitivities, args.outputs)
        result = solve_case(case, raise_on_failure=False, energy=True)  # the JSON has work and energy (DESIGN.md 5)
    except CaseError as exc:
        _refuse(exc)
        return 2
    print(_summary(result))
    _warn(result)
    if not result["converged"]:
        if args.output:
            write_json(args.output, result)
        print(f"morphjax: {failure_message(result)}", file=sys.stderr)
        return 1
    if args.sensitivities:
        from morphjax.sensitivity import jacobian_table

        try:
            _, J, table = jacobian_table(case, args.sensitivities, args.outputs)
        except CaseError as exc:
            _refuse(exc)
            return 2
        print("\nSensitivities (implicit differentiation; inputs in case-file units, degrees for angles):\n" + table)
        result["sensitivities"] = {"inputs": args.sensitivities, "outputs": args.outputs, "jacobian": J.tolist()}
    if args.output:
        write_json(args.output, result)
    _write_files(args, case, result)
    return 0


def check_command(args):
    from morphjax.case import CaseError

    try:
        case = check_case(args.case)
    except CaseError as exc:
        _refuse(exc)
        return 2
    print(f"{args.case}: valid case{f' ({case.title})' if case.title else ''}")
    return 0


def validate_command(args):
    from morphjax.validate import run

    rows, table = run(args.output)
    print(table)
    checks = [r for r in rows if r["ok"] is not None]
    failed = [r for r in checks if not r["ok"]]
    print(f"\n{len(checks) - len(failed)} of {len(checks)} checks within tolerance; plots and tables in {args.output}/")
    return 1 if failed else 0


def winglet_command(args):
    from morphjax.studies.winglet import run
    from morphjax.studies.winglet_plots import write_figures
    from morphjax.studies.winglet_report import write_report

    results = run(args.output, quick=args.quick, resume=args.resume)
    write_report(results, args.output)
    write_figures(results, args.output)
    cases = results["cases"]
    print("\n".join([f"ATR 42-300 winglet study{' (quick)' if args.quick else ''}: flight drag energy"] + [
        f"  {name:13s} {c['energy']:.4g} N m ({100 * c['relative_energy']:+.2f} % against the original wing)"
        for name, c in cases.items()] + [f"report, figures, CSV and results.json in {args.output}/"]))
    return 0


def sweep_command(args):
    from morphjax import grid
    from morphjax.case import CaseError
    from morphjax.io import write_csv
    from morphjax.sweep import ProcessLost, initialize

    distributed = (args.coordinator, args.num_processes, args.process_id)
    lead = not args.process_id  # process 0 (or the only one) checks and writes the files
    try:
        if any(v is not None for v in distributed) and None in distributed:
            raise CaseError("--coordinator HOST:PORT, --num-processes N and --process-id I go together")
        if lead:
            _output_path(args.output)
            _output_path(args.checkpoint, "--checkpoint")
        varies = [grid.parse_vary(v) for v in args.vary]
        if args.coordinator is not None:
            initialize(*distributed, timeout=args.timeout, pin=not args.no_pin)  # before JAX's backend starts
        case = check_case(args.case)
        header, rows = grid.run(case, varies, args.outputs, checkpoint=args.checkpoint if lead else None,
                                ordered=args.ordered, chunk_size=args.chunk, progress=lead)
    except CaseError as exc:
        _refuse(exc)
        return 2
    except ProcessLost as exc:
        print(f"morphjax: {exc}", file=sys.stderr)
        return 1
    if not lead:
        print(f"process {args.process_id} of {args.num_processes}: {len(rows)} points done; process 0 writes "
              f"{args.output}")
        return 0
    write_csv(args.output, header, rows)
    failed = sum(r[header.index("converged")] != "true" for r in rows)
    print(f"{len(rows)} points, {len(rows) - failed} converged{f', {failed} not' if failed else ''}: {args.output}")
    return 0


def main(argv=None):
    from morphjax.sweep import host_threads, requested_host_devices

    # this process's threads and XLA:CPU emitters, before JAX's backend starts (`morphjax.compiler`): forced
    # host devices (a sharded sweep) need an intra-op pool of host_threads (morphjax.sweep), else one thread
    devices = requested_host_devices()
    if devices > 1:
        os.environ.setdefault("NPROC", str(host_threads(devices)))
    compiler.one_thread()
    compiler.fast_compile()
    parser = argparse.ArgumentParser(prog="morphjax", description=__doc__)
    parser.add_argument("--no-cache", action="store_true",
                        help="do not use JAX's persistent compilation cache (default: on, in MORPHJAX_CACHE or "
                             "~/.cache/morphjax/jax; MORPHJAX_CACHE=off turns it off too)")
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("solve", help="solve a TOML case file")
    p.add_argument("case", help="case file (TOML)")
    p.add_argument("-o", "--output", help="write the result JSON here")
    p.add_argument("--sensitivities", nargs="+", metavar="INPUT", default=[],
                   help="case inputs (dotted paths such as flight.speed twist.0.angle segment.0.GJ); after a "
                        "lone --, the outputs (aero.CD root.bending_moment tip.displacement.2 ...): prints the "
                        "Jacobian table and adds it to the JSON")
    for name, option, text in FILES:
        p.add_argument(option, dest=name, metavar="FILE", help=f"write {text}")
    p.set_defaults(func=solve_command, outputs=[])
    p = sub.add_parser("sweep", help="a case over a grid of varied inputs, one CSV row per point")
    p.add_argument("case", help="case file (TOML)")
    p.add_argument("--vary", action="append", required=True, metavar="PATH=START:STOP:N|PATH=v1,v2,...",
                   help="a case input and its values (repeat: the grid of all combinations, the first slowest)")
    p.add_argument("--outputs", nargs="+", required=True, metavar="PATH",
                   help="result paths (aero.CD root.bending_moment tip.displacement.2 ...)")
    p.add_argument("-o", "--output", required=True, help="the CSV file")
    p.add_argument("--checkpoint", help="a .npz file: finished points are kept there and a rerun continues")
    p.add_argument("--ordered", action="store_true",
                   help="solve the points in order, each warm-started from an extrapolation of the points before it")
    p.add_argument("--chunk", type=int, default=32, metavar="N",
                   help="points per batch and per checkpoint save (default 32)")
    p.add_argument("--coordinator", metavar="HOST:PORT",
                   help="several processes (jax.distributed): process 0's address, reachable from every process")
    p.add_argument("--num-processes", type=int, metavar="N", help="the number of processes of the sweep")
    p.add_argument("--process-id", type=int, metavar="I", help="this process's id, 0 .. N-1 (0 writes the files)")
    p.add_argument("--timeout", type=float, default=300.0, metavar="S",
                   help="seconds to wait for every process to connect, and for a silent one before it is "
                        "declared dead (default 300)")
    p.add_argument("--no-pin", action="store_true",
                   help="with a localhost coordinator, leave the processes unpinned (default: each process keeps "
                        "its share of the cores, so that their thread pools do not contend)")
    p.set_defaults(func=sweep_command)
    p = sub.add_parser("check", help="check a TOML case file without solving it (exit 0 valid, 2 invalid)")
    p.add_argument("case", help="case file (TOML)")
    p.set_defaults(func=check_command)
    p = sub.add_parser("validate", help="run the reference cases, print the comparison, write plots")
    p.add_argument("-o", "--output", default="validation", help="output folder (default: validation)")
    p.set_defaults(func=validate_command)
    p = sub.add_parser("winglet", help="the ATR 42-300 morphing-winglet study (paper section 9)")
    p.add_argument("-o", "--output", default="winglet", help="output folder (default: winglet)")
    p.add_argument("--quick", action="store_true", help="5 flight points and a coarse mesh (for tests)")
    p.add_argument("--resume", action="store_true", help="continue an interrupted run from its checkpoint")
    p.set_defaults(func=winglet_command)
    argv = list(sys.argv[1:] if argv is None else argv)
    outputs = argv[argv.index("--") + 1:] if "--" in argv else []
    args = parser.parse_args(argv[:argv.index("--")] if "--" in argv else argv)
    if outputs:
        args.outputs = outputs
    if not args.no_cache:
        from morphjax import cache

        cache.enable()
    return args.func(args)


def run(argv=None):
    """`main` as the `morphjax` command: its exit status, with the process left at once (module docstring)."""
    code = main(argv)
    import jax

    if jax.distributed.is_initialized():
        sys.exit(code)
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(OSError, ValueError):  # a closed pipe or stream
            stream.flush()
    os._exit(code)


if __name__ == "__main__":
    run()
