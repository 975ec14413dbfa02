"""The API key file: every entry the daemon reads has what authentication needs."""

from __future__ import annotations

import json

import pytest

from appliance.errors import ConfigError
from appliance.service.keys import KeyFile, KeyRing

SHA256 = "0" * 64


@pytest.mark.parametrize(("entry", "problem"), [
    ({"name": "kiosk", "role": "operator", "sha256": SHA256}, "entry 0 needs a string 'id'"),
    ({"id": 7, "role": "operator", "sha256": SHA256}, "entry 0 needs a string 'id'"),
    ({"id": "ab12", "role": "admin", "sha256": SHA256}, "entry 0 needs a 'role' of reader or operator"),
    ({"id": "ab12", "role": "reader"}, "entry 0 needs a string 'sha256'"),
    ("apk_ab12_secret", "entry 0 must be an object"),
], ids=["no-id", "numeric-id", "unknown-role", "no-hash", "not-an-object"])
def test_an_unusable_entry_is_a_clear_config_error(tmp_path, entry, problem):
    path = tmp_path / "api-keys.json"
    path.write_text(json.dumps({"keys": [entry]}), encoding="utf-8")
    with pytest.raises(ConfigError, match=problem):
        KeyRing(path)


def test_keys_the_command_adds_are_read_back(tmp_path):
    key_file = KeyFile(tmp_path / "api-keys.json")
    key, entry = key_file.add("kiosk", "operator")
    assert KeyRing(key_file.path).match(key) == entry
