"""[rig] table: presets, validation with field paths, units, firmware settings, tank mix."""

from __future__ import annotations

import math
import tomllib
from importlib import resources

import pytest
from pydantic import ValidationError

from firmware_cfg import RigConfig, RigError, load_rig
from firmware_cfg import config as cfgmod
from firmware_cfg.config import PRESETS, load_preset, preset_table, validation_messages
from firmware_cfg.settings import firmware_settings, klipper_fragment, marlin_preamble
from firmware_cfg.tank import solution_density, tank_mix


def test_empty_table_is_the_lab_tank_rig():
    assert RigConfig() == RigConfig.model_validate({}) == load_preset("lab-tank")
    assert RigConfig.model_validate(None) == RigConfig()
    assert RigConfig().inflation.medium == "immersion-liquid"


def test_class_defaults_equal_the_shipped_lab_tank_file():
    table = preset_table("lab-tank")
    sections = {
        "serial": cfgmod.SerialConfig, "syringe": cfgmod.PumpConfig, "puncture": cfgmod.PunctureConfig,
        "uv": cfgmod.UVConfig, "cooling": cfgmod.CoolingConfig, "polymer": cfgmod.PolymerConfig,
        "process": cfgmod.ProcessConfig, "tank": cfgmod.TankConfig, "firmware": cfgmod.FirmwareConfig,
    }
    for key, cls in sections.items():
        assert cls.model_validate(table[key]) == cls(), key
    assert cfgmod.InflationConfig.model_validate(table["inflation"]) == cfgmod.InflationConfig()


@pytest.mark.parametrize("name", PRESETS)
def test_presets_load_by_name_and_from_file(name, tmp_path):
    rig = load_preset(name)
    assert rig.preset == name
    text = resources.files("firmware_cfg").joinpath("rigs", f"{name}.toml").read_text()
    path = tmp_path / "rig.toml"
    path.write_text(text)
    assert load_rig(path) == rig
    assert tomllib.loads(text)["rig"]["preset"] == name


def test_orbit_preset_is_gas_without_tank_and_cools():
    rig = load_preset("orbit")
    assert rig.inflation.medium == "gas" and not rig.tank.enabled and rig.cooling_active
    assert not RigConfig().cooling_active


def test_override_on_top_of_a_preset_keeps_the_rest():
    rig = RigConfig.model_validate({"preset": "orbit", "syringe": {"bore_mm": 30.0}})
    orbit = load_preset("orbit")
    assert rig.syringe.bore_mm == 30.0
    assert rig.syringe.stroke_mm == orbit.syringe.stroke_mm
    assert rig.uv == orbit.uv


def test_every_field_has_a_description():
    def walk(model):
        for name, info in model.model_fields.items():
            assert info.description, f"{model.__name__}.{name} has no description"
            ann = info.annotation
            if isinstance(ann, type) and issubclass(ann, cfgmod._Section):
                walk(ann)

    walk(RigConfig)


def test_bad_value_error_carries_the_field_path_and_range():
    with pytest.raises(ValidationError) as info:
        RigConfig.model_validate({"syringe": {"bore_mm": -1.0}})
    messages = validation_messages(info.value)
    assert messages == ["rig.syringe.bore_mm: Input should be greater than 0"]
    with pytest.raises(ValidationError) as info:
        RigConfig.model_validate({"tank": {"temperature_c": 40.0}})
    assert "rig.tank.temperature_c: Input should be less than or equal to 30" in validation_messages(info.value)


def test_missing_unit_and_unknown_keys_are_rejected():
    with pytest.raises(ValidationError) as info:
        RigConfig.model_validate({"syringe": {"bore": 29.0}})
    (message,) = validation_messages(info.value)
    assert message.startswith("rig.syringe: 'bore' has no unit; write 'bore_mm'")
    with pytest.raises(ValidationError) as info:
        RigConfig.model_validate({"uv": {"irradiance": 50}})
    assert "irradiance_mw_cm2" in validation_messages(info.value)[0]
    with pytest.raises(ValidationError) as info:
        RigConfig.model_validate({"uv": {"colour": "blue"}})
    assert validation_messages(info.value)[0].startswith("rig.uv.colour:")
    with pytest.raises(ValidationError):
        RigConfig.model_validate({"preset": "moon"})
    with pytest.raises(ValidationError):
        RigConfig.model_validate({"inflation": {"medium": "honey"}})


