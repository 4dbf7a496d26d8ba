"""The device catalog carries the thesis values with their sources and the chosen corrections."""

from __future__ import annotations

from pathlib import Path

import pytest

from labgyro.catalog import CatalogError, device, device_ids, load_catalog


def test_foundation_devices_present_with_thesis_values() -> None:
    assert {"cantilever-1", "crab-leg-2"} <= set(device_ids())
    c1 = device("cantilever-1")
    assert c1.thesis_device == 1
    assert c1.mode("drive").f0_hz == 40189.0
    # thesis-notes: 40.198 kHz (text) is the consistent sense mode, not 41.191 kHz
    assert c1.mode("sense").f0_hz == 40198.0
    assert c1.parasitic_capacitance_f == pytest.approx(3.5e-12)
    assert c1.pull_in_v == 45.0
    assert c1.mode("drive").q_initial == 1850.0
    assert c1.mode("drive").q_aged == 14.7
    c2 = device("crab-leg-2")
    assert c2.mode("drive").f0_hz == 17283.0
    assert c2.mode("sense").f0_hz == 17271.0
    assert c2.parasitic_capacitance_f == pytest.approx(5.6e-12)
    assert c2.pull_in_v == 15.0


def test_every_value_names_its_source() -> None:
    for spec in load_catalog().values():
        assert spec.sources["pull_in_v"]
        assert spec.sources["parasitic_capacitance_f"]
        for key in spec.geometry:
            assert spec.sources[f"geometry.{key}"], (spec.id, key)
        for m in spec.modes.values():
            assert m.sources["f0_hz"] and m.sources["q_initial"]


def test_derived_electrostatics() -> None:
    c1 = device("cantilever-1")
    assert c1.electrode_area_m2 == pytest.approx(218e-6 * 194e-6)
    # parallel plate: eps0 A / g with a 2 um gap
    assert c1.static_capacitance_f == pytest.approx(8.8541878128e-12 * 218e-6 * 194e-6 / 2e-6)


def test_unknown_device_names_the_known_ones() -> None:
    with pytest.raises(CatalogError, match="cantilever-1"):
        device("cantilever-99")
    with pytest.raises(CatalogError, match="no mode"):
        device("cantilever-1").mode("tilt")


# --------------------------------------------------------------------------- the JSON image


def _catalog_texts() -> tuple[str, str]:
    from importlib import resources

    files = resources.files("labgyro.catalog")
    return files.joinpath("devices.yaml").read_text("utf-8"), files.joinpath(
        "devices.json"
    ).read_text("utf-8")


def test_the_json_image_is_the_yaml_as_the_safe_loader_reads_it() -> None:
    """The packaged image was made from today's devices.yaml (its digest), holds the very
    document both safe loaders construct from it, and is what load_catalog reads."""
    import json

    import yaml

    from labgyro.catalog._image import catalog_data, catalog_image, source_digest

    text, image_text = _catalog_texts()
    image = json.loads(image_text)
    assert image["source_sha256"] == source_digest(text), (
        "devices.yaml changed: make the image again (labgyro.catalog.write_catalog_image())"
    )
    assert image == catalog_image(text)
    by_c = yaml.load(text, Loader=yaml.CSafeLoader)
    by_py = yaml.load(text, Loader=yaml.SafeLoader)
    assert image["catalog"] == by_c == by_py
    assert catalog_data(text, image_text) == by_py


def test_a_stale_or_broken_image_is_not_used(monkeypatch: pytest.MonkeyPatch) -> None:
    """An image made from another text, of another format, or not JSON: the YAML is parsed
    (through the safe loader) instead, whatever the image says."""
    import json

    from labgyro.catalog import _image

    text, image_text = _catalog_texts()
    parsed: list[str] = []

    def parse(t: str) -> dict[str, bool]:
        parsed.append(t)
        return {"parsed": True}

    monkeypatch.setattr(_image, "parse_catalog_yaml", parse)
    edited = text + "\n# an edit\n"
    assert _image.catalog_data(edited, image_text) == {"parsed": True}
    other_format = json.dumps({**json.loads(image_text), "format": 99})
    assert _image.catalog_data(text, other_format) == {"parsed": True}
    assert _image.catalog_data(text, "{not json") == {"parsed": True}
    assert _image.catalog_data(text, None) == {"parsed": True}
    assert parsed == [edited, text, text, text]
    assert _image.catalog_data(text, image_text) != {"parsed": True}  # the image itself


def test_the_catalog_yaml_is_read_with_a_safe_loader_only(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """libyaml's CSafeLoader when PyYAML has it, SafeLoader otherwise; either refuses a
    Python object tag, and the pure-Python fallback gives the same catalog."""
    import yaml

    from labgyro.catalog import _catalog, _image

    assert _image.safe_loader() is getattr(yaml, "CSafeLoader", yaml.SafeLoader)
    with pytest.raises(yaml.constructor.ConstructorError):
        _image.parse_catalog_yaml("x: !!python/object/apply:os.system ['true']\n")
    expected = _catalog.load_catalog()
    monkeypatch.delattr(yaml, "CSafeLoader", raising=False)
    assert _image.safe_loader() is yaml.SafeLoader
    without_image = lambda text, image: _image.catalog_data(text, None)  # noqa: E731
    monkeypatch.setattr(_catalog, "catalog_data", without_image)
    _catalog.load_catalog.cache_clear()
    try:
        assert _catalog.load_catalog() == expected  # parsed by SafeLoader, no image
    finally:
        _catalog.load_catalog.cache_clear()


def test_write_catalog_image_makes_the_packaged_file(tmp_path: Path) -> None:
    from labgyro.catalog import write_catalog_image

    text, image_text = _catalog_texts()
    (tmp_path / "devices.yaml").write_text(text, encoding="utf-8")
    out = write_catalog_image(tmp_path)
    assert out == tmp_path / "devices.json"
    assert out.read_text("utf-8") == image_text  # the committed image, byte for byte
