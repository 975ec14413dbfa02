"""The one resolution prints and templates are matched at: minutiae distances are in
pixels, so Bozorth3 compares like with like only at 500 ppi."""

from __future__ import annotations

PPI = 500.0
PPI_TOLERANCE = 0.02  # 490-510 ppi pass as 500


def is_matching_resolution(ppi: float) -> bool:
    """Whether ``ppi`` passes as the 500 ppi every print and template is matched at."""
    return abs(ppi / PPI - 1) <= PPI_TOLERANCE
