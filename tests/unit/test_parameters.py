"""The TOML loader: every set and thesis case loads, thesis values, derived values, errors."""

from __future__ import annotations

import math
import shutil

import pytest

from gyrostab import parameters as gp
from gyrostab.errors import ParameterError
from gyrostab.units import rpm_to_rad_s


def _all_sets():
    return [(block, name) for block in gp.BLOCK_NAMES for name in gp.available_sets(block)]


@pytest.mark.parametrize(("block", "set_name"), _all_sets())
def test_every_named_set_loads(block, set_name):
    record = gp.load(block, set_name)
    assert record.block == block
    assert type(record) is gp.params_class(block)


def test_every_block_has_a_default_set_listed_first():
    for block in gp.BLOCK_NAMES:
        assert gp.available_sets(block)[0] == "default"


@pytest.mark.parametrize("name", gp.thesis_case_names())
def test_every_thesis_case_loads(name):
    sc = gp.thesis_case(name)
    assert sc.name == name
    t0, t1 = sc.window
    assert 0 <= t0 < t1 <= sc.stop_time
    assert sc.description


def test_required_thesis_cases_exist_default_first():
    names = gp.thesis_case_names()
    assert names[0] == "default"
    required = {
        "lqr_1000", "lqr_1500", "lqr_2000", "pvpi_1000", "pvpi_1500", "pvpi_2000",
        "free_decay_lqr", "free_decay_pvpi", "chirp_identification", "undamped",
        "lqr_1000_tm125", "lqr_1500_tm125", "lqr_2000_tm125", "lqr_1000_tp",
        "pvpi_1000_tm125", "pvpi_1500_tm125", "pvpi_2000_tm125",
    }
    assert required <= set(names)


def test_default_thesis_case_is_lqr_1000():
    assert gp.thesis_case("default").params == gp.thesis_case("lqr_1000").params
    assert gp.system() == gp.thesis_case("lqr_1000").params
    assert gp.system(case="pvpi_1000") == gp.thesis_case("pvpi_1000").params


# ---------------------------------------------------------------------------- thesis values
def test_ship_identified_set_is_table_5_5_experimental():
    ship = gp.load("ship", "rig_identified")
    assert (ship.inertia, ship.damping, ship.stiffness) == (1.82, 1.41, 48.85)
    assert gp.load("ship") == ship


def test_ship_theoretical_set_is_derived_from_the_rig_within_0_1_percent():
    ship = gp.load("ship", "rig_theoretical")
    # 0.1 %: the brief's bound; eq 4.11/4.13 with Tables 3.1/3.2 give 0.04 % / 0.05 %.
    assert ship.inertia == pytest.approx(0.8615, rel=1e-3)
    assert ship.stiffness == pytest.approx(30.94, rel=1e-3)
    assert ship.damping == 0.0


def test_rig_data_matches_tables_3_1_and_3_2():
    rig = gp.rig()
    assert (rig.m1, rig.m2, rig.m3) == (6.931, 7.016, 3.43)
    assert rig.J3[2][2] == 0.01834
    assert rig.g11 == pytest.approx(0.10123, abs=1e-12)  # mm -> m, exact decimal
    assert rig.r21 == rig.g33 and rig.r12 == rig.g23  # the simplifications of eq 4.10


@pytest.mark.parametrize(("set_name", "rpm"), [("rpm1000", 1000), ("rpm1500", 1500),
                                               ("rpm2000", 2000)])
def test_gyro_speed_sets_are_in_rad_per_s(set_name, rpm):
    gyro = gp.load("gyro", set_name)
    assert gyro.target_spin_speed == pytest.approx(rpm_to_rad_s(rpm), rel=1e-15)  # rounding only
    assert gyro.spin_inertia == 0.01834


def test_controller_lqr_gains_in_our_sign_convention():
    thesis = {"lqr_exp5": (64.38, 8.89, 0.4082), "lqr_2000": (67.69, 8.41, 0.41),
              "lqr_1500": (66.40, 8.38, 0.4182), "lqr_exp1": (251.7, 92.2, 31.62)}
    for set_name, (k1, k2, k3) in thesis.items():
        c = gp.load("controller", set_name)
        assert (c.k_roll, c.k_roll_rate, c.k_precession) == (-k1, -k2, k3)
    assert gp.load("controller") == gp.load("controller", "lqr_exp5")


