"""The parameter service: PARAM_REQUEST_LIST / READ / SET as PX4 answers them, and what a
parameter change does to the vehicle (inner-loop gains, the position controller's
limits, the SIM_* disturbances, the mocap stream)."""

from __future__ import annotations

from dataclasses import replace
from typing import Any

from groundctl.control.types import ConfigError
from labspec.px4_params import AXES, DISTURBANCE_PARAMS, INT32, decode_value, encode_value
from sim_bridge.inner.attitude import InnerLoopConfig, PX4AttitudeGains, inner_gains
from sim_bridge.mavlink.wire import Link


class ParameterService:
    """Mixin of :class:`~sim_bridge.mavlink.vehicle.PX4Vehicle`: owns nothing; reads
    and writes its ``params`` table and applies values to its ``sim``."""

    def _apply_inner_params_from_config(self) -> None:
        """Publish the configured inner loop's gains as the parameter values."""
        cfg = self.inner_config
        self.params.set("SIM_INNER_LOOP", {"cfo": 0, "ieso": 1, "px4": 2}[cfg.kind])
        for axis, i in AXES:
            self.params.set(f"MCPCC_{axis}_K1", cfg.mcpcc.k1[i])
            self.params.set(f"MCPCC_{axis}_K2", cfg.mcpcc.k2[i])
            self.params.set(f"MCPCC_{axis}_HOD_C", cfg.mcpcc.hod_c[i])
            self.params.set(f"MCPCC_{axis}_OBS_W", cfg.mcpcc.observer_omega[i])

    def _inner_config_from_params(self) -> InnerLoopConfig:
        p = self.params

        def triple(fmt: str) -> tuple[float, float, float]:
            return (p[fmt.format("R")], p[fmt.format("P")], p[fmt.format("Y")])

        kind = ("cfo", "ieso", "px4")[int(p["SIM_INNER_LOOP"])]
        mcpcc = replace(
            self.inner_config.mcpcc,
            k1=triple("MCPCC_{}_K1"),
            k2=triple("MCPCC_{}_K2"),
            hod_c=triple("MCPCC_{}_HOD_C"),
            observer_omega=triple("MCPCC_{}_OBS_W"),
        )
        px4 = PX4AttitudeGains(
            attitude_p=(p["MC_ROLL_P"], p["MC_PITCH_P"], p["MC_YAW_P"]),
            yaw_weight=p["MC_YAW_WEIGHT"],
            rate_p=(p["MC_ROLLRATE_P"], p["MC_PITCHRATE_P"], p["MC_YAWRATE_P"]),
            rate_i=(p["MC_ROLLRATE_I"], p["MC_PITCHRATE_I"], p["MC_YAWRATE_I"]),
            rate_d=(p["MC_ROLLRATE_D"], p["MC_PITCHRATE_D"], p["MC_YAWRATE_D"]),
        )
        return replace(self.inner_config, kind=kind, mcpcc=mcpcc, px4=px4)

    def set_param(self, name: str, value: float) -> None:
        """Validate, store and apply; on an invalid value nothing changes (ConfigError)."""
        old = self.params[name]
        self.params.set(name, value)
        if name == "SIM_INNER_LOOP" or name.startswith(("MCPCC_", "MC_")):
            try:
                config = self._inner_config_from_params()
                gains = inner_gains(config, self.vehicle)
            except ConfigError:
                self.params.set(name, old)
                raise
            if config.kind != self.inner_config.kind:
                self.sim.inner_state[:] = 0.0
            self.inner_config = config
            self.sim.gains = gains
        if name in ("MPC_THR_HOVER", "MPC_TILTMAX_AIR"):
            self.autopilot.controller = None  # rebuilt with the new values when next needed
        if name in DISTURBANCE_PARAMS:
            self._apply_disturbance_param(name)
        if name == "SIM_MOCAP_ON" and self.mocap is not None:
            self.mocap.streaming = bool(value)

    def _apply_disturbance_param(self, name: str) -> None:
        p = self.params
        values = {n: p[n] for n in DISTURBANCE_PARAMS}
        start = self.options.simulation.initial_position
        self.sim.apply_disturbance_param(name, values, start, self.options.seed)

    def _on_param_request_list(self, link: Link, msg: Any) -> None:
        for name in self.params.names():
            self._param_value(link, name)

    def _on_param_request_read(self, link: Link, msg: Any) -> None:
        names = self.params.names()
        name = msg.param_id if msg.param_index < 0 else None
        if name is None and 0 <= msg.param_index < len(names):
            name = names[msg.param_index]
        if name in self.params.values:
            self._param_value(link, name)
        else:
            link.stats.rejected += 1

    def _on_param_set(self, link: Link, msg: Any) -> None:
        name = msg.param_id
        if name not in self.params.values:
            self._refuse("PARAM_SET: unknown parameter", f"Parameter {name[:30]} unknown")
            return
        spec = self.params.spec(name)
        value = (
            decode_value(msg.param_value, spec.kind)
            if msg.param_type == INT32 or spec.kind == INT32
            else msg.param_value
        )
        try:
            self.set_param(name, value)
        except ConfigError as err:
            link.stats.rejected += 1
            self._refuse(f"PARAM_SET {name}: rejected", f"{name} rejected: {err}"[:50])
        for each in self.links:
            self._param_value(each, name)

    def _param_value(self, link: Link, name: str) -> None:
        spec = self.params.spec(name)
        link.send(
            link.conn.mav.param_value_encode(
                name.encode(), encode_value(self.params[name], spec.kind), spec.kind,
                len(self.params), self.params.index(name),
            )
        )  # fmt: skip
