"""Leave a process that imported Blender as a Python module (``pip install bpy``) with the right exit code.

Why this exists (measured on bpy 4.2.23, 4.5.17 and 5.0.1, Linux, CPython 3.11; see
``docs/blender_versions.md``): the bpy module shuts Blender down from the ``bpy`` module object's
deallocation at interpreter finalization. Any Python callable that Blender's C side holds a strong
reference to and whose ``__globals__`` reach ``bpy`` — a function in ``bpy.app.handlers``, the
``update=`` callback of a ``bpy.props`` property (bpy 4.2 keeps those even after
``unregister_class``), even a class pinned by ``typing``'s cache — keeps that module alive, so Blender
is never shut down, and libc's exit handlers then run Blender's C++ static destructors on a live
Blender:

* bpy 4.2: ``~SpaceType`` frees Python-defined panel types through ``PyGILState_Ensure`` after Python
  is gone → SIGSEGV, exit status 139 (−11 from ``subprocess``), *after* all outputs were written;
* bpy 4.5: ``~GlobalState`` destroys the condition variable the audio-device "delayed close" thread
  still waits on → ``pthread_cond_destroy`` blocks forever;
* bpy 5.0: exits normally.

Unregistering the add-on is not enough on 4.2 (the property callbacks stay referenced), and the
pinning can come from code that is not ours, so the one exit that every build survives is to finish
the Python-level shutdown ourselves and then leave without running the C exit handlers:
:func:`exit_process` joins non-daemon threads and runs the ``atexit`` callbacks (as the interpreter
would), flushes Python's and C's stdio buffers (Blender prints through C ``printf``, which a pipe
buffers), removes Blender's per-session temporary directory (Blender's own shutdown would), then
``os._exit(status)``. It does this only under the bpy module; in plain Python and inside a Blender
executable (``blender --background --python …``, whose own shutdown works) it raises
``SystemExit(status)``. The same path runs on every version, so the normal suite (5.0) tests it.

This module imports nothing from Blender (it looks at ``sys.modules``) and is safe to import anywhere.
"""

from __future__ import annotations

import atexit
import ctypes
import os
import shutil
import sys
import threading
import traceback
from collections.abc import Callable
from typing import NoReturn

__all__ = ["exit_process", "exit_status", "is_bpy_module", "run_and_exit"]


def exit_status(value: object) -> int:
    """The process exit status for ``value`` as ``sys.exit(value)`` means it, never masking a failure.

    ``None`` → 0; an int in 0..255 → itself; any other int (which the OS would truncate, 256 → 0) → 1;
    anything else (a message) → 1 (the caller prints it).
    """
    if value is None:
        return 0
    if isinstance(value, int):  # bool included: True → 1
        return int(value) if 0 <= value <= 255 else 1
    return 1


def is_bpy_module() -> bool:
    """True when ``bpy`` is imported as the Python module (not inside a Blender executable)."""
    bpy = sys.modules.get("bpy")
    if bpy is None:
        return False
    app = getattr(bpy, "app", None)
    return app is not None and not getattr(app, "binary_path", "")


def _join_threads() -> None:
    main = threading.main_thread()
    for t in threading.enumerate():
        if t is not main and not t.daemon and t is not threading.current_thread():
            t.join()


def _flush_python() -> None:
    for stream in (sys.stdout, sys.stderr, sys.__stdout__, sys.__stderr__):
        try:
            if stream is not None:
                stream.flush()
        except (OSError, ValueError):  # closed stream, broken pipe: nothing left to save
            pass


def _flush_c_stdio() -> None:
    try:
        libc = ctypes.CDLL(None)  # the process's own C library (Linux, macOS)
        libc.fflush(None)  # fflush(NULL) flushes every C output stream
    except (OSError, TypeError, AttributeError):  # Windows: no "current process" CDLL (CDLL(None) is a TypeError)
        pass


def _remove_blender_tempdir() -> None:
    bpy = sys.modules.get("bpy")
    try:
        path = bpy.app.tempdir if bpy is not None else ""
    except (AttributeError, RuntimeError):
        return
    path = path.rstrip("/\\")
    if path and os.path.basename(path).startswith("blender_") and os.path.isdir(path):
        shutil.rmtree(path, ignore_errors=True)


def exit_process(status: object = 0) -> NoReturn:
    """End the process with ``exit_status(status)`` after an orderly Python-level shutdown.

    A non-integer ``status`` is printed to stderr first, like ``sys.exit("message")``. Under the bpy
    module this never returns and never runs Blender's C exit handlers (see the module docstring);
    elsewhere it raises ``SystemExit``. Call it when every output file is closed.
    """
    code = exit_status(status)
    if status is not None and not isinstance(status, int):
        print(status, file=sys.stderr)
    if not is_bpy_module():
        raise SystemExit(code)
    try:
        _join_threads()
        atexit._run_exitfuncs()  # what Py_Finalize would run first (logging.shutdown, tempfile, …)
        _remove_blender_tempdir()
    finally:
        _flush_python()
        _flush_c_stdio()
        os._exit(code)


def run_and_exit(main: Callable[[], object]) -> NoReturn:
    """Run ``main()`` and exit with its result, as the interpreter would treat a script's end.

    The return value or a ``SystemExit`` code becomes the exit status (argparse's usage errors give
    2); an uncaught exception prints its traceback and gives 1, ``KeyboardInterrupt`` 130.
    """
    try:
        status = main()
    except SystemExit as exc:
        status = exc.code
    except KeyboardInterrupt:
        traceback.print_exc()
        status = 130
    except BaseException:  # noqa: BLE001 - the interpreter's own behaviour for an uncaught exception
        traceback.print_exc()
        status = 1
    exit_process(status)
