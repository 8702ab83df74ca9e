"""`dumbdrone serve`: the control server (HTTP API, drone UDP endpoint, operator console)."""

from __future__ import annotations

import argparse
import contextlib
import gc
import logging
import secrets
import signal
import sys
import threading
from collections.abc import Callable, Iterator
from types import FrameType
from typing import TYPE_CHECKING

from pydantic import ValidationError

from app.cliutil import EXIT_USAGE, Subparsers
from app.settings import ServerSettings

if TYPE_CHECKING:
    from app.runtime import Runtime

FLAGS: tuple[tuple[str, type, str], ...] = (
    ("udp_host", str, "address of the drone UDP endpoint (default 127.0.0.1)"),
    ("udp_port", int, "drone UDP port (default 14444)"),
    ("http_host", str, "address of the HTTP API (default 127.0.0.1)"),
    ("http_port", int, "HTTP API port (default 8000)"),
    ("viser_port", int, "3D view port (default 8080)"),
    ("max_drones", int, "largest fleet accepted (default 4096)"),
    ("control_hz", float, "control rate in Hz (default 50)"),
    ("report_batch_ms", float, "with --control-on-report: wait this long after a batch's first report "
                               "for more before computing (default 0: each burst at once)"),
    ("step_batch", int, "with --control-on-report: the most reports one step answers, read at once "
                        "(default 32; more: less CPU at large fleets, more latency)"),
    ("latency_ms", float, "artificial one-way latency, both directions (default 0)"),
    ("jitter_ms", float, "artificial jitter, ± ms uniform (default 0)"),
    ("loss_pct", float, "artificial packet loss per direction, %% (default 0)"),
    ("seed", int, "seed of the impairment's randomness (default 0)"),
    ("db", str, "flight recorder SQLite file (default: no recording)"),
    ("drone_keys", str, "key store of the fleet (dumbdrone keys new): every drone must authenticate"),
    ("api_token", str, "bearer token the operator API requires for commands and the websocket "
                       "(generated when the API binds beyond loopback)"),
)
LOOPBACK_HOSTS = ("127.0.0.1", "::1", "localhost")


def register(subparsers: Subparsers) -> None:
    serve = subparsers.add_parser("serve", help="run the control server",
                                  description="Every option is also read from DUMBDRONE_<OPTION>.")
    for name, kind, text in FLAGS:
        serve.add_argument("--" + name.replace("_", "-"), dest=name, type=kind, default=None, help=text)
    serve.add_argument("--no-console", dest="console", action="store_false", default=None,
                       help="do not read operator commands from stdin")
    serve.add_argument("--no-view", dest="view", action="store_false", default=None,
                       help="do not start the 3D view")
    serve.add_argument("--control-on-report", action="store_true", default=None,
                       help="also answer each sensor report at once with a command of its own (the "
                            "ticks then command only the drones no report answered since the last tick)")
    serve.add_argument("--allow-unauthenticated", action="store_true", default=None,
                       help="with --drone-keys: still accept drones without a key (INSECURE)")
    serve.add_argument("--log-level", default="warning", choices=["debug", "info", "warning", "error"])
    serve.set_defaults(handler=run_serve)


def settings_from_args(args: argparse.Namespace) -> ServerSettings:
    """Flags given on the command line win over DUMBDRONE_* variables, which win over defaults."""
    given = {name: getattr(args, name) for name, _, _ in FLAGS if getattr(args, name) is not None}
    for name in ("console", "view", "control_on_report", "allow_unauthenticated"):
        if getattr(args, name, None) is not None:
            given[name] = getattr(args, name)
    return ServerSettings(**given)


