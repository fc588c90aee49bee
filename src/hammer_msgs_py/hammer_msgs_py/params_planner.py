"""Parameters of the planner node (appended to the contract).

The blow program (``program``) and its request are parameters; ``/hammer/planner/strike``
runs it.  Ranges here are the hard limits of each value on its own; whether a request
is possible on this hammer (energy above what the stroke and pressure allow, a target
above the workpiece, a rate the cycle cannot keep) is decided by the planner against its
energy model, and refused with the reason through the parameter result or the strike
response.  docs/PLANNER.md explains each default.
"""
from __future__ import annotations

from hammer_msgs_py.clock_offset import clock_tolerance_spec
from hammer_msgs_py.names import Nodes, RAM_HEIGHT_MAX_M
from hammer_msgs_py.parameters import ParamSpec, register
from hammer_msgs_py.records_messages import MAX_LABEL_CHARS, label_problem

PLANNER_PROGRAMS = ("single", "continuous", "forge_to_pass", "pass_schedule", "draw_out")
# A ceiling on the parameter, above any hammer of this class (production hammers of the
# stroke class are rated 75-90/min); what the closed loop keeps at an energy is checked
# against its cycle (docs/PLANNER.md).
MAX_BLOW_RATE_PER_MIN = 150.0


def _positive(value: float) -> str | None:
    return None if value > 0.0 else "must be > 0 (above the anvil)"


def _record_label(value: str) -> str | None:
    return label_problem(value, MAX_LABEL_CHARS)


