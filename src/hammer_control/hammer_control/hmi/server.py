"""The page's web server: static files, a WebSocket push channel, command endpoints, log-in.

aiohttp on an asyncio loop in a thread of its own, beside the ROS node's executor in the
main thread. The two meet in two places only: :meth:`PageServer.broadcast` (the ROS
thread hands a finished JSON text to the loop) and the ``submit`` callable (the loop hands
a command to the ROS thread and awaits its answer as a ``concurrent.futures.Future``;
a page that connects gets its first picture the same way, as the command ``snapshot``).

Who may do what (hmi/accounts.py, hmi/sessions.py): with accounts, every request but the
page's files and the log-in needs a session, and each command the session's role; without
any account the page is open, as it was before there were accounts, but only when served
on loopback: on any other address it refuses to start (:class:`PageRefused`). The Jobs
view reads the records database (hammer_control.records) in threads of its own, so a slow
or absent database holds up nothing else. No rclpy here.
"""
from __future__ import annotations

import asyncio
import concurrent.futures
import ipaddress
import json
import re
import ssl
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping
from urllib.parse import urlsplit

from aiohttp import WSMsgType, web

from hammer_msgs_py.errors import ContractError
from hammer_msgs_py.params_hmi import accounts_file, records_url
from hammer_msgs_py.records_messages import AUDIT_ACCEPTED, AUDIT_REFUSED, JOB_ID_HEX_DIGITS

from hammer_control.hmi.accounts import (
    ANONYMOUS, COMMAND_ACTIONS, OPEN_PAGE_ROLE, ROLES, AccountsError, AccountStore, refusal,
    username_problem)
from hammer_control.hmi.page_model import job_blows_csv, record_columns
from hammer_control.hmi.sessions import COOKIE_NAME, SessionTable, cookie_options

STATIC_DIR = Path(__file__).resolve().parent / "static"
# Messages queued for one page before it counts as not keeping up and is dropped (at 20
# pushes a second, 10 s of backlog); the page reconnects and starts from a fresh snapshot.
CLIENT_QUEUE_LIMIT = 200
COMMANDS = ("arm", "disarm", "estop", "reset", "strike", "stop", "planner", "parameters")
# Longest a command may take in the ROS thread (its service calls time out before this).
COMMAND_TIMEOUT_S = 30.0
# Largest request body taken: a log-in or the blow-program form is well under 1 kB, and an
# audit entry (16 kB at most) holds any body taken, whole. A bigger one is refused (413).
MAX_BODY_BYTES = 8 * 1024
# Longest the records database may take to answer the Jobs view (in a thread of its own).
RECORDS_TIMEOUT_S = 10.0
JOBS_SHOWN, AUDIT_SHOWN = 50, 200  # the newest, in the Jobs and Audit views
JOB_ID = re.compile(f"[0-9a-f]{{{JOB_ID_HEX_DIGITS}}}")

Submit = Callable[[str, dict], concurrent.futures.Future]
# Called with (user, command, arguments, result, reason) for every command a user of the
# page gave, accepted or refused ("accepted"/"refused", hammer_msgs_py.records_messages),
# and for each log-in and log-out; in the web thread. The hmi node publishes it on the
# audit trail; the user is the session's, "anonymous" on the open page.
CommandAudit = Callable[[str, str, dict, str, str], None]
# Names this machine answers to: a page served on a loopback address takes requests for
# these only, so another web site cannot reach it by pointing its own name at 127.0.0.1.
LOOPBACK_NAMES = {"localhost", "127.0.0.1", "::1"}


class PageRefused(Exception):
    """The page must not be served as its parameters say; the text says why and what to do."""


def request_refusal(host_header: str, origin: str | None, content_type: str | None,
                    bind_address: str, scheme: str = "http") -> str | None:
    """Why a command request must be refused (None: it may go on).

    Commands move the hammer, so only the page itself may send them: a JSON body (another
    web site's page cannot send one to us without the browser asking first, and we never
    say yes), from the page's own origin, to a name of this machine when it is served on
    loopback only.
    """
    try:
        host = urlsplit(f"//{host_header}").hostname or ""
    except ValueError:
        return f"bad Host header {host_header!r}"
    if ipaddress.ip_address(bind_address).is_loopback and host not in LOOPBACK_NAMES | {bind_address}:
        return f"refused: the page is served on {bind_address} only, not for {host!r}"
    if origin is not None and origin != f"{scheme}://{host_header}":
        return f"refused: a request from another site ({origin})"
    if content_type is not None and content_type != "application/json":
        return f"refused: commands are JSON (Content-Type application/json), not {content_type}"
    return None


