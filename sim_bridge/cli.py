"""``sim-bridge``: the simulated PX4 vehicle's command line (DESIGN 7)."""

from __future__ import annotations

import argparse
import os
import signal
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import replace
from types import FrameType

from groundctl.control.types import ConfigError
from labspec.arguments import NON_NEGATIVE, PORT, POSITIVE, SEED, number, whole
from labspec.priority import VEHICLE_NICENESS, set_niceness
from labspec.vehicle import PRESETS, Vehicle, load_vehicle
from sim_bridge.disturbances.payloads import RigidPayload, SlungPayload, midpoint_of_motors_1_4
from sim_bridge.disturbances.wind import ConstantWind, Dryden, FanJet, WindSource, WindTunnel
from sim_bridge.inner.attitude import InnerLoopConfig
from sim_bridge.mocap.server import MocapOptions
from sim_bridge.sim import Payload, SimulationConfig

SCENARIOS = {
    "calm": "no wind, no payload",
    "breeze": "2 m/s from the south with light Dryden turbulence",
    "gusty": "moderate Dryden turbulence (30 kt at 20 ft)",
    "fan": "the paper's industrial fan 1 m away on x, 4.5 m/s at the vehicle",
    "tunnel": "wind-tunnel vehicle on a stand in a level-4 (6 m/s) section",
    "slung-load": "0.5 kg hanging 0.15 m below the centre",
    "side-payload": "0.2 kg on a 0.4 m wire at the midpoint of motors 1 and 4",
}


