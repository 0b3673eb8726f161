"""Make pythonfmu 0.7.0's binary survive the exit of the process that loaded it (Linux).

The defect, in pythonfmu's ``PySlaveInstance.cpp``: the library keeps its interpreter guard in a
global ``std::shared_ptr<PyState>`` and resets it from a function marked
``__attribute__((destructor))`` (``finalizePythonInterpreter``). The library has
``STB_GNU_UNIQUE`` symbols (``readelf --dyn-syms``), so glibc never unloads it: ``dlclose`` is a
no-op and the library lives until the process exits. At exit glibc first runs the destructors
of C++ globals (``__cxa_atexit``: the ``shared_ptr`` is destroyed, its control block freed) and
only then the ``destructor`` functions (``_dl_fini``): ``finalizePythonInterpreter`` assigns to
the destroyed ``shared_ptr`` and decrements the reference count inside the freed block.
valgrind reports that invalid access in every process that created an instance; when the freed
block sits in one of malloc's doubly linked bins, the count overlaps the bin's back pointer and
glibc aborts with "corrupted double-linked list" (every time for a libcosim closed loop followed
by an fmpy one in one script; tests/test_exit.py shows both).

The remedy is to reset the pointer while it is still alive: :func:`guard` (called by every
instance, ``table_slave.TableSlave``) registers the library's own ``finalizePythonInterpreter``
with ``__cxa_atexit`` at the library's first instantiation.
Exit handlers run in the reverse order of registration, and the global's destructor was
registered when the library was loaded, so ours runs first: the ``PyState`` is released
properly, and the global's destructor and the late call then find an empty pointer. The
registered function is plain C and needs no Python at exit, so it is right whichever side
started the interpreter: a Python host (fmpy, libcosimpy), where ``PyState`` owns nothing but a
finished thread, or a C/C++ host (Ecos, libcosim's CLI), where it owns the interpreter and its
release runs ``Py_Finalize`` as pythonfmu intends. The library is opened again with
``RTLD_NODELETE`` so that the registered address stays valid even for a build of pythonfmu that
could be unloaded.

Windows needs nothing: there the DLL's ``DllMain`` detach runs before its globals' destructors.
Nothing here may raise: pythonfmu turns an exception in a slave's constructor into ``fmi2Fatal``.
"""

from __future__ import annotations

import ctypes
import os
import sys
from pathlib import Path

#: Library path -> its handle, once registered; kept so the handle is never released.
_GUARDED: dict[str, ctypes.CDLL] = {}


def library_path(resources: str, model_identifier: str) -> Path:
    """The FMU's Linux binary, from the instance's resources folder ``<fmu>/resources``.

    Not from the entry script's ``__file__``: pythonfmu runs that script in the namespace of the
    module first imported, so for a second copy of the FMU it names the first copy's folder.
    """
    return Path(resources).resolve().parent / "binaries" / "linux64" / f"{model_identifier}.so"


def guard(resources: str | None, model_identifier: str | None) -> bool:
    """Register the exit-order remedy for this FMU's library, once per library and process.
    Returns whether the library is guarded (``False``: not Linux, or not a pythonfmu binary,
    as for a slave made outside an FMU)."""
    if not (sys.platform.startswith("linux") and resources and model_identifier):
        return False
    path = str(library_path(resources, model_identifier))
    if path in _GUARDED:
        return True
    try:
        library = ctypes.CDLL(path, mode=os.RTLD_NOW | os.RTLD_NODELETE)
        finalize = ctypes.cast(library.finalizePythonInterpreter, ctypes.c_void_p).value
        register = ctypes.CDLL(None).__cxa_atexit
    except (OSError, AttributeError):
        return False  # another build of the binary: nothing known to guard
    register.argtypes = (ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p)
    register.restype = ctypes.c_int
    # dso_handle NULL: run at exit only, never at some library's dlclose. The one argument
    # passed is ignored by the argument-less function (x86-64 and AArch64 calling conventions).
    if register(finalize, None, None) != 0:
        return False
    _GUARDED[path] = library
    return True
