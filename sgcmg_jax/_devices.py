"""One JAX device per CPU core, arranged at ``import sgcmg_jax`` (on by default; ``SGCMG_DEVICES=1``: off).

Why: on a CPU-only machine JAX shows one device, whatever the number of cores, and one device runs
one program at a time; with the fused CPU loop (``_runtime.py``) every solve is a single kernel on
one thread, so a sweep or a fit on one device leaves every other core idle.  With one CPU device per
core, :func:`sgcmg_jax.sweep` (sharded by default when there are several devices) and
``identification.fit`` (its logs dealt over the devices, ``FitOptions.devices``) run a share of
their solves on each core, each with its own adaptive loop.

Why at import, on by default, in a library: the device count is fixed when JAX starts its backend
(the first array or compile of the process), so the import of the package is the last moment the
package can arrange it; an explicit call would have to be made at that same moment, before any
JAX array, which is exactly what ``import sgcmg_jax`` at the top of a script or notebook already
is.  The cost to other JAX code in the process is small and visible: arrays and computations
without a sharding still land on device 0, as before; only code that enumerates the devices
(``jax.devices()``, ``jax.device_count()``, ``pmap``, a mesh of all devices) sees N of them.  Where
that matters, ``SGCMG_DEVICES=1`` (set before the import) keeps JAX's single device, and JAX's own
settings always win (below).  The ``sgcmg`` command line runs the same code (``main()`` calls
:func:`configure_cpu_devices` before its first JAX operation), so the library and the CLI run with
the same devices.

How: JAX's config option ``jax_num_cpu_devices`` (jax 0.10.2's help: "Number of CPU devices to use.
If not provided, the value of the XLA flag --xla_force_host_platform_device_count is used. Must be
set before JAX is initialized.").  Same effect as ``XLA_FLAGS=--xla_force_host_platform_device_count=N``,
but it does not change the environment that child processes inherit (a child imports
``sgcmg_jax`` and decides for itself), and JAX refuses it once its backend has started, so it is never
silently ignored: the package then leaves JAX alone and :func:`sgcmg_jax.runtime_settings` and a
warning at import say so, with the fix.  It only concerns JAX's CPU backend: where a GPU is JAX's
default platform, ``jax.devices()`` lists the GPUs and the extra CPU devices sit unused.

The count: ``SGCMG_DEVICES`` if set (a positive integer; ``1`` turns this off, ``auto`` is the
default), else the cores this process may run on, capped at :data:`MAX_AUTO_DEVICES` (each device
keeps its own buffers and compiled program; beyond ~8 the chunks of a default sweep, 64 points, get
thin).  Nothing is changed where the user already chose: ``XLA_FLAGS`` with
``--xla_force_host_platform_device_count``, ``JAX_NUM_CPU_DEVICES`` or ``jax_num_cpu_devices`` set
before the import, an accelerator platform in ``JAX_PLATFORMS`` (anything but ``cpu``), or a
multi-process run (``jax.distributed.initialize`` called before the import: the processes are the
user's layout).  The import itself starts JAX's backend (the package's constants are arrays), so the
count is fixed from then on: choose it before the import (``SGCMG_DEVICES=N`` or JAX's settings).
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Mapping

ENV = "SGCMG_DEVICES"
"""Environment variable: the number of CPU devices (``auto``: one per core, the default; ``1``: off)."""

MAX_AUTO_DEVICES = 8
"""The most CPU devices ``auto`` makes (an explicit ``SGCMG_DEVICES=N`` is not capped)."""

XLA_DEVICE_FLAG = "xla_force_host_platform_device_count"
"""XLA's own flag for the CPU device count: in ``XLA_FLAGS`` it is the user's choice, left alone."""

_JAX_OPTION = "jax_num_cpu_devices"


@dataclasses.dataclass(frozen=True)
class DeviceSettings:
    """What :func:`configure_cpu_devices` found and did.

    Attributes:
        cpu_devices: the CPU devices JAX has or will start with, where known (the count set here,
            the user's own count, or the started backend's); ``None`` where JAX's accelerator
            platform or a multi-process layout decides.
        set_here: the count this package gave ``jax_num_cpu_devices`` (``None``: left alone).
        reason: one line saying why.
        too_late: whether JAX's backend had started with fewer CPU devices than asked for (the
            warning at import says so, with the fix).
    """

    cpu_devices: int | None
    set_here: int | None
    reason: str
    too_late: bool = False


def available_cores() -> int:
    """CPU cores this process may run on (its affinity mask where the OS has one)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # macOS, Windows: no affinity call
        return max(1, os.cpu_count() or 1)


def requested_devices(environ: Mapping[str, str], cores: int) -> int:
    """The CPU device count ``SGCMG_DEVICES`` asks for (``auto``/unset: ``min(cores, 8)``).

    Raises:
        ValueError: naming ``SGCMG_DEVICES`` and the fix when its value is not a positive count.
    """
    raw = environ.get(ENV, "").strip()
    if not raw or raw.lower() == "auto":
        return min(cores, MAX_AUTO_DEVICES)
    try:
        n = int(raw)
    except ValueError:
        n = 0
    if n < 1:
        raise ValueError(
            f"{ENV}={raw!r}: expected a positive number of CPU devices (1 = one device, JAX's "
            f"default) or 'auto' (one per core, at most {MAX_AUTO_DEVICES}); unset it for 'auto'"
        )
    return n


