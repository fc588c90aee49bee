"""Physics checks of the default plant model against physics, not against its own output.

Areas, forces and expected values are recomputed here from the parameters with textbook
formulas, so a wrong area, sign, or missing term in the model makes these fail.
"""
from __future__ import annotations

import math
import random

import pytest

from hammer_plant import scenarios as sc
from hammer_plant.model import HammerPlant
from hammer_plant.params import PlantParams, with_changes

P = PlantParams()
G = P.fluid.gravity_mps2
M = P.main_cylinder.ram_mass_kg
A1 = math.pi / 4 * P.main_cylinder.bore_diameter_m ** 2
A2 = A1 - math.pi / 4 * P.main_cylinder.rod_diameter_m ** 2
TOP = P.main_cylinder.top_stop_height_m


def gas_potential_j(volume_m3: float) -> float:
    acc = P.accumulator
    pressure = acc.supply_pressure_pa * (acc.gas_volume_at_supply_m3 / volume_m3) ** acc.polytropic_index
    return pressure * volume_m3 / (acc.polytropic_index - 1.0)


@pytest.fixture
def plant_at_top():
    plant = HammerPlant(seed=1)
    plant.reset(ram_height_m=0.6, workpiece_height_m=0.18)
    sc.settle_at_top(plant)
    return plant


def test_energy_balance_over_a_strike_within_one_percent():
    plant = HammerPlant(seed=0)
    plant.reset(ram_height_m=TOP, workpiece_height_m=0.18, servo_position_m=-0.03)
    gas0 = plant.truth.accumulator_gas_volume_m3
    h0 = plant.truth.ram_height_m
    result = sc.blow_cycle(plant)
    impact = plant.last_impact
    assert impact is not None and result["impact_time_s"] is not None
    led = impact.ledger
    kinetic = 0.5 * M * impact.state_velocity_mps ** 2
    gas_work = gas_potential_j(gas0) - gas_potential_j(impact.gas_volume_m3)
    gravity_work = M * G * (h0 - impact.state_height_m)
    supplied = gas_work + led.pump_work_j + gravity_work
    losses = (led.throttling_loss_j + led.leakage_loss_j + led.friction_loss_j
              + led.tank_outflow_j + led.stop_loss_j)
    assert kinetic > 20e3  # a real strike
    assert kinetic == pytest.approx(supplied - losses, rel=0.01)
    # The losses are real and not negligible, so the check has teeth.
    assert led.throttling_loss_j > 0.0 and led.friction_loss_j > 0.0
    # Friction work is at least Coulomb force times the stroke.
    assert led.friction_loss_j >= P.main_cylinder.coulomb_friction_n * (h0 - impact.state_height_m) * 0.999


def test_return_rises_and_holds_at_top_with_upper_chamber_to_tank():
    for current in (sc.RETURN_MA, sc.SAFE_MA):
        plant = HammerPlant(seed=0)
        plant.reset(ram_height_m=0.3, workpiece_height_m=0.18)
        heights = []
        for _ in range(500):  # 2 s
            plant.step(current)
            heights.append(plant.truth.ram_height_m)
        truth = plant.truth
        assert heights[-1] == pytest.approx(TOP)
        assert truth.ram_velocity_mps == 0.0
        assert truth.main_valve_port == -1
        assert truth.upper_pressure_pa == pytest.approx(P.fluid.tank_pressure_pa, abs=1e3)
        assert max(heights) <= TOP
        # It rose monotonically (no drop back once the upper chamber is on tank).
        assert all(b >= a - 1e-12 for a, b in zip(heights, heights[1:]))


def test_closed_valve_holds_with_the_drift_the_leakage_implies():
    plant = HammerPlant(seed=0)
    plant.reset(ram_height_m=0.5, workpiece_height_m=0.18, servo_position_m=0.0)
    for _ in range(1250):  # 5 s: the closed chamber settles onto its leakage balance
        plant.step(0.0)
    h_a, t_a = plant.truth.ram_height_m, plant.truth.time_s
    for _ in range(750):
        plant.step(0.0)
    h_b, t_b = plant.truth.ram_height_m, plant.truth.time_s
    measured = (h_b - h_a) / (t_b - t_a)
    p_acc = plant.truth.accumulator_pressure_pa
    g_in = P.main_valve.closed_leakage_supply_m3ps_per_pa + P.main_cylinder.piston_leakage_m3ps_per_pa
    g_out = P.main_valve.closed_leakage_tank_m3ps_per_pa
    expected = None
    for direction in (1.0, -1.0):  # quasi-static slip: friction opposes the drift
        p1 = (p_acc * A2 - M * G - direction * P.main_cylinder.coulomb_friction_n) / A1
        inflow = g_in * (p_acc - p1) - g_out * (p1 - P.fluid.tank_pressure_pa)
        velocity = -inflow / A1
        if velocity * direction > 0:
            expected = velocity
    assert expected is not None
    assert measured == pytest.approx(expected, rel=0.10)
    assert abs(h_b - 0.5) < 1e-3  # it holds: well under a millimetre in 8 s


