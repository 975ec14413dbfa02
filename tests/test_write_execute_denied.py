"""The daemon does its whole work with writable-then-executable memory denied, as the systemd
unit starts it (``MemoryDenyWriteExecute=yes``).

A dependency that generates code at run time (a JIT such as Numba's, or a C trampoline)
would pass every other test and then fail on the board, in the pipeline worker or the
reference reader, with the unit's setting in force. Here the daemon and every process it
starts run under the kernel's own denial, the one systemd applies.
"""

import subprocess
import sys
from pathlib import Path

import httpx
import pytest

from tests.conftest import REPO_ROOT, small_rig_config, subprocess_env
from tests.service_process import running_daemon, wait_for_job

LAUNCHER = ("-m", "tests.write_execute")
UNIT = REPO_ROOT / "deploy/systemd/appliance.service"

# Asks for a mapping that is writable and executable at once: what a JIT does first.
WRITABLE_EXECUTABLE = ("import mmap; mmap.mmap(-1, mmap.PAGESIZE, "
                       "prot=mmap.PROT_READ | mmap.PROT_WRITE | mmap.PROT_EXEC); print('mapped')")


def _python(*arguments: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, *arguments], capture_output=True, text=True, timeout=60,
                          env=subprocess_env(), cwd=REPO_ROOT)


@pytest.fixture(scope="module")
def denial():
    """Skips where the kernel cannot deny it (before Linux 6.3): the unit's seccomp fallback is systemd's own."""
    probe = _python(*LAUNCHER, "-c", "pass")
    if probe.returncode != 0:
        pytest.skip(f"this kernel has no PR_SET_MDWE: {probe.stderr.strip().splitlines()[-1]}")


def test_the_unit_denies_writable_executable_memory():
    settings = [line.strip() for line in UNIT.read_text().splitlines()]
    assert "MemoryDenyWriteExecute=yes" in settings


def test_the_launcher_denies_what_a_jit_needs(denial):
    assert _python("-c", WRITABLE_EXECUTABLE).stdout.strip() == "mapped"
    denied = _python(*LAUNCHER, "-c", WRITABLE_EXECUTABLE)
    assert denied.returncode != 0 and "PermissionError" in denied.stderr
    # Children started by a denied process are denied too (the pipeline worker, the reference reader).
    child = f"import subprocess, sys; sys.exit(subprocess.run([sys.executable, '-c', {WRITABLE_EXECUTABLE!r}]).returncode)"
    assert _python(*LAUNCHER, "-c", child).returncode != 0


def test_capture_print_formats_and_verify_all_work_under_the_denial(denial, tmp_path: Path):
    config = small_rig_config(tmp_path)
    with running_daemon(config, launcher=LAUNCHER) as daemon, \
            httpx.Client(base_url=daemon.base, timeout=60) as client:
        response = client.post("/v1/captures", json={"finger": "right_index"})
        assert response.status_code == 202, response.text
        record = wait_for_job(client, response.headers["location"])
        assert record["state"] == "succeeded", record
        assert record["quality"]["nfiq2"] is not None, record["quality"]  # NFIQ 2 ran
        base = f"/v1/captures/{record['id']}"
        downloads = {
            "template": client.get(base + "/template", params={"format": "iso19794-2"}),  # MINDTCT
            "wsq": client.get(base + "/fingerprint", params={"format": "wsq"}),
            "iso19794-4": client.get(base + "/fingerprint", params={"format": "iso19794-4"}),
            "an2": client.get(base + "/transaction.an2"),
            "depth": client.get(base + "/depth"),
        }
        assert {name: r.status_code for name, r in downloads.items()} == dict.fromkeys(downloads, 200)
        # The WSQ is decoded by the reference reader, a child process of the daemon.
        verified = client.post(base + "/verify", content=downloads["wsq"].content,
                               headers={"content-type": "application/octet-stream"})
        assert verified.status_code == 200, verified.text
        assert verified.json()["decision"] == "match"
        assert client.get("/v1/status").json()["rig"] == "idle"
    assert "Traceback" not in daemon.output and "PermissionError" not in daemon.output
