"""``X-API-Key`` checks: reader routes, operator routes, and the no-keys loopback mode."""

from __future__ import annotations

from fastapi import Depends, Request, Security
from fastapi.security import APIKeyHeader

from appliance.errors import Forbidden, Unauthorized
from appliance.service.keys import KeyRing, Role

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

    def __init__(self, keyring: KeyRing, *, require_keys: bool) -> None:
        self.keyring = keyring
        self.require_keys = require_keys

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


def requires(role: Role):
    """A route dependency admitting keys with ``role`` (operator keys may also read)."""

    def check(request: Request, key: str | None = Security(API_KEY)) -> None:
        request.state.key_id = request.app.state.authenticator.check(key, role)

    return Depends(check)
