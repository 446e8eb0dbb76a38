"""The JSON schema of a nested parameter object, generated from :data:`flexarm_core.PARAM_SPECS`.

The same definitions validate the values (``ParamSpec.parse``, the Lab), so the schema a
client reads and the check a request meets cannot drift apart: every group and key, its
type, minimum and maximum, the unit in the description, and no other keys. The schema is
for reading; validation stays in ``flexarm_core`` (one validation, errors naming the range).
"""

from __future__ import annotations

from typing import Any

from flexarm_core import PARAM_SPECS
from flexarm_core.config.params import ParamSpec

#: where the schemas are kept in the OpenAPI document (``components.schemas``)
PARAMS_SCHEMA = "Params"


def spec_schema(spec: ParamSpec) -> dict[str, Any]:
    """One key's schema: ``{"type": "number", "minimum", "maximum", "description"}`` and the like."""
    unit = f" [{spec.unit}]" if spec.unit else ""
    description = f"{spec.doc}{unit}; allowed {spec.describe_range()}"
    schema: dict[str, Any]
    if spec.kind == "bool":
        schema = {"type": "boolean"}
    elif spec.kind == "choice":
        schema = {"type": "string", "enum": list(spec.choices)}
    else:
        schema = {"type": "integer" if spec.kind == "int" else "number", "minimum": spec.low, "maximum": spec.high}
    if spec.optional:  # "none" turns the feature off
        schema = {"anyOf": [schema, {"type": "null"}]}
    return {**schema, "description": description}


def params_schema() -> dict[str, Any]:
    """The nested object ``{"group": {"key": value}}`` of every parameter; every key optional
    (a PATCH or an override names only what it changes), none other allowed."""
    groups: dict[str, dict[str, Any]] = {}
    for key, spec in PARAM_SPECS.items():
        group, name = key.split(".", 1)
        groups.setdefault(group, {})[name] = spec_schema(spec)
    return {
        "type": "object",
        "title": PARAMS_SCHEMA,
        "description": "parameters by group, keys as the CLI's --set (GET /api/params/specs has the same "
                       "ranges); a value outside its range is a 422 naming the key and the range",
        "additionalProperties": False,
        "properties": {group: {"type": "object", "additionalProperties": False, "properties": props}
                       for group, props in groups.items()},
    }


#: what a request model's ``params`` field (or the PATCH body) shows in the schema
PARAMS_REF: dict[str, Any] = {"$ref": f"#/components/schemas/{PARAMS_SCHEMA}"}
