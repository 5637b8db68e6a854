"""``python -m learned.play``: play an exported profile on the board, over its serial line.

Usage::

    python -m learned.play --port PORT [--table RUN/export]
        (--profile I | --target OMEGA T | --land RANGE_M T_ARRIVAL_S | --list)
        [--dry-run] [--timeout S] [--boot-wait S]

Before playing, the board is asked what it holds (``?``) and must hold the table of ``--table``
(default ``out/pipeline/export``, the main job's table): the same model hash, profile and knot
counts and the same CRC-16, which the board computes over its own flash at boot
(:meth:`learned.deploy.board.Board.check`). Then

* ``--profile I`` plays profile ``I`` (``p I``);
* ``--target OMEGA T`` plays the profile whose target is nearest to ``OMEGA`` [rad/s] at ``T`` [s]
  (``n``: the board picks it by its own integer metric, 1 rad/s weighing as 1 ms; the host predicts
  the same index and checks the board's choice);
* ``--land RANGE_M T_ARRIVAL_S`` (a landing-keyed table, ``learned.export --land-grid``) plays the
  profile whose landing target is nearest to the ball landing ``RANGE_M`` [m] from the knee at
  ``T_ARRIVAL_S`` [s] after the command start (``L <range_mm> <t_10us>``: the board picks it, 1 cm
  weighing as 1 ms; the host predicts the same index and checks the board's choice);
* ``--list`` prints the board's table (its profiles, targets and predicted launches) and plays nothing.

It prints what the board acknowledged (``play I`` ... ``done I``) and the profile's target and
predicted launch. ``--dry-run`` opens no port: it checks the table and prints the command it would
send. Opening an Uno's port resets it; ``--boot-wait`` (default 2 s) waits for its bootloader.

A wrong port, no reply within ``--timeout`` (default 2 s), a board holding another table, or an
``err`` reply exits with status 2 and one line on stderr (``error: ...``).
"""

from __future__ import annotations

from typing import Optional, Sequence

from sysid._cli import ArgumentParser, parse_count, parse_float, run_cli
from sysid._errors import InputError

__all__ = ["main"]

PROG = "python -m learned.play"
DEFAULT_TABLE = "out/pipeline/export"


def build_parser() -> ArgumentParser:
    ap = ArgumentParser(prog=PROG, description="Play an exported launch profile on the board over serial.")
    ap.add_argument("--port", required=True, metavar="PORT", help="serial port of the board, e.g. /dev/ttyACM0")
    ap.add_argument("--table", default=DEFAULT_TABLE, metavar="DIR",
                    help=f"export folder with profiles.h and profiles.json (default {DEFAULT_TABLE})")
    what = ap.add_mutually_exclusive_group(required=True)
    what.add_argument("--profile", metavar="I", help="play profile I of the table")
    what.add_argument("--target", nargs=2, metavar=("OMEGA", "T"),
                      help="play the profile nearest to OMEGA [rad/s] at T [s]")
    what.add_argument("--land", nargs=2, metavar=("RANGE_M", "T_ARRIVAL_S"),
                      help="landing-keyed table: play the profile nearest to the ball landing RANGE_M [m] away at "
                           "T_ARRIVAL_S [s]")
    what.add_argument("--list", action="store_true", help="print the table's profiles; play nothing")
    ap.add_argument("--dry-run", action="store_true", help="open no port: check the table, print the command")
    ap.add_argument("--timeout", default="2", metavar="S", help="seconds to wait for each reply (default 2)")
    ap.add_argument("--boot-wait", default="2", metavar="S",
                    help="seconds to wait after opening the port (the Uno resets; default 2)")
    return ap


def main(argv: Optional[Sequence[str]] = None) -> int:
    args = build_parser().parse_args(argv)
    from learned._paths import resolve_path
    from learned.deploy.board import (Board, BoardError, ExportedTable, expected_index, expected_landing_index,
                                      landing_units, target_units)

    timeout = parse_float(args.timeout, "--timeout")
    boot = parse_float(args.boot_wait, "--boot-wait")
    if not 0 < timeout <= 60:
        raise InputError(f"--timeout must be in (0, 60] s, got {args.timeout!r}")
    if not 0 <= boot <= 60:
        raise InputError(f"--boot-wait must be in [0, 60] s, got {args.boot_wait!r}")
    exported = ExportedTable.load(resolve_path(args.table))
    n = exported.table.n_profiles
    index = None
    if args.profile is not None:
        index = parse_count(args.profile, "--profile", lo=0, hi=n - 1)
        command = f"p {index}"
    elif args.target is not None:
        omega, t = parse_float(args.target[0], "--target OMEGA"), parse_float(args.target[1], "--target T")
        index = expected_index(exported, omega, t)
        w, tt = target_units(omega, t)
        command = f"n {w} {tt}"
    elif args.land is not None:
        rng, ta = parse_float(args.land[0], "--land RANGE_M"), parse_float(args.land[1], "--land T_ARRIVAL_S")
        if exported.table.key != "landing":
            raise InputError(f"--land: the table {exported.folder / 'profiles.h'} is keyed by launch targets "
                             "(export it with --land-grid, or use --target)")
        index = expected_landing_index(exported, rng, ta)
        r_mm, t10 = landing_units(rng, ta)
        command = f"L {r_mm} {t10}"
    else:
        command = "?"

    if args.list:
        print(f"table {exported.folder}: {n} profiles x {exported.table.n_knots} knots, model hash "
              f"{exported.table.model_hash}, crc16 {exported.crc16:04x}, keyed by {exported.table.key} targets")
        for i in range(n):
            print("  " + exported.describe(i))
    if args.dry_run:
        print(f"dry run: would check the board holds {exported.folder / 'profiles.h'} (crc16 {exported.crc16:04x}) "
              f"and send {command!r}" + (f" ({exported.describe(index)})" if index is not None else ""))
        return 0

    with Board.open(args.port, timeout=timeout, boot_s=boot) as board:
        info = board.check(exported)
        print(f"board on {args.port}: {info.n_profiles} profiles x {info.n_knots} knots, model hash {info.model_hash}, "
              f"table crc {info.table_crc:04x} (matches {exported.folder / 'profiles.h'}), keyed by "
              f"{info.key or 'launch'} targets")
        if args.list:
            return 0
        if args.profile is not None:
            ack = board.play(index)
        elif args.land is not None:
            ack = board.play_landing(rng, ta)
            if ack.index != index:
                raise BoardError(f"{args.port}: the board played profile {ack.index}, the host expected {index}")
        else:
            ack = board.play_nearest(omega, t)
            if ack.index != index:
                raise BoardError(f"{args.port}: the board played profile {ack.index}, the host expected {index}")
        for line in ack.lines:
            print(f"board: {line}")
        print(exported.describe(ack.index))
    return 0


if __name__ == "__main__":
    run_cli(main)
