"""Who may drive the hammer, in a real browser against one `cell --realtime` for the module.

Accounts made with the installed ``hmi_accounts`` (a viewer, an operator, an engineer and one
to lock), the cell started on them and on a records database of its own; headless Chromium
(test/browser.py) as each user. Without a session every command is refused; the viewer's
ARM is refused by the server with the reason (the page shows it; its button is disabled)
and the viewer's ESTOP works; the operator arms and strikes and the job with its blow is in
the Jobs view (and its CSV); the engineer sets a controller parameter and reads the page's
commands in the audit trail;
wrong passwords lock an account. The test's own ROS node (CellClient) checks the cell.
"""
from __future__ import annotations

import csv
import io
import json
import os
import subprocess
import urllib.error
import urllib.request
from pathlib import Path
from types import SimpleNamespace

import pytest

import browser
from hammer_control.hmi.accounts import MAX_FAILED_LOGINS
from hammer_control.hmi.server import COMMANDS
from hammer_control.hmi.sessions import COOKIE_NAME
from hammer_msgs_py import Nodes, Services
from installed import Processes, executable_path, install_env
from test_hmi_browser import Page, page_url, wait_until_up

pytestmark = pytest.mark.skipif(browser.missing() is not None, reason=str(browser.missing()))

USERS = {"vic": "viewer", "ops": "operator", "eng": "engineer", "locky": "operator"}


def password(user: str) -> str:
    return f"{user}-secret-1"


@pytest.fixture(scope="module")
def cell(tmp_path_factory):
    """One realtime cell with accounts and its own records database, a test node and a
    browser, for every test of the module."""
    import rclpy

    from hammer_control.hmi.cell_client import CellClient
    from hammer_msgs_py.runtime import close_nodes, make_executor

    base = tmp_path_factory.mktemp("hmi-accounts")
    accounts = base / "accounts.json"
    for user, role in USERS.items():
        made = subprocess.run([executable_path("hammer_control", "hmi_accounts"), "--accounts-file", str(accounts),
                               "add", user, "--role", role, "--password-stdin"], input=password(user) + "\n",
                              env=install_env(), capture_output=True, text=True, timeout=120)
        assert made.returncode == 0, made
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=int(os.environ["ROS_DOMAIN_ID"]))
    executor = make_executor(context, os.environ.get("HAMMER_TEST_EXECUTOR", "events"))
    node = rclpy.create_node("accounts_test_client", context=context)
    executor.add_node(node)
    client = CellClient(node, executor)
    processes = Processes(base)
    try:
        processes.ros2_run("hammer_control", "cell", "--realtime", "--ros-args", "-p", "port:=0",
                           "-p", f"accounts_file:={accounts}",
                           env={"HAMMER_RECORDS_URL": f"sqlite:///{base / 'records.db'}"})
        url = page_url(client)
        wait_until_up(client)
        assert client.wait(lambda: Nodes.RECORDS in client.diagnostics, 30.0), list(client.diagnostics)
        with browser.chromium() as driver:
            yield SimpleNamespace(client=client, url=url, driver=driver, page=Page(driver, client),
                                  processes=processes, shots=Path(os.environ.get("HAMMER_HMI_SCREENSHOTS", base)))
        assert processes.dead() == []
    finally:
        processes.stop()
        print(processes.logs())
        close_nodes(executor, executor.get_nodes())
        executor.shutdown()
        rclpy.try_shutdown(context=context)


def fresh(cell) -> Page:
    """The page as a new visitor sees it: no cookie, the log-in screen."""
    page = cell.page
    cell.driver.delete_all_cookies()
    cell.driver.get(cell.url)
    assert page.wait(lambda: page.js("return !document.getElementById('login').hidden"), 20.0)
    return page


