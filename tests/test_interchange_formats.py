"""The interchange formats of a simulated print: WSQ, ISO/IEC 19794-4 and -2, ANSI/NIST-ITL."""

import datetime as dt
import io
import struct

import nistitl
import numpy as np
import PIL.Image
import pytest

from appliance.config import AppConfig
from appliance.errors import BadInput
from appliance.hardware.simulated import SimulatedWorld
from appliance.interchange import an2, iso19794_4
from appliance.interchange.fingers import check_subject, finger_name, finger_position
from appliance.interchange.wsq import decode_wsq, encode_wsq, wsq_ppi
from appliance.pipeline.reconstruct import reconstruct
from appliance.reconstruction.inputs import rig_lights
from tests.conftest import SMALL_RIG



@pytest.fixture(scope="module")
def fingerprint() -> np.ndarray:
    config = AppConfig(**SMALL_RIG)
    ambient, frames = SimulatedWorld.from_config(config).render_sequence()
    result = reconstruct(frames, rig_lights(config, list(range(1, 8))), bit_depth=config.camera.bit_depth,
                         ambient=ambient, pixel_pitch_mm=config.rig.pixel_pitch_mm)
    return result.fingerprint


def test_wsq_decodes_through_pillow_to_the_print_within_30_db(fingerprint):
    data = encode_wsq(fingerprint)
    assert data[:2] == b"\xff\xa0" and b"WSQ_BITRATE 0.750000" in data and wsq_ppi(data) == 500
    with PIL.Image.open(io.BytesIO(data)) as image:
        assert image.format == "WSQ" and image.size == fingerprint.shape[::-1]
        decoded = np.array(image)
    mse = np.mean((decoded.astype(float) - fingerprint) ** 2)
    assert 10 * np.log10(255**2 / mse) >= 30
    assert len(data) * 8 / fingerprint.size < 1.0  # compressed near the FBI's 0.75 bit per pixel


@pytest.mark.parametrize("corrupt", [b"", b"not a wsq file", b"\xff\xa0" + bytes(64)])
def test_corrupt_wsq_is_bad_input(fingerprint, corrupt):
    with pytest.raises(BadInput, match="reference is not a readable WSQ"):
        decode_wsq(corrupt, what="reference")
    with pytest.raises(BadInput):
        decode_wsq(encode_wsq(fingerprint)[:300], what="reference")


def test_iso19794_4_record_field_by_field(fingerprint):
    wsq = encode_wsq(fingerprint)
    height, width = fingerprint.shape
    record = iso19794_4.finger_image_record(wsq, width=width, height=height, finger=7, quality=61,
                                            capture_device_id=0x1234)
    (fmt, version, length, device, level, count, units, scan_h, scan_v, image_h, image_v, depth, compression,
     reserved) = struct.unpack(">4s4s6sHHBBHHHHBBH", record[:32])
    assert (fmt, version) == (b"FIR\x00", b"010\x00")
    assert int.from_bytes(length, "big") == len(record) == 32 + 14 + len(wsq)
    assert device == 0x1234 and level == 30 and count == 1 and units == 1
    assert (scan_h, scan_v, image_h, image_v) == (500, 500, 500, 500)
    assert depth == 8 and compression == 2 and reserved == 0
    block, position, views, view, quality, impression, line_h, line_v, reserved = struct.unpack(
        ">IBBBBBHHB", record[32:46])
    assert block == 14 + len(wsq) and position == 7 and (views, view) == (1, 1)
    assert quality == 61 and impression == 9  # live-scan contactless
    assert (line_h, line_v) == (width, height) and reserved == 0
    assert record[46:] == wsq
    with pytest.raises(ValueError):
        iso19794_4.finger_image_record(wsq, width=width, height=height, finger=7, quality=101)


def test_an2_parses_back_with_consistent_mandatory_fields(fingerprint):
    wsq = encode_wsq(fingerprint)
    height, width = fingerprint.shape
    when = dt.datetime(2026, 12, 16, 7, 30, tzinfo=dt.timezone.utc)
    fingers = [an2.FingerImage(finger=f, wsq=wsq, width=width, height=height, quality=q, captured_utc=when,
                               source_file=f"cap{f}.zip") for f, q in ((2, 55), (3, 254))]
    header = an2.TransactionHeader(control_number="T-1", originating_agency="KIOSK1", destination_agency="AFIS",
                                   transaction_type="CAR", device=an2.Device("make", "model", "serial-9"),
                                   subject="person-42", created_utc=when)
    data = an2.transaction(header, fingers)
    message = nistitl.Message()
    message.parse(data)
    type1 = message[0]
    assert type1.VER == "0500" and type1.TCN == "T-1" and type1.DAT == "20261216"
    assert (type1.ORI, type1.DAI, type1.TOT) == ("KIOSK1", "AFIS", "CAR")
    assert type1.NSR == type1.NTR == "19.69" and type1.GMT == "20261216073000Z"
    assert type1.CNT == [["1", "3"], ["2", "0"], ["14", "1"], ["14", "2"]]
    assert message[1].type == 2 and message[1][3].value == "person-42"
    offset = 0
    for record in message:
        length = int(record.LEN)
        assert data[offset:].startswith(f"{record.type}.001:{length}".encode())  # LEN counts the record's bytes
        offset += length
    assert offset == len(data)
    for index, (record, expected) in enumerate(zip(message.iter(14), fingers), start=1):
        assert int(record.IDC) == index and record.FGP == str(expected.finger)
        assert record.IMP == "25" and record.CGA == "WSQ20" and record.BPX == "8"
        assert (record.SLC, record.THPS, record.TVPS) == ("1", "500", "500")
        assert (record.HLL, record.VLL) == (str(width), str(height))
        assert record.FCD == "20261216" and record.SRC == "KIOSK1"
        assert record.FQM == [[str(expected.finger), str(expected.quality), "0101", "57"]]
        assert record[994].value == expected.source_file and expected.source_file in record.COM
        assert record[904].value == [["make", "model", "serial-9"]]
        assert record.DATA == wsq


@pytest.mark.parametrize("where", ["control_number", "subject", "source_file", "serial"])
def test_an2_refuses_a_text_with_a_separator_that_would_forge_fields(fingerprint, where):
    forged = "x\x1d9.999:EVIL\x1c"
    when = dt.datetime(2026, 12, 16, 7, 30, tzinfo=dt.timezone.utc)
    finger = an2.FingerImage(finger=2, wsq=b"wsq", width=10, height=10, quality=55, captured_utc=when,
                             source_file=forged if where == "source_file" else "cap.zip")
    header = an2.TransactionHeader(control_number=forged if where == "control_number" else "T-1",
                                   originating_agency="KIOSK1", destination_agency="AFIS", transaction_type="CAR",
                                   device=an2.Device("make", "model", forged if where == "serial" else "serial-9"),
                                   subject=forged if where == "subject" else None, created_utc=when)
    with pytest.raises(BadInput, match="may not hold control characters"):
        an2.transaction(header, [finger])


def test_fingers_and_subjects():
    assert finger_position("right_index") == 2 and finger_position(10) == 10 and finger_name(6) == "left_thumb"
    for bad in (11, -1, "thumb", True, 2.0):
        with pytest.raises(BadInput, match="finger"):
            finger_position(bad)
    assert check_subject("person-42@site.example") == "person-42@site.example"
    for bad in ("", "a" * 65, "tab\there", "line\n", "-leading", "ümlaut"):
        with pytest.raises(BadInput, match="subject") as error:
            check_subject(bad)
        assert bad not in error.value.detail or not bad
