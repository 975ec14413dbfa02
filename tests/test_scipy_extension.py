"""The pipeline's FFTs, DCTs and axpy on scipy's compiled modules equal scipy's public functions bit for bit."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
import scipy.fft
from scipy.linalg import blas as scipy_blas

from appliance.pipeline import blas, fft
from tests.conftest import subprocess_env


def same(ours: np.ndarray, theirs: np.ndarray) -> bool:
    return ours.dtype == theirs.dtype and ours.shape == theirs.shape and np.array_equal(ours, theirs)


@pytest.fixture(params=[np.float32, np.float64], ids=["float32", "float64"])
def image(request) -> np.ndarray:
    # Odd and even sides, as the pipeline's bounding rectangles and print blocks have.
    return np.random.default_rng(3).normal(size=(37, 50)).astype(request.param)


@pytest.mark.parametrize("norm", [None, "ortho", "forward"])
@pytest.mark.parametrize("workers", [1, 2])
def test_dcts_are_scipys(image, norm, workers):
    spectrum = scipy.fft.dctn(image, type=2, norm=norm, workers=workers)
    assert same(fft.dctn(image, type=2, norm=norm, workers=workers), spectrum)
    assert same(fft.idctn(spectrum, type=2, norm=norm, workers=workers),
                scipy.fft.idctn(spectrum, type=2, norm=norm, workers=workers))
    # In place, as the integration's preconditioner calls it.
    expected = scipy.fft.idctn(spectrum.copy(), type=2, norm=norm, workers=workers, overwrite_x=True)
    assert same(fft.idctn(spectrum.copy(), type=2, norm=norm, workers=workers, overwrite_x=True), expected)


@pytest.mark.parametrize("s", [None, (40, 64), (30, 45)], ids=["as is", "padded", "cut"])
def test_real_2d_transforms_are_scipys(image, s):
    spectrum = scipy.fft.rfft2(image, s=s, workers=2)
    assert same(fft.rfft2(image, s=s, workers=2), spectrum)
    assert same(fft.irfft2(spectrum, s=s, workers=2), scipy.fft.irfft2(spectrum, s=s, workers=2))
    stack = np.stack([image, image[::-1]])  # the ridge stage transforms two slopes at once
    assert same(fft.rfft2(stack, s=s, workers=2), scipy.fft.rfft2(stack, s=s, workers=2))


@pytest.mark.parametrize("n", [None, 64, 30])
def test_1d_transforms_are_scipys(image, n):
    blocks = np.stack([image, 2 * image])  # the quality stage's batch of blocks
    along_rows = scipy.fft.rfft(blocks, n=n, axis=2, workers=2)
    assert same(fft.rfft(blocks, n=n, axis=2, workers=2), along_rows)
    assert same(fft.fft(along_rows, n=n, axis=1, workers=2), scipy.fft.fft(along_rows, n=n, axis=1, workers=2))


def test_sizes_and_frequencies_are_scipys():
    for target in (1, 7, 821, 1000, 1283):
        assert fft.next_fast_len(target) == scipy.fft.next_fast_len(target)
        assert fft.next_fast_len(target, real=True) == scipy.fft.next_fast_len(target, real=True)
    assert same(fft.fftfreq(9, d=0.05), scipy.fft.fftfreq(9, d=0.05))
    assert same(fft.rfftfreq(10, d=0.05), scipy.fft.rfftfreq(10, d=0.05))


def test_axpy_is_scipys_routine():
    routine = blas.get_blas_funcs("axpy", dtype=np.float32)
    assert routine is scipy_blas.get_blas_funcs("axpy", dtype=np.float32)
    x, y = np.arange(5, dtype=np.float32), np.ones(5, dtype=np.float32)
    routine(x, y, a=0.5)  # in place on y, as the integration adds its steps
    assert y.tolist() == [1.0, 1.5, 2.0, 2.5, 3.0]
    with pytest.raises(ValueError, match="no routines"):
        blas.get_blas_funcs("axpy", dtype=np.int32)


def test_bad_arguments_are_refused_as_scipy_refuses_them(image):
    with pytest.raises(ValueError, match="norm"):
        fft.dctn(image, norm="both")
    with pytest.raises(TypeError, match="real"):
        fft.rfft2(image + 1j)
    with pytest.raises(ValueError, match="workers"):
        fft.rfft(image, workers=0)
    with pytest.raises(ValueError, match="data points"):
        fft.rfft(image, n=0)


def test_scipy_fft_imported_after_the_pipeline_shares_its_module():
    # The daemon's simulator imports scipy.fft after the pipeline has loaded pocketfft alone.
    child = ("import numpy as np; from appliance.pipeline import fft; import scipy.fft; "
             "x = np.ones((4, 6), np.float32); "
             "assert np.array_equal(fft.dctn(x, norm='ortho'), scipy.fft.dctn(x, norm='ortho')); print('ok')")
    done = subprocess.run([sys.executable, "-c", child], capture_output=True, text=True, env=subprocess_env(),
                          timeout=60)
    assert done.returncode == 0 and done.stdout.strip() == "ok", done.stderr


def test_a_module_not_where_the_layout_expects_it_is_imported_the_ordinary_way():
    # ``email.utils`` is no compiled file: as after an upgrade that moved one, the package's own import serves.
    from appliance.pipeline.scipy_extension import extension

    assert extension("email", "utils") is sys.modules["email.utils"]
