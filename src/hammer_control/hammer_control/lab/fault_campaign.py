"""Fault campaign through the ROS graph (``make faults``): every scenario's expected outcome
is written here, before it runs; each run measures the outcome and judges it, one progress
line per scenario, into results/latest/faults.json and the table of docs/RELIABILITY.md.

Signal faults (sensors, transport, hydraulics, the operator's actions) run in the lockstep
graph on simulated time, so they are deterministic; process faults (kill, restart, a second
writer) run with every node in its own process on the wall clock, as `ros2 run` starts them.
The fuzzer's counts come from ``hammer_control.lab.fuzz.run_fuzz`` where that module
exists, and the recorder's SIGKILL loss from ``recorder_sigkill_scenario`` below
(hammer_sensors.bag.crash_check).
"""
from __future__ import annotations

import argparse
import importlib
import os
import sys
import time
from pathlib import Path

from hammer_msgs_py.runtime import claim_free_domain
from hammer_sensors.bag.crash_check import sigkill_loss

from hammer_control.lab import faults_manipulator as manip
from hammer_control.lab import faults_processes as proc
from hammer_control.lab import faults_signals as sig
from hammer_control.lab.faults_core import (Scenario, campaign_summary, progress_line, run_scenario, table_markdown,
                                            update_doc, write_json)
from hammer_control.lab.results_dir import latest_results_dir

DEFAULT_RESULTS = Path("results")
DEFAULT_DOC = Path("docs/RELIABILITY.md")
FUZZ_SEED = 16
FUZZ_INPUTS = 10000

