"""Verification: a print or template against another, by Bozorth3 at a configured threshold.

A reference comes as bytes: a PNG or WSQ print at 500 ppi, or an ISO/IEC 19794-2:2005
minutiae template. Anything else, a print at another resolution, or an image in which
MINDTCT finds too few minutiae to be a fingerprint, is ``BadInput`` naming it.
"""

from __future__ import annotations

from typing import Any

from appliance.errors import BadInput
from appliance.interchange import iso19794_2, nbis_engine
from appliance.interchange.reference_worker import PNG_MAGIC, WSQ_MAGIC, reference_template

# Fewer minutiae than this and Bozorth3's score means nothing: not a usable fingerprint.
MIN_MINUTIAE = 8


def minutiae_of(data: bytes, *, what: str = "reference") -> tuple[Any, str]:
    """The minutiae of a reference and its kind (``png``, ``wsq`` or ``iso19794-2``). A print
    is decoded and its minutiae found in a child process (``reference_worker``): its bytes
    come from outside, and NBIS's C code is what reads them."""
    if data.startswith(iso19794_2.FORMAT_ID):
        return _enough(nbis_engine.load_template(data, what=what), what=what), "iso19794-2"
    # Checked before a child is started for nothing.
    kind = "wsq" if data.startswith(WSQ_MAGIC) else "png" if data.startswith(PNG_MAGIC) else None
    if kind is None:
        raise BadInput(f"{what} must be a PNG or WSQ print at 500 ppi or an ISO/IEC 19794-2 template", field=what)
    nbis_engine.require()
    template = reference_template(data, what=what)
    return _enough(nbis_engine.load_template(template, what=what), what=what), kind


def _enough(found, *, what: str):
    count = nbis_engine.minutiae_count(found)
    if count < MIN_MINUTIAE:
        raise BadInput(f"{what} does not look like a fingerprint: {count} minutiae (at least {MIN_MINUTIAE})",
                       field=what)
    return found


def verify(probe, reference, *, threshold: int) -> dict[str, Any]:
    """Bozorth3's score of two minutiae sets and the decision at ``threshold``."""
    score = nbis_engine.bozorth3(probe, reference)
    return {"score": score, "threshold": threshold, "decision": "match" if score >= threshold else "no_match",
            "minutiae": [nbis_engine.minutiae_count(probe), nbis_engine.minutiae_count(reference)]}