def test_full_stroke_strike_speed_and_cycle_rate(plant_at_top):
    cycles = [sc.blow_cycle(plant_at_top) for _ in range(3)]
    for cycle in cycles:
        assert 8.0 <= cycle["impact_velocity_mps"] <= 10.0
        assert cycle["cycle_time_s"] is not None
        assert cycle["cycle_time_s"] <= 60.0 / 80.0  # at least 80 full cycles a minute
        energy = 0.5 * M * cycle["impact_velocity_mps"] ** 2
        assert cycle["blow_energy_j"] == pytest.approx(energy)
    assert plant_at_top.truth.blow_count == 3


def test_free_flight_acceleration_matches_forces():
    plant = HammerPlant(seed=0)
    plant.reset(ram_height_m=TOP, workpiece_height_m=0.18, servo_position_m=-0.03)
    checked = 0
    dt = 0.001
    previous = plant.truth
    for _ in range(400):
        plant.step(sc.STRIKE_MA, dt)
        now = plant.truth
        if 0.35 < now.ram_height_m < 0.8 and previous.ram_velocity_mps < -0.5 and now.main_valve_port == 1:
            def accel(tr):
                friction = (P.main_cylinder.coulomb_friction_n * math.copysign(1.0, tr.ram_velocity_mps)
                            + P.main_cylinder.viscous_friction_n_s_per_m * tr.ram_velocity_mps)
                return (tr.lower_pressure_pa * A2 - tr.upper_pressure_pa * A1 - M * G - friction) / M
            finite_difference = (now.ram_velocity_mps - previous.ram_velocity_mps) / dt
            expected = 0.5 * (accel(now) + accel(previous))
            assert finite_difference == pytest.approx(expected, rel=0.02)
            assert finite_difference < -G  # pressure adds to gravity in a strike
            checked += 1
        previous = now
        if now.blow_count:
            break
    assert checked >= 20


def test_slow_fall_at_small_opening_matches_the_orifice_law():
    opening = 0.003  # pilot frozen 3 mm into the strike side: inside the metering notch
    plant = HammerPlant(seed=0)
    plant.reset(ram_height_m=0.8, workpiece_height_m=0.18, servo_position_m=opening)
    for _ in range(100):
        plant.step(0.0)  # 0 mA: the pilot stays where it is
    truth = plant.truth
    assert truth.servo_position_m == pytest.approx(opening)
    v = truth.ram_velocity_mps
    assert -0.5 < v < -0.05  # slow, controllable motion
    mv = P.main_valve
    area = mv.strike_notch_gradient_m * (opening - mv.overlap_m)
    p_acc = truth.accumulator_pressure_pa
    # steady fall: force balance gives p1, the orifice law gives the flow into the chamber
    p1 = (p_acc * A2 - M * G + P.main_cylinder.coulomb_friction_n
          + P.main_cylinder.viscous_friction_n_s_per_m * abs(v)) / A1
    flow = mv.discharge_coefficient * area * math.sqrt(2 * (p_acc - p1) / P.fluid.density_kg_per_m3)
    assert -v == pytest.approx(flow / A1, rel=0.02)


def test_zero_current_freezes_the_pilot_and_keeps_striking():
    plant = HammerPlant(seed=0)
    plant.reset(ram_height_m=0.9, workpiece_height_m=0.18, servo_position_m=0.01)
    for _ in range(50):
        plant.step(0.0)
    assert plant.truth.servo_position_m == pytest.approx(0.01)
    assert plant.truth.ram_height_m < 0.9 - 0.05
    assert plant.truth.ram_velocity_mps < 0.0


def test_safe_current_from_a_strike_returns_to_top():
    plant = HammerPlant(seed=0)
    plant.reset(ram_height_m=TOP, workpiece_height_m=0.18, servo_position_m=-0.03)
    for _ in range(30):
        plant.step(sc.STRIKE_MA)
    assert plant.truth.ram_velocity_mps < -1.0
    for _ in range(500):
        plant.step(sc.SAFE_MA)
    assert plant.truth.ram_height_m == pytest.approx(TOP)
    assert plant.truth.servo_position_m == pytest.approx(-P.servo_cylinder.half_stroke_m)


