"""Browser login: key once, HttpOnly SameSite=Strict cookie, CSRF on writes, logout,
stale and forged cookies, cross-site writes; /docs offline behind the same login."""

from __future__ import annotations

import contextlib
import re
from collections.abc import Iterator

import httpx
import pytest

from appliance.service.keys import KeyFile
from tests.conftest import small_rig_config
from tests.service_process import running_daemon, running_service


@pytest.fixture(scope="module")
def keyed(tmp_path_factory):
    folder = tmp_path_factory.mktemp("session")
    config_path = small_rig_config(folder)
    operator, _ = KeyFile(folder / "api-keys.json").add("kiosk", "operator")
    reader, _ = KeyFile(folder / "api-keys.json").add("wall", "reader")
    with running_daemon(config_path) as daemon:
        yield daemon.base, operator, reader


@contextlib.contextmanager
def login(base: str, key: str) -> Iterator[tuple[httpx.Client, httpx.Response]]:
    with httpx.Client(base_url=base, timeout=30) as client:
        yield client, client.post("/v1/session", json={"key": key})


def test_a_wrong_key_is_refused_and_sets_no_cookie(keyed):
    base, operator, _ = keyed
    with login(base, operator + "x") as (client, answer):
        assert answer.status_code == 401 and answer.headers["content-type"] == "application/problem+json"
        assert "set-cookie" not in answer.headers
        assert client.get("/v1/session").json() == {"required": True, "authenticated": False, "key_id": None,
                                                    "role": None, "expires": None, "csrf_token": None}


def test_login_sets_a_strict_httponly_cookie_that_reads_and_with_csrf_writes(keyed):
    base, operator, _ = keyed
    with login(base, operator) as (client, answer):
        assert answer.status_code == 200
        cookie = answer.headers["set-cookie"]
        assert "HttpOnly" in cookie and "SameSite=strict" in cookie and "Path=/" in cookie
        state = answer.json()
        assert state["authenticated"] and state["role"] == "operator" and state["csrf_token"]
        assert client.get("/v1/status").status_code == 200
        assert client.get("/v1/session").json()["csrf_token"] == state["csrf_token"]
        refused = client.post("/v1/captures", json={})
        assert refused.status_code == 403 and refused.json()["type"].endswith("/csrf_rejected")
        wrong = client.post("/v1/captures", json={}, headers={"X-CSRF-Token": "0" * 32})
        assert wrong.status_code == 403
        accepted = client.post("/v1/captures", json={}, headers={"X-CSRF-Token": state["csrf_token"]})
        assert accepted.status_code == 202


def test_a_reader_session_cannot_capture(keyed):
    base, _, reader = keyed
    with login(base, reader) as (client, answer):
        token = answer.json()["csrf_token"]
        assert client.post("/v1/captures", json={}, headers={"X-CSRF-Token": token}).status_code == 403


def test_logout_ends_the_session_even_for_a_copied_cookie(keyed):
    base, operator, _ = keyed
    with login(base, operator) as (client, answer):
        copied = client.cookies["appliance_session"]
        token = answer.json()["csrf_token"]
        assert client.delete("/v1/session").status_code == 403  # no CSRF token: another site cannot log us out
        assert client.delete("/v1/session", headers={"X-CSRF-Token": token}).status_code == 204
        assert "appliance_session" not in client.cookies
    with httpx.Client(base_url=base, timeout=30, cookies={"appliance_session": copied}) as stale:
        response = stale.get("/v1/status")
        assert response.status_code == 401 and response.json()["type"].endswith("/unauthorized")
        assert stale.get("/v1/session").json()["authenticated"] is False


@pytest.mark.parametrize("forged", ["", "garbage", "0123.9999999999.kiosk.deadbeef", "a" * 5000])
def test_forged_cookies_are_refused(keyed, forged):
    base, operator, _ = keyed
    with httpx.Client(base_url=base, timeout=30, cookies={"appliance_session": forged}) as client:
        response = client.get("/v1/captures")
        assert response.status_code == 401 and response.headers["content-type"] == "application/problem+json"
    with login(base, operator) as (client, _):  # a real cookie with its key id changed fails its signature
        real = client.cookies["appliance_session"]
        session_id, expires, _, signature = real.split(".")
        tampered = f"{session_id}.{int(expires) + 3600}.wall.{signature}"
    with httpx.Client(base_url=base, timeout=30, cookies={"appliance_session": tampered}) as client:
        assert client.get("/v1/status").status_code == 401
    assert httpx.get(base + "/healthz").status_code == 200


