"""The ISO/IEC 19794-2:2005 minutiae record: written to the standard's layout, read from
it field by field, refused with the field named (through NBIS: test_interchange_quality)."""

import struct

import pytest

from appliance.errors import BadInput
from appliance.interchange.iso19794_2 import Minutia, MinutiaeRecord, minutiae_record, read_minutiae_record

# (type, x, y, angle in 360/256 degree steps, quality): an ending, a bifurcation, an "other".
POINTS = [(1, 10, 20, 64, 50), (2, 300, 400, 128, 60), (0, 55, 66, 192, 70)]


def standard_record(points=POINTS, *, width=386, height=420, resolution=197, views=1, finger=2,
                    view_and_impression=0x01, quality=40, extended=b"", length_change=0) -> bytes:
    """A record laid out by hand as the standard gives it, independent of our writer."""
    view = bytes([finger, view_and_impression, quality, len(points)])
    view += b"".join(struct.pack(">HHBB", kind << 14 | x, y, angle, q) for kind, x, y, angle, q in points)
    view += struct.pack(">H", len(extended)) + extended
    length = 24 + len(view) + length_change
    header = b"FMR\x00" + b" 20\x00" + struct.pack(">IHHHHHBB", length, 0, width, height, resolution, resolution, views, 0)
    return header + view


def test_a_record_in_the_standards_layout_is_read_field_by_field():
    record = read_minutiae_record(standard_record(extended=b"\x00\x01\x00\x02ab"))
    assert (record.width_px, record.height_px, record.finger, record.quality, record.impression) == (386, 420, 2, 40, 1)
    assert round(record.ppi) == 500
    assert record.minutiae == (Minutia(10, 20, 90.0, "ridge_ending", 50), Minutia(300, 400, 180.0, "bifurcation", 60),
                               Minutia(55, 66, 270.0, "other", 70))


def test_the_writer_puts_every_field_where_the_standard_has_it():
    record = MinutiaeRecord(width_px=386, height_px=420, ppi=500.0, finger=7, quality=53, capture_device_id=0xABC,
                            minutiae=(Minutia(10, 20, 90.0, "ridge_ending", 50), Minutia(300, 400, 181.0, "bifurcation", 60)))
    data = minutiae_record(record)
    assert data[:8] == b"FMR\x00 20\x00"
    assert struct.unpack_from(">IH", data, 8) == (len(data), 0x0ABC)  # no compliance bits, the 12-bit device ID
    assert len(data) == 24 + 4 + 2 * 6 + 2
    assert struct.unpack_from(">HHHHBB", data, 14) == (386, 420, 197, 197, 1, 0)
    assert tuple(data[24:28]) == (7, 0x01, 53, 2)  # position, view 0 / rolled, quality, count
    assert data[28:34] == struct.pack(">HHBB", 1 << 14 | 10, 20, 64, 50)
    assert data[34:40] == struct.pack(">HHBB", 2 << 14 | 300, 400, 129, 60)  # 181° to the nearest step
    assert data[-2:] == b"\x00\x00"  # no extended data
    assert read_minutiae_record(data) == MinutiaeRecord(
        width_px=386, height_px=420, ppi=197 * 2.54, finger=7, quality=53, capture_device_id=0xABC,
        minutiae=(Minutia(10, 20, 90.0, "ridge_ending", 50), Minutia(300, 400, 129 * 360 / 256, "bifurcation", 60)))


@pytest.mark.parametrize("data, names", [
    (b"FMR\x00 20\x00", "shorter than the 24-byte record header"),
    (b"FIR\x00" + standard_record()[4:], "format identifier"),
    (standard_record()[:4] + b"030\x00" + standard_record()[8:], "version"),
    (standard_record(length_change=2), "length of"),
    (standard_record()[:-1], "length of"),
    (standard_record(resolution=0), "declares no resolution"),
    (standard_record(resolution=118), "300 ppi"),
    (standard_record(views=0), "no finger view"),
    (standard_record(finger=11), "finger position 11"),
    (standard_record(quality=101), "finger quality 101"),
    (standard_record([(3, 10, 20, 0, 50)]), "type 3"),
    (standard_record([(1, 386, 20, 0, 50)]), "outside the 386 x 420 image"),
    (standard_record([(1, 10, 20, 0, 101)]), "quality 101"),
    (standard_record()[:-2] + b"\x00\x09", "extended data block announces 9 bytes"),
])
def test_a_bad_record_is_refused_naming_what_is_wrong(data, names):
    with pytest.raises(BadInput, match="reference is not a valid ISO/IEC 19794-2:2005") as refused:
        read_minutiae_record(data, what="reference")
    assert names in str(refused.value)
    assert refused.value.extra == {"field": "reference"}


def test_a_view_announcing_more_minutiae_than_it_holds_is_refused():
    cut = standard_record()
    data = cut[:27] + bytes([200]) + cut[28:]
    with pytest.raises(BadInput, match="announces 200 minutiae"):
        read_minutiae_record(data)


def test_the_writer_refuses_what_the_record_cannot_hold():
    base = dict(width_px=100, height_px=100, ppi=500.0, finger=1, quality=50)
    with pytest.raises(ValueError, match="outside the image"):
        minutiae_record(MinutiaeRecord(**base, minutiae=(Minutia(100, 5, 0.0, "ridge_ending", 1),)))
    with pytest.raises(ValueError, match="at most 255"):
        minutiae_record(MinutiaeRecord(**base, minutiae=(Minutia(5, 5, 0.0, "ridge_ending", 1),) * 256))
    with pytest.raises(ValueError, match="finger quality"):
        minutiae_record(MinutiaeRecord(**{**base, "quality": 254}, minutiae=()))
    with pytest.raises(ValueError, match="0-4095"):
        minutiae_record(MinutiaeRecord(**base, capture_device_id=0x1000, minutiae=()))


def test_a_template_of_the_bindings_own_layout_is_refused_with_a_way_out():
    # As the bindings' own writer laid it out: no resolution, no views, a two-byte view header.
    old = (b"FMR\x00 20\x00" + struct.pack(">IHHHHHBB", 24 + 2 + 6, 0, 386, 420, 0, 0, 0, 0) + bytes([0, 1])
           + struct.pack(">HHBB", 1 << 14 | 10, 20, 64, 3))
    with pytest.raises(BadInput, match="exported again"):
        read_minutiae_record(old)


def test_bytes_past_the_only_view_and_a_cut_off_view_header_are_refused():
    with pytest.raises(BadInput, match="3 bytes follow the record's only finger view"):
        read_minutiae_record(standard_record(length_change=3) + b"abc")
    header_only = standard_record()[:24]
    with pytest.raises(BadInput, match="view's header is cut off"):
        read_minutiae_record(header_only[:8] + struct.pack(">I", 26) + header_only[12:] + b"\x02\x01")


def test_the_writer_refuses_coordinates_past_14_bits():
    with pytest.raises(ValueError, match="14-bit"):
        minutiae_record(MinutiaeRecord(width_px=20000, height_px=100, ppi=500.0, finger=1, quality=50,
                                       minutiae=(Minutia(16500, 5, 0.0, "bifurcation", 1),)))
