"""Enrolments over REST: fingers in turn, a retry for a poor presentation, one transaction."""

import httpx
import nistitl
import pytest

pytest.importorskip("nbis")  # the retry is decided by NIST's NFIQ 2, which ships for x86-64 only

from appliance.config import AppConfig
from appliance.errors import PipelineCrashed
from appliance.hardware.simulated import SimulatedWorld
from tests.conftest import SMALL_RIG, deep_merge, private_state
from tests.inprocess_server import build_service, serving
from tests.service_process import wait_for_job

SUBJECT = "enrol-5b21"
# Between this test's sharp small-rig prints (NFIQ 2 46-50 since the mask reaches the
# steep sides, where at 0.064 mm a pixel most of that skin is unresolved; 49-53 before,
# on the earlier patterns) and its 0.3 mm-blurred one (22; 38 before).
LIMITS = {"quality": {"min_nfiq2": 40}}
BLUR = {"simulator": {"subsurface_blur_mm": 0.3}}


@pytest.fixture
def rig(tmp_path):
    config = AppConfig(**deep_merge(deep_merge(SMALL_RIG, private_state(tmp_path)), LIMITS))
    service = build_service(config)
    with serving(service) as base, httpx.Client(base_url=base, timeout=60) as client:
        client.service = service
        client.blurred = SimulatedWorld.from_config(AppConfig(**deep_merge(deep_merge(SMALL_RIG, BLUR), LIMITS)))
        yield client


def present(client, world) -> None:
    """Put another presentation of the finger under the rig (both simulated devices see it)."""
    client.service.camera.world = world
    client.service.leds.world = world


def attempt(client, url) -> dict:
    response = client.post(url + "/captures")
    assert response.status_code == 202, response.text
    return wait_for_job(client, response.headers["location"])


def test_three_fingers_with_one_blurred_presentation_end_in_one_transaction(rig):
    response = rig.post("/v1/enrolments", json={"subject": SUBJECT, "fingers": ["right_index", "right_middle", "left_index"],
                                                "attempts": 2})
    assert response.status_code == 201, response.text
    url = response.headers["location"]
    enrolment = response.json()
    assert enrolment["state"] == "open" and enrolment["next"]["name"] == "right_index"
    assert enrolment["next"]["repeat"] is False
    sharp = rig.service.camera.world

    first = attempt(rig, url)
    assert first["finger"] == 2 and first["subject"] == SUBJECT and first["enrolment"] == enrolment["id"]
    assert rig.get(url).json()["next"]["name"] == "right_middle"

    present(rig, rig.blurred)
    blurred = attempt(rig, url)
    assert blurred["quality"]["verdict"] == "retry"
    step = rig.get(url).json()["next"]
    assert step["name"] == "right_middle" and step["repeat"] is True and step["attempt"] == 2
    assert [reason["code"] for reason in step["reasons"]] == ["nfiq2_low"]
    assert rig.get(url + "/transaction.an2").status_code == 409

    present(rig, sharp)
    assert attempt(rig, url)["quality"]["verdict"] == "accept"
    last = attempt(rig, url)
    assert last["finger"] == 7
    done = rig.get(url).json()
    assert done["state"] == "complete" and done["next"] is None
    assert [f["status"] for f in done["fingers"]] == ["accepted"] * 3
    middle = done["fingers"][1]
    assert middle["attempts_used"] == 2 and middle["best"]["capture"] != blurred["id"]
    assert rig.post(url + "/captures").status_code == 409

    response = rig.get(url + "/transaction.an2")
    assert response.status_code == 200
    assert response.headers["content-disposition"] == f'attachment; filename="{enrolment["id"]}.an2"'
    message = nistitl.Message()
    message.parse(response.content)
    assert message[0].TCN == enrolment["id"] and message[1][3].value == SUBJECT
    assert [record.FGP for record in message.iter(14)] == ["2", "3", "7"]
    assert [record[994].value for record in message.iter(14)] == [
        f"{f['best']['capture']}.zip" for f in done["fingers"]]

    assert rig.delete(url).status_code == 204
    assert rig.get(url).status_code == 404
    for finger in done["fingers"]:
        for capture in finger["captures"]:
            assert rig.get(f"/v1/captures/{capture['capture']}").status_code == 404


