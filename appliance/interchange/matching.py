"""Verification: a print or template against another, by Bozorth3 at a configured threshold.

A reference comes as bytes: a PNG or WSQ print at 500 ppi, or an ISO/IEC 19794-2:2005
minutiae template. Anything else, a print at another resolution, or an image in which
MINDTCT finds too few minutiae to be a fingerprint, is ``BadInput`` naming it.
"""

from __future__ import annotations

import io
from typing import Any

import numpy as np
import PIL.Image

from appliance.errors import BadInput
from appliance.interchange import nbis_engine
from appliance.interchange.resolution import is_matching_resolution
from appliance.interchange.wsq import decode_wsq, wsq_ppi

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
WSQ_MAGIC = b"\xff\xa0"
TEMPLATE_MAGIC = b"FMR\x00"
# Fewer minutiae than this and Bozorth3's score means nothing: not a usable fingerprint.
MIN_MINUTIAE = 8


def _check_ppi(ppi: float | None, *, what: str) -> None:
    if ppi is None:
        raise BadInput(f"{what} declares no resolution; it must be a 500 ppi print", field=what)
    if not is_matching_resolution(ppi):
        raise BadInput(f"{what} is at {ppi:.0f} ppi; it must be a 500 ppi print", field=what)


def _png_print(data: bytes, *, what: str) -> np.ndarray:
    try:
        with PIL.Image.open(io.BytesIO(data), formats=["PNG"]) as image:
            dpi = image.info.get("dpi")
            image = image.convert("L")
    except Exception:  # Pillow raises many types for broken files
        raise BadInput(f"{what} is not a readable PNG", field=what) from None
    _check_ppi(float(dpi[0]) if dpi else None, what=what)
    return np.array(image, dtype=np.uint8)


def minutiae_of(data: bytes, *, what: str = "reference") -> tuple[Any, str]:
    """The minutiae of a reference and its kind (``png``, ``wsq`` or ``iso19794-2``)."""
    if data.startswith(TEMPLATE_MAGIC):
        found, kind = nbis_engine.load_template(data, what=what), "iso19794-2"
    else:
        if data.startswith(WSQ_MAGIC):
            image, kind = decode_wsq(data, what=what), "wsq"
            declared = wsq_ppi(data)
            if declared is not None:  # WSQ without a NISTCOM comment is 500 ppi by the FBI's rule
                _check_ppi(declared, what=what)
        elif data.startswith(PNG_MAGIC):
            image, kind = _png_print(data, what=what), "png"
        else:
            raise BadInput(f"{what} must be a PNG or WSQ print at 500 ppi or an ISO/IEC 19794-2 template", field=what)
        found = nbis_engine.minutiae(image, what=what)
    count = nbis_engine.minutiae_count(found)
    if count < MIN_MINUTIAE:
        raise BadInput(f"{what} does not look like a fingerprint: {count} minutiae (at least {MIN_MINUTIAE})",
                       field=what)
    return found, kind


def verify(probe, reference, *, threshold: int) -> dict[str, Any]:
    """Bozorth3's score of two minutiae sets and the decision at ``threshold``."""
    score = nbis_engine.bozorth3(probe, reference)
    return {"score": score, "threshold": threshold, "decision": "match" if score >= threshold else "no_match",
            "minutiae": [nbis_engine.minutiae_count(probe), nbis_engine.minutiae_count(reference)]}