def _users_choice(environ: Mapping[str, str]) -> str | None:
    """Why the device count is the user's to choose (their JAX settings), or None."""
    if XLA_DEVICE_FLAG in environ.get("XLA_FLAGS", ""):
        return f"XLA_FLAGS sets --{XLA_DEVICE_FLAG}: left as the user chose"
    if environ.get("JAX_NUM_CPU_DEVICES", "").strip():
        return "JAX_NUM_CPU_DEVICES is set: left as the user chose"
    platforms = [p.strip().lower() for p in environ.get("JAX_PLATFORMS", "").split(",") if p.strip()]
    if platforms and platforms != ["cpu"]:
        return f"JAX_PLATFORMS={environ['JAX_PLATFORMS']}: the accelerator's devices do the work"
    return None


def cpu_device_count(environ: Mapping[str, str], cores: int) -> int | None:
    """How many CPU devices to ask JAX for, or None to leave JAX's default alone (module docstring).

    Args:
        environ: the process environment (``os.environ``).
        cores: :func:`available_cores`.

    Returns:
        The count (at least 2), or None: opted out (``SGCMG_DEVICES=1``), one core, or the user's
        own JAX settings (``XLA_FLAGS`` device count, ``JAX_NUM_CPU_DEVICES``, an accelerator in
        ``JAX_PLATFORMS``).

    Raises:
        ValueError: a bad ``SGCMG_DEVICES`` (:func:`requested_devices`).
    """
    n = requested_devices(environ, cores)
    if _users_choice(environ) is not None:
        return None
    return n if n > 1 else None  # one device is JAX's default (opted out, or one core)


_SET: int | None = None  # what this module last gave jax_num_cpu_devices (to tell it from the user's)
_LAST: DeviceSettings | None = None


def configure_cpu_devices(environ: Mapping[str, str] | None = None) -> DeviceSettings:
    """Give JAX one CPU device per core, or ``SGCMG_DEVICES`` of them (module docstring).

    Called at ``import sgcmg_jax`` and by the ``sgcmg`` command line before its first JAX operation;
    calling it again with the same environment changes nothing.  It never overrides the user's own
    JAX settings, and never raises once JAX has started (it says so in ``too_late``; the import's
    warning is issued by :func:`sgcmg_jax.runtime_settings`).

    Args:
        environ: the environment to read (default ``os.environ``); it is not changed.

    Returns:
        ``DeviceSettings``: the CPU device count, whether it was set here, and why.

    Raises:
        ValueError: ``SGCMG_DEVICES`` is not a positive count or ``auto`` (the message says how to fix it).
    """
    global _SET, _LAST
    import jax
    from jax._src import distributed, xla_bridge  # no public query that does not start the backend

    env = os.environ if environ is None else environ
    cores = available_cores()
    n = requested_devices(env, cores)
    current = int(getattr(jax.config, _JAX_OPTION))
    why = _users_choice(env)
    if why is not None:
        got = DeviceSettings(_user_count(env, current), None, why)
    elif current not in (-1, _SET):
        got = DeviceSettings(current, None, f"{_JAX_OPTION} = {current} set before import: left as the user chose")
    elif distributed.global_state.client is not None:
        got = DeviceSettings(None, None, "jax.distributed is initialised: the processes are the user's layout")
    elif xla_bridge.backends_are_initialized():
        have = _started_cpu_devices()
        if _LAST is not None and _SET is not None and have == _SET == n:
            return _LAST  # set by an earlier call, before JAX started: still in force
        short = n > 1 and have is not None and have < n
        got = DeviceSettings(have, None, _too_late(have, n) if short else "JAX had started already", short)
    elif n == 1:
        if _SET is not None:  # an earlier call of this module set more: back to JAX's default
            jax.config.update(_JAX_OPTION, -1)
            _SET = None
        opted = env.get(ENV, "").strip()
        got = DeviceSettings(1, None, f"{ENV}={opted}: one device" if opted else f"one CPU core ({ENV} auto)")
    else:
        jax.config.update(_JAX_OPTION, n)
        _SET = n
        src = f"{ENV}={env[ENV].strip()}" if env.get(ENV, "").strip().lower() not in ("", "auto") else "one per core"
        got = DeviceSettings(n, n, f"set by sgcmg_jax ({src}, {cores} cores; {ENV}=1 keeps one device)")
    if environ is None:
        _LAST = got
    return got


def _user_count(environ: Mapping[str, str], current: int) -> int | None:
    """The CPU device count the user's own settings give, where it can be read without starting JAX."""
    if current >= 1:  # JAX_NUM_CPU_DEVICES lands here too (it is the option's default)
        return current
    for part in environ.get("XLA_FLAGS", "").split():
        key, _, value = part.partition("=")
        if key.lstrip("-") == XLA_DEVICE_FLAG:
            try:
                return int(value)
            except ValueError:
                return None
    return None


def _started_cpu_devices() -> int | None:
    import jax

    try:
        return len(jax.devices("cpu"))
    except RuntimeError:  # no CPU backend (JAX_PLATFORMS without cpu)
        return None


def _too_late(have: int | None, n: int) -> str:
    return (
        f"JAX's backend started before sgcmg_jax was imported, with {have} CPU device(s): sweeps and fits "
        f"use {have} core(s) of the {n} asked for. Fix: import sgcmg_jax before creating any JAX array "
        f"(or set {ENV}=1 to keep one device and silence this)"
    )


def device_settings() -> DeviceSettings | None:
    """The outcome of the last :func:`configure_cpu_devices` call on ``os.environ`` (None before any)."""
    return _LAST
