"""The table a sweep returns (``SweepResult``) and its column names.

``FIGURE_COLUMNS`` are the figures of one trajectory (``_sweep_chunks._point_figures`` computes
them), ``STATUS_COLUMNS`` the solver's status per point; ``SweepResult`` holds the table with the
swept values and writes it (CSV, Parquet).  ``sweep`` itself is in ``_sweep.py``.
"""

from __future__ import annotations

import io
from typing import Any, ClassVar

import diffrax
import numpy as np

HARMONICS = (1, 2, 3)

FIGURE_COLUMNS = (
    "flywheel_frequency_Hz",
    "fluctuation_amplitude_deg_s",
    "fluctuation_std_deg_s",
    *(f"harmonic_{h}x_deg_s" for h in HARMONICS),
    "k_phi_mean_N_m_per_rad",
    "k_phi_amplitude_N_m_per_rad",
    "phi_transient_length_s",
)
STATUS_COLUMNS = ("ok", "result", "num_steps", "num_rejected_steps")


def _status_message(code: int) -> str:
    try:
        return str(diffrax.RESULTS._index_to_message[int(code)]) or "successful"
    except (AttributeError, KeyError, IndexError, TypeError):  # private diffrax table; be tolerant
        return f"diffrax result code {int(code)}"


class SweepResult:
    """The figures of a sweep, one row per point, in the order of the values given.

    ``table``: column name -> numpy array (units in the names).  Columns: ``point`` (index), the
    swept values (``flywheel_speed_rpm`` or ``<dotted name>_<unit>``, e.g.
    ``friction.sigma0_N_per_rad``), ``ok``, ``result`` (diffrax status code, 0 = successful),
    ``num_steps`` and ``num_rejected_steps`` (solver steps), then the figures ``FIGURE_COLUMNS``
    (NaN where ``ok`` is False).  ``names``: the swept names (dotted for parameters);
    ``value_columns``: their columns.

    Args:
        table: column name -> numpy array, one entry per point.
        names: the swept names.
        value_columns: their columns of ``table``.
        info: what the sweep recorded (time grid, model, chunk size, devices, solver, tolerances, engine).
    """

    figure_columns: ClassVar[tuple[str, ...]] = FIGURE_COLUMNS  # the figure columns of every table

    def __init__(
        self,
        table: dict[str, np.ndarray],
        names: tuple[str, ...],
        value_columns: tuple[str, ...],
        info: dict[str, Any] | None = None,
    ):
        self.table = table
        self.names = names
        self.value_columns = value_columns
        self.info = dict(info or {})

    def __len__(self) -> int:
        return int(self.table["point"].shape[0])

    def __repr__(self) -> str:
        return f"SweepResult({len(self)} points over {', '.join(self.names)}; {self.failed.size} failed)"

    @property
    def ok(self) -> np.ndarray:
        return self.table["ok"]

    @property
    def failed(self) -> np.ndarray:
        """Indices of the points whose solve failed (kept in the table with NaN figures)."""
        return np.flatnonzero(~self.table["ok"])

    def message(self, i: int) -> str:
        """Why point ``i`` failed (or ``"successful"``)."""
        if bool(self.table["ok"][i]):
            return "successful"
        code = int(self.table["result"][i])
        if code == 0:
            return "the state became non-finite (NaN/inf) or the parameters are out of range"
        return _status_message(code)

    def point_values(self, i: int) -> dict[str, float]:
        return {c: float(self.table[c][i]) for c in self.value_columns}

    def describe_failures(self, limit: int = 20) -> str:
        """One line per failed point (at most ``limit``), or an empty string."""
        idx = self.failed
        if idx.size == 0:
            return ""
        lines = [f"{idx.size} of {len(self)} points failed:"]
        for i in idx[:limit]:
            vals = ", ".join(f"{k}={v:.6g}" for k, v in self.point_values(int(i)).items())
            lines.append(f"  point {int(i)} ({vals}): result {int(self.table['result'][i])}: {self.message(int(i))}")
        if idx.size > limit:
            lines.append(f"  ... and {idx.size - limit} more (see the ok/result columns)")
        return "\n".join(lines)

    def to_csv(self, path) -> None:
        """Write the table as CSV (header with units; ok as 0/1; floats round-trip), atomically."""
        from ._io import atomic_write_text

        names = list(self.table)
        cols = []
        for n in names:
            a = np.asarray(self.table[n])
            if a.dtype == bool or np.issubdtype(a.dtype, np.integer):
                cols.append([str(int(v)) for v in a])
            else:
                cols.append([repr(float(v)) if np.isfinite(v) else str(float(v)) for v in a])
        buf = io.StringIO()
        buf.write(",".join(names) + "\n")
        for row in zip(*cols):
            buf.write(",".join(row) + "\n")
        atomic_write_text(path, buf.getvalue())

    def to_dataframe(self):
        try:
            import pandas as pd  # pyright: ignore[reportMissingImports]  (optional)
        except ImportError:
            raise ImportError(
                "SweepResult.to_dataframe/to_parquet need pandas (and pyarrow for parquet): "
                "pip install pandas pyarrow; or use SweepResult.to_csv / .table"
            ) from None
        return pd.DataFrame({k: np.asarray(v) for k, v in self.table.items()})

    def to_parquet(self, path) -> None:
        """Write the table as Parquet (atomically); needs pandas and pyarrow."""
        try:
            import pandas  # noqa: F401  # pyright: ignore[reportMissingImports]
            import pyarrow  # noqa: F401  # pyright: ignore[reportMissingImports]
        except ImportError:
            raise ImportError(
                "SweepResult.to_parquet needs pandas and pyarrow, which are not installed: "
                "pip install pandas pyarrow; or use SweepResult.to_csv"
            ) from None
        from ._io import atomic_write_bytes

        buf = io.BytesIO()
        self.to_dataframe().to_parquet(buf, engine="pyarrow", index=False)
        atomic_write_bytes(path, buf.getvalue())


__all__ = ["SweepResult", "FIGURE_COLUMNS", "STATUS_COLUMNS", "HARMONICS"]
