"""Where a benchmark's results go: ``<out>/<stem>.json`` (the numbers) and
``<out>/<stem>.md`` (the table, also printed)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any


def save(out: Path, stem: str, result: dict[str, Any], text: str) -> tuple[Path, Path]:
    """Write both files, print the table, and return their paths."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    js, md = out / f"{stem}.json", out / f"{stem}.md"
    js.write_text(json.dumps(result, indent=2, default=float))
    md.write_text(text + "\n")
    print(text)
    return js, md