@pytest.mark.parametrize("body, field", [
    ({"subject": SUBJECT, "fingers": [2, "right_index"]}, "fingers"),
    ({"subject": SUBJECT, "fingers": ["left_ring", "left_ring"]}, "fingers"),
    ({"subject": SUBJECT, "fingers": [2], "attempts": 0}, "attempts"),
    ({"subject": SUBJECT, "fingers": [12]}, "fingers"),
    ({"subject": SUBJECT, "fingers": []}, "fingers"),
    ({"subject": SUBJECT, "fingers": [0]}, "fingers"),
    ({"subject": "two words", "fingers": [2]}, "subject"),
    ({"fingers": [2]}, "subject"),
])
def test_bad_enrolments_are_422_naming_the_field_and_store_nothing(rig, body, field):
    folder = rig.service.store.root / "enrolments"
    response = rig.post("/v1/enrolments", json=body)
    assert response.status_code == 422
    assert response.headers["content-type"] == "application/problem+json"
    assert field in response.json()["detail"]
    assert not list(folder.glob("*.json"))


def test_enrolment_records_are_encrypted_and_expire(tmp_path):
    import datetime as dt

    from appliance.storage.encryption import FileCipher
    from appliance.storage.enrolments import EnrolmentStore

    store = EnrolmentStore(tmp_path, cipher=FileCipher(bytes(range(32))))
    old, new = "20261214T080000Z-0123abcd", "20261216T070000Z-89abcdef"
    for enrolment_id in (old, new):
        store.save({"id": enrolment_id, "subject": SUBJECT, "captures": []})
    assert all(SUBJECT.encode() not in path.read_bytes() for path in tmp_path.iterdir())
    assert store.load(new)["subject"] == SUBJECT
    now = dt.datetime(2026, 12, 16, 8, 0, tzinfo=dt.timezone.utc)
    assert store.expired(24, now) == [old]
    store.delete(old)
    assert store.ids() == [new]


def test_retention_removes_old_enrolments_with_the_captures(rig):
    url = rig.post("/v1/enrolments", json={"subject": SUBJECT, "fingers": [1]}).headers["location"]
    store = rig.service.config.store
    rig.service.config = rig.service.config.model_copy(update={"store": store.model_copy(update={"max_age_hours": 1e-9})})
    for hook in rig.service.retention_hooks:
        hook()
    assert rig.get(url).status_code == 404


def test_an_attempt_the_appliance_lost_is_given_back(rig):
    # A capture lost to the appliance (here its pipeline crashing; a restart, a full store
    # or a rig fault likewise) used up the subject's attempt: with one attempt the finger
    # was 'exhausted' and the transaction a 409 about a print "no longer stored".
    response = rig.post("/v1/enrolments", json={"subject": SUBJECT, "fingers": ["right_index"], "attempts": 1})
    url = response.headers["location"]
    real_run = rig.service.pipeline.run

    def crash(*arguments, **options):
        raise PipelineCrashed("the pipeline process died with exit code -9")

    rig.service.pipeline.run = crash
    lost = attempt(rig, url)
    assert (lost["state"], lost["error"]["type"]) == ("failed", "pipeline_crashed")
    enrolment = rig.get(url).json()
    (finger,) = enrolment["fingers"]
    assert (enrolment["state"], finger["status"], finger["attempts_used"], finger["attempts_left"]) == (
        "open", "pending", 0, 1)
    assert finger["best"] is None
    assert enrolment["next"]["attempt"] == 1 and enrolment["next"]["repeat"] is True
    assert [reason["code"] for reason in enrolment["next"]["reasons"]] == ["pipeline_crashed"]

    rig.service.pipeline.run = real_run
    taken = attempt(rig, url)
    assert taken["state"] == "succeeded", taken
    enrolment = rig.get(url).json()
    assert enrolment["state"] == "complete" and enrolment["fingers"][0]["attempts_used"] == 1
    assert enrolment["fingers"][0]["best"]["capture"] == taken["id"]
    assert rig.get(url + "/transaction.an2").status_code == 200