def test_controller_pvpi_sets():
    c = gp.load("controller", "pvpi")
    assert (c.mode, c.kp, c.kv, c.kt, c.ki, c.ke, c.kei) == ("pvpi", 9, 1, 5, 15, 0.1, 1)
    c54 = gp.load("controller", "pvpi_table54")
    assert (c54.kt, c54.ke) == (7, 0.01)


def test_motor_first_order_set_reproduces_table_5_2():
    m = gp.load("motor", "first_order")
    # dc_gain/(T s + 1) = 1/(0.013 s + 1.005)  <=>  T = 0.013/1.005, gain = 1/1.005
    assert m.model == "first_order"
    assert m.time_constant / m.dc_gain == pytest.approx(0.013, rel=1e-12)
    assert 1.0 / m.dc_gain == pytest.approx(1.005, rel=1e-12)


def test_sensor_noise_densities_are_the_mpu6050_values_in_si():
    s = gp.load("sensor")
    assert s.gyro_noise_density == pytest.approx(math.radians(0.005), rel=1e-12)
    assert s.accel_noise_density == pytest.approx(400e-6 * 9.80665, rel=1e-6)
    assert s.encoder_counts == 2000 and s.comp_gain == 0.98


def test_wave_gain_sets():
    assert [gp.load("wave", n).gain for n in ("tm1", "tm125", "tm15")] == [1.0, 1.25, 1.5]
    assert gp.load("wave", "none").signal == "none"
    chirp = gp.load("wave", "chirp")
    assert (chirp.signal, chirp.amplitude, chirp.f_start, chirp.f_end) == ("chirp", 1, 0.5, 2)


# ------------------------------------------------------------------------- thesis case facts
@pytest.mark.parametrize(
    ("name", "rpm", "gain", "enable", "window"),
    [
        ("lqr_1000", 1000, 1.0, 40, (70, 180)),
        ("pvpi_1000", 1000, 1.0, 40, (70, 180)),
        ("lqr_1500", 1500, 1.25, 70, (100, 180)),
        ("pvpi_1500", 1500, 1.25, 70, (100, 180)),
        ("lqr_2000", 2000, 1.5, 70, (110, 180)),
        ("pvpi_2000", 2000, 1.5, 70, (100, 180)),
        ("lqr_1000_tm125", 1000, 1.25, 40, (70, 180)),
        ("lqr_2000_tm125", 2000, 1.25, 100, (130, 180)),
        ("pvpi_2000_tm125", 2000, 1.25, 100, (130, 180)),
    ],
)
def test_thesis_test_cases(name, rpm, gain, enable, window):
    sc = gp.thesis_case(name)
    p = sc.params
    assert p.gyro.target_spin_speed == pytest.approx(rpm_to_rad_s(rpm), rel=1e-15)
    assert p.wave.gain == gain
    assert p.controller.enable_time == enable and p.controller.ramp_time == 30.0
    assert sc.window == window and sc.stop_time == 180.0
    assert p.controller.mode == ("lqr" if name.startswith("lqr") else "pvpi")


@pytest.mark.parametrize("name", gp.thesis_case_names())
def test_flywheel_reaches_speed_before_the_controller_starts(name):
    p = gp.thesis_case(name).params
    if p.controller.mode != "off" and p.gyro.spin_acceleration > 0:
        spin_up_time = p.gyro.target_spin_speed / p.gyro.spin_acceleration
        assert spin_up_time < p.controller.enable_time


def test_free_decay_thesis_cases():
    for name, mode in (("free_decay_lqr", "lqr"), ("free_decay_pvpi", "pvpi")):
        p = gp.thesis_case(name).params
        assert p.ship.initial_roll == pytest.approx(math.radians(20.0), rel=1e-15)
        assert p.wave.signal == "none"
        assert p.gyro.spin_acceleration == 0.0  # at speed from t = 0
        assert (p.controller.enable_time, p.controller.ramp_time) == (0.0, 0.0)
        assert p.controller.mode == mode


def test_chirp_and_undamped_cases_switch_the_controller_off():
    chirp = gp.thesis_case("chirp_identification").params
    assert chirp.controller.mode == "off" and chirp.wave.signal == "chirp"
    undamped = gp.thesis_case("undamped").params
    assert undamped.controller.mode == "off"
    assert undamped.wave == gp.thesis_case("lqr_1000").params.wave


