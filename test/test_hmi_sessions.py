"""Sessions of the operator's page (hmi/sessions.py) and the page server's guard over them
(hmi/server.py), in this process without ROS: a stand-in for the hmi node answers the
commands, the accounts are real (Argon2 on a tiny budget) and so is the HTTP.

Tokens, idle and absolute expiry, log-out, forged cookies; log-in, roles refusing with
403 and their reason, 401 without a session, malformed and oversized bodies, the open page
on loopback, the refusal beyond it, TLS, and the records database out of reach."""
from __future__ import annotations

import concurrent.futures
import json
import shutil
import ssl
import subprocess
import urllib.error
import urllib.request
from http.cookies import SimpleCookie

import pytest
from argon2 import PasswordHasher

from hammer_control.hmi.accounts import MAX_FAILED_LOGINS, AccountStore
from hammer_control.hmi.server import COMMANDS, MAX_BODY_BYTES, PageRefused, PageServer, tls_context
from hammer_control.hmi.sessions import COOKIE_NAME, TOKEN_BYTES, SessionTable, cookie_options

CHEAP = PasswordHasher(time_cost=1, memory_cost=1024, parallelism=1)


class Clock:
    def __init__(self) -> None:
        self.now = 1000.0

    def __call__(self) -> float:
        return self.now


# ------------------------------------------------------------------ the session table
def test_tokens_are_random_long_and_kept_only_as_hashes():
    table = SessionTable()
    tokens = {table.open("ops") for _ in range(50)}
    assert len(tokens) == 50 and all(len(t) >= TOKEN_BYTES for t in tokens)
    assert not any(t in repr(table._sessions) for t in tokens)  # what it holds is no cookie
    token = tokens.pop()
    assert table.get(token).username == "ops"
    assert table.get(token[:-1] + ("A" if token[-1] != "A" else "B")) is None  # forged
    assert table.get("") is None and table.get(None) is None


def test_idle_and_absolute_expiry_and_log_out():
    clock = Clock()
    table = SessionTable(idle_timeout_s=1800.0, absolute_timeout_s=12 * 3600.0, clock=clock)
    token = table.open("ops")
    clock.now += 1799.0
    assert table.get(token) is not None  # used: idle time starts again
    clock.now += 1799.0
    assert table.get(token, touch=False) is not None  # a push does not count as use...
    clock.now += 2.0
    assert table.get(token) is None  # ...so 30 min 1 s after the last request it ended
    assert table.get(token) is None and len(table) == 0
    busy = table.open("ops")
    for _ in range(12 * 2 + 1):  # a request every 30 min for over 12 h: the absolute limit
        clock.now += 1799.0
        table.get(busy)
    assert table.get(busy) is None
    third = table.open("ops")
    assert table.close(third) and table.get(third) is None and not table.close(third)


def test_the_table_is_bounded_and_a_removed_user_loses_every_session():
    clock = Clock()
    table = SessionTable(clock=clock, max_sessions=3)
    first = table.open("a")
    clock.now += 1.0
    others = [table.open("b"), table.open("b"), table.open("c")]
    assert table.get(first) is None and len(table) == 3  # the least recently used went
    assert table.close_user("b") == 2 and table.get(others[0]) is None and table.get(others[2]) is not None


def test_the_cookie_is_out_of_the_scripts_reach_and_same_site_only():
    assert cookie_options(False) == {"path": "/", "httponly": True, "samesite": "Strict", "secure": False}
    assert cookie_options(True)["secure"] is True


# ------------------------------------------------------------------ the server's guard
class FakeCell:
    """What the hmi node answers, and what it was asked."""

    def __init__(self) -> None:
        self.commands: list[tuple[str, dict]] = []
        self.audit: list[tuple] = []

    def submit(self, command: str, payload: dict) -> concurrent.futures.Future:
        future: concurrent.futures.Future = concurrent.futures.Future()
        if command == "snapshot":
            future.set_result([json.dumps({"type": "config"})])
        else:
            self.commands.append((command, payload))
            future.set_result((True, f"{command} done"))
        return future

    def record(self, *entry) -> None:
        self.audit.append(entry)


