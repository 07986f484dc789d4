"""``dialcal export --robot R.yaml --format urdf|mdh|dh|json --out FILE [--overwrite]``:
a nominal or calibrated robot YAML as a URDF, a modified (Craig) or standard D-H table,
or JSON for other programs (:mod:`calib.export` holds the formats and the conversions).

The output is written atomically. Refused in one line, exit 2, before anything is
written: an unknown format, a robot file that is missing or does not load, an ``--out``
that is a directory, the robot file itself, or an existing file without
``--overwrite``. A folder that cannot be written in is one line too, exit 2.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from calib.errors import DataError
from rig.output import check_out, write_out

#: the formats of ``--format`` (the keys of :data:`calib.export.FORMATS`; listed here so
#: that building the parser imports no export code)
FORMAT_NAMES = ("urdf", "mdh", "dh", "json")


def run_export(robot_path: str | Path, fmt: str, out: str | Path, *,
               overwrite: bool = False) -> Path:
    """``dialcal export``: load the robot YAML, write it to ``out`` in format ``fmt``;
    return the path written. Bad input is a DialcalError (see the module)."""
    from calib.export import export_text
    from calib.robot import load_robot

    if fmt not in FORMAT_NAMES:
        raise DataError(f"--format {fmt!r}: expected one of {', '.join(FORMAT_NAMES)}")
    check_out(out, {"--robot": robot_path}, overwrite, what=fmt.upper(), new_folder=False)
    robot = load_robot(robot_path)
    write_out(out, export_text(robot, fmt))
    return Path(out)


def cmd_export(args: argparse.Namespace) -> int:
    """The ``export`` subcommand."""
    path = run_export(args.robot, args.format, args.out, overwrite=args.overwrite)
    print(f"wrote {args.format} of {args.robot} to {path}")
    return 0


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Register ``dialcal export``."""
    e = sub.add_parser("export", help="the robot model as URDF, modified or standard D-H "
                       "table, or JSON, for other programs")
    e.add_argument("--robot", required=True, help="robot YAML, nominal or calibrated")
    e.add_argument("--format", required=True, choices=FORMAT_NAMES,
                   help="urdf, mdh (modified Craig D-H table), dh (standard D-H table), "
                   "json")
    e.add_argument("--out", required=True, help="the file to write")
    e.add_argument("--overwrite", action="store_true",
                   help="replace an existing --out (atomically)")
    e.set_defaults(func=cmd_export)
