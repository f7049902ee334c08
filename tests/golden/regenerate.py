"""Regenerate the golden references: ``make golden`` (or ``python -m tests.golden.regenerate [NAME ...]``)."""

import sys

from tests.golden.cases import CASES, REF_DIR, render, write_ref


def main(argv=None):
    names = set(argv if argv is not None else sys.argv[1:])
    for case in CASES:
        if names and case.name not in names:
            continue
        path = REF_DIR / f"{case.name}.exr"
        write_ref(path, render(case))
        print(f"wrote {path}")


if __name__ == "__main__":
    main()
