"""The XLA runtime setting every solve of this package runs under: the fused CPU loop.

Why: a diffrax solve is one ``lax.while_loop`` whose body (a Tsit5 step, its error norm, the step
controller, the dense output) is a few hundred small kernels on a state of 9 float64 numbers.  XLA's
CPU runtime dispatches each kernel of a loop body separately on every iteration unless the loop's
state is below ``xla_cpu_small_while_loop_byte_threshold`` (1 KiB by default, smaller than any
solver loop here); below it, the loop is hoisted into one call compiled as a single kernel (the
compiled HLO marks it ``frontend_attributes={xla_cpu_small_call="true"}``).  Raising the threshold
makes every solver loop one kernel: about 2.7x fewer seconds per step for the forward solve and
far more for reverse-mode gradients, with results equal up to rounding (adaptive paths then differ
at the tolerance level).

What it costs: a longer XLA compile of each program with a loop (one kernel to optimise instead of
many), and a fused loop runs on one thread (the per-kernel parallelism of the default runtime buys
nothing on a 9-component state).  The setting only concerns XLA's CPU compiler: a GPU's programs do
not read it.

How: at ``import sgcmg_jax`` :func:`configure_runtime` adds the option to ``XLA_FLAGS`` in this
process's environment, before the package creates its first array.  XLA reads ``XLA_FLAGS`` once,
when JAX starts its backend (the first array or compile of the process), so the setting holds for
the whole process and for the child processes that inherit the environment.  Where JAX's backend
was started before ``sgcmg_jax`` was imported it is too late: the loop stays unfused, and
:func:`runtime_settings` and a warning say so, with the fix (import ``sgcmg_jax`` first, or export
the flag).  It never overrides a choice already made: a ``XLA_FLAGS`` that names the threshold is
left as it is, and one that carries other ``--xla_backend_extra_options`` gets the option appended
to them.  ``SGCMG_FUSED_LOOP=0`` turns it off (XLA's default runtime: for comparisons); in a child
process, which inherits the parent's ``XLA_FLAGS``, it takes out the option the package added there
(marked by ``SGCMG_FUSED_LOOP_ADDED``) and nothing the user wrote.
"""

from __future__ import annotations

import dataclasses
import os
import shlex
import warnings
from collections.abc import MutableMapping

from ._devices import DeviceSettings, configure_cpu_devices, device_settings

OPT_OUT_ENV = "SGCMG_FUSED_LOOP"
"""Environment variable: ``0`` (or ``off``/``false``/``no``) leaves XLA's default loop runtime."""

SMALL_LOOP_OPTION = "xla_cpu_small_while_loop_byte_threshold"
"""XLA CPU backend option: loops whose state is at most this many bytes are compiled as one kernel."""

SMALL_LOOP_BYTES = 1_000_000_000
"""The threshold set (bytes): far above any solver loop's state, so that every loop is fused."""

_EXTRA = "--xla_backend_extra_options="

ADDED_ENV = "SGCMG_FUSED_LOOP_ADDED"
"""Set by :func:`configure_runtime` beside the option it adds to ``XLA_FLAGS``: a child process
inherits both, and there ``SGCMG_FUSED_LOOP=0`` takes out what the package added (and only that)."""


@dataclasses.dataclass(frozen=True)
class RuntimeSettings:
    """What :func:`configure_runtime` found and did.

    Attributes:
        fused_loop: whether programs compiled from now on fuse small loops (by this package or by the
            user's own ``XLA_FLAGS``).
        reason: one line saying why (set here, the user's own setting, opted out).
        xla_flags: ``XLA_FLAGS`` as it is after the call (``""`` when unset).
        cpu_devices: the CPU devices JAX has or starts with (``_devices.py``: one per core unless
            ``SGCMG_DEVICES`` or the user's JAX settings say otherwise); ``None`` where an accelerator
            platform or a multi-process layout decides, or from a bare :func:`configure_runtime`.
        devices_reason: one line saying why (``""`` from a bare :func:`configure_runtime`).
    """

    fused_loop: bool
    reason: str
    xla_flags: str
    cpu_devices: int | None = None
    devices_reason: str = ""

    def __str__(self) -> str:
        loop = "on" if self.fused_loop else "off"
        devices = "decided by JAX" if self.cpu_devices is None else str(self.cpu_devices)
        return f"fused CPU loop: {loop}: {self.reason}\nCPU devices: {devices}: {self.devices_reason}"


# the largest solver loop state here (sensitivities of a few parameters over a 9-state) is ~100 KiB
_FUSES_SOLVER_LOOPS = 1 << 20


def _user_threshold(xla_flags: str) -> int:
    for part in xla_flags.replace(",", " ").split():
        key, _, value = part.rpartition("=")
        if key.endswith(SMALL_LOOP_OPTION):
            try:
                return int(value)
            except ValueError:
                return 0
    return 0


def _opted_out(environ: MutableMapping[str, str]) -> bool:
    return environ.get(OPT_OUT_ENV, "").strip().lower() in ("0", "off", "false", "no")


def fused_loop_flags(xla_flags: str) -> tuple[str, str]:
    """``XLA_FLAGS`` with the fused-loop option added, unless the flags already choose the threshold.

    Args:
        xla_flags: the current ``XLA_FLAGS`` (space-separated ``--name=value`` flags, or ``""``).

    Returns:
        ``(new_flags, reason)``: the flags to set and a line saying what was done.  Flags that name
        ``xla_cpu_small_while_loop_byte_threshold`` come back unchanged; other
        ``--xla_backend_extra_options`` keep their entries, the option appended to them.
    """
    if SMALL_LOOP_OPTION in xla_flags:
        return xla_flags, f"XLA_FLAGS already sets {SMALL_LOOP_OPTION}: left as the user chose"
    entry = f"{SMALL_LOOP_OPTION}={SMALL_LOOP_BYTES}"
    tokens = shlex.split(xla_flags)
    for i, tok in enumerate(tokens):
        if tok.startswith(_EXTRA):
            # XLA keeps the last of repeated flags: a second --xla_backend_extra_options would drop
            # the user's entries, so the option joins theirs
            have = tok[len(_EXTRA) :]
            tokens[i] = _EXTRA + (f"{have},{entry}" if have else entry)
            break
    else:
        tokens.append(_EXTRA + entry)
    return " ".join(tokens), f"set by sgcmg_jax ({entry}; {OPT_OUT_ENV}=0 turns it off)"


