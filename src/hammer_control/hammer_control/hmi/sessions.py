"""Log-in sessions of the operator's page: a server-side table of random tokens.

A log-in opens a session; the browser holds only its token, in a cookie the page's script
cannot read (HttpOnly), that no other site's page makes it send (SameSite=Strict), and
that goes over TLS only when the page is served with TLS (Secure). The table holds a hash
of each token, its user and its times; a token that is not in it (forged, or from before a
restart), idle longer than IDLE_TIMEOUT_S or older than ABSOLUTE_TIMEOUT_S is no session.
Plain Python: no rclpy, no web server.
"""
from __future__ import annotations

import hashlib
import secrets
import threading
import time
from dataclasses import dataclass
from typing import Any, Callable

COOKIE_NAME = "hammer_session"
TOKEN_BYTES = 32  # 256 bits from the system's random source (secrets): not guessable
# A pulpit left alone for half an hour logs its user out (the next person is not them);
# a whole shift (12 h) is the longest any log-in lasts, however busy.
IDLE_TIMEOUT_S = 30 * 60.0
ABSOLUTE_TIMEOUT_S = 12 * 3600.0
# Sessions kept at most (a bound on memory whatever logs in): past it the least recently
# used one ends. Far more than the pulpits and phones of one cell.
MAX_SESSIONS = 256


@dataclass
class Session:
    username: str
    created_s: float  # on the table's clock (monotonic)
    last_used_s: float


def _key(token: str) -> str:
    # The table keeps hashes, not the tokens: what it holds cannot be replayed as a cookie.
    return hashlib.sha256(token.encode("utf-8", errors="surrogatepass")).hexdigest()


class SessionTable:
    """The sessions of one page server (thread-safe; ``clock`` is monotonic seconds)."""

    def __init__(self, idle_timeout_s: float = IDLE_TIMEOUT_S,
                 absolute_timeout_s: float = ABSOLUTE_TIMEOUT_S,
                 clock: Callable[[], float] = time.monotonic, max_sessions: int = MAX_SESSIONS) -> None:
        self.idle_timeout_s, self.absolute_timeout_s = idle_timeout_s, absolute_timeout_s
        self._clock, self._max = clock, max_sessions
        self._sessions: dict[str, Session] = {}
        self._lock = threading.Lock()

    def __len__(self) -> int:
        with self._lock:
            self._drop_expired(self._clock())
            return len(self._sessions)

    def open(self, username: str) -> str:
        """A new session for ``username``; its token (for the cookie, nowhere else)."""
        token = secrets.token_urlsafe(TOKEN_BYTES)
        now = self._clock()
        with self._lock:
            self._drop_expired(now)
            while len(self._sessions) >= self._max:
                oldest = min(self._sessions, key=lambda k: self._sessions[k].last_used_s)
                del self._sessions[oldest]
            self._sessions[_key(token)] = Session(username, now, now)
        return token

    def get(self, token: str | None, touch: bool = True) -> Session | None:
        """The live session of ``token`` (None: no token, unknown, or expired, which ends
        it); ``touch`` counts this as its use (a request of its user, not a push)."""
        if not token:
            return None
        now = self._clock()
        key = _key(token)
        with self._lock:
            session = self._sessions.get(key)
            if session is None:
                return None
            if self._expired(session, now):
                del self._sessions[key]
                return None
            if touch:
                session.last_used_s = now
            return session

    def close(self, token: str | None) -> bool:
        """Log out: the session ends now (False: there was none)."""
        if not token:
            return False
        with self._lock:
            return self._sessions.pop(_key(token), None) is not None

    def close_user(self, username: str) -> int:
        """End every session of ``username`` (their account was removed); how many."""
        with self._lock:
            keys = [k for k, s in self._sessions.items() if s.username == username]
            for k in keys:
                del self._sessions[k]
            return len(keys)

    def _expired(self, session: Session, now: float) -> bool:
        return (now - session.last_used_s > self.idle_timeout_s
                or now - session.created_s > self.absolute_timeout_s)

    def _drop_expired(self, now: float) -> None:
        for key in [k for k, s in self._sessions.items() if self._expired(s, now)]:
            del self._sessions[key]


def cookie_options(secure: bool) -> dict[str, Any]:
    """How the session cookie is set (aiohttp's ``set_cookie`` keywords): for the whole
    page, out of the script's reach, never sent from another site's page, and over TLS
    only when the page has TLS. No expiry: the browser forgets it when it closes, and the
    table ends it earlier."""
    return {"path": "/", "httponly": True, "samesite": "Strict", "secure": secure}
