"""Browser sessions: what a key login leaves in an HttpOnly cookie, and its CSRF token.

A session token names the key it was opened with and when it expires, signed with HMAC-SHA256
under a secret drawn when the daemon starts: a forged or altered token fails the signature,
and every session ends with the daemon. A session also ends at logout (its id is remembered
as revoked until it would have expired) and as soon as its key is revoked. Its CSRF token is
derived from the session id, so the page can send it with each state-changing request and a
cross-site form cannot know it.
"""

from __future__ import annotations

import dataclasses
import hashlib
import hmac
import secrets
import threading
import time


@dataclasses.dataclass(frozen=True)
class Session:
    id: str
    key_id: str
    expires_s: float  # time.time()
    csrf_token: str


class Sessions:
    def __init__(self, *, lifetime_s: float) -> None:
        self.lifetime_s = lifetime_s
        self._secret = secrets.token_bytes(32)
        self._revoked: dict[str, float] = {}
        self._lock = threading.Lock()

    def _sign(self, text: str) -> str:
        return hmac.new(self._secret, text.encode(), hashlib.sha256).hexdigest()

    def _session(self, session_id: str, key_id: str, expires_s: float) -> Session:
        return Session(session_id, key_id, expires_s, self._sign("csrf:" + session_id)[:32])

    def open(self, key_id: str) -> tuple[Session, str]:
        """A new session for ``key_id`` and its cookie value."""
        session = self._session(secrets.token_hex(16), key_id, time.time() + self.lifetime_s)
        body = f"{session.id}.{int(session.expires_s)}.{key_id}"
        return session, f"{body}.{self._sign(body)}"

    def verify(self, token: str) -> Session | None:
        """The session of a cookie value; None if forged, expired, logged out or malformed."""
        body, _, signature = token.rpartition(".")
        if not _same(self._sign(body), signature):
            return None
        session_id, _, rest = body.partition(".")
        expires, _, key_id = rest.partition(".")
        if not expires.isdigit() or int(expires) < time.time():
            return None
        with self._lock:
            if session_id in self._revoked:
                return None
        return self._session(session_id, key_id, float(expires))

    def close(self, session: Session) -> None:
        now = time.time()
        with self._lock:
            self._revoked = {sid: exp for sid, exp in self._revoked.items() if exp > now}
            self._revoked[session.id] = session.expires_s

    @staticmethod
    def csrf_matches(session: Session, token: str | None) -> bool:
        return token is not None and _same(session.csrf_token, token)


def _same(expected: str, given: str) -> bool:
    """Constant-time equality of a secret we made (ASCII) and one a client sent, which
    may hold any character: ``compare_digest`` raises on non-ASCII strings."""
    return given.isascii() and hmac.compare_digest(expected, given)
