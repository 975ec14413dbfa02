"""scipy's BLAS routines by name and dtype, as ``scipy.linalg.blas.get_blas_funcs`` gives them,
without importing scipy.linalg (why: see ``scipy_extension``)."""

from __future__ import annotations

import numpy as np

from appliance.pipeline.scipy_extension import extension

_PREFIXES = {np.dtype(np.float32): "s", np.dtype(np.float64): "d",
             np.dtype(np.complex64): "c", np.dtype(np.complex128): "z"}


def get_blas_funcs(name: str, dtype=np.float64):
    """The BLAS routine ``name`` (``"axpy"``) for ``dtype``: the same Fortran routine object
    ``scipy.linalg.blas`` returns, with its f2py signature."""
    try:
        prefix = _PREFIXES[np.dtype(dtype)]
    except KeyError:
        raise ValueError(f"BLAS has no routines for {np.dtype(dtype)}") from None
    routine = getattr(extension("scipy.linalg", "_fblas"), prefix + name, None)
    if routine is None:
        raise ValueError(f"BLAS function {prefix + name} could not be found")
    return routine
