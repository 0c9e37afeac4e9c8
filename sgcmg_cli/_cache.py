"""JAX's persistent compilation cache for the ``sgcmg`` command line (on by default).

A later run with the same shapes loads compiled programs from disk instead of compiling them.
jax does not cache programs that contain host callbacks, and equinox's runtime checks inside
diffrax (of the output times) are host callbacks: before they were turned into NaN by
``main.runtime_checks_without_callbacks`` (``EQX_ON_ERROR=nan``; the times are checked on the host
first) a cold ``sgcmg fit`` stored none of its big programs and a warm start was no faster.

Where: ``$SGCMG_CACHE_DIR`` if set, else ``$XDG_CACHE_HOME/sgcmg-jax/jax``, else
``~/.cache/sgcmg-jax/jax``.  Off: ``SGCMG_NO_CACHE=1``.  A ``JAX_COMPILATION_CACHE_DIR`` set by the
user (or a cache dir already configured in the process) is respected and left alone.

Uses jax's documented options (https://docs.jax.dev/en/latest/persistent_compilation_cache.html):
``jax_compilation_cache_dir``, ``jax_persistent_cache_min_compile_time_secs`` (default 1 s: set to
0.5 s here, so that the many medium-size programs of a fit are stored too) and
``jax_persistent_cache_min_entry_size_bytes`` (-1: no size threshold); jax's own environment
variables for the two thresholds, when set, are respected.  They must be set before the
first compilation; the CLI calls :func:`enable_compilation_cache` first thing in ``main()``.  The
cache works on CPU in jax >= 0.4.26 (``supports_executable_serialization``).  The cache is trusted
code: it lives in the user's own cache folder.
"""

from __future__ import annotations

import os
import pathlib

ENV_DIR = "SGCMG_CACHE_DIR"
ENV_OFF = "SGCMG_NO_CACHE"
MIN_COMPILE_TIME_S = 0.5


def _truthy(value: str | None) -> bool:
    return (value or "").strip().lower() not in ("", "0", "false", "no", "off")


def default_cache_dir() -> pathlib.Path:
    """The folder the CLI uses (whether or not the cache is enabled)."""
    explicit = os.environ.get(ENV_DIR)
    if explicit:
        return pathlib.Path(explicit).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return pathlib.Path(base) / "sgcmg-jax" / "jax"


def enable_compilation_cache() -> str | None:
    """Point jax's persistent compilation cache at :func:`default_cache_dir`.

    Returns the cache folder in use, or ``None`` when disabled (``SGCMG_NO_CACHE``) or when the
    folder cannot be created (the CLI then runs without a cache rather than failing).
    """
    if _truthy(os.environ.get(ENV_OFF)):
        return None
    import jax

    current = jax.config.jax_compilation_cache_dir  # pyright: ignore[reportAttributeAccessIssue]  (a flag)
    if current and not os.environ.get(ENV_DIR):
        return str(current)  # the user configured jax's own option: keep it
    path = default_cache_dir()
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError:
        return None
    jax.config.update("jax_compilation_cache_dir", str(path))
    # jax's own environment variables, when set, win over the CLI's thresholds
    if "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS" not in os.environ:
        jax.config.update("jax_persistent_cache_min_compile_time_secs", MIN_COMPILE_TIME_S)
    if "JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES" not in os.environ:
        jax.config.update("jax_persistent_cache_min_entry_size_bytes", -1)
    return str(path)
