"""Where recordings go: an ``.rrd`` file, a native viewer, or a web viewer on 127.0.0.1.

The viewers are the ``rerun`` executable that ships with the rerun-sdk wheel, started with
``--bind 127.0.0.1`` so that neither the gRPC proxy nor the web server listens beyond this
machine (rerun's own default is every interface). Recordings reach them over gRPC.
"""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from workbench.errors import ExternalToolError, SettingError

LOCALHOST = "127.0.0.1"
MODES = ("save", "spawn", "serve")


def rerun_executable() -> str:
    """Path of the ``rerun`` viewer/CLI binary (``RERUN_CLI_PATH`` overrides, as rerun_cli does)."""
    override = os.environ.get("RERUN_CLI_PATH")
    if override:
        return override
    try:
        import rerun_cli

        bundled = Path(rerun_cli.__file__).parent / (
            "rerun.exe" if sys.platform.startswith("win") else "rerun"
        )
        if bundled.exists():
            return str(bundled)
    except ImportError:
        pass
    found = shutil.which("rerun")
    if found is None:
        raise ExternalToolError(
            "the rerun viewer executable was not found (install rerun-sdk, or set RERUN_CLI_PATH)"
        )
    return found


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind((LOCALHOST, 0))
        return int(sock.getsockname()[1])


def require_free_port(port: int, setting: str) -> None:
    """Refuse a port that something already listens on, naming it and the setting that chose it
    (the viewer would otherwise exit with nothing but its exit code).

    Raises:
        SettingError: ``port`` is taken on 127.0.0.1.
    """
    option = "{" + setting + "}"
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        # as a server binds: a port in TIME_WAIT is free, one with a listener is not
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            sock.bind((LOCALHOST, port))
        except OSError as error:
            raise SettingError(
                setting,
                f"port {port} on {LOCALHOST} is already in use ({option} {port}: "
                f"{error.strerror}); choose another with {option} N, or leave {option} out to "
                "use a free one",
            ) from None


def wait_for_port(
    port: int,
    timeout_s: float = 20.0,
    process: subprocess.Popen | None = None,
    hint: str = "",
) -> None:
    """Block until something accepts connections on ``127.0.0.1:port``."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if process is not None and process.poll() is not None:
            raise ExternalToolError(
                f"the rerun viewer exited with code {process.returncode} before listening on "
                f"port {port}{hint}"
            )
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
            sock.settimeout(0.2)
            if sock.connect_ex((LOCALHOST, port)) == 0:
                return
        time.sleep(0.1)
    raise ExternalToolError(
        f"the rerun viewer did not listen on {LOCALHOST}:{port} within {timeout_s:g} s"
    )


@dataclass
class ViewerProcess:
    """A running viewer: the process, its gRPC proxy URL and (web) the URL to open in a browser."""

    process: subprocess.Popen
    grpc_url: str
    web_url: str | None = None

    def wait(self) -> int:
        """Wait until the viewer exits (Ctrl-C stops it)."""
        try:
            return self.process.wait()
        except KeyboardInterrupt:
            self.stop()
            return 130

    def stop(self) -> None:
        if self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.process.kill()


def start_viewer(
    mode: str, *, grpc_port: int | None = None, web_port: int | None = None
) -> ViewerProcess:
    """Start the native (``spawn``) or web (``serve``) viewer bound to 127.0.0.1.

    Args:
        mode: ``"spawn"`` or ``"serve"``.
        grpc_port: port of the gRPC proxy the recordings are sent to (default: a free one).
        web_port: ``serve`` only: port of the web viewer (default: a free one).
    """
    if mode not in ("spawn", "serve"):
        raise SettingError("mode", f"viewer mode must be 'spawn' or 'serve', got '{mode}'")
    if grpc_port:
        require_free_port(grpc_port, "grpc_port")
    if mode == "serve" and web_port:
        require_free_port(web_port, "web_port")
    grpc_port = grpc_port or free_port()
    args = [rerun_executable(), "--bind", LOCALHOST, "--port", str(grpc_port)]
    web_url = None
    if mode == "serve":
        web_port = web_port or free_port()
        args += ["--serve-web", "--web-viewer-port", str(web_port)]
    grpc_url = f"rerun+http://{LOCALHOST}:{grpc_port}/proxy"
    if mode == "serve":
        from urllib.parse import quote

        web_url = f"http://{LOCALHOST}:{web_port}/?url={quote(grpc_url, safe='')}"
    # The native viewer outlives this command (its own session); the web server is waited on.
    process = subprocess.Popen(
        args,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=mode == "spawn",
    )
    hint = (
        " (is one of its ports taken? choose others with --port and --web-port)"
        if mode == "serve"
        else " (no display for the native viewer? use --serve for the web viewer or --save OUT.rrd)"
    )
    wait_for_port(grpc_port, process=process, hint=hint)
    if web_port is not None:
        wait_for_port(web_port, process=process, hint=hint)
    return ViewerProcess(process, grpc_url, web_url)
