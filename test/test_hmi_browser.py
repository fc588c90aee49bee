"""The operator's page in a real browser against `cell --realtime` (its hmi child process).

Headless Chromium through Selenium, as an operator would use the page: it loads, the plots
follow the ram, bad input is refused with the planner's own reason and changes nothing,
arm, 12 kJ, strike, the blow in the log (and in the CSV download), estop. The test's own
ROS node (CellClient) checks each step against the cell itself. The page's redraw rate and
how far its view is behind the cell are measured in the page and checked at their median
here; their worst case under load is a benchmark (bench/bench_hmi.py, `make bench`).

HAMMER_HMI_SCREENSHOTS=DIR (`make hmi-screenshots`: docs/img) keeps the screenshots there.
"""
from __future__ import annotations

import csv
import io
import os
import time
import urllib.request
from pathlib import Path

import pytest

import browser
from hammer_control.hmi.cell_client import CellClient
from hammer_control.hmi.page_model import PLANNER_READ
from hammer_msgs_py import Nodes
from hammer_msgs_py.adapters import BlowReport

pytestmark = pytest.mark.skipif(browser.missing() is not None, reason=str(browser.missing()))

CELL_NODES = (Nodes.PLANT_SIM, Nodes.SENSOR_DRIVER, Nodes.CONTROLLER, Nodes.PLANNER, Nodes.HMI)
ENERGY_J = 12000.0
# The targets of the issue, checked here at the median of the run (worst case: bench_hmi).
MIN_REDRAW_HZ = 10.0
MAX_VIEW_LAG_S = 0.5


def spin(client: CellClient):
    return lambda seconds: client.wait(lambda: False, seconds)


def page_url(client: CellClient) -> str:
    """The hmi's URL as its /diagnostics reports it (the test asks for any free port)."""
    assert client.wait(lambda: client.counters(Nodes.HMI).get("url"), 60.0), list(client.diagnostics)
    return client.counters(Nodes.HMI)["url"]


def wait_until_up(client: CellClient) -> None:
    """Every node reports, and start-up is over (see test_cell_realtime.wait_until_up)."""
    assert client.wait(lambda: all(n in client.diagnostics for n in CELL_NODES), 60.0), \
        list(client.diagnostics)
    client.wait(lambda: False, 2.0)


class Page:
    """The operator's page in the browser, driven by its buttons and fields."""

    def __init__(self, driver, client: CellClient) -> None:
        self.driver, self.client = driver, client

    def js(self, script: str):
        return self.driver.execute_script(script)

    def text(self, element_id: str) -> str:
        from selenium.webdriver.common.by import By

        return self.driver.find_element(By.ID, element_id).text

    def wait(self, predicate, timeout_s: float = 10.0):
        return browser.wait_for(predicate, timeout_s, spin=spin(self.client))

    def press(self, button_id: str, timeout_s: float = 15.0) -> str:
        """Click a button; the answer the page shows for it."""
        from selenium.webdriver.common.by import By

        seq = self.js("return Number(document.getElementById('reply').dataset.seq || 0)")
        self.driver.find_element(By.ID, button_id).click()
        assert self.wait(lambda: self.js(
            "return Number(document.getElementById('reply').dataset.seq || 0)") > seq, timeout_s), \
            f"no answer shown for {button_id}"
        return self.text("reply")

    def fill(self, **fields: str) -> None:
        from selenium.webdriver.common.by import By
        from selenium.webdriver.support.ui import Select

        for name, text in fields.items():
            element = self.driver.find_element(By.ID, f"field-{name}")
            if element.tag_name == "select":
                Select(element).select_by_value(text)
            else:
                element.clear()
                element.send_keys(text)

    def blows(self) -> list[dict[str, float]]:
        """The blow log's rows as the page holds them (newest first), by contract label."""
        return self.js("""return [...document.querySelectorAll('#blows tr.blow')].map(tr =>
            Object.fromEntries([...tr.cells].filter(td => !td.dataset.derived)
                               .map(td => [td.dataset.label, Number(td.dataset.value)])));""")

    def screenshot(self, directory: Path, name: str) -> Path:
        """The whole page as a PNG (the window grown to the page's height for it)."""
        directory.mkdir(parents=True, exist_ok=True)
        path = directory / name
        width, height = self.driver.get_window_size().values()
        inner = self.js("return window.innerHeight")
        self.driver.set_window_size(width, height - inner + self.js("return document.body.scrollHeight"))
        try:
            self.driver.save_screenshot(str(path))
        finally:
            self.driver.set_window_size(width, height)
        return path


def too_fast_per_min(energy_j: float) -> float:
    """A continuous rate the planner's rate check refuses at ``energy_j`` on its defaults: a
    tenth above the fastest it accepts (its own function says which)."""
    from hammer_control.lab.blows import PLANNER_DEFAULTS
    from hammer_control.planner.energy_model import EnergyModelParams
    from hammer_control.planner.settings import fastest_rate_per_min, planner_config

    config = planner_config(PLANNER_DEFAULTS, EnergyModelParams())
    return 1.1 * fastest_rate_per_min(config, energy_j, PLANNER_DEFAULTS["workpiece_height_m"])


