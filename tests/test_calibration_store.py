"""The installed calibration: replacing a folder ``appliance calibrate`` wrote, and damaged documents."""

from __future__ import annotations

import base64
import errno
import io
import json

import numpy as np
import pytest
import httpx

from appliance.calibration.record import CalibrationRecord, write_record
from appliance.errors import InvalidCalibration, NotFound, StorageUnavailable
from appliance.storage import calibration as calibration_module
from appliance.storage.calibration import DOCUMENT, CalibrationStore
from tests.inprocess_server import build_service, serving

SHAPE = (240, 320)  # the small rig's camera


def document(pixel_pitch_mm: float) -> dict:
    return {"format": "fingerprint-calibration", "version": 1, "created_utc": "2026-12-12T10:00:00Z",
            "pixel_pitch_mm": pixel_pitch_mm, "leds": [{"led": 1, "gain": "gain_led1.npy"}]}


def write_calibrate_folder(state_dir) -> None:
    """What ``appliance calibrate`` leaves in the store: a real folder, no link."""
    write_record(state_dir / "calibration", CalibrationRecord(created_utc="2026-12-11T09:00:00Z", pixel_pitch_mm=0.05))


def test_install_replaces_a_folder_written_by_calibrate(tmp_path):
    write_calibrate_folder(tmp_path)
    store = CalibrationStore(tmp_path)
    installed = store.install(document(0.064), {"gain_led1": np.ones(SHAPE, np.float32)})
    assert installed["document"]["pixel_pitch_mm"] == 0.064
    assert store.link.is_symlink()
    assert [p.name for p in store.versions.iterdir()] == [store.link.resolve().name]  # the old record is gone


@pytest.mark.parametrize("text", ["{not json", "[1, 2]", json.dumps({**document(0.064), "installed": "yesterday"})],
                         ids=["invalid-json", "not-an-object", "installed-not-iso"])
def test_a_damaged_document_is_an_invalid_calibration(tmp_path, text):
    write_calibrate_folder(tmp_path)
    (tmp_path / "calibration" / DOCUMENT).write_text(text, encoding="utf-8")
    store = CalibrationStore(tmp_path)  # the daemon still starts
    assert store.age_s() is None
    with pytest.raises(InvalidCalibration, match="damaged|not an ISO 8601"):
        store.current()


def test_the_api_reports_a_damaged_calibration_and_replaces_a_calibrate_folder(small_config):
    state_dir = small_config.store.path
    write_calibrate_folder(state_dir)
    (state_dir / "calibration" / DOCUMENT).write_text("{not json", encoding="utf-8")
    with serving(build_service(small_config)) as base, httpx.Client(base_url=base, timeout=30) as client:
        damaged = client.get("/v1/calibration")
        assert damaged.status_code == 422 and damaged.json()["type"].endswith("/invalid_calibration")
        buffer = io.BytesIO()
        np.save(buffer, np.ones(SHAPE, np.float32))
        body = {"document": document(0.064), "gain_maps": {"gain_led1": base64.b64encode(buffer.getvalue()).decode()}}
        installed = client.put("/v1/calibration", json=body)
        assert installed.status_code == 200, installed.text
        assert client.get("/v1/calibration").json()["document"]["pixel_pitch_mm"] == 0.064


class Crash(BaseException):
    """The process dying at that instant: nothing after it runs."""


def crash_at(monkeypatch, module_function: str, call: int = 1):
    """Make the ``call``-th call of ``module.function`` (of storage.calibration's imports) die."""
    module, name = module_function.split(".")
    target = getattr(calibration_module, module)
    real = getattr(target, name)
    calls = []

    def dying(*arguments, **options):
        calls.append(arguments)
        if len(calls) == call:
            raise Crash(module_function)
        return real(*arguments, **options)

    monkeypatch.setattr(target, name, dying)