L, P = "lockstep", "processes"
SCENARIOS = (
    # sensors
    Scenario("ram_channel_frozen_mid_tracking", "sensors",
             "the driver flags the frozen ram channel after frozen_timeout_s (0.5 s) and withholds the state; "
             "the controller's watchdog trips: safe state within 600 ms of the freeze; the ram rises to the top "
             "stop and stays above 0.05 m meanwhile",
             "a sensor stuck at a plausible value is found by its missing noise, and the loop then fails safe",
             sig.ram_channel_frozen, L, True),
    Scenario("adc_spike_bursts", "sensors",
             "5 bursts/s of 3 samples at 2 V: the driver rejects the spikes and its ram estimate stays within "
             "its 15 mm burst bound (docs/SENSORS.md) of the truth; no watchdog trip, armed, ram above 0.05 m; "
             "the tracking error is measured and reported",
             "spikes on the A/D lines do not reach the ram estimate beyond the driver's bound, and do not stop the loop",
             sig.spike_bursts, L),
    Scenario("adc_frames_dropped_10pct", "sensors",
             "10 % of the A/D frames lost: no watchdog trip (it needs 5 in a row), armed, tracking error within "
             "the fault-free run's + 5 mm, 5-15 % of the frames dropped",
             "the loop rides through random frame loss without tripping or losing the track",
             sig.frames_dropped_10pct, L),
    Scenario("sensor_noise_x5", "sensors",
             "5 times the transducer noise: no watchdog trip, armed, tracking error within the fault-free + 5 mm",
             "the filter and the control law are not thrown by a noisier sensor",
             sig.noise_x5, L),
    Scenario("sensor_driver_killed", "sensors",
             "sensor_driver SIGKILLed while holding at 0.6 m: the controller's watchdog (100 ms here) trips, seen "
             "within 250 ms of the kill; the ram rises to the top stop; no other node exits; after a restart the "
             "cell re-arms",
             "a dead sensor process makes the state stale and the controller fails safe on its own",
             proc.sensor_driver_killed, P, True),
    # processes
    Scenario("controller_sigkill_mid_strike", "processes",
             "controller SIGKILLed while the ram strikes down: plant_sim's amplifier command timeout (0.2 s) drives "
             "the safe current within 300 ms of the kill; the ram goes to the top stop; the planner ends its "
             "program; no other node exits; a restarted controller arms",
             "a crashed controller leaves the valve to the amplifier's own timeout, which lifts the ram",
             proc.controller_sigkill_mid_strike, P, True),
    Scenario("controller_sigkill_restart", "processes",
             "armed controller SIGKILLed and another started at once under its name: accepted at start-up (nobody "
             "new can discover the dead participant), armed within 5 s of the kill; once the dead one's lease (2 s) "
             "has run out it is off the graph and plant_sim counts one valve writer; no other node exits",
             "a crashed controller is back in seconds: its restart is not refused, and its dead publisher stops "
             "counting as a second writer when its lease runs out",
             proc.controller_sigkill_restart, P),
    Scenario("planner_killed_mid_program", "processes",
             "planner SIGKILLed during a continuous program (30/min): the controller stays armed, follows the last "
             "reference to its end and holds; every reference the planner sends ends clear of the billet (a "
             "contact hold returns by itself after the detector's window and the slack to the next slot), so the "
             "ram comes to rest above the billet within 10 s; no other node exits; a restarted planner strikes again",
             "the planner is off the control path: losing it mid-program leaves the ram held above the workpiece, "
             "not dropped and not pressed on it",
             proc.planner_killed_mid_program, P),
    *(Scenario(f"restart_{name}", "processes",
               f"{name} stopped (SIGTERM) and restarted: no other node exits; after a re-arm the cell strikes a "
               "blow again",
               f"the cell resumes after {name} restarts, with nothing but a re-arm",
               proc.restart_node(name), P)
      for name in ("plant_sim", "sensor_driver", "controller", "planner")),
    # transport
    Scenario("state_loss_10pct", "transport",
             "10 % of /hammer/state lost on the way: no watchdog trip, armed, tracking error within the fault-free "
             "+ 5 mm, 5-15 % of the states lost",
             "the controller rides through random loss of its input",
             sig.state_loss_10pct, L),
    Scenario("state_delay_burst_50ms", "transport",
             "/hammer/state held back for 50 ms: the watchdog (20 ms) trips within 28 ms of the burst's start; "
             "afterwards the controller is disarmed (stale, then disarmed), a re-arm is accepted and tracking "
             "is back within the fault-free + 5 mm",
             "a stall in transport is caught by the watchdog within its timeout, and the cell resumes only on a re-arm",
             sig.state_delay_burst_50ms, L, True),
    # hydraulics
    Scenario("supply_pressure_minus_30pct", "hydraulics",
             "pump pressure setting 30 % low, three 12 kJ blows in a row: each is struck and reported and the ram "
             "comes back up (>= 0.9 m), no watchdog trip, armed; the accumulator's fall and the energy shortfall "
             "are measured and reported",
             "a weak supply costs blow energy but not control",
             sig.supply_pressure_minus_30pct, L),
    Scenario("pump_failure", "hydraulics",
             "pump lost, three 12 kJ blows in a row: the accumulator alone strikes each and lifts the ram back "
             "(>= 0.9 m); no watchdog trip, armed; the accumulator's fall and the energies are measured and reported",
             "the accumulator carries the cell through a pump failure for the blows under way",
             sig.pump_failure, L),
    Scenario("valve_null_offset_2ma", "hydraulics",
             "servo-valve null shifted by 2 mA while holding at 0.5 m: the integral action takes it out (hold "
             "error within 2 mm in the last second); disarmed, the safe current still lifts the ram to the top stop",
             "a drifted valve null neither moves the held ram nor defeats the safe state",
             sig.valve_null_offset_2ma, L),
    # operator
    Scenario("estop_during_strike", "operator",
             "estop while a 12 kJ blow goes down (above 0.6 m): estop latched, the ram stops above the billet (no "
             "blow), then rises to the top stop; the planner ends its program",
             "an estop during a strike stops the ram before the billet when pressed early enough",
             sig.estop_during_strike, L, True),
    Scenario("arm_while_ram_moves", "operator",
             "armed while the ram rises under the safe state: the controller holds where it was armed, at rest "
             "within 1.5 s and 50 mm, never at the top stop",
             "arming is bumpless even on a moving ram",
             sig.arm_while_ram_moves, L),
    Scenario("deadman_released_mid_move", "operator",
             "the handle's deadman released while the ram moves down: the handle sends one 'hold where the ram "
             "is' (and at most one setpoint already on its way), the ram comes to rest within 2 s within 20 mm "
             "of where it was released, short of the last setpoint, armed",
             "letting go of the handle stops the ram where it is, not at the setpoint leading it",
             sig.deadman_released_mid_move, L, True),
    Scenario("two_handles_at_once", "operator",
             "two handle_teleop nodes engaged at once: a handle that sees the other's reference stops sending "
             "and says so; at most one still sends after 1 s; armed, ram within the stroke",
             "two manual sources never fight over the ram",
             sig.two_handles_at_once, L),
    Scenario("planner_and_handle_at_once", "operator",
             "the handle engaged during a planner program: the program ends at the handle's first reference, the "
             "planner sends nothing more and refuses a strike while the handle sends; the ram follows the handle "
             "(within 20 mm of its 0.6 m)",
             "the reference has one writer at a time: the handle wins over a program",
             sig.planner_and_handle_at_once, L),
    Scenario("records_sigkill_mid_job", "processes",
             "the records node SIGKILLed during a continuous job (30/min) as a blow comes: of the blows it had "
             "received, its database holds all but at most that one in flight; restarted once the graph is clear, it "
             "records every blow from its first one on, on the job under way, and every job's end once the operator "
             "stops it; the cell forges on meanwhile (the blows while it is down are counted: the topic keeps no "
             "history); no other node exits",
             "a crashed records node loses at most the blow being written, and never holds up the hammer",
             proc.records_sigkill_mid_job, P),
    Scenario("second_controller_same_name", "operator",
             "a second `controller` started beside the cell's: refused at start-up with exit 3 and the reason; the "
             "cell's controller stays armed with no writer conflict",
             "a second node of a name already on the graph is refused before it can publish",
             proc.second_controller_same_name, P),
    Scenario("manipulator_silent_mid_job", "manipulator",
             "the manipulator stops reporting for 6 s mid draw-out: no strike after the one under way, the planner "
             "holds the strike and says why (stopped reporting), and strikes again once it reports",
             "a strike needs a fresh permit: a silent manipulator gets no blow, and the job resumes by itself",
             manip.manipulator_silent_mid_job, L),
    Scenario("manipulator_moves_during_strike", "manipulator",
             "injected: the carriage creeps at 10 mm/s while the interlock says the die is on the bar; the bag's checker counts "
             "the strikes it moved during, plant_sim counts the bar moving under the die, and the hammer returns clear",
             "a manipulator that moves when told not to is caught from the record, not from the planner's word",
             manip.manipulator_moves_during_strike, L),
    Scenario("second_valve_writer", "operator",
             "a second controller under another name (/controller_b) while the cell holds at 0.6 m: plant_sim "
             "names both writers and drives the safe current within 500 ms of the intruder appearing; the cell's "
             "controller disarms naming it, and arming is refused (by whichever controller answers the shared arm "
             "service) naming a second writer; the ram goes to the top stop; once the intruder "
             "is gone the cell re-arms",
             "the valve has one commanding node: a second is detected, named and answered with the safe state",
             proc.second_valve_writer, P, True),
    # `cell --realtime`: ready means ready, supervision, a second writer under load (last: one cell for the three)
    Scenario("planner_crash_restarted_by_cell", "processes",
             "the planner SIGKILLed under `cell --realtime`: the cell restarts it, counts it (planner_restarts) and "
             "says so on its log; the cell is ready again and a strike after it works",
             "the planner off the control path comes back by itself, counted, without touching the loop",
             proc.planner_crash_restarted_by_cell, P),
    Scenario("arm_then_strike_x20", "operator",
             f"under `cell --realtime`, {proc.ARM_STRIKE_TRIES} times: disarmed, the arm and the strike sent "
             f"together (the planner cannot have seen the armed status yet): every strike accepted, {proc.ARM_STRIKE_TRIES} of "
             f"{proc.ARM_STRIKE_TRIES} blows struck",
             "a strike right after an arm waits for the planner to see it, instead of being refused",
             proc.arm_then_strike_x20, P),
    Scenario("second_controller_under_load_x20", "operator",
             f"both cores busy (two `yes`), {proc.SECOND_CONTROLLER_TRIES} times a second controller beside the "
             f"armed `cell --realtime` holding the ram at {proc.HOLD_M} m, alternately of its name and another: "
             f"{proc.SECOND_CONTROLLER_TRIES} of {proc.SECOND_CONTROLLER_TRIES} refused at start-up or reported, the "
             f"ram within {1e3 * proc.HELD_WITHIN_M:.0f} mm or taken to the safe state with an ERROR on "
             f"/diagnostics naming the writer (an intruder still starting after {proc.SECOND_CONTROLLER_LIMIT_S:.0f} s, "
             "never a writer, is stopped and tried again)",
             "a second writer is caught every time, on a busy machine too: refused, or named and answered with the "
             "safe state",
             proc.second_controller_under_load_x20, P),
)


