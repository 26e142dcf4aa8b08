"""The shared table format of the benchmarks."""

from __future__ import annotations

import json
import platform
import sys
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

RESULTS_DIR = Path(__file__).resolve().parent / "results"


@dataclass(frozen=True)
class Row:
    benchmark: str
    measures: str
    value: float
    unit: str


def format_table(rows: Sequence[Row]) -> str:
    headers = ("benchmark", "measures", "value", "unit")
    cells = [(r.benchmark, r.measures, f"{r.value:.6g}", r.unit) for r in rows]
    widths = [max(len(h), *(len(c[i]) for c in cells)) for i, h in enumerate(headers)]
    line = "  ".join(f"{{:<{w}}}" for w in widths)
    out = [line.format(*headers), line.format(*("-" * w for w in widths))]
    out += [line.format(*c) for c in cells]
    return "\n".join(out)


def write_json(rows: Sequence[Row], name: str) -> Path:
    RESULTS_DIR.mkdir(exist_ok=True)
    path = RESULTS_DIR / f"{name}.json"
    payload = {
        "python": sys.version.split()[0],
        "machine": platform.machine(),
        "rows": [asdict(r) for r in rows],
    }
    path.write_text(json.dumps(payload, indent=2) + "\n", encoding="utf-8")
    return path


def report(rows: Sequence[Row], name: str) -> None:
    print(format_table(rows))
    print(f"\nresults written to {write_json(rows, name)}")