def _triple(text: str) -> tuple[float, float, float]:
    parts = text.split(",")
    if len(parts) != 3:
        raise argparse.ArgumentTypeError(f"expected three comma-separated numbers, got {text!r}")
    try:
        a, b, c = (float(p) for p in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not numbers: {text!r}") from None
    return a, b, c


def _payload(text: str) -> tuple[str, Payload]:
    kind, *rest = text.split(":")
    try:
        if kind == "slung" and len(rest) in (2, 3):
            attach = _triple(rest[2]) if len(rest) == 3 else (0.0, 0.0, 0.0)
            return "slung", SlungPayload(float(rest[0]), float(rest[1]), attach)
        if kind == "rigid" and len(rest) == 2:
            return "rigid", RigidPayload(float(rest[0]), _triple(rest[1]))
    except (ValueError, ConfigError) as err:
        raise argparse.ArgumentTypeError(f"payload {text!r}: {err}") from None
    raise argparse.ArgumentTypeError(
        f"payload {text!r}: use slung:MASS:LENGTH[:X,Y,Z] or rigid:MASS:X,Y,Z"
    )


def _param(text: str) -> tuple[str, float]:
    name, sep, value = text.partition("=")
    try:
        return name.strip(), float(value) if sep else float("nan")
    except ValueError:
        raise argparse.ArgumentTypeError(f"--param needs NAME=VALUE, got {text!r}") from None


def _mavlink_url(text: str) -> str:
    """A MAVLink endpoint sim-bridge can open: udpout:/udpin:/tcp:/tcpin:HOST:PORT."""
    scheme, _, rest = text.partition(":")
    host, _, port = rest.rpartition(":")
    if text == "none" or (
        scheme in ("udpout", "udpin", "udp", "tcp", "tcpin") and host and port.isdigit()
        and 0 < int(port) < 65536
    ):  # fmt: skip
        return text
    raise argparse.ArgumentTypeError(
        f"{text!r} is not a MAVLink endpoint: use udpout:HOST:PORT (send to a ground "
        "station), udpin:HOST:PORT, tcp:HOST:PORT or tcpin:HOST:PORT"
    )


def add_mocap_arguments(parser: argparse.ArgumentParser, group: argparse._ArgumentGroup) -> None:
    """The NatNet stream's options, shared by ``sim-bridge`` and ``sim-bridge px4-lab``."""
    group.add_argument(
        "--mocap",
        default="natnet://127.0.0.1",
        metavar="none|natnet://HOST[:PORT]",
        help="emit the pose as OptiTrack Motive does: NatNet 4.1, command port 1510, "
        "multicast 239.255.42.99:1511 on HOST's interface (default: natnet://127.0.0.1)",
    )
    mocap = parser.add_argument_group("motion capture")
    mocap.add_argument(
        "--mocap-rate", type=number(1.0, 1000.0), default=120.0, metavar="HZ", help="default: 120"
    )
    mocap.add_argument("--mocap-up", choices=("y", "z"), default="y", help="Motive's up axis")
    mocap.add_argument(
        "--mocap-yaw",
        type=number(-360.0, 360.0),
        default=0.0,
        metavar="DEG",
        help="the mocap world turned DEG about down from north (default 0)",
    )
    mocap.add_argument(
        "--mocap-body-yaw",
        type=number(-360.0, 360.0),
        default=0.0,
        metavar="DEG",
        help="the rigid body's forward axis DEG right of the vehicle's nose (default 0)",
    )
    mocap.add_argument("--mocap-data-port", type=PORT, default=1511, metavar="PORT")
    mocap.add_argument("--mocap-unicast", action="store_true", help="unicast to connected clients")
    mocap.add_argument(
        "--mocap-noise", type=number(0.0, 1000.0), default=0.3, metavar="MM", help="σ, default 0.3"
    )
    mocap.add_argument(
        "--mocap-latency", type=number(0.0, 1000.0), default=5.0, metavar="MS", help="default 5"
    )
    mocap.add_argument(
        "--mocap-drop", type=number(0.0, 1.0), default=0.0, metavar="P", help="frame loss"
    )
    mocap.add_argument(
        "--mocap-occlusions", type=NON_NEGATIVE, default=0.0, metavar="N", help="bursts per minute"
    )
    mocap.add_argument("--mocap-body", default="vehicle", metavar="NAME", help="rigid-body name")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="sim-bridge",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description=(
            "A simulated PX4 quadrotor. It speaks MAVLink 2 the way PX4 SITL does, so\n"
            "groundctl, MAVSDK, MAVProxy and QGroundControl can fly it; underneath it runs\n"
            "the paper's inner loop (attitude CFO-MCPCC) on a 6-DOF model with motors,\n"
            "wind and payloads.\n\n"
            "Connect a client the way you would to PX4 SITL:\n"
            "  MAVSDK      udpin://0.0.0.0:14540   (the API link)\n"
            "  MAVProxy    mavproxy.py --master=udpin:127.0.0.1:14550\n"
            "  QGC         listens on 14550 by default\n"
        ),
        epilog="scenarios:\n"
        + "\n".join(f"  {name:<13} {text}" for name, text in SCENARIOS.items())
        + "\n\nCtrl-C stops the vehicle cleanly.",
    )
    v = parser.add_argument_group("vehicle")
    v.add_argument(
        "--vehicle",
        default="standard",
        metavar="NAME|FILE",
        help=f"airframe: {', '.join(PRESETS)} (paper Table 1), or a TOML file (default: standard)",
    )
    v.add_argument(
        "--inner",
        choices=("cfo", "ieso", "px4"),
        default="cfo",
        help="inner attitude loop: CFO-MCPCC, IESO-MCPCC or PX4's PID (default: cfo)",
    )
    v.add_argument("--inner-rate", type=POSITIVE, default=500.0, metavar="HZ", help="default: 500")
    links = parser.add_argument_group("links")
    links.add_argument(
        "--mavlink",
        default="udpout:127.0.0.1:14540",
        type=_mavlink_url,
        metavar="URL",
        help="API link, PX4's onboard rates (default: udpout:127.0.0.1:14540)",
    )
    links.add_argument(
        "--gcs",
        default="udpout:127.0.0.1:14550",
        type=_mavlink_url,
        metavar="URL|none",
        help="ground-station link, PX4's GCS rates (default: udpout:127.0.0.1:14550)",
    )
    add_mocap_arguments(parser, links)
    world = parser.add_argument_group("world")
    world.add_argument("--scenario", choices=sorted(SCENARIOS), default="calm")
    world.add_argument("--wind", type=_triple, metavar="VN,VE,VD", help="constant wind, m/s (NED)")
    world.add_argument(
        "--turbulence",
        type=NON_NEGATIVE,
        metavar="W20",
        help="Dryden turbulence, wind at 20 ft in m/s",
    )
    world.add_argument(
        "--fan",
        type=NON_NEGATIVE,
        metavar="SPEED",
        help="the paper's fan, SPEED m/s at the start point",
    )
    world.add_argument(
        "--payload",
        type=_payload,
        action="append",
        default=[],
        metavar="SPEC",
        help="slung:MASS:LENGTH[:X,Y,Z] or rigid:MASS:X,Y,Z (kg, m; FRD from the centre)",
    )
    world.add_argument(
        "--start", type=_triple, default=(0.0, 0.0, 0.0), metavar="N,E,D", help="on the ground"
    )
    _add_running_arguments(parser, links)
    return parser


