"""``appliance serve``: the daemon (REST API plus the hardware thread).

Refuses to serve without API keys anywhere but loopback or a unix socket (exit code 2,
like every configuration error, so systemd does not restart it in a loop).
"""

from __future__ import annotations

import argparse
import errno
import ipaddress
import logging
import socket
from pathlib import Path

import uvicorn

from appliance.api.app import create_app
from appliance.api.auth import Authenticator
from appliance.api.server import ApplianceServer
from appliance.config import AppConfig
from appliance.errors import ConfigError
from appliance.hardware.registry import build_rig
from appliance.service.capture_service import CaptureService, retention_of
from appliance.service.keys import KeyRing
from appliance.service.sd_notify import Notifier
from appliance.storage.atomic import check_writable_folder
from appliance.storage.calibration import CalibrationStore
from appliance.storage.encryption import FileCipher, read_key
from appliance.storage.store import CaptureStore
from appliance.storage.store_lock import exclusive_store

log = logging.getLogger("appliance.serve")
# Kernel send buffer of each TCP connection (Linux doubles it): 512 KiB in flight is
# 500 MB/s at a LAN's 1 ms round trip, and a tenth of what a stalled client could pin.
SEND_BUFFER_BYTES = 256 * 1024


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--host", help="override api.host")
    parser.add_argument("--port", type=int, help="override api.port")
    parser.set_defaults(handler=run)


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False  # a host name could resolve to anything


def uvicorn_config(app, config: AppConfig, host: str, port: int) -> uvicorn.Config:
    where = {"uds": str(config.api.unix_socket)} if config.api.unix_socket else {"host": host, "port": port}
    return uvicorn.Config(
        app, **where, log_config=None, access_log=False,  # RequestLog logs each request, without secrets
        timeout_graceful_shutdown=max(1.0, config.daemon.stop_timeout_s / 2),
    )


def _in_use(path: Path) -> str | None:
    """Why the unix socket at ``path`` must not be taken over, or None when it is stale
    (nothing listens: the connection is refused). A socket that does not answer in time,
    or that this user may not connect to, may well be another daemon's."""
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as probe:
        probe.settimeout(1.0)
        try:
            probe.connect(str(path))
        except (ConnectionRefusedError, FileNotFoundError):
            return None
        except OSError as exc:
            return f"it cannot be checked ({exc.strerror or 'no answer in time'})"
    return "it is served by another process"


def listening_socket(config: AppConfig, host: str, port: int) -> socket.socket:
    """The server's socket, bound before anything starts: a port in use or a socket path
    that cannot be written is a configuration error (exit 2), not uvicorn's exit 3
    after the hardware has been opened."""
    if config.api.unix_socket is not None:
        path = Path(config.api.unix_socket)
        check_writable_folder(path.parent, what="api.unix_socket", error=ConfigError)
        sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        in_use = _in_use(path) if path.is_socket() else None
        if in_use is not None:
            sock.close()
            raise ConfigError(f"api.unix_socket {path} is not free: {in_use}; stop the process serving it, "
                              "or give this daemon a socket of its own")
        try:
            if path.is_socket():
                path.unlink()  # left by an earlier run, as asyncio's unix server would remove it
            sock.bind(str(path))
        except OSError as exc:
            sock.close()
            raise ConfigError(f"api.unix_socket {path}: cannot listen there ({exc.strerror})") from None
        return sock
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    # IPPROTO_TCP, not 0: asyncio switches Nagle off only on sockets that say so, and with
    # Nagle on each answer's body waited up to 40 ms for the ACK of its headers.
    sock = socket.socket(family, socket.SOCK_STREAM, socket.IPPROTO_TCP)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    # Inherited by every connection: what a client that stops reading can pin in the kernel
    # is this, not the 4 MB autotuning allows, so a stalled stream is dropped in seconds.
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, SEND_BUFFER_BYTES)
    try:
        sock.bind((host, port))
    except OSError as exc:  # socket.gaierror (an unknown host name) is an OSError too
        sock.close()
        reason = "the port is in use" if exc.errno == errno.EADDRINUSE else exc.strerror
        raise ConfigError(f"cannot listen on {host}:{port} (api.host, api.port): {reason}") from None
    return sock


def build_store(config: AppConfig) -> CaptureStore:
    key_file = config.store.encryption_key_file
    cipher = FileCipher(read_key(key_file)) if key_file else None
    return CaptureStore(config.store.path, retention=retention_of(config), cipher=cipher)


def serve(config: AppConfig, config_loader, sock: socket.socket, keyring: KeyRing, host: str, port: int,
          local: bool) -> None:
    store = build_store(config)
    if store.removed_leftovers:
        log.warning("removed %d leftovers of interrupted writes: %s", len(store.removed_leftovers),
                    ", ".join(store.removed_leftovers))
    leds, camera = build_rig(config)
    service = CaptureService(config, leds, camera, store, CalibrationStore(config.store.path))
    app = create_app(service, Authenticator(keyring, require_keys=not local, session_hours=config.api.session_hours))
    server = ApplianceServer(
        uvicorn_config(app, config, host, port), service=service, keyring=keyring, notifier=Notifier(),
        load_config=config_loader, streams_end=app.state.streams_end,
    )
    service.start()
    where = config.api.unix_socket or f"http://{host}:{port}"
    log.info("serving on %s with LEDs %s and camera %s; store %s%s", where, config.leds.backend,
             config.camera.backend, store.root, " (encrypted)" if store.cipher else "")
    try:
        server.run(sockets=[sock])
    finally:
        if not service.stop():
            log.error("the hardware thread did not stop within %.0f s", config.daemon.stop_timeout_s)


def run(args: argparse.Namespace, config_loader) -> int:
    config = config_loader()
    host = args.host or config.api.host
    port = args.port if args.port is not None else config.api.port
    local = config.api.unix_socket is not None or is_loopback(host)
    keyring = KeyRing(config.api.keys_file)
    if not keyring.enabled:
        if not local:
            raise ConfigError(
                f"refusing to serve on {host} without API keys: add one with `appliance keys add` "
                f"(file {config.api.keys_file}) or bind to loopback or a unix socket"
            )
        log.warning("no API keys in %s: serving WITHOUT authentication, on loopback only", config.api.keys_file)
    check_writable_folder(config.store.path, what="store.path", error=ConfigError)
    # The store first: a second daemon must not touch this one's socket either.
    with exclusive_store(config.store.path), listening_socket(config, host, port) as sock:
        serve(config, config_loader, sock, keyring, host, port, local)
    log.info("stopped")
    return 0
