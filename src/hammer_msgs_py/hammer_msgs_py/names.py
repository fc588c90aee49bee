"""Names of the cell: namespace, topics, services, joints, nodes, and the valve's limits.

This module is the single source of truth for every name on the graph; code elsewhere
imports these constants instead of spelling a string.
"""
from __future__ import annotations

NAMESPACE = "/hammer"

# Joints of the hammer state and of reference trajectories.
JOINT_RAM = "ram"  # striking-face height above the anvil face, m (velocity m/s, up positive)
JOINT_SERVO = "servo"  # servo cylinder = pilot spool displacement, m (strike side positive)
STATE_JOINTS = (JOINT_RAM, JOINT_SERVO)
REFERENCE_JOINTS = (JOINT_RAM,)

# Joints of the forging manipulator (state and moves).
JOINT_TRAVEL = "travel"  # carriage: the die's centre from the bar's tongs' end, m (m/s)
JOINT_ROTATION = "rotation"  # tongs about the bar's axis, rad (rad/s)
JOINT_LIFT = "lift"  # vertical compliance: the tongs' drop below their rest height, m (state only)
MANIPULATOR_MOVE_JOINTS = (JOINT_TRAVEL, JOINT_ROTATION)
MANIPULATOR_STATE_JOINTS = (JOINT_TRAVEL, JOINT_ROTATION, JOINT_LIFT)

# Servo-valve current: the paper's 0-40 mA span read as +-20 mA around null.
VALVE_CURRENT_MIN_MA = -20.0
VALVE_CURRENT_MAX_MA = 20.0
# The servo cylinder integrates valve flow, so 0 mA freezes the pilot spool where it is
# (possibly open to strike).  A negative current drives the pilot to its return end: the
# upper chamber goes to tank and the ram rises to, and holds at, the top stop.
SAFE_VALVE_CURRENT_MA = -5.0

# The A/D card's input range (bipolar), V.
ADC_VOLTAGE_RANGE_V = (-10.0, 10.0)

# Geometry limits every node agrees on (m).
RAM_HEIGHT_MIN_M = 0.0
RAM_HEIGHT_MAX_M = 1.0


def clamp_to_ram_range(position_m: float) -> float:
    """A measured ram height as a reference may carry it: sensor noise reads just beyond the
    stops (above 1.0 m at the top stop), and a reference there would be refused."""
    return min(max(position_m, RAM_HEIGHT_MIN_M), RAM_HEIGHT_MAX_M)

SERVO_STROKE_M = 0.030

# Sampling.
DEFAULT_SAMPLE_RATE_HZ = 250.0
SAMPLE_RATES_HZ = (250.0, 1000.0)

# Controller modes, in the order their index appears in the status message.
CONTROLLER_MODES = ("tc", "pid", "fuzzy_pid")


class ReferenceWindow:
    """Valve window a reference trajectory asks for, carried in its ``header.frame_id``.

    TRACKING (the empty frame id, what every plain JointTrajectory has): the controller
    clamps the servo setpoint to ``servo_setpoint_limit_m`` (position control). FORGING:
    the whole strike window, ``forging_servo_setpoint_limit_m``, for a blow move. BLOW: the
    same whole window plus the valve characteristic as feedforward of the reference speed,
    for the planner's fast lifts and returns (planned at the speeds the valve gives). The
    window holds while that trajectory is the active one.
    """

    TRACKING = ""
    FORGING = "forging"
    BLOW = "blow"
    ALL = (TRACKING, FORGING, BLOW)
    NAMES = {TRACKING: "tracking", FORGING: "forging", BLOW: "blow"}  # as /diagnostics reports them


class Topics:
    """Topic names (absolute)."""

    ADC = f"{NAMESPACE}/adc"
    STATE = f"{NAMESPACE}/state"
    REFERENCE = f"{NAMESPACE}/reference"
    VALVE_COMMAND = f"{NAMESPACE}/servo_valve/command"
    CONTROLLER_STATUS = f"{NAMESPACE}/controller/status"
    BLOWS = f"{NAMESPACE}/blows"
    PLANT_TRUTH = f"{NAMESPACE}/plant/truth"
    PLANT_PRESSURES = f"{NAMESPACE}/plant/pressures"
    BLOW_REQUEST = f"{NAMESPACE}/handle/blow_request"
    INTERLOCK = f"{NAMESPACE}/interlock"
    STRIKES_HELD = f"{NAMESPACE}/planner/strikes_held"
    MANIPULATOR_STATE = f"{NAMESPACE}/manipulator/state"
    MANIPULATOR_READY = f"{NAMESPACE}/manipulator/ready"
    MANIPULATOR_COMMAND = f"{NAMESPACE}/manipulator/command"
    PLANT_BAR = f"{NAMESPACE}/plant/bar"
    JOBS = f"{NAMESPACE}/planner/jobs"
    AUDIT = f"{NAMESPACE}/audit"
    JOY = "/joy"
    DIAGNOSTICS = "/diagnostics"
    CLOCK = "/clock"


class Services:
    """Service names (absolute)."""

    ARM = f"{NAMESPACE}/controller/arm"
    ESTOP = f"{NAMESPACE}/controller/estop"
    RESET = f"{NAMESPACE}/controller/reset"
    STRIKE = f"{NAMESPACE}/planner/strike"
    STOP = f"{NAMESPACE}/planner/stop"
    RECORDER_PAUSE = f"{NAMESPACE}/recorder/pause"
    RECORDER_RESUME = f"{NAMESPACE}/recorder/resume"
    RECORDER_SPLIT = f"{NAMESPACE}/recorder/split_bagfile"
    RECORDER_IS_PAUSED = f"{NAMESPACE}/recorder/is_paused"
    PLAYER_PAUSE = f"{NAMESPACE}/player/pause"
    PLAYER_RESUME = f"{NAMESPACE}/player/resume"
    PLAYER_STEP = f"{NAMESPACE}/player/step"
    PLAYER_TOGGLE = f"{NAMESPACE}/player/toggle_paused"
    PLAYER_IS_PAUSED = f"{NAMESPACE}/player/is_paused"


class Nodes:
    """Node names (the default; remappable with --ros-args -r __node:=...)."""

    PLANT_SIM = "plant_sim"
    SENSOR_DRIVER = "sensor_driver"
    CONTROLLER = "controller"
    PLANNER = "planner"
    HANDLE_TELEOP = "handle_teleop"
    RECORDER = "recorder"
    PLAYER = "player"
    HMI = "hmi"
    MANIPULATOR_SIM = "manipulator_sim"
    RECORDS = "records"
