"""NIST's NFIQ 2, MINDTCT and Bozorth3, through the ``nbis-py`` bindings.

``nbis-py`` ships x86-64 wheels only. Where it cannot be imported, ``AVAILABLE`` is False,
``UNAVAILABLE_REASON`` says why, NFIQ 2 scores are ``None`` with that reason, and the
minutiae functions raise ``NbisUnavailable`` (a 503 over REST).

Prints go in as ``(H, W)`` uint8 arrays at 500 ppi, ridges dark on white. The extractors
load NFIQ 2's model (about 0.3 s) once per process, on first use or ahead of it (``prepare_nfiq2``).
"""

from __future__ import annotations

import dataclasses
import functools
import os
import threading
from typing import TYPE_CHECKING

from appliance.errors import ApplianceError, BadInput
from appliance.interchange import iso19794_2
from appliance.interchange.resolution import PPI

if TYPE_CHECKING:
    import numpy as np

try:
    import nbis as _nbis
except ImportError as exc:  # no wheel for this platform
    _nbis = None
    UNAVAILABLE_REASON: str | None = f"NFIQ 2 unavailable: nbis-py is not installed on this platform ({exc})"
else:
    UNAVAILABLE_REASON = None

AVAILABLE = _nbis is not None
_KIND_NAMES = {} if _nbis is None else {_nbis.MinutiaKind.RIDGE_ENDING: "ridge_ending",
                                         _nbis.MinutiaKind.BIFURCATION: "bifurcation"}
# The bindings' extractors are shared; one call at a time keeps the C libraries' state sane.
_lock = threading.Lock()
# Sides a print may have (pixels at 500 ppi): MINDTCT overruns its stack on a side of 9-11
# pixels, which kills the process, and a finger's rolled print is under 2 inches a side.
MIN_PRINT_SIDE_PX = 64
MAX_PRINT_SIDE_PX = 4096


class NbisUnavailable(ApplianceError):
    problem_type = "nbis_unavailable"
    title = "NIST biometric software unavailable on this platform"
    status = 503


@dataclasses.dataclass(frozen=True)
class Nfiq2:
    """An NFIQ 2 outcome: ``score`` 0-100, or None with ``reason`` (not installed, or the
    algorithm could not score the print, as with one too blurred to show minutiae).

    ``attempted`` tells the two apart for the records (ISO/IEC 19794-4 and ANSI/NIST-ITL
    code 254 for not attempted, 255 for a failed attempt). ``features`` are the native
    quality measures the score's random forest weighs (``FDA_Bin10_Mean``, ``OCL_Bin10_StdDev``,
    ``FingerJetFX_MinutiaeCount``, ...): what tells why two prints score apart.
    """

    score: int | None
    reason: str | None = None
    attempted: bool = True
    actionable: dict[str, float] = dataclasses.field(default_factory=dict)
    features: dict[str, float] = dataclasses.field(default_factory=dict)


def record_quality(score: int | None, *, attempted: bool) -> int:
    """The quality byte of ISO/IEC 19794-4 and ANSI/NIST-ITL FQM: the score, else 255 for a
    failed attempt and 254 for none."""
    if score is not None:
        return score
    return 255 if attempted else 254


@functools.cache
def _extractor(with_nfiq2: bool):
    settings = _nbis.NbisExtractorSettings(
        min_quality=0.0, get_center=False, check_fingerprint=False, compute_nfiq2=with_nfiq2, ppi=PPI
    )
    return _nbis.new_nbis_extractor(settings)


def prepare_nfiq2() -> None:
    """Start building NFIQ 2's model (about 0.3 s of CPU) on a thread of its own, in idle time.

    The bindings let go of the GIL while NIST's library builds it, so a process that will
    score a print reads and reconstructs meanwhile; ``nfiq2`` waits for the build to end.
    The thread runs only on a core the rest of the process leaves idle (``idle_priority``):
    at the ordinary priority it took a core from the frames' decoding and the pipeline's
    threads, which the person at the kiosk waits for first.
    """
    if _nbis is not None:
        threading.Thread(target=_build_nfiq2_model, name="nfiq2-model", daemon=True).start()


def idle_priority() -> None:
    """The calling thread runs only when its process's other threads leave a core idle.

    Linux's ``SCHED_IDLE`` policy, which a thread can take but not give up again. Kernels
    schedule each session (autogroup) or cgroup as one, so it yields to its own process,
    not to another session's load. Elsewhere the thread keeps its priority.
    """
    try:
        os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))
    except (AttributeError, OSError):  # not Linux, or a policy the system refuses
        pass


def _build_nfiq2_model() -> None:
    idle_priority()
    with _lock:
        try:
            _extractor(True)
        except _nbis.NbisError:
            pass  # nfiq2() tries again and reports why the print has no score


def require() -> None:
    """``NbisUnavailable`` (a 503 over REST) where the bindings are not installed."""
    if _nbis is None:
        raise NbisUnavailable(UNAVAILABLE_REASON or "nbis-py unavailable")


def check_print_size(width: int, height: int, *, what: str) -> None:
    """``BadInput`` naming ``what`` unless both sides are ``MIN_PRINT_SIDE_PX`` to
    ``MAX_PRINT_SIDE_PX``: what every print must be before MINDTCT or NFIQ 2 sees it."""
    if not all(MIN_PRINT_SIDE_PX <= side <= MAX_PRINT_SIDE_PX for side in (width, height)):
        raise BadInput(f"{what} must be {MIN_PRINT_SIDE_PX} to {MAX_PRINT_SIDE_PX} pixels on each side at 500 ppi, "
                       f"got {width} x {height}", field=what)


