"""Outer-loop controllers by name: the one place CLI, missions and reports look them up."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from groundctl.control.baselines.ladrc import LADRCConfig, LADRCPositionController
from groundctl.control.baselines.nladrc import NLADRCConfig, NLADRCPositionController
from groundctl.control.baselines.nlmpc import NLMPCConfig, NLMPCPositionController
from groundctl.control.baselines.px4_pid import PX4PIDConfig, PX4PIDPositionController
from groundctl.control.observers import CFO2, IESO
from groundctl.control.onboard import OnboardConfig, ReferenceStream
from groundctl.control.outer import MCPCCConfig, MCPCCPositionController, OuterLoopController
from groundctl.control.types import ConfigError, KnownModel, OutputLimits, vec3


def _cfo_mcpcc(config: Any, model: KnownModel, dt: float) -> OuterLoopController:
    return MCPCCPositionController(config, model, dt, CFO2(vec3(config.observer_omega, "ω"), dt))


def _ieso_mcpcc(config: Any, model: KnownModel, dt: float) -> OuterLoopController:
    return MCPCCPositionController(config, model, dt, IESO(vec3(config.observer_omega, "ω"), dt))


@dataclass(frozen=True)
class ControllerSpec:
    """A named outer-loop controller: its config type, factory and loop rate."""

    name: str
    summary: str
    config_type: type
    build: Callable[[Any, KnownModel, float], OuterLoopController]
    rate_hz: float = 100.0
    """Default outer-loop rate; faster where the published gains need it."""
    onboard: bool = False
    """The vehicle's own controller flies what is streamed (position setpoints, at the
    fixed rate): nothing of groundctl's to check against the attitude loop."""
    observer: bool = True
    """Has a disturbance observer (its bandwidth is a tuning axis of its own)."""


CONTROLLERS: dict[str, ControllerSpec] = {
    spec.name: spec
    for spec in (
        ControllerSpec(
            "cfo-mcpcc",
            "position P + velocity MCPCC with CFO2 (the paper's)",
            MCPCCConfig,
            _cfo_mcpcc,
        ),
        ControllerSpec(
            "ieso-mcpcc",
            "position P + velocity MCPCC with the Type-II IESO",
            MCPCCConfig,
            _ieso_mcpcc,
        ),
        ControllerSpec(
            "ladrc", "LADRC, eq. (48), linear ESO", LADRCConfig, LADRCPositionController
        ),
        ControllerSpec(
            "nladrc",
            "Han's NLADRC: fhan TD + NLSEF + fal NESO",
            NLADRCConfig,
            NLADRCPositionController,
            rate_hz=250.0,
        ),
        ControllerSpec(
            "nlmpc", "input-bounded MPC, N = 10 (Table 3)", NLMPCConfig, NLMPCPositionController
        ),
        ControllerSpec(
            "px4-pid",
            "PX4's cascaded position/velocity PID, PX4 defaults",
            PX4PIDConfig,
            PX4PIDPositionController,
            observer=False,
        ),
    )
}
"""groundctl's own outer-loop controllers: what the bench, campaigns and checks compare."""

ONBOARD: dict[str, ControllerSpec] = {
    "px4-position": ControllerSpec(
        "px4-position",
        "the autopilot's own position controller, fed the reference (PX4's mc_pos_control)",
        OnboardConfig,
        ReferenceStream,
        onboard=True,
        observer=False,
    )
}
"""Controllers on the vehicle, flown from groundctl's reference (``groundctl fly``)."""

FLIGHT_CONTROLLERS: dict[str, ControllerSpec] = CONTROLLERS | ONBOARD
"""Every controller a flight can name."""


ADDITIONS: dict[str, dict[str, str]] = {
    "ladrc": {"velocity_feedforward": "v_d feed-forward"},
    "nlmpc": {"offset_free": "offset-free LESO", "reference_acceleration": "a_d"},
    "px4-pid": {"reference_acceleration": "a_d"},
}
"""Options that give a controller something the paper does not (every controller is
given ``p_d`` and ``v_d``, as MCPCC is): each one set makes a labelled variant."""


def variant_label(name: str, config: Any) -> str:
    """``name``, or ``name + what it adds`` for a variant (:data:`ADDITIONS`)."""
    added = [label for key, label in ADDITIONS.get(name, {}).items() if getattr(config, key)]
    return " + ".join([name, *added])