def configure_runtime(environ: MutableMapping[str, str] | None = None) -> RuntimeSettings:
    """Turn on the fused CPU loop for the programs compiled from now on (module docstring).

    Called once at ``import sgcmg_jax``; calling it again changes nothing.

    Args:
        environ: the environment to read and update (default ``os.environ``).

    Returns:
        ``RuntimeSettings``: whether loops are fused, why, and the resulting ``XLA_FLAGS``.
    """
    env = os.environ if environ is None else environ
    flags = env.get("XLA_FLAGS", "")
    ours = env.get(ADDED_ENV, "")
    if ours and ours not in flags:
        env.pop(ADDED_ENV, None)  # the flags were changed since: they are the user's now
        ours = ""
    if environ is None and _backend_started():
        if SMALL_LOOP_OPTION in flags:
            return RuntimeSettings(_user_threshold(flags) >= _FUSES_SOLVER_LOOPS, fused_loop_flags(flags)[1], flags)
        return RuntimeSettings(False, _TOO_LATE, flags)
    if ours and _opted_out(env):
        # inherited from a parent sgcmg_jax process: the opt-out takes out what the package added
        flags = _without(flags, ours)
        if flags:
            env["XLA_FLAGS"] = flags
        else:
            env.pop("XLA_FLAGS", None)
        env.pop(ADDED_ENV, None)
    elif ours:
        return RuntimeSettings(
            True, f"set by sgcmg_jax in a parent process ({ours}; {OPT_OUT_ENV}=0 turns it off)", flags
        )
    if SMALL_LOOP_OPTION in flags:
        return RuntimeSettings(_user_threshold(flags) >= _FUSES_SOLVER_LOOPS, fused_loop_flags(flags)[1], flags)
    if _opted_out(env):
        fused = False
        why = f"{OPT_OUT_ENV}={env[OPT_OUT_ENV]}: XLA's default loop runtime"
        return RuntimeSettings(fused, why, flags)
    new, why = fused_loop_flags(flags)
    if new != flags:
        env["XLA_FLAGS"] = new
        env[ADDED_ENV] = f"{SMALL_LOOP_OPTION}={SMALL_LOOP_BYTES}"
    return RuntimeSettings(True, why, new)


def _without(xla_flags: str, entry: str) -> str:
    """``xla_flags`` less ``entry`` in its ``--xla_backend_extra_options`` (the flag dropped when
    nothing else is left in it)."""
    tokens = []
    for tok in shlex.split(xla_flags):
        if tok.startswith(_EXTRA):
            rest = [e for e in tok[len(_EXTRA) :].split(",") if e and e != entry]
            if not rest:
                continue
            tok = _EXTRA + ",".join(rest)
        tokens.append(tok)
    return " ".join(tokens)


_TOO_LATE = (
    "JAX's backend started before sgcmg_jax was imported, so XLA read XLA_FLAGS without the fused "
    "loop: solves run ~2.7x slower per step. Fix: import sgcmg_jax before creating any JAX array, or "
    f"export XLA_FLAGS=--xla_backend_extra_options={SMALL_LOOP_OPTION}={SMALL_LOOP_BYTES}"
)


def _backend_started() -> bool:
    from jax._src import xla_bridge  # no public query: jax.devices() would start the backend itself

    return xla_bridge.backends_are_initialized()


_SETTINGS: RuntimeSettings | None = None
_IMPORT_DEVICES: DeviceSettings | None = None


def runtime_settings() -> RuntimeSettings:
    """The runtime settings in force in this process: what ``import sgcmg_jax`` arranged.

    The first call (made by ``import sgcmg_jax``, before the package creates any array) runs
    :func:`configure_runtime` (the fused CPU loop) and :func:`configure_cpu_devices` (one CPU device
    per core), and warns once, naming the fix, where JAX's backend had started too early for either,
    or where ``SGCMG_DEVICES`` is not a count (JAX then keeps its default device).

    Returns:
        ``RuntimeSettings``: the fused loop of the import's :func:`configure_runtime` call and the
        CPU devices of the latest :func:`configure_cpu_devices` call (the CLI repeats it).
    """
    global _SETTINGS, _IMPORT_DEVICES
    if _SETTINGS is None:
        _SETTINGS = configure_runtime()
        try:
            _IMPORT_DEVICES = configure_cpu_devices()
            bad = None
        except ValueError as exc:  # a warning, not an ImportError: the CLI turns it into exit status 2
            bad = f"{exc}; JAX keeps its default device"
            _IMPORT_DEVICES = DeviceSettings(None, None, bad)
        late = [m for m in (_SETTINGS.reason if _SETTINGS.reason == _TOO_LATE else None, bad) if m]
        if _IMPORT_DEVICES.too_late:
            late.append(_IMPORT_DEVICES.reason)
        if late:
            warnings.warn("\n".join(late), stacklevel=2)
    dev = device_settings() or _IMPORT_DEVICES
    assert dev is not None
    return dataclasses.replace(_SETTINGS, cpu_devices=dev.cpu_devices, devices_reason=dev.reason)