def test_config_is_frozen():
    rig = RigConfig()
    with pytest.raises(ValidationError):
        rig.syringe.bore_mm = 3.0  # type: ignore[misc]


def test_firmware_settings_by_hand():
    rig = RigConfig.model_validate({"syringe": {"bore_mm": 20.0, "lead_mm": 8.0, "microsteps": 32}})
    fw = firmware_settings(rig)
    spmm = 200 * 32 / 8.0
    area = math.pi * 10.0**2
    assert fw.polymer.steps_per_mm == pytest.approx(spmm)
    assert fw.polymer.steps_per_ml == pytest.approx(spmm / (area / 1000.0))
    assert fw.polymer.capacity_mm3 == pytest.approx(area * 100.0)
    assert fw.polymer.max_feed_mm_min == pytest.approx(min(120.0, 60 * 40000 / spmm))
    pre = marlin_preamble(rig, fw)
    assert "M92 T0 E800.0000" in pre and "M203 T0 E2.0000" in pre and "M771 T0 S0 L100.0000" in pre
    assert "M92 T1 E1600.0000" in pre
    kl = klipper_fragment(rig, fw)
    assert "[manual_stepper polymer_syringe]" in kl and "rotation_distance: 8.0000" in kl
    assert "microsteps: 32" in kl and "velocity: 2.0000" in kl


def test_step_rate_limits_the_feed():
    rig = RigConfig.model_validate({"syringe": {"max_step_rate_hz": 1000.0}})
    fw = firmware_settings(rig)
    assert fw.polymer.max_feed_mm_min == pytest.approx(60 * 1000 / 1600)


def test_flow_beyond_the_feed_limit_is_refused():
    rig = RigConfig.model_validate({"syringe": {"flow_ml_min": 100.0}})
    with pytest.raises(RigError, match=r"rig\.syringe\.flow_ml_min: 100\.00 ml/min .*max_feed_mm_min = 120\.0"):
        firmware_settings(rig)


# Reference densities of aqueous glycerol at 20 °C (CRC Handbook, "Concentrative properties of aqueous
# solutions"; Glycerine Producers' Association 1963): mass fraction -> kg/m³.
@pytest.mark.parametrize(
    "w, rho",
    [(0.0, 998.2), (0.2, 1047.0), (0.4, 1099.3), (0.6, 1153.8), (0.8, 1208.5), (1.0, 1261.0)],
)
def test_volk_kaehler_density_matches_tables(w, rho):
    assert solution_density(w, 20.0) == pytest.approx(rho, abs=1.5)


def test_tank_mix_inverts_the_correlation_and_sums_to_the_volume():
    mix = tank_mix(1100.0, 20.0, 40.0)
    assert solution_density(mix.mass_fraction, 20.0) == pytest.approx(1100.0, abs=1e-6)
    assert mix.glycerol_kg + mix.water_kg == pytest.approx(1100.0 * 40.0 / 1000.0)
    assert 0.39 < mix.mass_fraction < 0.42
    warmer = tank_mix(1100.0, 28.0, 40.0)
    assert warmer.mass_fraction > mix.mass_fraction  # warmer liquid is lighter: more glycerol needed


def test_tank_mix_out_of_range():
    with pytest.raises(RigError, match=r"rig\.polymer\.density_kg_m3: 1300\.0 kg/m³ cannot be matched"):
        tank_mix(1300.0, 20.0, 10.0)
    with pytest.raises(RigError, match=r"rig\.tank\.temperature_c"):
        tank_mix(1100.0, 40.0, 10.0)
