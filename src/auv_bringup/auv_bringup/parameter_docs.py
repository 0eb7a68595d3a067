"""The parameter tables of ``docs/interfaces.md``, generated from the three nodes' schemas.

``python -m auv_bringup.parameter_docs [PAGE]`` rewrites the tables of PAGE (default: the
source tree's ``docs/interfaces.md``) in place; ``--check`` only says whether they are
current (exit 1 if not). ``tests/test_parameter_schema.py`` fails when they are not.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from auv_bringup.schemas import SCHEMAS as SCHEMAS
from auv_dynamics.parameter_schema import markdown_table, replace_table
from auv_ros.contract import CAGE_NODE

DEFAULT_PAGE = Path(__file__).resolve().parents[3] / "docs" / "interfaces.md"


def render(text: str) -> str:
    """``text`` with every node's generated table replaced by the schema's current one."""
    for node, specs in SCHEMAS.items():
        same_key = "`make_motion` (same key)" if node == CAGE_NODE else "–"
        text = replace_table(text, node, markdown_table(specs, same_key))
    return text


def main(argv: list[str] | None = None) -> int:
    """Rewrite (or ``--check``) the parameter tables of a Markdown page."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("page", nargs="?", type=Path, default=DEFAULT_PAGE)
    parser.add_argument(
        "--check", action="store_true", help="exit 1 if the tables are not current"
    )
    args = parser.parse_args(argv)
    text = args.page.read_text()
    current = render(text)
    if args.check:
        if current != text:
            print(
                f"{args.page}: parameter tables differ from the schemas (run python -m "
                "auv_bringup.parameter_docs)",
                file=sys.stderr,
            )
            return 1
        return 0
    if current != text:
        args.page.write_text(current)
        print(f"{args.page}: parameter tables rewritten")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
