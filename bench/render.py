"""The figures of README.md and docs/ rendered from their data.

A rendered block of a page sits between two markers, `<!-- rendered: NAME -->` and
`<!-- end: NAME -->`: a table, or one figure quoted in prose. Its renderer (in
bench/rendering/, one module per source of data) makes its text from the JSON that
measured it (under bench/results or studies/results; a JSON without the provenance that
bench/machine_info.write_report records is refused) or, for facts of the code such as the
tasks table, from the code itself.

    python bench/render.py           # rewrite every block (make docs)
    python bench/render.py --check   # write nothing; exit 1 naming each stale block

tests/test_docs.py runs the check, so a page that differs from what its data renders
fails the suite until the docs are rendered again.
"""

from __future__ import annotations

import argparse
import sys

import rendering  # noqa: F401  (registers every renderer)
from rendering.core import PAGES, ROOT, rendered


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--check", action="store_true", help="write nothing; exit 1 if stale")
    args = parser.parse_args()
    stale, refused = [], []
    for page in PAGES:
        text = page.read_text()
        new, changed, failed = rendered(text)
        stale += [f"{page.relative_to(ROOT)}: {name}" for name in changed]
        refused += [f"{page.relative_to(ROOT)}: {why}" for why in failed]
        if changed and not args.check:
            page.write_text(new)
    if stale:
        verb = "differ from their data" if args.check else "rendered again"
        print(f"{len(stale)} block(s) {verb}:\n  " + "\n  ".join(stale))
    if refused:
        print(f"{len(refused)} block(s) not rendered:\n  " + "\n  ".join(refused))
    if refused or (stale and args.check):
        sys.exit(1)


if __name__ == "__main__":
    main()
