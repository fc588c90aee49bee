"""The contract as data: every topic and service with type, QoS, units and roles.

``docs/INTERFACES.md`` is generated from this module (``python -m hammer_msgs_py.docgen``)
and a test fails when the two disagree.
"""
from __future__ import annotations

import builtins
from dataclasses import dataclass

from hammer_msgs_py.adapters import (AdcFrame, BarProfile, BlowReport, ControllerStatus, HammerState,
                       InterlockStatus, JoyInput, ManipulatorMove, ManipulatorReady,
                       ManipulatorState, PlantPressures, ReferenceTrajectory, ValveCommand)
from hammer_msgs_py.names import Services, Topics
from hammer_msgs_py.records_messages import AuditEntry, JobEvent


@dataclass(frozen=True)
class TopicSpec:
    name: str
    type: str  # ROS interface name, pkg/msg/Type
    qos: str  # key into qos.PROFILES
    units: str
    publishers: str
    subscribers: str
    adapter: builtins.type | None = None  # builtins: ``type`` here is the field above
    cell_topic: bool = True  # recorded by default


@dataclass(frozen=True)
class ServiceSpec:
    name: str
    type: str
    server: str
    does: str


TOPICS: tuple[TopicSpec, ...] = (
    TopicSpec(Topics.ADC, "std_msgs/msg/Float64MultiArray", "sample",
              "V per channel; sample_time_s in s", "plant_sim (or a real A/D driver)",
              "sensor_driver, recorder", AdcFrame),
    TopicSpec(Topics.STATE, "sensor_msgs/msg/JointState", "sample",
              "position m, velocity m/s; stamp = sample time", "sensor_driver",
              "controller, planner, manipulator, recorder", HammerState),
    TopicSpec(Topics.REFERENCE, "trajectory_msgs/msg/JointTrajectory", "reference",
              "ram position m, velocity m/s, time_from_start s", "planner, handle_teleop, manipulator",
              "controller", ReferenceTrajectory),
    TopicSpec(Topics.VALVE_COMMAND, "std_msgs/msg/Float64", "sample",
              "signed mA around null, [-20, 20]", "controller", "plant_sim (or a real D/A driver)",
              ValveCommand),
    TopicSpec(Topics.CONTROLLER_STATUS, "std_msgs/msg/Float64MultiArray", "sample",
              "per label (see below)", "controller", "recorder, HMI", ControllerStatus),
    TopicSpec(Topics.BLOWS, "std_msgs/msg/Float64MultiArray", "event",
              "per label (see below)", "planner", "manipulator, HMI, recorder, records", BlowReport),
    TopicSpec(Topics.PLANT_TRUTH, "sensor_msgs/msg/JointState", "sample",
              "position m, velocity m/s (simulator ground truth)", "plant_sim",
              "evaluation only, never the controller", HammerState),
    TopicSpec(Topics.PLANT_PRESSURES, "std_msgs/msg/Float64MultiArray", "sample",
              "per label (see below)", "plant_sim", "evaluation only", PlantPressures),
    TopicSpec(Topics.BLOW_REQUEST, "std_msgs/msg/Empty", "event",
              "none (one message = one blow requested)", "handle_teleop", "planner"),
    TopicSpec(Topics.INTERLOCK, "std_msgs/msg/Float64MultiArray", "event",
              "per label (see below); the hammer side of the interlock", "planner",
              "manipulator_sim (or a real manipulator), recorder, HMI", InterlockStatus),
    TopicSpec(Topics.STRIKES_HELD, "std_msgs/msg/String", "event",
              "one message per strike held back: its reason", "planner", "recorder, HMI"),
    TopicSpec(Topics.MANIPULATOR_STATE, "sensor_msgs/msg/JointState", "sample",
              "travel m, rotation rad, lift m; velocities m/s, rad/s; stamp = its clock",
              "manipulator_sim (or a real manipulator)", "planner, plant_sim (simulation), recorder",
              ManipulatorState),
    TopicSpec(Topics.MANIPULATOR_READY, "std_msgs/msg/Float64MultiArray", "sample",
              "per label (see below); the manipulator side of the interlock",
              "manipulator_sim (or a real manipulator)", "planner, recorder", ManipulatorReady),
    TopicSpec(Topics.MANIPULATOR_COMMAND, "trajectory_msgs/msg/JointTrajectory", "event",
              "travel m, rotation rad, time_from_start s; each point reached at rest",
              "planner (draw_out), or any one node", "manipulator_sim (or a real manipulator)",
              ManipulatorMove),
    TopicSpec(Topics.PLANT_BAR, "std_msgs/msg/Float64MultiArray", "reference",
              "2-D: sections x (centre_m, length_m, a_m, b_m) after a header (see BarProfile)",
              "plant_sim (with a bar)", "manipulator_sim (its compliance), evaluation only", BarProfile),
    # Records, not the cell's signals: kept by the records node's database, not in a bag by
    # default (a job id is new every run, and a recorded run's bag stays what it was).
    TopicSpec(Topics.JOBS, "std_msgs/msg/String", "event",
              "one JSON object: a JobEvent (a program started / ended; docs/RECORDS.md)", "planner",
              "records, HMI", JobEvent, cell_topic=False),
    TopicSpec(Topics.AUDIT, "std_msgs/msg/String", "event",
              "one JSON object: an AuditEntry (an operator command accepted / refused; docs/RECORDS.md)",
              "controller, planner, hmi", "records, HMI", AuditEntry, cell_topic=False),
    TopicSpec(Topics.JOY, "sensor_msgs/msg/Joy", "joy", "axes [-1, 1], buttons 0/1",
              "a joystick or handle driver", "handle_teleop", JoyInput),
    TopicSpec(Topics.DIAGNOSTICS, "diagnostic_msgs/msg/DiagnosticArray", "diagnostics",
              "level OK/WARN/ERROR, counters", "every node", "HMI, recorder, records"),
    TopicSpec(Topics.CLOCK, "rosgraph_msgs/msg/Clock", "clock", "s (simulation time)",
              "plant_sim in simulation, play --clock", "every node with use_sim_time"),
)