def controller_spec(name: str) -> ControllerSpec:
    """The spec for ``name``, or a ConfigError listing the known names."""
    try:
        return FLIGHT_CONTROLLERS[name]
    except KeyError:
        known = ", ".join(FLIGHT_CONTROLLERS)
        raise ConfigError(f"unknown controller {name!r}; known: {known}") from None


def _convert(field_type: Any, value: Any, where: str) -> Any:
    if field_type in (OutputLimits, "OutputLimits"):
        if isinstance(value, OutputLimits):
            return value
        if not isinstance(value, Mapping):
            raise ConfigError(f"{where} must be a table of limits, got {value!r}")
        return _replace(OutputLimits(), value, where)
    if isinstance(value, list):
        return tuple(value)
    return value


def _replace(base: Any, overrides: Mapping[str, Any], where: str) -> Any:
    fields = {f.name: f for f in dataclasses.fields(base)}
    unknown = sorted(set(overrides) - set(fields))
    if unknown:
        raise ConfigError(
            f"{where}: unknown parameter(s) {', '.join(unknown)}; valid: {', '.join(fields)}"
        )
    changes = {
        key: _convert(fields[key].type, value, f"{where}.{key}") for key, value in overrides.items()
    }
    try:
        return dataclasses.replace(base, **changes)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{where}: {exc}") from None


def make_config(name: str, overrides: Mapping[str, Any] | None = None) -> Any:
    """The controller's default config (paper / PX4 values) with ``overrides`` applied."""
    spec = controller_spec(name)
    return _replace(spec.config_type(), overrides or {}, name)


def with_overrides(config: Any, overrides: Mapping[str, Any], where: str) -> Any:
    """``config`` with ``overrides`` applied and validated (lists become tuples)."""
    return _replace(config, overrides, where)


def make_controller(
    name: str, model: KnownModel, dt: float | None = None, config: Any = None
) -> OuterLoopController:
    """Build controller ``name`` for ``model`` at step ``dt`` (default: its ``rate_hz``)."""
    spec = controller_spec(name)
    if config is None:
        config = spec.config_type()
    elif not isinstance(config, spec.config_type):
        raise ConfigError(
            f"{name} takes a {spec.config_type.__name__}, got {type(config).__name__}"
        )
    step = 1.0 / spec.rate_hz if dt is None else dt
    try:
        return spec.build(config, model, step)
    except ConfigError as exc:
        raise ConfigError(f"{name} at {1.0 / step:g} Hz: {exc}") from None


def scaled_overrides(name: str, s: float, o: float, base: Any = None) -> dict[str, Any]:
    """Config overrides for ``name`` with feedback bandwidth × ``s`` and observer
    bandwidth × ``o`` from ``base`` (default: the published config): gains that are
    rates scale by the factor, products of two rates by its square (an ESO's β2 = ω²,
    β3 = ω³), time constants by its inverse. The bench's bounded re-tune and the
    stability check's suggestions search this family."""
    base = make_config(name) if base is None else base
    if name in ("cfo-mcpcc", "ieso-mcpcc"):
        return {
            "k_p": [k * s for k in base.k_p],
            "k_v": [k * s for k in base.k_v],
            "hod_c": [c * s for c in base.hod_c],
            "observer_omega": [w * o for w in base.observer_omega],
        }
    if name == "ladrc":
        b1, b2 = base.eso_betas
        return {"k_a1": base.k_a1 * s, "k_a2": base.k_a2 * s, "eso_betas": [b1 * o, b2 * o * o]}
    if name == "nladrc":
        return {
            "h_nlsef": base.h_nlsef / s,
            "beta01": base.beta01 * o,
            "beta02": base.beta02 * o**2,
            "beta03": base.beta03 * o**3,
        }
    if name == "nlmpc":
        b1, b2 = base.disturbance_betas
        return {"r_input": base.r_input / s**2, "disturbance_betas": [b1 * o, b2 * o * o]}
    if name == "px4-pid":  # no observer: o has no meaning, the search is over s alone
        keys = ("xy_p", "z_p", "xy_vel_p", "xy_vel_i", "xy_vel_d", "z_vel_p", "z_vel_i", "z_vel_d")
        return {key: getattr(base, key) * s for key in keys}
    raise ConfigError(f"no bandwidth scaling for controller {name!r}")
