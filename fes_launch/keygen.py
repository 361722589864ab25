"""``fes-keygen PATH``: write a new per-run key file (``fes_msgs_py.auth``: 64 hex, mode 0600).

For nodes run alone (their parameter ``auth_key_file``); ``fes-launch`` makes its own key in
the run directory.  Never overwrites: an existing PATH is refused.

Exit codes: 0 written; 2 PATH exists or cannot be created (one line on stderr).
"""
from __future__ import annotations

import argparse
import sys

from fes_msgs_py.auth import new_key_file

PROG = "fes-keygen"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog=PROG, description=__doc__.split("\n\n")[0])
    ap.add_argument("path", metavar="PATH", help="the key file to create (must not exist)")
    args = ap.parse_args(argv)
    try:
        path = new_key_file(args.path)
    except FileExistsError:
        print(f"{PROG}: error: {args.path}: exists (a key file is never overwritten)", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"{PROG}: error: {args.path}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    print(f"{PROG}: wrote {path} (mode 0600)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