def open_page_refusal(bind_address: str, accounts: AccountStore) -> str | None:
    """Why the page must not start (None: it may): no account, on an address beyond loopback."""
    if accounts.has_accounts() or ipaddress.ip_address(bind_address).is_loopback:
        return None
    return (f"refusing to serve the page on {bind_address}: there is no account in {accounts.path}, "
            "so anyone who can reach the page could arm the hammer. Create one first "
            "(hmi_accounts add USER --role operator) or serve on 127.0.0.1 (docs/HMI.md)")


def tls_context(certificate: str, key: str) -> ssl.SSLContext | None:
    """The server's TLS context for a PEM certificate (chain) and its key (None for
    neither); PageRefused for one without the other, or files that do not load."""
    if not certificate and not key:
        return None
    if not certificate or not key:
        given, missing = ("tls_certificate", "tls_key") if certificate else ("tls_key", "tls_certificate")
        raise PageRefused(f"{given} given without {missing}: TLS needs both (or neither)")
    context = ssl.create_default_context(ssl.Purpose.CLIENT_AUTH)
    try:
        context.load_cert_chain(certificate, key)
    except (OSError, ssl.SSLError) as err:
        raise PageRefused(f"cannot serve TLS with tls_certificate {certificate} and tls_key {key}: "
                          f"{getattr(err, 'strerror', None) or err}") from None
    return context


def page_server(values: Mapping[str, Any], submit: Submit, blow_log_csv: Callable[[], str],
                audit: CommandAudit | None = None) -> "PageServer":
    """The page server the hmi's parameter ``values`` describe (not started yet);
    PageRefused when they must not serve a page."""
    try:
        accounts = AccountStore(accounts_file(values))
    except AccountsError as err:
        raise PageRefused(str(err)) from None
    return PageServer(values["bind_address"], values["port"], submit, blow_log_csv, accounts,
                      tls=tls_context(values["tls_certificate"], values["tls_key"]),
                      records_url=records_url(values), audit=audit)


@dataclass(frozen=True)
class Caller:
    """Who sent a request: a session's user and role, or anyone on the open page."""

    user: str
    role: str
    token: str | None  # the session's (None on the open page)


def _answer(status: int, ok: bool, message: str, **more: Any) -> web.Response:
    return web.json_response({"ok": ok, "message": message, **more}, status=status)


def _refuse_constant(constant: str) -> Any:
    raise ValueError(f"{constant} is not a JSON number")


