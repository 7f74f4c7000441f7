"""The wire rules of protocol v1 as a check, shared by the tests of several folders: ``validate``
one datagram against its size limit, no NUL, a JSON object, ``schema/protocol-v1.json`` and no nulls."""

from __future__ import annotations

import json
from pathlib import Path

import jsonschema

from mdcad.server import protocol as P

SCHEMA = json.loads((Path(__file__).resolve().parents[1] / "schema" / "protocol-v1.json").read_text())
VALIDATOR = jsonschema.Draft202012Validator(SCHEMA)


def validate(data: bytes) -> dict:
    """Check one datagram against every wire rule: size, no NUL, JSON object, schema, no nulls."""
    assert len(data) <= P.MAX_DATAGRAM
    assert not data.endswith(b"\x00")
    msg = json.loads(data)
    VALIDATOR.validate(msg)
    assert "null" not in data.decode()
    return msg
