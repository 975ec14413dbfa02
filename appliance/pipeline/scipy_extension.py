"""scipy's compiled modules loaded without the Python packages around them.

``import scipy.fft`` or ``from scipy.linalg import blas`` first runs those packages'
``__init__``: scipy.fft's loads scipy.special (for its FFTLog), and both load scipy's
array-API layer, which copies numpy's namespace name by name and so imports numpy.f2py,
numpy.ma, numpy.testing, numpy.random and numpy.polynomial. That was 0.3 s of CPU in every
``reconstruct``, for a DCT, a few FFTs and an axpy. The compiled modules behind those
functions (pocketfft's ``pypocketfft``, BLAS's ``_fblas``) need nothing but numpy, so they
are loaded here from the installed scipy's own files, under their own names, just as
``import`` would load them; the same code then runs on the same arguments, so results are
bit for bit those of the public functions (``tests/test_scipy_extension.py`` compares them).
"""

from __future__ import annotations

import functools
import importlib
import importlib.machinery
import importlib.util
import sys
from pathlib import Path
from types import ModuleType


@functools.cache
def extension(package: str, name: str) -> ModuleType:
    """The compiled module ``package.name`` of an installed package, without importing ``package``.

    Where the package is imported already, its own module is returned. Where the compiled
    file is not where this scipy keeps it (another layout, after an upgrade), the module is
    imported the ordinary way, package and all: slower to start, the same results.
    """
    qualified = f"{package}.{name}"
    if qualified in sys.modules:
        return sys.modules[qualified]
    top = importlib.util.find_spec(package.split(".")[0])  # finds the folder; runs nothing
    if top is None or not top.submodule_search_locations:
        raise ImportError(f"{package.split('.')[0]} is not installed", name=qualified)
    for root in top.submodule_search_locations:
        folder = Path(root).joinpath(*package.split(".")[1:])
        for suffix in importlib.machinery.EXTENSION_SUFFIXES:
            path = folder / f"{name}{suffix}"
            if path.is_file():
                loader = importlib.machinery.ExtensionFileLoader(qualified, str(path))
                spec = importlib.util.spec_from_file_location(qualified, path, loader=loader)
                module = importlib.util.module_from_spec(spec)
                loader.exec_module(module)
                return module
    return importlib.import_module(qualified)
