"""Writes the docs pages that are made from code: ``python docs/generate.py`` (``--check`` fails when one is stale)."""

import argparse
import pathlib
import sys

from sb3_dyna.settings import migration_markdown, settings_markdown

HERE = pathlib.Path(__file__).parent
sys.path.insert(0, str(HERE.parent / "benchmarks"))  # the benchmark methods are declared there, beside their scripts
from methods import methods_markdown  # noqa: E402

PAGES = {"settings.md": settings_markdown, "migration.md": migration_markdown, "methods.md": methods_markdown}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--check", action="store_true", help="compare instead of writing; exit 1 when a page is stale")
    args = parser.parse_args()
    stale = []
    for name, make in PAGES.items():
        path, text = HERE / name, make()
        if args.check:
            if not path.exists() or path.read_text() != text:
                stale.append(name)
        else:
            path.write_text(text)
    if stale:
        sys.exit(f"stale generated docs: {stale}; run python docs/generate.py")


if __name__ == "__main__":
    main()