def test_servo_cylinder_speed_follows_the_servo_valve_flow_law():
    plant = HammerPlant(seed=0)
    plant.reset(ram_height_m=TOP, workpiece_height_m=0.18, servo_position_m=-0.02)
    current = 4.0
    for _ in range(15):
        plant.step(current)
    truth = plant.truth
    a3 = math.pi / 4 * P.servo_cylinder.piston_diameter_m ** 2
    a4 = a3 - math.pi / 4 * P.servo_cylinder.rod_diameter_m ** 2
    kq = P.servo_valve.rated_flow_m3ps / math.sqrt(P.servo_valve.rated_pressure_drop_pa)
    spool = current / P.servo_valve.rated_current_ma
    assert truth.servo_valve_spool == pytest.approx(spool, rel=1e-3)
    p3 = (a4 * P.servo_valve.supply_pressure_pa + P.servo_cylinder.load_force_n
          + P.servo_cylinder.viscous_friction_n_s_per_m * truth.servo_velocity_mps) / a3
    expected = kq * spool * math.sqrt(P.servo_valve.supply_pressure_pa - p3) / a3
    assert truth.servo_velocity_mps == pytest.approx(expected, rel=1e-6)
    assert truth.servo_chamber_pressure_pa == pytest.approx(p3, rel=1e-9)


def test_workpiece_height_falls_blow_by_blow_and_more_for_harder_blows(plant_at_top):
    heights = [plant_at_top.truth.workpiece_height_m]
    reductions = []
    for _ in range(4):
        sc.blow_cycle(plant_at_top)
        heights.append(plant_at_top.truth.workpiece_height_m)
        reductions.append(plant_at_top.truth.last_blow_height_reduction_m)
    assert all(b < a for a, b in zip(heights, heights[1:]))
    # Plastic work over the area and flow stress gives the reduction (volume constancy).
    wp = P.workpiece
    first_area = wp.initial_contact_area_m2 * heights[0] / heights[1]
    ledger = plant_at_top.ledger
    assert ledger.plastic_work_j > 0.0
    # A softer blow: the same valve command from a lower start height.
    soft = HammerPlant(seed=1)
    soft.reset(ram_height_m=0.45, workpiece_height_m=0.18, servo_position_m=-0.03)
    soft_result = sc.blow_cycle(soft)
    hard_reduction = reductions[0]
    soft_reduction = soft.truth.last_blow_height_reduction_m
    assert soft_result["blow_energy_j"] < 0.5 * plant_at_top.truth.last_blow_energy_j
    assert 0.0 < soft_reduction < hard_reduction
    assert hard_reduction * wp.flow_stress_pa * first_area == pytest.approx(
        plant_at_top.truth.last_blow_energy_j, rel=0.25)


def test_pressures_positive_and_positions_within_stops_under_random_commands():
    rng = random.Random(7)
    plant = HammerPlant(seed=3)
    plant.reset(ram_height_m=0.5, workpiece_height_m=0.18)
    half = P.servo_cylinder.half_stroke_m
    for _ in range(60):
        current = rng.uniform(-20.0, 20.0)
        for _ in range(rng.randint(5, 60)):
            plant.step(current)
            tr = plant.truth
            assert tr.upper_pressure_pa >= 0.0 and tr.lower_pressure_pa > 0.0
            assert tr.accumulator_pressure_pa > 0.0 and tr.servo_chamber_pressure_pa >= 0.0
            assert 0.0 <= tr.ram_height_m <= TOP
            assert -half <= tr.servo_position_m <= half
            assert -1.0 <= tr.servo_valve_spool <= 1.0
            assert tr.workpiece_height_m >= P.workpiece.minimum_height_m
            assert all(math.isfinite(x) for x in (tr.ram_velocity_mps, tr.upper_pressure_pa))
    assert plant.truth.blow_count >= 1


def test_pump_recharges_the_accumulator_between_blows_and_droops_without_it(plant_at_top):
    sc.blow_cycle(plant_at_top)
    drooped = plant_at_top.truth.accumulator_pressure_pa
    assert drooped < P.accumulator.supply_pressure_pa - 0.2e6
    for _ in range(250):
        plant_at_top.step(sc.SAFE_MA)
    assert plant_at_top.truth.accumulator_pressure_pa > drooped + 0.2e6
    lost = HammerPlant(with_changes(P, accumulator={"pump_max_flow_m3ps": 1e-9}), seed=0)
    lost.reset(TOP, 0.18, -0.03)
    pressures = []
    for _ in range(3):
        sc.blow_cycle(lost)
        pressures.append(lost.truth.accumulator_pressure_pa)
    assert pressures[0] > pressures[1] > pressures[2]