def log_in(page: Page, user: str, secret: str) -> str:
    """Type a log-in and send it; the answer the log-in screen shows ("" once logged in)."""
    from selenium.webdriver.common.by import By

    seq = page.js("return Number(document.getElementById('login-reply').dataset.seq || 0)")
    for element_id, text in (("login-user", user), ("login-password", secret)):
        element = page.driver.find_element(By.ID, element_id)
        element.clear()
        element.send_keys(text)
    page.driver.find_element(By.ID, "login-submit").click()
    assert page.wait(lambda: page.js(
        "return Number(document.getElementById('login-reply').dataset.seq || 0)") > seq, 60.0), "no answer"
    return page.text("login-reply").strip()


def logged_in(cell, user: str) -> Page:
    page = fresh(cell)
    assert log_in(page, user, password(user)) == ""
    assert page.wait(lambda: page.text("access") == f"{user} ({USERS[user]})", 30.0), page.text("access")
    return page


def command_answer(page: Page, command: str) -> dict:
    """What the page shows when it sends ``command`` itself (as its button would)."""
    seq = page.js("return Number(document.getElementById('reply').dataset.seq || 0)")
    page.js(f"hmiCommand('{command}')")
    assert page.wait(lambda: page.js("return Number(document.getElementById('reply').dataset.seq || 0)") > seq, 30.0)
    return page.js("const r = document.getElementById('reply'); return {text: r.textContent, status: r.dataset.status}")


def http(cell, path: str, body: dict | None = None, session: str | None = None) -> tuple[int, str]:
    """A request as the page would send it, with ``session``'s cookie (or none)."""
    headers = {"Content-Type": "application/json", "Origin": cell.url.rstrip("/")}
    if session:
        headers["Cookie"] = f"{COOKIE_NAME}={session}"
    request = urllib.request.Request(cell.url + path, headers=headers, method="GET" if body is None else "POST",
                                     data=None if body is None else json.dumps(body).encode())
    try:
        with urllib.request.urlopen(request, timeout=30) as response:
            return response.status, response.read().decode()
    except urllib.error.HTTPError as err:
        return err.code, err.read().decode()


def refreshed_until(page: Page, view: str, found, timeout_s: float = 90.0):
    """Press the ``view``'s Refresh (jobs, audit) again each time its last answer is shown,
    until ``found()`` gives something (its value), or ``timeout_s`` (None). The first read
    of the records loads SQLAlchemy in the hmi: seconds on a busy machine."""
    from selenium.webdriver.common.by import By

    shown = {"seq": None}

    def attempt():
        seq = page.js(f"return Number(document.getElementById('{view}-status').dataset.seq || 0)")
        if seq == shown["seq"]:
            return None  # the last refresh not answered yet
        value = found()
        if not value:
            shown["seq"] = seq
            page.driver.find_element(By.ID, f"{view}-refresh").click()
        return value

    return page.wait(attempt, timeout_s)


def click_again_if_redrawn(page: Page, selector: str) -> bool:
    """Click the element ``selector`` finds; False when the page drew it anew between the
    finding and the click (a refresh's answer came), as a person clicks again."""
    from selenium.common.exceptions import StaleElementReferenceException
    from selenium.webdriver.common.by import By

    try:
        page.driver.find_element(By.CSS_SELECTOR, selector).click()
    except StaleElementReferenceException:
        return False
    return True


def session_of(cell) -> str:
    return cell.driver.get_cookie(COOKIE_NAME)["value"]


@pytest.mark.slow
def test_without_a_session_every_command_is_refused(cell):
    for command in COMMANDS:
        status, text = http(cell, f"api/{command}", {})
        assert status == 401 and "log in first" in text, (command, status, text)
    assert http(cell, "api/jobs")[0] == 401 and http(cell, "api/audit")[0] == 401
    assert http(cell, "api/arm", {}, session="a-forged-session-token-0123456789abcdef")[0] == 401
    page = fresh(cell)
    answer = command_answer(page, "arm")  # the page's own request, without a log-in
    assert answer["status"] == "401" and "log in first" in answer["text"], answer
    assert cell.client.counters(Nodes.CONTROLLER).get("safety") != "armed"
    page.screenshot(cell.shots, "hmi-login.png")


