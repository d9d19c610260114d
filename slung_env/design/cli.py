"""The ``slung-size`` command line (``python -m slung_env.design --help``).

SI units: N, m, kg, m/s^2 (the options say which).
"""

from __future__ import annotations

import argparse
import csv
import math
from typing import Sequence

from ..params import G, PAPER_DIMS
from ._numbers import _ceil_to, _check_number
from .layouts import LAYOUTS
from .plots import plot_sizing
from .sizing import SizingResult, size_swarm


def _table_header(tilt: bool = False) -> str:
    return (f"{'T (N)':>9} {'r_q (m)':>8} {'n0':>5} {'ns':>5} {'n':>5}  {'scenario':<10} "
            + (f"{'tilt (deg)':>10} {'margin (N)':>10} " if tilt else "")
            + f"{'max r (m)':>10} {'min T (N)':>10} {'min T ok (N)':>12}  engine out")


def _table_row(r: SizingResult, tilt: bool = False) -> str:
    def fmt(x, spec):  # "-" for None, right-aligned like the numbers
        width = int(spec.split(".")[0].rstrip("df") or 0)
        return f"{'-':>{width}}" if x is None else format(x, spec)

    if r.engine_out is None:
        eo = "-"
    elif math.isinf(r.engine_out.min_thrust):
        eo = "never"
    else:
        need = f"{_ceil_to(r.engine_out.min_thrust, 2):.2f} N"
        eo = f"survives (>= {need})" if r.engine_out.survives else f"fails (needs {need})"
    ok = "-" if r.min_thrust_ok is None else f"{_ceil_to(r.min_thrust_ok, 4):.4f}"
    tilted = (f"{r.link_tilt_deg:10.4f} {fmt(r.thrust_margin, '10.4f')} " if tilt else "")
    return (f"{r.thrust:9.4g} {r.quad_radius:8.4g} {fmt(r.n_min, '5d')} "
            f"{fmt(r.n_safety, '5d')} {r.n:5d}  {r.scenario:<10} {tilted}"
            f"{fmt(r.max_radius, '10.6f')} "
            f"{fmt(r.min_thrust, '10.2f')} {ok:>12}  {eo}")


#: The optional header row of a ``--table`` CSV: its two cells start with these words.
_TABLE_HEADER = ("thrust", "radius")


def _is_header(rec: list[str]) -> bool:
    """Whether ``rec`` names the two columns (``thrust...``, ``radius...``, any case)."""
    return len(rec) == 2 and all(c.lower().startswith(w) for c, w in zip(rec, _TABLE_HEADER))


def _csv_row(path: str, line: int, rec: list[str]) -> tuple[float, float, int]:
    """(thrust, radius, line) of one CSV record: exactly two numbers, else ``ValueError``
    naming ``path:line`` (their ranges are ``size_swarm``'s, checked per row)."""
    try:
        if len(rec) != 2:
            raise ValueError
        return float(rec[0]), float(rec[1]), line
    except ValueError:
        raise ValueError(f"{path}:{line}: expected two numbers 'thrust (N), radius (m)', got "
                         f"{','.join(rec)!r}") from None


def _read_table(path: str) -> list[tuple[float, float, int]]:
    """(thrust, radius, line) rows of a CSV: two numbers a row; '#' comments, blank lines
    and, before the first row, a header naming the columns (``thrust, radius``) allowed.
    Any other row is refused (``ValueError``) with its line."""
    rows = []
    with open(path, newline="") as fh:
        for line, rec in enumerate(csv.reader(fh), start=1):
            rec = [c.strip() for c in rec]
            if not any(rec) or rec[0].startswith("#"):
                continue
            if not rows and _is_header(rec):
                continue
            rows.append(_csv_row(path, line, rec))
    if not rows:
        raise ValueError(f"{path}: no (thrust, radius) rows")
    return rows


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="slung-size",
        description="How many quadrotors lift a slung rigid payload? The seed paper's sizing "
                    "rules (Lee, Sreenath & Kumar 2013, Sec. IV) made exact, with the least "
                    "thrust for 'ok' and an engine-out check. SI units: N, m, kg.")
    p.add_argument("--thrust", type=float, metavar="N",
                   help="thrust capability of ONE quad (N, its maximum total thrust)")
    p.add_argument("--radius", type=float, metavar="M",
                   help="quad radius, centre to propeller tip (m); d_safe = 3 x radius")
    q = p.add_mutually_exclusive_group(required=True)
    q.add_argument("--quad-mass", type=float, metavar="KG", help="mass of one quad (kg)")
    q.add_argument("--quad-weight", type=float, metavar="N", help="weight of one quad (N)")
    q = p.add_mutually_exclusive_group(required=True)
    q.add_argument("--payload-mass", type=float, metavar="KG", help="payload mass (kg)")
    q.add_argument("--payload-weight", type=float, metavar="N", help="payload weight (N)")
    p.add_argument("--dims", type=float, nargs=3, default=list(PAPER_DIMS),
                   metavar=("W", "H", "Z"),
                   help="payload box x, y, z sizes (m); default %(default)s")
    p.add_argument("--safety-factor", type=float, default=1.2, metavar="SF",
                   help="safety factor >= 1 (dimensionless); default %(default)s")
    p.add_argument("--layout", choices=LAYOUTS, default="paper",
                   help="attachment layout; default %(default)s")
    p.add_argument("--g", type=float, default=G, metavar="G",
                   help="gravity (m/s^2), turns masses into weights; default %(default)s")
    p.add_argument("--max-tilt", type=float, default=0.0, metavar="DEG",
                   help="largest outward link tilt (degrees, in [0, 90)) the sizing may use "
                        "when the vertical layout is too tight; default %(default)s (vertical "
                        "links only, the paper's algorithm)")
    p.add_argument("--link-length", type=float, default=1.0, metavar="M",
                   help="link length (m): spreads the quads with --max-tilt, and the --plot "
                        "3D view; default %(default)s")
    p.add_argument("--plot", metavar="FILE",
                   help="save the layout figure (PNG) for the single --thrust/--radius case")
    p.add_argument("--table", metavar="CSV",
                   help="CSV of 'thrust (N), radius (m)' rows, two numbers each ('#' "
                        "lines and a first row 'thrust,radius' allowed): print a "
                        "paper-style table instead of a single case")
    return p


