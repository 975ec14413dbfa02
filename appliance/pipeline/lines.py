"""Interpolation along every line of an array at once (the rows of a 2-D array): the
unrolling's sections and arc lengths are many short lines, and one ``np.interp`` call over
all of them is far faster than one a line."""

from __future__ import annotations

import numpy as np

from appliance.pipeline import parallel


def interp_rows(queries: np.ndarray, x: np.ndarray, y: np.ndarray, valid: np.ndarray | None = None, *,
                first_line: int = 0, spacing: float | None = None) -> np.ndarray:
    """``np.interp(queries[k], x[k, valid[k]], y[k, valid[k]])`` for every row ``k`` at once
    (each row's ``x`` rising on its valid entries, every row with one), NaN outside a row's
    range: the rows are laid end to end, each shifted past the last, so one call does them
    all.

    The rows are laid ``spacing`` apart (default: one more than the widest row's range),
    numbered from ``first_line``: rows cut from a larger array, with that array's spacing
    and their place in it, give exactly what they would as part of it.
    """
    if valid is None:  # every entry: no masking to pay for
        low, high = x.min(axis=1), x.max(axis=1)
    else:
        low, high = np.where(valid, x, np.inf).min(axis=1), np.where(valid, x, -np.inf).max(axis=1)
    if spacing is None:
        spacing = float(np.max(high - low)) + 1.0
    shift = np.arange(first_line, first_line + x.shape[0]) * spacing - low
    shifted = x + shift[:, None]
    points, values_at = shifted.ravel() if valid is None else shifted[valid], np.ravel(y) if valid is None else y[valid]
    at = queries + shift[:, None]
    values = np.empty(at.shape, dtype=np.result_type(values_at, np.float64))

    def rows(part: slice) -> None:
        # Every query is looked up on its own: bands of rows on the pipeline's threads.
        values[part] = np.interp(at[part], points, values_at)

    parallel.map_pieces(rows, parallel.spans(len(at), least=64))
    return np.where((queries < low[:, None]) | (queries > high[:, None]), np.nan, values)
