import subprocess
import sys
from importlib import resources

import pytest
import yaml

from tests.conftest import subprocess_env

from appliance.config import AppConfig, load_config
from appliance.errors import ConfigError


def test_the_packaged_config_yaml_documents_every_key_at_its_default():
    documented = yaml.safe_load(resources.files("appliance").joinpath("config.yaml").read_text(encoding="utf-8"))
    assert documented == AppConfig().model_dump(mode="json")


def test_packaged_default_selects_simulated_rig_on_loopback(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # no ./config.yaml here
    config, source = load_config()
    assert source == "packaged default config.yaml"
    assert config.leds.backend == "simulated" and config.camera.backend == "simulated"
    assert config.api.host == "127.0.0.1"
    assert config.rig.leds.count == 7 and config.rig.leds.elevation_deg == 45


def test_search_order_explicit_then_env_then_cwd(tmp_path, monkeypatch, write_config):
    cwd_file = write_config({"api": {"port": 9001}}, name="config.yaml")
    env_file = write_config({"api": {"port": 9002}}, name="env.yaml")
    explicit = write_config({"api": {"port": 9003}}, name="explicit.yaml")
    monkeypatch.chdir(cwd_file.parent)
    assert load_config()[0].api.port == 9001
    monkeypatch.setenv("APPLIANCE_CONFIG", str(env_file))
    assert load_config()[0].api.port == 9002
    assert load_config(explicit)[0].api.port == 9003


def test_environment_overrides_file(write_config, monkeypatch):
    path = write_config({"api": {"port": 9001}})
    monkeypatch.setenv("APPLIANCE_API__PORT", "9100")
    assert load_config(path)[0].api.port == 9100


def test_environment_overrides_merge_into_the_file_and_take_json_where_a_key_holds_a_list(write_config, monkeypatch):
    path = write_config({"api": {"port": 9001, "queue_size": 3}})
    monkeypatch.setenv("appliance_api__host", "::1")  # names are case-insensitive
    monkeypatch.setenv("APPLIANCE_SIMULATOR__RIDGE_PERIOD_RANGE_MM", "[0.42, 0.5]")
    config = load_config(path)[0]
    assert (config.api.host, config.api.port, config.api.queue_size) == ("::1", 9001, 3)
    assert config.simulator.ridge_period_range_mm == (0.42, 0.5)


@pytest.mark.parametrize("name, value, expected", [
    ("APPLIANCE_SIMULATOR__RIDGE_PERIOD_RANGE_MM", "0.4,0.5", "must be JSON"),
    ("APPLIANCE_API__PORT", "ninety", "api.port = 'ninety': Input should be a valid integer, unable to parse string "
                                      "as an integer (set by APPLIANCE_API__PORT)"),
    ("APPLIANCE_CAMERA__BIT_DEPTH", "9", "(set by APPLIANCE_CAMERA__BIT_DEPTH)"),
    ("APPLIANCE_API", '{"port": "abc"}', "api.port = 'abc': Input should be a valid integer, unable to parse "
                                          "string as an integer (set by APPLIANCE_API)"),
    # An empty path is the working directory, an empty host every address: both refused.
    ("APPLIANCE_STORE__PATH", "", "store.path = '': Value error, must not be empty: give a path "
                                  "(set by APPLIANCE_STORE__PATH)"),
    ("APPLIANCE_API__KEYS_FILE", " ", "api.keys_file = ' ': Value error, must not be empty"),
    ("APPLIANCE_STORE__ENCRYPTION_KEY_FILE", "", "store.encryption_key_file = '': Value error, must not be empty"),
    ("APPLIANCE_API__HOST", "", "api.host = '': String should have at least 1 character (set by APPLIANCE_API__HOST)"),
    ("APPLIANCE_API__HOST", " ", "api.host = ' ': String should match pattern"),
])
def test_a_bad_environment_value_names_the_variable_or_key(write_config, monkeypatch, name, value, expected):
    path = write_config({})
    monkeypatch.setenv(name, value)
    with pytest.raises(ConfigError) as error:
        load_config(path)
    assert expected in error.value.detail


@pytest.mark.parametrize(
    "extra, expected",
    [
        ({"api": {"port": 70000}}, "api.port = 70000"),
        ({"camera": {"bit_depth": 9}}, "camera.simulated.bit_depth = 9"),
        ({"rig": {"light_model": "sunlight"}}, "rig.light_model = 'sunlight'"),
        ({"capture": {"setle_ms": 3}}, "capture.setle_ms: unknown key"),
        ({"leds": {"backend": "laser"}}, "leds"),
        ({"interchange": {"capture_device_id": 4096}}, "interchange.capture_device_id = 4096"),
        ({"simulator": {"ridge_period_range_mm": [True, 1.5]}}, "ridge_period_range_mm must not hold true or false"),
        ({"interchange": {"device_serial": "SN\x1d9.999:X"}}, "interchange.device_serial = 'SN\\x1d9.999:X'"),
        ({"api": {"unix_socket": ""}}, "api.unix_socket = '': Value error, must not be empty: give a path"),
        ({"leds": {"backend": "serial", "port": ""}}, "leds.serial.port = ''"),
        ({"leds": {"backend": "hid", "serial": ""}}, "leds.hid.serial = ''"),
        ({"camera": {"backend": "v4l2", "device": "", "width": 640, "height": 480}}, "camera.v4l2.device = ''"),
    ],
)
def test_wrong_value_names_key_value_and_allowed(write_config, extra, expected):
    path = write_config(extra)
    with pytest.raises(ConfigError) as error:
        load_config(path)
    assert expected in error.value.detail and "set by" not in error.value.detail  # the file's, not the environment's


def test_not_yaml_mapping(tmp_path):
    path = tmp_path / "c.yaml"
    path.write_text("- a\n- b\n")
    with pytest.raises(ConfigError, match="mapping"):
        load_config(path)


def test_aliases_that_expand_to_billions_of_values_are_refused_at_once(tmp_path):
    lines = ['a: &a ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]']
    lines += [f"{b}: &{b} [{', '.join([f'*{a}'] * 9)}]" for a, b in zip("abcdefgh", "bcdefghi")]
    path = tmp_path / "bomb.yaml"
    path.write_text("\n".join(lines) + "\napi: {port: *i}\n")  # 9**9 values
    with pytest.raises(ConfigError, match="expands to more than 100000 values"):
        load_config(path)


@pytest.mark.parametrize("text", ["1: 2\n", "true: {}\n", "~: {}\n"])
def test_a_section_name_that_is_not_text_is_named(tmp_path, text):
    path = tmp_path / "c.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError, match="section names are text"):
        load_config(path)


def test_a_huge_wrong_value_is_shown_short(write_config):
    path = write_config({"simulator": {"ridge_period_range_mm": list(range(50_000))}})
    with pytest.raises(ConfigError) as error:
        load_config(path)
    assert "simulator.ridge_period_range_mm = [0, 1, 2, 3, 4, 5, ...]" in error.value.detail
    assert len(error.value.detail) < 2000


def test_cli_reports_bad_config_without_traceback(write_config):
    path = write_config({"api": {"port": "many"}})
    done = subprocess.run(
        [sys.executable, "-m", "appliance", "--config", str(path), "serve"], capture_output=True, text=True, timeout=60, env=subprocess_env()
    )
    assert done.returncode == 2
    assert "api.port = 'many'" in done.stderr
    assert "Traceback" not in done.stderr


def test_ring_positions_are_at_configured_elevation():
    import numpy as np

    positions = np.array(AppConfig().rig.leds.positions_mm())
    elevation = np.degrees(np.arcsin(positions[:, 2] / np.linalg.norm(positions, axis=1)))
    np.testing.assert_allclose(elevation, 45.0)
    np.testing.assert_allclose(np.linalg.norm(positions, axis=1), 35.0)


def test_the_configuration_is_parsed_by_libyaml_where_pyyaml_has_it():
    # The pure-Python parser spent 0.1 s of every command's start on the packaged file.
    from appliance.config import _UniqueKeyLoader

    expected = yaml.CSafeLoader if yaml.__with_libyaml__ else yaml.SafeLoader
    assert issubclass(_UniqueKeyLoader, expected)


def test_a_merge_key_merges_and_the_mappings_own_keys_win():
    from appliance.config import _read_yaml

    text = "api: &defaults {host: 127.0.0.1, port: 9100}\ncapture_api:\n  <<: *defaults\n  port: 9200\n"
    assert _read_yaml(text, "merge.yaml")["capture_api"] == {"host": "127.0.0.1", "port": 9200}
    with pytest.raises(ConfigError, match="found the key 'port' twice"):
        _read_yaml("api: {port: 1, port: 2}\n", "twice.yaml")
