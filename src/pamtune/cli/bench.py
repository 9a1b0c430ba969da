"""``pamtune bench``: serve a bench (virtual or BeagleBone), query or reset it.

``pamtune bench serve --driver virtual|beaglebone CONFIG.toml [--host 127.0.0.1] [--port 5555]
[--secret-file F] [--realtime-factor 1.0] [--log ticks.csv] [--state-dir DIR] [--json]`` runs the
control loop and the request server until interrupted (SIGINT/SIGTERM vent the valves and flush
the journal). The first line on stdout (with ``--json``: a JSON object) gives the address, so
``--port 0`` (a free port) is usable from scripts.

With the virtual driver, ``kill -USR1 PID`` stops the simulated sensor stream (a second one
resumes it): a drill of the stall watchdog.

``pamtune bench status tcp://HOST:PORT [--secret-file F] [--json]`` prints the server status;
``pamtune bench reset tcp://HOST:PORT`` clears a latched fault.
"""
from __future__ import annotations

import argparse

from ._common import add_json_flag, print_json


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``bench`` parser with ``serve``, ``status`` and ``reset``."""
    p = subparsers.add_parser("bench", help="serve a tuning bench (virtual or BeagleBone); query or reset it",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="bench_command", metavar="SUBCOMMAND")
    s = sub.add_parser("serve", help="run the control loop and the request server")
    s.add_argument("config", help="TOML config / parameter-set name (its [bench] table sets the limits)")
    s.add_argument("--driver", required=True, choices=["virtual", "beaglebone"],
                   help="virtual (simulated plant) or beaglebone (real valves and sensors)")
    s.add_argument("--host", default="127.0.0.1", help="listen address (non-loopback needs --secret-file)")
    s.add_argument("--port", type=int, default=5555, help="TCP port (0: a free one, printed on stdout)")
    s.add_argument("--secret-file", help="file holding the shared secret (>= 16 bytes)")
    s.add_argument("--realtime-factor", type=float, default=1.0, help="virtual driver: plant seconds per wall second")
    s.add_argument("--log", help="CSV file of every control tick")
    s.add_argument("--state-dir", default="bench-state", help="folder of the trial journal (default ./bench-state)")
    s.add_argument("--rate-hz", type=float, help="control rate (default [bench] rate_hz, controller.rate_hz or 30)")
    s.add_argument("--seed", type=int, help="virtual driver: seed of the sensor and disturbance models")
    s.add_argument("--log-level", default="WARNING", help="Python logging level on stderr")
    add_json_flag(s)
    s.set_defaults(func=run_serve)
    for name, fn, hlp in (("status", run_status, "print a server's status"),
                          ("reset", run_reset, "clear a latched fault (after checking the bench)")):
        q = sub.add_parser(name, help=hlp)
        q.add_argument("url", help="tcp://HOST:PORT")
        q.add_argument("--secret-file", help="file holding the server's shared secret")
        q.add_argument("--timeout", type=float, default=2.0, help="seconds to wait for the reply (default 2)")
        add_json_flag(q)
        q.set_defaults(func=fn)
    p.set_defaults(func=lambda a: (p.print_help(), 0)[1])


def run_serve(args: argparse.Namespace) -> int:
    """Run ``pamtune bench serve``."""
    import json
    import logging
    import signal
    import threading

    from ..params import load_params
    from ..bench.drivers import VirtualDriver, make_driver
    from ..bench.server import BenchServer, check_address, read_secret

    logging.basicConfig(level=getattr(logging, str(args.log_level).upper(), logging.WARNING),
                        format="%(asctime)s %(name)s %(levelname)s %(message)s")
    check_address(args.host, args.port)  # a bad or busy port: one line before any slow start-up
    params = load_params(args.config)
    secret = read_secret(args.secret_file) if args.secret_file else None
    driver = VirtualDriver(params, seed=args.seed) if args.driver == "virtual" else make_driver(args.driver, params)
    try:
        srv = BenchServer(params, driver, host=args.host, port=args.port, secret=secret,
                          realtime_factor=args.realtime_factor, state_dir=args.state_dir, tick_log=args.log,
                          rate_hz=args.rate_hz)
    except BaseException:
        driver.close()
        raise
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    if args.driver == "virtual" and hasattr(signal, "SIGUSR1"):
        # fault drill / tests: SIGUSR1 stops the virtual sensor stream, a second SIGUSR1 resumes it
        def _toggle_stall(*_: object) -> None:
            driver.stall_sensor(None if driver._stalled_from is not None else srv.clock.now())
        signal.signal(signal.SIGUSR1, _toggle_stall)
    srv.start()
    host, port = srv.address
    info = {"listening": f"tcp://{host}:{port}", "host": host, "port": port, "driver": driver.name,
            "realtime_factor": args.realtime_factor, "rate_hz": 1.0 / srv.Ts, "state_dir": str(args.state_dir),
            "signed": secret is not None}
    print(json.dumps(info) if args.json else f"pamtune bench: listening on tcp://{host}:{port} "
          f"(driver {driver.name}, x{args.realtime_factor:g}, {1.0 / srv.Ts:g} Hz)", flush=True)
    try:
        while not stop.wait(0.5):
            pass
    finally:
        srv.stop()
    if args.json:
        print(json.dumps({"stopped": True, "counters": srv.counters}), flush=True)
    return 0


def _client(args: argparse.Namespace):
    from ..bench.client import BenchClient
    from ..bench.server import read_secret
    return BenchClient(args.url, secret=read_secret(args.secret_file) if args.secret_file else None,
                       timeout_s=args.timeout, retries=2)


def run_status(args: argparse.Namespace) -> int:
    """Run ``pamtune bench status``."""
    with _client(args) as c:
        st = c.status()
    if args.json:
        print_json(st)
    else:
        print(f"state {st['state']}  fault {st['fault']}  trial {st['trial']}  driver {st.get('driver')}  "
              f"ticks {st['counters']['ticks']}  skipped {st['counters']['skipped']}  "
              f"stored results {st.get('stored_results')}")
    return 0


def run_reset(args: argparse.Namespace) -> int:
    """Run ``pamtune bench reset``."""
    with _client(args) as c:
        r = c.reset_fault()
    if args.json:
        print_json(r)
    else:
        print(f"reset requested (state {r['state']})")
    return 0
