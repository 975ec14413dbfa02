"""Shared fixtures: small simulated rigs and helpers to write configuration files."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import numpy as np
import pytest
import yaml

from appliance.config import AppConfig, deep_merge

# A small rig keeps tests quick while ridges still span several pixels (0.45 mm at 0.064 mm).
SMALL_RIG = {
    "camera": {"backend": "simulated", "width": 320, "height": 240, "bit_depth": 10},
    "rig": {"pixel_pitch_mm": 0.064},
    "simulator": {"finger_width_mm": 12.0, "tip_offset_mm": 2.0},
}


def private_state(folder: Path) -> dict:
    """Store and key file inside ``folder``, so no test sees another's (or a developer's)."""
    return {"store": {"path": str(folder / "store")}, "api": {"keys_file": str(folder / "api-keys.json")}}


def small_rig_config(folder: Path, extra: dict | None = None) -> Path:
    """``folder/config.yaml``: the small rig with its state in ``folder``, and ``extra`` over it."""
    path = folder / "config.yaml"
    path.write_text(yaml.safe_dump(deep_merge(deep_merge(SMALL_RIG, private_state(folder)), extra or {})))
    return path


@pytest.fixture(autouse=True)
def _clean_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    """Tests never see the developer's APPLIANCE_* variables."""
    for name in list(os.environ):
        if name.startswith("APPLIANCE_"):
            monkeypatch.delenv(name)


@pytest.fixture
def small_config(tmp_path: Path) -> AppConfig:
    return AppConfig(**deep_merge(SMALL_RIG, private_state(tmp_path)))


@pytest.fixture
def write_config(tmp_path: Path):
    """Write a config file from a dict merged over the small rig; returns its path."""

    def write(extra: dict | None = None, name: str = "config.yaml") -> Path:
        data = deep_merge(SMALL_RIG, private_state(tmp_path))
        data = deep_merge(data, extra or {})
        path = tmp_path / name
        path.write_text(yaml.safe_dump(data), encoding="utf-8")
        return path

    return write


def render_stack(world) -> tuple[np.ndarray, np.ndarray]:
    """Ambient frame and one frame per LED of a SimulatedWorld."""
    return world.render_sequence()


REPO_ROOT = Path(__file__).resolve().parent.parent


def subprocess_env(extra: dict[str, str] | None = None) -> dict[str, str]:
    """Environment for ``python -m appliance`` in a child: this checkout's code comes first."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("APPLIANCE_")}
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(REPO_ROOT), env.get("PYTHONPATH")) if p)
    env.update(extra or {})
    return env


@pytest.fixture(scope="module")
def service(tmp_path_factory):
    """An httpx client of a real daemon on loopback, without keys, shared by a test module."""
    import httpx

    from tests.service_process import running_service

    folder = tmp_path_factory.mktemp("svc")
    limits = {"api": {"max_body_bytes": 1024 * 1024}}  # small, so the 413 tests send little
    path = small_rig_config(folder, limits)
    with running_service(path) as base:
        with httpx.Client(base_url=base, timeout=30) as client:
            client.state_dir = folder / "store"
            yield client


@pytest.fixture(scope="module")
def finished_capture(service):
    from tests.service_process import wait_for_job

    response = service.post("/v1/captures", json={"label": "test"})
    assert response.status_code == 202
    assert response.headers["location"].endswith(response.json()["id"])
    record = wait_for_job(service, response.headers["location"])
    assert record["state"] == "succeeded", record
    return record


@pytest.fixture
def tmpfs(tmp_path: Path):
    """``mount(size_mb, inodes=None)``: a new tmpfs of that size (and as many files and
    folders, counting its root, when ``inodes`` is given) under ``tmp_path``, unmounted after the
    test (a full or a read-only filesystem, made for real). Needs root, as CI has."""
    if os.geteuid() != 0:
        pytest.skip("mounting a tmpfs needs root (CI runs as root)")
    mounted: list[Path] = []

    def mount(size_mb: int, *, inodes: int | None = None) -> Path:
        point = tmp_path / f"tmpfs-{len(mounted)}"
        point.mkdir()
        options = f"size={size_mb}m" + (f",nr_inodes={inodes}" if inodes else "")
        subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(point)], check=True)
        mounted.append(point)
        return point

    yield mount
    for point in reversed(mounted):
        subprocess.run(["mount", "-o", "remount,rw", str(point)], check=False)
        subprocess.run(["umount", str(point)], check=True)