@pytest.mark.slow
def test_a_viewer_watches_and_may_estop_but_the_server_refuses_its_arm(cell):
    page = logged_in(cell, "vic")
    reason = "refused: arm needs the operator role or above; vic is a viewer"
    arm_button = "const b = document.getElementById('arm'); return [b.disabled, b.title]"
    assert page.wait(lambda: page.js(arm_button) == [True, reason], 30.0), page.js(arm_button)
    assert page.js("return document.getElementById('estop').disabled") is False
    first = page.wait(lambda: page.js("return hmiView().newest_s"), 20.0)  # watching: the plots move
    assert first and page.wait(lambda: page.js("return hmiView().newest_s") > first + 0.5, 30.0)
    answer = command_answer(page, "arm")  # past the disabled button: the server refuses
    assert answer == {"text": f"arm: failed: {reason}", "status": "403"}, answer
    page.screenshot(cell.shots, "hmi-viewer.png")
    status, _ = http(cell, "api/strike", {}, session=session_of(cell))
    assert status == 403
    assert cell.client.counters(Nodes.CONTROLLER).get("safety") != "armed"
    assert page.press("estop").startswith("estop: ok")
    assert cell.client.wait(lambda: cell.client.counters(Nodes.CONTROLLER).get("safety") == "estop", 30.0)
    assert cell.client.trigger(Services.RESET)[0]  # the next test starts from a reset cell


@pytest.mark.slow
def test_an_operator_arms_strikes_and_the_job_and_its_blow_are_in_the_jobs_view(cell):
    from selenium.webdriver.common.by import By

    client = cell.client
    page = logged_in(cell, "ops")
    answer = page.press("arm")
    # As an operator would: press again while the controller refuses for its state's age
    # (no fresh state yet after the reset, or stamps late on a machine short of CPU).
    for _ in range(30):
        if not any(word in answer for word in ("no fresh state", "behind", "clocks disagree")):
            break
        client.wait(lambda: False, 1.0)
        answer = page.press("arm")
    assert answer == "arm: ok: armed", answer
    assert client.wait(lambda: client.counters(Nodes.PLANNER).get("controller") == "armed", 30.0)
    blows_before = len(client.blows)
    assert page.press("strike") == "strike: ok: started single"
    assert client.wait(lambda: len(client.blows) == blows_before + 1, 30.0), client.diagnostics.get(Nodes.PLANNER)
    blow = client.blows[-1]

    # The Jobs view: the newest job has the blow (the records node writes it as it comes).
    page.driver.find_element(By.ID, "tab-jobs").click()

    job_id = refreshed_until(page, "jobs", lambda: page.js("""const r = document.querySelector('#jobs tbody tr.job');
        const n = r && r.querySelector('td[data-label=blow_count]');
        return r && n && n.textContent === '1' ? r.dataset.jobId : null;"""))
    assert job_id, page.text("jobs-status")
    assert page.wait(lambda: click_again_if_redrawn(page, f"#jobs tr[data-job-id='{job_id}']"), 30.0)
    assert page.wait(lambda: page.js("return document.querySelectorAll('#job-blows tr.job-blow').length") == 1, 30.0)
    assert page.js("return document.querySelector('#plot-job canvas') !== null")
    assert page.js("return document.getElementById('job-csv').getAttribute('href')") == f"/api/jobs/{job_id}.csv"
    page.screenshot(cell.shots, "hmi-jobs.png")
    # The same blow, exactly, in the job's JSON and CSV exports.
    status, text = http(cell, f"api/jobs/{job_id}", session=session_of(cell))
    recorded = json.loads(text)["job"]["blows"]
    assert status == 200 and len(recorded) == 1, text
    assert recorded[0]["delivered_energy_j"] == blow.delivered_energy_j
    assert recorded[0]["requested_energy_j"] == blow.requested_energy_j
    status, text = http(cell, f"api/jobs/{job_id}.csv", session=session_of(cell))
    rows = list(csv.DictReader(io.StringIO(text)))
    assert status == 200 and float(rows[0]["delivered_energy_j"]) == blow.delivered_energy_j, text
    assert client.set_armed(False)[0]


