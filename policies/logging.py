"""rsl-rl log writer that writes TensorBoard events and one CSV row per training iteration; CSV helpers for resuming."""

from __future__ import annotations

import csv
import io
from pathlib import Path

from rsl_rl.utils.log_writer import LogWriter

from infra.files import atomic_write_text


def _iteration(row: dict) -> int | None:
    try:
        return int(float(row.get("iteration") or "nan"))
    except (TypeError, ValueError):
        return None


def read_metrics(csv_path: Path) -> tuple[list[str], list[dict]]:
    """Header and rows of a ``metrics.csv``; rows without a readable iteration or with missing/extra cells (a line
    cut short by a kill) are left out. A missing file gives no rows."""
    csv_path = Path(csv_path)
    if not csv_path.exists():
        return [], []
    with open(csv_path, newline="", errors="replace") as f:
        reader = csv.DictReader(f, restkey="_extra")
        rows = [r for r in reader if _iteration(r) is not None and None not in r.values() and "_extra" not in r]
        return list(reader.fieldnames or []), rows


def metric_rows(csv_path: Path, first_iteration: int = 0) -> list[dict]:
    """The readable rows of iteration ≥ ``first_iteration``."""
    return [r for r in read_metrics(csv_path)[1] if _iteration(r) >= first_iteration]


def column_mean(rows: list[dict], key: str) -> float | None:
    """Mean of a metrics column over ``rows`` (empty cells skipped), or None when no row has a value."""
    vals = [float(r[key]) for r in rows if r.get(key) not in (None, "")]
    return sum(vals) / len(vals) if vals else None


def _csv_text(fields: list[str], rows: list[dict]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=fields, extrasaction="ignore")
    w.writeheader()
    w.writerows(rows)
    return buf.getvalue()


def truncate_metrics(csv_path: Path, iterations_done: int) -> int:
    """Keep the rows of the first ``iterations_done`` iterations (0 … iterations_done − 1), drop later and
    unreadable ones (a resumed run repeats the iterations after its checkpoint). Returns the rows dropped."""
    csv_path = Path(csv_path)
    if not csv_path.exists():
        return 0
    with open(csv_path, newline="", errors="replace") as f:
        total = max(0, sum(1 for _ in csv.reader(f)) - 1)
    fields, rows = read_metrics(csv_path)
    keep = [r for r in rows if _iteration(r) < iterations_done]
    if len(keep) != total:
        atomic_write_text(csv_path, _csv_text(fields, keep))
    return total - len(keep)


class CsvTensorboardWriter(LogWriter):
    """TensorBoard ``SummaryWriter`` plus ``metrics.csv`` (columns grow as new tags appear; rows per iteration;
    the file is rewritten atomically with every row).

    ``extra`` holds columns the trainer adds to every row (e.g. the curriculum stage, env steps so far).
    """

    latest: dict[str, float] = {}
    default_extra: dict[str, float] = {}

    def __init__(self, log_dir: str, flush_secs: int = 10) -> None:
        from torch.utils.tensorboard import SummaryWriter

        self.log_dir = Path(log_dir)
        self.tb = SummaryWriter(log_dir=log_dir, flush_secs=flush_secs)
        self.csv_path = self.log_dir / "metrics.csv"
        self._fields, self._rows = read_metrics(self.csv_path)
        self._row: dict[str, float] = {}
        self._step: int | None = None
        self.extra: dict[str, float] = dict(CsvTensorboardWriter.default_extra)

    def add_scalar(self, tag: str, scalar_value: float, global_step: int) -> None:
        self.tb.add_scalar(tag, scalar_value, global_step)
        if tag.endswith("/time"):  # rsl-rl also logs some values against wall-clock seconds: not a CSV row
            return
        if self._step is not None and global_step != self._step:
            self._flush_row()
        self._step = global_step
        self._row[tag.lstrip("/")] = float(scalar_value)

    def _flush_row(self) -> None:
        if self._step is None:
            return
        row = {"iteration": self._step, **self.extra, **self._row}
        if "env_steps_per_iteration" in self.extra:
            row["env_steps"] = (self._step + 1) * self.extra["env_steps_per_iteration"]
        CsvTensorboardWriter.latest = dict(row)
        self._fields = list(dict.fromkeys(self._fields + list(row)))
        self._rows.append(row)
        atomic_write_text(self.csv_path, _csv_text(self._fields, self._rows))
        self._row = {}

    def stop(self) -> None:
        self._flush_row()
        self._step = None
        self.tb.flush()
        self.tb.close()

    def flush(self) -> None:
        self.tb.flush()

    def close(self) -> None:
        self.stop()