def refused_alike(page: Page, client: CellClient, before: dict, **fields: str) -> str:
    """Submit ``fields`` from the page: refused with the reason the planner gives for the
    same values set directly, and nothing of the planner's changed."""
    page.fill(**fields)
    shown = page.press("apply")
    assert shown.startswith("planner: failed: refused"), shown
    from hammer_control.hmi.page_model import planner_request

    ok, reason = client.set_planner(**planner_request(fields))
    assert not ok and reason and reason in shown, (shown, reason)
    assert client.planner_parameters(PLANNER_READ) == before
    return shown


@pytest.mark.slow
def test_operator_page_drives_the_realtime_cell(processes, client, tmp_path):
    shots = Path(os.environ.get("HAMMER_HMI_SCREENSHOTS", tmp_path))
    # The cell's defaults, but any free port for the page (another cell may hold 8080), and
    # no accounts file: the open page, whatever accounts this machine's user has made.
    processes.ros2_run("hammer_control", "cell", "--realtime", "--ros-args", "-p", "port:=0",
                       "-p", f"accounts_file:={tmp_path / 'no-accounts.json'}")
    url = page_url(client)
    wait_until_up(client)
    with browser.chromium() as driver:
        page = Page(driver, client)
        driver.get(url)
        loaded_ms = page.js("return Date.now()")
        # Live: the newest sample on screen keeps moving on, and every node is listed.
        first = page.wait(lambda: page.js("return hmiView().newest_s"), 20.0)
        assert first, "no sample drawn"
        assert page.wait(lambda: page.js("return hmiView().newest_s") > first + 0.5, 10.0)
        listed = page.wait(lambda: set(page.js(
            "return [...document.querySelectorAll('#diagnostics tr[data-node]')].map(r => r.dataset.node)"))
            >= set(CELL_NODES), 10.0)
        assert listed, page.text("diagnostics")
        assert "not a safety device" in page.text("estop-notice")
        assert page.text("safety") == "DISARMED"

        # Bad input: the planner's reason, and nothing changes.
        before = client.planner_parameters(PLANNER_READ)
        assert before["program"] == "single" and before["energy_j"] == ENERGY_J, before
        refused_alike(page, client, before, energy_j="twelve")
        refused_alike(page, client, before, energy_j="200000")  # above the contract's 100 kJ
        shown = refused_alike(page, client, before, program="continuous", energy_j="12000",
                              blow_rate_per_min=f"{too_fast_per_min(ENERGY_J):.1f}")
        assert "blows/min" in shown, shown
        page.fill(program="single", energy_j="12000", blow_rate_per_min=str(before["blow_rate_per_min"]))
        assert page.press("apply").startswith("planner: ok"), page.text("reply")
        assert client.planner_parameter("energy_j") == ENERGY_J

        # Arm and strike from the page; the blow shows in its log with its energy.
        # As an operator would: press Arm again while the controller has no fresh state yet
        # (a loaded machine's start-up; the controller refuses with that reason).
        answer = page.press("arm")
        for _ in range(5):
            if "no fresh state" not in answer:
                break
            client.wait(lambda: False, 1.0)
            answer = page.press("arm")
        assert answer == "arm: ok: armed", answer
        assert page.wait(lambda: page.text("safety") == "ARMED", 5.0), page.text("safety")
        assert client.wait(lambda: client.counters(Nodes.PLANNER).get("controller") == "armed", 10.0)
        assert page.press("strike") == "strike: ok: started single"
        assert client.wait(lambda: len(client.blows) == 1, 20.0), client.diagnostics.get(Nodes.PLANNER)
        blow = client.blows[0]
        rows = page.wait(lambda: page.blows(), 5.0)
        assert rows == [dict(zip(BlowReport.labels(), blow.values()))]
        assert rows[0]["requested_energy_j"] == ENERGY_J
        # A blow on the billet (its accuracy is test_cell_realtime's: within 5-10 %).
        assert rows[0]["delivered_energy_j"] > 0.5 * ENERGY_J
        assert rows[0]["workpiece_height_m"] < before["workpiece_height_m"]
        # The plot followed the ram from the top stop down to the billet (180 mm) and back.
        view = page.js("return hmiView()")
        assert view["ram_max_m"] > 0.9 and view["ram_min_m"] < blow.workpiece_height_m + 0.05, view
        assert page.wait(lambda: "workpiece" in page.text("progress-text"), 5.0)
        page.wait(lambda: page.js("return hmiView().ram_last_m") > 0.9, 5.0)  # back up: the whole blow in view
        page.screenshot(shots, "hmi.png")

        # The CSV download holds the same blow, every contract label.
        with urllib.request.urlopen(url + "blows.csv", timeout=10) as response:
            table = list(csv.DictReader(io.StringIO(response.read().decode())))
        assert [{k: float(v) for k, v in r.items()} for r in table] == rows

        # The view kept up while the ram moved: measured in the page, from load to now.
        figures = page.js(f"return hmiMeasure({loaded_ms + 2000})")
        print(f"page: {figures}")
        assert figures["redraw_hz"] >= MIN_REDRAW_HZ, figures
        assert figures["lag_p50_s"] <= MAX_VIEW_LAG_S, figures

        # Estop: the state changes on the page and in the controller.
        assert page.press("estop").startswith("estop: ok")
        assert page.wait(lambda: page.text("safety") == "ESTOP latched", 5.0), page.text("safety")
        assert client.wait(lambda: client.counters(Nodes.CONTROLLER).get("safety") == "estop", 5.0), \
            client.counters(Nodes.CONTROLLER)
        assert page.press("arm").startswith("arm: failed")  # latched until reset
        page.screenshot(shots, "hmi-estop.png")
    assert processes.dead() == []
