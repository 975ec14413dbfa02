"""Every job that got a 202 has one known fate, on the service without its hardware thread
(jobs are taken off the queue by hand): a record the disk refused is still answered, a
deleted job stays deleted, and an enrolment is deleted whole or not at all."""

import subprocess

import pytest

from appliance.commands.serve import build_store
from appliance.config import AppConfig
from appliance.errors import NotFound, RigBusy, StorageFull, StorageUnavailable
from appliance.service.enrolments import EnrolmentService
from appliance.service.jobs import CaptureRequest, Job
from appliance.storage.store import CaptureStore, new_capture_id
from tests.conftest import SMALL_RIG, deep_merge, private_state
from tests.inprocess_server import build_service, hardware_open


@pytest.fixture
def config(tmp_path) -> AppConfig:
    return AppConfig(**deep_merge(SMALL_RIG, private_state(tmp_path)))


def test_an_interrupted_job_the_disk_refuses_is_answered_and_stored_once_there_is_room(config, monkeypatch):
    running = {**Job(id=new_capture_id(), request=CaptureRequest(label="mid-capture")).to_record(), "state": "running"}
    build_store(config).write_pending(running)  # what a daemon killed mid-capture leaves
    real_save = CaptureStore.save

    def full(self, capture_id, write):
        raise StorageFull("no space left on the store's filesystem")

    monkeypatch.setattr(CaptureStore, "save", full)
    service = build_service(config)
    answered = service.job(running["id"])
    assert (answered["state"], answered["error"]["type"], answered["label"]) == ("failed", "interrupted_by_restart",
                                                                                  "mid-capture")
    assert [item["id"] for item in service.list_jobs(limit=10, before=None)[0]] == [running["id"]]
    assert service.store.pending_records()[0]["state"] == "failed"  # a later start keeps the outcome

    monkeypatch.setattr(CaptureStore, "save", real_save)
    service._retention_due()  # retention's round stores what waited in memory
    assert service.store.record(running["id"])["error"]["type"] == "interrupted_by_restart"
    assert service.store.pending_records() == [] and service._unstored == {}


def test_a_job_deleted_after_its_cancel_while_queued_is_not_stored_when_it_leaves_the_queue(config):
    service = build_service(config)
    job = service.submit(CaptureRequest(label="changed my mind"))
    assert service.cancel(job.id)["state"] == "cancelled"
    service.delete(job.id)
    with pytest.raises(NotFound):
        service.job(job.id)
    service._finish_unstarted(service._queue.get_nowait())  # as the hardware thread takes it off
    with pytest.raises(NotFound):
        service.job(job.id)
    assert job.id not in service.store.ids() and service.store.pending_records() == []
    assert job.id not in [item["id"] for item in service.list_jobs(limit=10, before=None)[0]]


def test_an_enrolment_with_a_capture_waiting_is_not_deleted_at_all(config):
    with hardware_open(build_service(config)) as service:
        enrolments = EnrolmentService(service)
        enrolment = enrolments.create(subject="enrol-77", fingers=[2, 3], attempts=1)["id"]
        first = enrolments.submit_attempt(enrolment)["id"]
        service._execute(service._queue.get_nowait())
        assert service.job(first)["state"] == "succeeded"
        second = enrolments.submit_attempt(enrolment)["id"]
        with pytest.raises(RigBusy, match=f"capture {second} of enrolment {enrolment} is queued"):
            enrolments.delete(enrolment)
        assert service.job(first)["state"] == "succeeded" and first in service.store.ids()
        fingers = enrolments.get(enrolment)["fingers"]
        assert [[a["capture"] for a in finger["captures"]] for finger in fingers] == [[first], [second]]
        assert fingers[0]["best"]["capture"] == first
        service.cancel(second)
        enrolments.delete(enrolment)
        with pytest.raises(NotFound):
            enrolments.get(enrolment)
        assert first not in service.store.ids()