class Http:
    """One browser's worth of HTTP: it keeps the session cookie the server sets."""

    def __init__(self, url: str, context: ssl.SSLContext | None = None) -> None:
        self.url, self.context, self.cookie = url, context, ""
        self.set_cookie = ""

    def __call__(self, path: str, body=None, method: str | None = None, raw: bytes | None = None,
                 **headers: str):
        data = raw if raw is not None else None if body is None else json.dumps(body).encode()
        headers = {"Content-Type": "application/json", **{k.replace("_", "-"): v for k, v in headers.items()}}
        if self.cookie:
            headers.setdefault("Cookie", f"{COOKIE_NAME}={self.cookie}")
        request = urllib.request.Request(self.url + path, data=data, headers=headers,
                                         method=method or ("GET" if data is None else "POST"))
        try:
            response = urllib.request.urlopen(request, timeout=20, context=self.context)
        except urllib.error.HTTPError as err:
            response = err
        with response:
            text = response.read().decode()
            set_cookie = response.headers.get("Set-Cookie")
            if set_cookie:
                self.set_cookie = set_cookie
                self.cookie = SimpleCookie(set_cookie)[COOKIE_NAME].value
            kind = response.headers.get("Content-Type", "")
            return response.status, json.loads(text) if kind.startswith("application/json") else text


@pytest.fixture
def page(tmp_path):
    """A page server on loopback, any free port, with a viewer, an operator and an engineer;
    (server, cell, http, accounts)."""
    accounts = AccountStore(str(tmp_path / "accounts.json"), hasher=CHEAP)
    for user, role in (("vic", "viewer"), ("ops", "operator"), ("eng", "engineer")):
        accounts.add(user, role, f"{user}-password")
    cell = FakeCell()
    # The records database: a file below a file, which no database can open.
    (tmp_path / "not-a-folder").write_text("")
    server = PageServer("127.0.0.1", 0, cell.submit, lambda: "index\n", accounts, audit=cell.record,
                        records_url=f"sqlite:///{tmp_path / 'not-a-folder' / 'records.db'}")
    url = server.start()
    try:
        yield server, cell, Http(url), accounts
    finally:
        server.stop()


def login(http: Http, user: str, password: str | None = None):
    return http("api/login", {"username": user, "password": password or f"{user}-password"})


def test_without_a_session_every_command_is_refused_and_nothing_reaches_the_cell(page):
    server, cell, http, _ = page
    for command in COMMANDS:
        status, answer = http(f"api/{command}", {})
        assert status == 401 and answer["message"].startswith("refused: log in first"), (command, answer)
    for path in ("api/jobs", "api/audit", "blows.csv", "ws"):
        assert http(path)[0] == 401, path
    http.cookie = "forged-" + "x" * 40
    assert http("api/arm", {})[0] == 401
    status, me = http("api/me")
    assert status == 200 and me["login_required"] and me["user"] is None and not me["open"]
    assert cell.commands == [] and cell.audit == []
    assert server.counters["commands_unauthorised"] == len(COMMANDS) + 4 + 1
    status, index = http("")  # the page itself (its log-in screen) is for anyone
    assert status == 200 and 'id="login"' in index


