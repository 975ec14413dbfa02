"""A reference print is read by a child process: what kills or outlasts the child is the
reference's fault, a BadInput naming it, and this process goes on."""

import sys

import pytest

from appliance.errors import BadInput
from appliance.interchange import reference_worker
from appliance.interchange.reference_worker import reference_template, wsq_size


def _child(tmp_path, body: str) -> str:
    script = tmp_path / "child.sh"
    script.write_text("#!/bin/sh\n" + body + "\n")
    script.chmod(0o755)
    return str(script)


def test_a_reader_killed_by_a_signal_is_the_references_fault(tmp_path, monkeypatch):
    # As NBIS's WSQ decoder dies on a file with one byte of its coded data changed.
    monkeypatch.setattr(sys, "executable", _child(tmp_path, "kill -SEGV $$"))
    with pytest.raises(BadInput, match=r"reference could not be read: its decoder failed on it \(SIGSEGV\)") as refused:
        reference_template(b"\xff\xa0...", what="reference")
    assert refused.value.extra == {"field": "reference"}


def test_a_reader_that_outlasts_its_time_is_stopped(tmp_path, monkeypatch):
    monkeypatch.setattr(sys, "executable", _child(tmp_path, "sleep 30"))
    monkeypatch.setattr(reference_worker, "REFERENCE_TIMEOUT_S", 0.3)
    with pytest.raises(BadInput, match="took more than 0.3 s to read"):
        reference_template(b"\x89PNG...", what="reference")


def test_the_frame_header_gives_the_size_without_decoding():
    # SOI, a comment segment (COM, 0xFFA8, length 6), then the frame header.
    header = b"\xff\xa0" + b"\xff\xa8\x00\x06abcd" + b"\xff\xa2\x00\x11\x00\xff" + (420).to_bytes(2, "big") + (386).to_bytes(2, "big")
    assert wsq_size(header + bytes(9)) == (386, 420)
    assert wsq_size(b"\xff\xa0\xff\xa8\x00\x01") is None and wsq_size(b"\xff\xa0") is None


def test_what_the_decoder_prints_stays_out_of_the_reason(tmp_path, monkeypatch):
    # NBIS's WSQ decoder prints its own complaint on stderr before the reader's reason:
    # both were the client's detail ("ERROR: getc_table_wsq : Invalid table defined ...").
    said = "ERROR: getc_table_wsq : Invalid table defined -> {65409}\\nreason: reference is not a readable WSQ file"
    monkeypatch.setattr(sys, "executable", _child(tmp_path, f'printf "{said}" >&2; exit 2'))
    with pytest.raises(BadInput) as refused:
        reference_template(b"\xff\xa0...", what="reference")
    assert refused.value.detail == "reference is not a readable WSQ file"
