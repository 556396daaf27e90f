"""A run's metrics: one JSON line per epoch in ``<run>/metrics.jsonl``, written and read in one place."""

from __future__ import annotations

import json
from pathlib import Path

__all__ = ["MetricsFile", "read_metrics"]


def read_metrics(path: str | Path) -> list[dict]:
    """The rows of a ``metrics.jsonl`` file, or of ``<path>/metrics.jsonl`` for a run folder; ``[]`` if absent.

    A line cut by a kill mid-write (the last one, normally) is skipped, as are blank lines.

    Examples:
        >>> import tempfile
        >>> folder = Path(tempfile.mkdtemp())
        >>> _ = (folder / "metrics.jsonl").write_text('{"epoch": 1}\\n{"epo')
        >>> read_metrics(folder)
        [{'epoch': 1}]
    """
    path = Path(path)
    if path.is_dir():
        path = path / "metrics.jsonl"
    if not path.exists():
        return []
    rows = []
    for line in path.read_text().splitlines():
        if not line.strip():
            continue
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError:  # a line cut by a kill mid-write
            continue
    return rows


class MetricsFile:
    """One JSON line of metrics per epoch in ``<run_dir>/metrics.jsonl`` (appended, so a resumed run continues it).

    Examples:
        >>> import tempfile
        >>> metrics = MetricsFile(Path(tempfile.mkdtemp()) / "metrics.jsonl")
        >>> for epoch in (1, 2, 3):
        ...     metrics.write({"epoch": epoch})
        >>> metrics.truncate_after(2)
        >>> [row["epoch"] for row in metrics.rows()]
        [1, 2]
    """

    def __init__(self, path: Path) -> None:
        self.path = Path(path)

    def write(self, row: dict) -> None:
        with self.path.open("a") as f:
            f.write(json.dumps(row) + "\n")

    def truncate_after(self, epoch: int) -> None:
        """Keep only the rows of epochs <= ``epoch`` (atomically): a resumed run rewrites what followed."""
        kept = [row for row in self.rows() if row.get("epoch", 0) <= epoch]
        tmp = self.path.with_name(self.path.name + ".tmp")
        tmp.write_text("".join(json.dumps(row) + "\n" for row in kept))
        tmp.replace(self.path)

    def rows(self) -> list[dict]:
        return read_metrics(self.path)