def test_roles_refuse_with_403_and_the_reason_and_estop_is_everyones(page):
    server, cell, http, _ = page
    status, answer = login(http, "vic")
    assert status == 200 and answer["user"] == "vic" and answer["role"] == "viewer", answer
    # The cookie: HttpOnly, SameSite=Strict, for the whole page; not Secure without TLS.
    flags = {f.strip().split("=")[0].lower() for f in http.set_cookie.split(";")}
    assert {"httponly", "path", "samesite"} <= flags and "secure" not in flags, http.set_cookie
    assert "SameSite=Strict" in http.set_cookie
    assert answer["allowed"]["arm"] == "refused: arm needs the operator role or above; vic is a viewer"
    assert answer["allowed"]["estop"] is None
    status, refused = http("api/arm", {})
    assert status == 403 and refused == {"ok": False, "message": answer["allowed"]["arm"]}
    assert http("api/estop", {}) == (200, {"ok": True, "message": "estop done"})
    assert http("api/audit")[0] == 403
    assert cell.commands == [("estop", {})]
    assert cell.audit == [("vic", "login", {}, "accepted", "logged in as viewer"),
                          ("vic", "arm", {}, "refused", answer["allowed"]["arm"]),
                          ("vic", "estop", {}, "accepted", "estop done")]
    # The operator may drive; the blow program's form is theirs too.
    login(http, "ops")
    assert http("api/arm", {}) == (200, {"ok": True, "message": "arm done"})
    assert http("api/planner", {"energy_j": "12000"})[0] == 200
    assert cell.audit[-1] == ("ops", "planner", {"energy_j": "12000"}, "accepted", "planner done")
    change = {"node": "controller", "name": "kp", "value": "120"}
    assert http("api/parameters", change) == (
        403, {"ok": False, "message": "refused: parameters needs the engineer role; ops is an operator"})
    login(http, "eng")
    assert http("api/parameters", change) == (200, {"ok": True, "message": "parameters done"})
    assert cell.commands[-1] == ("parameters", change)
    login(http, "ops")
    # Log-out ends the session: its cookie is no session any more.
    token = http.cookie
    assert http("api/logout", {}) == (200, {"ok": True, "message": "logged out"})
    http.cookie = token
    assert http("api/arm", {})[0] == 401
    assert cell.audit[-1] == ("ops", "logout", {}, "accepted", "")


def test_a_changed_role_or_removed_account_takes_effect_at_once(page):
    server, cell, http, accounts = page
    login(http, "ops")
    assert http("api/strike", {})[0] == 200
    AccountStore(accounts.path, hasher=CHEAP).set_role("ops", "viewer")  # hmi_accounts, meanwhile
    assert http("api/strike", {})[0] == 403
    AccountStore(accounts.path, hasher=CHEAP).remove("ops")
    assert http("api/estop", {})[0] == 401 and len(server.sessions) == 0


def test_expired_sessions_are_no_sessions(tmp_path):
    clock = Clock()
    accounts = AccountStore(str(tmp_path / "accounts.json"), hasher=CHEAP)
    accounts.add("ops", "operator", "ops-password")
    cell = FakeCell()
    server = PageServer("127.0.0.1", 0, cell.submit, lambda: "", accounts,
                        sessions=SessionTable(idle_timeout_s=60.0, absolute_timeout_s=600.0, clock=clock))
    http = Http(server.start())
    try:
        assert login(http, "ops")[0] == 200
        clock.now += 59.0
        assert http("api/stop", {})[0] == 200
        clock.now += 61.0
        status, answer = http("api/stop", {})
        assert status == 401 and "1 min without a request" in answer["message"], answer
    finally:
        server.stop()


def test_malformed_and_oversized_bodies_are_refused_cleanly(page):
    server, cell, http, _ = page
    assert http("api/login", raw=b"username=ops")[0] == 400
    assert http("api/login", {"username": "ops"}) == (
        400, {"ok": False, "message": 'a log-in is {"username": "...", "password": "..."}'})
    assert http("api/login", {"username": ["ops"], "password": 1})[0] == 400
    assert login(http, "ops")[0] == 200
    assert http("api/planner", raw=b'{"energy_j": NaN}') == (400, {"ok": False, "message": "body is not JSON"})
    assert http("api/planner", raw=b"[" * 100_00 + b"]" * 100_00)[0] in (400, 413)
    assert http("api/planner", raw=b"\xff\xfe{}")[0] == 400
    assert http("api/planner", raw=b"[1]") == (400, {"ok": False, "message": "body must be a JSON object"})
    status, answer = http("api/planner", {"program": "x" * (MAX_BODY_BYTES + 1)})
    assert status == 413 and answer == {"ok": False, "message": f"body larger than {MAX_BODY_BYTES} bytes"}
    # Another site's page cannot log in or out for the user (nor command: test_hmi_node).
    status, answer = http("api/login", {"username": "ops", "password": "ops-password"}, Origin="http://evil.example")
    assert status == 403 and "another site" in answer["message"]
    assert http("api/logout", {}, Content_Type="text/plain")[0] == 403
    assert cell.commands == []  # none of them reached the cell
    assert server.requests_refused >= 8


