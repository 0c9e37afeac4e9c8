"""The ``sgcmg`` command line's CPU devices: those of ``import sgcmg_jax`` (``sgcmg_jax/_devices.py``).

One JAX device per CPU core unless ``SGCMG_DEVICES`` or the user's own JAX settings say otherwise;
the rules, the reasons and the implementation are the library's, so a script or notebook that
imports ``sgcmg_jax`` runs with the same devices as the command line.  What this module adds is
the command line's treatment of a bad ``SGCMG_DEVICES``: exit status 2 with the fix, as for a bad
argument (the library's import only warns).
"""

from __future__ import annotations

import sys
import warnings

ENV = "SGCMG_DEVICES"  # the library's variable (sgcmg_jax.configure_cpu_devices reads it)


def configure_cpu_devices() -> int | None:
    """Give JAX one CPU device per core (``sgcmg_jax.configure_cpu_devices``); call before any JAX operation.

    Returns the number of CPU devices set, or None when JAX was left alone (opted out with
    ``SGCMG_DEVICES=1``, one core, the user's own JAX settings, or JAX's backend already started,
    e.g. when ``main()`` is called inside a program that has used JAX).  A bad ``SGCMG_DEVICES``
    exits with status 2 and a message saying how to fix it, as a bad argument does.
    """
    with warnings.catch_warnings():
        # the import's warning about a bad SGCMG_DEVICES: said below as an error instead
        warnings.filterwarnings("ignore", message=f"{ENV}=")
        import sgcmg_jax
    try:
        return sgcmg_jax.configure_cpu_devices().set_here
    except ValueError as exc:
        print(f"sgcmg: error: {exc}", file=sys.stderr)
        raise SystemExit(2) from None