def _png(image: np.ndarray, *, what: str = "print") -> bytes:
    # Imported here: reconstruct starts NFIQ 2's model (``prepare_nfiq2``) before numpy and
    # OpenCV load, so that the model builds while they do.
    import cv2
    import numpy as np

    if image.dtype != np.uint8 or image.ndim != 2:
        raise BadInput(f"a print must be an 8-bit greyscale image, got {image.dtype} with shape {image.shape}")
    check_print_size(image.shape[1], image.shape[0], what=what)
    ok, encoded = cv2.imencode(".png", image)
    if not ok:
        raise BadInput("the print could not be encoded")
    return encoded.tobytes()


def nfiq2(image: np.ndarray) -> Nfiq2:
    """NFIQ 2 (ISO/IEC 29794-4) of a 500 ppi print."""
    if _nbis is None:
        return Nfiq2(score=None, reason=UNAVAILABLE_REASON, attempted=False)
    try:
        data = _png(image)
    except BadInput as exc:  # a print NFIQ 2 cannot take (one too small) has no score, and says why
        return Nfiq2(score=None, reason=f"NFIQ 2 could not score the print: {exc}")
    with _lock:
        try:
            quality = _extractor(True).extract_minutiae(data).quality()
        except _nbis.NbisError as exc:
            return Nfiq2(score=None, reason=f"NFIQ 2 could not score the print ({type(exc).__name__})")
    return Nfiq2(score=int(quality.score), actionable={v.name: float(v.value) for v in quality.actionable},
                 features={v.name: float(v.value) for v in quality.features})


def minutiae(image: np.ndarray, *, what: str = "print"):
    """MINDTCT's minutiae of a 500 ppi print (an ``nbis.Minutiae``); ``BadInput`` naming
    ``what`` for an image MINDTCT cannot take."""
    require()
    data = _png(image, what=what)
    with _lock:
        try:
            return _extractor(False).extract_minutiae(data)
        except _nbis.NbisError as exc:
            raise BadInput(f"no minutiae could be extracted from the print ({type(exc).__name__})") from None


class NoMinutiae(ApplianceError):
    problem_type = "no_minutiae"
    title = "No minutiae found in the print"
    status = 422


def iso19794_2_template(image: np.ndarray, *, finger: int = 0, quality: int = 0, capture_device_id: int = 0) -> bytes:
    """The ISO/IEC 19794-2:2005 minutiae record of a 500 ppi print: MINDTCT's minutiae,
    ``finger`` its position code, ``quality`` 0-100, ``capture_device_id`` 0-4095 (0
    unreported); ``NoMinutiae`` if it has none.

    Written by our own ``iso19794_2`` writer: the bindings' own (``to_iso_19794_2_2005``)
    leaves out the resolution, the number of views, two bytes of the view's header and the
    extended data length, so a reader that follows the standard finds no minutiae in it.
    """
    found = minutiae(image)
    with _lock:
        listed = found.get()
        if not listed:
            raise NoMinutiae("MINDTCT found no minutiae in the print, so there is no template to write")
        # A view holds at most 255: the most reliable. MINDTCT's reliability 0-1 goes on
        # the record's 1-100 (0 would say "not reported").
        if len(listed) > iso19794_2.MAX_MINUTIAE:
            listed = sorted(listed, key=lambda m: -m.reliability())[: iso19794_2.MAX_MINUTIAE]
        points = tuple(
            iso19794_2.Minutia(m.x(), m.y(), m.angle(), _KIND_NAMES[m.kind()],
                               min(100, max(1, round(100 * m.reliability()))))
            for m in listed
        )
    height, width = image.shape
    return iso19794_2.minutiae_record(iso19794_2.MinutiaeRecord(
        width_px=width, height_px=height, ppi=PPI, finger=finger, quality=quality, minutiae=points,
        capture_device_id=capture_device_id))


def load_template(data: bytes, *, what: str = "template"):
    """An ISO/IEC 19794-2:2005 record's first finger view as minutiae; ``BadInput`` naming
    the field at fault if it is not a valid 500 ppi record."""
    require()
    record = iso19794_2.read_minutiae_record(data, what=what)
    if not record.minutiae:
        raise BadInput(f"{what} holds no minutiae", field=what)
    with _lock:
        try:
            return _extractor(False).load_iso_19794_2_2005(_bindings_layout(record))
        except _nbis.NbisError as exc:
            detail = exc.args[0] if exc.args else type(exc).__name__
            raise BadInput(f"{what} could not be read by NBIS: {detail}", field=what) from None


def _bindings_layout(record: iso19794_2.MinutiaeRecord) -> bytes:
    """The record in the layout the bindings read (their writer's): the 24-byte header
    with resolution and view count 0, two bytes (0, the minutiae count) for the view's
    header, the six-byte minutiae with quality on 0-63, no extended data length. A
    minutia of type "other" is read as a ridge ending (Bozorth3 ignores the type)."""
    body = bytearray([0, len(record.minutiae)])
    for m in record.minutiae:
        body += iso19794_2.packed_minutia(m, round(m.quality * 63 / 100))
    header = iso19794_2.RECORD_HEADER.pack(iso19794_2.FORMAT_ID, iso19794_2.VERSION,
                                           iso19794_2.RECORD_HEADER.size + len(body), 0,
                                           record.width_px, record.height_px, 0, 0, 0, 0)
    return header + bytes(body)


def bozorth3(probe, reference) -> int:
    """Bozorth3's similarity of two minutiae sets (higher is more alike; about 40 and up is a match)."""
    require()
    with _lock:
        return int(probe.compare(reference))


def minutiae_count(found) -> int:
    with _lock:
        return len(found.get())
