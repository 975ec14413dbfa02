"""Wire protocol of the LED controller: framing and messages, pure encode/decode.

This package knows nothing of the appliance and does no I/O, so that it can ship to
firmware authors on its own together with PROTOCOL.md, the specification it implements.
"""

from firmware_protocol.constants import PROTOCOL_MAJOR, PROTOCOL_MINOR
from firmware_protocol.framing import DELIMITER, Frame, FrameError, StreamDecoder, crc16, decode_frame, encode_frame
from firmware_protocol.messages import (
    Ack,
    Alive,
    AllOff,
    Capability,
    Command,
    ErrorCode,
    FaultFlag,
    GetInfo,
    GetStatus,
    Heartbeat,
    Info,
    LEVEL_FULL,
    MalformedMessage,
    Nack,
    SetLed,
    Status,
    TEMPERATURE_ABSENT,
    decode_reply,
    decode_request,
    encode_message,
)

__all__ = [
    "PROTOCOL_MAJOR", "PROTOCOL_MINOR", "DELIMITER", "Frame", "FrameError", "StreamDecoder", "crc16",
    "decode_frame", "encode_frame", "Ack", "Alive", "AllOff", "Capability", "Command", "ErrorCode",
    "FaultFlag", "GetInfo", "GetStatus", "Heartbeat", "Info", "LEVEL_FULL", "MalformedMessage", "Nack",
    "SetLed", "Status", "TEMPERATURE_ABSENT", "decode_reply", "decode_request", "encode_message",
]
