"""The operator token: who may change the lab's state.

With a token configured (``FLEXARM_OPERATOR_TOKEN``; required off loopback) every
state-changing request needs ``Authorization: Bearer <token>``; reading stays open.
Without one (loopback only) everything stays open, as on a single-user bench.
Tokens are compared in constant time and never logged or echoed.
"""

from __future__ import annotations

import hmac
from typing import Annotated

from fastapi import Depends, HTTPException, Request
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from pydantic import SecretStr

_bearer = HTTPBearer(auto_error=False, description="the operator token (FLEXARM_OPERATOR_TOKEN)")


class TokenChecker:
    """``checker(candidate) -> bool``: does ``candidate`` equal the operator token (constant time).

    It holds the token so that callers (the API, the dashboard) only ever get a yes or no.
    """

    def __init__(self, token: SecretStr) -> None:
        self._token = token.get_secret_value().encode()

    def __call__(self, candidate: str) -> bool:
        # bytes, not str: compare_digest refuses non-ASCII str, and a client may send anything
        return hmac.compare_digest(candidate.encode("utf-8", "surrogateescape"), self._token)

    def __repr__(self) -> str:
        return "TokenChecker(<hidden>)"


def checker_of(request: Request) -> TokenChecker | None:
    checker: TokenChecker | None = request.app.state.check_token
    return checker


async def require_operator(
    request: Request,
    credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)],
) -> None:
    """FastAPI dependency: 401 unless no token is configured or the bearer token matches.

    ``async`` though it never awaits: FastAPI runs a plain function in its thread pool, and the
    e-stop route must not wait for a thread."""
    checker = checker_of(request)
    if checker is None:
        return
    if credentials is None:
        raise HTTPException(401, "this request changes the lab's state: send the operator token as "
                                 "'Authorization: Bearer <token>'", headers={"WWW-Authenticate": "Bearer"})
    if not checker(credentials.credentials):
        raise HTTPException(401, "the operator token is wrong", headers={"WWW-Authenticate": "Bearer"})


#: ``dependencies=[OPERATOR]`` on a route or router that changes state.
OPERATOR = Depends(require_operator)