PLANNER_PARAMS = register(Nodes.PLANNER, (
    ParamSpec("program", "single", "blow program the strike service runs", choices=PLANNER_PROGRAMS),
    ParamSpec("energy_j", 12000.0, "blow energy of single and continuous blows (kinetic, at impact)", "J",
              min=1.0, max=100e3),
    ParamSpec("blow_rate_per_min", 60.0, "blow rate of continuous blows", "1/min",
              min=1.0, max=MAX_BLOW_RATE_PER_MIN),
    ParamSpec("blow_count", 0, "continuous blows to strike (0 = until stop)", min=0, max=100000),
    ParamSpec("workpiece_height_m", 0.18, "workpiece height on the anvil when the program starts", "m",
              min=0.005, max=RAM_HEIGHT_MAX_M),
    ParamSpec("target_height_m", 0.15, "forge to pass: target workpiece height", "m",
              min=0.0, max=RAM_HEIGHT_MAX_M, check=_positive),
    ParamSpec("tolerance_m", 0.001, "forge to pass: accepted final height error", "m", min=1e-5, max=0.05),
    ParamSpec("min_energy_j", 0.0, "forge to pass: lightest blow allowed", "J", min=0.0, max=100e3),
    ParamSpec("max_energy_j", 30000.0, "forge to pass: heaviest blow allowed", "J", min=1.0, max=100e3),
    ParamSpec("pass_schedule_file", "", "pass schedule YAML (program pass_schedule)"),
    # Set by the operator before a job; each job's record carries them (docs/RECORDS.md).
    ParamSpec("part_id", "", f"the part being forged, for its record (printable, at most {MAX_LABEL_CHARS} "
              "characters)", check=_record_label),
    ParamSpec("steel", "", f"the steel grade of the part, for its record (printable, at most {MAX_LABEL_CHARS} "
              "characters)", check=_record_label),
    ParamSpec("calibration_file", "", "energy model calibration YAML from commissioning ('' = nominal)",
              read_only=True),
    ParamSpec("supply_pressure_pa", 14.0e6, "accumulator supply pressure the model assumes", "Pa",
              min=1.0e6, max=30.0e6),
    ParamSpec("deformation_resistance_j", 540e3,
              "initial workpiece resistance k of h' = h exp(-E/k) (flow stress x volume)", "J",
              min=1e3, max=1e9),
    ParamSpec("energy_learning_gain", 0.3, "blow-to-blow energy correction per blow (0 = off)",
              min=0.0, max=1.0),
    ParamSpec("lift_offset_gain", 0.5, "blow-to-blow lift offset correction per blow (0 = off)",
              min=0.0, max=1.0),
    ParamSpec("settle_s", 0.1, "rest at the lift height before each strike", "s", min=0.0, max=5.0),
    ParamSpec("max_speed_mps", 2.0, "lift and return speed limit of the reference", "m/s",
              min=0.05, max=5.0),
    ParamSpec("max_accel_mps2", 20.0, "lift and return acceleration limit of the reference", "m/s^2",
              min=0.1, max=100.0),
    ParamSpec("strike_depth_m", 0.03, "strike reference end below the workpiece top", "m",
              min=0.0, max=0.2),
    ParamSpec("return_speed_mps", 3.0,
              "running speed of the fast return between blows (blow-move window)", "m/s",
              min=0.1, max=5.0),
    ParamSpec("return_brake_mps2", 20.0,
              "braking of the fast return onto the lift height the energy needs", "m/s^2",
              min=1.0, max=200.0),
    ParamSpec("cycle_allowance_s", 0.05,
              "blow-rate check: closed-loop time per cycle beyond the fall, the dwell and the "
              "return's reference (valve reversals, the ram's lag behind the braking)", "s",
              min=0.0, max=5.0),
    ParamSpec("controller_status_timeout_s", 0.1,
              "a program starts and runs only while the controller's status says armed and lags "
              "the newest state by at most this (sample clock)", "s", min=0.004, max=5.0),
    clock_tolerance_spec("a controller status's stamp against the newest state's"),
    ParamSpec("diagnostics_period_s", 1.0, "period of the /diagnostics report", "s",
              min=0.05, max=60.0, read_only=True),
    # draw_out: a bar with the manipulator (docs/PLANNER.md, "Drawing out").
    ParamSpec("bar_height_m", 0.12, "draw out: the bar's start side vertical at rotation 0 (a)", "m",
              min=0.01, max=1.0),
    ParamSpec("bar_width_m", 0.12, "draw out: the bar's other start side (b)", "m", min=0.01, max=1.0),
    ParamSpec("bar_length_m", 0.25, "draw out: the bar's start length", "m", min=0.02, max=5.0),
    ParamSpec("bar_target_height_m", 0.10, "draw out: target of side a", "m", min=0.01, max=1.0),
    ParamSpec("bar_target_width_m", 0.10, "draw out: target of side b", "m", min=0.01, max=1.0),
    ParamSpec("bar_tolerance_m", 0.001, "draw out: every section within this of the target, both sides",
              "m", min=1e-4, max=0.02),
    ParamSpec("die_width_m", 0.08, "draw out: the die's width along the bar (the longest bite)", "m",
              min=0.005, max=1.0),
    ParamSpec("max_reduction_fraction", 0.15, "draw out: largest height reduction of one blow", "",
              min=0.01, max=0.5),
    ParamSpec("resistance_j_per_m3", 200e6,
              "draw out: initial k_v of E = k_v V ln(h/h') (flow stress over the deforming share)", "J/m^3",
              min=1e6, max=1e10),
    ParamSpec("manipulator_travel_speed_mps", 0.45, "draw out: carriage speed moves are planned with",
              "m/s", min=0.01, max=5.0),
    ParamSpec("manipulator_travel_accel_mps2", 0.9, "draw out: carriage acceleration moves are planned with",
              "m/s^2", min=0.01, max=20.0),
    ParamSpec("manipulator_rotation_speed_radps", 2.8, "draw out: tong rotation speed moves are planned with",
              "rad/s", min=0.01, max=20.0),
    ParamSpec("manipulator_rotation_accel_radps2", 5.6,
              "draw out: tong rotation acceleration moves are planned with", "rad/s^2", min=0.01, max=100.0),
    ParamSpec("permit_timeout_s", 0.5,
              "interlock: a strike is commanded only while the manipulator's newest readiness says "
              "ready and is at most this old (sample clock)", "s", min=0.02, max=5.0),
    ParamSpec("interlock_period_s", 0.1, "interlock: period of /hammer/interlock while nothing changes "
              "(sample clock; every phase change is sent at once)", "s", min=0.004, max=5.0),
))
