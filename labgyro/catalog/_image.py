"""The catalog's JSON image: ``devices.yaml`` as the safe YAML loader reads it, kept beside it.

Reading ``devices.yaml`` costs ~5-9 ms of CPU per process even with libyaml's parser (PyYAML
builds a node per value, then constructs it in Python); a process that runs one short
simulated run pays it inside the run. ``devices.json`` holds the same data, parsed by
:func:`parse_catalog_yaml` and written by :func:`write_catalog_image`, with the SHA-256 of
the YAML text it was made from: :func:`catalog_data` uses the image only while that digest is
the YAML's (~0.3 ms), and parses the YAML otherwise (an edited catalog whose image was not
made again is read correctly, only slower; ``tests/labgyro/test_catalog.py`` fails until the
image is made again: ``python -c "from labgyro.catalog import write_catalog_image;
write_catalog_image()"``). JSON is data only; the YAML is read with a safe loader only.
"""

from __future__ import annotations

import hashlib
import json
from importlib import resources
from pathlib import Path
from typing import Any

import yaml

__all__ = [
    "IMAGE_FORMAT",
    "catalog_data",
    "catalog_image",
    "parse_catalog_yaml",
    "safe_loader",
    "source_digest",
    "write_catalog_image",
]

#: Version of the image's own layout (``format``, ``source_sha256``, ``catalog``).
IMAGE_FORMAT = 1
SOURCE_NAME = "devices.yaml"
IMAGE_NAME = "devices.json"


def safe_loader() -> type[yaml.SafeLoader] | type[Any]:
    """The safe YAML loader: libyaml's ``CSafeLoader`` when PyYAML has it, else the
    pure-Python ``SafeLoader`` (the same documents, ~10x slower)."""
    return getattr(yaml, "CSafeLoader", yaml.SafeLoader)


def parse_catalog_yaml(text: str) -> Any:
    """The catalog document ``text`` as the safe loader constructs it."""
    return yaml.load(text, Loader=safe_loader())


def source_digest(text: str) -> str:
    """SHA-256 (hex) of the catalog's YAML text, UTF-8."""
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def catalog_image(text: str) -> dict[str, Any]:
    """The JSON image of the catalog YAML ``text``: ``{"format", "source_sha256",
    "catalog"}``.

    Raises
    ------
    ValueError
        The parsed catalog does not survive a JSON round trip unchanged (a non-string key,
        a date, a NaN ...): no image can stand for it.
    """
    data = parse_catalog_yaml(text)
    if json.loads(json.dumps(data)) != data:
        raise ValueError("the catalog does not survive a JSON round trip: no image made")
    return {"format": IMAGE_FORMAT, "source_sha256": source_digest(text), "catalog": data}


def catalog_data(text: str, image_text: str | None) -> Any:
    """The catalog document of the YAML ``text``: the image's (``image_text``, the JSON of
    :func:`catalog_image`) when it was made from this very text, else ``text`` parsed."""
    if image_text is not None:
        try:
            image = json.loads(image_text)
        except ValueError:
            image = None
        if (
            isinstance(image, dict)
            and image.get("format") == IMAGE_FORMAT
            and image.get("source_sha256") == source_digest(text)
            and "catalog" in image
        ):
            return image["catalog"]
    return parse_catalog_yaml(text)


def write_catalog_image(directory: str | Path | None = None) -> Path:
    """Write ``devices.json`` for the ``devices.yaml`` of ``directory`` (default: this
    package's own directory, in a source checkout); its path."""
    where = Path(directory) if directory is not None else Path(str(resources.files(__package__)))
    text = (where / SOURCE_NAME).read_text("utf-8")
    out = where / IMAGE_NAME
    out.write_text(
        json.dumps(catalog_image(text), indent=1, ensure_ascii=False) + "\n", encoding="utf-8"
    )
    return out