def test_wrong_passwords_lock_the_account_and_say_until_when(page):
    server, _, http, _ = page
    for _ in range(MAX_FAILED_LOGINS - 1):
        assert login(http, "ops", "a wrong one") == (401, {"ok": False, "message": "wrong user name or password"})
    status, answer = login(http, "ops", "a wrong one")
    assert status == 429 and "is now locked until" in answer["message"] and answer["locked_until_s"] > 0, answer
    status, answer = login(http, "ops")  # the right one: still locked
    assert status == 429 and "locked until" in answer["message"], answer
    assert server.counters["logins_refused"] == MAX_FAILED_LOGINS + 1 and server.counters["logins_locked"] == 2
    assert login(http, "vic")[0] == 200  # the others are not locked


def test_the_records_out_of_reach_the_jobs_view_says_so_and_the_rest_works(page):
    server, cell, http, _ = page
    login(http, "eng")
    for path in ("api/jobs", "api/jobs/" + "ab" * 16, "api/jobs/" + "ab" * 16 + ".csv", "api/audit"):
        status, answer = http(path)
        assert status == 503 and answer["message"].startswith("records database unreachable: "), (path, answer)
        assert "not-a-folder/records.db" in answer["message"], answer
    assert http("api/jobs/not-a-job")[0] == 400
    assert http("api/arm", {}) == (200, {"ok": True, "message": "arm done"})
    assert server.counters["records_unreachable"] == 4


def test_the_open_page_on_loopback_and_the_refusal_beyond_it(tmp_path):
    accounts = AccountStore(str(tmp_path / "none.json"), hasher=CHEAP)
    with pytest.raises(PageRefused, match="refusing to serve the page on 0.0.0.0"):
        PageServer("0.0.0.0", 0, FakeCell().submit, lambda: "", accounts)
    cell = FakeCell()
    server = PageServer("127.0.0.1", 0, cell.submit, lambda: "", accounts, audit=cell.record)
    http = Http(server.start())
    try:
        status, me = http("api/me")
        assert me["open"] and me["user"] == "anonymous" and me["role"] == "operator", me
        assert me["views"]["audit"] is not None  # the open page is no engineer
        assert http("api/arm", {}) == (200, {"ok": True, "message": "arm done"})
        assert cell.audit == [("anonymous", "arm", {}, "accepted", "arm done")]
        assert http("api/login", {"username": "ops", "password": "ops-password"})[0] == 409
        # The first account closes the open page at once.
        AccountStore(accounts.path, hasher=CHEAP).add("ops", "operator", "ops-password")
        assert http("api/arm", {})[0] == 401
    finally:
        server.stop()


def make_certificate(directory) -> tuple[str, str]:
    openssl = shutil.which("openssl")
    assert openssl, "openssl (Debian's openssl package) makes the test's certificate"
    cert, key = str(directory / "cert.pem"), str(directory / "key.pem")
    subprocess.run([openssl, "req", "-x509", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1",
                    "-nodes", "-keyout", key, "-out", cert, "-days", "2", "-subj", "/CN=localhost",
                    "-addext", "subjectAltName=DNS:localhost,IP:127.0.0.1"],
                   check=True, capture_output=True, timeout=60)
    return cert, key