def test_thesis_figures_are_attached():
    assert gp.thesis_case("lqr_1000").thesis["roll_rms_deg"] == 0.3497
    assert gp.thesis_case("pvpi_2000").thesis["power_area"] == 0.0411
    assert gp.thesis_case("lqr_2000").thesis["power_area_undamped"] == 0.4335
    assert gp.thesis_case("pvpi_1500").thesis["exp_precession_max_deg"] == 43.9544
    assert gp.thesis_case("free_decay_lqr").thesis == {}


# ---------------------------------------------------------------------------- SystemParams
def test_system_overrides_and_replace():
    base = gp.system()
    off = gp.system("default", controller__mode="off")
    assert off.controller.mode == "off" and off.ship == base.ship
    same = base.with_overrides({"controller.mode": "off"})
    assert same == off
    rig = base.replace("ship", model="rig")
    assert rig.ship.model == "rig"
    assert base.replace(block="ship", model="rig") == rig
    swapped = base.replace(ship=gp.load("ship", "rig_theoretical"))
    assert swapped.ship.damping == 0.0
    assert base.to_dict()["ship.inertia"] == 1.82


def test_override_errors_name_the_parameter():
    with pytest.raises(ParameterError, match=r"ship\.nonsense") as err:
        gp.system(**{"ship.nonsense": 1.0})
    assert err.value.name == "nonsense"
    with pytest.raises(ParameterError, match="inertia") as err:
        gp.system(ship__inertia=-1.0)
    assert err.value.block == "ship" and err.value.value == -1.0
    with pytest.raises(ParameterError, match="unknown block"):
        gp.system(**{"hull.inertia": 1.0})
    with pytest.raises(ParameterError, match="must be a ship parameter record"):
        gp.system().replace(ship=gp.load("wave"))


# ---------------------------------------------------------------------------- loader errors
@pytest.fixture
def data_dir(tmp_path):
    target = tmp_path / "data"
    shutil.copytree(gp.DATA_DIR, target)
    return target


def _append(path, text):
    path.write_text(path.read_text() + "\n" + text + "\n")


def test_unknown_set_names_block_and_lists_sets():
    with pytest.raises(ParameterError, match="rig_identified") as err:
        gp.load("ship", "no_such_set")
    assert (err.value.block, err.value.name, err.value.value) == ("ship", "set", "no_such_set")


def test_unknown_block():
    with pytest.raises(ParameterError, match="unknown block"):
        gp.load("hull")


def test_unknown_key_names_the_parameter(data_dir):
    _append(data_dir / "ship.toml", '[bad]\nbase = "default"\ninertai = 2.0')
    with pytest.raises(ParameterError, match=r"ship\.inertai = 2\.0: unknown parameter") as err:
        gp.load("ship", "bad", data_dir=data_dir)
    assert "set 'bad' of ship.toml" in str(err.value)


def test_missing_key_names_the_parameter(data_dir):
    text = (data_dir / "ship.toml").read_text().replace("damping = 1.41", "", 1)
    (data_dir / "ship.toml").write_text(text)
    with pytest.raises(ParameterError, match=r"ship\.damping = None: missing parameter"):
        gp.load("ship", "rig_identified", data_dir=data_dir)


def test_bad_value_names_parameter_and_value(data_dir):
    _append(data_dir / "ship.toml", '[bad]\nbase = "default"\ninertia = -1.82')
    with pytest.raises(ParameterError, match=r"ship\.inertia = -1\.82: must be > 0") as err:
        gp.load("ship", "bad", data_dir=data_dir)
    assert err.value.value == -1.82
    _append(data_dir / "ship.toml", '[bad2]\nbase = "default"\nmodel = "cubic"')
    with pytest.raises(ParameterError, match=r"ship\.model = 'cubic': must be one of"):
        gp.load("ship", "bad2", data_dir=data_dir)


def test_malformed_toml_names_the_file(data_dir):
    _append(data_dir / "wave.toml", "[broken\nhs = ")
    with pytest.raises(ParameterError, match=r"wave\.toml.*malformed TOML") as err:
        gp.load("wave", data_dir=data_dir)
    assert err.value.block == "wave" and err.value.name == "wave.toml"


