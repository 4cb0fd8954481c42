"""numba's on-disk cache of the kernels: named copies, the dependency fingerprint, the flush."""

from __future__ import annotations

import types

import numba as nb


def named_copy(f, name):
    """``f`` under another ``__qualname__``.

    numba's on-disk cache names its files after the qualname and first line and keys the
    entries by signature and bytecode, not by the ``parallel`` flag: compiling the same
    function twice, serial and parallel, makes the two share one cache entry, and
    whichever was compiled first is then loaded for both (the parallel kernel ran serially).

    Parameters
    ----------
    f : function
        A plain Python function.
    name : str
        The new ``__name__`` and ``__qualname__``.

    Returns
    -------
    function
        Same code, globals, defaults and closure as ``f``.
    """
    g = types.FunctionType(f.__code__, f.__globals__, name, f.__defaults__, f.__closure__)
    g.__qualname__ = name
    g.__doc__ = f.__doc__
    return g


# ---- numba's cache and the modules these kernels call into ------------------------------
#: the sources of every module whose compiled functions the kernels call (inlined or linked), relative to flatform/
DEPENDENCIES = (
    "agent.py",
    "estimation/consensus.py",
    "estimation/config.py",
    "flatmap.py",
    "_generated/flatness_terms.py",
    "sim/_layout.py",
    "sim/_sincos.py",
    "sim/_physics.py",
    "sim/_plant.py",
    "sim/_driver.py",
    "sim/_driver_faults.py",
    "faults/timeline.py",
)
#: the modules whose cached dispatchers are flushed together
KERNEL_MODULES = (
    "flatform.sim._driver",
    "flatform.sim._driver_faults",
    "flatform.sim._physics",
    "flatform.sim._plant",
    "flatform.sim._sincos",
    "flatform.agent",
    "flatform.estimation.consensus",
)
STAMP_NAME = "flatform-kernels-dependencies.sha256"


def dependency_fingerprint() -> str:
    """sha256 of the sources compiled into the kernels (``DEPENDENCIES``).

    Returns
    -------
    str
        Hex digest.
    """
    import hashlib
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    for rel in DEPENDENCIES:
        try:
            h.update((root / rel).read_bytes())
        except OSError:
            h.update(rel.encode())
    return h.hexdigest()


def flush_if_dependencies_changed(dispatchers=None, fingerprint: str | None = None) -> bool:
    """Drop the cached kernels when one of the sources compiled into them has changed.

    numba keys a cache entry by the source file's stamp and the function's own bytecode,
    not by the functions it calls: after ``tools/derive_flatness.py`` rewrites the flat
    terms (or any edit of ``flatmap.py``) without a change here, the old compiled kernels
    would be loaded. So a fingerprint of those sources is kept next to the cache and, when
    it differs (or is missing), the cache index of every kernel here is emptied (they
    compile again once). Returns True if it flushed. Never raises: a read-only cache
    directory, a damaged stamp or a change of numba's internals just keeps numba's own
    behaviour. Not closed: a process that imported the old sources before a change and
    compiles after another process has flushed can still save a stale kernel; clear the
    cache by hand (``__pycache__/*.nbi``) if that ever matters.

    Parameters
    ----------
    dispatchers : list of numba dispatchers, optional
        Default: every cached dispatcher of the ``KERNEL_MODULES`` already imported; the
        stamp is kept in the first one's cache folder.
    fingerprint : str, optional
        Default: :func:`dependency_fingerprint`.

    Returns
    -------
    bool
        True if the caches were flushed.
    """
    import sys
    from pathlib import Path

    disps = (
        dispatchers
        if dispatchers is not None
        else [
            v
            for name in KERNEL_MODULES
            if name in sys.modules
            for v in vars(sys.modules[name]).values()
            if isinstance(v, nb.core.registry.CPUDispatcher) and v.py_func.__module__ == name and type(getattr(v, "_cache", None)).__name__ == "FunctionCache"
        ]
    )
    if not disps:
        return False
    fp = fingerprint if fingerprint is not None else dependency_fingerprint()
    try:
        stamp = Path(disps[0]._cache._cache_path) / STAMP_NAME
        try:
            old = stamp.read_text(encoding="ascii").strip()
        except (OSError, ValueError):  # missing or damaged: treated as changed
            old = None
        if old == fp:
            return False
        for d in disps:
            d._cache.flush()
        tmp = stamp.with_name(stamp.name + f".{__import__('os').getpid()}.tmp")
        tmp.write_text(fp + "\n")
        tmp.replace(stamp)
        return True
    except Exception:  # noqa: BLE001 - a cache problem must never stop the import
        return False