#: ``size_swarm`` argument -> the command-line option that sets it (for error messages).
_OPTION = {"thrust": "--thrust", "quad_radius": "--radius", "quad_weight": "--quad-weight",
           "payload_weight": "--payload-weight", "dims": "--dims",
           "safety_factor": "--safety-factor", "layout": "--layout", "g": "--g",
           "l": "--link-length", "link_length": "--link-length", "max_tilt_deg": "--max-tilt"}


def _cli_message(exc: Exception) -> str:
    """The error text with the Python argument name replaced by its option."""
    text = str(exc)
    head, sep, rest = text.partition(" must ")
    where, _, name = head.rpartition(": ")
    if sep and name in _OPTION:
        return f"{where}: {_OPTION[name]} must {rest}" if where else f"{_OPTION[name]} must {rest}"
    return text


def main(argv: Sequence[str] | None = None) -> int:
    """``slung-size``: print the sizing table, the recommendation and the engine-out verdict.

    Exit code 0 with an answer (feasible or not); argparse's 2 with a message on bad input.
    """
    parser = _parser()
    a = parser.parse_args(argv)
    if a.table is None and (a.thrust is None or a.radius is None):
        parser.error("--thrust and --radius are required (or give --table CSV)")
    if a.table is not None and (a.thrust is not None or a.radius is not None or a.plot):
        parser.error("--table replaces --thrust/--radius/--plot; give one or the other")
    try:
        g = _check_number("--g", a.g, "m/s^2")
        w = (a.quad_weight if a.quad_mass is None
             else _check_number("--quad-mass", a.quad_mass, "kg") * g)
        P = (a.payload_weight if a.payload_mass is None
             else _check_number("--payload-mass", a.payload_mass, "kg") * g)
        common = dict(quad_weight=w, payload_weight=P, dims=a.dims,
                      safety_factor=a.safety_factor, layout=a.layout, g=g,
                      max_tilt_deg=a.max_tilt, link_length=a.link_length)
        tilt = a.max_tilt != 0.0
        if a.table is not None:
            rows = _read_table(a.table)
            results = []
            for T, r, line in rows:
                try:
                    results.append(size_swarm(T, r, **common))
                except ValueError as exc:
                    raise ValueError(f"{a.table}:{line}: {exc}") from None
            print(f"Swarm sizing table: P = {P:.4f} N, w = {w:.4f} N, payload "
                  f"{' x '.join(f'{d:g}' for d in a.dims)} m, SF = {a.safety_factor:g}, "
                  f"layout '{a.layout}'"
                  + (f", links tilted up to {a.max_tilt:g} deg (l = {a.link_length:g} m)"
                     if tilt else ""))
            print(_table_header(tilt))
            for res in results:
                print(_table_row(res, tilt))
            return 0
        res = size_swarm(a.thrust, a.radius, **common)
        if a.plot:
            plot_sizing(res, a.plot, a.link_length)
    except (ValueError, OSError) as exc:
        parser.error(_cli_message(exc))
    print("Swarm sizing (seed paper Sec. IV, exact)")
    print(res.table())
    print()
    print(res.message)
    if a.plot:
        print(f"\nfigure: {a.plot}")
    return 0