def test_circular_and_unknown_base(data_dir):
    _append(data_dir / "ship.toml", '[a]\nbase = "b"\n[b]\nbase = "a"')
    with pytest.raises(ParameterError, match="circular base chain a -> b -> a"):
        gp.load("ship", "a", data_dir=data_dir)
    _append(data_dir / "ship.toml", '[c]\nbase = "nowhere"')
    with pytest.raises(ParameterError, match="unknown base") as err:
        gp.load("ship", "c", data_dir=data_dir)
    assert err.value.value == "nowhere"


def test_derive_must_name_a_public_function(data_dir):
    _append(data_dir / "ship.toml", '[d]\nbase = "default"\ninertia = { derive = "os_system" }')
    with pytest.raises(ParameterError, match="no public function 'os_system'"):
        gp.load("ship", "d", data_dir=data_dir)


def test_rig_errors_name_the_parameter(data_dir):
    text = (data_dir / "rig.toml").read_text().replace("m2 = 7.016", "m2 = -7.016")
    (data_dir / "rig.toml").write_text(text)
    with pytest.raises(ParameterError, match=r"rig\.m2 = -7\.016: must be > 0"):
        gp.rig(data_dir=data_dir)
    # the derived ship set reports the rig problem too
    with pytest.raises(ParameterError, match=r"rig\.m2"):
        gp.load("ship", "rig_theoretical", data_dir=data_dir)


def test_thesis_case_errors(data_dir):
    with pytest.raises(ParameterError, match="unknown thesis case"):
        gp.thesis_case("lqr_3000")
    _append(data_dir / "thesis_cases.toml", '[w]\nbase = "lqr_1000"\nwindow = [150.0, 200.0]')
    with pytest.raises(ParameterError, match=r"thesis_case\.w\.window"):
        gp.thesis_case("w", data_dir=data_dir)
    _append(data_dir / "thesis_cases.toml", '[s]\nbase = "lqr_1000"\nsets = { gyro = "rpm9000" }')
    with pytest.raises(ParameterError, match=r"gyro\.set = 'rpm9000'"):
        gp.thesis_case("s", data_dir=data_dir)
    _append(data_dir / "thesis_cases.toml", '[k]\nbase = "lqr_1000"\nstoptime = 10.0')
    with pytest.raises(ParameterError, match=r"thesis_case\.k\.stoptime.*unknown thesis case key"):
        gp.thesis_case("k", data_dir=data_dir)


def test_the_design_plant_follows_the_ship_unless_set_on_purpose():
    from gyrostab import controller

    case = gp.thesis_case("lqr_1500").params
    c = case.controller
    assert c.design_plant_from_ship
    assert (c.design_inertia, c.design_damping, c.design_stiffness) == (
        case.ship.inertia, case.ship.damping, case.ship.stiffness)
    # L of the gyro after spin-up: 1500 rpm here, the controller set repeats no number
    assert c.design_angular_momentum == case.gyro.spin_inertia * case.gyro.target_spin_speed
    # a sweep of the ship's inertia moves the design plant, and so a designed gain, with it
    swept = [case.with_overrides({"ship.inertia": i, "controller.lqr_from_design": True})
             for i in (1.0, 1.82, 3.0)]
    assert [p.controller.design_inertia for p in swept] == [1.0, 1.82, 3.0]
    gains = [controller.state_feedback_gain(p.controller) for p in swept]
    assert len(set(gains)) == 3
    for p, gain in zip(swept, gains, strict=True):
        plant = controller.ShipPlant(p.ship.inertia, p.ship.damping, p.ship.stiffness,
                                     c.design_angular_momentum, 1)
        q = (c.q_roll, c.q_roll_rate, c.q_precession)
        assert gain == tuple(controller.lqr_design(q, c.r_rate, plant).gain)
    # a design plant set on purpose (override or replace) stays where it was put
    own = case.with_overrides({"ship.inertia": 3.0, "controller.design_inertia": 2.5})
    assert own.controller.design_inertia == 2.5 and not own.controller.design_plant_from_ship
    kept = case.replace("controller", design_damping=0.5).with_overrides({"ship.damping": 9.0})
    assert kept.controller.design_damping == 0.5
    # the FMU-level overrides that turn the case into the swept point include the plant
    assert swept[2].differences(case) == {"ship.inertia": 3.0, "controller.design_inertia": 3.0,
                                          "controller.lqr_from_design": True}
