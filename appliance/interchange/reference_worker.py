"""A reference print from outside (PNG or WSQ), read in a process of its own.

NBIS's WSQ decoder and MINDTCT are C code fed with a client's bytes. A WSQ file with one
byte changed in its coded data made the decoder overrun memory and killed the daemon
(SIGSEGV, no log line); a frame header declaring 13000 x 13000 pixels took 10 s and 1.4 GB
with the GIL held; a 4096 x 4096 noise image kept NBIS's lock, which every capture needs for
NFIQ 2, for six minutes. So a child process decodes the reference, finds its minutiae and
hands them back as an ISO/IEC 19794-2 template, within ``REFERENCE_MEMORY_BYTES`` and
``REFERENCE_TIMEOUT_S``; whatever ends it otherwise is the reference's fault, named as such.

Run as ``python -m appliance.interchange.reference_worker WHAT``, the bytes on stdin: the
template on stdout and exit 0, or the reason on stderr and exit ``EXIT_BAD_INPUT``.
"""

from __future__ import annotations

import io
import logging
import signal
import subprocess
import sys

import numpy as np
import PIL.Image

from appliance.errors import BadInput
from appliance.interchange import nbis_engine
from appliance.interchange.resolution import is_matching_resolution
from appliance.interchange.wsq import decode_wsq, wsq_ppi

log = logging.getLogger(__name__)

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
WSQ_MAGIC = b"\xff\xa0"
# A finger's print is read in well under a second; this is the pathological case's bound.
REFERENCE_TIMEOUT_S = 20.0
# A 4096 x 4096 print (nbis_engine's largest) needs some 700 MB in MINDTCT.
REFERENCE_MEMORY_BYTES = 1536 * 1024**2
EXIT_BAD_INPUT = 2
# The reason's line on stderr starts so: the C decoders print their own complaints there
# ("ERROR: getc_table_wsq : Invalid table defined"), which are no message for a client.
REASON_PREFIX = "reason: "


def reference_template(data: bytes, *, what: str) -> bytes:
    """The ISO/IEC 19794-2 template of a PNG or WSQ print at 500 ppi (MINDTCT's minutiae),
    read by a child process; ``BadInput`` naming ``what`` if it is not one, or if reading
    it crashes the decoder, exhausts the memory or outlasts the time given."""
    try:
        done = subprocess.run([sys.executable, "-m", __name__, what], input=data, capture_output=True,
                              timeout=REFERENCE_TIMEOUT_S, check=False)
    except subprocess.TimeoutExpired:
        raise BadInput(f"{what} took more than {REFERENCE_TIMEOUT_S:g} s to read; it is no single 500 ppi print",
                       field=what) from None
    if done.returncode == 0:
        return done.stdout
    if done.returncode == EXIT_BAD_INPUT:
        said = done.stderr.decode("utf-8", "replace")
        raise BadInput(said.rpartition("\n" + REASON_PREFIX)[2].strip(), field=what)
    if done.returncode < 0:
        reason = signal.Signals(-done.returncode).name
    else:  # an exception the reader did not expect (MemoryError at the limit, say): in the log
        log.warning("reading %s failed: %s", what, done.stderr.decode("utf-8", "replace").strip()[-2000:])
        reason = f"exit status {done.returncode}"
    raise BadInput(f"{what} could not be read: its decoder failed on it ({reason})", field=what)


def wsq_size(data: bytes) -> tuple[int, int] | None:
    """Width and height from a WSQ file's frame header, found by walking its marker
    segments (each marker is followed by its segment's length); None if there is none."""
    offset = len(WSQ_MAGIC)
    while offset + 4 <= len(data) and data[offset] == 0xFF:
        marker, length = data[offset + 1], int.from_bytes(data[offset + 2:offset + 4], "big")
        if marker == 0xA2:  # SOF: length, black, white, height, width, ...
            if offset + 10 > len(data):
                return None
            return int.from_bytes(data[offset + 8:offset + 10], "big"), int.from_bytes(data[offset + 6:offset + 8], "big")
        if length < 2:
            return None
        offset += 2 + length
    return None


def _check_ppi(ppi: float | None, *, what: str) -> None:
    if ppi is None:
        raise BadInput(f"{what} declares no resolution; it must be a 500 ppi print", field=what)
    if not is_matching_resolution(ppi):
        raise BadInput(f"{what} is at {ppi:.0f} ppi; it must be a 500 ppi print", field=what)


def _png_print(data: bytes, *, what: str):
    """An 8-bit print from PNG bytes: 16-bit greys scaled, not clipped (Pillow's "L" of a
    16-bit image is 255 wherever the value passes 255), colour and palettes to grey."""
    try:
        with PIL.Image.open(io.BytesIO(data), formats=["PNG"]) as image:
            nbis_engine.check_print_size(*image.size, what=what)
            dpi = image.info.get("dpi")
            if image.mode.startswith("I"):
                grey = (np.asarray(image, dtype=np.uint32) >> 8).clip(0, 255).astype(np.uint8)
            else:
                grey = np.asarray(image.convert("L"), dtype=np.uint8)
    except BadInput:
        raise
    except Exception:  # Pillow raises many types for broken files
        raise BadInput(f"{what} is not a readable PNG", field=what) from None
    _check_ppi(float(dpi[0]) if dpi else None, what=what)
    return grey


def _wsq_print(data: bytes, *, what: str):
    size = wsq_size(data)
    if size is None:
        raise BadInput(f"{what} is not a readable WSQ file (no frame header)", field=what)
    nbis_engine.check_print_size(*size, what=what)
    declared = wsq_ppi(data)
    if declared is not None:  # WSQ without a NISTCOM comment is 500 ppi by the FBI's rule
        _check_ppi(declared, what=what)
    return decode_wsq(data, what=what)


def _template(data: bytes, *, what: str) -> bytes:
    read = _wsq_print if data.startswith(WSQ_MAGIC) else _png_print  # the caller knows it is one of them
    _limit_memory()
    try:
        return nbis_engine.iso19794_2_template(read(data, what=what))
    except nbis_engine.NoMinutiae:
        raise BadInput(f"{what} does not look like a fingerprint: 0 minutiae", field=what) from None


def _limit_memory() -> None:
    """Bound this process's address space, after the imports (whose libraries reserve
    more than they use) and before any of the reference is decoded."""
    import resource

    resource.setrlimit(resource.RLIMIT_AS, (REFERENCE_MEMORY_BYTES, REFERENCE_MEMORY_BYTES))


def main() -> int:
    what = sys.argv[1] if len(sys.argv) > 1 else "reference"
    data = sys.stdin.buffer.read()
    try:
        template = _template(data, what=what)
    except BadInput as exc:
        sys.stderr.write(f"\n{REASON_PREFIX}{exc.detail}")
        return EXIT_BAD_INPUT
    sys.stdout.buffer.write(template)
    return 0


if __name__ == "__main__":
    sys.exit(main())
