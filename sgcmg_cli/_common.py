"""What the ``sgcmg`` commands share: the error type for bad command-line input, CSV and figure
writers (atomic: a reader never sees half a file), the parameter-file loader."""

from __future__ import annotations

import io
import os
from collections.abc import Mapping

import numpy as np
from numpy.typing import ArrayLike


class UsageError(ValueError):
    """A command-line value that cannot be used; the message names the option and the fix."""


def write_csv(path: str, columns: Mapping[str, ArrayLike]) -> None:
    from sgcmg_jax import atomic_write_text

    names = list(columns)
    data = np.column_stack([np.asarray(columns[n], dtype=np.float64) for n in names])
    buf = io.StringIO()
    buf.write(",".join(names) + "\n")
    np.savetxt(buf, data, delimiter=",", fmt="%.17g")
    atomic_write_text(path, buf.getvalue())
    print(f"wrote {path} ({data.shape[0]} rows)")


def savefig(fig, path: str) -> None:
    from sgcmg_jax import atomic_write_bytes

    buf = io.BytesIO()
    fig.savefig(buf, format=os.path.splitext(path)[1].lstrip(".") or "png", dpi=120, bbox_inches="tight")
    atomic_write_bytes(path, buf.getvalue())
    print(f"wrote {path}")


def load_params(path: str | None):
    import sgcmg_jax as sj

    return sj.paper_params() if path is None else sj.load_params(path)


def pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt
