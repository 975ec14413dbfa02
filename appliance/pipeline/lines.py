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
    range (``RowInterpolator``, once)."""
    return RowInterpolator(queries, x, valid, first_line=first_line, spacing=spacing)(y)


class RowInterpolator:
    """Interpolation of values along the rows of ``x`` (each rising on its ``valid``
    entries, every row with one) at ``queries`` (rows, q): ``interp_rows`` for several
    arrays of values at the same places, the places worked out once.

    The rows are laid end to end, each shifted past the last, so one ``np.interp`` call
    does them all: ``spacing`` apart (default: one more than the widest row's range),
    numbered from ``first_line``, so that rows cut from a larger array, with that array's
    spacing and their place in it, give exactly what they would as part of it.
    """

    def __init__(self, queries: np.ndarray, x: np.ndarray, valid: np.ndarray | None = None, *,
                 first_line: int = 0, spacing: float | None = None):
        if valid is None:  # every entry: no masking to pay for
            low, high = x.min(axis=1), x.max(axis=1)
        else:
            low, high = np.where(valid, x, np.inf).min(axis=1), np.where(valid, x, -np.inf).max(axis=1)
        if spacing is None:
            spacing = float(np.max(high - low)) + 1.0
        shift = np.arange(first_line, first_line + x.shape[0]) * spacing - low
        shifted = np.add(x, shift[:, None], order="C")  # rows end to end: ravelled without a copy
        self._valid = valid
        self._points = shifted.ravel() if valid is None else shifted[valid]
        self._at = queries + shift[:, None]
        # (rows, q) bool: the queries outside their row's range.
        self.outside = (queries < low[:, None]) | (queries > high[:, None])

    def __call__(self, y: np.ndarray, *, outside: float | None = np.nan) -> np.ndarray:
        """``y`` (shaped as ``x``) at the queries, ``outside`` outside a row's range (None:
        whatever the rows laid end to end give there, for a caller that fills those itself)."""
        values_at = np.ravel(y) if self._valid is None else y[self._valid]
        values = np.empty(self._at.shape, dtype=np.result_type(values_at, np.float64))

        def rows(part: slice) -> None:
            # Every query is looked up on its own: bands of rows on the pipeline's threads.
            values[part] = np.interp(self._at[part], self._points, values_at)

        parallel.map_pieces(rows, parallel.spans(len(self._at), least=64))
        return values if outside is None else np.where(self.outside, outside, values)
