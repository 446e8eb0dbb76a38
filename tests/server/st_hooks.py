"""schemathesis hooks of ``tests/server/schemathesis.toml``: the narrowing that makes its 422 exception exact.

That file lets ``positive_data_acceptance`` (ST202) see a 422 as an answer to a schema-valid
body on exactly the operations whose 422 response lists, under ``x-schema-valid-refusals``
(server.api.openapi_doc.REFUSALS), the refusals no JSON Schema can state: a whole configuration
that cannot run (``param_combination``) and a job over a budget over a sum of products
(``budget_exceeded``). The check below puts back everything else ST202 would have caught there:
a schema-valid body answered 422 for any other reason (a range, a name, a key the schema
allows) fails, and so does a 422 on an operation that declares no such refusals.
"""

from __future__ import annotations

import json
from typing import Any

import schemathesis

#: the extension naming a 422's schema-valid refusals (server.api.openapi_doc.REFUSALS; not imported:
#: the hooks are loaded by the `st` process, which need not import the server)
REFUSALS = "x-schema-valid-refusals"


def _request_shape_probe(case: Any) -> bool:
    """True for coverage cases that deliberately break the request's shape (ST202 skips them too)."""
    try:
        from schemathesis.specs.openapi.checks import is_unexpected_http_status_case
    except ImportError:  # another schemathesis: treat every positive case as a real one (stricter)
        return False
    return bool(is_unexpected_http_status_case(case))


@schemathesis.check
def schema_valid_refusal_is_documented(ctx: Any, response: Any, case: Any) -> bool | None:
    """A schema-valid body answered 422 must carry only the refusal types its operation documents."""
    meta = case.meta
    if meta is None or not meta.generation.mode.is_positive or response.status_code != 422:
        return None
    if _request_shape_probe(case):
        return None
    declared = ((case.operation.definition.raw.get("responses") or {}).get("422") or {}).get(REFUSALS) or []
    try:
        items = json.loads(response.content)["detail"]
        kinds = [item.get("type") for item in items]
    except (ValueError, KeyError, TypeError, AttributeError):
        kinds = [None]
    undocumented = [kind for kind in kinds if kind not in declared]
    if undocumented or not kinds:
        raise AssertionError(
            f"a schema-valid body was refused with 422 of type {undocumented or kinds}; "
            f"{case.operation.label} documents only {declared or 'no'} refusals of schema-valid bodies "
            f"({REFUSALS}); the schema should forbid what is refused. Body: {response.text[:500]}")
    return None
