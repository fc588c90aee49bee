"""The operator's page keeps up with `cell --realtime` striking continuously.

Starts the cell as a user would (`cell --realtime`: the hmi as its child process; any free
port for the page), arms it, runs the planner's continuous program at 12 kJ and the fastest
accepted rate, and watches the page in headless Chromium for HAMMER_BENCH_HMI_S (30 s).
The page measures itself (hmi.js, hmiMeasure): each redraw of the plots, and at every
animation frame how far the view is behind the cell (now minus the wall-clock stamp of
the newest sample drawn; browser and cell share the machine's clock). Targets: at least
10 redraws in every second, the view never more than 0.5 s behind. Beside them: the
browser's own frame rate in the same run (the most the page could redraw) and the
node's push rate (the most often new samples arrive), and the controller's longest
state gap and watchdog trips while the page was watched (the page must not starve the
control loop).
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

from procs import stop_all

ROOT = Path(__file__).resolve().parents[1]
SRC = [ROOT / "src" / p for p in ("hammer_msgs_py", "hammer_plant", "hammer_sensors", "hammer_control")]
WATCH_S = float(os.environ.get("HAMMER_BENCH_HMI_S", "30"))
WARMUP_S = 3.0
ENERGY_J = 12000.0
MIN_REDRAW_HZ = 10.0
MAX_VIEW_LAG_S = 0.5


def bench_hmi() -> dict:
    for path in (*SRC, ROOT / "test"):
        sys.path.insert(0, str(path))
    import rclpy

    import browser
    from hammer_control.cell.client import CellClient
    from hammer_control.planner.energy_model import EnergyModelParams
    from hammer_control.planner.settings import fastest_rate_per_min, planner_config
    from hammer_msgs_py import Nodes, Services
    from hammer_msgs_py.params_hmi import HMI_PARAMS
    from hammer_msgs_py.params_planner import PLANNER_PARAMS
    from hammer_msgs_py.runtime import make_executor

    if browser.missing():
        raise RuntimeError(browser.missing())
    defaults = {p.name: p.default for p in PLANNER_PARAMS}
    push_hz = 1.0 / next(p.default for p in HMI_PARAMS if p.name == "push_period_s")
    rate = fastest_rate_per_min(planner_config(defaults, EnergyModelParams()), ENERGY_J,
                                defaults["workpiece_height_m"])
    domain = 100 + (os.getpid() + 31) % 100  # a domain of its own, away from the tests' 10-99
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(map(str, SRC)), ROS_DOMAIN_ID=str(domain),
               ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    env.pop("HAMMER_RT_PRIORITY", None)
    env.pop("HAMMER_CPU_AFFINITY", None)
    cell = subprocess.Popen([sys.executable, "-m", "hammer_control.cell.main", "--realtime",
                             "--ros-args", "-p", "port:=0"], env=env, stdout=subprocess.DEVNULL)
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain)
    executor = make_executor(context)
    node = rclpy.create_node("bench_hmi", context=context)
    executor.add_node(node)
    try:
        client = CellClient(node, executor)
        nodes = (Nodes.PLANT_SIM, Nodes.SENSOR_DRIVER, Nodes.CONTROLLER, Nodes.PLANNER, Nodes.HMI)
        if not client.wait(lambda: all(n in client.diagnostics for n in nodes)
                           and client.counters(Nodes.HMI).get("url"), 60.0):
            raise RuntimeError(f"the cell did not come up: {sorted(client.diagnostics)}")
        url = client.counters(Nodes.HMI)["url"]
        client.wait(lambda: False, 2.0)
        with browser.chromium() as driver:
            driver.get(url)
            ok, message = client.arm(timeout_s=60.0)
            if not ok:
                raise RuntimeError(f"arm refused: {message}")
            ok, message = client.set_planner(program="continuous", energy_j=ENERGY_J, blow_rate_per_min=rate)
            if not ok:
                raise RuntimeError(f"planner refused: {message}")
            ok, message = client.strike_when_ready()
            if not ok:
                raise RuntimeError(f"strike refused: {message}")
            client.wait(lambda: False, WARMUP_S)
            start_ms = driver.execute_script("return Date.now()")
            print(f"[bench] hmi: watching the page for {WATCH_S:.0f} s", flush=True)
            client.wait(lambda: False, WATCH_S)
            page = driver.execute_script(f"return hmiMeasure({start_ms})")
            controller = client.fresh_counters(Nodes.CONTROLLER)
        client.trigger(Services.STOP)
        frame_hz = page["lag_samples"] / page["seconds"]
        return {"hmi_page": {
            "watched_s": round(page["seconds"], 1), "blows": len(client.blows),
            "redraw_hz": round(page["redraw_hz"], 2),
            "redraw_hz_slowest_second": page["redraw_hz_slowest_second"],
            "browser_frame_hz": round(frame_hz, 2), "push_hz": push_hz,
            "view_lag_p50_s": round(page["lag_p50_s"], 4), "view_lag_p99_s": round(page["lag_p99_s"], 4),
            "view_lag_max_s": round(page["lag_max_s"], 4),
            "redraw_target_met": page["redraw_hz_slowest_second"] >= MIN_REDRAW_HZ,
            "lag_target_met": page["lag_max_s"] <= MAX_VIEW_LAG_S,
            "controller_watchdog_trips": int(controller.get("watchdog_trips", -1)),
            "controller_max_state_gap_ms": float(controller.get("max_state_gap_ms", "nan")),
            "controller_armed_at_end": controller.get("safety") == "armed",
        }}
    finally:
        executor.remove_node(node)
        node.destroy_node()
        executor.shutdown()
        rclpy.try_shutdown(context=context)
        stop_all([cell])


if __name__ == "__main__":
    print(json.dumps(bench_hmi(), indent=2))
