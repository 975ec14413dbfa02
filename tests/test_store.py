"""The capture store: atomic writes, leftovers, retention, full disks, ids, encryption."""

import datetime as dt
import errno
import os
import secrets

import pytest

from appliance.errors import NotFound, StorageFull
from appliance.storage import atomic
from appliance.storage.encryption import FileCipher, read_key
from appliance.storage.store import CaptureStore, Retention, check_capture_id, new_capture_id


def writer(size: int = 1000, record: dict | None = None):
    def write(folder):
        (folder / "results").mkdir()
        (folder / "results" / "depth.npy").write_bytes(b"d" * size)
        return record or {"state": "succeeded"}

    return write


def capture_id_at(hours_ago: float) -> str:
    return new_capture_id(dt.datetime.now(dt.timezone.utc) - dt.timedelta(hours=hours_ago))


def test_save_then_read(tmp_path):
    store = CaptureStore(tmp_path)
    capture_id = new_capture_id()
    store.save(capture_id, writer())
    assert store.ids() == [capture_id]
    assert store.read_bytes(capture_id, "results/depth.npy") == b"d" * 1000
    assert store.record(capture_id) == {"state": "succeeded"}
    assert store.usage()["bytes"] > 1000


def test_ids_of_one_second_sort_by_their_millisecond(monkeypatch):
    second = dt.datetime(2026, 12, 16, 19, 30, 5, tzinfo=dt.timezone.utc)
    ids = [new_capture_id(second.replace(microsecond=ms * 1000)) for ms in (0, 1, 17, 500, 998, 999) for _ in range(20)]
    assert all(check_capture_id(capture_id) == capture_id for capture_id in ids)
    by_millisecond = [ids[k : k + 20] for k in range(0, len(ids), 20)]
    assert all(max(earlier) < min(later) for earlier, later in zip(by_millisecond, by_millisecond[1:]))
    # The millisecond in the top 10 of the 32 bits, the random bits below it.
    monkeypatch.setattr(secrets, "randbits", lambda bits: (1 << bits) - 1)
    assert new_capture_id(second.replace(microsecond=999_999)) == "20261216T193005Z-f9ffffff"
    monkeypatch.setattr(secrets, "randbits", lambda bits: 5)
    assert new_capture_id(second.replace(microsecond=1_500)) == "20261216T193005Z-00400005"


def test_leftovers_of_interrupted_writes_are_removed_and_reported(tmp_path):
    CaptureStore(tmp_path).save(kept := new_capture_id(), writer())
    (tmp_path / ".incomplete-20260101T000000Z-00000000-abcd").mkdir()
    (tmp_path / ".incomplete-20260101T000000Z-00000000-abcd" / "led1.png").write_bytes(b"half")
    (tmp_path / ".deleting-20260101T000000Z-11111111-abcd").mkdir()
    store = CaptureStore(tmp_path)
    assert len(store.removed_leftovers) == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == [kept]


def test_failed_write_leaves_nothing_and_keeps_earlier(tmp_path):
    store = CaptureStore(tmp_path)
    store.save(earlier := new_capture_id(), writer())

    def broken(folder):
        writer()(folder)
        raise RuntimeError("pipeline bug")

    with pytest.raises(RuntimeError):
        store.save(new_capture_id(), broken)
    assert store.ids() == [earlier]
    assert [p.name for p in tmp_path.iterdir()] == [earlier]


def test_disk_full_fails_with_storage_full_and_loses_nothing(tmp_path, monkeypatch):
    store = CaptureStore(tmp_path)
    store.save(earlier := new_capture_id(), writer())
    before = store.read_bytes(earlier, "results/depth.npy")

    def full(folder):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(atomic, "_fsync_tree", full)
    with pytest.raises(StorageFull):
        store.save(new_capture_id(), writer())
    assert store.ids() == [earlier]
    assert store.read_bytes(earlier, "results/depth.npy") == before
    assert [p.name for p in tmp_path.iterdir()] == [earlier]


def test_low_free_space_refuses_before_writing(tmp_path):
    store = CaptureStore(tmp_path, retention=Retention(min_free_bytes=2**62))
    with pytest.raises(StorageFull):
        store.save(new_capture_id(), writer())
    assert store.ids() == []


@pytest.mark.parametrize("retention, survivors", [
    (Retention(keep_captures=2), 2),
    (Retention(max_bytes=2500), 2),
    (Retention(max_age_hours=1.5), 2),
])
def test_retention_by_count_bytes_and_age(tmp_path, retention, survivors):
    store = CaptureStore(tmp_path)
    ids = [capture_id_at(hours) for hours in (3, 2, 1, 0)]
    for capture_id in ids:
        store.save(capture_id, writer())
    store.retention = retention
    store.apply_retention()
    assert store.ids() == sorted(ids, reverse=True)[:survivors]
    assert store.usage()["captures"] == survivors


def test_age_limit_applies_when_the_store_opens(tmp_path):
    CaptureStore(tmp_path).save(capture_id_at(30), writer())
    assert CaptureStore(tmp_path, retention=Retention(max_age_hours=24)).ids() == []


def test_delete_removes_every_file(tmp_path):
    store = CaptureStore(tmp_path)
    store.save(capture_id := new_capture_id(), writer())
    store.delete(capture_id)
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(NotFound):
        store.delete(capture_id)


@pytest.mark.parametrize("bad", ["..", "../etc", "/etc/passwd", "20260101T000000Z-deadbeef/..", "", "a" * 1000,
                                 "20260101T000000Z-deadbeef\n", ".incomplete-20260101T000000Z-deadbeef"])
def test_ids_cannot_reach_outside(tmp_path, bad):
    with pytest.raises(NotFound):
        check_capture_id(bad)
    with pytest.raises(NotFound):
        CaptureStore(tmp_path).path(bad)


def test_encrypted_store_round_trip(tmp_path):
    (tmp_path / "key").write_text(os.urandom(32).hex())
    cipher = FileCipher(read_key(tmp_path / "key"))
    store = CaptureStore(tmp_path / "store", cipher=cipher)
    store.save(capture_id := new_capture_id(), writer(record={"state": "succeeded", "label": "secret finger"}))
    on_disk = (tmp_path / "store" / capture_id / "results" / "depth.npy").read_bytes()
    assert b"ddd" not in on_disk
    assert b"secret finger" not in (tmp_path / "store" / capture_id / "job.json").read_bytes()
    assert store.read_bytes(capture_id, "results/depth.npy") == b"d" * 1000
    assert store.record(capture_id)["label"] == "secret finger"
    # A file moved to another name does not decrypt: the name is authenticated.
    with pytest.raises(ValueError):
        cipher.decrypt(on_disk, "results/normals.npy")
    other = FileCipher(bytes(32))
    with pytest.raises(ValueError):
        other.decrypt(on_disk, "results/depth.npy")


def test_key_file_must_be_32_bytes(tmp_path):
    from appliance.errors import ConfigError

    (tmp_path / "short").write_text("abcd")
    with pytest.raises(ConfigError):
        read_key(tmp_path / "short")
    (tmp_path / "raw").write_bytes(bytes(range(32)))
    assert read_key(tmp_path / "raw") == bytes(range(32))

