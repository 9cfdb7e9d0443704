"""Pre-registration 25's check: a run's metrics.csv against its earlier record, row by row but `wall_s`.

python docs/runs/pre25/check_rows.py NEW_RUN_DIR EARLIER_RECORD_DIR
"""

from __future__ import annotations

import csv
import sys
from pathlib import Path


def rows(run: Path) -> list[dict[str, str]]:
    with open(run / "metrics.csv", newline="") as f:
        return [{k: v for k, v in row.items() if k != "wall_s"} for row in csv.DictReader(f)]


def main(new: str, old: str) -> int:
    a, b = rows(Path(new)), rows(Path(old))
    n = min(len(a), len(b))
    first = next((i for i in range(n) if a[i] != b[i]), None)
    if first is None:
        print(f"{new}: the first {n} rows equal {old}'s (rows: {len(a)} new, {len(b)} old)")
        return 0
    diff = {k: (a[first][k], b[first].get(k)) for k in a[first] if a[first][k] != b[first].get(k)}
    print(f"{new}: row {first + 1} differs from {old}'s: {diff}")
    return 1


if __name__ == "__main__":
    sys.exit(main(*sys.argv[1:3]))
