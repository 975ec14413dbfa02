"""Framing: CRC, COBS, the length byte, and the streaming decoder under corruption."""

from __future__ import annotations

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from firmware_protocol import DELIMITER, Frame, FrameError, StreamDecoder, crc16, decode_frame, encode_frame
from firmware_protocol.examples import EXAMPLES
from firmware_protocol.messages import encode_message

CORPUS = [encode_message(seq, message) for _, seq, message in EXAMPLES] + [
    encode_frame(Frame(seq=0, command=0, payload=b"")),
    encode_frame(Frame(seq=255, command=0x7F, payload=bytes(48))),
    encode_frame(Frame(seq=17, command=0x02, payload=bytes(range(1, 49)))),
]
CORPUS_FRAMES = {decode_frame(wire[:-1]) for wire in CORPUS}


def test_crc_is_ccitt_false() -> None:
    assert crc16(b"123456789") == 0x29B1


def test_frames_round_trip_and_end_with_the_only_zero() -> None:
    frame = Frame(seq=200, command=0x81, payload=b"\x00\x01\x00\xff")
    wire = encode_frame(frame)
    assert wire.index(0) == len(wire) - 1
    assert decode_frame(wire[:-1]) == frame


def test_oversized_payload_is_refused_by_the_encoder() -> None:
    with pytest.raises(ValueError, match="exceeds 48"):
        encode_frame(Frame(seq=0, command=1, payload=bytes(49)))


def test_every_single_bit_flip_of_every_corpus_frame_is_rejected() -> None:
    accepted = []
    for wire in CORPUS:
        for position in range(len(wire)):
            for bit in range(8):
                corrupted = bytearray(wire)
                corrupted[position] ^= 1 << bit
                decoder = StreamDecoder()
                # Delimiters either side: a flipped delimiter must not let the frame merge into a valid one.
                frames = decoder.feed(DELIMITER + bytes(corrupted) + DELIMITER)
                accepted += [(wire.hex(), position, bit, frame) for frame in frames]
    assert accepted == []


def test_a_frame_cut_by_a_byte_turned_zero_yields_no_fragment() -> None:
    decoder = StreamDecoder()
    for wire in CORPUS:
        for position in range(len(wire) - 1):
            cut = bytearray(wire)
            cut[position] = 0
            assert decoder.feed(bytes(cut)) == []
    assert decoder.dropped > 0 and set(decoder.drops) <= {"cobs", "length", "crc"}


def test_a_fragment_whose_tail_happens_to_be_a_valid_crc_is_caught_by_the_length_byte() -> None:
    from cobs import cobs

    # A frame whose payload holds, by bad luck, the CRC of the bytes before it: cut right
    # after that (noise turned the next byte into 0x00), the first piece passes the CRC.
    header_and_start = bytes((6, 9, 0x02, 0x11, 0x22))
    payload = b"\x11\x22" + crc16(header_and_start).to_bytes(2, "little") + b"\x33\x44"
    assert decode_frame(encode_frame(Frame(9, 0x02, payload))[:-1]).payload == payload
    fragment = cobs.encode(header_and_start + crc16(header_and_start).to_bytes(2, "little"))
    decoder = StreamDecoder()
    assert decoder.feed(fragment + DELIMITER) == []
    assert decoder.drops == {"length": 1}


@pytest.mark.parametrize(
    ("run", "reason"),
    [
        (b"\x05\x01", "cobs"),  # the code byte points past the end
        (b"\x02\x01", "length"),  # decodes to too few bytes for header and CRC
        (encode_frame(Frame(1, 2, b"abc"))[:-1], None),
    ],
)
def test_decode_frame_says_why(run: bytes, reason: str | None) -> None:
    if reason is None:
        assert decode_frame(run).payload == b"abc"
        return
    with pytest.raises(FrameError) as caught:
        decode_frame(run)
    assert caught.value.reason == reason


def test_length_byte_disagreeing_with_the_frame_is_a_length_drop() -> None:
    from cobs import cobs

    body = bytes((2, 1, 2, 0xAA))  # says 2 payload bytes, has 1
    body += crc16(body).to_bytes(2, "little")
    with pytest.raises(FrameError) as caught:
        decode_frame(cobs.encode(body))
    assert caught.value.reason == "length"


def test_crc_mismatch_is_a_crc_drop() -> None:
    from cobs import cobs

    body = bytes((1, 1, 2, 0xAA, 0x00, 0x00))
    with pytest.raises(FrameError) as caught:
        decode_frame(cobs.encode(body))
    assert caught.value.reason == "crc"


def test_decoder_resynchronises_after_garbage_and_counts_drops() -> None:
    good = encode_message(*EXAMPLES[2][1:])
    decoder = StreamDecoder()
    frames = decoder.feed(b"\x07\x01noise\x00" + good + b"\xff\x13" + DELIMITER + good)
    assert frames == [decode_frame(good[:-1])] * 2
    assert decoder.dropped == 2
    assert decoder.last_error is not None


def test_decoder_handles_frames_split_across_reads_and_ignores_empty_runs() -> None:
    stream = b"\x00\x00".join(CORPUS)
    decoder = StreamDecoder()
    frames = []
    for start in range(0, len(stream), 3):
        frames += decoder.feed(stream[start : start + 3])
    assert frames == [decode_frame(wire[:-1]) for wire in CORPUS]
    assert decoder.dropped == 0


def test_endless_noise_without_delimiter_is_bounded_and_counted_once() -> None:
    decoder = StreamDecoder()
    for _ in range(100):
        assert decoder.feed(b"\x01" * 50) == []
    assert decoder.drops["overflow"] == 1
    good = CORPUS[0]
    # The run in progress is noise too, so the frame after the next delimiter is the first accepted.
    assert decoder.feed(DELIMITER + good) == [decode_frame(good[:-1])]


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.binary(max_size=80), max_size=8))
def test_random_garbage_never_crashes_and_yields_no_unsent_frame(chunks: list[bytes]) -> None:
    decoder = StreamDecoder()
    # Nothing was sent, so nothing may come out: noise passes the length byte and the CRC
    # together by a 1-in-millions accident, far rarer than these examples could hit.
    frames = [frame for chunk in chunks for frame in decoder.feed(chunk)]
    assert frames == []


@settings(max_examples=150, deadline=None)
@given(
    st.lists(st.sampled_from(range(len(CORPUS))), min_size=1, max_size=10),
    st.lists(st.tuples(st.integers(min_value=0), st.integers(min_value=0, max_value=255)), max_size=6),
    st.lists(st.integers(min_value=1, max_value=20), max_size=4),
)
def test_corrupted_streams_only_ever_yield_frames_that_were_sent(picks, corruptions, cuts) -> None:
    sent = [CORPUS[index] for index in picks]
    stream = bytearray(b"".join(sent))
    for position, value in corruptions:
        stream[position % len(stream)] = value
    decoder = StreamDecoder()
    received = []
    start = 0
    for cut in cuts + [len(stream)]:
        received += decoder.feed(bytes(stream[start : start + cut]))
        start += cut
    received += decoder.feed(bytes(stream[start:]) + DELIMITER)
    sent_frames = {decode_frame(wire[:-1]) for wire in sent}
    assert set(received) <= sent_frames
    if not corruptions:
        assert len(received) == len(sent)