def run_serve(args: argparse.Namespace) -> int:
    try:
        settings = settings_from_args(args)
    except ValidationError as exc:
        first = exc.errors()[0]
        field = ".".join(str(part) for part in first["loc"]) or "settings"
        print(f"dumbdrone serve: error: {field}: {first['msg']}", file=sys.stderr)
        return EXIT_USAGE
    problem = _check_keys(settings)
    if problem:
        print(f"dumbdrone serve: error: drone_keys: {problem}", file=sys.stderr)
        return EXIT_USAGE
    problem = _check_udp(settings)
    if problem:
        print(f"dumbdrone serve: error: udp_port: {problem}", file=sys.stderr)
        return EXIT_USAGE
    logging.basicConfig(level=args.log_level.upper(), format="%(levelname)s %(name)s: %(message)s")
    if settings.api_token is None and settings.http_host not in LOOPBACK_HOSTS:
        settings = settings.model_copy(update={"api_token": secrets.token_urlsafe(24)})
        print(f"dumbdrone serve: the API listens beyond loopback; its token is {settings.api_token} "
              "(give one with --api-token or DUMBDRONE_API_TOKEN to keep it across starts)",
              file=sys.stderr, flush=True)
    if settings.allow_unauthenticated:
        print("dumbdrone serve: WARNING: --allow-unauthenticated: drones without a key are accepted "
              "and anyone can pose as one", file=sys.stderr, flush=True)
    return serve(settings, args.log_level)


def console_link(settings: ServerSettings) -> str:
    """The console's address as the operator opens it: where the browser reaches it, with the
    token in the fragment (never sent to the server) when the API requires one."""
    address = settings.console_address()
    return f"{address}#token={settings.api_token}" if settings.api_token else address


def _check_udp(settings: ServerSettings) -> str:
    """Why the drones' UDP address cannot be bound ('' when it can): said in one line before the
    server starts, rather than as a failed start-up's traceback."""
    from app.net.sockettransport import bind_socket

    try:
        bind_socket(settings.udp_host, settings.udp_port).close()
    except OSError as exc:
        return f"cannot bind {settings.udp_host}:{settings.udp_port}: {exc.strerror or exc}"
    return ""


def _check_keys(settings: ServerSettings) -> str:
    """Why the key store cannot be used ('' when it can, or when there is none)."""
    if settings.drone_keys is None:
        return "--allow-unauthenticated needs --drone-keys" if settings.allow_unauthenticated else ""
    from protocol.auth import KeyStore

    try:
        KeyStore.load(settings.drone_keys)
    except (OSError, ValueError) as exc:
        return str(exc)
    return ""


#: Allocations between young-generation collections in the server (CPython's default is 700).
GC_YOUNG_THRESHOLD = 50_000


def quiet_garbage_collector() -> None:
    """Fewer, cheaper collections for the real-time server: what exists once it is up (modules,
    the app, the fleet's arrays) is frozen out of every collection, and the young generation is
    collected every 50 000 allocations instead of 700. Every report allocates a few short-lived
    objects that reference counting frees; with the defaults a busy server would still run a young
    collection every few hundred of them, looking for cycles that are not there."""
    gc.collect()
    gc.freeze()
    _, middle, old = gc.get_threshold()
    gc.set_threshold(GC_YOUNG_THRESHOLD, middle, old)


@contextlib.contextmanager
def exit_on_signals(handle_exit: Callable[[int, FrameType | None], None]) -> Iterator[None]:
    """SIGINT and SIGTERM ask ``handle_exit`` for the clean shutdown, and that shutdown is the exit:
    uvicorn's own handlers raise the signal again once it is done (exit 143 after a clean SIGTERM)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {sig: signal.signal(sig, handle_exit) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def serve(settings: ServerSettings, log_level: str = "warning") -> int:
    import uvicorn

    from app.server import create_app

    holder: list[uvicorn.Server] = []

    def request_shutdown() -> None:
        if holder:
            holder[0].should_exit = True

    def ready(runtime: Runtime) -> None:
        quiet_garbage_collector()
        host, port = runtime.endpoint.local_address
        print(f"dumbdrone serve: drones on udp {host}:{port}, console at {console_link(settings)}",
              file=sys.stderr, flush=True)

    app = create_app(settings, request_shutdown, on_ready=ready)
    config = uvicorn.Config(app, host=settings.http_host, port=settings.http_port, log_level=log_level,
                            loop="uvloop", lifespan="on")

    class Server(uvicorn.Server):
        @contextlib.contextmanager
        def capture_signals(self) -> Iterator[None]:
            with exit_on_signals(self.handle_exit):
                yield

    server = Server(config)
    holder.append(server)
    with contextlib.suppress(KeyboardInterrupt):
        server.run()
    return 0