@pytest.mark.slow
def test_the_engineer_reads_the_pages_commands_with_their_users_in_the_audit_trail(cell):
    from selenium.webdriver.common.by import By

    page = logged_in(cell, "eng")
    # The engineer's own form: a controller parameter, set through its parameter service.
    from selenium.webdriver.support.ui import Select

    # The form fills once the page has its configuration from the server (a moment after
    # the log-in on a busy machine): as a person, wait for the choices to be there.
    def offered(select_id: str, value: str) -> bool:
        return bool(page.js(f"return !!document.querySelector('#{select_id} option[value=\"{value}\"]')"))

    assert page.wait(lambda: offered("parameter-node", Nodes.CONTROLLER), 60.0)
    Select(page.driver.find_element(By.ID, "parameter-node")).select_by_value(Nodes.CONTROLLER)
    assert page.wait(lambda: offered("parameter-name", "clock_tolerance_s"), 60.0)
    Select(page.driver.find_element(By.ID, "parameter-name")).select_by_value("clock_tolerance_s")
    assert "range [" in page.text("parameter-help"), page.text("parameter-help")
    value = page.driver.find_element(By.ID, "parameter-value")
    value.send_keys("0.2")
    assert page.press("parameter-set") == "parameters: ok: controller: set clock_tolerance_s=0.2"
    value.clear()
    value.send_keys("-1")
    refused = page.press("parameter-set")
    assert refused.startswith("parameters: failed: controller: refused: clock_tolerance_s=-1.0"), refused
    page.driver.find_element(By.ID, "tab-audit").click()

    def rows():
        return page.js("""return [...document.querySelectorAll('#audit tbody tr')].map(tr =>
            Object.fromEntries([...tr.cells].map(td => [td.dataset.label, td.textContent])));""")

    wanted = {("hmi:vic", "arm", "refused"), ("hmi:vic", "estop", "accepted"), ("hmi:ops", "arm", "accepted"),
              ("hmi:ops", "strike", "accepted"), ("hmi:eng", "parameters", "accepted"),
              ("hmi:eng", "parameters", "refused")}
    seen = refreshed_until(page, "audit",
                           lambda: wanted <= {(r.get("source"), r.get("command"), r.get("result")) for r in rows()})
    assert seen, (wanted, rows())
    # Not the viewer's or the operator's to read.
    assert http(cell, "api/audit", session=session_of(cell))[0] == 200
    page = logged_in(cell, "ops")
    assert page.wait(lambda: page.js("return document.getElementById('tab-audit').disabled") is True, 30.0)
    set_title = "return document.getElementById('parameter-set').title"
    assert page.wait(lambda: page.js(set_title) == "refused: parameters needs the engineer role; ops is an operator",
                     30.0), page.js(set_title)
    assert http(cell, "api/audit", session=session_of(cell))[0] == 403


@pytest.mark.slow
def test_wrong_passwords_lock_the_account_and_the_page_says_until_when(cell):
    page = fresh(cell)
    for _ in range(MAX_FAILED_LOGINS - 1):
        assert log_in(page, "locky", "not-the-password") == "wrong user name or password"
    fifth = log_in(page, "locky", "not-the-password")
    assert "account 'locky' is now locked until" in fifth and "(300 s from now)" in fifth, fifth
    right = log_in(page, "locky", password("locky"))
    assert "account 'locky' is locked until" in right, right
    assert page.js("return !document.getElementById('login').hidden")
    assert cell.client.wait(lambda: int(cell.client.counters(Nodes.HMI).get("logins_locked", "0")) >= 2, 30.0)
