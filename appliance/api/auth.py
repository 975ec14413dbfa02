"""``X-API-Key`` checks: reader routes, operator routes, and the no-keys loopback mode.

A browser cannot send the header, so it logs in once (``POST /v1/session``) and then sends
the session cookie; a state-changing request with the cookie must also carry the session's
CSRF token in ``X-CSRF-Token``.
"""

from __future__ import annotations

from fastapi import Depends, Request, Security
from fastapi.security import APIKeyHeader
from starlette.types import ASGIApp, Receive, Scope, Send

from appliance.api.problems import refuse
from appliance.api.routes import matching_route, routes_on_path
from appliance.errors import ApplianceError, CsrfRejected, Forbidden, Unauthorized
from appliance.service.keys import KeyRing, Role
from appliance.service.sessions import Session, Sessions

SESSION_COOKIE = "appliance_session"
CSRF_HEADER = "X-CSRF-Token"
SAFE_METHODS = ("GET", "HEAD", "OPTIONS")

API_KEY = APIKeyHeader(
    name="X-API-Key",
    auto_error=False,
    description="An API key from `appliance keys add`; needed on every route but /healthz once any key exists.",
)


class Authenticator:
    """Decides whether a request's key may use a route of a given role.

    With no keys in the file the API is open, which ``serve`` allows only on loopback or
    a unix socket; ``require_keys`` (set for any other bind address) keeps it closed
    even if every key is revoked while the daemon runs.
    """

    def __init__(self, keyring: KeyRing, *, require_keys: bool, session_hours: float = 12.0) -> None:
        self.keyring = keyring
        self.require_keys = require_keys
        self.sessions = Sessions(lifetime_s=session_hours * 3600.0)

    def session_of(self, cookie: str) -> Session:
        """The valid session of a cookie; ``Unauthorized`` for a forged, stale or revoked one."""
        session = self.sessions.verify(cookie)
        if session is None or self.keyring.entry(session.key_id) is None:
            raise Unauthorized("the session is not valid (expired, logged out, or its key revoked); log in again")
        return session

    def check_session(self, cookie: str, role: Role, *, method: str, csrf_token: str | None) -> str:
        """The key id of a cookie's session that allows ``role``; raises otherwise."""
        session = self.session_of(cookie)
        if method not in SAFE_METHODS and not self.sessions.csrf_matches(session, csrf_token):
            raise CsrfRejected(f"a {method} with a session cookie needs the session's {CSRF_HEADER} header")
        entry = self.keyring.entry(session.key_id)
        if role == "operator" and entry["role"] != "operator":
            raise Forbidden(f"key {entry['id']} is a reader key; this needs an operator key")
        return entry["id"]

    def check(self, key: str | None, role: Role) -> str | None:
        """The id of the key that allows ``role`` (None in open mode); raises otherwise."""
        if not self.keyring.enabled:
            if self.require_keys:
                raise Unauthorized("no API keys are configured; add one with `appliance keys add`")
            return None
        if not key:
            raise Unauthorized("send an API key in the X-API-Key header")
        entry = self.keyring.match(key)
        if entry is None:
            raise Unauthorized("the API key is not valid (revoked or mistyped)")
        if role == "operator" and entry["role"] != "operator":
            raise Forbidden(f"key {entry['id']} is a reader key; this needs an operator key")
        return entry["id"]


def authorize(request: Request, role: Role) -> str | None:
    """The id of the request's key, or of its session cookie's key, if it allows ``role``;
    raises ``Unauthorized``, ``Forbidden`` or ``CsrfRejected``.

    The one check: ``Authenticate`` calls it before the body is read, the route dependency
    again, so any other way to authenticate belongs here (the body is not readable here).
    """
    authenticator: Authenticator = request.app.state.authenticator
    key = request.headers.get(API_KEY.model.name)
    cookie = request.cookies.get(SESSION_COOKIE)
    if key or not cookie or not authenticator.keyring.enabled:
        return authenticator.check(key, role)
    return authenticator.check_session(
        cookie, role, method=request.method, csrf_token=request.headers.get(CSRF_HEADER))


def requires(role: Role):
    """A route dependency admitting keys with ``role`` (operator keys may also read).

    ``Authenticate`` finds the role here and checks it before the request is read.
    """

    # async: the check is in memory (as in Authenticate, on the loop already); a plain def
    # would cost every request a round trip through the thread pool.
    async def check(request: Request, key: str | None = Security(API_KEY)) -> None:  # key: for the schema
        request.state.key_id = authorize(request, role)

    check.role = role  # type: ignore[attr-defined]
    return Depends(check)


def required_role(scope: Scope) -> Role | None:
    """The role the route serving ``scope`` requires; for a method the path lacks, that of
    the path's first route (a client without a key learns no route's methods from a 405);
    None for an open route or no route."""
    route = matching_route(scope) or next(iter(routes_on_path(scope)), None)
    roles = (getattr(d.call, "role", None) for d in (route.dependant.dependencies if route else ()))
    return next((role for role in roles if role is not None), None)


class Authenticate:
    """ASGI middleware: checks the key of a route that needs one before anything reads the
    request, so that a client without a valid key cannot make the daemon receive or parse
    a body, nor learn a route's parameters from a 422."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] == "http":
            role = required_role(scope)
            if role is not None:
                try:
                    scope.setdefault("state", {})["key_id"] = authorize(Request(scope), role)
                except ApplianceError as exc:
                    await refuse(exc, scope, receive, send)
                    return
        await self.app(scope, receive, send)