def test_a_store_remounted_read_only_is_storage_unavailable_not_an_internal_error(tmp_path, tmpfs):
    filesystem = tmpfs(16)
    config = AppConfig(**deep_merge(deep_merge(SMALL_RIG, private_state(tmp_path)),
                                    {"store": {"path": str(filesystem / "store"), "min_free_bytes": 0}}))
    with hardware_open(build_service(config)) as service:
        subprocess.run(["mount", "-o", "remount,ro", str(filesystem)], check=True)  # as a failing disk is
        with pytest.raises(StorageUnavailable, match="Read-only file system"):
            service.submit(CaptureRequest())
        job = Job(id=new_capture_id(), request=CaptureRequest())
        service._execute(job)
        assert (job.state, job.error["type"]) == ("failed", "storage_unavailable"), job.error
        assert service.rig_state == "idle"


def test_a_store_whose_folder_vanished_is_storage_unavailable(config):
    service = build_service(config)
    moved = service.store.root.with_name("moved-away")
    service.store.root.rename(moved)
    with pytest.raises(StorageUnavailable, match="cannot be listed"):
        service.list_jobs(limit=10, before=None)
    with pytest.raises(StorageUnavailable):
        service.submit(CaptureRequest())
    moved.rename(service.store.root)


def test_retention_on_a_store_that_cannot_be_listed_leaves_the_hardware_thread_running(config):
    service = build_service(config)
    moved = service.store.root.with_name("moved-away")
    service.store.root.rename(moved)
    try:
        service._retention_due()  # logged; raising here would end the hardware thread
    finally:
        moved.rename(service.store.root)


def test_a_record_stored_after_its_job_was_deleted_is_removed_again(config, monkeypatch):
    """Retention stores a refused record while a DELETE of it runs: the delete wins."""
    service = build_service(config)
    record = {**Job(id=new_capture_id(), request=CaptureRequest()).to_record(), "state": "failed"}
    service._unstored[record["id"]] = record
    real_save = CaptureStore.save

    def deleted_while_saving(self, capture_id, write):
        service.delete(capture_id)  # the DELETE lands while the record is being written
        return real_save(self, capture_id, write)

    monkeypatch.setattr(CaptureStore, "save", deleted_while_saving)
    service._retention_due()
    assert record["id"] not in service.store.ids() and service._unstored == {}
    with pytest.raises(NotFound):
        service.job(record["id"])


def test_an_enrolment_whose_accepted_print_was_deleted_says_so_and_sends_no_transaction_without_it(config):
    with hardware_open(build_service(config)) as service:
        enrolments = EnrolmentService(service)
        enrolment = enrolments.create(subject="enrol-78", fingers=[2], attempts=1)["id"]
        capture = enrolments.submit_attempt(enrolment)["id"]
        service._execute(service._queue.get_nowait())
        assert service.job(capture)["state"] == "succeeded"
        assert enrolments.transaction(enrolment).startswith(b"1.001:")
        service.delete(capture)
        attempt = enrolments.get(enrolment)["fingers"][0]["captures"][0]
        assert attempt["state"] == "lost" and attempt["reasons"][0]["code"] == "capture_lost"
        with pytest.raises(RigBusy, match=f"the print of right_index \\(capture {capture}\\) is no longer stored"):
            enrolments.transaction(enrolment)


def test_an_enrolment_attempt_whose_record_vanished_before_it_ended_is_given_back(config, monkeypatch):
    # It was marked "lost", as a deleted print is, and so used up the subject's attempt.
    service = build_service(config)
    enrolments = EnrolmentService(service)
    enrolment = enrolments.create(subject="enrol-79", fingers=[2], attempts=1)["id"]
    capture = enrolments.submit_attempt(enrolment)["id"]
    real_job = service.job

    def vanished(capture_id):
        if capture_id == capture:
            raise NotFound(f"no capture {capture_id}")
        return real_job(capture_id)

    monkeypatch.setattr(service, "job", vanished)
    finger = enrolments.get(enrolment)["fingers"][0]
    attempt = finger["captures"][0]
    assert (attempt["state"], attempt["reasons"][0]["code"]) == ("failed", "capture_lost")
    assert (finger["status"], finger["attempts_used"], finger["attempts_left"]) == ("pending", 0, 1)
