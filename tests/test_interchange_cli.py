"""``appliance reconstruct`` reports the verdict; ``appliance export`` writes the interchange formats."""

import contextlib
import io
import json
import shutil

import nistitl
import PIL.Image
import pytest

from appliance.cli import main
from appliance.interchange.iso19794_2 import read_minutiae_record
from tests.conftest import small_rig_config


DEVICE_ID = 0xABC


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    folder = tmp_path_factory.mktemp("export")
    config = small_rig_config(folder, {"interchange": {"capture_device_id": DEVICE_ID}})

    def appliance(*args: str) -> int:
        return main(["--config", str(config), *args])

    assert appliance("capture", "--out", str(folder / "cap")) == 0
    meta = json.loads((folder / "cap/capture.json").read_text())
    (folder / "cap/capture.json").write_text(json.dumps({**meta, "finger": 7, "subject": "kiosk-ref-1"}))
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        assert appliance("reconstruct", str(folder / "cap"), "--out", str(folder / "res")) == 0
    return folder, appliance, json.loads(printed.getvalue())


def test_reconstruct_prints_and_stores_the_verdict(results):
    folder, _, report = results
    quality = report["quality"]
    assert quality["verdict"] in ("accept", "retry") and "reasons" in quality and "nfiq2" in quality
    summary = json.loads((folder / "res/result.json").read_text())
    assert summary["quality"] == quality and summary["finger"] == 7 and summary["subject"] == "kiosk-ref-1"


def test_export_writes_each_format(results):
    folder, appliance, _ = results
    for fmt, magic in (("wsq", b"\xff\xa0"), ("iso19794-4", b"FIR\x00010\x00"), ("an2", b"1.001:")):
        assert appliance("export", str(folder / "res"), "--format", fmt, "--out", str(folder / f"print.{fmt}")) == 0
        assert (folder / f"print.{fmt}").read_bytes().startswith(magic)
    assert (folder / "print.iso19794-4").read_bytes()[14:16] == DEVICE_ID.to_bytes(2, "big")
    message = nistitl.Message()
    message.parse((folder / "print.an2").read_bytes())
    assert message[1][3].value == "kiosk-ref-1" and next(message.iter(14)).FGP == "7"
    assert next(message.iter(14))[994].value == "capture.zip"


def test_an_exported_template_is_the_standards_and_matches_its_results_folder(results, capsys):
    pytest.importorskip("nbis")  # MINDTCT and Bozorth3 ship for x86-64 only
    folder, appliance, report = results
    out = folder / "print.fmr"
    assert appliance("export", str(folder / "res"), "--format", "iso19794-2", "--out", str(out)) == 0
    record = read_minutiae_record(out.read_bytes())
    assert record.finger == 7 and record.quality == report["quality"]["nfiq2"] and round(record.ppi) == 500
    assert record.capture_device_id == DEVICE_ID
    capsys.readouterr()
    assert appliance("match", str(out), str(folder / "res")) == 0
    assert json.loads(capsys.readouterr().out)["decision"] == "match"


def test_export_refuses_bad_input_with_exit_2(results, capsys):
    folder, appliance, _ = results
    (folder / "existing.wsq").write_bytes(b"kept")
    assert appliance("export", str(folder / "res"), "--format", "wsq", "--out", str(folder / "existing.wsq")) == 2
    assert "exists already" in capsys.readouterr().err and (folder / "existing.wsq").read_bytes() == b"kept"
    assert appliance("export", str(folder / "cap"), "--format", "wsq", "--out", str(folder / "other.wsq")) == 2
    assert "neither a results folder" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exited:
        appliance("export", str(folder / "res"), "--format", "jpeg", "--out", str(folder / "other.jpeg"))
    assert exited.value.code == 2
    assert not (folder / "other.wsq").exists() and not (folder / "other.jpeg").exists()


@pytest.mark.parametrize("change, names", [
    (lambda summary: [], "result.json must hold an object"),
    (lambda summary: {**summary, "quality": "high"}, "quality must be an object"),
    (lambda summary: {**summary, "finger": [1]}, "finger must be a finger position 0-10"),
    (lambda summary: {**summary, "finger": 1e400}, "finger must be a finger position 0-10"),
    (lambda summary: {**summary, "quality": {**summary["quality"], "nfiq2": -5}}, "quality.nfiq2 must be a score"),
    (lambda summary: {**summary, "quality": {**summary["quality"], "nfiq2": "x"}}, "quality.nfiq2 must be a score"),
    (lambda summary: {**summary, "subject": "a\u001db\u001ec|d"}, "subject must be 1-64 characters"),
])
def test_export_refuses_a_results_folder_it_did_not_write_naming_what_is_wrong(results, capsys, tmp_path, change, names):
    folder, appliance, _ = results
    copied = tmp_path / "res"
    shutil.copytree(folder / "res", copied)
    summary = json.loads((copied / "result.json").read_text())
    (copied / "result.json").write_text(json.dumps(change(summary)))
    for fmt in ("an2", "iso19794-4"):
        assert appliance("export", str(copied), "--format", fmt, "--out", str(tmp_path / f"out.{fmt}")) == 2
        assert names in capsys.readouterr().err
    assert not list(tmp_path.glob("out.*"))


def test_export_refuses_a_print_declared_at_another_resolution(results, capsys, tmp_path):
    folder, appliance, _ = results
    copied = tmp_path / "res"
    shutil.copytree(folder / "res", copied)
    image = PIL.Image.open(copied / "fingerprint.png")
    image.load()
    image.save(copied / "fingerprint.png", dpi=(300, 300))
    assert appliance("export", str(copied), "--format", "iso19794-4", "--out", str(tmp_path / "x.fir")) == 2
    assert "fingerprint.png is at 300 ppi" in capsys.readouterr().err


def test_export_refuses_a_folder_name_or_out_path_it_cannot_use(results, capsys, tmp_path):
    folder, appliance, _ = results
    forged = tmp_path / "r_tcn\x1d9.999:EVIL"
    shutil.copytree(folder / "res", forged)
    assert appliance("export", str(forged), "--format", "an2", "--out", str(tmp_path / "x.an2")) == 2
    assert "control number may not hold control characters" in capsys.readouterr().err
    assert appliance("export", str(folder / "res"), "--format", "an2", "--source-file", "cap\x1d14.999:E.zip",
                     "--out", str(tmp_path / "x.an2")) == 2
    assert "may not hold control characters" in capsys.readouterr().err
    assert appliance("export", str(folder / "res"), "--format", "wsq", "--out", str(tmp_path / "none/x.wsq")) == 2
    assert "is not a folder" in capsys.readouterr().err
    assert not (tmp_path / "x.an2").exists()
