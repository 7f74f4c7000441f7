"""The wire rules of protocol v1 as a check, shared by the tests of several folders: ``validate``
one datagram against its size limit, no NUL, a JSON object, ``schema/protocol-v1.json`` and no nulls."""

from __future__ import annotations

import json
from pathlib import Path

import jsonschema

from mdcad.server import protocol as P

SCHEMA = json.loads((Path(__file__).resolve().parents[1] / "schema" / "protocol-v1.json").read_text())
VALIDATOR = jsonschema.Draft202012Validator(SCHEMA)


def nulls(value, where: str = "") -> list[str]:
    """The paths of the JSON nulls in a decoded message (a string that reads "null", such as an
    ERROR quoting a client's class, is no null)."""
    if value is None:
        return [where or "(the message)"]
    if isinstance(value, dict):
        return [p for k, v in value.items() for p in nulls(v, f"{where}.{k}" if where else str(k))]
    if isinstance(value, list):
        return [p for i, v in enumerate(value) for p in nulls(v, f"{where}[{i}]")]
    return []


def validate(data: bytes) -> dict:
    """Check one datagram against every wire rule: size, no NUL, JSON object, schema, no nulls."""
    assert len(data) <= P.MAX_DATAGRAM
    assert not data.endswith(b"\x00")
    msg = json.loads(data)
    VALIDATOR.validate(msg)
    assert not nulls(msg), f"null fields {nulls(msg)} in {data!r}"
    return msg