SERVICES: tuple[ServiceSpec, ...] = (
    ServiceSpec(Services.ARM, "std_srvs/srv/SetBool", "controller",
                "arm (true) or disarm (false); disarmed, references are refused and the valve holds its safe state"),
    ServiceSpec(Services.ESTOP, "std_srvs/srv/Trigger", "controller",
                "latched emergency stop: valve to safe state until reset"),
    ServiceSpec(Services.RESET, "std_srvs/srv/Trigger", "controller",
                "clear the estop latch (bumpless); the controller stays disarmed until armed"),
    ServiceSpec(Services.STRIKE, "std_srvs/srv/Trigger", "planner", "run the configured blow program"),
    ServiceSpec(Services.STOP, "std_srvs/srv/Trigger", "planner", "stop after a safe return"),
    ServiceSpec(Services.RECORDER_PAUSE, "std_srvs/srv/Trigger", "recorder", "pause recording"),
    ServiceSpec(Services.RECORDER_RESUME, "std_srvs/srv/Trigger", "recorder", "resume recording"),
    ServiceSpec(Services.RECORDER_SPLIT, "std_srvs/srv/Trigger", "recorder", "close the current bag file and start the next"),
    ServiceSpec(Services.RECORDER_IS_PAUSED, "std_srvs/srv/Trigger", "recorder", "success = recording is paused"),
    ServiceSpec(Services.PLAYER_PAUSE, "std_srvs/srv/Trigger", "player", "pause playback"),
    ServiceSpec(Services.PLAYER_RESUME, "std_srvs/srv/Trigger", "player", "resume playback"),
    ServiceSpec(Services.PLAYER_STEP, "std_srvs/srv/Trigger", "player", "publish the next message while paused"),
    ServiceSpec(Services.PLAYER_TOGGLE, "std_srvs/srv/Trigger", "player", "pause if playing, resume if paused"),
    ServiceSpec(Services.PLAYER_IS_PAUSED, "std_srvs/srv/Trigger", "player", "success = playback is paused"),
)

LABELLED_KINDS = (AdcFrame, ControllerStatus, BlowReport, PlantPressures, InterlockStatus, ManipulatorReady)


def cell_topics() -> tuple[str, ...]:
    """Topics the recorder records by default."""
    return tuple(t.name for t in TOPICS if t.cell_topic)


def topic(name: str) -> TopicSpec:
    for spec in TOPICS:
        if spec.name == name:
            return spec
    raise KeyError(name)