def _add_running_arguments(parser: argparse.ArgumentParser, links: argparse._ArgumentGroup) -> None:
    """The "running" group, a lab's set-up gone wrong, and the setpoint receipts link."""
    run = parser.add_argument_group("running")
    run.add_argument(
        "--speed", type=number(0.05, 100.0), default=1.0, help="× real time (default: 1)"
    )
    run.add_argument("--seed", type=SEED, default=0, help="noise and turbulence seed (default: 0)")
    run.add_argument(
        "--param",
        type=_param,
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="initial parameter value, e.g. COM_OF_LOSS_T=0.5 (repeatable)",
    )
    faults = parser.add_argument_group("a lab's set-up gone wrong (for the gates before arming)")
    faults.add_argument(
        "--estimate-offset",
        type=_triple,
        default=(0.0, 0.0, 0.0),
        metavar="N,E,D",
        help="m added to the vehicle's own position estimate (its origin not the mocap's)",
    )
    faults.add_argument(
        "--hand",
        type=NON_NEGATIVE,
        metavar="START",
        help="from START s on, an operator's hand lifts the disarmed vehicle and turns it "
        "(roll, pitch, then yaw; 18 s), as groundctl lab-check asks",
    )
    faults.add_argument(
        "--preflight-fail",
        metavar="TEXT",
        help="a pre-arm check that keeps failing, said as PX4 says it: 'Preflight Fail: TEXT'",
    )
    run.add_argument("--duration", type=POSITIVE, metavar="S", help="stop after S wall seconds")
    run.add_argument("--quiet", action="store_true", help="no status line")
    run.add_argument(
        "--parent-pid",
        type=whole(1),
        metavar="PID",
        help="stop as soon as process PID, which started this one, has ended, however it "
        "ended (groundctl --sim and the console pass their own)",
    )
    run.add_argument(
        "--nice",
        type=_niceness,
        default=VEHICLE_NICENESS,
        metavar="N",
        help=f"run at niceness N, -20-19 (default {VEHICLE_NICENESS}: above other programs, "
        "as a vehicle has a processor of its own and PX4 SITL runs its tasks at real-time "
        "priorities; a simulated vehicle starved by other work on the cores falls behind real "
        "time and the flight loses control; raising needs root, CAP_SYS_NICE or a nice limit "
        "(limits.conf), without which sim-bridge says so and runs at its own priority)",
    )
    links.add_argument(
        "--setpoint-receipts",
        type=_loopback_address,
        metavar="HOST:PORT",
        help="send each attitude setpoint's and command's arrival time there (groundctl "
        "--sim logs setpoint → vehicle latency with it; a test sees what reached the vehicle)",
    )


