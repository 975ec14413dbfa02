"""A store on a filesystem that fills up: the capture that does not fit fails with
``storage_full`` (numpy's and OpenCV's write errors carry no errno) and nothing stored is lost."""

import errno
import os
import subprocess
import sys

import pytest

from appliance.config import AppConfig
from appliance.errors import ConfigError
from appliance.storage import atomic
from appliance.service.jobs import CaptureRequest, Job
from appliance.storage.store import new_capture_id
from tests.conftest import SMALL_RIG, deep_merge, private_state, subprocess_env
from tests.inprocess_server import build_service, hardware_open


def test_a_capture_that_does_not_fit_is_storage_full(tmp_path, tmpfs, caplog):
    tiny_filesystem = tmpfs(8)  # room for one capture of the small rig (about 5 MB), not two
    config = AppConfig(**deep_merge(deep_merge(SMALL_RIG, private_state(tmp_path)),
                                    {"store": {"path": str(tiny_filesystem), "min_free_bytes": 0}}))
    with hardware_open(build_service(config)) as service:
        jobs = [Job(id=new_capture_id(), request=CaptureRequest()) for _ in range(3)]
        service._execute(jobs[0])
        assert jobs[0].state == "succeeded", jobs[0].error
        depth = service.store.read_bytes(jobs[0].id, "results/depth.npy")
        for job in jobs[1:]:
            service._execute(job)
            assert (job.state, job.error["type"]) == ("failed", "storage_full"), job.error
        assert service.rig_state == "idle"
    assert service.store.read_bytes(jobs[0].id, "results/depth.npy") == depth
    assert not [p.name for p in tiny_filesystem.iterdir() if p.name.startswith(".incomplete-")]
    assert service.store.record(jobs[1].id)["error"]["type"] == "storage_full"  # its small record fits
    assert not [r for r in caplog.records if r.exc_info]  # an expected failure, not a traceback


@pytest.mark.parametrize("code, refused", [(errno.ENOSPC, False), (errno.EDQUOT, False), (errno.EACCES, True),
                                           (errno.EROFS, True)])
def test_a_full_store_is_no_configuration_error(tmp_path, monkeypatch, code, refused):
    # On a full ext4 store the start-up probe's mkdir fails with ENOSPC: the daemon exited 2
    # (a configuration error), which the unit's RestartPreventExitStatus=2 leaves down for good.
    def failing_mkdtemp(**_):
        raise OSError(code, os.strerror(code))

    monkeypatch.setattr(atomic.tempfile, "mkdtemp", failing_mkdtemp)
    if refused:
        with pytest.raises(ConfigError, match=f"store.path cannot write in .*{os.strerror(code)}"):
            atomic.check_writable_folder(tmp_path, what="store.path", error=ConfigError)
    else:
        atomic.check_writable_folder(tmp_path, what="store.path", error=ConfigError)


@pytest.mark.parametrize("store_exists, folder", [(False, "the store's folder"), (True, "the calibrations folder")])
def test_a_store_folder_that_a_full_disk_cannot_hold_stops_serve_with_one_line(write_config, tmpfs, store_exists,
                                                                               folder):
    # The start-up probe lets a full disk pass (the daemon answers 507 once running), but
    # the store lock's mkdir, then the calibration store's, raised ENOSPC: a traceback.
    full = tmpfs(1, inodes=3 if store_exists else 2)  # no room for another file or folder
    (full / "filler").touch()
    if store_exists:
        (full / "store").mkdir()
    path = write_config({"store": {"path": str(full / "store")}})
    done = subprocess.run([sys.executable, "-m", "appliance", "--config", str(path), "serve"],
                          capture_output=True, text=True, timeout=60, env=subprocess_env())
    assert done.returncode == 1, done.stderr
    assert f"no space left to make {folder}" in done.stderr
    assert "Traceback" not in done.stderr