RECORDER_KILL_AFTER_S = 3.0
RECORDER_RATE_HZ = 1000.0


def recorder_sigkill_scenario() -> dict | None:
    """The recorder killed with SIGKILL while it records a 1 kHz publisher, then `reindex`
    and every reader (hammer_sensors.bag.crash_check): ``{"recorder_sigkill_lost_s": s, ...}``
    with what was published, recorded and who read the bag back; the loss is None (the
    campaign not passed) when a step failed."""
    print(f"recorder: SIGKILL after {RECORDER_KILL_AFTER_S:g} s at {RECORDER_RATE_HZ:g} Hz, "
          "reindex, read back ...", flush=True)
    result = sigkill_loss(seconds=RECORDER_KILL_AFTER_S, rate_hz=RECORDER_RATE_HZ)
    detail = {k: result.get(k) for k in ("published", "recorded", "lost", "reindexed",
                                         "readable_by", "error")}
    lost_s = None if result.get("error") else result.get("lost_s")
    print(f"recorder: lost {lost_s} s ({detail})", flush=True)
    return {"recorder_sigkill_lost_s": lost_s, "recorder_sigkill": detail}


def fuzz_counts() -> dict | None:
    """The fuzzer's counts (hammer_control.lab.fuzz.run_fuzz) if that module exists."""
    try:
        module = importlib.import_module("hammer_control.lab.fuzz")
    except ModuleNotFoundError as err:
        if err.name not in ("hammer_control.lab.fuzz",):
            raise
        return None
    counts = module.run_fuzz(seed=FUZZ_SEED, inputs=FUZZ_INPUTS)
    return {k: counts.get(k) for k in ("fuzz_inputs", "fuzz_refused", "fuzz_accepted", "fuzz_crashes")}