def test_an_install_over_a_calibrate_folder_cut_before_its_link_is_finished_at_start(tmp_path, monkeypatch):
    # The folder appliance calibrate wrote was moved aside, then the process died before the
    # new link replaced it: the next start deleted every version, old and new.
    write_calibrate_folder(tmp_path)
    store = CalibrationStore(tmp_path)
    crash_at(monkeypatch, "os.replace")
    with pytest.raises(Crash):
        store.install(document(0.064), {"gain_led1": np.ones(SHAPE, np.float32)})
    monkeypatch.undo()
    assert not store.link.exists()
    restarted = CalibrationStore(tmp_path)
    assert restarted.current()["document"]["pixel_pitch_mm"] == 0.064  # the new one, complete and checked
    assert [p.name for p in restarted.versions.iterdir()] == [restarted.link.resolve().name]


@pytest.mark.parametrize("step", ["symlink", "rename", "replace"])
def test_an_install_that_cannot_place_its_link_keeps_the_calibration_in_use(tmp_path, monkeypatch, step):
    # The calibrate folder was moved aside before the new link existed: a failed link left
    # the running daemon with no calibration at all, and the failure was a bare OSError.
    write_calibrate_folder(tmp_path)
    store = CalibrationStore(tmp_path)
    real = getattr(calibration_module.os, step)
    link_steps = {"symlink": lambda target: ".calibration-link-" in target,
                  "rename": lambda target: "replaced-" in target,  # the calibrate folder moved aside
                  "replace": lambda target: target == str(store.link)}

    def read_only(source, target, **options):
        if link_steps[step](str(target)):
            raise OSError(errno.EROFS, "Read-only file system")
        return real(source, target, **options)

    monkeypatch.setattr(calibration_module.os, step, read_only)
    with pytest.raises(StorageUnavailable, match="Read-only"):
        store.install(document(0.064), {"gain_led1": np.ones(SHAPE, np.float32)})
    monkeypatch.undo()
    assert store.current()["document"]["pixel_pitch_mm"] == 0.05
    assert list(store.versions.iterdir()) == [] and not list(tmp_path.glob(".calibration-link-*"))


def test_an_install_whose_rollback_fails_too_keeps_the_new_version_for_the_next_start(tmp_path, monkeypatch):
    # The link cannot be placed and the calibrate folder cannot be put back: the new version
    # was removed all the same, and the next start removed the folder set aside: none left.
    write_calibrate_folder(tmp_path)
    store = CalibrationStore(tmp_path)

    def failing_onto_the_link(real):
        def move(source, target, **options):
            if str(target) == str(store.link):
                raise OSError(errno.EIO, "Input/output error")
            return real(source, target, **options)
        return move

    for name in ("rename", "replace"):
        monkeypatch.setattr(calibration_module.os, name, failing_onto_the_link(getattr(calibration_module.os, name)))
    with pytest.raises(StorageUnavailable):
        store.install(document(0.064), {"gain_led1": np.ones(SHAPE, np.float32)})
    monkeypatch.undo()
    restarted = CalibrationStore(tmp_path)
    assert restarted.current()["document"]["pixel_pitch_mm"] == 0.064


# Cut before its first change, the removal did not happen; cut after it, the removal is done.
@pytest.mark.parametrize("step, removed", [("os.rename", False), ("os.unlink", True), ("shutil.rmtree", True)])
def test_a_removal_cut_at_any_step_is_done_or_not_begun(tmp_path, monkeypatch, step, removed):
    # Unlinked first, a version left by a cut removal was installed again at the next start.
    store = CalibrationStore(tmp_path)
    store.install(document(0.064), {"gain_led1": np.ones(SHAPE, np.float32)})
    crash_at(monkeypatch, step)
    with pytest.raises(Crash):
        store.remove()
    monkeypatch.undo()
    restarted = CalibrationStore(tmp_path)
    if removed:
        with pytest.raises(NotFound):
            restarted.current()
        with pytest.raises(NotFound):  # a dangling link is no calibration to remove
            restarted.remove()
        assert list(restarted.versions.iterdir()) == [] and not restarted.link.is_symlink()
    else:
        assert restarted.current()["document"]["pixel_pitch_mm"] == 0.064
