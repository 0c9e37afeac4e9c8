"""``--devices N`` for the benchmark scripts: JAX's CPU device count, which must be set before
JAX's first use, so the scripts read it from ``sys.argv`` at import, before argparse runs
(each still declares ``--devices`` for its ``--help``)."""

from __future__ import annotations

import sys


def cpu_devices_from_argv(argv: list[str] | None = None) -> None:
    """Set ``jax_num_cpu_devices`` to the N of ``--devices N`` in ``argv`` (default ``sys.argv``),
    if given: each fit then deals its logs over N CPU devices (``FitOptions.devices``)."""
    argv = sys.argv if argv is None else argv
    if "--devices" in argv:
        import jax

        jax.config.update("jax_num_cpu_devices", int(argv[argv.index("--devices") + 1]))
