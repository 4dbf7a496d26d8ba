"""Station file loading and validation (labgyro.station._config)."""

from __future__ import annotations

import copy
import json
import os
from pathlib import Path
from typing import Any

import pydantic
import pytest
import yaml

from labgyro.core import StationConfigError
from labgyro.station import (
    HF2Config,
    StationConfig,
    TaborConfig,
    dump_station_config,
    load_station_config,
    parse_station_config,
)

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "stations" / "bench.example.yaml"

VALID: dict[str, Any] = {
    "name": "lab-b203",
    "instruments": {
        "hf2li": {
            "host": "192.168.1.20",
            "port": 8005,
            "serial": "dev1234",
            "interface": "USB",
            "options": ["PLL", "PID"],
            "hf2ta_zctrl": 0,
            "timeout_s": 10.0,
        },
        "tabor": {"gain_v_per_v": 50.0, "max_output_v": 200.0, "hf2_outputs": [0]},
    },
    "wiring": [{"device": "cantilever-1", "drive_output": 0, "sense_input": 0}],
    "limits": {"die_voltage_margin": 0.8, "max_die_voltage_v": None},
}


def valid() -> dict[str, Any]:
    return copy.deepcopy(VALID)


def write(tmp_path: Path, text: str, name: str = "bench.yaml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def load_error(tmp_path: Path, data: object) -> StationConfigError:
    """Write ``data`` as YAML, load it, return the StationConfigError raised."""
    path = write(tmp_path, yaml.safe_dump(data, sort_keys=False))
    with pytest.raises(StationConfigError) as info:
        load_station_config(path)
    return info.value


def load_text_error(tmp_path: Path, text: str) -> StationConfigError:
    path = write(tmp_path, text)
    with pytest.raises(StationConfigError) as info:
        load_station_config(path)
    return info.value


def assert_names(
    exc: StationConfigError, file: str | os.PathLike[str], key: str, *words: str
) -> None:
    """The message names the file, the key and a reason containing ``words``."""
    message = str(exc)
    assert os.fspath(file) in message
    assert f": {key}: " in message, message
    for word in words:
        assert word in message, f"{word!r} not in {message!r}"


# --------------------------------------------------------------------------------------
# Valid files
# --------------------------------------------------------------------------------------


def test_example_file_loads() -> None:
    cfg = load_station_config(EXAMPLE)
    assert isinstance(cfg, StationConfig)
    assert cfg.name == "lab-b203"
    hf2 = cfg.instruments.hf2li
    assert hf2.port == 8005
    assert hf2.serial == "dev1234"
    assert hf2.interface == "USB"
    assert hf2.options == ("PLL", "PID")
    assert hf2.hf2ta_zctrl == 0
    tabor = cfg.instruments.tabor
    assert tabor is not None
    assert tabor.gain_v_per_v == 50.0
    assert tabor.max_output_v == 200.0
    assert tabor.hf2_outputs == (1,)
    (entry,) = cfg.wiring
    assert entry.device == "cantilever-1"
    assert entry.drive_output in tabor.hf2_outputs
    assert cfg.drive_gain_v_per_v(entry.drive_output) == 50.0
    assert cfg.drive_gain_v_per_v(0) == 1.0
    assert cfg.limits.die_voltage_margin == 0.8
    assert cfg.limits.max_die_voltage_v is None


def test_example_file_documents_every_key() -> None:
    text = EXAMPLE.read_text(encoding="utf-8")
    keys = set(StationConfig.model_fields)
    for model in (HF2Config, TaborConfig):
        keys |= set(model.model_fields)
    keys |= {"hf2li", "tabor", "device", "drive_output", "sense_input"}
    keys |= {"die_voltage_margin", "max_die_voltage_v"}
    for key in keys:
        assert f"{key}:" in text, key


def test_defaults_and_normalisation() -> None:
    data = {
        "name": "bench",
        "instruments": {"hf2li": {"host": "lab-pc.local", "serial": "DEV42"}},
        "wiring": [{"device": "ring-2", "drive_output": 1, "sense_input": 1}],
    }
    cfg = parse_station_config(data)
    hf2 = cfg.instruments.hf2li
    assert hf2.serial == "dev42"
    assert hf2.port == 8005
    assert hf2.interface == "USB"
    assert hf2.options == ("PLL", "PID")
    assert hf2.hf2ta_zctrl == 0
    assert hf2.timeout_s > 0
    assert cfg.instruments.tabor is None
    assert cfg.limits.die_voltage_margin == 0.8
    assert cfg.limits.max_die_voltage_v is None
    assert cfg.drive_gain_v_per_v(1) == 1.0


@pytest.mark.parametrize("host", ["192.168.1.20", "localhost", "lab-pc.example.org", "::1"])
def test_accepted_hosts(host: str) -> None:
    data = valid()
    data["instruments"]["hf2li"]["host"] = host
    assert parse_station_config(data).instruments.hf2li.host == host


def test_optional_values_accept_null() -> None:
    data = valid()
    data["instruments"]["hf2li"]["hf2ta_zctrl"] = None
    data["limits"]["max_die_voltage_v"] = 120.0
    cfg = parse_station_config(data)
    assert cfg.instruments.hf2li.hf2ta_zctrl is None
    assert cfg.limits.max_die_voltage_v == 120.0


def test_models_are_frozen() -> None:
    cfg = parse_station_config(valid())
    with pytest.raises(pydantic.ValidationError):
        cfg.instruments.hf2li.port = 1  # type: ignore[misc, unused-ignore]


def test_dump_is_json_able_and_round_trips() -> None:
    cfg = load_station_config(EXAMPLE)
    dumped = dump_station_config(cfg)
    assert json.loads(json.dumps(dumped)) == dumped
    assert dumped["wiring"] == [
        {"device": "cantilever-1", "drive_output": 1, "sense_input": 0, "sense_output": None}
    ]
    assert dumped["instruments"]["hf2li"]["options"] == ["PLL", "PID"]
    assert parse_station_config(dumped) == cfg


def test_direct_construction_runs_cross_checks() -> None:
    data = valid()
    data["wiring"].append({"device": "cantilever-2", "drive_output": 0, "sense_input": 1})
    with pytest.raises(pydantic.ValidationError, match="already drives an electrode"):
        StationConfig.model_validate(data)


# --------------------------------------------------------------------------------------
# Invalid content: each names file, dotted key and reason
# --------------------------------------------------------------------------------------


def test_missing_required_key(tmp_path: Path) -> None:
    data = valid()
    del data["instruments"]["hf2li"]["serial"]
    exc = load_error(tmp_path, data)
    assert_names(exc, tmp_path / "bench.yaml", "instruments.hf2li.serial", "required")
    assert exc.key == "instruments.hf2li.serial"
    assert exc.file == os.fspath(tmp_path / "bench.yaml")


def test_missing_section(tmp_path: Path) -> None:
    data = valid()
    del data["wiring"]
    exc = load_error(tmp_path, data)
    assert_names(exc, tmp_path / "bench.yaml", "wiring", "required")


def test_misspelt_key(tmp_path: Path) -> None:
    data = valid()
    data["instruments"]["hf2li"]["prot"] = data["instruments"]["hf2li"].pop("port")
    exc = load_error(tmp_path, data)
    assert_names(exc, tmp_path / "bench.yaml", "instruments.hf2li.prot", "unknown key", "'port'")


def test_misspelt_key_in_wiring(tmp_path: Path) -> None:
    data = valid()
    data["wiring"][0]["drive"] = 1
    exc = load_error(tmp_path, data)
    assert_names(exc, tmp_path / "bench.yaml", "wiring[0].drive", "unknown key")


def test_wrong_type(tmp_path: Path) -> None:
    data = valid()
    data["instruments"]["tabor"]["gain_v_per_v"] = "fifty"
    exc = load_error(tmp_path, data)
    assert_names(
        exc, tmp_path / "bench.yaml", "instruments.tabor.gain_v_per_v", "expected a number"
    )


def test_bool_is_not_a_channel(tmp_path: Path) -> None:
    data = valid()
    data["wiring"][0]["sense_input"] = True
    exc = load_error(tmp_path, data)
    assert_names(exc, tmp_path / "bench.yaml", "wiring[0].sense_input", "expected an integer")


@pytest.mark.parametrize("port", [0, 65536, 70000, -1])
def test_port_out_of_range(tmp_path: Path, port: int) -> None:
    data = valid()
    data["instruments"]["hf2li"]["port"] = port
    exc = load_error(tmp_path, data)
    assert_names(exc, tmp_path / "bench.yaml", "instruments.hf2li.port", "must be", str(port))


@pytest.mark.parametrize("serial", ["1234", "dev", "dev12x", "device1234", "dev 1234"])
def test_bad_serial(tmp_path: Path, serial: str) -> None:
    data = valid()
    data["instruments"]["hf2li"]["serial"] = serial
    exc = load_error(tmp_path, data)
    assert_names(exc, tmp_path / "bench.yaml", "instruments.hf2li.serial", "'dev'", serial)


@pytest.mark.parametrize(
    ("host", "word"),
    [
        ("http://x", "not a URL"),
        ("https://192.168.1.20", "not a URL"),
        ("lab pc", "spaces"),
        ("192.168.1.20:8005", "port"),
        ("host/path", "not a URL"),
        ("", "empty"),
        ("999.1.1.1", "IPv4"),
        ("bad_host!", "hostname"),
    ],
)
def test_bad_host(tmp_path: Path, host: str, word: str) -> None:
    data = valid()
    data["instruments"]["hf2li"]["host"] = host
    exc = load_error(tmp_path, data)
    assert_names(exc, tmp_path / "bench.yaml", "instruments.hf2li.host", word)


@pytest.mark.parametrize(
    ("section", "key", "value", "word"),
    [
        (("instruments", "hf2li"), "interface", "usb", "'USB' or '1GbE'"),
        (("instruments", "hf2li"), "hf2ta_zctrl", 2, "0 or 1"),
        (("instruments", "hf2li"), "timeout_s", 0, "greater than 0"),
        (("instruments", "hf2li"), "options", ["PLL", "pll"], "twice"),
        (("instruments", "tabor"), "max_output_v", -200.0, "greater than 0"),
        (("instruments", "tabor"), "hf2_outputs", [0, 0], "listed twice"),
        (("instruments", "tabor"), "hf2_outputs", [], "at least 1"),
        (("limits",), "die_voltage_margin", 1.5, "at most 1"),
        (("limits",), "die_voltage_margin", 0.0, "greater than 0"),
        (("limits",), "max_die_voltage_v", float("inf"), "finite"),
    ],
)
def test_out_of_range_values(
    tmp_path: Path, section: tuple[str, ...], key: str, value: object, word: str
) -> None:
    data = valid()
    target = data
    for part in section:
        target = target[part]
    target[key] = value
    exc = load_error(tmp_path, data)
    assert_names(exc, tmp_path / "bench.yaml", ".".join((*section, key)), word)


def test_tabor_output_index_out_of_range(tmp_path: Path) -> None:
    data = valid()
    data["instruments"]["tabor"]["hf2_outputs"] = [0, 2]
    exc = load_error(tmp_path, data)
    assert_names(exc, tmp_path / "bench.yaml", "instruments.tabor.hf2_outputs[1]", "0 or 1")


@pytest.mark.parametrize("device", ["Cantilever-1", "cantilever_1", ""])
def test_bad_device_id(tmp_path: Path, device: str) -> None:
    data = valid()
    data["wiring"][0]["device"] = device
    exc = load_error(tmp_path, data)
    assert_names(exc, tmp_path / "bench.yaml", "wiring[0].device", "catalog device id")


def test_empty_name_and_empty_wiring(tmp_path: Path) -> None:
    data = valid()
    data["name"] = "  "
    data["wiring"] = []
    exc = load_error(tmp_path, data)
    assert_names(exc, tmp_path / "bench.yaml", "name", "must not be empty")
    assert "wiring: must have at least 1 entry" in str(exc)


def test_wiring_on_tabor_output_without_valid_tabor_section(tmp_path: Path) -> None:
    # The wiring drives output 0, listed in tabor.hf2_outputs, but the tabor section is
    # incomplete (no gain, no output limit): the die voltage cannot be known.
    data = valid()
    data["instruments"]["tabor"] = {"hf2_outputs": [0]}
    exc = load_error(tmp_path, data)
    assert_names(exc, tmp_path / "bench.yaml", "instruments.tabor.gain_v_per_v", "required")
    message = str(exc)
    assert f"{tmp_path / 'bench.yaml'}: instruments.tabor.max_output_v: required" in message
    assert f"{tmp_path / 'bench.yaml'}: wiring[0].drive_output: HF2 output 0 feeds the Tabor" in (
        message
    )


def test_wiring_off_tabor_output_without_tabor_section_is_fine() -> None:
    data = valid()
    del data["instruments"]["tabor"]
    cfg = parse_station_config(data)
    assert cfg.instruments.tabor is None
    assert cfg.drive_gain_v_per_v(cfg.wiring[0].drive_output) == 1.0


def test_shared_drive_output(tmp_path: Path) -> None:
    data = valid()
    data["wiring"].append({"device": "cantilever-2", "drive_output": 0, "sense_input": 1})
    exc = load_error(tmp_path, data)
    assert_names(exc, tmp_path / "bench.yaml", "wiring[1].drive_output", "wiring[0]", "share")
    assert exc.key == "wiring[1].drive_output"


def test_shared_sense_input(tmp_path: Path) -> None:
    data = valid()
    data["wiring"].append({"device": "cantilever-2", "drive_output": 1, "sense_input": 0})
    exc = load_error(tmp_path, data)
    assert_names(exc, tmp_path / "bench.yaml", "wiring[1].sense_input", "wiring[0]", "share")


def test_several_errors_reported_together(tmp_path: Path) -> None:
    data = valid()
    data["instruments"]["hf2li"]["port"] = 0
    data["instruments"]["hf2li"]["serial"] = "abc"
    data["limits"]["margin"] = 0.5
    data["wiring"].append({"device": "cantilever-2", "drive_output": 0, "sense_input": 1})
    exc = load_error(tmp_path, data)
    file = os.fspath(tmp_path / "bench.yaml")
    lines = str(exc).splitlines()
    assert len(lines) == 4, lines
    assert lines[0].startswith(f"{file}: instruments.hf2li.port: ")
    assert exc.key == "instruments.hf2li.port"
    expected = [
        "instruments.hf2li.port",
        "instruments.hf2li.serial",
        "limits.margin",
        "wiring[1].drive_output",
    ]
    for line, key in zip(lines, expected, strict=True):
        assert line.startswith(f"{file}: {key}: "), line


def test_errors_carry_yaml_line_numbers(tmp_path: Path) -> None:
    text = EXAMPLE.read_text(encoding="utf-8").replace("port: 8005", "port: 99999")
    line = next(i for i, row in enumerate(text.splitlines(), 1) if "port: 99999" in row)
    exc = load_text_error(tmp_path, text)
    assert_names(exc, tmp_path / "bench.yaml", "instruments.hf2li.port", f"(line {line})")


def test_non_string_key(tmp_path: Path) -> None:
    text = EXAMPLE.read_text(encoding="utf-8").replace("limits:\n", "limits:\n  yes: 1\n")
    exc = load_text_error(tmp_path, text)
    assert_names(exc, tmp_path / "bench.yaml", "limits", "keys must be strings", "True")


def test_parse_names_the_source() -> None:
    data = valid()
    data["instruments"]["hf2li"]["port"] = "8005x"
    with pytest.raises(StationConfigError) as info:
        parse_station_config(data, source="snapshot.json")
    assert_names(info.value, "snapshot.json", "instruments.hf2li.port", "expected an integer")
    with pytest.raises(StationConfigError, match=r"^<station>: "):
        parse_station_config([], source="<station>")


# --------------------------------------------------------------------------------------
# YAML level and file level
# --------------------------------------------------------------------------------------


def test_duplicate_yaml_key(tmp_path: Path) -> None:
    text = EXAMPLE.read_text(encoding="utf-8").replace(
        "    port: 8005\n", "    port: 8005\n    port: 8006\n"
    )
    rows = text.splitlines()
    first = next(i for i, row in enumerate(rows, 1) if row == "    port: 8005")
    exc = load_text_error(tmp_path, text)
    assert_names(
        exc,
        tmp_path / "bench.yaml",
        "instruments.hf2li.port",
        "duplicate key 'port'",
        f"line {first + 1}",
        f"first defined at line {first}",
    )


def test_duplicate_top_level_key(tmp_path: Path) -> None:
    exc = load_text_error(tmp_path, "name: a\nname: b\n")
    assert_names(exc, tmp_path / "bench.yaml", "name", "duplicate key 'name'", "line 2")


def test_yaml_syntax_error(tmp_path: Path) -> None:
    exc = load_text_error(tmp_path, "name: lab\ninstruments:\n  hf2li: [1, 2\nwiring: []\n")
    message = str(exc)
    assert message.startswith(f"{tmp_path / 'bench.yaml'}: line ")
    assert exc.key.startswith("line ")
    assert "invalid YAML" in message


def test_yaml_syntax_error_bad_indent(tmp_path: Path) -> None:
    exc = load_text_error(tmp_path, "name: lab\n  wiring: 1\n")
    assert_names(exc, tmp_path / "bench.yaml", "line 2, column 9", "invalid YAML")


def test_python_tags_are_never_executed(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    marker = tmp_path / "pwned"
    calls: list[object] = []

    def fake_system(*args: object) -> int:
        calls.append(args)
        return 0

    monkeypatch.setattr(os, "system", fake_system)
    text = EXAMPLE.read_text(encoding="utf-8").replace(
        "name: lab-b203", f"name: !!python/object/apply:os.system ['touch {marker}']"
    )
    exc = load_text_error(tmp_path, text)
    assert_names(exc, tmp_path / "bench.yaml", "name", "python/object/apply:os.system")
    assert "not allowed" in str(exc)
    assert calls == []
    assert not marker.exists()


@pytest.mark.parametrize(
    "text",
    [
        "name: !!python/name:os.system\n",
        "name: !custom 1\n",
        "a: !!python/object/new:subprocess.Popen [['true']]\n",
    ],
)
def test_other_tags_rejected(tmp_path: Path, text: str) -> None:
    exc = load_text_error(tmp_path, text)
    assert "not allowed" in str(exc)
    assert os.fspath(tmp_path / "bench.yaml") in str(exc)


def test_anchors_and_merge_keys_work(tmp_path: Path) -> None:
    text = (
        "name: lab\n"
        "instruments:\n"
        "  hf2li: {host: localhost, serial: dev1}\n"
        "base: &base {device: die-1, drive_output: 0, sense_input: 0}\n"
    )
    exc = load_text_error(tmp_path, text + "wiring:\n  - <<: *base\n")
    # the anchor is fine; the unknown 'base' key is not
    assert_names(exc, tmp_path / "bench.yaml", "base", "unknown key")
    path = write(
        tmp_path,
        "name: lab\n"
        "instruments:\n"
        "  hf2li: {host: localhost, serial: dev1}\n"
        "wiring:\n"
        "  - &first {device: die-1, drive_output: 0, sense_input: 0}\n"
        "  - <<: *first\n"
        "    device: die-2\n"
        "    drive_output: 1\n"
        "    sense_input: 1\n",
        name="merge.yaml",
    )
    cfg = load_station_config(path)
    assert [w.device for w in cfg.wiring] == ["die-1", "die-2"]


def test_missing_file(tmp_path: Path) -> None:
    path = tmp_path / "nope.yaml"
    with pytest.raises(StationConfigError) as info:
        load_station_config(path)
    assert_names(info.value, path, "<file>", "no such file")


def test_directory(tmp_path: Path) -> None:
    with pytest.raises(StationConfigError) as info:
        load_station_config(tmp_path)
    assert_names(info.value, tmp_path, "<file>", "directory")


@pytest.mark.parametrize("text", ["", "   \n\n", "# only a comment\n", "---\n"])
def test_empty_file(tmp_path: Path, text: str) -> None:
    exc = load_text_error(tmp_path, text)
    assert_names(exc, tmp_path / "bench.yaml", "<file>", "empty")


def test_explicit_null_document(tmp_path: Path) -> None:
    exc = load_text_error(tmp_path, "null\n")
    assert_names(exc, tmp_path / "bench.yaml", "<root>", "top level must be a mapping", "null")


@pytest.mark.parametrize(
    ("text", "word"), [("- a\n- b\n", "list"), ("just text\n", "string"), ("42\n", "integer")]
)
def test_top_level_not_a_mapping(tmp_path: Path, text: str, word: str) -> None:
    exc = load_text_error(tmp_path, text)
    assert_names(exc, tmp_path / "bench.yaml", "<root>", "top level must be a mapping", word)


def test_not_utf8(tmp_path: Path) -> None:
    path = tmp_path / "bench.yaml"
    path.write_bytes(b"name: \xff\xfe lab\n")
    with pytest.raises(StationConfigError) as info:
        load_station_config(path)
    assert_names(info.value, path, "<file>", "UTF-8")


def test_accepts_str_path() -> None:
    assert load_station_config(str(EXAMPLE)).name == "lab-b203"


def test_sidewall_electrode_output_must_not_collide(tmp_path: Path) -> None:
    path = tmp_path / "side.yaml"
    path.write_text(
        "name: b\n"
        "instruments:\n  hf2li: {host: lab-pc, serial: dev1234}\n"
        "wiring:\n"
        "  - {device: cantilever-1, drive_output: 0, sense_output: 0, sense_input: 0}\n"
    )
    with pytest.raises(StationConfigError) as err:
        load_station_config(path)
    msg = str(err.value)
    assert "side.yaml" in msg and "wiring[0].sense_output" in msg
    assert "already drives an electrode" in msg
    ok = tmp_path / "ok.yaml"
    ok.write_text(
        "name: b\n"
        "instruments:\n  hf2li: {host: lab-pc, serial: dev1234}\n"
        "wiring:\n"
        "  - {device: cantilever-1, drive_output: 0, sense_output: 1, sense_input: 0}\n"
    )
    assert load_station_config(ok).wiring[0].sense_output == 1