def test_a_cookie_or_csrf_token_with_non_ascii_bytes_is_refused_not_a_crash(keyed):
    base, operator, _ = keyed
    for route in ("/v1/status", "/v1/session"):
        response = httpx.get(base + route, headers={"Cookie": b"appliance_session=\xc3\xa9.1.k.\xc3\xa9"})
        assert response.status_code in (200, 401) and response.status_code != 500, response.text
        if route == "/v1/status":
            assert response.status_code == 401 and response.json()["type"].endswith("/unauthorized")
    with login(base, operator) as (client, _):
        refused = client.post("/v1/captures", json={}, headers={"X-CSRF-Token": b"\xc3\xa9"})
        assert refused.status_code == 403 and refused.json()["type"].endswith("/csrf_rejected")


def test_cross_site_posts_are_refused_even_with_a_key(keyed):
    base, operator, _ = keyed
    for headers in ({"Origin": "http://evil.example"}, {"Sec-Fetch-Site": "cross-site"}, {"Origin": "null"}):
        response = httpx.post(base + "/v1/captures", json={}, headers={"X-API-Key": operator, **headers})
        assert response.status_code == 403, headers
        assert response.json()["type"].endswith("/cross_origin")
    same = httpx.post(base + "/v1/captures", json={}, headers={"X-API-Key": operator, "Origin": base})
    assert same.status_code == 202


def test_docs_are_offline_and_behind_the_login(keyed):
    base, operator, _ = keyed
    assert httpx.get(base + "/docs").status_code == 401
    assert httpx.get(base + "/docs/assets/swagger-ui-bundle.js").status_code == 401
    with login(base, operator) as (client, _):
        page = client.get("/docs")
        assert page.status_code == 200 and "swagger-ui" in page.text
        assert not re.search(r"(src|href)=\"(https?:)?//", page.text)  # nothing from another host
        assert "default-src 'self'" in page.headers["content-security-policy"]
        script = client.get("/docs/assets/swagger-ui-bundle.js")
        assert script.status_code == 200 and len(script.content) > 100_000
        assert client.get("/docs/assets/..%2Fswagger-ui.js").status_code in (404, 422)


def test_the_page_and_its_assets_come_from_the_package(tmp_path):
    config_path = small_rig_config(tmp_path)
    with running_service(config_path) as base, httpx.Client(base_url=base, timeout=30) as client:
        page = client.get("/")
        assert page.status_code == 200 and "<main>" in page.text
        assert "script-src 'self'" in page.headers["content-security-policy"]
        for asset in re.findall(r"(?:src|href)=\"(/static/[^\"]+)\"", page.text):
            assert client.get(asset).status_code == 200, asset
        assert not re.search(r"(src|href)=\"(https?:)?//", page.text)
        missing = client.get("/static/nothing.js")
        assert missing.status_code == 404 and missing.headers["content-type"] == "application/problem+json"
        # Without keys there is nothing to log in to; cross-site writes are still refused.
        assert client.get("/v1/session").json()["authenticated"] is True
        assert client.post("/v1/captures", headers={"Origin": "http://evil.example"}).status_code == 403


def test_a_path_with_control_characters_cannot_forge_a_log_line(small_config, caplog):
    from tests.inprocess_server import build_service, serving

    caplog.set_level("INFO", logger="appliance.access")
    with serving(build_service(small_config)) as base:
        response = httpx.get(base + "/v1/captures/%0a2026-12-24%20FAKE%20INFO%20forged%1b[31m")
        assert response.status_code in (404, 422)
    lines = [record.getMessage() for record in caplog.records if record.name == "appliance.access"]
    forged = [line for line in lines if "FAKE" in line]
    assert forged and all("\n" not in line and "\x1b" not in line for line in forged)
    assert "\\x0a2026-12-24 FAKE INFO forged\\x1b[31m" in forged[0]
