"""The `alda` command: `alda train`, `alda eval`, `alda bench`, `alda envs ...`."""

from __future__ import annotations

import argparse
import sys

from alda.errors import AldaError


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="alda", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    from alda.envs.cli import add_envs_parser

    add_envs_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except AldaError as exc:
        print(f"alda: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
