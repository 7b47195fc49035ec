"""rsl-rl log writer that writes TensorBoard events and one CSV row per training iteration."""

from __future__ import annotations

import csv
import os
from pathlib import Path

from rsl_rl.utils.log_writer import LogWriter


class CsvTensorboardWriter(LogWriter):
    """TensorBoard ``SummaryWriter`` plus ``metrics.csv`` (columns grow as new tags appear; rows per iteration).

    ``extra`` holds columns the trainer adds to every row (e.g. the curriculum stage, env steps so far).
    """

    latest: dict[str, float] = {}
    default_extra: dict[str, float] = {}

    def __init__(self, log_dir: str, flush_secs: int = 10) -> None:
        from torch.utils.tensorboard import SummaryWriter

        self.log_dir = Path(log_dir)
        self.tb = SummaryWriter(log_dir=log_dir, flush_secs=flush_secs)
        self.csv_path = self.log_dir / "metrics.csv"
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
        existing: list[dict] = []
        fields = list(row)
        if self.csv_path.exists():
            with open(self.csv_path, newline="") as f:
                reader = csv.DictReader(f)
                existing = list(reader)
                fields = list(dict.fromkeys(list(reader.fieldnames or []) + fields))
        if existing and list(existing[0].keys()) == fields:
            with open(self.csv_path, "a", newline="") as f:
                csv.DictWriter(f, fieldnames=fields).writerow(row)
        else:  # new columns: rewrite with the union header
            tmp = self.csv_path.with_suffix(".tmp")
            with open(tmp, "w", newline="") as f:
                w = csv.DictWriter(f, fieldnames=fields)
                w.writeheader()
                for r in existing:
                    w.writerow(r)
                w.writerow(row)
            os.replace(tmp, self.csv_path)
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
