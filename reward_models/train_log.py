"""The training log: ``train_log.csv`` rows plus, optionally, TensorBoard scalars."""

from __future__ import annotations

import csv
from pathlib import Path


class TrainLog:
    """CSV rows plus (optionally) TensorBoard scalars."""

    FIELDS = ("iteration", "loss", "seconds", "heldout_kendall_tau", "heldout_cycle_consistency")

    @staticmethod
    def files_in(log_dir: Path) -> list[Path]:
        """The files a run writes in ``log_dir`` that are there already."""
        if not log_dir.is_dir():
            return []
        csv_log = log_dir / "train_log.csv"
        return ([csv_log] if csv_log.exists() else []) + list(log_dir.glob("events.out.tfevents.*"))

    def __init__(self, log_dir: Path, tensorboard: bool):
        log_dir.mkdir(parents=True, exist_ok=True)
        # An earlier run's TensorBoard events beside this run's show as one tangled curve;
        # the config was validated, so replacing them was asked for.
        for earlier in self.files_in(log_dir):
            earlier.unlink()
        self._file = open(log_dir / "train_log.csv", "w", newline="")
        self._csv = csv.DictWriter(self._file, fieldnames=self.FIELDS)
        self._csv.writeheader()
        self._tb = None
        if tensorboard:
            from torch.utils.tensorboard import SummaryWriter

            self._tb = SummaryWriter(log_dir=str(log_dir))

    def log(self, row: dict) -> None:
        self._csv.writerow({k: row.get(k, "") for k in self.FIELDS})
        if self._tb is not None:
            for key in ("loss", "heldout_kendall_tau", "heldout_cycle_consistency"):
                if row.get(key) is not None:
                    self._tb.add_scalar(key.replace("heldout_", "heldout/"), row[key], row["iteration"])

    def close(self) -> None:
        self._file.close()
        if self._tb is not None:
            self._tb.close()