def _niceness(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if not -20 <= value <= 19:
        raise argparse.ArgumentTypeError(f"{value} is outside -20-19")
    return value


def _loopback_address(text: str) -> tuple[str, int]:
    host, colon, port = text.rpartition(":")
    if not colon or not host:
        raise argparse.ArgumentTypeError(f"{text!r}: use HOST:PORT, e.g. 127.0.0.1:24550")
    try:
        number = int(port)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: port {port!r} is not a number") from None
    if not 0 < number < 65536:
        raise argparse.ArgumentTypeError(f"{text!r}: port {number} is outside 1-65535")
    return host, number


def _simulation(args: argparse.Namespace) -> SimulationConfig:
    vehicle: Vehicle = load_vehicle(args.vehicle)
    wind: list[WindSource] = []
    payloads: list[tuple[str, Payload]] = []
    locked = False
    start = args.start
    scenario = args.scenario
    if scenario == "breeze":
        wind += [ConstantWind((2.0, 0.0, 0.0)), Dryden(w20=5.0)]
    elif scenario == "gusty":
        wind.append(Dryden(w20=30 * 0.514444))
    elif scenario == "fan":
        target = (start[0], start[1], -0.9)
        wind.append(FanJet.aimed_at(target, 1.0, (1.0, 0.0, 0.0), 4.5))
    elif scenario == "tunnel":
        vehicle = PRESETS["wind-tunnel"] if args.vehicle == "standard" else vehicle
        wind.append(WindTunnel.at_level(4))
        locked = True
        start = (start[0], start[1], -1.0)
    elif scenario == "slung-load":
        payloads.append(("slung", SlungPayload(0.5, 0.15)))
    elif scenario == "side-payload":
        payloads.append(("slung", SlungPayload(0.2, 0.4, midpoint_of_motors_1_4(vehicle))))
    if args.wind:
        wind.append(ConstantWind(args.wind, name="wind"))
    if args.turbulence:
        wind.append(Dryden(w20=args.turbulence, name="turbulence"))
    if args.fan:
        target = (start[0], start[1], -0.9)
        wind.append(
            replace(FanJet.aimed_at(target, 1.0, (1.0, 0.0, 0.0), args.fan), name="fan-cli")
        )
    for i, (kind, payload) in enumerate(args.payload):
        payloads.append((f"{kind}-{i}", payload))
    return SimulationConfig(
        vehicle=vehicle,
        inner=InnerLoopConfig(kind=args.inner, rate_hz=args.inner_rate),
        wind=tuple(wind),
        payloads=tuple(payloads),
        initial_position=start,
        translation_locked=locked,
        airborne=locked,
        seed=args.seed,
    )


def mocap_options(args: argparse.Namespace) -> MocapOptions | None:
    if args.mocap == "none":
        return None
    scheme, sep, rest = args.mocap.partition("://")
    if scheme != "natnet" or not sep or not rest:
        raise ConfigError(f"--mocap {args.mocap!r}: use none or natnet://HOST[:PORT]")
    host, colon, port = rest.partition(":")
    try:
        command_port = int(port) if colon else 1510
    except ValueError:
        raise ConfigError(f"--mocap {args.mocap!r}: port {port!r} is not a number") from None
    return MocapOptions(
        host=host,
        command_port=command_port,
        data_port=args.mocap_data_port,
        multicast=not args.mocap_unicast,
        rate_hz=args.mocap_rate,
        up_axis=args.mocap_up,
        yaw_offset_deg=args.mocap_yaw,
        body_yaw_deg=args.mocap_body_yaw,
        position_noise=args.mocap_noise * 1e-3,
        latency=args.mocap_latency * 1e-3,
        drop_probability=args.mocap_drop,
        occlusions_per_minute=args.mocap_occlusions,
        body_name=args.mocap_body,
        seed=args.seed,
    )


def _watch_owner(pid: int) -> None:
    """End this process (SIGTERM: a clean stop once running, at once before) as soon as
    process ``pid`` has ended; looked at 10 × a second from a thread of its own, so it
    holds while the simulator compiles too."""

    def watch() -> None:
        while _running(pid):
            time.sleep(0.1)
        os.kill(os.getpid(), signal.SIGTERM)

    threading.Thread(target=watch, name="owner-watch", daemon=True).start()


def _running(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:
        with open(f"/proc/{pid}/stat", encoding="ascii", errors="replace") as stat:
            return stat.read().rpartition(")")[2].split()[0] != "Z"
    except OSError:
        return True  # no /proc here: kill(0) said it exists


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``sim-bridge`` console script (``sim-bridge px4-lab …`` runs
    :mod:`sim_bridge.px4_lab`: real PX4 SITL with a mocap lab around it)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["px4-lab"]:
        from sim_bridge.px4_lab import main as px4_lab

        return px4_lab(argv[1:])
    args = build_parser().parse_args(argv)
    refused = set_niceness(args.nice)
    if refused:
        print(f"sim-bridge: {refused}", file=sys.stderr, flush=True)
    if args.parent_pid is not None:
        _watch_owner(args.parent_pid)
    print(
        "sim-bridge: preparing the simulator (the first run on a machine compiles it)",
        file=sys.stderr,
        flush=True,
    )
    from sim_bridge.autopilot import SetupFaults
    from sim_bridge.disturbances.hand import HandMotion
    from sim_bridge.mavlink.vehicle import PX4Vehicle, VehicleOptions

    try:
        options = VehicleOptions(
            simulation=_simulation(args),
            mocap=mocap_options(args),
            api_url=args.mavlink,
            gcs_url=None if args.gcs == "none" else args.gcs,
            speed=args.speed,
            params=dict(args.param),
            seed=args.seed,
            receipts=args.setpoint_receipts,
            faults=SetupFaults(args.estimate_offset, args.preflight_fail or None),
            hand=None if args.hand is None else HandMotion(args.hand),
        )
        vehicle = PX4Vehicle(options)
    except ConfigError as err:
        print(f"sim-bridge: {err}", file=sys.stderr)
        return 2
    stopping = False

    def on_signal(signum: int, frame: FrameType | None) -> None:
        nonlocal stopping
        stopping = True

    sys.setswitchinterval(2e-4)  # the NatNet thread must get the GIL on time
    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    deadline = None if args.duration is None else time.monotonic() + args.duration
    sim = options.simulation
    print(
        f"sim-bridge: {sim.vehicle.name} vehicle, {args.inner} inner loop at "
        f"{sim.inner.rate_hz:g} Hz, scenario {args.scenario}; API {args.mavlink}, "
        f"GCS {args.gcs}; mocap {args.mocap}; {args.speed:g}× real time",
        file=sys.stderr,
        flush=True,
    )
    status = None if args.quiet else (lambda line: print(line, file=sys.stderr, flush=True))
    try:
        vehicle.run(
            lambda: stopping or (deadline is not None and time.monotonic() >= deadline),
            status,
        )
    finally:
        vehicle.close()
    summary = "; ".join(
        f"{link.name}: {link.stats.received} in, {link.stats.sent} out, "
        f"{link.stats.malformed} malformed, {link.stats.rejected} rejected"
        for link in vehicle.links
    )
    refusals = ", ".join(f"{reason} ×{n}" for reason, n in vehicle.rejected_reasons.items())
    print(
        f"sim-bridge: stopped at t = {vehicle.time:.1f} s; {summary}; STATUSTEXT "
        f"{vehicle.statustext_sent} sent, {vehicle.statustext_dropped} over the rate limit; "
        f"{vehicle.stream_errors} stream messages not encodable; refused: {refusals or 'none'}",
        file=sys.stderr,
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
