"""Finding, reading and building the OpenCL kernels in ``cl/``.

The kernels live in the top-level ``cl/`` folder of the source tree; wheels carry it as
``mdcad/cl`` (pyproject's force-include). :func:`cl_dir` finds the installed copy through
``importlib.resources`` and falls back to ``<repo>/cl`` in a development checkout.

Programs are built with ``-I <cl dir>`` (so ``#include "shape.h"`` is a real include) and
``-D NAME=value`` constants, and cached per context, file and constants; a digest of the
headers is passed as ``-DMDCAD_CL_HEADERS`` so that no on-disk kernel cache (PoCL's,
PyOpenCL's) can hand back a binary built from older headers. A failed build
raises :class:`~mdcad.errors.CLError` naming the file, the options and the device, with the
compiler's log in the message and in ``error.build_log``. A successful build's compiler
output is logged at DEBUG level on ``mdcad.likelihood.kernels`` (``MDCAD_CL_VERBOSE=1``
logs it at INFO).
"""

from __future__ import annotations

import hashlib
import importlib.resources
import logging
import os
import threading
import time
import warnings
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from mdcad.errors import CLError

__all__ = ["cl_dir", "read_source", "build_program", "build_options", "clear_cache"]

log = logging.getLogger("mdcad.likelihood.kernels")

_SOURCE_TREE_CL = Path(__file__).resolve().parents[2] / "cl"
_cache: dict[tuple, Any] = {}
_lock = threading.Lock()
#: Names of the threads inside an OpenCL build now (a build cannot be interrupted).
_building: dict[int, str] = {}


def cl_dir() -> Path:
    """The folder holding the ``.cl`` and ``.h`` files (installed package first, then the source tree)."""
    try:
        res = importlib.resources.files("mdcad") / "cl"
        if res.is_dir() and (res / "likelihood.cl").is_file():
            return Path(str(res))
    except (ModuleNotFoundError, TypeError):  # pragma: no cover - namespace/zip oddities
        pass
    if (_SOURCE_TREE_CL / "likelihood.cl").is_file():
        return _SOURCE_TREE_CL
    raise CLError(f"OpenCL kernel sources not found: neither the installed package's mdcad/cl nor "
                  f"{_SOURCE_TREE_CL} holds likelihood.cl (a broken install? reinstall mdcad)")  # fmt: skip


def read_source(name: str) -> str:
    """Text of kernel file ``name`` (e.g. ``"likelihood.cl"``)."""
    path = cl_dir() / name
    try:
        return path.read_text(encoding="utf-8")
    except OSError as exc:
        raise CLError(f"cannot read OpenCL source {path}: {exc.strerror or exc}") from exc


def _format_value(value: Any) -> str:
    if isinstance(value, bool):
        return "1" if value else "0"
    if isinstance(value, float):
        return repr(value) + "f"
    return str(value)


def build_options(defines: Mapping[str, Any], include_dir: Path | None = None) -> list[str]:
    """The option list for ``defines`` (``-D NAME=value``, floats as float literals) and ``-I``."""
    inc = str(include_dir if include_dir is not None else cl_dir())
    if " " in inc:
        inc = f'"{inc}"'
    opts = ["-I", inc]
    for key in sorted(defines):
        opts.append(f"-D{key}={_format_value(defines[key])}")
    return opts


def _headers_digest(directory: Path) -> str:
    """``0x`` + 12 hex digits of the SHA-1 of every ``.h`` file in ``directory``."""
    h = hashlib.sha1()
    for path in sorted(directory.glob("*.h")):
        h.update(path.name.encode())
        h.update(path.read_bytes())
    return "0x" + h.hexdigest()[:12]


def _describe(device) -> str:
    try:
        return f"{device.name.strip()} ({device.platform.name.strip()})"
    except Exception:  # pragma: no cover - a device that cannot describe itself
        return repr(device)


#: PoCL's on-disk kernel cache can lose a temporary file to a concurrent writer (another
#: process building the same program); such a build is retried.
TRANSIENT_BUILD_ERRORS = ("unable to rename temporary",)
BUILD_RETRIES = 3


def is_transient_build_error(text: str) -> bool:
    """Whether a build error is a kernel-cache race worth retrying (not a compile error)."""
    return any(t in text for t in TRANSIENT_BUILD_ERRORS)


def _build_retrying(cl, context, source: str, options):
    for attempt in range(BUILD_RETRIES):
        try:
            return cl.Program(context, source).build(options=options)
        except cl.Error as exc:
            if attempt == BUILD_RETRIES - 1 or not is_transient_build_error(str(exc)):
                raise
            log.info("OpenCL build hit a kernel-cache race (%s); retrying", str(exc).splitlines()[-1][:120])
            time.sleep(0.05 * (attempt + 1))
    raise AssertionError("unreachable")  # pragma: no cover


def build_program(context, name: str, defines: Mapping[str, Any] | None = None):
    """Build (or fetch from the cache) the program of file ``name`` with ``defines``.

    ``context``: a ``pyopencl.Context``. Returns a ``pyopencl.Program``. Raises
    :class:`CLError` with the file, options, device and build log when the build fails.
    """
    import pyopencl as cl

    defines = dict(defines or {})
    key = (context.int_ptr, name, tuple(sorted((k, _format_value(v)) for k, v in defines.items())))
    with _lock:
        prg = _cache.get(key)
    if prg is not None:
        return prg
    directory = cl_dir()
    source = read_source(name)
    # the headers' digest as a constant: a changed header never reuses a stale cached binary
    options = build_options({**defines, "MDCAD_CL_HEADERS": _headers_digest(directory)}, directory)
    devices = ", ".join(_describe(d) for d in context.devices)
    verbose = os.environ.get("MDCAD_CL_VERBOSE", "") not in ("", "0")
    if not verbose:
        # the OpenCL option that inhibits warnings: PoCL's compiler prints "N warnings generated."
        # to the process's stderr on every build otherwise (its -Wpsabi notes on 16-wide vectors)
        options = [*options, "-w"]
    me = threading.current_thread()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        with _lock:
            _building[me.ident] = me.name
        try:
            prg = _build_retrying(cl, context, source, options)
        except cl.Error as exc:
            text = str(exc)
            err = CLError(f"building OpenCL program {directory / name} failed on {devices} "
                          f"with options {' '.join(options)}:\n{text}")  # fmt: skip
            err.build_log = text
            err.options = options
            err.path = str(directory / name)
            raise err from None
        finally:
            with _lock:
                _building.pop(me.ident, None)
    level = logging.INFO if verbose else logging.DEBUG
    if log.isEnabledFor(level):
        for dev in context.devices:
            try:
                text = prg.get_build_info(dev, cl.program_build_info.LOG).strip()
            except cl.Error:  # pragma: no cover
                text = ""
            if text:
                log.log(level, "compiler output for %s on %s:\n%s", name, _describe(dev), text)
        for w in caught:
            log.log(level, "%s", w.message)
    with _lock:
        _cache[key] = prg
    return prg


def building_threads() -> set[str]:
    """Names of the threads inside an OpenCL program build now (seconds on a loaded machine; a
    stop cannot interrupt one: the daemon names such a thread when it exits without it)."""
    with _lock:
        return set(_building.values())


def clear_cache() -> None:
    """Forget every built program (tests use it)."""
    with _lock:
        _cache.clear()
