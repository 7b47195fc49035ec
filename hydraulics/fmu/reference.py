"""The reference cylinder FMU's parameters (``hydraulics/fmus/hydraulic_cylinder/``) for a model cylinder's config,
and where its mappings and builds are."""

from __future__ import annotations

import pathlib

from ..components import CylinderConfig, SupplyConfig, ValveConfig

__all__ = ["REFERENCE_BUILD_DIR", "REFERENCE_MAPPING", "REFERENCE_MACHINE_MAPPING", "REFERENCE_PARAMETER_NAMES",
           "reference_cylinder_parameters"]

_FMUS = pathlib.Path(__file__).resolve().parent.parent / "fmus"
#: The single-FMU mapping of the reference cylinder FMU.
REFERENCE_MAPPING = _FMUS / "hydraulic_cylinder.toml"
#: The machine mapping: the reference cylinder FMU on the crane's four cylinder functions, sized by the host.
REFERENCE_MACHINE_MAPPING = _FMUS / "reference_machine.toml"
#: Where the reference FMUs are built on demand (``hydraulics.fmus.build``).
REFERENCE_BUILD_DIR = _FMUS / "build"


def reference_cylinder_parameters(cfg: CylinderConfig, supply: SupplyConfig) -> dict[str, float]:
    """FMU parameter values (SI) of the reference FMU equal to a model CylinderConfig + SupplyConfig."""
    v, fl, fr, es = cfg.valve, cfg.fluid, cfg.friction, cfg.end_stop
    return {
        "bore_m": cfg.bore_m, "rod_m": cfg.rod_m, "stroke_m": cfg.stroke_m,
        "hose_volume_a_m3": cfg.hose_volume_a_m3, "hose_volume_b_m3": cfg.hose_volume_b_m3,
        "internal_leakage_m3_s_pa": cfg.internal_leakage_m3_s_pa, "load_holding_a": float(cfg.load_holding_a),
        "load_holding_b": float(cfg.load_holding_b), "oil_bulk_modulus_pa": fl.oil_bulk_modulus_pa,
        "cylinder_bulk_modulus_pa": fl.cylinder_bulk_modulus_pa, "hose_bulk_modulus_pa": fl.hose_bulk_modulus_pa,
        "cavitation_floor_pa": fl.cavitation_floor_pa, "cavitation_transition_pa": fl.cavitation_transition_pa,
        "min_modulus_fraction": fl.min_modulus_fraction, "rated_flow_m3_s": v.rated_flow_m3_s,
        "rated_pressure_drop_pa": v.rated_pressure_drop_pa, "meter_out_factor": v.meter_out_factor,
        "deadband": v.deadband, "spool_bandwidth_hz": v.spool_bandwidth_hz, "spool_damping": v.spool_damping,
        "laminar_transition_pa": v.laminar_transition_pa, "spool_leakage_m3_s_pa": v.spool_leakage_m3_s_pa,
        "friction_coulomb_n": fr.coulomb, "friction_static_n": fr.static,
        "friction_stribeck_velocity_m_s": fr.stribeck_velocity, "friction_tanh_velocity_m_s": fr.tanh_velocity,
        "friction_viscous_n_s_m": fr.viscous, "end_stop_stiffness_n_m": es.stiffness,
        "end_stop_damping_n_s_m": es.damping, "end_stop_cushion_m": es.cushion_length,
        "system_pressure_pa": supply.system_pressure_pa, "relief_pressure_pa": supply.relief_pressure_pa,
        "margin_pressure_pa": supply.margin_pressure_pa, "pump_max_flow_m3_s": supply.max_flow_m3_s,
        "tank_pressure_pa": supply.tank_pressure_pa, "max_substep_s": cfg.max_substep_s,
        "newton_iterations": float(cfg.newton_iterations),
    }


#: The parameter names :func:`reference_cylinder_parameters` sets, the same for every config (read off an arbitrary
#: valid one).
REFERENCE_PARAMETER_NAMES: tuple[str, ...] = tuple(reference_cylinder_parameters(
    CylinderConfig(bore_m=0.1, rod_m=0.05, stroke_m=1.0, valve=ValveConfig(rated_flow_m3_s=1.0e-3)), SupplyConfig()))
