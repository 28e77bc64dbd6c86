"""`neo-flight sitl mavlink|tello`: a standalone simulated vehicle in real time, until Ctrl-C."""
from __future__ import annotations

import argparse
import sys
import threading


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("sitl", help="run a simulated vehicle (MAVLink or Tello) for any ground station or client")
    sub = p.add_subparsers(dest="sitl_kind", required=True)
    m = sub.add_parser("mavlink", help="an ArduCopter-like GUIDED vehicle speaking MAVLink 2")
    m.add_argument("--mavlink", default="tcpin:127.0.0.1:5760",
                   help="mavutil endpoint: tcpin:HOST:PORT (like ArduPilot SITL) or udpout:127.0.0.1:14550 "
                        "towards a ground station (default tcpin:127.0.0.1:5760)")
    m.add_argument("--home-lat", type=float, default=47.397742, help="home latitude, deg")
    m.add_argument("--home-lon", type=float, default=8.545594, help="home longitude, deg")
    m.add_argument("--home-alt", type=float, default=488.0, help="home altitude AMSL, m")
    m.add_argument("--system-id", type=int, default=1)
    m.add_argument("--time-to-ready", type=float, default=None,
                   help="seconds of PreArm refusals (and, with --firmware-boot, of no position) after boot "
                        "(default 2, or 42 with --firmware-boot as on real ArduCopter SITL)")
    m.add_argument("--firmware-boot", action="store_true",
                   help="boot as real ArduCopter does: no position before the EKF origin, the mode reset to "
                        "STABILIZE at the end of boot, PreArm refusals with STATUSTEXT")
    m.add_argument("--guided-timeout", type=float, default=3.0, help="velocity target timeout, s (GUID_TIMEOUT)")
    m.add_argument("--gcs-timeout", type=float, default=5.0, help="GCS heartbeat failsafe timeout, s")
    m.add_argument("--gcs-sysid", type=int, default=255, help="ground-station system id watched (SYSID_MYGCS)")
    m.add_argument("--no-gcs-failsafe", action="store_true", help="disable the GCS failsafe (FS_GCS_ENABLE=0)")
    m.add_argument("--signing-key", help="MAVLink 2 signing key: 64 hex digits or a passphrase")
    m.add_argument("--autopilot", choices=("ardupilot", "px4"), default="ardupilot",
                   help="flavour: ArduCopter-like GUIDED (default) or PX4-like OFFBOARD")
    m.add_argument("--airframe", choices=("arducopter", "px4-sih", "generic"), default=None,
                   help="response: arducopter = tuned to the real ArduCopter firmware's measured figures "
                        "(the ardupilot default); px4-sih = PX4 SIH's velocity loop and drag from its parameters "
                        "(the px4 default); generic = the quicker airframe the lockstep simulator uses")
    m.set_defaults(func=run_mavlink)
    c = sub.add_parser("compare", help="measure a MAVLink copter's response figures (take-off, velocity step, "
                                       "stop, guided timeout, LAND to disarm) on its own clock")
    c.add_argument("url", help="mavutil URL of a freshly started copter, e.g. tcp:127.0.0.1:5760")
    c.add_argument("--autopilot", choices=("auto", "ardupilot", "px4"), default="auto")
    c.add_argument("--json", action="store_true", help="print the figures as JSON instead of a table")
    c.add_argument("--stop-speeds", type=_speeds, default=None, metavar="V1,V2,...",
                   help="speeds of the stop sweep, m/s (default 0.5,1,1.4,2; '' for none)")
    c.set_defaults(func=run_compare)
    t = sub.add_parser("tello", help="a Tello SDK 2.0 emulator")
    t.add_argument("--host", default="127.0.0.2", help="address to listen on (default 127.0.0.2)")
    t.add_argument("--command-port", type=int, default=8889)
    t.add_argument("--state-port", type=int, default=8890, help="port the state is sent to on the client")
    t.add_argument("--video-port", type=int, default=11111, help="client port for H.264 video (0: no video)")
    t.set_defaults(func=run_tello)


def run_mavlink(args: argparse.Namespace) -> int:
    from sim_sitl.mavlink_vehicle import MavlinkVehicle

    vehicle = MavlinkVehicle(
        args.mavlink, time_to_ready=_time_to_ready(args), firmware_boot=args.firmware_boot,
        guided_timeout=args.guided_timeout,
        gcs_timeout=args.gcs_timeout, fs_gcs_enable=not args.no_gcs_failsafe, gcs_sysid=args.gcs_sysid,
        system_id=args.system_id, signing_key=args.signing_key, home_lat=args.home_lat,
        home_lon=args.home_lon, home_alt_m=args.home_alt, autopilot=args.autopilot,
        **_airframe(args.airframe or args.autopilot),
    )
    print(f"simulated MAVLink vehicle (system {args.system_id}) on {args.mavlink}"
          f" (port {vehicle.port}); Ctrl-C to stop", file=sys.stderr)
    try:
        vehicle.serve_forever()
    except KeyboardInterrupt:
        pass
    finally:
        vehicle.close()
    return 0


def _time_to_ready(args: argparse.Namespace) -> float:
    if args.time_to_ready is not None:
        return args.time_to_ready
    from sim_sitl.vehicle_boot import FIRMWARE_TIME_TO_READY_S

    return FIRMWARE_TIME_TO_READY_S if args.firmware_boot else 2.0


def _airframe(name: str) -> dict:
    """The vehicle's airframe keywords by airframe or autopilot name (imported late: sim_sitl is not the CLI's)."""
    from sim_sitl.vehicle_tuning import airframe

    return airframe(name)


def run_compare(args: argparse.Namespace) -> int:
    from neo_flight.app.commands.sitl_compare import format_table, measure, to_json

    print(f"measuring {args.url} (fresh boot expected; takes about a minute of the autopilot's time)",
          file=sys.stderr)
    from neo_flight.app.commands.sitl_compare import STOP_SPEEDS

    speeds = STOP_SPEEDS if args.stop_speeds is None else args.stop_speeds
    figures = measure(args.url, autopilot=args.autopilot, stop_speeds=speeds)
    print(to_json(figures) if args.json else format_table({args.url: figures}))
    return 0


def _speeds(text: str) -> tuple[float, ...]:
    """'0.5,1,1.4' -> (0.5, 1.0, 1.4): each in (0, 5] m/s."""
    try:
        speeds = tuple(float(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a list of speeds in m/s: {text!r} (e.g. 0.5,1,1.4,2)") from None
    from neo_flight.app.commands.sitl_compare import stop_speed_problem

    problem = stop_speed_problem(speeds)
    if problem:
        raise argparse.ArgumentTypeError(problem)
    return speeds


def run_tello(args: argparse.Namespace) -> int:
    from sim_sitl.tello_vehicle import serve

    print(f"Tello emulator on {args.host}:{args.command_port}; Ctrl-C to stop", file=sys.stderr)
    try:
        serve(args.host, args.command_port, args.state_port,
              video_port=args.video_port or None, stop=threading.Event())
    except KeyboardInterrupt:
        pass
    return 0
