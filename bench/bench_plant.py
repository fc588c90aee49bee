"""Plant benchmarks: the model alone, and the plant_sim node in lockstep.

plant_realtime_factor: simulated time / wall time of HammerPlant.step at 250 Hz, default
fidelity, one thread (one core), over continuous full-stroke blow cycles (strike, impact,
return: the costliest duty, since impacts take fine substeps). Best of seven 8 s runs, so that
other load on a shared machine is discounted; plant_realtime_factor_cpu is the same with
this process's CPU time instead of wall time.
"""
from __future__ import annotations

import os
import time


def _forging_duty_factor(rate_hz: float, simulated_s: float) -> tuple[float, int]:
    from hammer_plant import scenarios as sc
    from hammer_plant.model import HammerPlant

    plant = HammerPlant(seed=0)
    plant.reset(ram_height_m=1.0, workpiece_height_m=0.18, servo_position_m=-0.03)
    dt = 1.0 / rate_hz
    wall = 0.0
    cpu = 0.0
    simulated = 0.0
    blows = 0
    while simulated < simulated_s:
        t_before = plant.time_s
        start, start_cpu = time.perf_counter(), time.process_time()
        sc.blow_cycle(plant, dt_s=dt)
        wall += time.perf_counter() - start
        cpu += time.process_time() - start_cpu
        simulated += plant.time_s - t_before
        if plant.truth.workpiece_height_m < 0.06:  # keep forging: a fresh billet
            blows += plant.truth.blow_count
            plant.reset(ram_height_m=1.0, workpiece_height_m=0.18, servo_position_m=-0.03)
    return simulated / wall, blows + plant.truth.blow_count, simulated / max(cpu, 1e-9)


def _hold_factor(rate_hz: float, simulated_s: float) -> float:
    from hammer_plant.model import HammerPlant

    plant = HammerPlant(seed=0)
    plant.reset(ram_height_m=0.3, workpiece_height_m=0.18, servo_position_m=0.0)
    dt = 1.0 / rate_hz
    n = int(simulated_s * rate_hz)
    start = time.perf_counter()
    for i in range(n):
        plant.step(2.0 if (i // 50) % 2 else -2.0, dt)
    return n * dt / (time.perf_counter() - start)


def _node_lockstep_factor(samples: int = 2500) -> float:
    """plant_sim in lockstep with the cheapest possible partner: a raw subscription that
    answers each A/D frame with the same serialized command, spun by the executor's own
    loop, as the cell spins (no Python loop around spin_once)."""
    import os

    import rclpy
    from rclpy.node import Node
    from rclpy.serialization import serialize_message
    from rclpy.task import Future
    from std_msgs.msg import Float64, Float64MultiArray

    from hammer_msgs_py.names import Topics
    from hammer_msgs_py.qos import SAMPLE_QOS
    from hammer_msgs_py.runtime import make_executor
    from hammer_plant.plant_node import PlantSimNode

    context = rclpy.Context()
    rclpy.init(context=context, domain_id=int(os.environ.get("ROS_DOMAIN_ID", "77")))
    try:
        plant = PlantSimNode(context=context)
        echo = Node("bench_echo", context=context)
        pub = echo.create_publisher(Float64, Topics.VALVE_COMMAND, SAMPLE_QOS)
        command = serialize_message(Float64(data=-5.0))
        count = [0]
        warm, done = Future(), Future()
        marks = {}

        def on_adc(_raw):
            count[0] += 1
            if count[0] == 10:
                marks["t0"], marks["wall0"] = plant.plant.time_s, time.perf_counter()
                warm.set_result(True)
            elif count[0] == samples + 10:
                marks["t1"], marks["wall1"] = plant.plant.time_s, time.perf_counter()
                done.set_result(True)
                return
            pub.publish(command)

        echo.create_subscription(Float64MultiArray, Topics.ADC, on_adc, SAMPLE_QOS, raw=True)
        executor = make_executor(context)
        executor.add_node(plant)
        executor.add_node(echo)
        executor.spin_until_future_complete(warm, timeout_sec=60.0)
        executor.spin_until_future_complete(done, timeout_sec=120.0)
        factor = (marks["t1"] - marks["t0"]) / (marks["wall1"] - marks["wall0"])
        plant.close()
        executor.shutdown()
        plant.destroy_node()
        echo.destroy_node()
        return factor
    finally:
        rclpy.try_shutdown(context=context)


def bench_plant() -> dict:
    runs = [_forging_duty_factor(250.0, 8.0) for _ in range(7)]
    factor = max(r[0] for r in runs)
    factor_cpu = max(r[2] for r in runs)
    factor_1khz = _forging_duty_factor(1000.0, 10.0)[0]
    hold = _hold_factor(250.0, 20.0)
    node = _node_lockstep_factor()
    return {
        "plant_realtime_factor": round(factor, 1),
        "plant_realtime_factor_cpu": round(factor_cpu, 1),
        "plant_realtime_factor_1khz": round(factor_1khz, 1),
        "plant_realtime_factor_slow_motion": round(hold, 1),
        "plant_blows_per_benchmark_run": runs[0][1],
        "plant_node_lockstep_realtime_factor": round(node, 1),
    }


if __name__ == "__main__":
    import json
    print(json.dumps(bench_plant(), indent=2))