class PageServer:
    """Serves the page on ``host:port`` (port 0: any free one) until :meth:`stop`.

    ``accounts``: who may log in (none: the open page, on loopback only); ``tls``: serve
    https; ``records_url``: the database the Jobs view reads; ``audit``: told of every
    command a user gave (:data:`CommandAudit`).
    """

    def __init__(self, host: str, port: int, submit: Submit, blow_log_csv: Callable[[], str],
                 accounts: AccountStore, *, tls: ssl.SSLContext | None = None,
                 records_url: str = "", audit: CommandAudit | None = None,
                 sessions: SessionTable | None = None) -> None:
        problem = open_page_refusal(host, accounts)
        if problem:
            raise PageRefused(problem)
        self.host, self.requested_port = host, port
        self.port: int | None = None
        self.accounts, self.tls, self.records_url = accounts, tls, records_url
        self.sessions = sessions if sessions is not None else SessionTable()
        self._loopback = ipaddress.ip_address(host).is_loopback
        self._scheme = "https" if tls is not None else "http"
        self._submit, self._blow_log_csv, self._audit = submit, blow_log_csv, audit
        self._loop = asyncio.new_event_loop()
        self._clients: dict[asyncio.Queue, str | None] = {}  # each page's queue: its session's token
        self._runner: web.AppRunner | None = None
        self._thread = threading.Thread(target=self._loop.run_forever, name="hmi-web", daemon=True)
        # Argon2 takes a core for a moment per log-in: one at a time, never on the web loop.
        self._hashing = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="hmi-login")
        self._records_pool = concurrent.futures.ThreadPoolExecutor(2, thread_name_prefix="hmi-records")
        self._records_module: concurrent.futures.Future | None = None  # loading, from the first use on
        self._records_reader: Any = None  # a RecordsReader (hammer_control.records.records_store)
        self.dropped_clients = 0
        self.requests_refused = 0  # unknown commands, malformed bodies (the node's counters)
        # For /diagnostics, beside requests_refused: log-ins, and what sessions and roles refused.
        self.counters = {"logins": 0, "logins_refused": 0, "logins_locked": 0, "logouts": 0,
                         "commands_unauthorised": 0, "records_unreachable": 0, "audit_unrecordable": 0}

    @property
    def client_count(self) -> int:
        return len(self._clients)

    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"{self._scheme}://{host}:{self.port}/"

    def access(self) -> str:
        """How the page is guarded, for /diagnostics and the log."""
        if self._open():
            return "open: no account (loopback only)"
        access = f"log-in ({len(self.accounts.accounts())} accounts, {len(self.sessions)} sessions)" + (
            ", TLS" if self.tls is not None else "")
        if self.accounts.problem:
            access += ("; the accounts file changed but cannot be read, the accounts read before hold: "
                       f"{self.accounts.problem}")
        return access

    # ------------------------------------------------------------------ life cycle
    def start(self, timeout_s: float = 10.0) -> str:
        """Bind and serve; the URL. OSError (port taken, address not here) as it came."""
        self._thread.start()
        future = asyncio.run_coroutine_threadsafe(self._start(), self._loop)
        try:
            self.port = future.result(timeout_s)
        except BaseException:
            self._loop.call_soon_threadsafe(self._loop.stop)
            self._thread.join(timeout_s)
            raise
        return self.url

    async def _start(self) -> int:
        app = web.Application(client_max_size=MAX_BODY_BYTES, middlewares=[_guard_headers])
        app.add_routes([web.get("/", self._index), web.get("/ws", self._websocket),
                        web.get("/blows.csv", self._csv),
                        web.get("/api/me", self._me),
                        web.get("/api/jobs", self._jobs),
                        web.get("/api/jobs/{name}", self._job),
                        web.get("/api/audit", self._audit_trail),
                        web.post("/api/login", self._login),
                        web.post("/api/logout", self._logout),
                        web.post("/api/{command}", self._command),
                        web.static("/static", STATIC_DIR)])
        self._runner = web.AppRunner(app, access_log=None)
        await self._runner.setup()
        site = web.TCPSite(self._runner, self.host, self.requested_port, ssl_context=self.tls)
        await site.start()
        return int(self._runner.addresses[0][1])

    def stop(self, timeout_s: float = 5.0) -> None:
        self._hashing.shutdown(wait=False, cancel_futures=True)
        self._records_pool.shutdown(wait=False, cancel_futures=True)
        if not self._thread.is_alive():
            return
        if self._runner is not None:
            try:
                asyncio.run_coroutine_threadsafe(self._runner.cleanup(), self._loop).result(timeout_s)
            except (concurrent.futures.TimeoutError, RuntimeError):
                pass
        self._loop.call_soon_threadsafe(self._loop.stop)
        self._thread.join(timeout_s)

    # ------------------------------------------------------------------ push
    def broadcast(self, text: str) -> None:
        """From any thread: queue ``text`` for every connected page."""
        self._loop.call_soon_threadsafe(self._queue_for_all, text)

    def _queue_for_all(self, text: str) -> None:
        open_page = self._open()
        for queue, token in list(self._clients.items()):
            if queue.qsize() >= CLIENT_QUEUE_LIMIT:
                self._drop(queue)
                self.dropped_clients += 1
            elif (not open_page if token is None else self._session_caller(token, False) is None):
                self._drop(queue)  # logged out, expired, removed, or the open page closed
            else:
                queue.put_nowait(text)

    def _drop(self, queue: asyncio.Queue) -> None:
        self._clients.pop(queue, None)
        queue.put_nowait(None)  # the sender closes that socket

    # ------------------------------------------------------------------ who is asking
    def _open(self) -> bool:
        """The open page: served on loopback, and no account exists."""
        return self._loopback and not self.accounts.has_accounts()

    def _session_caller(self, token: str | None, touch: bool) -> Caller | None:
        session = self.sessions.get(token, touch)
        if session is None:
            return None
        role = self.accounts.role_of(session.username)
        if role is None:  # the account was removed: its sessions end
            self.sessions.close_user(session.username)
            return None
        return Caller(session.username, role, token)

    def _caller(self, request: web.Request, touch: bool = True) -> Caller | None:
        """The request's user (None: no live session, and the page is not open)."""
        if self._open():
            return Caller(ANONYMOUS, OPEN_PAGE_ROLE, None)
        return self._session_caller(request.cookies.get(COOKIE_NAME), touch)

    def _foreign(self, request: web.Request, with_body: bool) -> web.Response | None:
        """403 for a request that is not the page's own (another site, another name)."""
        content_type = request.content_type if with_body and request.can_read_body else None
        problem = request_refusal(request.host, request.headers.get("Origin"), content_type,
                                  self.host, self._scheme)
        if problem is None:
            return None
        self.requests_refused += 1
        return _answer(403, False, problem)

    def _allowed(self, request: web.Request, action: str) -> tuple[Caller | None, str | None]:
        """The caller and, when they may not do ``action``, why (counted); no caller: no
        live session."""
        caller = self._caller(request)
        if caller is None:
            problem: str | None = ("refused: log in first (no session, or it ended: a session ends "
                                   f"after {self.sessions.idle_timeout_s / 60:g} min without a request, "
                                   f"or {self.sessions.absolute_timeout_s / 3600:g} h after the log-in)")
        else:
            problem = refusal(caller.user, caller.role, action)
        if problem:
            self.counters["commands_unauthorised"] += 1
        return caller, problem

    def _guarded(self, request: web.Request, action: str) -> Caller | web.Response:
        """The caller, if the request is the page's own and they may do ``action``; else the
        403 or 401 answer."""
        refused = self._foreign(request, with_body=False)
        if refused is not None:
            return refused
        caller, problem = self._allowed(request, action)
        if problem or caller is None:
            return _answer(401 if caller is None else 403, False, str(problem))
        return caller

    async def _json_body(self, request: web.Request) -> dict[str, Any] | web.Response:
        """The request's JSON object ({} without a body), or the 400/413 answer, counted."""
        if not request.can_read_body:
            return {}
        try:
            raw = await request.read()
        except web.HTTPRequestEntityTooLarge:
            self.requests_refused += 1
            return _answer(413, False, f"body larger than {MAX_BODY_BYTES} bytes")
        try:
            payload = json.loads(raw, parse_constant=_refuse_constant)
        except (ValueError, RecursionError):  # not JSON, not UTF-8, NaN, nested past the stack
            self.requests_refused += 1
            return _answer(400, False, "body is not JSON")
        if not isinstance(payload, dict):
            self.requests_refused += 1
            return _answer(400, False, "body must be a JSON object")
        return payload

    def _record(self, user: str, command: str, arguments: dict, ok: bool, reason: str) -> None:
        """Tell the audit trail (the node's hook) what a user of the page did."""
        if self._audit is None:
            return
        try:
            self._audit(user, command, arguments, AUDIT_ACCEPTED if ok else AUDIT_REFUSED, reason)
        except ContractError:  # arguments no audit entry can carry: counted, the answer stands
            self.counters["audit_unrecordable"] += 1

    # ------------------------------------------------------------------ handlers
    async def _index(self, _request: web.Request) -> web.StreamResponse:
        return web.FileResponse(STATIC_DIR / "index.html")

    async def _csv(self, request: web.Request) -> web.Response:
        caller = self._guarded(request, "watch")
        if isinstance(caller, web.Response):
            return caller
        return web.Response(text=self._blow_log_csv(), content_type="text/csv",
                            headers={"Content-Disposition": 'attachment; filename="blows.csv"'})

    def _me_message(self, caller: Caller | None) -> dict[str, Any]:
        """Who the page's user is and what each of its buttons and views would say."""
        if caller is None:
            why = "log in first"
            allowed: dict[str, str | None] = {c: why for c in COMMANDS}
            views: dict[str, str | None] = {"jobs": why, "audit": why}
        else:
            allowed = {c: refusal(caller.user, caller.role, COMMAND_ACTIONS[c]) for c in COMMANDS}
            views = {"jobs": refusal(caller.user, caller.role, "watch"),
                     "audit": refusal(caller.user, caller.role, "audit")}
        return {"user": caller.user if caller else None, "role": caller.role if caller else None,
                "open": self._open(), "login_required": caller is None, "tls": self.tls is not None,
                "roles": list(ROLES), "allowed": allowed, "views": views,
                "idle_timeout_s": self.sessions.idle_timeout_s}

    async def _me(self, request: web.Request) -> web.Response:
        refused = self._foreign(request, with_body=False)
        if refused is not None:
            return refused
        return _answer(200, True, "", **self._me_message(self._caller(request)))

    async def _login(self, request: web.Request) -> web.Response:
        refused = self._foreign(request, with_body=True)
        if refused is not None:
            return refused
        body = await self._json_body(request)
        if isinstance(body, web.Response):
            return body
        username, password = body.get("username"), body.get("password")
        if set(body) != {"username", "password"} or not isinstance(username, str) or not isinstance(password, str):
            self.requests_refused += 1
            return _answer(400, False, 'a log-in is {"username": "...", "password": "..."}')
        if self._open():
            return _answer(409, False, "there is no account: this page is open to anyone on this "
                           "computer (hmi_accounts add creates the first)")
        try:
            result = await asyncio.wrap_future(self._hashing.submit(self.accounts.authenticate, username, password))
        except AccountsError as err:  # the accounts file became unreadable for a change
            self.counters["logins_refused"] += 1
            return _answer(503, False, f"log-in impossible now: {err}")
        named = username_problem(username) is None  # else nothing of it goes to the audit trail
        if not result.ok:
            self.counters["logins_refused"] += 1
            if result.locked_until_s is not None:
                self.counters["logins_locked"] += 1
            if named:
                self._record(username, "login", {}, False, result.reason)
            retry = {} if result.locked_until_s is None else {"locked_until_s": result.locked_until_s}
            response = _answer(429 if retry else 401, False, result.reason, **retry)
            return response
        self.counters["logins"] += 1
        token = self.sessions.open(username)
        self._record(username, "login", {}, True, f"logged in as {result.role}")
        caller = Caller(username, str(result.role), token)
        response = _answer(200, True, f"logged in as {username} ({result.role})", **self._me_message(caller))
        response.set_cookie(COOKIE_NAME, token, **cookie_options(self.tls is not None))
        return response

    async def _logout(self, request: web.Request) -> web.Response:
        refused = self._foreign(request, with_body=True)
        if refused is not None:
            return refused
        token = request.cookies.get(COOKIE_NAME)
        caller = self._session_caller(token, False)
        self.sessions.close(token)
        for queue, owner in list(self._clients.items()):
            if token is not None and owner == token:
                self._drop(queue)
        response = _answer(200, True, "logged out" if caller else "no session to end")
        response.del_cookie(COOKIE_NAME, path="/")
        if caller is not None:
            self.counters["logouts"] += 1
            self._record(caller.user, "logout", {}, True, "")
        return response

    async def _websocket(self, request: web.Request) -> web.StreamResponse:
        caller = self._guarded(request, "watch")
        if isinstance(caller, web.Response):
            return caller
        ws = web.WebSocketResponse(heartbeat=10.0)
        await ws.prepare(request)
        queue: asyncio.Queue = asyncio.Queue()
        try:
            # The snapshot is made in the ROS thread, so it is whole and in order with the
            # pushes queued after it.
            for text in await asyncio.wrap_future(self._submit("snapshot", {})):
                await ws.send_str(text)
        except (ConnectionError, RuntimeError):
            return ws
        self._clients[queue] = caller.token
        sender = asyncio.ensure_future(self._send_all(ws, queue))
        try:
            async for msg in ws:  # the page sends nothing but pings; drain until it closes
                if msg.type == WSMsgType.ERROR:
                    break
        finally:
            self._clients.pop(queue, None)
            sender.cancel()
        return ws

    @staticmethod
    async def _send_all(ws: web.WebSocketResponse, queue: asyncio.Queue) -> None:
        try:
            while True:
                text = await queue.get()
                if text is None:
                    await ws.close()
                    return
                await ws.send_str(text)
        except (ConnectionError, RuntimeError):
            pass

    async def _command(self, request: web.Request) -> web.Response:
        command = request.match_info["command"]
        refused = self._foreign(request, with_body=True)
        if refused is not None:
            return refused
        if command not in COMMANDS:
            self.requests_refused += 1
            return _answer(404, False, f"unknown command {command!r}")
        payload = await self._json_body(request)
        if isinstance(payload, web.Response):
            return payload
        caller, problem = self._allowed(request, COMMAND_ACTIONS[command])
        if caller is None:
            return _answer(401, False, str(problem))
        if problem:
            self._record(caller.user, command, payload, False, problem)
            return _answer(403, False, problem)
        try:
            ok, message = await asyncio.wait_for(asyncio.wrap_future(self._submit(command, payload)),
                                                 COMMAND_TIMEOUT_S)
        except asyncio.TimeoutError:
            ok, message = False, f"{command}: no answer within {COMMAND_TIMEOUT_S:.0f} s"
        self._record(caller.user, command, payload, ok, message)
        return _answer(200, ok, message)

    # ------------------------------------------------------------------ records (Jobs view)
    @staticmethod
    def _load_records() -> Any:
        """The records module (in a records thread, at the Jobs view's first request)."""
        # SQLAlchemy, alembic and the database driver: seconds to load on a busy machine, so
        # only once someone opens the Jobs view, and off the web loop.
        from hammer_control.records import records_store

        return records_store

    def _read_records(self, read: Callable[[Any], Any]) -> tuple[bool, Any]:
        """In a records thread: (True, ``read(reader)``), or (False, why the database cannot
        be read); the reader is made at the first use."""
        assert self._records_module is not None  # _records loads it first
        records_store = self._records_module.result()
        try:
            if self._records_reader is None:
                self._records_reader = records_store.RecordsReader(self.records_url)
            return True, read(self._records_reader)
        except records_store.RecordsUnavailable as err:  # its text names the database (password hidden) and why
            return False, str(err)

    async def _records(self, request: web.Request, action: str,
                       read: Callable[[Any], Any]) -> tuple[Any, web.Response | None]:
        """``read(reader)``'s result, or the answer saying why there is none."""
        caller = self._guarded(request, action)
        if isinstance(caller, web.Response):
            return None, caller
        if self._records_module is None:
            self._records_module = self._records_pool.submit(self._load_records)
        try:
            await asyncio.wrap_future(self._records_module)  # loading it is not the database's time
        except ImportError as err:
            ok, result = False, f"the records reader does not load: {err}"
        else:
            try:
                future = self._records_pool.submit(self._read_records, read)
                ok, result = await asyncio.wait_for(asyncio.wrap_future(future), RECORDS_TIMEOUT_S)
            except asyncio.TimeoutError:
                ok, result = False, f"no answer within {RECORDS_TIMEOUT_S:.0f} s"
        if ok:
            return result, None
        self.counters["records_unreachable"] += 1
        return None, _answer(503, False, f"records database unreachable: {result}")

    @staticmethod
    def _json(data: Any, **headers: str) -> web.Response:
        # default=str: the records' times may come as datetimes
        return web.Response(text=json.dumps(data, default=str), content_type="application/json",
                            headers=headers)

    async def _jobs(self, request: web.Request) -> web.Response:
        jobs, problem = await self._records(request, "watch", lambda r: r.jobs(limit=JOBS_SHOWN))
        return problem or self._json({"ok": True, "jobs": jobs, "columns": record_columns(jobs or [])})

    async def _job(self, request: web.Request) -> web.Response:
        name = request.match_info["name"]
        job_id, as_csv = (name[:-4], True) if name.endswith(".csv") else (name, False)
        if not JOB_ID.fullmatch(job_id):
            self.requests_refused += 1
            return _answer(400, False, f"not a job id: {job_id[:40]!r} ({JOB_ID_HEX_DIGITS} hex digits)")
        job, problem = await self._records(request, "watch", lambda r: r.job(job_id))
        if problem is not None:
            return problem
        if job is None:
            return _answer(404, False, f"no job {job_id} in the records")
        if as_csv:
            return web.Response(text=job_blows_csv(job), content_type="text/csv", headers={
                "Content-Disposition": f'attachment; filename="job-{job_id}.csv"'})
        rows = [job, *(job.get("blows") or []), *(job.get("events") or [])]
        return self._json({"ok": True, "job": job, "columns": record_columns(rows)})

    async def _audit_trail(self, request: web.Request) -> web.Response:
        entries, problem = await self._records(request, "audit", lambda r: r.audit(limit=AUDIT_SHOWN))
        return problem or self._json({"ok": True, "entries": entries, "columns": record_columns(entries or [])})


@web.middleware
async def _guard_headers(request: web.Request, handler: Callable[[web.Request], Any]) -> web.StreamResponse:
    """No other site may frame the page (a hidden ARM button under a harmless one), and
    nothing the API answers is kept in a cache."""
    response = await handler(request)
    if response.prepared:  # a WebSocket, its headers long sent
        return response
    response.headers.setdefault("X-Frame-Options", "DENY")
    response.headers.setdefault("X-Content-Type-Options", "nosniff")
    if request.path.startswith("/api/") or request.path == "/blows.csv":
        response.headers.setdefault("Cache-Control", "no-store")
    return response
