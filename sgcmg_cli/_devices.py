"""One JAX device per CPU core for the ``sgcmg`` command line (on by default on CPU machines).

Why: on a CPU-only machine JAX shows one device, whatever the number of cores, and one device runs
one program at a time; the solves of a sweep (diffrax's adaptive while loop, small kernels per
step) leave the other cores idle.  With one CPU device per core, ``sgcmg_jax.sweep`` (sharded by
default when there are several devices) runs a share of every chunk on each core, each with its
own adaptive loop.  The device count must be fixed before JAX creates its CPU backend (the first
JAX operation), so :func:`configure_cpu_devices` is called by ``main()`` right after the arguments
are parsed, before any command runs.

How: jax's config option ``jax_num_cpu_devices`` (jax 0.10.2's help: "Number of CPU devices to
use. If not provided, the value of the XLA flag --xla_force_host_platform_device_count is used.
Must be set before JAX is initialized.").  Same effect as
``XLA_FLAGS=--xla_force_host_platform_device_count=N``, but it does not change the environment
that child processes inherit, and jax raises if it is set too late, so it is never silently
ignored (this module then leaves JAX alone).

The count: ``SGCMG_DEVICES`` if set (a positive integer; ``1`` turns this off, ``auto`` is the
default), else the cores this process may run on, capped at :data:`MAX_AUTO_DEVICES` (each device
keeps its own buffers and compiled program; beyond ~8 the chunks of a default sweep, 64 points,
get thin).  Nothing is changed where the user already chose: ``XLA_FLAGS`` with
``--xla_force_host_platform_device_count``, ``JAX_NUM_CPU_DEVICES``, or an accelerator platform
in ``JAX_PLATFORMS`` (anything but ``cpu``).
"""

from __future__ import annotations

import os
import sys
from collections.abc import Mapping

ENV = "SGCMG_DEVICES"
MAX_AUTO_DEVICES = 8
XLA_DEVICE_FLAG = "xla_force_host_platform_device_count"


def available_cores() -> int:
    """CPU cores this process may run on (its affinity mask where the OS has one)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # macOS, Windows: no affinity call
        return max(1, os.cpu_count() or 1)


def cpu_device_count(environ: Mapping[str, str], cores: int) -> int | None:
    """How many CPU devices the CLI should ask JAX for, or None to leave JAX's default alone.

    environ: the process environment (``os.environ``); cores: :func:`available_cores`.
    Raises ``ValueError`` naming ``SGCMG_DEVICES`` and the fix when its value is not a count.
    """
    raw = environ.get(ENV, "").strip()
    if raw and raw.lower() != "auto":
        try:
            n = int(raw)
        except ValueError:
            n = 0
        if n < 1:
            raise ValueError(
                f"{ENV}={raw!r}: expected a positive number of CPU devices (1 = one device, JAX's "
                f"default) or 'auto' (one per core, at most {MAX_AUTO_DEVICES}); unset it for 'auto'"
            )
    else:
        n = min(cores, MAX_AUTO_DEVICES)
    if XLA_DEVICE_FLAG in environ.get("XLA_FLAGS", "") or environ.get("JAX_NUM_CPU_DEVICES", "").strip():
        return None  # the user chose the count with jax's own settings
    platforms = [p.strip().lower() for p in environ.get("JAX_PLATFORMS", "").split(",") if p.strip()]
    if platforms and platforms != ["cpu"]:
        return None  # an accelerator is configured: its devices, not the cores, do the work
    return n if n > 1 else None  # one device is JAX's default (opted out, or one core)


def configure_cpu_devices() -> int | None:
    """Give JAX one CPU device per core (see the module docstring); call before any JAX operation.

    Returns the number of CPU devices set, or None when JAX was left alone (opted out with
    ``SGCMG_DEVICES=1``, one core, the user's own JAX settings, or JAX's backend already started,
    e.g. when ``main()`` is called inside a program that has used JAX).  A bad ``SGCMG_DEVICES``
    exits with status 2 and a message saying how to fix it, as a bad argument does.
    """
    try:
        n = cpu_device_count(os.environ, available_cores())
    except ValueError as exc:
        print(f"sgcmg: error: {exc}", file=sys.stderr)
        raise SystemExit(2) from None
    if n is None:
        return None
    import jax

    try:
        jax.config.update("jax_num_cpu_devices", n)
    except RuntimeError:  # the backend exists already: its device count is fixed
        return None
    return n
