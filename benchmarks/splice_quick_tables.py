"""Write Tables 4 and 11 of a ``baselines.tables --quick`` run into docs/BASELINES.md.

The region between ``<!-- quick-tables:begin -->`` and ``<!-- quick-tables:end -->`` of
"Quick tables output" is replaced by the ``| Model |`` blocks of Table 4 and Table 11 of the
run's ``tables.md`` and the VectorNav sentence with that run's figures, so the document
shows a run's output, not a hand copy.

Usage:
    python -m baselines.tables --root R --quick --out OUT
    python benchmarks/splice_quick_tables.py OUT/tables.md [--doc docs/BASELINES.md]
"""

from __future__ import annotations

import argparse
from pathlib import Path

BEGIN, END = "<!-- quick-tables:begin -->", "<!-- quick-tables:end -->"
KALMAN = "reference: causal Kalman over past GT labels [teacher-forced]"
LINEAR = (
    "reference: causal Kalman + linear model on the IMU window, fitted on train [teacher-forced]"
)


def model_block(text: str, title: str) -> str:
    """The ``| Model |`` table under the heading that starts with ``title``."""
    start = text.index("| Model |", text.index(title))
    end = text.find("\n\n", start)
    return text[start : len(text) if end < 0 else end].strip()


def row_cells(table: str, name: str) -> list[str]:
    """The D1-D3 cells of the row ``name``."""
    for line in table.splitlines():
        parts = [c.strip() for c in line.split("|")]
        if len(parts) > 4 and parts[1] == name:
            return parts[2:5]
    raise SystemExit(f"row {name!r} not in the table: is this a --quick tables.md?")


def region(tables_md: str) -> str:
    tb4 = model_block(tables_md, "### Table 4 (tb4)")
    tb11 = model_block(tables_md, "### Table 11 (tb11)")
    linear, kalman = row_cells(tb11, LINEAR), row_cells(tb11, KALMAN)
    return (
        f"{BEGIN}\n#### Table 4 (tb4): Models' Performance Metric (Δα reduction, Eq. 12)\n\n"
        f"{tb4}\n\n#### Table 11 (tb11): Δα Reduction On VectorNav IMU\n\n{tb11}\n\n"
        "On the VectorNav (cross-IMU) the linear row fitted on the Livox lowers the Kalman row\n"
        f"({' / '.join(linear)} vs {' / '.join(kalman)}): the motion-dependent error is the\n"
        "Livox's own scale and cross-axis error, which the VectorNav does not share, so it does\n"
        f"not transfer.\n{END}"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("tables_md", type=Path)
    parser.add_argument("--doc", type=Path, default=Path(__file__).parents[1] / "docs/BASELINES.md")
    args = parser.parse_args()
    doc = args.doc.read_text()
    if BEGIN not in doc or END not in doc:
        raise SystemExit(f"{args.doc}: markers {BEGIN} / {END} not found")
    head, rest = doc.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    tmp = args.doc.with_suffix(".md.tmp")
    tmp.write_text(head + region(args.tables_md.read_text()) + tail)
    tmp.replace(args.doc)
    print(f"wrote Tables 4 and 11 of {args.tables_md} into {args.doc}")


if __name__ == "__main__":
    main()