def _parse(argv):
    parser = argparse.ArgumentParser(prog="python -m hammer_control.lab.fault_campaign", description=__doc__.splitlines()[0])
    parser.add_argument("--only", nargs="+", metavar="NAME", help="run only these scenarios")
    parser.add_argument("--list", action="store_true", help="list the scenarios and their expected outcomes")
    parser.add_argument("--no-fuzz", action="store_true", help="skip the fuzzer (its counts are then missing)")
    parser.add_argument("--results-dir", type=Path, default=DEFAULT_RESULTS,
                        help="faults.json goes to RESULTS_DIR/latest/ (default: results)")
    parser.add_argument("--doc", type=Path, default=DEFAULT_DOC,
                        help="the document whose generated table is rewritten (default: docs/RELIABILITY.md; '' for none)")
    parser.add_argument("--domain", type=int, default=None, metavar="ID",
                        help="ROS domain for the campaign's processes (default: a free one of 10-99, claimed "
                             "as the tests claim theirs, never the operator's)")
    return parser.parse_args(argv)


def main(argv=None) -> int:
    args = _parse(sys.argv[1:] if argv is None else argv)
    chosen = [s for s in SCENARIOS if not args.only or s.name in args.only]
    unknown = sorted(set(args.only or ()) - {s.name for s in SCENARIOS})
    if unknown:
        print(f"unknown scenario(s): {unknown}; --list shows them", file=sys.stderr)
        return 2
    if args.list:
        for s in SCENARIOS:
            print(f"{s.name} ({s.group}, {s.layout}): {s.expected}")
        return 0
    if args.domain is None:
        # Never the operator's domain: the campaign kills nodes and injects second writers.
        args.domain = claim_free_domain()
    os.environ["ROS_DOMAIN_ID"] = str(args.domain)
    print(f"fault campaign on ROS domain {args.domain}", flush=True)

    # Lockstep first: the process layout's nodes must not be on the graph meanwhile.
    ordered = [s for s in chosen if s.layout == L] + [s for s in chosen if s.layout == P]
    print(f"fault campaign: {len(ordered)} scenarios ({sum(s.layout == L for s in ordered)} lockstep, "
          f"{sum(s.layout == P for s in ordered)} in processes)", flush=True)
    results = []
    start = time.monotonic()
    try:
        for i, scenario in enumerate(ordered, 1):
            t0 = time.monotonic()
            result = run_scenario(scenario)
            results.append(result)
            print(progress_line(i, len(ordered), result, time.monotonic() - t0), flush=True)
            if not result["passed"]:
                failed = [k for k, v in result["checks"].items() if not v]
                print(f"      failed: {failed}; measured: {result['measured']}", flush=True)
    finally:
        proc.close_shared_cell()
    fuzz = None if args.no_fuzz else fuzz_counts()
    recorder = recorder_sigkill_scenario()
    summary = campaign_summary(results, fuzz, recorder)
    summary["wall_s"] = round(time.monotonic() - start, 1)
    out = latest_results_dir(args.results_dir) / "faults.json"
    write_json(out, summary)
    if str(args.doc) and not args.only:
        update_doc(args.doc, table_markdown(summary, {s.name: s.proves for s in ordered}))
    print(f"{summary['scenarios_passed']}/{summary['scenarios_total']} scenarios passed in {summary['wall_s']:.0f} s; "
          f"{'missing: ' + '; '.join(summary['missing']) if summary['missing'] else 'nothing missing'}; "
          f"campaign {'passed' if summary['passed'] else 'NOT passed'}; wrote {out}", flush=True)
    return 0 if summary["passed"] else 1


if __name__ == "__main__":
    sys.exit(main())
