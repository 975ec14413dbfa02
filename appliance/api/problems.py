"""RFC 9457 problem details for every error the API returns."""

from __future__ import annotations

import asyncio
import logging
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, Response
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.types import Receive, Scope, Send

from appliance.api.routes import allowed_methods
from appliance.errors import ApplianceError, PayloadTooLarge
from appliance.validation import error_location

log = logging.getLogger(__name__)

PROBLEM_MEDIA_TYPE = "application/problem+json"
# Control characters (a decoded %0a in a path among them) as escapes, in a log line.
_CONTROL_ESCAPES = {code: f"\\x{code:02x}" for code in [*range(0x20), 0x7F]}


def loggable(text: str) -> str:
    """``text`` with control characters escaped: a client's path cannot start a forged log
    line (``/v1/captures/%0a2026-12-24 ... INFO forged``) or write terminal escapes."""
    return text.translate(_CONTROL_ESCAPES)
# What FastAPI's 400 says of a body its JSON parser gave up on.
FASTAPI_UNPARSABLE_BODY = "There was an error parsing the body"
# A 422 lists this many of a body's errors and counts the rest.
MAX_LISTED_ERRORS = 20
PROBLEM_BASE = "https://fingerprint-appliance.invalid/problems/"
# Problem types of the errors Starlette and FastAPI raise themselves.
HTTP_PROBLEM_TYPES = {400: "bad_request", 404: "not_found", 405: "method_not_allowed",
                      PayloadTooLarge.status: PayloadTooLarge.problem_type}


def problem(
    status: int, problem_type: str, title: str, detail: str, *, headers: dict[str, str] | None = None, **extra: Any
) -> JSONResponse:
    body = {"type": PROBLEM_BASE + problem_type, "title": title, "status": status, "detail": detail, **extra}
    return JSONResponse(body, status_code=status, media_type=PROBLEM_MEDIA_TYPE, headers=headers)


def problem_of(exc: ApplianceError) -> JSONResponse:
    """The problem response for an appliance error, with its own status, type and title."""
    headers = {"WWW-Authenticate": 'APIKey header="X-API-Key"'} if exc.status == 401 else {}
    if "retry_after_s" in exc.extra:
        headers["Retry-After"] = str(exc.extra["retry_after_s"])
    named = {"field": exc.extra["field"]} if "field" in exc.extra else {}  # the input at fault, e.g. "finger"
    return problem(exc.status, exc.problem_type, exc.title, exc.detail, headers=headers, **named)


# A refused request's body is read and dropped up to this much, for at most this long.
DRAIN_MAX_BYTES = 4 * 1024 * 1024
DRAIN_MAX_SECONDS = 2.0


async def refuse(exc: ApplianceError, scope: Scope, receive: Receive, send: Send, *,
                 answer: Response | None = None) -> None:
    """Answers a request refused before its body was read: ``exc`` as problem+json, or
    ``answer`` (a WS-BD result, say) when given.

    A small body on its way is read and dropped first: a server that closes its socket with
    unread bytes in it makes the kernel reset the connection, and the client then loses the
    answer it was already sent. A body over ``DRAIN_MAX_BYTES``, or one still coming after
    ``DRAIN_MAX_SECONDS``, is not waited for: the connection closes after the answer rather
    than take in 60 MB from a client without a key only to discard them.
    """
    response = answer if answer is not None else problem_of(exc)
    if not await _body_drained(scope, receive):
        response.headers["Connection"] = "close"
    await response(scope, receive, send)


async def _body_drained(scope: Scope, receive: Receive) -> bool:
    """Whether the request's body was read to its end (or the client left) within the bounds."""
    headers = dict(scope["headers"])
    length = headers.get(b"content-length", b"0")
    if b"transfer-encoding" not in headers and length in (b"", b"0"):
        return True
    if length.isdigit() and int(length) > DRAIN_MAX_BYTES:
        return False
    received = 0
    try:
        async with asyncio.timeout(DRAIN_MAX_SECONDS):
            while True:
                message = await receive()
                if message["type"] != "http.request":
                    return True  # the client is gone: nothing left to drain
                received += len(message.get("body", b""))
                if received > DRAIN_MAX_BYTES:
                    return False
                if not message.get("more_body", False):
                    return True
    except TimeoutError:
        return False


def _describe_validation(errors: list[dict[str, Any]], total: int) -> str:
    """One clause a location: a value that fits none of a union's members gets each
    member's complaint, joined by "or"."""
    complaints: dict[str, list[str]] = {}
    for error in errors:
        where = ".".join(str(p) for p in error.get("loc", ()) if p != "body") or "body"
        complaints.setdefault(where, []).append(error.get("msg", "invalid"))
    more = f" (and {total - len(errors)} more errors)" if total > len(errors) else ""
    return "; ".join(f"{where}: {', or '.join(said)}" for where, said in complaints.items()) + more


def install_problem_handlers(app: FastAPI) -> None:
    @app.exception_handler(ApplianceError)
    async def appliance_error(request: Request, exc: ApplianceError) -> JSONResponse:
        return problem_of(exc)

    @app.exception_handler(RequestValidationError)
    async def validation_error(request: Request, exc: RequestValidationError) -> JSONResponse:
        found = exc.errors()
        # The first few: a body of a million unknown keys must not get a million-line answer.
        errors = [{"loc": list(error_location(e.get("loc", ()))), "msg": e.get("msg"), "type": e.get("type")}
                  for e in found[:MAX_LISTED_ERRORS]]
        detail = _describe_validation(errors, len(found))
        media_type = request.headers.get("content-type", "").split(";")[0].strip().lower()
        if any(tuple(e.get("loc", ())) == ("body",) for e in found) and media_type and not media_type.endswith("json"):
            # FastAPI reads a body that is not declared JSON as text: say why it is no object.
            detail = f"the body must be JSON sent as application/json, not {media_type}; {detail}"
        return problem(422, "invalid_request", "Invalid request", detail, errors=errors)

    @app.exception_handler(StarletteHTTPException)
    async def http_error(request: Request, exc: StarletteHTTPException) -> JSONResponse:
        if exc.status_code == 400 and exc.detail == FASTAPI_UNPARSABLE_BODY:
            # A body nested past the JSON parser's depth, not UTF-8 (compressed, say), or with an
            # integer past Python's 4300 digits: as any other bad JSON.
            encoding = request.headers.get("content-encoding", "identity").strip().lower()
            why = (f"its Content-Encoding {encoding!r} is not read (send it uncompressed)"
                   if encoding not in ("", "identity") else
                   "not UTF-8, nested too deeply, or holding an integer of more than 4300 digits")
            return problem(422, "invalid_request", "Invalid request", f"the body is not JSON that can be read: {why}",
                           errors=[])
        kind = HTTP_PROBLEM_TYPES.get(exc.status_code, "http_error")
        headers = dict(exc.headers or {})
        if exc.status_code == 405:
            headers["Allow"] = ", ".join(allowed_methods(request.scope))
        return problem(exc.status_code, kind, str(exc.detail), f"{request.method} {request.url.path}: {exc.detail}",
                       headers=headers)

    @app.exception_handler(Exception)
    async def internal_error(request: Request, exc: Exception) -> JSONResponse:
        log.exception("unhandled error on %s %s", request.method, loggable(request.url.path))
        return problem(500, "internal_error", "Internal error", "an unexpected error occurred; see the service log")