def test_tls_both_or_neither_and_a_secure_cookie(tmp_path):
    cert, key = make_certificate(tmp_path)
    assert tls_context("", "") is None
    with pytest.raises(PageRefused, match="tls_certificate given without tls_key"):
        tls_context(cert, "")
    with pytest.raises(PageRefused, match="cannot serve TLS"):
        tls_context(cert, str(tmp_path / "missing.pem"))
    accounts = AccountStore(str(tmp_path / "accounts.json"), hasher=CHEAP)
    accounts.add("ops", "operator", "ops-password")
    cell = FakeCell()
    server = PageServer("127.0.0.1", 0, cell.submit, lambda: "", accounts, tls=tls_context(cert, key))
    url = server.start()
    try:
        assert url.startswith("https://127.0.0.1:")
        client = ssl.create_default_context(cafile=cert)
        http = Http(url, client)
        assert login(http, "ops")[0] == 200
        assert "Secure" in http.set_cookie and "HttpOnly" in http.set_cookie, http.set_cookie
        origin = url.rstrip("/")
        assert http("api/arm", {}, Origin=origin) == (200, {"ok": True, "message": "arm done"})
        # The page's origin is https now: the same host over http is another site.
        assert http("api/arm", {}, Origin=origin.replace("https", "http"))[0] == 403
        with pytest.raises((urllib.error.URLError, ConnectionError)):  # plain http to the TLS port: no page
            urllib.request.urlopen(url.replace("https", "http") + "api/me", timeout=10).read()
    finally:
        server.stop()


def test_the_jobs_view_reads_a_real_records_database(tmp_path):
    """Jobs, one job's blows (JSON and CSV) and the audit trail, from a SQLite file the
    records' own writer made (hammer_control.records.records_store)."""
    import csv
    import io
    import time

    from hammer_control.records.records_store import AuditWrite, BlowRow, JobRow, RecordsWriter
    from hammer_msgs_py.adapters import BlowReport
    from hammer_msgs_py.records_messages import AuditEntry, JobEvent, new_job_id

    url = f"sqlite:///{tmp_path / 'records.db'}"
    writer = RecordsWriter(url)
    writer.start()
    job_id, now = new_job_id(), time.time()
    started = JobEvent(job_id, "started", now, "single", {"energy_j": 12000.0}, "P-7", "C45", 0.18, None)
    writer.put(JobRow(started))
    blows = [BlowReport(i, now + i, 12000.0, 11800.0 + i, 0.48, 5.5, 0.18 - 0.004 * (i + 1)) for i in range(2)]
    for blow in blows:
        writer.put(BlowRow(job_id, blow, now + blow.blow_index))
    writer.put(JobRow(started.ended(now + 3.0, "completed", "")))
    writer.put(AuditWrite(AuditEntry(now, "hmi:ops", "strike", {}, "accepted", "started single"), job_id))
    assert writer.wait_idle(30.0), writer.status()
    writer.close()

    accounts = AccountStore(str(tmp_path / "accounts.json"), hasher=CHEAP)
    accounts.add("vic", "viewer", "vic-password")
    accounts.add("eng", "engineer", "eng-password")
    server = PageServer("127.0.0.1", 0, FakeCell().submit, lambda: "", accounts, records_url=url)
    http = Http(server.start())
    try:
        login(http, "vic")
        status, answer = http("api/jobs")
        assert status == 200 and [j["job_id"] for j in answer["jobs"]] == [job_id], answer
        assert answer["jobs"][0]["blow_count"] == 2 and answer["jobs"][0]["outcome"] == "completed"
        status, answer = http(f"api/jobs/{job_id}")
        assert status == 200 and [b["delivered_energy_j"] for b in answer["job"]["blows"]] == [11800.0, 11801.0]
        status, text = http(f"api/jobs/{job_id}.csv")
        rows = list(csv.DictReader(io.StringIO(text)))
        assert status == 200 and [float(r["delivered_energy_j"]) for r in rows] == [11800.0, 11801.0], text
        assert [int(r["blow_index"]) for r in rows] == [0, 1]
        assert http("api/jobs/" + "0" * 32) == (404, {"ok": False, "message": f"no job {'0' * 32} in the records"})
        assert http("api/audit")[0] == 403  # the viewer's refusal; the engineer's trail:
        login(http, "eng")
        status, answer = http("api/audit")
        assert status == 200 and [(e["source"], e["command"]) for e in answer["entries"]] == [("hmi:ops", "strike")]
    finally:
        server.stop()
