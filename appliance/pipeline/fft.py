"""The part of ``scipy.fft`` the pipeline uses, on scipy's own pocketfft without scipy.fft's import.

Same names, arguments and results (bit for bit) as ``scipy.fft``'s functions of the same
name for the arguments the pipeline passes: ``next_fast_len``, ``fftfreq``, ``rfftfreq``,
``fft``, ``rfft``, ``rfft2``, ``irfft2``, ``dctn``, ``idctn``; ``norm`` is ``"backward"``,
``"ortho"`` or ``"forward"``, ``workers`` a count of threads (default 1). Why not
``import scipy.fft``: see ``scipy_extension``.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence

import numpy as np

from appliance.pipeline.scipy_extension import extension

_pocketfft = extension("scipy.fft._pocketfft", "pypocketfft")

# pocketfft's normalisation codes: 0 none, 1 by sqrt(n), 2 by n, of the forward transform;
# the backward one takes the complement (``norm`` names where the 1/n goes).
_FORWARD_NORMALISATION = {None: 0, "backward": 0, "ortho": 1, "forward": 2}

fftfreq = np.fft.fftfreq  # scipy.fft's own for numpy arrays
rfftfreq = np.fft.rfftfreq


@functools.cache
def next_fast_len(target: int, real: bool = False) -> int:
    """The smallest length at least ``target`` whose transforms are fast (5-smooth, or 11 for complex)."""
    return _pocketfft.good_size(target, real)


def _normalisation(norm: str | None, forward: bool) -> int:
    try:
        code = _FORWARD_NORMALISATION[norm]
    except KeyError:
        raise ValueError(f"norm must be 'backward', 'ortho' or 'forward', got {norm!r}") from None
    return code if forward else 2 - code


def _floating(x) -> np.ndarray:
    """``x`` as an aligned native-order float or complex array (integers as float64), as scipy.fft takes it."""
    x = np.asarray(x)
    if x.dtype == np.float16:
        return x.astype(np.float32)
    if x.dtype.kind not in "fc":
        return x.astype(np.float64)
    return np.array(x, dtype=x.dtype.newbyteorder("="), copy=None if x.flags.aligned else True)


def _axes(x: np.ndarray, axes: Sequence[int]) -> list[int]:
    return [axis % x.ndim for axis in axes]


def _sized(x: np.ndarray, shape: Sequence[int], axes: Sequence[int]) -> np.ndarray:
    """``x`` cut or zero-padded to ``shape`` along ``axes`` (a view when only cut)."""
    if any(n < 1 for n in shape):
        raise ValueError(f"invalid number of data points {tuple(shape)}")
    index = [slice(None)] * x.ndim
    padded = list(x.shape)
    for n, axis in zip(shape, axes):
        index[axis] = slice(0, min(n, x.shape[axis]))
        padded[axis] = n
    if all(n <= x.shape[axis] for n, axis in zip(shape, axes)):
        return x[tuple(index)]
    out = np.zeros(padded, x.dtype)
    out[tuple(index)] = x[tuple(index)]
    return out


def _workers(workers: int | None) -> int:
    if workers is None:
        return 1
    if workers < 1:
        raise ValueError(f"workers must be a positive count of threads, got {workers}")
    return workers


def _along(x: np.ndarray, n: int | None, axis: int) -> tuple[np.ndarray, list[int]]:
    """``x`` cut or zero-padded to ``n`` along ``axis`` (as is without ``n``), and that axis in a list."""
    axes = _axes(x, (axis,))
    return (x if n is None else _sized(x, (n,), axes)), axes


def fft(x, n: int | None = None, axis: int = -1, norm: str | None = None, *, workers: int | None = None):
    """Discrete Fourier transform along ``axis``, cut or zero-padded to ``n``."""
    x, axes = _along(_floating(x), n, axis)
    return _pocketfft.c2c(x, axes, True, _normalisation(norm, True), None, _workers(workers))


def rfft(x, n: int | None = None, axis: int = -1, norm: str | None = None, *, workers: int | None = None):
    """Transform of real ``x`` along ``axis`` (its non-negative frequencies), cut or zero-padded to ``n``."""
    x, axes = _along(_real(x), n, axis)
    return _pocketfft.r2c(x, axes, True, _normalisation(norm, True), None, _workers(workers))


def _real(x) -> np.ndarray:
    x = _floating(x)
    if x.dtype.kind == "c":
        raise TypeError("x must be a real sequence")
    return x


def rfft2(x, s: Sequence[int] | None = None, axes: Sequence[int] = (-2, -1), norm: str | None = None, *,
          workers: int | None = None):
    """2-D transform of real ``x`` over ``axes``, cut or zero-padded to ``s``."""
    x = _real(x)
    axes = _axes(x, axes)
    if s is not None:
        x = _sized(x, s, axes)
    return _pocketfft.r2c(x, axes, True, _normalisation(norm, True), None, _workers(workers))


def irfft2(x, s: Sequence[int] | None = None, axes: Sequence[int] = (-2, -1), norm: str | None = None, *,
           workers: int | None = None):
    """Inverse of ``rfft2``: real output of shape ``s`` over ``axes`` (the last one's length
    ``2 * (m - 1)`` from ``m`` frequencies when ``s`` is not given)."""
    x = np.asarray(x)
    x = _floating(x if x.dtype.kind == "c" else x + 0j)
    axes = _axes(x, axes)
    shape = [x.shape[axis] for axis in axes] if s is None else list(s)
    if s is None:
        shape[-1] = (x.shape[axes[-1]] - 1) * 2
    last = shape[-1]
    shape[-1] = last // 2 + 1
    x = _sized(x, shape, axes)
    return _pocketfft.c2r(x, axes, last, False, _normalisation(norm, False), None, _workers(workers))


def _dctn(forward: bool, x, type: int, norm: str | None, overwrite_x: bool, workers: int | None):
    original = x
    x = _floating(x)
    if x.dtype.kind == "c":
        raise TypeError("x must be real: the pipeline's DCTs are of real images")
    if type not in (1, 2, 3, 4):
        raise ValueError(f"DCT type must be 1, 2, 3 or 4, got {type}")
    if not forward and type in (2, 3):
        type = 5 - type  # the inverse of a type-2 DCT is a type-3 one, and back
    copied = x is not original and x.base is None
    out = x if overwrite_x or copied else None
    return _pocketfft.dct(x, type, list(range(x.ndim)), _normalisation(norm, forward), out, _workers(workers), None)


def dctn(x, type: int = 2, norm: str | None = None, overwrite_x: bool = False, *, workers: int | None = None):
    """N-D discrete cosine transform over every axis of real ``x``."""
    return _dctn(True, x, type, norm, overwrite_x, workers)


def idctn(x, type: int = 2, norm: str | None = None, overwrite_x: bool = False, *, workers: int | None = None):
    """Inverse of ``dctn``."""
    return _dctn(False, x, type, norm, overwrite_x, workers)
